//! Control latency and the board's clock, measured by the host from the
//! frames as they are decoded (docs/protocol.md, "Round trip"; docs/
//! operating.md, "Control latency").
//!
//! - **Periods**: COMMAND k carries `last_sample_seq` s, the SAMPLE it was
//!   computed from; the first SAMPLE n whose `last_command_seq` is k says the
//!   board has applied it. The latency is `n − s` board periods (1 is the
//!   least: a DS1103 that reads and writes in one cycle would be 1).
//! - **µs** (protocol 1.1): SAMPLE_TIMED n also carries the board time at
//!   which k was applied; minus the board time of SAMPLE s, that is the
//!   time from the ADC sampling instant to the PWM update, on the board's
//!   clock (no clock offset enters).
//! - **The board clock**: `host receive time − board time` of every SAMPLE
//!   is the clock offset plus that SAMPLE's transit and waiting; its minimum
//!   over a second is the offset plus the link's least delay. A running
//!   least-squares line through the per-second minima gives the offset
//!   (at the newest second) and the drift (its slope, ppm).
//!
//! Fixed-size tables, no allocation: it runs in the loop's `read()`.

/// Commands remembered for matching (wrapping by seq): a command whose
/// report comes more than this many commands later is not measured.
const TABLE: usize = 256;

/// SAMPLEs per window of the clock estimator's minimum filter (1 s).
pub const CLOCK_WINDOW: u32 = 1000;

/// The newest control-latency figure and the board-clock estimate, as
/// [`LinkHealth::latency`](crate::LinkHealth::latency) reports them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ControlLatency {
    /// Commands measured since the link opened (a reader sees a new figure
    /// when this grows).
    pub count: u64,
    /// Board periods from the SAMPLE the newest measured command was
    /// computed from to the first SAMPLE reporting it applied (0: none yet).
    pub periods: u32,
    /// The same on the board's clock, µs: `None` before the first, or from a
    /// protocol 1.0 board (which does not say when it applied a command).
    pub us: Option<u32>,
    /// Host clock minus board clock, µs, the link's least delay included
    /// (`None` until a window of [`CLOCK_WINDOW`] SAMPLEs has been seen).
    pub clock_offset_us: Option<i64>,
    /// How fast the board's clock gains on the host's, parts per billion
    /// (`None` until two windows): +1000 is a board clock 1 ppm fast.
    pub clock_drift_ppb: Option<i64>,
}

/// What the tracker remembers of one COMMAND.
#[derive(Debug, Clone, Copy, Default)]
struct Sent {
    seq: u32,
    sample_seq: u32,
    sample_time_us: u32,
}

/// Matches COMMANDs with the SAMPLEs that report them, and estimates the
/// board's clock. Feed it every COMMAND sent and every SAMPLE decoded.
#[derive(Debug, Clone)]
pub struct LatencyTracker {
    sent: [Sent; TABLE],
    /// Newest SAMPLE seen: (seq, board time).
    newest: Option<(u32, u32)>,
    /// `last_command_seq` of the previous SAMPLE.
    last_reported: u32,
    figure: ControlLatency,
    clock: ClockEstimator,
}

impl Default for LatencyTracker {
    fn default() -> Self {
        LatencyTracker::new()
    }
}

impl LatencyTracker {
    /// Nothing seen.
    pub fn new() -> Self {
        LatencyTracker {
            sent: [Sent::default(); TABLE],
            newest: None,
            last_reported: 0,
            figure: ControlLatency::default(),
            clock: ClockEstimator::new(CLOCK_WINDOW),
        }
    }

    /// A new session (the board reset, or the link was reopened): forget
    /// the commands and the board clock; the count goes on.
    pub fn reset_session(&mut self) {
        let count = self.figure.count;
        *self = LatencyTracker::new();
        self.figure.count = count;
    }

    /// COMMAND `seq` was sent, computed from the newest SAMPLE seen.
    pub fn on_command(&mut self, seq: u32) {
        let Some((sample_seq, sample_time_us)) = self.newest else {
            return;
        };
        self.sent[seq as usize % TABLE] = Sent {
            seq,
            sample_seq,
            sample_time_us,
        };
    }

    /// A SAMPLE (`applied_us`: SAMPLE_TIMED's application time) arrived
    /// at host time `host_us` (`None`: no host clock, no clock estimate).
    pub fn on_sample(
        &mut self,
        seq: u32,
        board_time_us: u32,
        last_command_seq: u32,
        applied_us: Option<u32>,
        host_us: Option<u64>,
    ) {
        self.newest = Some((seq, board_time_us));
        if let Some(host_us) = host_us {
            self.clock.observe(host_us, board_time_us);
            self.figure.clock_offset_us = self.clock.offset_us();
            self.figure.clock_drift_ppb = self.clock.drift_ppb();
        }
        let k = last_command_seq;
        if k == self.last_reported {
            return;
        }
        self.last_reported = k;
        let sent = self.sent[k as usize % TABLE];
        if k == 0 || sent.seq != k {
            return;
        }
        let periods = seq.wrapping_sub(sent.sample_seq);
        if periods == 0 || periods >= 1 << 31 {
            return; // a board that reset, or a reordered stream: no figure
        }
        self.figure.count += 1;
        self.figure.periods = periods;
        // Applied before the sample it answers is not a latency (a board
        // whose clock or stamp is wrong): no µs figure, not 4e9 µs.
        self.figure.us = applied_us
            .map(|a| a.wrapping_sub(sent.sample_time_us))
            .filter(|&us| us < 1 << 31);
    }

    /// The newest figure and the clock estimate.
    pub fn figure(&self) -> ControlLatency {
        self.figure
    }
}

/// A running least-squares line through per-window minima of
/// `host time − board time`: the minimum filter removes the transit and
/// waiting of all but the fastest SAMPLE of each window, the line their
/// slow drift. Board time is unwrapped (its 32 bits wrap every 71.6 min).
#[derive(Debug, Clone)]
pub struct ClockEstimator {
    window: u32,
    /// Board time, unwrapped, µs, of the previous SAMPLE.
    board_us: Option<(u32, i64)>,
    in_window: u32,
    window_min: i64,
    /// Board time of the first window's minimum: the origin of the line.
    origin_us: Option<i64>,
    /// The first window's minimum, subtracted from every y so that the sums
    /// stay small.
    y0: i64,
    /// Least-squares sums over (x = board time − origin, s; y = minimum, µs).
    n: f64,
    sx: f64,
    sy: f64,
    sxx: f64,
    sxy: f64,
    last_min: Option<(f64, i64)>,
    /// The newest minimum's board time, unwrapped, µs.
    min_at_us: i64,
}

impl ClockEstimator {
    /// A minimum over every `window` SAMPLEs.
    pub fn new(window: u32) -> Self {
        ClockEstimator {
            window: window.max(1),
            board_us: None,
            in_window: 0,
            window_min: i64::MAX,
            origin_us: None,
            y0: 0,
            n: 0.0,
            sx: 0.0,
            sy: 0.0,
            sxx: 0.0,
            sxy: 0.0,
            last_min: None,
            min_at_us: 0,
        }
    }

    /// One SAMPLE: received at host time `host_us`, sampled at `board_time_us`.
    pub fn observe(&mut self, host_us: u64, board_time_us: u32) {
        let unwrapped = match self.board_us {
            None => i64::from(board_time_us),
            Some((raw, u)) => u + i64::from(board_time_us.wrapping_sub(raw) as i32),
        };
        self.board_us = Some((board_time_us, unwrapped));
        let d = host_us as i64 - unwrapped;
        if d < self.window_min {
            self.window_min = d;
            self.min_at_us = unwrapped;
        }
        self.in_window += 1;
        if self.in_window < self.window {
            return;
        }
        if self.origin_us.is_none() {
            self.origin_us = Some(self.min_at_us);
            self.y0 = self.window_min;
        }
        let x = (self.min_at_us - self.origin_us.unwrap_or(0)) as f64 * 1e-6;
        let y = (self.window_min - self.y0) as f64;
        self.n += 1.0;
        self.sx += x;
        self.sy += y;
        self.sxx += x * x;
        self.sxy += x * y;
        self.last_min = Some((x, self.window_min));
        self.in_window = 0;
        self.window_min = i64::MAX;
    }

    /// Slope (µs per s = ppm) and intercept (µs, relative to the first
    /// minimum) of the line, with two windows or more.
    fn line(&self) -> Option<(f64, f64)> {
        let det = self.n * self.sxx - self.sx * self.sx;
        if self.n < 2.0 || det <= 0.0 {
            return None;
        }
        let slope = (self.n * self.sxy - self.sx * self.sy) / det;
        let intercept = (self.sy - slope * self.sx) / self.n;
        Some((slope, intercept))
    }

    /// Host clock minus board clock at the newest window, µs (the line's
    /// value there; the window's minimum while there is no line).
    pub fn offset_us(&self) -> Option<i64> {
        let (x, min) = self.last_min?;
        Some(match self.line() {
            Some((slope, intercept)) => self.y0 + (intercept + slope * x).round() as i64,
            None => min,
        })
    }

    /// How fast the board clock gains on the host's, parts per billion: the
    /// line's slope with the sign turned (offset = host − board shrinks when
    /// the board runs fast).
    pub fn drift_ppb(&self) -> Option<i64> {
        self.line()
            .map(|(slope, _)| (-slope * 1000.0).round() as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A board whose commands land `lag` periods after the sample they were
    /// computed from, applied `extra_us` after that sample's tick.
    fn run(lag: u32, extra_us: u32, timed: bool) -> ControlLatency {
        let mut t = LatencyTracker::new();
        let mut applied: Vec<(u32, u32)> = Vec::new(); // (command, applied at)
        let mut cmd = 0;
        for n in 0..200u32 {
            let time = 5_000 + n * 1000;
            // The newest command applied before tick n.
            let last = applied.iter().rfind(|(_, at)| *at <= time).copied();
            let (k, at) = last.unwrap_or((0, 0));
            t.on_sample(n, time, k, timed.then_some(at), None);
            cmd += 1;
            t.on_command(cmd);
            // Computed from sample n: applied extra_us after tick n + lag - 1.
            applied.push((cmd, time + (lag - 1) * 1000 + extra_us));
        }
        t.figure()
    }

    #[test]
    fn periods_and_us_of_a_known_lag() {
        for lag in [1, 2, 4] {
            let f = run(lag, 300, true);
            assert_eq!(f.periods, lag, "lag {lag}");
            assert_eq!(f.us, Some((lag - 1) * 1000 + 300), "lag {lag}");
            assert!(f.count > 150, "{f:?}");
        }
        let f = run(2, 300, false);
        assert_eq!((f.periods, f.us), (2, None), "1.0: periods only");
    }

    #[test]
    fn a_command_the_board_never_names_is_not_measured() {
        let mut t = LatencyTracker::new();
        t.on_sample(10, 10_000, 0, None, None);
        t.on_command(1);
        t.on_sample(11, 11_000, 7, Some(10_500), None); // 7 never sent
        assert_eq!(t.figure().count, 0);
        t.on_sample(12, 12_000, 1, Some(11_200), None);
        let f = t.figure();
        assert_eq!((f.count, f.periods, f.us), (1, 2, Some(1_200)));
        // Reported again: not a new measurement.
        t.on_sample(13, 13_000, 1, Some(11_200), None);
        assert_eq!(t.figure().count, 1);
        t.reset_session();
        assert_eq!(t.figure().count, 1, "the count goes on");
        assert_eq!(t.figure().periods, 0);
    }

    /// Review (2026-12-25): a `last_command_time_us` before the sample it
    /// answered gave a control latency of 4 000 004 785 µs.
    #[test]
    fn an_application_before_its_sample_is_no_latency() {
        let mut t = LatencyTracker::new();
        t.on_sample(10, 10_000, 0, None, None);
        t.on_command(1);
        t.on_sample(11, 11_000, 1, Some(9_000), None);
        let f = t.figure();
        assert_eq!((f.count, f.periods, f.us), (1, 1, None));
    }

    #[test]
    fn board_time_wraps_without_a_jump() {
        let mut t = LatencyTracker::new();
        let start = u32::MAX - 400;
        t.on_sample(0, start, 0, None, None);
        t.on_command(1);
        t.on_sample(
            1,
            start.wrapping_add(1000),
            1,
            Some(start.wrapping_add(700)),
            None,
        );
        assert_eq!(t.figure().us, Some(700));
    }

    proptest! {
        /// A board clock `ppm` fast, starting anywhere in its 32 bits, seen
        /// through transit delays of 30..520 µs except one SAMPLE per window
        /// of 100 with the link's least delay, 20 µs: the offset (host −
        /// board + 20 µs) within 2 µs, the drift within 0.15 ppm after 10 s
        /// (the board's whole µs make a sawtooth of ±0.5 µs on the minima).
        #[test]
        fn the_clock_estimate_finds_offset_and_drift(
            ppm in -50.0f64..50.0,
            start in any::<u32>(),
            delays in proptest::collection::vec(10u64..500, 97),
        ) {
            let mut c = ClockEstimator::new(100);
            let board_at = |i: u64| start as i64 + (i as f64 * 1000.0 * (1.0 + ppm * 1e-6)).round() as i64;
            for i in 0..10_000u64 {
                let host_us = 10_000_000 + i * 1000;
                let delay = if i % 100 == 50 { 0 } else { delays[(i % 97) as usize] };
                c.observe(host_us + 20 + delay, board_at(i) as u32);
            }
            let drift = c.drift_ppb().expect("many windows") as f64 * 1e-3;
            prop_assert!((drift - ppm).abs() < 0.15, "drift {drift} ppm, truth {ppm}");
            // The newest window's minimum: SAMPLE 9950.
            let want = (10_000_000 + 9950 * 1000 + 20) - board_at(9950);
            let got = c.offset_us().expect("an offset");
            prop_assert!((got - want).abs() <= 2, "offset {got}, want {want}");
        }
    }

    #[test]
    fn no_estimate_before_a_window_and_no_drift_before_two() {
        let mut c = ClockEstimator::new(10);
        for i in 0..9u32 {
            c.observe(1_000 + u64::from(i) * 1000, i * 1000);
        }
        assert_eq!((c.offset_us(), c.drift_ppb()), (None, None));
        c.observe(10_000, 9_000);
        assert_eq!((c.offset_us(), c.drift_ppb()), (Some(1_000), None));
        for i in 10..20u32 {
            c.observe(1_000 + u64::from(i) * 1000, i * 1000);
        }
        assert_eq!((c.offset_us(), c.drift_ppb()), (Some(1_000), Some(0)));
    }
}
