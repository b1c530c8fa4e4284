//! Sequence numbers: wrapping u32 counters, and how a receiver spots gaps.

/// Half the u32 range: a forward step of this much or more is read as a step
/// backwards (serial links do not reorder, so that means the peer restarted).
const HALF_RANGE: u32 = 1 << 31;

/// What one received sequence number says about the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SeqEvent {
    /// The first number seen (or the first after [`SeqTracker::reset`]).
    First,
    /// Exactly one more than the previous: nothing lost.
    InOrder,
    /// `lost` numbers were skipped since the previous one.
    Gap {
        /// How many sequence numbers are missing.
        lost: u32,
    },
    /// The same number as the previous one.
    Duplicate,
    /// Behind the previous one (by less than half the range): the sender
    /// restarted its counter, e.g. the board reset (a HELLO also says so).
    Backwards,
}

/// Tracks one peer's sequence numbers and reports gaps, wraparound included.
///
/// The board's SAMPLE `seq` advances by one per sample period while it
/// streams; at 1 kHz a u32 wraps after 49.7 days, and `u32::MAX` is followed
/// by 0, which this tracker counts as in order.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeqTracker {
    last: Option<u32>,
    lost: u64,
}

impl SeqTracker {
    /// A tracker that has seen nothing.
    #[must_use]
    pub const fn new() -> Self {
        SeqTracker {
            last: None,
            lost: 0,
        }
    }

    /// Forgets the previous number (e.g. after a HELLO or a START); the
    /// lost count is kept.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Records `seq` and says how it follows the previous one. The tracker
    /// follows the stream in every case, so after `Backwards` the next
    /// `seq + 1` is `InOrder`.
    pub fn observe(&mut self, seq: u32) -> SeqEvent {
        let event = match self.last {
            None => SeqEvent::First,
            Some(last) => match seq.wrapping_sub(last) {
                0 => SeqEvent::Duplicate,
                1 => SeqEvent::InOrder,
                d if d < HALF_RANGE => SeqEvent::Gap { lost: d - 1 },
                _ => SeqEvent::Backwards,
            },
        };
        if let SeqEvent::Gap { lost } = event {
            self.lost += u64::from(lost);
        }
        self.last = Some(seq);
        event
    }

    /// The previous number seen, if any.
    #[must_use]
    pub const fn last(&self) -> Option<u32> {
        self.last
    }

    /// Total numbers skipped over all gaps since [`new`](Self::new).
    #[must_use]
    pub const fn lost(&self) -> u64 {
        self.lost
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_order_gap_duplicate_backwards() {
        let mut t = SeqTracker::new();
        assert_eq!(t.observe(10), SeqEvent::First);
        assert_eq!(t.observe(11), SeqEvent::InOrder);
        assert_eq!(t.observe(11), SeqEvent::Duplicate);
        assert_eq!(t.observe(15), SeqEvent::Gap { lost: 3 });
        assert_eq!(t.observe(2), SeqEvent::Backwards);
        assert_eq!(t.observe(3), SeqEvent::InOrder);
        assert_eq!(t.lost(), 3);
    }

    #[test]
    fn wraparound() {
        let mut t = SeqTracker::new();
        t.observe(u32::MAX - 1);
        assert_eq!(t.observe(u32::MAX), SeqEvent::InOrder);
        assert_eq!(t.observe(0), SeqEvent::InOrder);
        assert_eq!(t.observe(3), SeqEvent::Gap { lost: 2 });
        t.observe(u32::MAX);
        assert_eq!(t.observe(1), SeqEvent::Gap { lost: 1 });
    }
}
