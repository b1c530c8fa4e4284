//! Pacing the loop on absolute deadlines, the overrun policy, and fixed-size
//! latency histograms (no allocation after construction).

use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};

/// A monotonic clock the loop can sleep on. Injected, so tests can stall time.
pub trait Clock {
    /// Monotonic time, ns.
    fn now_ns(&mut self) -> u64;
    /// Sleeps until `deadline_ns` (absolute); returns at once if it has passed.
    fn sleep_until_ns(&mut self, deadline_ns: u64);
}

/// CLOCK_MONOTONIC with `clock_nanosleep(TIMER_ABSTIME)`: relative sleeps drift
/// (a 1 ms `thread::sleep` loop runs at ~830 Hz here), absolute deadlines hold
/// 1000.00 Hz.
#[derive(Debug, Default, Clone, Copy)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&mut self) -> u64 {
        let t =
            clock_gettime(ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC is always available");
        t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
    }

    fn sleep_until_ns(&mut self, deadline_ns: u64) {
        let ts = nix::sys::time::TimeSpec::new(
            (deadline_ns / 1_000_000_000) as i64,
            (deadline_ns % 1_000_000_000) as i64,
        );
        // EINTR (a signal) just wakes us early; the pacer then sees a negative
        // latency and sleeps again.
        while clock_nanosleep(
            ClockId::CLOCK_MONOTONIC,
            ClockNanosleepFlags::TIMER_ABSTIME,
            &ts,
        )
        .is_err()
        {
            if self.now_ns() >= deadline_ns {
                break;
            }
        }
    }
}

/// A clock that only moves when slept on: batch runs as fast as the CPU goes,
/// with simulated time exact to the nanosecond. Stalls can be injected to test
/// the overrun policy (a hypervisor pause, say).
#[derive(Debug, Clone, Default)]
pub struct SimulatedClock {
    pub now: u64,
    /// (at_ns, stall_ns): the first sleep that reaches `at_ns` oversleeps by `stall_ns`.
    pub stalls: Vec<(u64, u64)>,
}

impl Clock for SimulatedClock {
    fn now_ns(&mut self) -> u64 {
        self.now
    }

    fn sleep_until_ns(&mut self, deadline: u64) {
        self.now = self.now.max(deadline);
        if let Some(i) = self.stalls.iter().position(|&(at, _)| self.now >= at) {
            self.now += self.stalls.remove(i).1;
        }
    }
}

/// What one wake-up found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// When the cycle was due (ns).
    pub deadline_ns: u64,
    /// When it woke (ns).
    pub now_ns: u64,
    /// now − deadline (ns).
    pub latency_ns: u64,
    /// Periods that passed unserved before this wake-up and are skipped.
    pub missed: u64,
}

/// Absolute-deadline pacing with the overrun policy: a late wake-up counts the
/// periods it missed and moves the next deadline to the next future grid point,
/// so a 187 ms hypervisor pause costs 187 missed ticks and no burst of
/// catch-up cycles.
#[derive(Debug, Clone)]
pub struct Pacer {
    period_ns: u64,
    next_ns: u64,
    missed_total: u64,
    executed: u64,
    consecutive_overruns: u32,
}

/// The loop periods a [`Pacer`] paces, ns: 1 µs to 1 s. rdbd's own is
/// `run::PERIOD_NS` (1 ms); one read from a file (a recording's plan) is
/// checked with [`check_period_ns`] first: 0 divides by zero in
/// [`Pacer::wait`], and a huge one overflows the deadlines.
pub const PERIOD_RANGE_NS: std::ops::RangeInclusive<u64> = 1_000..=1_000_000_000;

/// A period in seconds. Division, so that 1 ms is exactly the f64 `0.001`
/// (what a recording made with a constant 1 ms replays against, bit for bit).
pub fn period_s(period_ns: u64) -> f64 {
    period_ns as f64 / 1e9
}

/// Whether `period_ns` is one a [`Pacer`] can keep; the error says why not.
pub fn check_period_ns(period_ns: u64) -> Result<(), String> {
    if PERIOD_RANGE_NS.contains(&period_ns) {
        return Ok(());
    }
    Err(format!(
        "period_ns = {period_ns} is not a loop period (the loop paces {}..={} ns; rdbd runs at 1000000)",
        PERIOD_RANGE_NS.start(),
        PERIOD_RANGE_NS.end()
    ))
}

impl Pacer {
    /// The first deadline is one period after `start_ns`; `period_ns` is
    /// within [`PERIOD_RANGE_NS`].
    pub fn new(period_ns: u64, start_ns: u64) -> Pacer {
        debug_assert!(check_period_ns(period_ns).is_ok(), "period {period_ns} ns");
        Pacer {
            period_ns,
            next_ns: start_ns + period_ns,
            missed_total: 0,
            executed: 0,
            consecutive_overruns: 0,
        }
    }

    /// Sleeps until the next deadline and accounts for it.
    pub fn wait(&mut self, clock: &mut impl Clock) -> Wake {
        let deadline = self.next_ns;
        let mut now = clock.now_ns();
        while now < deadline {
            clock.sleep_until_ns(deadline);
            now = clock.now_ns();
        }
        let latency = now - deadline;
        let missed = latency / self.period_ns;
        self.next_ns = deadline + (missed + 1) * self.period_ns;
        self.missed_total += missed;
        self.executed += 1;
        if missed > 0 {
            self.consecutive_overruns += 1;
        } else {
            self.consecutive_overruns = 0;
        }
        Wake {
            deadline_ns: deadline,
            now_ns: now,
            latency_ns: latency,
            missed,
        }
    }

    pub fn missed_total(&self) -> u64 {
        self.missed_total
    }

    pub fn executed(&self) -> u64 {
        self.executed
    }

    /// Wake-ups in a row that each found at least one period missed.
    pub fn consecutive_overruns(&self) -> u32 {
        self.consecutive_overruns
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }
}

/// Wake-ups and phases this long or longer share the last bucket of
/// [`Histogram::buckets_us`] (a pause of the whole machine, not a latency).
const OVERFLOW_NS: u64 = 10_000_000;

/// Longest duration kept exactly (to 3 significant digits); longer ones are
/// recorded as this (the exact maximum is kept beside).
const HIGHEST_NS: u64 = 10_000_000_000;

/// A latency distribution in fixed memory (an HDR histogram: 3 significant
/// digits from 1 ns to 10 s), recorded without allocating.
#[derive(Clone)]
pub struct Histogram {
    h: hdrhistogram::Histogram<u32>,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram {
            h: hdrhistogram::Histogram::new_with_bounds(1, HIGHEST_NS, 3)
                .expect("1 ns .. 10 s at 3 digits is a valid HDR range"),
            max_ns: 0,
        }
    }
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Histogram(n={}, p50={}ns, p99={}ns, max={}ns)",
            self.count(),
            self.percentile_ns(0.5),
            self.percentile_ns(0.99),
            self.max_ns
        )
    }
}

impl Histogram {
    /// Records one duration. O(1); never allocates (the range is fixed).
    pub fn record(&mut self, ns: u64) {
        self.h.saturating_record(ns.max(1));
        self.max_ns = self.max_ns.max(ns);
    }

    pub fn count(&self) -> u64 {
        self.h.len()
    }

    /// The longest duration recorded, exact.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    pub fn mean_ns(&self) -> f64 {
        self.h.mean()
    }

    /// The distribution in 1 µs buckets as (lower edge µs, count), ascending,
    /// non-empty ones only; the last bucket, 10 000 µs, holds every sample of
    /// 10 ms or more. The run report carries it so runs can be pooled and
    /// plotted (`make bench` pools rounds).
    pub fn buckets_us(&self) -> Vec<(u64, u64)> {
        let mut out: Vec<(u64, u64)> = Vec::new();
        for v in self.h.iter_recorded() {
            let us =
                (self.h.lowest_equivalent(v.value_iterated_to()) / 1000).min(OVERFLOW_NS / 1000);
            let n = u64::from(v.count_at_value());
            match out.last_mut() {
                Some((last, count)) if *last == us => *count += n,
                _ => out.push((us, n)),
            }
        }
        out
    }

    /// The duration at quantile `q` (ns), to 3 significant digits; the exact
    /// maximum for `q = 1`.
    pub fn percentile_ns(&self, q: f64) -> u64 {
        if self.count() == 0 {
            return 0;
        }
        if q >= 1.0 {
            return self.max_ns;
        }
        self.h.value_at_quantile(q).min(self.max_ns)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Issue 18: a recording's plan of `period_ns = 0` divided by zero in
    /// `Pacer::wait`; such a period is refused where it is read.
    #[test]
    fn periods_the_pacer_cannot_keep_are_refused_naming_the_field() {
        assert_eq!(check_period_ns(crate::run::PERIOD_NS), Ok(()));
        assert_eq!(check_period_ns(1_000), Ok(()));
        for bad in [0, 999, 1_000_000_001, u64::MAX] {
            let e = check_period_ns(bad).unwrap_err();
            assert!(
                e.starts_with(&format!("period_ns = {bad} is not a loop period")),
                "{e}"
            );
        }
    }

    /// The loop's 1 ms in seconds is the constant recordings were made
    /// with (`0.001`), bit for bit, so a replay stays exact.
    #[test]
    fn one_millisecond_is_exactly_the_f64_of_a_thousandth() {
        assert_eq!(
            period_s(crate::run::PERIOD_NS).to_bits(),
            0.001f64.to_bits()
        );
        assert_eq!(period_s(2_000_000), 0.002);
    }

    #[test]
    fn a_187_ms_stall_counts_missed_ticks_and_fires_no_burst() {
        let mut clock = SimulatedClock {
            now: 0,
            stalls: vec![(500_000_000, 187_000_000)],
        };
        let mut pacer = Pacer::new(1_000_000, 0);
        let mut wakes = Vec::new();
        while clock.now < 2_000_000_000 {
            wakes.push(pacer.wait(&mut clock));
        }
        let late: Vec<&Wake> = wakes.iter().filter(|w| w.missed > 0).collect();
        assert_eq!(late.len(), 1, "one late wake-up, not a burst");
        assert_eq!(late[0].missed, 187);
        // After the stall the cycles are one period apart again: no catch-up.
        let i = wakes.iter().position(|w| w.missed > 0).unwrap();
        for w in wakes[i..].windows(2) {
            assert_eq!(w[1].now_ns - w[0].now_ns, 1_000_000);
        }
        // Executed + missed = elapsed periods.
        let elapsed = wakes.last().unwrap().deadline_ns / 1_000_000;
        assert_eq!(pacer.executed() + pacer.missed_total(), elapsed);
        assert_eq!(pacer.consecutive_overruns(), 0);
    }

    #[test]
    fn work_longer_than_the_period_overruns_every_cycle_and_is_counted() {
        let mut clock = SimulatedClock {
            now: 0,
            stalls: vec![],
        };
        let mut pacer = Pacer::new(1_000_000, 0);
        for _ in 0..10 {
            pacer.wait(&mut clock);
            clock.now += 2_500_000; // the cycle's work takes 2.5 periods
        }
        assert!(
            pacer.consecutive_overruns() >= 9,
            "{}",
            pacer.consecutive_overruns()
        );
        assert!(pacer.missed_total() >= 9);
    }

    #[test]
    fn histogram_percentiles_are_exact_to_three_digits_and_the_maximum_exactly() {
        let mut h = Histogram::default();
        for us in 1..=100u64 {
            h.record(us * 1000 - 500);
        }
        assert_eq!(h.count(), 100);
        let near = |got: u64, want: u64| got.abs_diff(want) * 1000 <= want;
        assert!(near(h.percentile_ns(0.5), 49_500), "{h:?}");
        assert!(near(h.percentile_ns(0.99), 98_500), "{h:?}");
        h.record(50_000_000);
        assert_eq!(h.percentile_ns(1.0), 50_000_000);
        assert_eq!(h.max_ns(), 50_000_000);
        // Beyond the range: counted, clamped, the maximum still exact.
        h.record(99_000_000_000);
        assert_eq!((h.count(), h.max_ns()), (102, 99_000_000_000));
    }

    #[test]
    fn histogram_buckets_list_the_non_empty_ones_with_their_counts() {
        let mut h = Histogram::default();
        // Values well inside their microsecond: the HDR buckets are 0.1 % wide.
        for ns in [20_100, 20_900, 35_500, 12_000_000, 99_000_000] {
            h.record(ns);
        }
        let buckets = h.buckets_us();
        assert_eq!(buckets, [(20, 2), (35, 1), (10_000, 2)]);
        assert_eq!(buckets.iter().map(|b| b.1).sum::<u64>(), h.count());
    }

    #[test]
    fn recording_allocates_nothing() {
        let mut h = Histogram::default();
        let info = allocation_counter::measure(|| {
            for ns in (0..100_000u64).map(|i| i * 7919 % 20_000_000) {
                h.record(ns);
            }
        });
        assert_eq!(info.count_total, 0);
    }

    #[test]
    fn monotonic_clock_sleeps_to_an_absolute_deadline() {
        let mut c = MonotonicClock;
        let t0 = c.now_ns();
        c.sleep_until_ns(t0 + 2_000_000);
        assert!(c.now_ns() >= t0 + 2_000_000);
        // A deadline in the past returns at once; 50 ms leaves room for a
        // slow VM, a hang does not fit.
        let before = c.now_ns();
        c.sleep_until_ns(t0);
        let took = c.now_ns() - before;
        assert!(took < 50_000_000, "a past deadline slept {took} ns");
    }
}
