//! Link faults in a stream of rdbd's States, and how many cycles rdbd took
//! to command zero PWM after each (the soak's PWM-zero latency).
//!
//! A *link fault* is a stretch of at least [`MIN_FAULT_CYCLES`] consecutive
//! cycles whose `board.read()` brought no fresh sample (`read_outcome` not
//! `Fresh`: nothing new, a timeout, a disconnected port, a reset board),
//! starting while the servo was driving the joints (Approach, Running,
//! Holding, Paused). Its latency is the number of cycles from the last fresh
//! sample to the first cycle whose COMMAND (`cmd_duty`, as sent on the wire)
//! is zero on every joint; from there it must stay zero until a sample
//! comes again (a nonzero command after it is a *relapse*, which fails the
//! fault as a late zero does). Cycles are the loop's executed cycles
//! (`State::cycle`): a machine pause that stopped the loop does not count
//! against it. Shorter stretches (a sample that came a little late, one
//! dropped frame) are no fault: rdbd keeps driving through them by design
//! (`safety.link_stale_ticks`).

use ipc::{Mode, ReadOutcome, State};

/// Cycles without a fresh sample that make a link fault: within this many
/// cycles PWM must be zero (the soak's target is the same number).
pub const MIN_FAULT_CYCLES: u64 = 3;

/// One link fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkFault {
    /// Run of the States.
    pub run_id: u64,
    /// The cycle of the last fresh sample before it.
    pub last_fresh: u64,
    /// Cycles without a fresh sample seen (the whole stretch, unless the
    /// stream was cut first).
    pub stale_cycles: u64,
    /// Cycles from `last_fresh` to the first zero command; `None` if no
    /// command in the stretch was zero.
    pub zero_after: Option<u64>,
    /// A nonzero command came after the zero one, still without a sample.
    pub relapsed: bool,
}

impl LinkFault {
    /// PWM was zero within [`MIN_FAULT_CYCLES`] cycles of the last sample
    /// and stayed zero for the rest of the stretch.
    pub fn zeroed_in_time(&self) -> bool {
        !self.relapsed && self.zero_after.is_some_and(|z| z <= MIN_FAULT_CYCLES)
    }
}

#[derive(Debug, Clone, Copy)]
struct Fresh {
    cycle: u64,
    servo: bool,
}

#[derive(Debug, Clone, Copy)]
struct Open {
    last_fresh: Fresh,
    stale: u64,
    zero_at: Option<u64>,
    relapsed: bool,
}

/// Follows a stream of States (of one or more runs, in order) and collects
/// its link faults. A gap in the stream (a cycle missing, another run)
/// ends a stretch: one that had reached [`MIN_FAULT_CYCLES`] is kept, a
/// shorter one is counted in `cut` (whether it became a fault is unknown).
#[derive(Debug, Default, Clone)]
pub struct LinkFaultTracker {
    last: Option<(u64, u64)>,
    fresh: Option<Fresh>,
    open: Option<Open>,
    /// The faults found so far, in stream order.
    pub faults: Vec<LinkFault>,
    /// Stretches without a sample cut short by a gap in the stream before
    /// they were long enough to tell.
    pub cut: u64,
}

fn servoing(s: &State) -> bool {
    matches!(
        s.mode(),
        Some(Mode::Approach | Mode::Running | Mode::Holding | Mode::Paused)
    )
}

impl LinkFaultTracker {
    /// Takes the next State of the stream.
    pub fn observe(&mut self, s: &State) {
        let continuous = self
            .last
            .is_some_and(|(run, cycle)| run == s.run_id && s.cycle == cycle + 1);
        if !continuous {
            self.close(false);
            self.fresh = None;
        }
        self.last = Some((s.run_id, s.cycle));
        if s.read_outcome == ReadOutcome::Fresh as u8 {
            self.close(true);
            self.fresh = Some(Fresh {
                cycle: s.cycle,
                servo: servoing(s),
            });
            return;
        }
        let Some(fresh) = self.fresh else {
            return; // no sample yet since the stream (re)started
        };
        let open = self.open.get_or_insert(Open {
            last_fresh: fresh,
            stale: 0,
            zero_at: None,
            relapsed: false,
        });
        open.stale += 1;
        if s.cmd_duty == [0; 3] {
            open.zero_at.get_or_insert(s.cycle);
        } else if open.zero_at.is_some() {
            open.relapsed = true;
        }
    }

    /// Ends the stream: a stretch still open is closed as by a gap.
    pub fn finish(&mut self) {
        self.close(false);
        self.fresh = None;
        self.last = None;
    }

    fn close(&mut self, sample_came: bool) {
        let Some(open) = self.open.take() else {
            return;
        };
        if !open.last_fresh.servo {
            return;
        }
        if open.stale >= MIN_FAULT_CYCLES {
            self.faults.push(LinkFault {
                run_id: self.last.map_or(0, |(run, _)| run),
                last_fresh: open.last_fresh.cycle,
                stale_cycles: open.stale,
                zero_after: open.zero_at.map(|z| z - open.last_fresh.cycle),
                relapsed: open.relapsed,
            });
        } else if !sample_came {
            self.cut += 1;
        }
    }

    /// The largest latency among the faults that were zeroed (None: no fault,
    /// or none zeroed).
    pub fn max_zero_after(&self) -> Option<u64> {
        self.faults.iter().filter_map(|f| f.zero_after).max()
    }

    /// The faults whose PWM was not zero within [`MIN_FAULT_CYCLES`].
    pub fn late(&self) -> impl Iterator<Item = &LinkFault> {
        self.faults.iter().filter(|f| !f.zeroed_in_time())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RUN: u64 = 7;

    fn state(cycle: u64, fresh: bool, duty: i16, mode: Mode) -> State {
        State {
            run_id: RUN,
            cycle,
            mode: mode as u8,
            read_outcome: if fresh {
                ReadOutcome::Fresh as u8
            } else {
                ReadOutcome::Nothing as u8
            },
            cmd_duty: [duty, -duty, duty],
            ..State::default()
        }
    }

    /// `pattern`: one char per cycle from `first`: `F` fresh and driving,
    /// `n` no sample and driving, `z` no sample and zero duty.
    fn feed(t: &mut LinkFaultTracker, first: u64, pattern: &str, mode: Mode) {
        for (i, c) in pattern.chars().enumerate() {
            let cycle = first + i as u64;
            let s = match c {
                'F' => state(cycle, true, 500, mode),
                'n' => state(cycle, false, 500, mode),
                'z' => state(cycle, false, 0, mode),
                _ => panic!("pattern char {c:?}"),
            };
            t.observe(&s);
        }
    }

    #[test]
    fn a_stretch_of_three_or_more_is_a_fault_and_its_latency_counts_from_the_last_sample() {
        let mut t = LinkFaultTracker::default();
        // Last sample at 10, zero from 12 (the 2nd cycle without one).
        feed(&mut t, 0, "FFFFFFFFFFFnzzzzFFF", Mode::Running);
        t.finish();
        assert_eq!(
            t.faults,
            [LinkFault {
                run_id: RUN,
                last_fresh: 10,
                stale_cycles: 5,
                zero_after: Some(2),
                relapsed: false,
            }]
        );
        assert_eq!(t.max_zero_after(), Some(2));
        assert_eq!(t.late().count(), 0);
        assert_eq!(t.cut, 0);
    }

    #[test]
    fn short_gaps_are_no_fault_and_a_late_or_missing_zero_is_late() {
        let mut t = LinkFaultTracker::default();
        feed(&mut t, 0, "FFnFnnFF", Mode::Running);
        assert!(t.faults.is_empty(), "{:?}", t.faults);
        // Zero only at the 4th cycle without a sample: too late.
        feed(&mut t, 8, "FnnnzzF", Mode::Running);
        // Never zero over 5 cycles.
        feed(&mut t, 15, "nnnnnF", Mode::Running);
        t.finish();
        assert_eq!(t.faults.len(), 2, "{:?}", t.faults);
        assert_eq!(t.faults[0].zero_after, Some(4));
        assert_eq!(t.faults[1].zero_after, None);
        assert_eq!(t.late().count(), 2);
        assert_eq!(t.max_zero_after(), Some(4));
    }

    #[test]
    fn pwm_that_comes_back_before_a_sample_is_a_relapse() {
        let mut t = LinkFaultTracker::default();
        // Zero in time (after 2 cycles), then driving again without a sample.
        feed(&mut t, 0, "FFnzzznzF", Mode::Running);
        // Zero in time and held: fine.
        feed(&mut t, 9, "nzzzzF", Mode::Running);
        t.finish();
        assert_eq!(t.faults.len(), 2, "{:?}", t.faults);
        assert_eq!(t.faults[0].zero_after, Some(2));
        assert!(t.faults[0].relapsed);
        assert!(!t.faults[0].zeroed_in_time());
        assert!(!t.faults[1].relapsed);
        assert!(t.faults[1].zeroed_in_time());
        assert_eq!(t.late().count(), 1);
    }

    #[test]
    fn one_joint_still_driven_is_not_zero() {
        let mut t = LinkFaultTracker::default();
        feed(&mut t, 0, "FF", Mode::Running);
        for cycle in 2..7 {
            let mut s = state(cycle, false, 0, Mode::Running);
            s.cmd_duty[1] = 120;
            t.observe(&s);
        }
        t.finish();
        assert_eq!(t.faults.len(), 1, "{:?}", t.faults);
        assert_eq!(t.faults[0].zero_after, None);
        assert_eq!(t.late().count(), 1);
    }

    #[test]
    fn stretches_after_a_final_mode_or_before_any_sample_are_ignored() {
        let mut t = LinkFaultTracker::default();
        // Nothing before the first sample; then a stretch after a sample
        // taken while Idle (no servo, duty zero anyway); then one in Running.
        feed(&mut t, 0, "nnnnnFnnnn", Mode::Idle);
        feed(&mut t, 10, "FnnnnF", Mode::Running);
        let mut done = LinkFaultTracker::default();
        feed(&mut done, 0, "FFnnnnnn", Mode::Done);
        t.finish();
        done.finish();
        assert_eq!(t.faults.len(), 1, "the Running one only: {:?}", t.faults);
        assert!(done.faults.is_empty(), "{:?}", done.faults);
    }

    #[test]
    fn a_gap_in_the_stream_cuts_a_short_stretch_and_keeps_a_long_one() {
        let mut t = LinkFaultTracker::default();
        feed(&mut t, 0, "FFn", Mode::Running);
        // Cycles 3..9 missing from the stream: the stretch at 2 is cut.
        feed(&mut t, 10, "FFnnnn", Mode::Running);
        // 16..19 missing: that stretch had 4 cycles, none zero: late.
        feed(&mut t, 20, "nnF", Mode::Running);
        t.finish();
        assert_eq!(t.cut, 1);
        assert_eq!(t.faults.len(), 1, "{:?}", t.faults);
        assert_eq!(t.faults[0].last_fresh, 11);
        assert_eq!(t.faults[0].zero_after, None);
        // The stretch at 20 had no sample since the gap: not counted.
    }

    #[test]
    fn a_new_run_starts_over() {
        let mut t = LinkFaultTracker::default();
        feed(&mut t, 0, "FFnz", Mode::Running);
        let mut next = state(0, false, 0, Mode::Running);
        next.run_id = RUN + 1;
        t.observe(&next);
        assert_eq!(t.cut, 1);
        assert!(t.faults.is_empty());
    }
}
