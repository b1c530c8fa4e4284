//! The calibration's decide phase: a [`Strategy`] of the 1 kHz loop
//! (`run::run_loop`), so a calibration has the loop's pacing, its overrun,
//! link and stall safety, and publishes its State like a run (mode
//! Calibrating). PWM is zero and the magnets off except during a jog pulse,
//! so the board's watchdog stays fed and its transmit buffer never fills
//! while the operator types. One request of the session at a time: collect
//! N samples, or jog a joint and let it settle.
//!
//! The session talks to it through two wait-free rings ([`LoopLink`]): its
//! requests in, the loop's replies out. The loop never waits on the
//! session; the session polls for the reply.

use super::fit::{Reading, Sums};
use crate::config::{AfterStall, SafetyConfig};
use crate::controller::{is_final, Fault, Measurement, Output};
use crate::link_watch::LinkWatch;
use crate::run::Strategy;
use drivers::{Calibration, ErrorKind, RawSample, SimTruth};
use ipc::{ControlKind, ControlRequest, ControlResponse, Mode, RejectReason, State};
use rtrb::{Consumer, Producer, RingBuffer};
use std::fmt;
use std::time::Duration;

/// After a jog pulse, PWM stays zero this many periods before the reading
/// after the jog is taken (the joint stops within ~20 ms).
const SETTLE_PERIODS: u64 = 100;

/// The session waits for one reply at a time; a few slots spare.
const RING: usize = 4;

/// How often the session looks for the loop's reply.
const POLL: Duration = Duration::from_micros(500);

/// Why the loop could not serve a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkLost {
    /// No SAMPLE for `safety.link_fault_ms`: the loop faulted (link lost).
    /// Check the cable, the port and the board's power. `last_error` is the
    /// kind of the board's newest read error.
    #[error("no SAMPLE for {silent_ms} ms ({})", or_no_sample(last_error))]
    Silent {
        silent_ms: u64,
        last_error: Option<ErrorKind>,
    },
    /// The loop ended (a stop, a fault, or it never started).
    #[error("the calibration's loop ended")]
    LoopEnded,
}

fn or_no_sample(e: &Option<ErrorKind>) -> &dyn fmt::Display {
    match e {
        Some(e) => e,
        None => &"no SAMPLE yet",
    }
}

/// Why a jog pulse ended before its time (the settling still follows).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EarlyStop {
    /// The joint's pot reached an ADC rail.
    Rail { counts: u16 },
    /// The motor current exceeded the limit: a stop or the jig.
    Current { motor_a: f64, limit_a: f64 },
}

impl fmt::Display for EarlyStop {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EarlyStop::Rail { counts } => {
                write!(f, "the pot reached the ADC rail ({counts} counts)")
            }
            EarlyStop::Current { motor_a, limit_a } => write!(
                f,
                "motor current {motor_a:.2} A above {limit_a} A (a stop or the jig?)"
            ),
        }
    }
}

/// A request of the session.
#[derive(Debug, Clone, Copy)]
enum Ask {
    /// Collect the next `n` samples.
    Collect(usize),
    /// A jog pulse on `joint` at `duty` (PWM counts) for `periods`, then settle.
    Jog {
        joint: usize,
        duty: i16,
        periods: u64,
    },
}

/// The loop's reply to an [`Ask`].
#[derive(Debug, Clone, PartialEq)]
enum Reply {
    /// The reading, and the simulator's true joint angles (rad) if simulated.
    Reading(Reading, Option<[f64; 3]>),
    /// The jog and settling are over; why the pulse ended early, if it did.
    Jogged(Option<EarlyStop>),
    /// The request could not be served.
    Lost(LinkLost),
}

/// The session's end: each call hands one request to the loop and waits
/// for its reply. Dropping it ends the calibration (the loop goes Done).
pub struct LoopLink {
    asks: Producer<Ask>,
    replies: Consumer<Reply>,
}

/// What the calibration needs to know besides the session's requests.
#[derive(Debug, Clone)]
pub struct Limits {
    /// The pot calibration in use (its ADC maximum is the rail a jog stops at).
    pub calibration: Calibration,
    /// A jog pulse ends early above this motor current, A.
    pub jog_current_limit_a: f64,
    /// PWM full scale: a jog's duty in counts over it is the Output's duty.
    pub pwm_full_scale: i16,
    /// The link and stall limits, as a run has them.
    pub safety: SafetyConfig,
    /// The loop's period (`LoopParams::period_ns`): the limits in ms become
    /// ticks of it, as the controller's do.
    pub period_ns: u64,
}

/// A link and the loop's strategy on its other end.
pub fn link(limits: Limits) -> (LoopLink, Calibrator) {
    let (ask_tx, ask_rx) = RingBuffer::new(RING);
    let (reply_tx, reply_rx) = RingBuffer::new(RING);
    let link = LoopLink {
        asks: ask_tx,
        replies: reply_rx,
    };
    let calibrator = Calibrator {
        asks: ask_rx,
        replies: reply_tx,
        adc_max: limits.calibration.adc_max(),
        link: LinkWatch::new(&limits.safety, limits.period_ns),
        limits,
        active: Active::Idle,
        mode: Mode::Calibrating,
        fault: Fault::None,
        stopped: false,
        last_error: None,
        truth: None,
    };
    (link, calibrator)
}

impl LoopLink {
    /// The reading of the next `n` samples, and the simulator's true joint
    /// angles (rad) at its end if the board is simulated.
    pub fn collect(&mut self, n: usize) -> Result<(Reading, Option<[f64; 3]>), LinkLost> {
        match self.ask(Ask::Collect(n))? {
            Reply::Reading(r, truth) => Ok((r, truth)),
            _ => Err(LinkLost::LoopEnded),
        }
    }

    /// A jog pulse of `periods` at `duty` on `joint`, then the settling.
    pub fn jog(
        &mut self,
        joint: usize,
        duty: i16,
        periods: u64,
    ) -> Result<Option<EarlyStop>, LinkLost> {
        match self.ask(Ask::Jog {
            joint,
            duty,
            periods,
        })? {
            Reply::Jogged(early) => Ok(early),
            _ => Err(LinkLost::LoopEnded),
        }
    }

    fn ask(&mut self, ask: Ask) -> Result<Reply, LinkLost> {
        self.asks.push(ask).map_err(|_| LinkLost::LoopEnded)?;
        loop {
            // Abandoned first, then pop: a reply pushed just before the
            // loop ended is still taken.
            let ended = self.replies.is_abandoned();
            match self.replies.pop() {
                Ok(Reply::Lost(lost)) => return Err(lost),
                Ok(reply) => return Ok(reply),
                Err(_) if ended => return Err(LinkLost::LoopEnded),
                Err(_) => std::thread::sleep(POLL),
            }
        }
    }
}

/// The calibration's strategy: serves the session's requests one at a
/// time, every cycle of the loop.
pub struct Calibrator {
    asks: Consumer<Ask>,
    replies: Producer<Reply>,
    limits: Limits,
    adc_max: u16,
    active: Active,
    mode: Mode,
    fault: Fault,
    stopped: bool,
    /// Ticks since the newest SAMPLE (from the start: since the run began).
    link: LinkWatch,
    /// The kind of the board's newest read error (the last report's).
    last_error: Option<ErrorKind>,
    /// The simulator's true joint angles after the last cycle, rad.
    truth: Option<[f64; 3]>,
}

/// The request being served.
#[derive(Debug, Clone, Copy)]
enum Active {
    Idle,
    Collect {
        want: usize,
        got: Sums,
    },
    Jog {
        joint: usize,
        duty: i16,
        /// Periods of the pulse still to drive.
        pulse_left: u64,
        /// Periods of zero PWM still to wait after the pulse.
        settle_left: u64,
        early: Option<EarlyStop>,
    },
}

impl Calibrator {
    fn reply(&mut self, reply: Reply) {
        // The session waits for each reply before it asks again: never full.
        let _ = self.replies.push(reply);
    }

    /// Ends the calibration in `mode`; a request under way is answered
    /// with why it cannot be served.
    fn end(&mut self, mode: Mode, lost: LinkLost) {
        if is_final(self.mode) {
            return;
        }
        self.mode = mode;
        if !matches!(self.active, Active::Idle) {
            self.active = Active::Idle;
            self.reply(Reply::Lost(lost));
        }
    }

    /// Why joint `joint`'s pulse must end now, if it must: from this
    /// cycle's sample (`None` if none came).
    fn early_stop(
        &self,
        sample: Option<&RawSample>,
        m: &Measurement,
        joint: usize,
    ) -> Option<EarlyStop> {
        let s = sample?;
        let counts = s.pots[joint];
        if counts == 0 || counts >= self.adc_max {
            Some(EarlyStop::Rail { counts })
        } else if m.motor_current > self.limits.jog_current_limit_a {
            Some(EarlyStop::Current {
                motor_a: m.motor_current,
                limit_a: self.limits.jog_current_limit_a,
            })
        } else {
            None
        }
    }

    /// One cycle of the request under way: this cycle's duty (PWM counts).
    /// A stall (a late wake-up, or a silent link) does not end a pulse: the
    /// pulse's time runs on the clock, and the board's watchdog stopped the
    /// motor meanwhile; `safety.after_stall = "fault"` ends the calibration.
    fn step(&mut self, m: &Measurement, raw: &RawSample, elapsed: u64) -> [i16; 3] {
        let sample = m.fresh.then_some(raw);
        let mut duty = [0; 3];
        match self.active {
            Active::Idle => {}
            Active::Collect { want, mut got } => {
                if let Some(s) = sample {
                    got.add(s.pots);
                }
                if got.len() >= want {
                    self.active = Active::Idle;
                    self.reply(Reply::Reading(got.reading(), self.truth));
                } else {
                    self.active = Active::Collect { want, got };
                }
            }
            Active::Jog {
                joint,
                duty: jog,
                mut pulse_left,
                mut settle_left,
                mut early,
            } => {
                if pulse_left > 0 {
                    if let Some(stop) = self.early_stop(sample, m, joint) {
                        early = Some(stop);
                        pulse_left = 0;
                    }
                }
                if pulse_left > 0 {
                    duty[joint] = jog;
                    pulse_left = pulse_left.saturating_sub(elapsed);
                } else if settle_left > elapsed {
                    settle_left -= elapsed;
                } else {
                    self.active = Active::Idle;
                    self.reply(Reply::Jogged(early));
                    return duty;
                }
                self.active = Active::Jog {
                    joint,
                    duty: jog,
                    pulse_left,
                    settle_left,
                    early,
                };
            }
        }
        duty
    }

    /// The next request, if the session sent one; a session that has gone
    /// (its link dropped) ends the calibration as Done.
    fn take_request(&mut self) {
        match self.asks.pop() {
            Ok(Ask::Collect(want)) => {
                self.active = Active::Collect {
                    want,
                    got: Sums::default(),
                }
            }
            Ok(Ask::Jog {
                joint,
                duty,
                periods,
            }) => {
                self.active = Active::Jog {
                    joint: joint.min(2),
                    duty,
                    pulse_left: periods,
                    settle_left: SETTLE_PERIODS,
                    early: None,
                }
            }
            Err(_) if self.asks.is_abandoned() => self.mode = Mode::Done,
            Err(_) => {}
        }
    }
}

impl Strategy for Calibrator {
    fn answer(&mut self, r: &ControlRequest, tick: u64) -> ControlResponse {
        let refused = match r.kind() {
            _ if is_final(self.mode) => Some(RejectReason::WrongMode),
            Some(ControlKind::Stop) => {
                self.stop(tick);
                None
            }
            Some(ControlKind::EStop) => {
                self.fail(Fault::EStop, tick);
                None
            }
            // Nothing plays to pause, and there is no servo to tune.
            Some(ControlKind::Pause | ControlKind::Resume | ControlKind::SetKp) => {
                Some(RejectReason::WrongMode)
            }
            None => Some(RejectReason::UnknownKind),
        };
        let kp = self.kp().map(|k| k as f32);
        match refused {
            None => ControlResponse::accepted(r.id, self.mode, kp),
            Some(why) => ControlResponse::rejected(r.id, why, self.mode, kp),
        }
    }

    fn fail(&mut self, fault: Fault, _tick: u64) {
        if is_final(self.mode) {
            return;
        }
        self.fault = fault;
        let lost = match fault {
            Fault::LinkLost => LinkLost::Silent {
                silent_ms: self.link.silent_ticks() * self.limits.period_ns / 1_000_000,
                last_error: self.last_error,
            },
            _ => LinkLost::LoopEnded,
        };
        self.end(Mode::Fault, lost);
    }

    fn stop(&mut self, _tick: u64) {
        if !is_final(self.mode) {
            self.stopped = true;
            self.end(Mode::Done, LinkLost::LoopEnded);
        }
    }

    fn update(&mut self, m: &Measurement, raw: &RawSample, tick: u64) -> Output {
        let link = self.link.update(m.fresh, tick, m.missed);
        // Ticks since the previous cycle: more than one after a stall.
        let elapsed = link.passed;
        let link_stale = link.stale;
        let is_jogging = matches!(self.active, Active::Jog { pulse_left, .. } if pulse_left > 0);
        let stall_fault =
            is_jogging && link.stalled && self.limits.safety.after_stall == AfterStall::Fault;
        if link.lost {
            self.fail(Fault::LinkLost, tick);
        } else if stall_fault {
            self.fail(Fault::Stall, tick);
        }
        let mut duty = [0; 3];
        if !is_final(self.mode) {
            if matches!(self.active, Active::Idle) {
                self.take_request();
            }
            duty = self.step(m, raw, elapsed);
        }
        let full_scale = f64::from(self.limits.pwm_full_scale);
        Output {
            duty: if link_stale || is_final(self.mode) {
                [0.0; 3]
            } else {
                duty.map(|d| f64::from(d) / full_scale)
            },
            magnets: [false; 2],
            // No reference: the measured angles, so the error reads zero.
            theta_ref: m.theta,
            phi_ref: f64::NAN,
            mode: self.mode,
            fault: self.fault,
            playback_s: 0.0,
            link_stale,
        }
    }

    fn kp(&self) -> [f64; 3] {
        [0.0; 3]
    }

    fn fault(&self) -> Fault {
        self.fault
    }

    fn stopped(&self) -> bool {
        self.stopped
    }

    fn reported(&mut self, state: &State, truth: Option<&SimTruth>) {
        let kind = ipc::LinkErrorKind::from_u8(state.read_error);
        if let Some(kind) = kind.and_then(crate::run::cycle::error_kind) {
            self.last_error = Some(kind);
        }
        self.truth = truth.map(|t| t.theta);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::fakes::FakeBoard;
    use crate::calibrate::LONG_JOG_PERIODS;
    use crate::setup::OpenBoard;
    use std::sync::{Arc, Mutex};

    /// Runs `f` against the loop over `board` (0.1 ms periods).
    fn with_loop<T>(board: FakeBoard, f: impl FnOnce(&mut LoopLink) -> T) -> T {
        let board = OpenBoard::Simulated(Box::new(board));
        let config = crate::config::Config::default_config();
        let params = crate::run::LoopParams {
            period_ns: 100_000,
            // At 0.1 ms a busy test machine is late in runs: no overrun here.
            max_consecutive_overruns: u32::MAX,
            ..crate::run::LoopParams::new(
                Calibration::default(),
                &model::Robot::default_rdb(),
                &config,
                1,
            )
        };
        let (mut link, calibrator) = super::link(limits());
        std::thread::scope(|s| {
            s.spawn(move || super::super::run_plain(board, calibrator, params));
            let r = f(&mut link);
            // Dropping the link ends the loop.
            drop(link);
            r
        })
    }

    fn limits() -> Limits {
        Limits {
            calibration: Calibration::default(),
            jog_current_limit_a: 4.0,
            pwm_full_scale: 10_000,
            safety: crate::config::Config::default_config().safety,
            period_ns: 100_000,
        }
    }

    #[test]
    fn operator_requests_stop_or_estop_a_calibration_and_nothing_else() {
        use ipc::ResponseStatus;
        let status = |r: &ControlResponse| (r.status, r.reason, r.mode);
        let refused = |mode: Mode| {
            let why = RejectReason::WrongMode as u8;
            (ResponseStatus::Rejected as u8, why, mode as u8)
        };
        let accepted = |mode: Mode| {
            let none = RejectReason::None as u8;
            (ResponseStatus::Accepted as u8, none, mode as u8)
        };
        let (_link, mut c) = link(limits());
        for r in [
            ControlRequest::new(1, ControlKind::Pause),
            ControlRequest::new(2, ControlKind::Resume),
            ControlRequest::set_kp(3, 0, 0.2),
        ] {
            assert_eq!(
                status(&c.answer(&r, 5)),
                refused(Mode::Calibrating),
                "{r:?}"
            );
        }
        let stop = c.answer(&ControlRequest::new(4, ControlKind::Stop), 6);
        assert_eq!(status(&stop), accepted(Mode::Done));
        assert!(c.stopped() && c.fault() == Fault::None);
        let late = c.answer(&ControlRequest::new(5, ControlKind::EStop), 7);
        assert_eq!(status(&late), refused(Mode::Done));
        let (_link, mut c) = link(limits());
        let estop = c.answer(&ControlRequest::new(6, ControlKind::EStop), 8);
        assert_eq!(status(&estop), accepted(Mode::Fault));
        assert_eq!((c.fault(), c.stopped()), (Fault::EStop, false));
    }

    #[test]
    fn a_jog_into_the_adc_rail_ends_early_and_says_so() {
        let theta = Arc::new(Mutex::new([120.0; 3]));
        // Joint 1 reads 3900 counts at 120° and gains 0.3 counts per period
        // of the jog: the rail (4095) comes at about 139.5°, long before the
        // 1000 periods' 150°.
        let board = FakeBoard::new(&theta, [2700.0, 1700.0, 1700.0], [0.1; 3]);
        let early = with_loop(board, |link| link.jog(0, 2000, LONG_JOG_PERIODS));
        assert_eq!(early, Ok(Some(EarlyStop::Rail { counts: 4095 })));
        // At the rail, and well short of the full jog's 150°. Not closer:
        // the loop runs on the real clock at 0.1 ms, and a late wake-up
        // moves the fake by every period it skipped with the duty still on
        // (0.03° a period: 1.7 ms late on a loaded CI machine ended at
        // 140.01°).
        let th = theta.lock().unwrap()[0];
        assert!((139.0..145.0).contains(&th), "{th}");
        assert_eq!(
            EarlyStop::Rail { counts: 4095 }.to_string(),
            "the pot reached the ADC rail (4095 counts)"
        );
    }

    #[test]
    fn a_silent_board_or_a_gone_loop_is_a_lost_link() {
        let theta = Arc::new(Mutex::new([120.0; 3]));
        let mut silent = FakeBoard::new(&theta, [1700.0; 3], [0.1; 3]);
        silent.silent = true;
        let lost = with_loop(silent, |link| link.collect(10)).unwrap_err();
        let fault_ms = crate::config::Config::default_config().safety.link_fault_ms;
        assert!(
            matches!(lost, LinkLost::Silent { silent_ms, last_error: None } if silent_ms >= u64::from(fault_ms)),
            "{lost:?}"
        );
        assert!(lost.to_string().ends_with(" ms (no SAMPLE yet)"), "{lost}");
        let (mut link, calibrator) = link(limits());
        drop(calibrator);
        assert_eq!(link.collect(1), Err(LinkLost::LoopEnded));
    }
}
