//! [`ReplayOperator`]: the recorded requests, each handed to the loop at the
//! cycle it was applied at. Requests arriving live on `<prefix>/control`
//! during a replay are refused: a replay's inputs are the recording's. The
//! replay's own stop signal (Ctrl-C) still stops it.

use super::recording::RecordedRequest;
use daemon::bus::RingControl;
use daemon::run::requests::{signal_request, Operator, RequestSource, StopLevel, StopSignal};
use ipc::{ControlRequest, ControlResponse, Mode, RejectReason};

pub struct ReplayOperator<'a> {
    recorded: &'a [RecordedRequest],
    next: usize,
    live: Option<RingControl>,
    stop: &'a StopSignal,
    seen: StopLevel,
    interrupted_at: Option<u64>,
}

impl<'a> ReplayOperator<'a> {
    /// The recorded requests (in cycle order), the replay's control ring (its
    /// requests are refused) and its stop signal.
    pub fn new(
        recorded: &'a [RecordedRequest],
        live: Option<RingControl>,
        stop: &'a StopSignal,
    ) -> Self {
        ReplayOperator {
            recorded,
            next: 0,
            live,
            stop,
            seen: StopLevel::None,
            interrupted_at: None,
        }
    }

    /// The cycle at which the replay's own stop signal (Ctrl-C, SIGTERM)
    /// first reached the loop: from it on the replay no longer follows the
    /// recording.
    pub fn interrupted_at(&self) -> Option<u64> {
        self.interrupted_at
    }
}

impl Operator for ReplayOperator<'_> {
    fn requests(
        &mut self,
        cycle: u64,
        take: &mut dyn FnMut(&ControlRequest, RequestSource) -> ControlResponse,
    ) {
        while let Some(r) = self.recorded.get(self.next).filter(|r| r.cycle <= cycle) {
            take(&r.request, r.source);
            self.next += 1;
        }
        let level = self.stop.level();
        if level > self.seen {
            self.seen = level;
            self.interrupted_at.get_or_insert(cycle);
            if let Some(request) = signal_request(level) {
                take(&request, RequestSource::Signal);
            }
        }
        // The answer's mode and gains are not the replay's (an operator does
        // not see the controller): the rejection is what matters.
        if let Some(live) = &mut self.live {
            live.poll(&mut |r| {
                ControlResponse::rejected(r.id, RejectReason::WrongMode, Mode::Running, [0.0; 3])
            });
        }
    }
}
