//! The 1 kHz loop, generic over the clock and the bus, over any [`Plant`].
//! Each cycle has five phases; only the middle three are the control path:
//!
//! ```text
//! pace    clock_nanosleep(TIMER_ABSTIME) to the next deadline, count misses
//! sense   board.read()            -> Sensed (newest sample, calibrated)
//! decide  requests, safety, strategy.update() -> Output
//! act     board.write(command)
//! report  state_for_cycle(..) -> publish; events; account timing
//! ```
//!
//! Everything it needs is allocated before the first cycle; a cycle allocates
//! nothing, locks nothing, logs nothing and never waits on a subscriber (the
//! zero-allocation test runs it under a counting allocator). Everything that
//! steers a run is an input: the plant's samples, and the operator's
//! requests (stop signal, rdb/control), each applied at a known cycle.
//!
//! What decides is a [`Strategy`]: the trajectory's controller, or `rdbd
//! calibrate`'s jogs and readings; pacing, safety and reporting are the
//! loop's, the same for both.

pub mod cycle;
pub mod requests;
pub mod strategy;

use crate::bus::{Bus, NullBus};
use crate::controller::{is_final, Controller, Fault, Measurement, Output};
use crate::stats::RunStats;
use crate::timing::{Clock, Pacer, Wake};
use cycle::{state_for_cycle, wire_duty, CycleRecord, Power, ReadOutcome, Sensed, Totals};
use drivers::protocol::Magnets;
use drivers::{Board, Calibration, Plant, RawCommand};
use ipc::{CycleTiming, Event, EventKind, Mode};
use model::Kinematics;
use requests::{Ack, Acks, NoOperator, Operator};
pub use strategy::Strategy;

/// The loop's period: 1 kHz.
pub const PERIOD_NS: u64 = 1_000_000;

/// The simulator's seed when `rdbd --loopback` is given no `--seed`: the
/// run `rdbd --traj 8mm_10dps` and `make run` play, which
/// experiment/tests/paper_outcomes.rs pins.
pub const DEFAULT_SIM_SEED: u64 = 1;

/// Cycles of zero output sent after a run ends, so the board sees them.
pub const DRAIN_CYCLES: u32 = 20;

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
    /// Stop in order after this many cycles even if the trajectory is not done.
    pub max_cycles: Option<u64>,
    /// End the loop after this many cycles, whatever the mode: a replay's
    /// recording has no more.
    pub cycle_limit: Option<u64>,
    /// The strategy learns of a late wake-up's skipped deadlines on that
    /// cycle (`Measurement::missed`), so the cycle that ends a stall sends
    /// the stall's answer. Off only to replay recordings made before
    /// (their plan says), whose loop saw the skip one cycle later.
    pub stall_seen_at_wake: bool,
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
            period_ns: PERIOD_NS,
            run_id,
            supply_v: config.supply.voltage_v,
            pwm_full_scale: drivers::protocol::PWM_FULL_SCALE,
            max_consecutive_overruns: config.safety.max_consecutive_overruns,
            drain_cycles: DRAIN_CYCLES,
            max_cycles: None,
            cycle_limit: None,
            stall_seen_at_wake: true,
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
    sim: sim::SimParams,
    seed: u64,
) -> RunStats {
    let calibration = Calibration::default();
    let mut board = sim::SimBoard::new(sim::SimRobot::new(sim, robot, calibration.clone(), seed))
        .expect("the simulated board handshakes");
    let params = LoopParams::new(calibration, robot, config, seed);
    let mut controller = Controller::new(trajectory, config, robot, params.period_ns);
    let mut stats = RunStats::new(params.period_ns);
    run_loop(
        &mut Plant::Simulated(&mut board),
        &mut crate::timing::SimulatedClock::default(),
        &mut NullBus,
        &mut NoOperator,
        &mut controller,
        &params,
        &mut stats,
    );
    stats
}

/// What the loop carries from one cycle to the next (besides the
/// strategy's own state): the newest measurement, the run's totals, and
/// what it last told readers.
struct Carry {
    sensed: Sensed,
    totals: Totals,
    previous_mode: Mode,
    previous_fault: Fault,
    /// The previous cycle's publish took this long (a cycle cannot time its
    /// own publish).
    previous_publish_ns: u64,
    acks: Acks,
}

/// The loop. Returns when the strategy reaches Done or Fault, after
/// `drain_cycles` more cycles of zero output.
pub fn run_loop<C: Clock, X: Bus + ?Sized, O: Operator + ?Sized, S: Strategy + ?Sized>(
    plant: &mut Plant<'_>,
    clock: &mut C,
    bus: &mut X,
    operator: &mut O,
    strategy: &mut S,
    params: &LoopParams,
    stats: &mut RunStats,
) {
    let start = clock.now_ns();
    let mut pacer = Pacer::new(params.period_ns, start);
    let mut carry = Carry {
        sensed: Sensed::default(),
        totals: Totals::default(),
        previous_mode: Mode::Idle,
        previous_fault: Fault::None,
        previous_publish_ns: 0,
        acks: Acks::default(),
    };
    let mut drain_left = params.drain_cycles;
    let mut cycle: u64 = 0;

    loop {
        // pace
        let wake = pacer.wait(clock);
        let tick = (wake.deadline_ns - start) / params.period_ns;
        if wake.missed > 0 {
            if let Some(sim) = plant.sim() {
                sim.skip_periods(wake.missed);
            }
        }

        // sense
        let t_sense = clock.now_ns();
        let read = sense(plant.board(), &params.calibration, &mut carry.sensed);

        // decide
        let t_decide = clock.now_ns();
        let measurement = Measurement {
            fresh: read == ReadOutcome::Fresh,
            theta: carry.sensed.theta,
            motor_current: carry.sensed.motor_current_a,
            board_status: carry.sensed.raw.status,
            command_echo: Some(carry.sensed.raw.last_command_seq),
            missed: if params.stall_seen_at_wake {
                wake.missed
            } else {
                0
            },
        };
        carry.acks.clear();
        take_requests(strategy, operator, cycle, tick, &mut carry.acks);
        if pacer.consecutive_overruns() >= params.max_consecutive_overruns {
            strategy.fail(Fault::Overrun, tick);
        }
        let out = strategy.update(&measurement, &carry.sensed.raw, tick);

        // act
        let t_act = clock.now_ns();
        let command = RawCommand {
            duty: wire_duty(out.duty, params.pwm_full_scale),
            magnets: Magnets::new(out.magnets[0], out.magnets[1]),
        };
        let write_error = plant.board().write(&command).err().map(|e| e.kind());

        // report
        let t_report = clock.now_ns();
        let fresh_lost = if read == ReadOutcome::Fresh {
            carry.sensed.raw.lost
        } else {
            0
        };
        let power = Power::of(&carry.sensed, params.supply_v);
        let span_s = (params.period_ns * (wake.missed + 1)) as f64 * 1e-9;
        carry
            .totals
            .add(power, span_s, out.link_stale, wake.missed, fresh_lost);
        let truth = plant.truth();
        let link = plant.board_ref().health();
        let state = state_for_cycle(&CycleRecord {
            run_id: params.run_id,
            cycle,
            tick,
            period_ns: params.period_ns,
            wake: &wake,
            sensed: &carry.sensed,
            read,
            write_error,
            link: &link,
            output: &out,
            command: &command,
            kp: strategy.kp(),
            // The scene draws the robot in this same frame (model::scene).
            psi: params.kinematics.psi(&carry.sensed.theta, out.phi_ref),
            truth,
            power,
            totals: &carry.totals,
            timing: CycleTiming {
                wake_latency_ns: wake.latency_ns,
                read_ns: t_decide - t_sense,
                update_ns: t_act - t_decide,
                write_ns: t_report - t_act,
                publish_ns: carry.previous_publish_ns,
            },
        });
        bus.publish_state(&state);
        let t_published = clock.now_ns();
        carry.previous_publish_ns = t_published - t_report;
        publish_events(bus, params.run_id, cycle, &wake, &out, &mut carry);
        let timing = CycleTiming {
            publish_ns: carry.previous_publish_ns,
            ..state.timing
        };
        stats.record_cycle(&wake, &state, &out, truth.as_ref(), &timing);
        strategy.reported(&state, truth.as_ref());
        cycle += 1;

        // end of the run?
        let over_budget = params.max_cycles.is_some_and(|m| cycle >= m);
        if over_budget && !is_final(out.mode) {
            strategy.stop(tick);
        }
        if is_final(out.mode) {
            if drain_left == 0 {
                break;
            }
            drain_left -= 1;
        }
        if params.cycle_limit.is_some_and(|n| cycle >= n) {
            break;
        }
    }
    stats.wall_ns = clock.now_ns() - start;
    stats.acks_unrecorded = carry.acks.dropped;
    stats.finish(
        pacer.executed(),
        pacer.missed_total(),
        carry.totals.motor_energy_j,
        carry.totals.magnet_energy_j,
    );
}

/// Sense: takes the newest sample, if one came, through the calibration.
fn sense(board: &mut dyn Board, calibration: &Calibration, sensed: &mut Sensed) -> ReadOutcome {
    match board.read() {
        Ok(Some(sample)) => {
            sensed.update(sample, calibration);
            ReadOutcome::Fresh
        }
        Ok(None) => ReadOutcome::Nothing,
        // A lost link shows as missing samples: the controller zeroes PWM
        // after `link_stale_ticks` and faults after `link_fault_ms`.
        Err(e) => ReadOutcome::Failed(e.kind()),
    }
}

/// Decide, first half: the operator's requests due at this cycle, applied
/// to the strategy at `tick` and remembered for the record.
fn take_requests<O: Operator + ?Sized, S: Strategy + ?Sized>(
    strategy: &mut S,
    operator: &mut O,
    cycle: u64,
    tick: u64,
    acks: &mut Acks,
) {
    operator.requests(cycle, &mut |request, source| {
        let response = strategy.answer(request, tick);
        acks.push(Ack {
            request: *request,
            response,
            source,
        });
        response
    });
}

/// Report, events: mode changes, newly latched faults, and the requests
/// handled this cycle.
fn publish_events<X: Bus + ?Sized>(
    bus: &mut X,
    run_id: u64,
    cycle: u64,
    wake: &Wake,
    out: &Output,
    carry: &mut Carry,
) {
    for ack in carry.acks.iter() {
        bus.publish_event(&ack.event(run_id, cycle, wake.now_ns));
    }
    if out.mode != carry.previous_mode {
        let mut e = Event::new(EventKind::ModeChange, run_id, cycle, wake.now_ns);
        e.key = out.mode as u8;
        e.code = u32::from(carry.previous_mode as u8);
        bus.publish_event(&e);
        carry.previous_mode = out.mode;
    }
    if out.fault != carry.previous_fault {
        let mut e = Event::new(EventKind::Fault, run_id, cycle, wake.now_ns);
        e.code = out.fault.flags();
        e.set_text(out.fault.describe());
        bus.publish_event(&e);
        carry.previous_fault = out.fault;
    }
}
