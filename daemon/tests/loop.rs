//! The real loop (`run_loop`) over the real simulated board, in batch mode on a
//! simulated clock: a full revolution with the modes in order, PWM zero
//! within three cycles of a lost link and then a fault, a stall counted as
//! missed ticks without a catch-up burst, and no allocation after start-up
//! (with the ring bus to real shared memory too).

use daemon::bus::{Bus, NullBus};
use daemon::config::Config;
use daemon::controller::{Controller, Fault};
use daemon::run::requests::NoOperator;
use daemon::run::{run_loop, LoopParams};
use daemon::stats::RunStats;
use daemon::timing::SimulatedClock;
use drivers::{
    Board, BoardError, Calibration, LinkHealth, Plant, RawCommand, RawSample, SimHooks, SimTruth,
};
use ipc::{Event, Mode, State};
use model::{Robot, Trajectory};
use sim::SimBoard;

fn params(robot: &Robot) -> LoopParams {
    LoopParams {
        run_id: 7,
        drain_cycles: 5,
        ..LoopParams::new(Calibration::default(), robot, &Config::default_config(), 7)
    }
}

fn trajectory(robot: &Robot, name: &str) -> Trajectory {
    traj::load(
        name,
        robot,
        &traj::PathCache::disabled(),
        model::Objective::MinArticulation,
    )
    .unwrap()
    .trajectory
}

/// What every test here runs: the shipped robot and configuration playing
/// 8mm_30dps.
struct Rig {
    robot: Robot,
    traj: Trajectory,
    config: Config,
}

fn rig() -> Rig {
    let robot = Robot::default_rdb();
    Rig {
        traj: trajectory(&robot, "8mm_30dps"),
        config: Config::default_config(),
        robot,
    }
}

/// Keeps every published state (allocates: only for tests that do not count).
#[derive(Default)]
struct Recorder {
    states: Vec<State>,
    events: Vec<Event>,
}

impl Bus for Recorder {
    fn publish_state(&mut self, s: &State) {
        self.states.push(*s);
    }
    fn publish_event(&mut self, e: &Event) {
        self.events.push(*e);
    }
}

#[test]
fn loopback_8mm_30dps_rolls_a_full_revolution() {
    let Rig {
        robot,
        traj,
        config,
    } = rig();
    let mut controller = Controller::new(&traj, &config, &robot, daemon::run::PERIOD_NS);
    let mut board = SimBoard::default_rdb(1);
    let mut stats = RunStats::new(1_000_000);
    let mut bus = Recorder::default();
    run_loop(
        &mut Plant::Simulated(&mut board),
        &mut SimulatedClock::default(),
        &mut bus,
        &mut NoOperator,
        &mut controller,
        &params(&robot),
        &mut stats,
    );
    assert_eq!(controller.fault(), Fault::None);
    assert_eq!(stats.final_mode, Some(Mode::Done));
    assert!(
        stats.phi_max.to_degrees() > 330.0,
        "max φ {:.1}°",
        stats.phi_max.to_degrees()
    );
    // Every cycle published, indices consecutive.
    assert!(bus.states.windows(2).all(|w| w[1].cycle == w[0].cycle + 1));
    assert_eq!(bus.states.len() as u64, stats.executed);
    assert!(stats.motor_energy_j > 1.0);
    let modes: Vec<u8> = bus
        .events
        .iter()
        .filter(|e| e.kind == ipc::EventKind::ModeChange as u8)
        .map(|e| e.key)
        .collect();
    assert_eq!(
        modes,
        [Mode::Approach, Mode::Running, Mode::Holding, Mode::Done].map(|m| m as u8)
    );
}

/// The real simulated board, cut off after `cut_after` reads: it then
/// returns no samples (a pulled cable) and remembers what it was told.
struct Unplugged {
    inner: SimBoard,
    reads: u64,
    cut_after: u64,
    written: Vec<(u64, RawCommand)>,
}

impl Board for Unplugged {
    fn read(&mut self) -> Result<Option<RawSample>, BoardError> {
        self.reads += 1;
        let s = self.inner.read()?;
        Ok(if self.reads > self.cut_after { None } else { s })
    }
    fn write(&mut self, c: &RawCommand) -> Result<(), BoardError> {
        self.written.push((self.reads, *c));
        self.inner.write(c)
    }
    fn health(&self) -> LinkHealth {
        self.inner.health()
    }
    fn hello(&self) -> Option<drivers::protocol::Hello> {
        self.inner.hello()
    }
}

impl SimHooks for Unplugged {
    fn truth(&self) -> SimTruth {
        self.inner.truth()
    }
    fn skip_periods(&mut self, n: u64) {
        self.inner.skip_periods(n)
    }
}

#[test]
fn loss_of_the_link_zeroes_pwm_within_three_cycles_then_faults() {
    let Rig {
        robot,
        traj,
        config,
    } = rig();
    let mut controller = Controller::new(&traj, &config, &robot, daemon::run::PERIOD_NS);
    let cut = 3000;
    let mut board = Unplugged {
        inner: SimBoard::default_rdb(2),
        reads: 0,
        cut_after: cut,
        written: Vec::new(),
    };
    let mut stats = RunStats::new(1_000_000);
    run_loop(
        &mut Plant::Simulated(&mut board),
        &mut SimulatedClock::default(),
        &mut NullBus,
        &mut NoOperator,
        &mut controller,
        &params(&robot),
        &mut stats,
    );
    // Before the cut the servo was working (non-zero duty on some joint).
    assert!(board
        .written
        .iter()
        .any(|(r, c)| *r <= cut && c.duty != [0; 3]));
    let first_zero = board
        .written
        .iter()
        .find(|(r, c)| *r > cut && c.duty == [0; 3])
        .map(|(r, _)| r - cut)
        .unwrap();
    assert!(
        first_zero <= 3,
        "PWM zero {first_zero} cycles after the last sample"
    );
    assert!(board
        .written
        .iter()
        .filter(|(r, _)| *r > cut + 3)
        .all(|(_, c)| c.duty == [0; 3]));
    assert_eq!(controller.fault(), Fault::LinkLost);
}

#[test]
fn a_187_ms_stall_is_counted_as_missed_ticks_without_a_burst() {
    let Rig {
        robot,
        traj,
        config,
    } = rig();
    let mut controller = Controller::new(&traj, &config, &robot, daemon::run::PERIOD_NS);
    let mut board = SimBoard::default_rdb(3);
    let mut stats = RunStats::new(1_000_000);
    let mut bus = Recorder::default();
    let mut clock = SimulatedClock {
        now: 0,
        stalls: vec![(4_000_000_000, 187_000_000)],
    };
    let p = LoopParams {
        max_cycles: Some(6000),
        ..params(&robot)
    };
    run_loop(
        &mut Plant::Simulated(&mut board),
        &mut clock,
        &mut bus,
        &mut NoOperator,
        &mut controller,
        &p,
        &mut stats,
    );
    assert_eq!(stats.missed, 187);
    // The lockstep simulator was advanced over the stall: its time is the loop's.
    let sim_ms = (board.truth().time_s * 1000.0).round() as u64;
    assert!(
        sim_ms.abs_diff(stats.executed + stats.missed) <= 2,
        "sim {sim_ms} ms vs loop {} periods",
        stats.executed + stats.missed
    );
    // No burst: consecutive published cycles are one period apart in time,
    // except across the stall itself.
    let gaps: Vec<u64> = bus
        .states
        .windows(2)
        .map(|w| w[1].t_ns - w[0].t_ns)
        .collect();
    assert_eq!(gaps.iter().filter(|&&g| g != 1_000_000).count(), 1);
    assert!(gaps.contains(&188_000_000));
    // Ticks count from 1 (the first deadline is one period after the start).
    assert_eq!(
        stats.executed + stats.missed,
        bus.states.last().unwrap().t_run_ns / 1_000_000
    );
    // And by the clock: the loop ran exactly that many periods.
    assert_eq!(stats.wall_ns / 1_000_000, stats.executed + stats.missed);
}

/// The allocations of this thread while the loop runs `strategy` over
/// `board` in batch (simulated clock, no bus, no operator).
fn batch_allocations<S: daemon::run::Strategy>(
    board: &mut SimBoard,
    strategy: &mut S,
    p: &LoopParams,
    stats: &mut RunStats,
) -> allocation_counter::AllocationInfo {
    let mut clock = SimulatedClock::default();
    allocation_counter::measure(|| {
        run_loop(
            &mut Plant::Simulated(board),
            &mut clock,
            &mut NullBus,
            &mut NoOperator,
            strategy,
            p,
            stats,
        );
    })
}

#[track_caller]
fn assert_allocated_nothing(info: &allocation_counter::AllocationInfo, stats: &RunStats) {
    assert_eq!(
        info.count_total, 0,
        "{} allocations ({} bytes) in {} cycles",
        info.count_total, info.bytes_total, stats.executed
    );
}

#[test]
fn the_loop_allocates_nothing_after_start_up() {
    let Rig {
        robot,
        traj,
        config,
    } = rig();
    let p = LoopParams {
        max_cycles: Some(3000),
        ..params(&robot)
    };
    // Warm up once so lazily initialised statics (none expected) are set.
    for round in 0..2 {
        let mut controller = Controller::new(&traj, &config, &robot, daemon::run::PERIOD_NS);
        let mut board = SimBoard::default_rdb(4);
        let mut stats = RunStats::new(1_000_000);
        let info = batch_allocations(&mut board, &mut controller, &p, &mut stats);
        assert!(stats.executed >= 3000);
        if round == 1 {
            assert_allocated_nothing(&info, &stats);
        }
    }
}

#[test]
fn publishing_over_real_shared_memory_allocates_nothing_on_the_loop_thread() {
    let Rig {
        robot,
        traj,
        config,
    } = rig();
    let p = LoopParams {
        max_cycles: Some(2000),
        ..params(&robot)
    };
    let prefix = ipc::ServicePrefix::new(&format!("rdbtestalloc{}", std::process::id())).unwrap();
    let (mut bus, _control, thread) = daemon::bus::spawn_bus_thread(prefix.clone(), None).unwrap();
    // A reader attached, as rdb-log would be.
    let (node, _) = ipc::create_node("alloc-reader").unwrap();
    let reader =
        ipc::state_subscriber(&node, &prefix, ipc::SubscribeOptions::STATE_LOGGER).unwrap();
    let mut received = 0u64;
    let mut pushed = 0u64;
    for round in 0..2 {
        let mut controller = Controller::new(&traj, &config, &robot, daemon::run::PERIOD_NS);
        let mut board = SimBoard::default_rdb(5);
        let mut stats = RunStats::new(1_000_000);
        // Real time, so the bus thread keeps up as it would in a run.
        let mut clock = daemon::timing::MonotonicClock;
        // allocation-counter counts this thread only: the bus thread's iceoryx2
        // allocations are not the loop's.
        let info = allocation_counter::measure(|| {
            run_loop(
                &mut Plant::Simulated(&mut board),
                &mut clock,
                &mut bus,
                &mut NoOperator,
                &mut controller,
                &p,
                &mut stats,
            );
        });
        if round == 1 {
            assert_allocated_nothing(&info, &stats);
        }
        pushed += stats.executed;
        reader.drain(|_| received += 1).unwrap();
    }
    let counters = thread.counters.clone();
    assert_eq!(thread.finish().panicked, None);
    reader.drain(|_| received += 1).unwrap();
    assert_eq!(
        counters
            .states_dropped
            .load(std::sync::atomic::Ordering::Relaxed),
        0
    );
    let published = counters
        .states_published
        .load(std::sync::atomic::Ordering::Relaxed);
    let failed = counters
        .states_publish_failed
        .load(std::sync::atomic::Ordering::Relaxed);
    // Every state the loop pushed reached shared memory (a loaded machine may
    // end a run early on overruns; the count is what the loop executed).
    assert_eq!(published, pushed, "published {published}, refused {failed}");
    assert!(received >= 1000, "the reader got {received} states");
}

/// `rdbd calibrate`'s decide phase on the same loop: a session on another
/// thread asks for a reading, a jog and a reading through the link's rings,
/// then hangs up; the loop thread allocates nothing meanwhile and ends Done.
#[test]
fn a_calibration_allocates_nothing_on_the_loop_thread() {
    use daemon::calibrate::{link, EarlyStop, Limits};
    use daemon::run::Strategy;
    let robot = Robot::default_rdb();
    let config = Config::default_config();
    let p = params(&robot);
    for round in 0..2 {
        let (mut session, mut calibrator) = link(Limits {
            calibration: Calibration::default(),
            jog_current_limit_a: config.safety.motor_current_limit_a,
            pwm_full_scale: p.pwm_full_scale,
            safety: config.safety.clone(),
            period_ns: p.period_ns,
        });
        let mut board = SimBoard::default_rdb(6);
        let mut stats = RunStats::new(1_000_000);
        let operator = std::thread::spawn(move || {
            let (before, _) = session.collect(50).unwrap();
            let early: Option<EarlyStop> = session.jog(0, 2000, 200).unwrap();
            let (after, _) = session.collect(50).unwrap();
            (before, early, after)
        });
        let info = batch_allocations(&mut board, &mut calibrator, &p, &mut stats);
        let (before, early, after) = operator.join().unwrap();
        assert_eq!(early, None);
        assert!(
            after.mean[0] > before.mean[0] + 10.0,
            "the jog moved joint 1: {before:?} -> {after:?}"
        );
        assert_eq!(stats.final_mode, Some(Mode::Done));
        assert_eq!(calibrator.fault(), Fault::None);
        if round == 1 {
            assert_allocated_nothing(&info, &stats);
        }
    }
}

/// A live run's loop over the real serial driver, whose link drops and comes
/// back: `rdb-sim --pty` on a symlinked path hangs up after 2 s and is back
/// 200 ms later on a new pty, and the loop (monotonic clock, as live) runs
/// across it without an allocation: the board's errors are prebuilt and the
/// port is reopened on SerialBoard's own thread (drivers/src/serial/reopen.rs).
#[test]
fn a_run_whose_link_drops_and_comes_back_allocates_nothing() {
    use daemon::timing::MonotonicClock;
    use drivers::{SerialBoard, SerialConfig};
    let Rig {
        robot,
        traj,
        mut config,
    } = rig();
    // The drop must not end the run: it stalls and re-approaches instead.
    config.safety.link_fault_ms = 5000;
    let dir = kit::dir::temp_dir("loop-reconnect");
    let link = dir.join("board");
    let link = link.to_str().unwrap();
    let _sim = kit::rig::Sim::start(&[
        "--link",
        link,
        "--disconnect-after-s",
        "2",
        "--reopen-after-ms",
        "200",
    ]);
    let mut board = SerialBoard::open(SerialConfig::new(link)).expect("open the simulator's link");
    // A live run's loop over `board` for `cycles`, the allocations it made.
    let mut run = |cycles: u64| {
        let p = LoopParams {
            max_cycles: Some(cycles),
            ..LoopParams::new(Calibration::default(), &robot, &config, 7)
        };
        let mut controller = Controller::new(&traj, &config, &robot, p.period_ns);
        let mut stats = RunStats::new(p.period_ns);
        let info = allocation_counter::measure(|| {
            run_loop(
                &mut Plant::Board(&mut board),
                &mut MonotonicClock,
                &mut NullBus,
                &mut NoOperator,
                &mut controller,
                &p,
                &mut stats,
            );
        });
        (info, stats, controller.fault())
    };
    // A short run first, not counted: what a first use sets up once.
    let _ = run(300);
    // Then the run across the drop: 4 s from about 0.3 s in.
    let (info, stats, fault) = run(4000);
    let health = board.health();
    assert_eq!(
        health.reconnects, 1,
        "the link did not come back: {health:?}"
    );
    assert!(stats.link.read_disconnected > 0, "the link never dropped");
    assert_eq!(fault, Fault::None, "{:?}", stats.final_mode);
    assert_allocated_nothing(&info, &stats);
}
