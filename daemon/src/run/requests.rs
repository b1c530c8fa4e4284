//! Operator requests as the loop takes them. An [`Operator`] hands the loop
//! the requests due at each cycle: live, the stop signal (Ctrl-C, SIGTERM)
//! and rdb/control ([`LiveOperator`]); in a replay, the recorded ones. The
//! loop applies each to the controller ([`answer`]) and records it as an
//! acknowledgement ([`Ack`]), so that a recording holds every input that
//! steered the run.

use crate::controller::{Controller, Rejected, Request};
use ipc::{ControlKind, ControlRequest, ControlResponse, Event, EventKind, RejectReason};
use std::sync::atomic::{AtomicU32, AtomicU8, Ordering};

/// How hard the process has been asked to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum StopLevel {
    /// Keep running.
    None = 0,
    /// Orderly stop: PWM zero, magnets by policy, report written.
    Orderly = 1,
    /// Stop at once (e-stop).
    Now = 2,
}

/// E-stop signals ([`ipc::ESTOP_SIGNAL`]) this process has received,
/// counted by their handler ([`install_estop_signal`]).
static ESTOP_SIGNALS: AtomicU32 = AtomicU32::new(0);

/// The stop signal, set from a signal handler (or a test) and read by the
/// loop once per cycle, passed in like the loop's other inputs. One global
/// stands behind it: the count of e-stop signals the process received
/// ([`ESTOP_SIGNALS`], the only thing a handler may safely touch); one that
/// arrived after this stop signal was made raises it to [`StopLevel::Now`]
/// (so each run of a grid has its own).
#[derive(Debug)]
pub struct StopSignal {
    level: AtomicU8,
    estops_before: u32,
}

impl Default for StopSignal {
    fn default() -> Self {
        StopSignal::new()
    }
}

impl StopSignal {
    /// No stop asked.
    pub fn new() -> StopSignal {
        StopSignal {
            level: AtomicU8::new(0),
            estops_before: ESTOP_SIGNALS.load(Ordering::SeqCst),
        }
    }

    /// Raises the level to `level` (never lowers it).
    pub fn raise(&self, level: StopLevel) {
        self.level.fetch_max(level as u8, Ordering::SeqCst);
    }

    /// The current level.
    pub fn level(&self) -> StopLevel {
        if ESTOP_SIGNALS.load(Ordering::Relaxed) != self.estops_before {
            return StopLevel::Now;
        }
        match self.level.load(Ordering::Relaxed) {
            0 => StopLevel::None,
            1 => StopLevel::Orderly,
            _ => StopLevel::Now,
        }
    }
}

extern "C" fn on_estop_signal(_: nix::libc::c_int) {
    // Async-signal-safe: one atomic add.
    ESTOP_SIGNALS.fetch_add(1, Ordering::SeqCst);
}

/// Makes [`ipc::ESTOP_SIGNAL`] (SIGUSR1) an e-stop of every [`StopSignal`]
/// made before it arrives: the e-stop that no number of `<prefix>/control`
/// clients can lock out (rdb-mon sends it when control is full or silent;
/// `kill -USR1 <rdbd pid>` by hand). The loop takes it as the stop signal's
/// e-stop, recorded like one. Without it SIGUSR1 would end the process.
pub fn install_estop_signal() -> nix::Result<()> {
    use nix::sys::signal::{sigaction, SaFlags, SigAction, SigHandler, SigSet};
    let action = SigAction::new(
        SigHandler::Handler(on_estop_signal),
        SaFlags::SA_RESTART,
        SigSet::empty(),
    );
    // SAFETY: the handler does one atomic add: async-signal-safe.
    unsafe { sigaction(ipc::ESTOP_SIGNAL, &action) }.map(|_| ())
}

/// Where the loop's operator requests come from, asked once per cycle.
pub trait Operator {
    /// Hands each request due at `cycle` to `take` with its source, and
    /// delivers the answer `take` returns. Must not block or allocate.
    fn requests(
        &mut self,
        cycle: u64,
        take: &mut dyn FnMut(&ControlRequest, RequestSource) -> ControlResponse,
    );
}

/// A live run's operator: the process's stop signal, when its level rises,
/// then the requests of `<prefix>/control` (none with `--no-ipc`).
pub struct LiveOperator<'a> {
    stop: &'a StopSignal,
    seen: StopLevel,
    control: Option<crate::bus::RingControl>,
}

impl<'a> LiveOperator<'a> {
    /// The stop signal and, if there is shared memory, its control ring.
    pub fn new(stop: &'a StopSignal, control: Option<crate::bus::RingControl>) -> Self {
        LiveOperator {
            stop,
            seen: StopLevel::None,
            control,
        }
    }
}

impl Operator for LiveOperator<'_> {
    fn requests(
        &mut self,
        _cycle: u64,
        take: &mut dyn FnMut(&ControlRequest, RequestSource) -> ControlResponse,
    ) {
        let level = self.stop.level();
        if level > self.seen {
            self.seen = level;
            if let Some(request) = signal_request(level) {
                take(&request, RequestSource::Signal);
            }
        }
        if let Some(control) = &mut self.control {
            control.poll(&mut |r| take(r, RequestSource::Control));
        }
    }
}

/// No requests at all (batch runs, tests).
#[derive(Debug, Default)]
pub struct NoOperator;

impl Operator for NoOperator {
    fn requests(
        &mut self,
        _: u64,
        _: &mut dyn FnMut(&ControlRequest, RequestSource) -> ControlResponse,
    ) {
    }
}

/// Turns a shared-memory control request into a controller request, applies
/// it at `tick`, and says what happened.
pub fn answer(controller: &mut Controller<'_>, r: &ControlRequest, tick: u64) -> ControlResponse {
    let kp = |c: &Controller<'_>| c.kp().map(|k| k as f32);
    let request = match r.kind() {
        Some(ControlKind::Pause) => Ok(Request::Pause),
        Some(ControlKind::Resume) => Ok(Request::Resume),
        Some(ControlKind::Stop) => Ok(Request::Stop),
        Some(ControlKind::EStop) => Ok(Request::EStop),
        Some(ControlKind::SetKp) => match r.joint {
            ipc::JOINT_ALL => Ok(Request::SetKp {
                joint: None,
                kp_per_deg: f64::from(r.value),
            }),
            j if j < 3 => Ok(Request::SetKp {
                joint: Some(usize::from(j)),
                kp_per_deg: f64::from(r.value),
            }),
            _ => Err(RejectReason::BadJoint),
        },
        None => Err(RejectReason::UnknownKind),
    };
    let result = request.and_then(|q| {
        controller.request(q, tick).map_err(|e| match e {
            Rejected::KpOutOfRange => RejectReason::OutOfRange,
            Rejected::NoSuchJoint => RejectReason::BadJoint,
            Rejected::Finished | Rejected::WrongMode => RejectReason::WrongMode,
        })
    });
    match result {
        Ok(()) => ControlResponse::accepted(r.id, controller.mode(), kp(controller)),
        Err(why) => ControlResponse::rejected(r.id, why, controller.mode(), kp(controller)),
    }
}

/// Where a handled request came from (`ControlAck`'s text).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestSource {
    /// A client of `<prefix>/control` (rdb-mon, a script).
    Control,
    /// The process's stop signal (Ctrl-C, SIGTERM).
    Signal,
}

impl RequestSource {
    /// The name in `ControlAck` events.
    pub fn name(self) -> &'static str {
        match self {
            RequestSource::Control => "control",
            RequestSource::Signal => "signal",
        }
    }

    /// Reads a `ControlAck`'s text back.
    pub fn from_name(name: &str) -> Option<RequestSource> {
        [RequestSource::Control, RequestSource::Signal]
            .into_iter()
            .find(|s| s.name() == name)
    }
}

/// One handled request: what was asked, what was answered, from where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ack {
    pub request: ControlRequest,
    pub response: ControlResponse,
    pub source: RequestSource,
}

impl Ack {
    /// The `ControlAck` event that records it (docs/ipc.md): `aux` request
    /// id, `code` request kind, `key` response status, `values` = [request
    /// value, joint, reject reason, 0], `text` the source.
    pub fn event(&self, run_id: u64, cycle: u64, t_ns: u64) -> Event {
        let mut e = Event::new(EventKind::ControlAck, run_id, cycle, t_ns);
        e.aux = self.request.id;
        e.code = u32::from(self.request.kind);
        e.key = self.response.status;
        e.values = [
            f64::from(self.request.value),
            f64::from(self.request.joint),
            f64::from(self.response.reason),
            0.0,
        ];
        e.set_text(self.source.name());
        e
    }
}

/// The acknowledgements of one cycle, in fixed memory (the loop allocates
/// nothing). More requests than this in one cycle are still answered; only
/// their record is dropped, and counted.
#[derive(Debug, Clone)]
pub struct Acks {
    items: [Option<Ack>; Acks::CAPACITY],
    len: usize,
    /// Acknowledgements that did not fit.
    pub dropped: u64,
}

impl Default for Acks {
    fn default() -> Self {
        Acks {
            items: [None; Acks::CAPACITY],
            len: 0,
            dropped: 0,
        }
    }
}

impl Acks {
    /// The bus hands at most this many requests to the loop per cycle (its
    /// control ring), plus the stop signal.
    pub const CAPACITY: usize = crate::bus::CONTROL_RING + 1;

    /// Forgets the previous cycle's (keeps the dropped count).
    pub fn clear(&mut self) {
        self.items = [None; Acks::CAPACITY];
        self.len = 0;
    }

    /// Records one.
    pub fn push(&mut self, ack: Ack) {
        if self.len < Acks::CAPACITY {
            self.items[self.len] = Some(ack);
            self.len += 1;
        } else {
            self.dropped += 1;
        }
    }

    /// This cycle's, in the order handled.
    pub fn iter(&self) -> impl Iterator<Item = &Ack> {
        self.items[..self.len].iter().flatten()
    }
}

/// The request the stop signal stands for, when its level rose to `level`.
pub fn signal_request(level: StopLevel) -> Option<ControlRequest> {
    match level {
        StopLevel::None => None,
        StopLevel::Orderly => Some(ControlRequest::new(0, ControlKind::Stop)),
        StopLevel::Now => Some(ControlRequest::new(0, ControlKind::EStop)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::controller::Measurement;
    use ipc::{Mode, ResponseStatus};
    use model::{Gait, GaitKind, Robot, Trajectory};

    fn trajectory() -> Trajectory {
        Trajectory::Gait(Gait::new(&Robot::default_rdb(), GaitKind::Flip, 1))
    }

    fn running<'t>(t: &'t Trajectory, robot: &Robot, config: &Config) -> Controller<'t> {
        let mut c = Controller::new(t, config, robot, crate::run::PERIOD_NS);
        // Start where the gait starts: Idle -> Approach -> Running.
        let start = t.setpoint(0.0).theta;
        let m = Measurement {
            fresh: true,
            theta: start,
            motor_current: 0.0,
            ..Measurement::default()
        };
        for tick in 0..10 {
            c.update(&m, tick);
        }
        assert_eq!(c.mode(), Mode::Running);
        c
    }

    fn status(r: &ControlResponse) -> (u8, u8) {
        (r.status, r.reason)
    }

    const ACCEPTED: (u8, u8) = (ResponseStatus::Accepted as u8, RejectReason::None as u8);

    #[test]
    fn each_request_kind_reaches_the_controller_and_the_answer_shows_the_result() {
        let (robot, config, t) = (Robot::default_rdb(), Config::default_config(), trajectory());
        let mut c = running(&t, &robot, &config);
        let r = answer(&mut c, &ControlRequest::new(1, ControlKind::Pause), 10);
        assert_eq!((status(&r), r.id), (ACCEPTED, 1));
        assert!(c.paused());
        let r = answer(&mut c, &ControlRequest::new(2, ControlKind::Resume), 11);
        assert_eq!(status(&r), ACCEPTED);
        assert!(!c.paused());
        let r = answer(&mut c, &ControlRequest::set_kp(3, 2, 0.3), 12);
        assert_eq!(status(&r), ACCEPTED);
        assert_eq!(r.kp, [0.1, 0.1, 0.3]);
        let r = answer(&mut c, &ControlRequest::set_kp(4, ipc::JOINT_ALL, 0.2), 13);
        assert_eq!(r.kp, [0.2; 3]);
        let r = answer(&mut c, &ControlRequest::new(5, ControlKind::Stop), 14);
        assert_eq!((status(&r), r.mode), (ACCEPTED, Mode::Done as u8));
        assert!(c.stopped());
    }

    #[test]
    fn bad_requests_are_rejected_with_the_reason_and_change_nothing() {
        let (robot, config, t) = (Robot::default_rdb(), Config::default_config(), trajectory());
        let mut c = running(&t, &robot, &config);
        let rejected = |why: RejectReason| (ResponseStatus::Rejected as u8, why as u8);
        let r = answer(&mut c, &ControlRequest::set_kp(1, 3, 0.2), 10);
        assert_eq!(status(&r), rejected(RejectReason::BadJoint));
        let r = answer(&mut c, &ControlRequest::set_kp(2, 0, 5.0), 10);
        assert_eq!(status(&r), rejected(RejectReason::OutOfRange));
        let r = answer(&mut c, &ControlRequest::set_kp(3, 0, f32::NAN), 10);
        assert_eq!(status(&r), rejected(RejectReason::OutOfRange));
        let unknown = ControlRequest {
            kind: 99,
            ..ControlRequest::new(4, ControlKind::Pause)
        };
        let r = answer(&mut c, &unknown, 10);
        assert_eq!(status(&r), rejected(RejectReason::UnknownKind));
        assert_eq!(c.kp(), config.control.kp_per_deg);
        assert_eq!(c.mode(), Mode::Running);
        // After the end nothing is accepted.
        answer(&mut c, &ControlRequest::new(5, ControlKind::EStop), 11);
        assert_eq!(c.mode(), Mode::Fault);
        let r = answer(&mut c, &ControlRequest::new(6, ControlKind::Resume), 12);
        assert_eq!(status(&r), rejected(RejectReason::WrongMode));
    }

    #[test]
    fn the_stop_signal_only_rises_and_stands_for_stop_then_estop() {
        let s = StopSignal::new();
        assert_eq!(s.level(), StopLevel::None);
        assert_eq!(signal_request(s.level()), None);
        s.raise(StopLevel::Now);
        s.raise(StopLevel::Orderly);
        assert_eq!(s.level(), StopLevel::Now);
        assert_eq!(
            signal_request(StopLevel::Orderly).and_then(|r| r.kind()),
            Some(ControlKind::Stop)
        );
        assert_eq!(
            signal_request(StopLevel::Now).and_then(|r| r.kind()),
            Some(ControlKind::EStop)
        );
    }

    #[test]
    fn acks_record_the_request_as_an_event_and_overflow_is_counted_not_grown() {
        let ack = Ack {
            request: ControlRequest::set_kp(42, 1, 0.5),
            response: ControlResponse::accepted(42, Mode::Running, [0.1, 0.5, 0.1]),
            source: RequestSource::Control,
        };
        let e = ack.event(7, 1234, 99);
        assert_eq!(e.kind(), Some(EventKind::ControlAck));
        assert_eq!((e.run_id, e.cycle, e.t_ns, e.aux), (7, 1234, 99, 42));
        assert_eq!(e.code, ControlKind::SetKp as u32);
        assert_eq!(e.key, ResponseStatus::Accepted as u8);
        assert_eq!(e.values[..3], [0.5, 1.0, 0.0]);
        assert_eq!(e.text(), "control");
        let mut acks = Acks::default();
        for _ in 0..Acks::CAPACITY + 3 {
            acks.push(ack);
        }
        assert_eq!((acks.iter().count(), acks.dropped), (Acks::CAPACITY, 3));
        acks.clear();
        assert_eq!(acks.iter().count(), 0);
    }
}
