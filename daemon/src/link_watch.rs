//! The link and stall watch every decide phase of the loop shares (the
//! controller's and the calibration's): ticks since the newest sample, and
//! from them a stale link (PWM zero), a lost link (fault) and a stall (the
//! servo was off too long: a late wake-up or a silent link). Pure: it sees
//! only whether each cycle's sample was fresh and the cycle's tick (the
//! deadline index, which skips over missed deadlines).

use crate::config::SafetyConfig;
use crate::controller::ms_ticks;

/// What one cycle's wake-up and sample tell of the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkCheck {
    /// Ticks since the previous cycle: 1, more after a late wake-up.
    pub passed: u64,
    /// Ticks the silence lasted that this cycle's fresh sample ended; 0 when
    /// the sample is not fresh.
    pub silence: u64,
    /// No new sample for `safety.link_stale_ticks`: PWM is zero.
    pub stale: bool,
    /// No new sample for `safety.link_fault_ms`.
    pub lost: bool,
    /// More than `safety.stall_periods` ticks without a command (this
    /// wake-up skipped them) or without a sample (the silence just ended).
    pub stalled: bool,
}

/// Ticks since the newest sample, by the safety limits in ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkWatch {
    stale_ticks: u64,
    fault_ticks: u64,
    stall_ticks: u64,
    /// Ticks since the newest sample.
    silent: u64,
    /// Tick of the previous cycle.
    last_tick: Option<u64>,
}

impl LinkWatch {
    /// The watch of a loop of `period_ns` by `safety`'s limits, the link
    /// silent for no tick yet.
    pub fn new(safety: &SafetyConfig, period_ns: u64) -> LinkWatch {
        LinkWatch {
            stale_ticks: u64::from(safety.link_stale_ticks),
            fault_ticks: u64::from(ms_ticks(safety.link_fault_ms, period_ns)),
            stall_ticks: u64::from(safety.stall_periods),
            silent: 0,
            last_tick: None,
        }
    }

    /// The same watch with the link stale until a first sample comes (far
    /// beyond every limit, and room to count on).
    pub fn stale_until_a_sample(self) -> LinkWatch {
        LinkWatch {
            silent: u64::from(u32::MAX / 2),
            ..self
        }
    }

    /// `safety.link_fault_ms` in ticks.
    pub fn fault_ticks(&self) -> u64 {
        self.fault_ticks
    }

    /// Ticks since the newest sample (as of the last [`update`](Self::update)).
    pub fn silent_ticks(&self) -> u64 {
        self.silent
    }

    /// One cycle at `tick`, its sample `fresh` or not, its wake-up `missed`
    /// deadlines late (0 when the loop does not say: the skipped ticks are
    /// then seen at the next cycle's tick). Seen at once, the cycle that
    /// ends a stall is already a stalled one: its command is the stall's
    /// answer (a re-approach from where the robot is), not the old path's.
    pub fn update(&mut self, fresh: bool, tick: u64, missed: u64) -> LinkCheck {
        let at = tick.saturating_add(missed);
        let passed = self.last_tick.map_or(1, |t| at.saturating_sub(t).max(1));
        self.last_tick = Some(at);
        let silence = if fresh { self.silent } else { 0 };
        self.silent = if fresh {
            0
        } else {
            self.silent.saturating_add(passed)
        };
        LinkCheck {
            passed,
            silence,
            stale: self.silent >= self.stale_ticks,
            lost: self.silent >= self.fault_ticks,
            stalled: (passed - 1).max(silence) > self.stall_ticks,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    /// The shipped limits: stale after 2 ticks, lost after 500 ms, a stall
    /// beyond 50 ticks.
    fn watch(period_ns: u64) -> LinkWatch {
        LinkWatch::new(&Config::default_config().safety, period_ns)
    }

    #[test]
    fn the_limits_are_in_ticks_of_the_loops_period() {
        let safety = Config::default_config().safety;
        assert_eq!((safety.link_stale_ticks, safety.link_fault_ms), (2, 500));
        assert_eq!(safety.stall_periods, 50);
        assert_eq!(watch(1_000_000).fault_ticks(), 500);
        // A 2 ms loop: 500 ms is 250 ticks; 3 ms rounds up (at least as long).
        assert_eq!(watch(2_000_000).fault_ticks(), 250);
        assert_eq!(watch(3_000_000).fault_ticks(), 167);
    }

    #[test]
    fn missing_samples_make_the_link_stale_then_lost_and_a_sample_ends_it() {
        let mut w = watch(1_000_000);
        assert!(!w.update(true, 0, 0).stale);
        // One tick without a sample is not stale yet; the second is.
        assert!(!w.update(false, 1, 0).stale);
        let c = w.update(false, 2, 0);
        assert!(c.stale && !c.lost, "{c:?}");
        for tick in 3..500 {
            assert!(!w.update(false, tick, 0).lost, "{tick}");
        }
        let c = w.update(false, 500, 0);
        assert!(c.stale && c.lost && !c.stalled, "{c:?}");
        assert_eq!(w.silent_ticks(), 500);
        // The sample that ends it tells how long the silence was: a stall.
        let c = w.update(true, 501, 0);
        assert_eq!(c.silence, 500);
        assert!(!c.stale && !c.lost && c.stalled, "{c:?}");
        assert_eq!(w.silent_ticks(), 0);
    }

    #[test]
    fn a_late_wake_up_counts_the_ticks_it_skipped() {
        let mut w = watch(1_000_000);
        w.update(true, 0, 0);
        // 50 ticks skipped is the limit, not beyond it.
        let c = w.update(true, 51, 0);
        assert_eq!((c.passed, c.silence), (51, 0));
        assert!(!c.stalled && !c.stale, "{c:?}");
        let c = w.update(true, 103, 0);
        assert!(c.stalled && !c.stale, "{c:?}");
        // Without a sample the skipped ticks are silent ones too.
        let c = w.update(false, 700, 0);
        assert!(c.stale && c.lost && c.stalled, "{c:?}");
        // A tick that does not advance counts as one.
        assert_eq!(w.update(false, 700, 0).passed, 1);
        assert_eq!(w.silent_ticks(), 598);
    }

    /// Review (2026-12-25): after a 2 s stop of the host the wake-up that
    /// ended it still sent the old path's P output; told how late it woke,
    /// the watch says stalled on that cycle, and the next is a normal one.
    #[test]
    fn a_late_wake_up_told_its_missed_deadlines_is_a_stall_at_once() {
        let mut w = watch(1_000_000);
        w.update(true, 0, 0);
        let c = w.update(true, 1, 2005);
        assert_eq!(c.passed, 2006);
        assert!(c.stalled && !c.stale, "{c:?}");
        // The next deadline is tick 2007: one tick on, nothing skipped twice.
        let c = w.update(true, 2007, 0);
        assert_eq!(c.passed, 1);
        assert!(!c.stalled, "{c:?}");
        // Within the limit it is no stall, as before.
        let c = w.update(true, 2008, 50);
        assert!(!c.stalled && c.passed == 51, "{c:?}");
    }

    #[test]
    fn stale_until_a_sample_comes() {
        let mut w = watch(1_000_000).stale_until_a_sample();
        let c = w.update(false, 0, 0);
        assert!(c.stale && c.lost, "{c:?}");
        let c = w.update(true, 1, 0);
        assert!(!c.stale && !c.lost, "{c:?}");
        assert_eq!(c.silence, u64::from(u32::MAX / 2) + 1);
        // And from then on as any other watch.
        assert!(!w.update(false, 2, 0).stale);
        assert!(w.update(false, 3, 0).stale);
    }
}
