//! The 1 kHz loop, generic over the board, the clock and the bus:
//!
//! ```text
//! clock_nanosleep(TIMER_ABSTIME) -> board.read() -> controller.update()
//!   -> board.write() -> publish(State) -> account timing
//! ```
//!
//! Everything it needs is allocated before the first cycle; a cycle allocates
//! nothing, locks nothing, logs nothing and never waits on a subscriber (the
//! zero-allocation test runs it under a counting allocator).

use crate::controller::{is_final, Controller, Fault, Measurement, Rejected, Request};
use crate::stats::RunStats;
use crate::timing::{Clock, Pacer};
use drivers::protocol::Magnets;
use drivers::{Board, Calibration, RawCommand, RawSample};
use ipc::{
    ControlKind, ControlRequest, ControlResponse, Event, EventKind, Mode, RejectReason, State,
};
use model::Kinematics;
use std::sync::atomic::{AtomicU8, Ordering};

/// Where the loop publishes and takes operator requests from. The iceoryx2
/// implementation lives in `bus.rs`; tests use their own.
pub trait Bus {
    /// Publishes one cycle's state. Must not block or allocate.
    fn publish_state(&mut self, state: &State);
    /// Publishes an event (mode change, fault, run start/end). Must not block.
    fn publish_event(&mut self, event: &Event);
    /// Hands each pending control request to `handle` and sends its answer.
    /// Must not block; called every cycle.
    fn poll_requests(&mut self, handle: &mut dyn FnMut(&ControlRequest) -> ControlResponse);
}

/// A bus that drops everything (for `--no-ipc` and tests).
#[derive(Debug, Default)]
pub struct NullBus;

impl Bus for NullBus {
    fn publish_state(&mut self, _: &State) {}
    fn publish_event(&mut self, _: &Event) {}
    fn poll_requests(&mut self, _: &mut dyn FnMut(&ControlRequest) -> ControlResponse) {}
}

/// Turns a shared-memory control request into a controller request, applies
/// it, and says what happened.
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
            Rejected::Finished => RejectReason::WrongMode,
        })
    });
    match result {
        Ok(()) => ControlResponse::accepted(r.id, controller.mode(), kp(controller)),
        Err(why) => ControlResponse::rejected(r.id, why, controller.mode(), kp(controller)),
    }
}

/// Set from signal handlers: 0 nothing, 1 orderly stop, 2 e-stop.
pub static STOP_REQUEST: AtomicU8 = AtomicU8::new(0);
pub const STOP_ORDERLY: u8 = 1;
pub const STOP_NOW: u8 = 2;

/// Fixed inputs of a run.
#[derive(Debug, Clone)]
pub struct LoopParams {
    /// ADC counts to angles and currents.
    pub calibration: Calibration,
    /// For ψ of the measured joints.
    pub kinematics: Kinematics,
    pub period_ns: u64,
    pub run_id: u64,
    pub supply_v: f64,
    pub pwm_full_scale: i16,
    pub max_consecutive_overruns: u32,
    /// Cycles of zero output sent after the run ends, so the board sees them.
    pub drain_cycles: u32,
    /// Stop after this many cycles even if the trajectory is not done.
    pub max_cycles: Option<u64>,
}

impl LoopParams {
    /// A run at 1 kHz with the configuration's supply and overrun limit, 20
    /// cycles of zero output after the end, and no cycle budget.
    pub fn new(
        calibration: Calibration,
        robot: &model::Robot,
        config: &crate::config::Config,
        run_id: u64,
    ) -> LoopParams {
        LoopParams {
            calibration,
            kinematics: Kinematics::new(robot),
            period_ns: 1_000_000,
            run_id,
            supply_v: config.supply.voltage_v,
            pwm_full_scale: drivers::protocol::PWM_FULL_SCALE,
            max_consecutive_overruns: config.safety.max_consecutive_overruns,
            drain_cycles: 20,
            max_cycles: None,
        }
    }
}

/// One experiment in batch mode: the real loop and controller over the
/// simulated robot and board, on a simulated clock, as fast as the CPU goes
/// (a 36 s run takes well under a second in release).
pub fn run_simulated(
    trajectory: &model::Trajectory,
    robot: &model::Robot,
    config: &crate::config::Config,
    sim: drivers::SimParams,
    seed: u64,
) -> RunStats {
    let calibration = Calibration::default();
    let mut board = drivers::SimBoard::new(drivers::SimRobot::new(
        sim,
        robot,
        calibration.clone(),
        seed,
    ))
    .expect("the simulated board handshakes");
    let mut controller = Controller::new(trajectory, config, robot);
    let params = LoopParams::new(calibration, robot, config, seed);
    let mut stats = RunStats::new(params.period_ns);
    run_loop(
        &mut board,
        &mut crate::timing::SimulatedClock::default(),
        &mut NullBus,
        &mut controller,
        &params,
        &mut stats,
    );
    stats
}

/// The loop. Returns when the controller reaches Done or Fault (plus the drain),
/// or on an e-stop.
pub fn run_loop<B: Board + ?Sized, C: Clock, X: Bus + ?Sized>(
    board: &mut B,
    clock: &mut C,
    bus: &mut X,
    controller: &mut Controller<'_>,
    params: &LoopParams,
    stats: &mut RunStats,
) {
    let (calibration, kinematics) = (&params.calibration, &params.kinematics);
    let start = clock.now_ns();
    let mut pacer = Pacer::new(params.period_ns, start);
    let mut state = State {
        run_id: params.run_id,
        ..State::default()
    };
    let mut last_raw = RawSample::default();
    let mut measurement = Measurement::default();
    let mut previous_mode = Mode::Idle;
    let mut previous_fault = Fault::None;
    let mut drain_left = params.drain_cycles;
    let mut cycle: u64 = 0;
    let mut lost_total: u64 = 0;
    let dt_s = params.period_ns as f64 * 1e-9;
    let full_scale = f64::from(params.pwm_full_scale);

    loop {
        let wake = pacer.wait(clock);
        let tick = (wake.deadline_ns - start) / params.period_ns;

        if wake.missed > 0 {
            board.skip_periods(wake.missed);
        }
        let t_read = clock.now_ns();
        measurement.fresh = false;
        match board.read() {
            Ok(Some(s)) => {
                last_raw = s;
                lost_total += u64::from(s.lost);
                measurement.fresh = true;
                measurement.theta = calibration.joint_angles(s.pots);
                let (motor, magnet) = calibration.currents(s.motor_shunt, s.magnet_shunt);
                measurement.motor_current = motor;
                state.motor_current_a = motor;
                state.magnet_current_a = magnet;
            }
            Ok(None) => {}
            // A lost link shows as missing samples: the controller zeroes PWM
            // after `link_stale_cycles` and faults after `link_fault_ms`.
            Err(_) => stats.board_errors += 1,
        }
        let t_update = clock.now_ns();

        match STOP_REQUEST.load(Ordering::Relaxed) {
            STOP_NOW => {
                let _ = controller.request(Request::EStop, tick);
            }
            STOP_ORDERLY => {
                let _ = controller.request(Request::Stop, tick);
            }
            _ => {}
        }
        bus.poll_requests(&mut |r| answer(controller, r, tick));
        if pacer.consecutive_overruns() >= params.max_consecutive_overruns {
            controller.fail(Fault::Overrun, tick);
        }
        let out = controller.update(&measurement, tick);
        let t_write = clock.now_ns();

        let mut duty_wire = [0i16; 3];
        for j in 0..3 {
            duty_wire[j] = (out.duty[j] * full_scale).round() as i16;
        }
        let magnets = Magnets::new(out.magnets[0], out.magnets[1]);
        if board
            .write(&RawCommand {
                duty: duty_wire,
                magnets,
            })
            .is_err()
        {
            stats.board_errors += 1;
        }
        let t_publish = clock.now_ns();

        // Energy over the time this cycle stands for (missed periods included).
        let span_s = dt_s * (wake.missed + 1) as f64;
        state.motor_power_w = params.supply_v * state.motor_current_a;
        state.magnet_power_w = params.supply_v * state.magnet_current_a;
        state.motor_energy_j += state.motor_power_w * span_s;
        state.magnet_energy_j += state.magnet_power_w * span_s;

        let truth = board.sim_truth();
        let phi_for_ground = if out.phi_ref.is_nan() {
            0.0
        } else {
            out.phi_ref
        };
        let cg = kinematics.cg_offset_at(&measurement.theta, phi_for_ground);
        state.cycle = cycle;
        state.t_ns = wake.now_ns;
        state.t_run_ns = tick * params.period_ns;
        state.theta_ref = out.theta_ref;
        state.theta_meas = measurement.theta;
        for j in 0..3 {
            state.error[j] = out.theta_ref[j] - measurement.theta[j];
            state.duty[j] = out.duty[j] as f32;
        }
        state.kp = controller.kp().map(|k| k as f32);
        state.phi_ref = out.phi_ref;
        state.psi = cg.angle;
        state.mode = out.mode as u8;
        state.magnets = magnets.bits();
        state.cmd_duty = duty_wire;
        state.fault_flags = out.fault.flags()
            | if out.link_stale {
                ipc::fault::LINK_LOST
            } else {
                0
            };
        state.board_seq = last_raw.seq;
        state.board_time_us = last_raw.board_time_us;
        state.board_last_command_seq = last_raw.last_command_seq;
        state.raw_pots = last_raw.pots;
        state.raw_motor_shunt = last_raw.motor_shunt;
        state.raw_magnet_shunt = last_raw.magnet_shunt;
        state.board_status = last_raw.status.bits();
        state.missed_cycles = pacer.missed_total();
        state.samples_lost = lost_total;
        state.timing.wake_latency_ns = wake.latency_ns;
        state.timing.read_ns = t_update - t_read;
        state.timing.update_ns = t_write - t_update;
        state.timing.write_ns = t_publish - t_write;
        if let Some(t) = truth {
            state.has_truth = 1;
            state.phi_true = t.phi;
            state.travel_mm = t.distance_mm;
        }
        bus.publish_state(&state);
        let t_done = clock.now_ns();
        state.timing.publish_ns = t_done - t_publish;

        if out.mode != previous_mode {
            let mut e = Event::new(EventKind::ModeChange, params.run_id, cycle, wake.now_ns);
            e.key = out.mode as u8;
            e.code = u32::from(previous_mode as u8);
            bus.publish_event(&e);
            previous_mode = out.mode;
        }
        if out.fault != previous_fault {
            let mut e = Event::new(EventKind::Fault, params.run_id, cycle, wake.now_ns);
            e.code = out.fault.flags();
            e.set_text(out.fault.describe());
            bus.publish_event(&e);
            previous_fault = out.fault;
        }

        stats.record_cycle(&wake, &state, &out, truth.as_ref(), t_done - t_read);
        cycle += 1;

        let estop = STOP_REQUEST.load(Ordering::Relaxed) == STOP_NOW;
        let over_budget = params.max_cycles.is_some_and(|m| cycle >= m);
        if over_budget && !is_final(out.mode) {
            let _ = controller.request(Request::Stop, tick);
        }
        if is_final(out.mode) {
            if drain_left == 0 || estop {
                break;
            }
            drain_left -= 1;
        }
    }
    stats.wall_ns = clock.now_ns() - start;
    stats.finish(
        pacer.executed(),
        pacer.missed_total(),
        state.motor_energy_j,
        state.magnet_energy_j,
    );
}
