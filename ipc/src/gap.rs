//! Readers count their own losses from the cycle index.

/// What one state sample means for a reader following a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Observation {
    /// The first sample seen, or the first of a new run (`run_id` changed or
    /// the cycle index went backwards).
    NewRun,
    /// The next cycle, as expected.
    Next,
    /// Cycles `first..first + count` were not received.
    Gap {
        /// First missing cycle.
        first: u64,
        /// How many are missing.
        count: u64,
    },
    /// A cycle already seen (history on re-attach): ignore it.
    Duplicate,
}

/// Tracks `(run_id, cycle)` of a state stream and classifies each sample.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GapTracker {
    last: Option<(u64, u64)>,
    /// Cycles missed in the current run.
    pub lost: u64,
    /// Gaps seen in the current run.
    pub gaps: u64,
    /// Samples received in the current run.
    pub received: u64,
}

impl GapTracker {
    /// Classifies the sample `(run_id, cycle)` and updates the counters.
    pub fn observe(&mut self, run_id: u64, cycle: u64) -> Observation {
        match self.last {
            Some((r, c)) if r == run_id && cycle > c => {
                self.last = Some((run_id, cycle));
                self.received += 1;
                if cycle == c + 1 {
                    Observation::Next
                } else {
                    let count = cycle - c - 1;
                    self.lost += count;
                    self.gaps += 1;
                    Observation::Gap {
                        first: c + 1,
                        count,
                    }
                }
            }
            Some((r, c)) if r == run_id && cycle == c => Observation::Duplicate,
            _ => {
                self.last = Some((run_id, cycle));
                self.lost = 0;
                self.gaps = 0;
                self.received = 1;
                Observation::NewRun
            }
        }
    }

    /// Forgets the stream (the next sample is `NewRun`).
    pub fn reset(&mut self) {
        *self = GapTracker::default();
    }

    /// `(run_id, cycle)` of the last sample.
    pub fn last(&self) -> Option<(u64, u64)> {
        self.last
    }
}
