//! The link's latency, for `rdb-sim --pty --link-latency-us/--link-jitter-us`:
//! a delay line on the board → host bytes, where a USB-serial adapter's
//! latency timer holds them, and the truth of the control latency it causes,
//! measured on the board's side, for tests to compare rdbd's figure with;
//! and the board's clock (`--clock-offset-us/--clock-drift-ppm`), whose
//! offset and drift against the host's rdbd estimates.

use crate::rng::Rng;
use rdb_protocol::{Decoder, Frame};
use std::collections::VecDeque;

/// Delays each burst of board → host bytes by `latency_us` plus a uniform
/// jitter in `0..=jitter_us`, never reordering (a serial link keeps order:
/// a burst is due no earlier than the one before it).
#[derive(Debug)]
pub struct DelayLine {
    latency_ns: i64,
    jitter_ns: i64,
    rng: Rng,
    queue: VecDeque<(i64, Vec<u8>)>,
    last_due: i64,
}

impl DelayLine {
    /// A delay of `latency_us` + `0..=jitter_us`; `seed` drives the jitter.
    pub fn new(latency_us: u32, jitter_us: u32, seed: u64) -> Self {
        DelayLine {
            latency_ns: i64::from(latency_us) * 1000,
            jitter_ns: i64::from(jitter_us) * 1000,
            rng: Rng::new(seed ^ 0x1A7E_1A7E),
            queue: VecDeque::new(),
            last_due: i64::MIN,
        }
    }

    /// Whether bytes pass at once (no latency, no jitter).
    pub fn is_direct(&self) -> bool {
        self.latency_ns == 0 && self.jitter_ns == 0
    }

    /// Bytes the board sent at `now_ns`.
    pub fn push(&mut self, now_ns: i64, bytes: &[u8]) {
        if bytes.is_empty() {
            return;
        }
        let jitter = (self.rng.uniform() * (self.jitter_ns + 1) as f64) as i64;
        let due = (now_ns + self.latency_ns + jitter).max(self.last_due);
        self.last_due = due;
        self.queue.push_back((due, bytes.to_vec()));
    }

    /// Bytes held.
    pub fn held(&self) -> usize {
        self.queue.iter().map(|(_, b)| b.len()).sum()
    }

    /// When the next burst is due, if any.
    pub fn next_due(&self) -> Option<i64> {
        self.queue.front().map(|(due, _)| *due)
    }

    /// The bytes due by `now_ns`, oldest first, to `out` (appended).
    pub fn take_due(&mut self, now_ns: i64, out: &mut Vec<u8>) {
        while self.queue.front().is_some_and(|(due, _)| *due <= now_ns) {
            if let Some((_, bytes)) = self.queue.pop_front() {
                out.extend_from_slice(&bytes);
            }
        }
    }

    /// Puts bytes the host side could not take back at the front (a full pty).
    pub fn push_front_now(&mut self, now_ns: i64, bytes: &[u8]) {
        if !bytes.is_empty() {
            self.queue.push_front((now_ns, bytes.to_vec()));
        }
    }
}

/// The control latency as the board sees it, for every COMMAND a SAMPLE
/// names first (as rdbd measures it: the newest applied before the tick):
/// board periods from the SAMPLE it names (`last_sample_seq`) to that
/// SAMPLE, and µs from the former's sampling to the COMMAND's application.
#[derive(Debug, Default)]
pub struct LatencyTruth {
    decoder: Decoder,
    /// Board time of recent SAMPLEs by seq (mod the table's length).
    samples: Vec<(u32, u32)>,
    /// The newest COMMAND applied: (seq, the SAMPLE it names, µs).
    applied: Option<(u32, u32, u32)>,
    /// The COMMAND the previous SAMPLE named.
    reported: u32,
    /// Periods of every COMMAND measured.
    pub periods: Vec<u32>,
    /// µs of every COMMAND measured.
    pub us: Vec<u32>,
}

const SAMPLES: usize = 1024;

impl LatencyTruth {
    /// Nothing seen.
    pub fn new() -> Self {
        LatencyTruth {
            samples: vec![(u32::MAX, 0); SAMPLES],
            ..LatencyTruth::default()
        }
    }

    /// The board sampled SAMPLE `seq` at board time `board_time_us`.
    pub fn on_sample(&mut self, seq: u32, board_time_us: u32) {
        self.samples[seq as usize % SAMPLES] = (seq, board_time_us);
        if let Some((k, named, us)) = self.applied {
            if k != self.reported {
                self.reported = k;
                self.periods.push(seq.wrapping_sub(named));
                self.us.push(us);
            }
        }
    }

    /// Host bytes the board received at `now_us` (board clock), whose
    /// COMMANDs it applies at once (when `streaming`).
    pub fn on_host_bytes(&mut self, bytes: &[u8], now_us: u32, streaming: bool) {
        for &b in bytes {
            let Some(Ok(Frame::Command(c))) = self.decoder.push(b) else {
                continue;
            };
            let (seq, at) = self.samples[c.last_sample_seq as usize % SAMPLES];
            if streaming && seq == c.last_sample_seq {
                self.applied = Some((c.seq, seq, now_us.wrapping_sub(at)));
            } else if streaming {
                self.applied = None; // names a SAMPLE the board no longer knows
            }
        }
    }

    /// `{"commands":N,"periods":{"p50":..,"p99":..,"max":..},"us":{..},
    /// "board_ticks":T,"missed_periods":M}`: `ticks` served, `missed` timer
    /// periods skipped (a board clock that counts ticks lost them: its drift
    /// against the host's).
    pub fn summary_json(&self, ticks: u64, missed: u64) -> String {
        let q = |v: &[u32]| {
            let mut v = v.to_vec();
            v.sort_unstable();
            let at = |p: f64| {
                v.get(((v.len() as f64 - 1.0) * p).round() as usize)
                    .copied()
                    .unwrap_or(0)
            };
            format!(
                "{{\"p50\":{},\"p99\":{},\"max\":{}}}",
                at(0.5),
                at(0.99),
                v.last().copied().unwrap_or(0)
            )
        };
        format!(
            "{{\"commands\":{},\"periods\":{},\"us\":{},\"board_ticks\":{ticks},\"missed_periods\":{missed}}}",
            self.periods.len(),
            q(&self.periods),
            q(&self.us)
        )
    }
}

/// The board's microsecond clock, as its timer counts: from `offset_us` at
/// the start, running `drift_ppm` fast (negative: slow) against the host's
/// CLOCK_MONOTONIC, wrapping at 2³² µs (71.6 min) as the protocol's clock
/// does. It counts on while the simulated board stalls or skips periods on
/// a busy machine, as a hardware timer does.
#[derive(Debug, Clone, Copy)]
pub struct BoardClock {
    start_ns: i64,
    offset_us: u32,
    rate: f64,
}

impl BoardClock {
    /// The largest drift taken, ppm: a crystal is within ±100, a board's RC
    /// oscillator within ±1 %; more is a typo.
    pub const MAX_DRIFT_PPM: f64 = 10_000.0;

    /// A clock that reads `offset_us` at host time `start_ns`, `drift_ppm`
    /// within ±[`Self::MAX_DRIFT_PPM`] (beyond, a rate near or below zero
    /// would freeze the clock: a caller's bug).
    pub fn new(start_ns: i64, offset_us: u32, drift_ppm: f64) -> Self {
        assert!(
            drift_ppm.abs() <= Self::MAX_DRIFT_PPM,
            "board clock drift {drift_ppm} ppm beyond ±{} ppm",
            Self::MAX_DRIFT_PPM
        );
        BoardClock {
            start_ns,
            offset_us,
            rate: 1.0 + drift_ppm * 1e-6,
        }
    }

    /// The board's time at host time `now_ns` (never before the start).
    pub fn at(&self, now_ns: i64) -> u32 {
        let elapsed_us = ((now_ns - self.start_ns).max(0) as f64 * self.rate / 1000.0) as u64;
        self.offset_us.wrapping_add(elapsed_us as u32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bursts_are_delayed_in_order_within_the_jitter() {
        let mut d = DelayLine::new(3000, 500, 1);
        let mut last = i64::MIN;
        for i in 0..100i64 {
            d.push(i * 1_000_000, &[i as u8]);
        }
        let mut out = Vec::new();
        let mut seen = 0;
        while let Some(due) = d.next_due() {
            assert!(due >= last, "in order");
            last = due;
            let i = i64::from(seen as u8);
            assert!(due >= i * 1_000_000 + 3_000_000, "{due}");
            d.take_due(due, &mut out);
            seen = out.len();
        }
        assert_eq!(out, (0..100).map(|i| i as u8).collect::<Vec<_>>());
    }

    #[test]
    fn the_board_clock_counts_from_its_offset_at_its_rate_and_wraps() {
        let start = 5_000_000_000;
        let exact = BoardClock::new(start, 7, 0.0);
        assert_eq!(exact.at(start), 7);
        assert_eq!(exact.at(start + 1_000_000), 1_007);
        assert_eq!(exact.at(start - 1_000_000), 7, "never before the start");
        let fast = BoardClock::new(start, 0, 100.0);
        assert_eq!(
            fast.at(start + 10_000_000_000),
            10_001_000,
            "100 ppm of 10 s"
        );
        let slow = BoardClock::new(start, 0, -250.0);
        assert_eq!(slow.at(start + 4_000_000_000), 3_999_000);
        let near_wrap = BoardClock::new(start, u32::MAX - 499, 0.0);
        assert_eq!(near_wrap.at(start + 500_000), 0, "2^32 wraps to 0");
        assert_eq!(near_wrap.at(start + 1_500_000), 1_000);
    }
}
