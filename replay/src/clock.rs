//! [`ReplayClock`]: virtual time that wakes the loop where the recorded loop
//! woke, so the pacer counts the same missed periods at the same cycles, and
//! that (optionally) keeps pace with real time at a chosen speed.

use daemon::run::requests::{StopLevel, StopSignal};
use daemon::timing::{Clock, MonotonicClock};

/// How fast a replay goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// `speed` times real time (1: as recorded).
    Times(f64),
    /// As fast as the machine goes.
    Max,
}

impl std::str::FromStr for Speed {
    type Err = String;
    fn from_str(s: &str) -> Result<Speed, String> {
        if s == "max" {
            return Ok(Speed::Max);
        }
        match s.parse::<f64>() {
            Ok(x) if x > 0.0 && x.is_finite() => Ok(Speed::Times(x)),
            _ => Err(format!(
                "{s:?}: a positive factor of real time (1, 10, 0.5) or `max`"
            )),
        }
    }
}

impl std::fmt::Display for Speed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Speed::Times(x) => write!(f, "{x}"),
            Speed::Max => f.write_str("max"),
        }
    }
}

/// How far ahead of real time a paced replay may run before it sleeps.
const BURST_NS: u64 = 1_000_000;

/// The longest single sleep of a paced replay: a slow one (`--speed
/// 0.001` sleeps a second per cycle) still sees Ctrl-C within this.
const SLEEP_SLICE_NS: u64 = 50_000_000;

/// Virtual time on the recorded grid.
///
/// Each sleep is one wake-up of the loop: the `i`-th returns when the `i`-th
/// recorded cycle woke, its deadline (`t_run_ns`) plus its wake latency, so
/// `Pacer::wait` sees exactly the recorded missed periods (a 187 ms stall
/// comes back as 187 missed). Past the recording it wakes on time.
pub struct ReplayClock<'s> {
    /// When each recorded cycle woke, on the run's clock (0 at the start), ns.
    wakes_at: Vec<u64>,
    wakes: usize,
    now_ns: u64,
    speed: Speed,
    /// Real time when virtual time was 0.
    real_start_ns: Option<u64>,
    real: MonotonicClock,
    /// Once it is raised the replay stops keeping pace: the orderly stop's
    /// cycles run at once instead of at the chosen speed.
    stop: Option<&'s StopSignal>,
}

impl<'s> ReplayClock<'s> {
    /// A clock over the recorded cycles' `(t_run_ns, wake_latency_ns)`.
    pub fn new(cycles: impl Iterator<Item = (u64, u64)>, speed: Speed) -> Self {
        ReplayClock {
            wakes_at: cycles.map(|(t_run, latency)| t_run + latency).collect(),
            wakes: 0,
            now_ns: 0,
            speed,
            real_start_ns: None,
            real: MonotonicClock,
            stop: None,
        }
    }

    /// The same clock, no longer pacing once `stop` is raised (Ctrl-C,
    /// SIGTERM): a stopped replay ends at once at any speed.
    pub fn stopped_by(self, stop: &'s StopSignal) -> ReplayClock<'s> {
        ReplayClock {
            stop: Some(stop),
            ..self
        }
    }

    fn stopping(&self) -> bool {
        self.stop.is_some_and(|s| s.level() != StopLevel::None)
    }

    /// Waits in real time until virtual `t` is due at this speed. Only when
    /// the replay is a millisecond or more ahead: a sleep costs tens of µs of
    /// timer slack, more than a cycle takes at high speed, so the loop runs
    /// in bursts of at most a millisecond.
    fn keep_pace(&mut self, virtual_ns: u64) {
        let Speed::Times(speed) = self.speed else {
            return;
        };
        let start = *self.real_start_ns.get_or_insert_with(|| self.real.now_ns());
        let due = start.saturating_add((virtual_ns as f64 / speed).min(u64::MAX as f64) as u64);
        if due < self.real.now_ns() + BURST_NS {
            return;
        }
        // In slices, so a stop that comes meanwhile is seen.
        while !self.stopping() {
            let now = self.real.now_ns();
            if now >= due {
                break;
            }
            self.real
                .sleep_until_ns(due.min(now.saturating_add(SLEEP_SLICE_NS)));
        }
    }
}

impl Clock for ReplayClock<'_> {
    fn now_ns(&mut self) -> u64 {
        self.now_ns
    }

    fn sleep_until_ns(&mut self, deadline_ns: u64) {
        let recorded = self
            .wakes_at
            .get(self.wakes)
            .copied()
            .unwrap_or(deadline_ns);
        self.wakes += 1;
        self.now_ns = self.now_ns.max(recorded.max(deadline_ns));
        self.keep_pace(self.now_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use daemon::timing::Pacer;

    #[test]
    fn the_pacer_sees_the_recorded_missed_periods_at_the_recorded_cycles() {
        // Deadlines at ticks 1, 2, 3, 4; the fourth woke 187.04 ms late
        // (187 missed), so the next deadline is tick 192.
        let deadlines = [1u64, 2, 3, 4, 192];
        let latency = [20_000, 30_000, 5_000, 187_040_000, 12_000];
        let recorded = deadlines
            .iter()
            .zip(latency)
            .map(|(t, l)| (t * 1_000_000, l));
        let mut clock = ReplayClock::new(recorded, Speed::Max);
        let mut pacer = Pacer::new(1_000_000, 0);
        let wakes: Vec<_> = (0..5).map(|_| pacer.wait(&mut clock)).collect();
        let got: Vec<u64> = wakes.iter().map(|w| w.deadline_ns / 1_000_000).collect();
        assert_eq!(got, deadlines);
        assert_eq!(
            wakes.iter().map(|w| w.missed).collect::<Vec<_>>(),
            [0, 0, 0, 187, 0]
        );
        assert_eq!(
            wakes.iter().map(|w| w.latency_ns).collect::<Vec<_>>(),
            latency
        );
        assert_eq!(pacer.missed_total(), 187);
        // Past the recording: on time.
        let w = pacer.wait(&mut clock);
        assert_eq!((w.missed, w.deadline_ns), (0, 193_000_000));
    }

    #[test]
    fn real_time_pacing_follows_the_speed() {
        let recorded = (1..=20u64).map(|t| (t * 1_000_000, 0));
        let mut clock = ReplayClock::new(recorded, Speed::Times(2.0));
        let mut pacer = Pacer::new(1_000_000, 0);
        let t0 = std::time::Instant::now();
        for _ in 0..20 {
            pacer.wait(&mut clock);
        }
        // 20 ms of recording at 2x: at least 10 ms of real time (an upper
        // bound would fail on this VM's pauses).
        assert!(
            t0.elapsed() >= std::time::Duration::from_millis(9),
            "{:?}",
            t0.elapsed()
        );
    }

    /// Review (2026-12-25): at `--speed 0.001` Ctrl-C took 20 s (the orderly
    /// stop's cycles paced at that speed), at 1e-9 it never stopped.
    #[test]
    fn a_raised_stop_ends_the_pacing_of_a_slow_replay() {
        let (done_tx, done) = std::sync::mpsc::channel();
        let stop: &'static StopSignal = Box::leak(Box::new(StopSignal::new()));
        let waiter = std::thread::spawn(move || {
            let recorded = (1..=100u64).map(|t| (t * 1_000_000, 0));
            // One recorded millisecond is 11.6 days of real time.
            let mut clock = ReplayClock::new(recorded, Speed::Times(1e-9)).stopped_by(stop);
            let mut pacer = Pacer::new(1_000_000, 0);
            for _ in 0..100 {
                pacer.wait(&mut clock);
            }
            done_tx.send(()).unwrap();
        });
        std::thread::sleep(std::time::Duration::from_millis(100));
        stop.raise(StopLevel::Orderly);
        // Generous: this bounds a hang, it does not time the clock.
        let finished = done.recv_timeout(std::time::Duration::from_secs(30));
        assert!(finished.is_ok(), "the paced waits did not see the stop");
        waiter.join().unwrap();
    }

    #[test]
    fn speeds_parse_and_bad_ones_say_what_is_expected() {
        assert_eq!("max".parse::<Speed>(), Ok(Speed::Max));
        assert_eq!("2.5".parse::<Speed>(), Ok(Speed::Times(2.5)));
        for bad in ["0", "-1", "fast", "inf"] {
            let e = bad.parse::<Speed>().unwrap_err();
            assert!(e.contains("max"), "{e}");
        }
    }
}
