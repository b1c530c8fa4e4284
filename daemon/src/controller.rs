//! The controller: playback of θ_ref(t), proportional servo per joint, the mode
//! state machine and the safety checks. A pure function of (trajectory, config,
//! loop period, measurement, tick): no clock, no I/O, no allocation — which is
//! what makes replay exact and these tests cheap.
//!
//! Time is the loop's deadline grid: a *tick* is a deadline index (periods
//! since the start, skipping over missed ones), so durations are in ticks
//! (periods); the loop's *cycles* (the ones it executed) are not counted here.

use crate::config::{AfterStall, Config, MagnetPolicy};
use crate::link_watch::LinkWatch;
use drivers::protocol::StatusFlags;
use model::{Robot, Setpoint, Trajectory};

/// The visible state machine (the shared-memory contract's `Mode`):
/// Idle → Approach → Running → Holding → Done, or Fault from anywhere; a
/// Stop request goes to Done from anywhere. Pause shows as Paused: playback
/// frozen, the servo holding the reference, until Resume goes back to
/// Running (inside the controller it is Running with a pause flag).
pub use ipc::Mode;

/// The loop ends in these modes.
pub fn is_final(mode: Mode) -> bool {
    matches!(mode, Mode::Done | Mode::Fault)
}

/// Why a run faulted (or `None`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Fault {
    None,
    /// No sample for `safety.link_fault_ms`.
    LinkLost,
    /// Joint (1-based) outside its limits plus the margin.
    JointLimit(u8),
    /// Motor supply current above its limit for longer than the set time.
    OverCurrent,
    /// The robot did not reach the path's start in time.
    ApproachTimeout,
    /// Too many consecutive overrun wake-ups (reported by the loop).
    Overrun,
    /// E-stop requested (Ctrl-C twice, SIGUSR1, or rdb-mon).
    EStop,
    /// A stall (`safety.stall_periods`) with `safety.after_stall = "fault"`.
    Stall,
    /// The board reports its motor supply out of range (SUPPLY_FAULT).
    SupplyFault,
    /// The board reports a magnet driver's fault (MAGNET_FAULT) while a
    /// magnet is commanded on: a foot may not hold.
    MagnetFault,
    /// Samples come but the board's echo of the newest COMMAND it applied
    /// (`last_command_seq`) has not moved for `safety.link_fault_ms` worth
    /// of them: it does not get or does not apply rdbd's COMMANDs.
    CommandsNotApplied,
}

impl Fault {
    /// Fault bits of the shared-memory state (`ipc::fault`).
    pub fn flags(self) -> u32 {
        use ipc::fault;
        match self {
            Fault::None => 0,
            Fault::LinkLost => fault::LINK_LOST,
            Fault::JointLimit(_) => fault::JOINT_LIMIT,
            Fault::OverCurrent => fault::OVERCURRENT,
            Fault::ApproachTimeout => fault::TRACKING_ERROR,
            Fault::Overrun => fault::DEADLINE,
            Fault::EStop => fault::ESTOP,
            // A stall is a deadline missed by far, as an overrun.
            Fault::Stall => fault::DEADLINE,
            Fault::SupplyFault | Fault::MagnetFault => fault::BOARD_STATUS,
            Fault::CommandsNotApplied => fault::BOARD_WATCHDOG,
        }
    }

    /// What happened, for people. Static: the loop publishes it without allocating.
    pub fn describe(self) -> &'static str {
        match self {
            Fault::None => "none",
            Fault::LinkLost => "link lost: no sample from the board for too long",
            Fault::JointLimit(1) => "joint 1 outside its limits",
            Fault::JointLimit(2) => "joint 2 outside its limits",
            Fault::JointLimit(_) => "joint 3 outside its limits",
            Fault::OverCurrent => "motor current above its limit for too long",
            Fault::ApproachTimeout => "the robot did not reach the path's start in time",
            Fault::Overrun => "too many consecutive overruns of the 1 kHz loop",
            Fault::EStop => "e-stop",
            Fault::Stall => {
                "stall: no command or no sample for more than safety.stall_periods \
                 (safety.after_stall = \"fault\")"
            }
            Fault::SupplyFault => "the board reports its motor supply out of range (SUPPLY_FAULT)",
            Fault::MagnetFault => {
                "the board reports a magnet driver's fault (MAGNET_FAULT) with a magnet on: \
                 a foot may not hold"
            }
            Fault::CommandsNotApplied => {
                "the board applies no COMMAND: its echo (last_command_seq) stood still for \
                 safety.link_fault_ms of samples (its receive line, or commands refused)"
            }
        }
    }
}

/// Operator requests (Ctrl-C, rdb-mon); the controller validates each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// Freeze playback (the servo holds the current reference; the mode
    /// shows as Paused). Only in Running.
    Pause,
    /// Continue playback from where it froze.
    Resume,
    /// Orderly stop: PWM zero, magnets by policy, run ends as Done.
    Stop,
    /// Immediate stop: PWM zero, run ends as Fault(EStop).
    EStop,
    /// Set Kp (duty per degree) of one joint (0-based) or all (`None`).
    SetKp {
        joint: Option<usize>,
        kp_per_deg: f64,
    },
}

/// Why a request was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejected {
    /// Kp outside [kp_min, kp_max].
    KpOutOfRange,
    /// No joint with that index.
    NoSuchJoint,
    /// The run is already over.
    Finished,
    /// Pause while paused or outside Running (nothing plays to pause),
    /// Resume while not paused.
    WrongMode,
}

/// One cycle's measurement, already calibrated.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// A new sample arrived this cycle; otherwise the fields repeat the last.
    pub fresh: bool,
    /// Joint angles (rad).
    pub theta: [f64; 3],
    /// Motor supply current (A).
    pub motor_current: f64,
    /// The sample's status flags.
    pub board_status: StatusFlags,
    /// The sample's `last_command_seq`, the newest COMMAND the board
    /// applied; `None` from a board that does not echo (tests, benches).
    pub command_echo: Option<u32>,
    /// Deadlines this cycle's wake-up skipped, where the loop reports them
    /// at once (`LoopParams::stall_seen_at_wake`); else 0.
    pub missed: u64,
}

/// What the controller decided for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// PWM duty per joint, −1..1.
    pub duty: [f64; 3],
    pub magnets: [bool; 2],
    pub theta_ref: [f64; 3],
    /// φ_ref (rad), NaN for gaits.
    pub phi_ref: f64,
    pub mode: Mode,
    pub fault: Fault,
    /// Playback time (s).
    pub playback_s: f64,
    /// PWM is held at zero because samples stopped coming.
    pub link_stale: bool,
}

/// Everything the controller remembers between updates.
#[derive(Debug, Clone, Copy, PartialEq)]
struct State {
    mode: Mode,
    /// The tick the mode was entered at.
    entered_tick: u64,
    fault: Fault,
    stopped: bool,
    paused: bool,
    approach_from: [f64; 3],
    approach_ticks: u64,
    /// Where an approach ends: Running (at the start, or a stall while
    /// playing; playback resumes where it froze) or Holding.
    approach_then: Mode,
    /// Ticks of the trajectory played.
    playback_ticks: u64,
    /// Ticks since the newest sample and since the previous update.
    link: LinkWatch,
    /// Fresh samples in a row above the current limit.
    overcurrent_samples: u32,
    /// The newest command echo seen, and the fresh samples since it moved
    /// (samples, not ticks: a stall of the host sends no COMMAND to echo).
    echo: Option<u32>,
    echo_still_samples: u64,
    last_theta: [f64; 3],
    magnets: [bool; 2],
    kp: [f64; 3],
}

/// Limits and gains in the units the controller uses (rad, ticks).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Params {
    /// The loop's period, s.
    period_s: f64,
    kp_min: f64,
    kp_max: f64,
    approach_speed: f64,
    approach_tolerance: f64,
    approach_timeout_ticks: u64,
    approach_max_duty: f64,
    hold_ticks: u64,
    fault_on_stall: bool,
    joint_min: [f64; 3],
    joint_max: [f64; 3],
    current_limit: f64,
    /// Fresh samples above the limit that fault (one per tick while they come).
    overcurrent_samples: u32,
    release_on_stop: bool,
}

/// The controller for one run of one trajectory.
#[derive(Debug, Clone)]
pub struct Controller<'t> {
    trajectory: &'t Trajectory,
    duration_ticks: u64,
    p: Params,
    s: State,
}

/// `seconds` in ticks of `period_s`, to the nearest.
fn ticks(seconds: f64, period_s: f64) -> u64 {
    (seconds / period_s).round().max(0.0) as u64
}

/// `ms` in ticks of `period_ns`, rounded up (at least as long).
pub(crate) fn ms_ticks(ms: u32, period_ns: u64) -> u32 {
    let ticks = (u64::from(ms) * 1_000_000).div_ceil(period_ns.max(1));
    ticks.min(u64::from(u32::MAX)) as u32
}

impl<'t> Controller<'t> {
    /// The controller of a loop of `period_ns` (`LoopParams::period_ns`):
    /// the configuration's seconds and milliseconds become ticks of it.
    pub fn new(
        trajectory: &'t Trajectory,
        config: &Config,
        robot: &Robot,
        period_ns: u64,
    ) -> Controller<'t> {
        let c = &config.control;
        let s = &config.safety;
        let margin = s.joint_limit_margin_deg.to_radians();
        let period_s = crate::timing::period_s(period_ns);
        let p = Params {
            period_s,
            kp_min: c.kp_min,
            kp_max: c.kp_max,
            approach_speed: c.approach_speed_dps.to_radians(),
            approach_tolerance: c.approach_tolerance_deg.to_radians(),
            approach_timeout_ticks: ticks(c.approach_timeout_s, period_s),
            approach_max_duty: c.approach_max_duty,
            hold_ticks: ticks(c.hold_s, period_s),
            fault_on_stall: s.after_stall == AfterStall::Fault,
            joint_min: robot.joint_min.map(|v| v - margin),
            joint_max: robot.joint_max.map(|v| v + margin),
            current_limit: s.motor_current_limit_a,
            overcurrent_samples: ms_ticks(s.motor_current_time_ms, period_ns),
            release_on_stop: s.magnets_on_stop == MagnetPolicy::Release,
        };
        Controller {
            trajectory,
            duration_ticks: ticks(trajectory.duration(), period_s),
            p,
            s: State {
                mode: Mode::Idle,
                entered_tick: 0,
                fault: Fault::None,
                stopped: false,
                paused: false,
                approach_from: [0.0; 3],
                approach_ticks: 0,
                approach_then: Mode::Running,
                playback_ticks: 0,
                link: LinkWatch::new(s, period_ns).stale_until_a_sample(),
                overcurrent_samples: 0,
                echo: None,
                echo_still_samples: 0,
                last_theta: [0.0; 3],
                magnets: trajectory.setpoint(0.0).magnets,
                kp: c.kp_per_deg,
            },
        }
    }

    /// The mode as readers see it: Paused while an operator's pause holds
    /// the playback.
    pub fn mode(&self) -> Mode {
        if self.s.paused && self.s.mode == Mode::Running {
            Mode::Paused
        } else {
            self.s.mode
        }
    }

    pub fn fault(&self) -> Fault {
        self.s.fault
    }

    /// Whether the run ended by an operator stop rather than completing.
    pub fn stopped(&self) -> bool {
        self.s.stopped
    }

    pub fn paused(&self) -> bool {
        self.s.paused
    }

    /// Kp per joint, duty per degree.
    pub fn kp(&self) -> [f64; 3] {
        self.s.kp
    }

    fn enter(&mut self, mode: Mode, tick: u64) {
        self.s.mode = mode;
        self.s.entered_tick = tick;
    }

    /// Ends the run with `fault` at `tick` (the loop reports overruns here; a
    /// failing board shows as missing samples, which `update` turns into
    /// LinkLost).
    pub fn fail(&mut self, fault: Fault, tick: u64) {
        if !is_final(self.s.mode) {
            self.s.fault = fault;
            self.enter(Mode::Fault, tick);
        }
    }

    /// Applies an operator request at `tick`, or says why not.
    pub fn request(&mut self, r: Request, tick: u64) -> Result<(), Rejected> {
        if is_final(self.s.mode) {
            return Err(Rejected::Finished);
        }
        match r {
            Request::Pause => {
                if self.s.paused || self.s.mode != Mode::Running {
                    return Err(Rejected::WrongMode);
                }
                self.s.paused = true;
            }
            Request::Resume => {
                if !self.s.paused {
                    return Err(Rejected::WrongMode);
                }
                self.s.paused = false;
            }
            Request::Stop => {
                self.s.stopped = true;
                self.enter(Mode::Done, tick);
            }
            Request::EStop => self.fail(Fault::EStop, tick),
            Request::SetKp { joint, kp_per_deg } => {
                if !(self.p.kp_min..=self.p.kp_max).contains(&kp_per_deg) {
                    return Err(Rejected::KpOutOfRange);
                }
                match joint {
                    None => self.s.kp = [kp_per_deg; 3],
                    Some(j) if j < 3 => self.s.kp[j] = kp_per_deg,
                    Some(_) => return Err(Rejected::NoSuchJoint),
                }
            }
        }
        Ok(())
    }

    fn playback_time(&self) -> f64 {
        self.s.playback_ticks as f64 * self.p.period_s
    }

    /// Where the approach under way leads: the path's point where playback
    /// stands (its start, before playback), or its end for Holding.
    fn approach_target(&self) -> Setpoint {
        match self.s.approach_then {
            Mode::Holding => self.trajectory.setpoint(self.trajectory.duration()),
            _ => self.trajectory.setpoint(self.playback_time()),
        }
    }

    /// Starts an approach from the measured pose `from` to the path's point
    /// where playback stands, ending in `then`.
    fn approach(&mut self, from: [f64; 3], then: Mode, tick: u64) {
        self.s.approach_then = then;
        let to = self.approach_target().theta;
        let travel = (0..3).map(|j| (to[j] - from[j]).abs()).fold(0.0, f64::max);
        self.s.approach_from = from;
        self.s.approach_ticks = ticks(travel / self.p.approach_speed, self.p.period_s).max(1);
        self.enter(Mode::Approach, tick);
    }

    /// After a stall the robot is off the path (PWM was zero: the board's
    /// watchdog, or a stale link): approach it again from where it is
    /// instead of jumping back on, or fault, by `safety.after_stall`.
    /// `stalled`: this wake-up skipped more than `safety.stall_periods`
    /// (no command went out), or the sample that came ended a silence as long.
    fn on_stall(&mut self, stalled: bool, theta: [f64; 3], tick: u64) {
        let then = match self.s.mode {
            Mode::Approach => self.s.approach_then,
            m @ (Mode::Running | Mode::Holding) => m,
            _ => return,
        };
        if !stalled {
            return;
        }
        if self.p.fault_on_stall {
            self.fail(Fault::Stall, tick);
        } else {
            self.approach(theta, then, tick);
        }
    }

    /// One update, at `tick` (the deadline index: periods since the start);
    /// it advances by more than one after a stall that skipped periods.
    pub fn update(&mut self, m: &Measurement, tick: u64) -> Output {
        // Ticks count deadlines, so a stall that skipped periods advances
        // playback by the real time that passed.
        let link = self.s.link.update(m.fresh, tick, m.missed);
        let passed = link.passed;
        if m.fresh {
            self.s.last_theta = m.theta;
        }
        let theta = self.s.last_theta;
        let link_ok = !link.stale;

        if !is_final(self.s.mode) {
            self.check_safety(m, link.lost, tick);
        }
        self.on_stall(link.stalled, theta, tick);
        let mut reference = self.trajectory.setpoint(0.0);
        match self.s.mode {
            Mode::Idle => {
                if m.fresh {
                    self.approach(theta, Mode::Running, tick);
                }
                reference.theta = theta;
            }
            Mode::Approach => {
                let target = self.approach_target();
                reference = target;
                let elapsed = tick - self.s.entered_tick;
                let f = (elapsed as f64 / self.s.approach_ticks as f64).min(1.0);
                for j in 0..3 {
                    reference.theta[j] =
                        self.s.approach_from[j] + f * (target.theta[j] - self.s.approach_from[j]);
                }
                let there =
                    (0..3).all(|j| (target.theta[j] - theta[j]).abs() < self.p.approach_tolerance);
                if f >= 1.0 && there && link_ok {
                    // Playback goes on where it stood (0 at the start); a
                    // run paused before a stall is back in Running, still
                    // paused (only Running can be paused).
                    self.enter(self.s.approach_then, tick);
                } else if elapsed > self.s.approach_ticks + self.p.approach_timeout_ticks {
                    self.fail(Fault::ApproachTimeout, tick);
                }
            }
            Mode::Running => {
                reference = self.trajectory.setpoint(self.playback_time());
                if link_ok && !self.s.paused {
                    self.s.playback_ticks += passed;
                }
                if self.s.playback_ticks > self.duration_ticks {
                    self.enter(Mode::Holding, tick);
                }
            }
            Mode::Holding => {
                reference = self.trajectory.setpoint(self.trajectory.duration());
                if tick - self.s.entered_tick >= self.p.hold_ticks {
                    self.enter(Mode::Done, tick);
                }
            }
            // Paused is how `mode()` shows a paused Running; the state machine
            // itself stays in Running. Calibrating is `rdbd calibrate`'s, never
            // a trajectory's.
            Mode::Done | Mode::Fault | Mode::Paused | Mode::Calibrating => {
                reference = self.trajectory.setpoint(self.playback_time());
            }
        }

        let servo =
            link_ok && matches!(self.s.mode, Mode::Approach | Mode::Running | Mode::Holding);
        let mut duty = [0.0; 3];
        let limit = if self.s.mode == Mode::Approach {
            self.p.approach_max_duty
        } else {
            1.0
        };
        if servo {
            for j in 0..3 {
                duty[j] = (self.s.kp[j] * (reference.theta[j] - theta[j]).to_degrees())
                    .clamp(-limit, limit);
            }
        }
        if is_final(self.s.mode) {
            if self.p.release_on_stop {
                self.s.magnets = [false; 2];
            }
        } else if self.s.mode != Mode::Idle {
            self.s.magnets = reference.magnets;
        }
        Output {
            duty,
            magnets: self.s.magnets,
            theta_ref: reference.theta,
            phi_ref: reference.phi_ref.unwrap_or(f64::NAN),
            mode: self.mode(),
            fault: self.s.fault,
            playback_s: self.playback_time(),
            link_stale: !link_ok,
        }
    }

    fn check_safety(&mut self, m: &Measurement, lost: bool, tick: u64) {
        // In Idle the first sample may take that long to come after the start.
        if lost && (self.s.mode != Mode::Idle || tick >= self.s.link.fault_ticks()) {
            return self.fail(Fault::LinkLost, tick);
        }
        if !m.fresh {
            return;
        }
        for j in 0..3 {
            if !(self.p.joint_min[j]..=self.p.joint_max[j]).contains(&m.theta[j]) {
                return self.fail(Fault::JointLimit(j as u8 + 1), tick);
            }
        }
        if m.board_status.contains(StatusFlags::SUPPLY_FAULT) {
            return self.fail(Fault::SupplyFault, tick);
        }
        // With the magnets off (rolling) a magnet driver's fault holds
        // nothing up: recorded in the state, not a reason to stop.
        let magnet_on = self.s.magnets.iter().any(|&on| on);
        if magnet_on && m.board_status.contains(StatusFlags::MAGNET_FAULT) {
            return self.fail(Fault::MagnetFault, tick);
        }
        if let Some(echo) = m.command_echo {
            if self.s.echo == Some(echo) {
                self.s.echo_still_samples += 1;
            } else {
                self.s.echo = Some(echo);
                self.s.echo_still_samples = 0;
            }
            if self.s.echo_still_samples >= self.s.link.fault_ticks() {
                return self.fail(Fault::CommandsNotApplied, tick);
            }
        }
        if m.motor_current > self.p.current_limit {
            self.s.overcurrent_samples += 1;
            if self.s.overcurrent_samples >= self.p.overcurrent_samples {
                self.fail(Fault::OverCurrent, tick);
            }
        } else {
            self.s.overcurrent_samples = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::{Gait, GaitKind, JointPath, PathSpec, RollingPlayback};
    use std::sync::OnceLock;

    use crate::run::PERIOD_NS;

    /// The loop's period, s.
    const PERIOD_S: f64 = 0.001;

    fn robot() -> Robot {
        Robot::default_rdb()
    }

    fn path() -> &'static JointPath {
        static P: OnceLock<JointPath> = OnceLock::new();
        P.get_or_init(|| {
            model::generate(
                &robot(),
                &PathSpec {
                    step_deg: 1.0,
                    ..PathSpec::new(4.0)
                },
                |_, _| {},
            )
        })
    }

    fn rolling(rate: f64) -> Trajectory {
        Trajectory::Rolling(RollingPlayback::new(path(), rate))
    }

    fn meas(theta: [f64; 3]) -> Measurement {
        Measurement {
            fresh: true,
            theta,
            motor_current: 0.1,
            ..Measurement::default()
        }
    }

    /// A perfect servo: the measurement follows the reference of the previous cycle.
    fn run_ideal(c: &mut Controller, start: [f64; 3], max_cycles: u64) -> Vec<Output> {
        let mut theta = start;
        let mut out = Vec::new();
        for k in 0..max_cycles {
            let o = c.update(&meas(theta), k);
            theta = o.theta_ref;
            out.push(o);
            if is_final(o.mode) {
                break;
            }
        }
        out
    }

    /// A controller 3 s into `traj` (Running) on a perfect servo, and its outputs.
    fn playing<'t>(traj: &'t Trajectory, cfg: &Config) -> (Controller<'t>, Vec<Output>) {
        let mut c = Controller::new(traj, cfg, &robot(), PERIOD_NS);
        let out = run_ideal(&mut c, robot().nominal_joints(), 3000);
        assert_eq!(out.last().unwrap().mode, Mode::Running);
        (c, out)
    }

    #[test]
    fn modes_go_idle_approach_running_holding_done() {
        let traj = rolling(30.0);
        let cfg = Config::default_config();
        let mut c = Controller::new(&traj, &cfg, &robot(), PERIOD_NS);
        let start = [2.0, 2.1, 2.2];
        let out = run_ideal(&mut c, start, 100_000);
        let mut modes: Vec<Mode> = out.iter().map(|o| o.mode).collect();
        modes.dedup();
        assert_eq!(
            modes,
            vec![Mode::Approach, Mode::Running, Mode::Holding, Mode::Done]
        );
        let running = out.iter().filter(|o| o.mode == Mode::Running).count() as f64 * PERIOD_S;
        assert!((running - 12.0).abs() < 0.01, "{running}");
        // The approach moves no joint faster than the approach speed.
        let max_step = out
            .windows(2)
            .filter(|w| w[1].mode == Mode::Approach)
            .flat_map(|w| (0..3).map(move |j| (w[1].theta_ref[j] - w[0].theta_ref[j]).abs()))
            .fold(0.0, f64::max);
        assert!(
            max_step <= cfg.control.approach_speed_dps.to_radians() * PERIOD_S * 1.0001,
            "{max_step}"
        );
        assert_eq!(out.last().unwrap().duty, [0.0; 3]);
    }

    #[test]
    fn p_control_is_kp_times_error_saturated() {
        let traj = rolling(10.0);
        let cfg = Config::default_config();
        let mut c = Controller::new(&traj, &cfg, &robot(), PERIOD_NS);
        let nominal = robot().nominal_joints();
        c.update(&meas(nominal), 0);
        // 2° below the reference on joint 1, 30° on joint 2 (saturates).
        let r = c.update(&meas(nominal), 1).theta_ref;
        let o = c.update(
            &meas([r[0] - 2f64.to_radians(), r[1] - 30f64.to_radians(), r[2]]),
            2,
        );
        let r2 = o.theta_ref;
        assert!((o.duty[0] - 0.1 * (r2[0] - (r[0] - 2f64.to_radians())).to_degrees()).abs() < 1e-9);
        assert_eq!(o.duty[1], 1.0);
    }

    #[test]
    fn stale_samples_zero_the_pwm_within_three_cycles_and_freeze_playback() {
        let traj = rolling(30.0);
        let cfg = Config::default_config();
        let (mut c, out) = playing(&traj, &cfg);
        let playback = out.last().unwrap().playback_s;
        let off = [20f64.to_radians(); 3];
        let mut k = out.len() as u64;
        // One fresh sample with a large error: full duty.
        let o = c.update(&meas(off), k);
        assert!(o.duty.iter().all(|d| d.abs() > 0.5));
        let mut zero_at = None;
        for i in 1..=10 {
            k += 1;
            let o = c.update(
                &Measurement {
                    fresh: false,
                    ..meas(off)
                },
                k,
            );
            if zero_at.is_none() && o.duty == [0.0; 3] {
                zero_at = Some(i);
            }
        }
        assert!(zero_at.unwrap() <= 3, "{zero_at:?}");
        assert!(
            c.playback_time() - playback < 0.005,
            "playback froze while stale"
        );
        assert_eq!(c.mode(), Mode::Running);
        // Long enough without samples: the run faults.
        for _ in 0..cfg.safety.link_fault_ms {
            k += 1;
            c.update(
                &Measurement {
                    fresh: false,
                    ..meas(off)
                },
                k,
            );
        }
        assert_eq!((c.mode(), c.fault()), (Mode::Fault, Fault::LinkLost));
    }

    /// Issue 18 item 2: after a stall the controller approaches the path
    /// again from the measured pose, at most `approach_max_duty`, and plays
    /// on from where playback froze; a short late wake-up changes nothing.
    #[test]
    fn a_stall_reapproaches_from_the_measured_pose_and_playback_goes_on_where_it_froze() {
        let traj = rolling(30.0);
        let cfg = Config::default_config();
        let (mut c, out) = playing(&traj, &cfg);
        let mut k = out.len() as u64 - 1;
        let on_path = out.last().unwrap().theta_ref;
        // Late by stall_periods: no stall, playback follows real time.
        let late = u64::from(cfg.safety.stall_periods) + 1;
        let before = c.playback_time();
        k += late;
        let o = c.update(&meas(on_path), k);
        assert_eq!(o.mode, Mode::Running);
        assert!((c.playback_time() - before - late as f64 * PERIOD_S).abs() < 1e-9);
        // 2 s without a cycle; the robot sagged 25° on every joint.
        let frozen = c.playback_time();
        let sagged = on_path.map(|t| t - 25f64.to_radians());
        k += 2000;
        let o = c.update(&meas(sagged), k);
        assert_eq!(
            (o.mode, o.duty),
            (Mode::Approach, [0.0; 3]),
            "from the measured pose"
        );
        assert_eq!(o.theta_ref, sagged);
        let mut theta = sagged;
        let mut max_duty: f64 = 0.0;
        let mut outs = Vec::new();
        for _ in 0..5000 {
            k += 1;
            // A sluggish robot: a tenth of the way to the reference per cycle.
            let o = c.update(&meas(theta), k);
            max_duty = o.duty.iter().fold(max_duty, |m, d| m.max(d.abs()));
            theta = [0, 1, 2].map(|j| theta[j] + 0.1 * (o.theta_ref[j] - theta[j]));
            outs.push(o);
            if o.mode == Mode::Running {
                break;
            }
        }
        assert_eq!(
            outs.last().unwrap().mode,
            Mode::Running,
            "the approach ends"
        );
        assert!(max_duty <= cfg.control.approach_max_duty, "{max_duty}");
        assert!(max_duty > 0.0);
        assert!(
            (c.playback_time() - frozen).abs() < 2.0 * PERIOD_S,
            "playback froze"
        );
        assert_eq!(c.fault(), Fault::None);
        // A robot that does not follow: the duty stops at the approach's limit.
        k += 5000;
        let o = (0..1000).fold(c.update(&meas(sagged), k), |_, i| {
            c.update(&meas(sagged), k + 1 + i)
        });
        assert_eq!(o.mode, Mode::Approach);
        assert_eq!(o.duty, [cfg.control.approach_max_duty; 3]);
    }

    /// A stall while paused: the approach ends on the frozen point and the
    /// run is paused again, instead of timing out in Approach.
    #[test]
    fn a_stall_while_paused_reapproaches_and_stays_paused() {
        let traj = rolling(30.0);
        let cfg = Config::default_config();
        let (mut c, out) = playing(&traj, &cfg);
        let mut k = out.len() as u64 - 1;
        let on_path = out.last().unwrap().theta_ref;
        c.request(Request::Pause, k).unwrap();
        assert_eq!(c.update(&meas(on_path), k + 1).mode, Mode::Paused);
        let frozen = c.playback_time();
        k += 2000;
        let sagged = on_path.map(|t| t - 10f64.to_radians());
        assert_eq!(c.update(&meas(sagged), k).mode, Mode::Approach);
        let mut theta = sagged;
        let mut mode = Mode::Approach;
        let limit = (cfg.control.approach_timeout_s * 1000.0) as u64 + 5000;
        for _ in 0..limit {
            k += 1;
            let o = c.update(&meas(theta), k);
            theta = [0, 1, 2].map(|j| theta[j] + 0.1 * (o.theta_ref[j] - theta[j]));
            mode = o.mode;
            if mode != Mode::Approach {
                break;
            }
        }
        assert_eq!((mode, c.fault()), (Mode::Paused, Fault::None));
        assert!((c.playback_time() - frozen).abs() < 1e-12, "still frozen");
        c.request(Request::Resume, k).unwrap();
        assert_eq!(c.update(&meas(theta), k + 1).mode, Mode::Running);
    }

    #[test]
    fn a_silent_link_longer_than_stall_periods_reapproaches_or_faults_by_configuration() {
        let traj = rolling(30.0);
        let mut cfg = Config::default_config();
        for (policy, expect) in [
            (AfterStall::Reapproach, (Mode::Approach, Fault::None)),
            (AfterStall::Fault, (Mode::Fault, Fault::Stall)),
        ] {
            cfg.safety.after_stall = policy;
            let (mut c, out) = playing(&traj, &cfg);
            let theta = out.last().unwrap().theta_ref;
            let mut k = out.len() as u64;
            let stale = Measurement {
                fresh: false,
                ..meas(theta)
            };
            for _ in 0..=cfg.safety.stall_periods {
                k += 1;
                assert_eq!(c.update(&stale, k).mode, Mode::Running);
            }
            k += 1;
            let o = c.update(&meas(theta), k);
            assert_eq!((o.mode, o.fault), expect, "{policy:?}");
        }
    }

    #[test]
    fn joint_limit_and_overcurrent_fault() {
        let traj = rolling(30.0);
        let cfg = Config::default_config();
        let mut c = Controller::new(&traj, &cfg, &robot(), PERIOD_NS);
        c.update(&meas(robot().nominal_joints()), 0);
        c.update(&meas([2.0, 5.0, 2.0]), 1);
        assert_eq!(c.fault(), Fault::JointLimit(2));
        assert_eq!(c.update(&meas([2.0, 5.0, 2.0]), 2).duty, [0.0; 3]);

        let mut c = Controller::new(&traj, &cfg, &robot(), PERIOD_NS);
        let nominal = robot().nominal_joints();
        let hot = Measurement {
            motor_current: 10.0,
            ..meas(nominal)
        };
        for k in 0..u64::from(cfg.safety.motor_current_time_ms) - 1 {
            c.update(&hot, k);
        }
        assert_ne!(c.mode(), Mode::Fault, "a short spike is tolerated");
        c.update(&hot, 1000);
        assert_eq!(c.fault(), Fault::OverCurrent);
    }

    #[test]
    fn requests_are_validated() {
        let traj = rolling(30.0);
        let cfg = Config::default_config();
        let mut c = Controller::new(&traj, &cfg, &robot(), PERIOD_NS);
        assert_eq!(
            c.request(
                Request::SetKp {
                    joint: None,
                    kp_per_deg: 5.0
                },
                0
            ),
            Err(Rejected::KpOutOfRange)
        );
        assert_eq!(
            c.request(
                Request::SetKp {
                    joint: Some(3),
                    kp_per_deg: 0.2
                },
                0
            ),
            Err(Rejected::NoSuchJoint)
        );
        c.request(
            Request::SetKp {
                joint: Some(1),
                kp_per_deg: 0.2,
            },
            0,
        )
        .unwrap();
        assert_eq!(c.kp(), [0.1, 0.2, 0.1]);
        assert_eq!(
            c.request(Request::Pause, 0),
            Err(Rejected::WrongMode),
            "nothing plays yet"
        );
        let out = run_ideal(&mut c, robot().nominal_joints(), 3000);
        let t = out.last().unwrap().playback_s;
        assert_eq!(c.request(Request::Resume, 3000), Err(Rejected::WrongMode));
        c.request(Request::Pause, 3000).unwrap();
        assert_eq!(c.mode(), Mode::Paused, "a pause shows as its own mode");
        assert_eq!(
            c.request(Request::Pause, 3000),
            Err(Rejected::WrongMode),
            "a second pause is not accepted"
        );
        let theta = out.last().unwrap().theta_ref;
        for k in 3001..3500 {
            assert_eq!(c.update(&meas(theta), k).mode, Mode::Paused);
        }
        assert!((c.playback_time() - t).abs() < 0.002);
        c.request(Request::Resume, 3500).unwrap();
        assert_eq!(c.update(&meas(theta), 3500).mode, Mode::Running);
        c.request(Request::Stop, 3501).unwrap();
        let o = c.update(&meas(theta), 3502);
        assert_eq!((o.mode, o.duty), (Mode::Done, [0.0; 3]));
        assert!(c.stopped());
        assert_eq!(c.request(Request::Resume, 3503), Err(Rejected::Finished));
    }

    #[test]
    fn estop_faults_and_keeps_magnets_by_default() {
        let robot = robot();
        let traj = Trajectory::Gait(Gait::new(&robot, GaitKind::Flip, 2));
        let cfg = Config::default_config();
        let mut c = Controller::new(&traj, &cfg, &robot, PERIOD_NS);
        let o = c.update(&meas(robot.nominal_joints()), 0);
        assert!(o.phi_ref.is_nan());
        let o = c.update(&meas(robot.nominal_joints()), 1);
        assert_eq!(o.magnets, [true, true]);
        c.request(Request::EStop, 2).unwrap();
        let o = c.update(&meas(robot.nominal_joints()), 3);
        assert_eq!(
            (o.mode, o.fault, o.duty, o.magnets),
            (Mode::Fault, Fault::EStop, [0.0; 3], [true, true])
        );
    }

    /// Review (2026-12-25): the board's SUPPLY_FAULT and MAGNET_FAULT were
    /// recorded and never acted on. A supply fault stops any run at once; a
    /// magnet driver's fault stops a run with a magnet on (a foot may not
    /// hold), not a rolling one that uses none.
    #[test]
    fn a_supply_fault_stops_every_run_and_a_magnet_fault_one_holding_a_magnet() {
        let robot = robot();
        let cfg = Config::default_config();
        let flagged = |status| Measurement {
            board_status: status,
            ..meas(robot.nominal_joints())
        };
        let roll = rolling(30.0);
        let gait = Trajectory::Gait(Gait::new(&robot, GaitKind::Flip, 2));
        for (traj, status, want) in [
            (&roll, StatusFlags::SUPPLY_FAULT, Fault::SupplyFault),
            (&gait, StatusFlags::SUPPLY_FAULT, Fault::SupplyFault),
            (&roll, StatusFlags::MAGNET_FAULT, Fault::None),
            (&gait, StatusFlags::MAGNET_FAULT, Fault::MagnetFault),
            (
                &gait,
                StatusFlags::WATCHDOG_TRIPPED | StatusFlags::ADC_OVERRUN,
                Fault::None,
            ),
        ] {
            let mut c = Controller::new(traj, &cfg, &robot, PERIOD_NS);
            c.update(&meas(robot.nominal_joints()), 0);
            let o = c.update(&flagged(status), 1);
            assert_eq!(o.fault, want, "{status:?} on {traj:?}");
            if want != Fault::None {
                assert_eq!((o.mode, o.duty), (Mode::Fault, [0.0; 3]));
                assert_eq!(o.fault.flags(), ipc::fault::BOARD_STATUS);
            }
        }
    }

    /// Review (2026-12-25): a board that streamed but applied no COMMAND
    /// (its receive line dead, `last_command_seq` stuck) was driven to the
    /// end of the run. The echo must move within `safety.link_fault_ms` of
    /// samples; a host's own stall (no COMMAND sent) does not count.
    #[test]
    fn samples_whose_command_echo_stands_still_fault_after_the_link_fault_time() {
        let traj = rolling(30.0);
        let cfg = Config::default_config();
        let limit = u64::from(cfg.safety.link_fault_ms); // samples at 1 kHz
        let echoing = |theta, echo| Measurement {
            command_echo: Some(echo),
            ..meas(theta)
        };
        let start = robot().nominal_joints();
        // An echo that moves every sample: no fault in 3 s.
        let mut c = Controller::new(&traj, &cfg, &robot(), PERIOD_NS);
        for k in 0..3000 {
            let o = c.update(&echoing(start, k as u32), k);
            assert_eq!(o.fault, Fault::None, "{k}");
        }
        // One that stops: the fault after `limit` samples of it, not before.
        let mut c = Controller::new(&traj, &cfg, &robot(), PERIOD_NS);
        for k in 0..limit {
            let o = c.update(&echoing(start, 41), k);
            assert_eq!(o.fault, Fault::None, "{k}");
        }
        let o = c.update(&echoing(start, 41), limit);
        assert_eq!((o.mode, o.fault), (Mode::Fault, Fault::CommandsNotApplied));
        assert_eq!(o.fault.flags(), ipc::fault::BOARD_WATCHDOG);
        // A stall of the host (ticks skipped, no COMMAND sent) followed by
        // the board's old echo once, then a moving one: no fault.
        let mut c = Controller::new(&traj, &cfg, &robot(), PERIOD_NS);
        c.update(&echoing(start, 5), 0);
        c.update(&echoing(start, 6), 1);
        let o = c.update(&echoing(start, 6), 2_000);
        assert_ne!(o.fault, Fault::CommandsNotApplied);
        let o = c.update(&echoing(start, 7), 2_001);
        assert_ne!(o.fault, Fault::CommandsNotApplied);
    }

    #[test]
    fn gait_playback_switches_magnets_per_keyframe() {
        let robot = robot();
        let gait = Gait::new(&robot, GaitKind::Inchworm, 2);
        let traj = Trajectory::Gait(gait.clone());
        let cfg = Config::default_config();
        let mut c = Controller::new(&traj, &cfg, &robot, PERIOD_NS);
        let out = run_ideal(&mut c, robot.nominal_joints(), 200_000);
        let mut seen: Vec<[bool; 2]> = out
            .iter()
            .filter(|o| o.mode == Mode::Running)
            .map(|o| o.magnets)
            .collect();
        seen.dedup();
        let mut expected: Vec<[bool; 2]> = gait.keyframes.iter().map(|k| k.magnets).collect();
        expected.dedup();
        assert_eq!(seen, expected);
    }

    /// Issue 19: the period is the loop's (`LoopParams::period_ns`), not a
    /// constant: at 2 ms the path plays in the same seconds in half the
    /// ticks, and a silent link faults after the same milliseconds.
    #[test]
    fn durations_follow_the_loops_period() {
        let traj = rolling(30.0);
        let cfg = Config::default_config();
        let period_s = 0.002;
        let mut c = Controller::new(&traj, &cfg, &robot(), 2_000_000);
        assert_eq!(c.p.period_s, period_s);
        let out = run_ideal(&mut c, [2.0, 2.1, 2.2], 100_000);
        let running = out.iter().filter(|o| o.mode == Mode::Running).count() as f64 * period_s;
        assert!((running - 12.0).abs() < 0.01, "{running}");
        let hold = out.iter().filter(|o| o.mode == Mode::Holding).count() as f64 * period_s;
        assert!((hold - cfg.control.hold_s).abs() < 0.01, "{hold}");

        let (mut c, out) = {
            let mut c = Controller::new(&traj, &cfg, &robot(), 2_000_000);
            let out = run_ideal(&mut c, robot().nominal_joints(), 3000);
            (c, out)
        };
        let mut tick = out.len() as u64 - 1;
        let stale = Measurement {
            fresh: false,
            ..meas(out.last().unwrap().theta_ref)
        };
        let ticks_to_fault = (0..)
            .find(|_| {
                tick += 1;
                c.update(&stale, tick).mode == Mode::Fault
            })
            .unwrap();
        assert_eq!(c.fault(), Fault::LinkLost);
        assert_eq!(
            (ticks_to_fault + 1) * 2,
            u64::from(cfg.safety.link_fault_ms),
            "{ticks_to_fault} ticks of 2 ms"
        );
    }
}
