//! rdbd: runs one experiment of the paper on the Rolling Disk Biped — the
//! simulated one by default (`--loopback`), real hardware with `--port`.

use clap::{Parser, Subcommand};
use daemon::config::{Config, DEFAULT_CONFIG_TOML};
use daemon::controller::{is_final, Controller, Fault, DT};
use daemon::report::{ReportContext, RunReport};
use daemon::rt::{self, RtStatus};
use daemon::run::{self, Bus, LoopParams, NullBus, STOP_NOW, STOP_ORDERLY, STOP_REQUEST};
use daemon::stats::RunStats;
use daemon::timing::MonotonicClock;
use drivers::{Board, Calibration, SerialBoard, SerialConfig, SimBoard, SimParams, SimRobot};
use ipc::{Event, EventKind, RunEndReason, RunInfoKey};
use model::{Objective, Robot, Trajectory, TrajectoryName};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;

/// rdbd: 1 kHz real-time controller for the Rolling Disk Biped.
///
/// Plays a feed-forward joint path (or a walking gait) with proportional
/// control of the three joints, publishes its state every cycle over shared
/// memory (rdb/state, rdb/events, rdb/control) for rdb-log and rdb-mon, and
/// prints a run report at the end. Ctrl-C stops in order (PWM zero, magnets
/// by policy, report written); a second Ctrl-C stops at once.
#[derive(Parser, Debug)]
#[command(
    name = "rdbd",
    version,
    verbatim_doc_comment,
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Trajectory: <L>mm_<rate>dps (e.g. 8mm_10dps, the paper's grid is 2/4/6/8 mm x 10/20/30 °/s), flip[_<N>], inchworm[_<N>].
    #[arg(long, default_value = "8mm_10dps", value_name = "NAME")]
    traj: String,
    /// List the named trajectories and exit.
    #[arg(long)]
    list_traj: bool,
    /// Serial port of the I/O board (or the pty printed by `rdb-sim --pty`).
    #[arg(long, value_name = "PATH", conflicts_with = "loopback")]
    port: Option<String>,
    /// Run the simulated robot and board inside rdbd (the default without --port).
    #[arg(long)]
    loopback: bool,
    /// Configuration file (gains, limits, calibration); default: the shipped one.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print the shipped configuration and exit.
    #[arg(long)]
    print_config: bool,
    /// Robot description (TOML); default: the shipped robots/rdb.toml.
    #[arg(long, value_name = "FILE")]
    robot: Option<PathBuf>,
    /// Proportional gain, PWM duty per degree of error, for all joints (overrides the config).
    #[arg(long, value_name = "DUTY_PER_DEG")]
    kp: Option<f64>,
    /// SCHED_FIFO priority of the loop thread.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u8).range(1..=99))]
    rt_priority: u8,
    /// CPU to pin the loop thread to (default: the last CPU).
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// Refuse to run without real-time scheduling and locked memory.
    #[arg(long)]
    require_rt: bool,
    /// Revolutions of a rolling path to play.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
    revolutions: u32,
    /// Stop (in order) after this many seconds.
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// Path objective: least articulation at L_max (default) or the paper's plain max-L.
    #[arg(long, default_value = "min-articulation", value_parser = ["min-articulation", "paper"])]
    objective: String,
    /// Load and check everything (config, robot, trajectory, board handshake), then exit.
    #[arg(long)]
    dry_run: bool,
    /// Where the run report (JSON) goes.
    #[arg(long, default_value = "runs", value_name = "DIR")]
    out_dir: PathBuf,
    /// Do not publish over shared memory (no rdb-log / rdb-mon).
    #[arg(long)]
    no_ipc: bool,
    /// Simulator parameters for --loopback (TOML); default: the shipped ones.
    #[arg(long, value_name = "FILE")]
    sim_config: Option<PathBuf>,
    /// Seed of the simulator's sensor noise (--loopback).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

#[derive(Subcommand, Debug)]
enum Command {
    Calibrate(daemon::calibrate::CalibrateArgs),
}

fn main() -> ExitCode {
    match try_main() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("rdbd: error: {e}");
            ExitCode::from(2)
        }
    }
}

type Result<T> = std::result::Result<T, String>;

fn read(path: &PathBuf, what: &str) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| format!("{what} {}: {e}", path.display()))
}

fn try_main() -> Result<ExitCode> {
    let cli = Cli::parse();
    if let Some(Command::Calibrate(args)) = &cli.command {
        daemon::calibrate::run_cli(args)?;
        return Ok(ExitCode::SUCCESS);
    }
    if cli.print_config {
        print!(
            "{DEFAULT_CONFIG_TOML}\n{}",
            drivers::DEFAULT_CALIBRATION_TOML
        );
        return Ok(ExitCode::SUCCESS);
    }
    let robot = match &cli.robot {
        Some(f) => Robot::from_toml_str(&read(f, "--robot")?)
            .map_err(|e| format!("--robot {}: {e}", f.display()))?,
        None => Robot::default_rdb(),
    };
    if cli.list_traj {
        for name in TrajectoryName::catalogue() {
            println!("{name}");
        }
        println!("(any <L>mm_<rate>dps with L in (0, 20] mm and rate in (0, 90] °/s; flip_<N>, inchworm_<N>)");
        return Ok(ExitCode::SUCCESS);
    }
    let (config_text, config_name) = match &cli.config {
        Some(f) => (read(f, "--config")?, f.display().to_string()),
        None => (
            format!(
                "{DEFAULT_CONFIG_TOML}\n{}",
                drivers::DEFAULT_CALIBRATION_TOML
            ),
            "shipped defaults".into(),
        ),
    };
    let mut config =
        Config::from_toml_str(&config_text).map_err(|e| format!("--config {config_name}: {e}"))?;
    let calibration = if config_text.contains("[calibration]") {
        Calibration::from_toml_str(&config_text)
            .map_err(|e| format!("--config {config_name}: {e}"))?
    } else {
        Calibration::default()
    };
    if let Some(kp) = cli.kp {
        let (lo, hi) = (config.control.kp_min, config.control.kp_max);
        if !(lo..=hi).contains(&kp) {
            return Err(format!(
                "--kp {kp}: must be within [{lo}, {hi}] duty per degree (control.kp_min/kp_max)"
            ));
        }
        config.control.kp_per_deg = [kp; 3];
    }
    if let Some(d) = cli.duration {
        if !(d > 0.0 && d.is_finite()) {
            return Err(format!(
                "--duration {d}: must be a positive number of seconds"
            ));
        }
    }
    let cpus = rt::cpu_count();
    let cpu = cli.cpu.unwrap_or(cpus - 1);
    if cpu >= cpus {
        return Err(format!(
            "--cpu {cpu}: this machine has CPUs 0..={}",
            cpus - 1
        ));
    }
    let objective = if cli.objective == "paper" {
        Objective::MaxLength
    } else {
        Objective::MinArticulation
    };

    let started = std::time::Instant::now();
    let cache = traj::PathCache::new(traj::default_cache_dir());
    let loaded =
        traj::load(&cli.traj, &robot, &cache, objective).map_err(|e| format!("--traj: {e}"))?;
    let trajectory = match loaded.trajectory {
        Trajectory::Rolling(r) => Trajectory::Rolling(r.with_revolutions(cli.revolutions)),
        g => g,
    };
    let full_duration_s = trajectory.duration();
    let full_distance_m = match &trajectory {
        Trajectory::Rolling(r) => {
            f64::from(r.revolutions()) * std::f64::consts::TAU * robot.rolling_radius() / 1000.0
        }
        Trajectory::Gait(g) => g.distance() / 1000.0,
    };

    let (board, board_name): (Box<dyn Board + Send>, String) = match &cli.port {
        Some(port) => {
            let b = SerialBoard::open(SerialConfig::new(port.clone()))
                .map_err(|e| format!("--port {port}: {e}"))?;
            (Box::new(b), format!("serial {port}"))
        }
        None => {
            let params = match &cli.sim_config {
                Some(f) => SimParams::from_toml_str(&read(f, "--sim-config")?)
                    .map_err(|e| format!("--sim-config {}: {e}", f.display()))?,
                None => SimParams::default(),
            };
            let sim = SimRobot::new(params, &robot, calibration.clone(), cli.seed);
            let b = SimBoard::new(sim).map_err(|e| format!("simulated board: {e}"))?;
            (Box::new(b), "loopback simulator".to_string())
        }
    };
    eprintln!(
        "rdbd: {} ({:.1} s) on {board_name}, loaded in {:.0} ms",
        cli.traj,
        trajectory.duration(),
        started.elapsed().as_secs_f64() * 1000.0
    );
    if cli.dry_run {
        println!("dry run: configuration, robot, trajectory and board are fine");
        return Ok(ExitCode::SUCCESS);
    }

    let presses = std::sync::atomic::AtomicU8::new(0);
    ctrlc::set_handler(move || match presses.fetch_add(1, Ordering::SeqCst) {
        0 => STOP_REQUEST.store(STOP_ORDERLY, Ordering::SeqCst),
        1 => STOP_REQUEST.store(STOP_NOW, Ordering::SeqCst),
        _ => std::process::exit(130),
    })
    .map_err(|e| format!("installing the Ctrl-C handler: {e}"))?;

    let mut rt_status = RtStatus::default();
    let _dma = rt::lock_memory_and_latency(&mut rt_status);
    let run_id = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_millis() as u64);
    let max_cycles = cli.duration.map(|d| (d / DT).ceil() as u64);
    let documents = [
        (RunInfoKey::Trajectory, cli.traj.clone()),
        (RunInfoKey::Config, config_text.clone()),
        (RunInfoKey::Robot, robot.to_toml_string()),
    ];
    let traj_name = cli.traj.clone();
    let (no_ipc, require_rt, priority) = (cli.no_ipc, cli.require_rt, cli.rt_priority);

    let thread = std::thread::Builder::new()
        .name("rdbd-loop".into())
        .stack_size(8 << 20)
        .spawn(
            move || -> Result<(RunStats, drivers::LinkHealth, RtStatus, Fault, bool)> {
                let mut board = board;
                // The bus thread first, while this thread is still an ordinary
                // one: threads inherit their creator's policy and CPU, and the
                // bus thread must be neither SCHED_FIFO nor on the loop's CPU.
                let (mut bus, bus_thread): (Box<dyn Bus>, _) = if no_ipc {
                    (Box::new(NullBus), None)
                } else {
                    let prefix = ipc::ServicePrefix::from_env().map_err(|e| e.to_string())?;
                    let (ring, thread) = daemon::bus::spawn_bus_thread(prefix, Some(cpu))
                        .map_err(|e| format!("shared memory: {e}"))?;
                    (Box::new(ring), Some(thread))
                };
                rt::make_current_thread_realtime(priority, Some(cpu), &mut rt_status);
                if require_rt && !(rt_status.is_realtime() && rt_status.memory_locked) {
                    return Err(format!("--require-rt: {}", rt_status.problems.join("; ")));
                }
                rt::prefault_stack(1 << 20);
            let mut start = Event::new(EventKind::RunStart, run_id, 0, ipc::monotonic_ns())
                    .with_text(&traj_name);
                start.aux = u64::from(ipc::IPC_VERSION);
                start.values[0] = DT;
                bus.publish_event(&start);
                for (key, doc) in &documents {
                    for e in Event::run_info(run_id, 0, ipc::monotonic_ns(), *key, doc) {
                        bus.publish_event(&e);
                    }
                }
                let mut controller = Controller::new(&trajectory, &config, &robot);
                let params = LoopParams {
                    max_cycles,
                    ..LoopParams::new(calibration.clone(), &robot, &config, run_id)
                };
                let mut stats = RunStats::new(params.period_ns);
                let mut clock = MonotonicClock;
                let stolen_before = rt::stolen_ns(cpu);
                run::run_loop(
                    board.as_mut(),
                    &mut clock,
                    bus.as_mut(),
                    &mut controller,
                    &params,
                    &mut stats,
                );
                stats.stolen_ns = stolen_before
                    .zip(rt::stolen_ns(cpu))
                    .map(|(before, after)| after.saturating_sub(before));
                let fault = controller.fault();
                let reason = match (fault, controller.stopped()) {
                    (Fault::None, false) => RunEndReason::Completed,
                    (Fault::None, true) => RunEndReason::Stopped,
                    (Fault::EStop, _) => RunEndReason::EStop,
                    _ => RunEndReason::Fault,
                };
                let mut end = Event::new(
                    EventKind::RunEnd,
                    run_id,
                    // The last cycle's index, so readers can close the run at once.
                    stats.executed.saturating_sub(1),
                    ipc::monotonic_ns(),
                );
                end.code = reason as u32;
                end.values = [
                    stats.truth_distance_mm.unwrap_or(0.0),
                    stats.motor_energy_j,
                    stats.magnet_energy_j,
                    (stats.executed + stats.missed) as f64 * DT,
                ];
                bus.publish_event(&end);
                if let Some(t) = bus_thread {
                    let dropped = t.counters.states_dropped.load(Ordering::Relaxed);
                    if dropped > 0 {
                        eprintln!("rdbd: warning: {dropped} states not published (the bus thread fell behind)");
                    }
                    t.finish().map_err(|e| format!("shared memory: {e}"))?;
                }
                Ok((
                    stats,
                    board.health(),
                    rt_status,
                    fault,
                    controller.stopped(),
                ))
            },
        )
        .map_err(|e| format!("starting the loop thread: {e}"))?;
    let (stats, health, rt_status, fault, stopped) = thread
        .join()
        .map_err(|_| "the loop thread panicked".to_string())??;

    let end = match (fault, stopped) {
        (Fault::None, false) => "Completed".to_string(),
        (Fault::None, true) => "Stopped".to_string(),
        (f, _) => format!("Fault: {}", f.describe()),
    };
    let report = RunReport::new(
        &stats,
        ReportContext {
            trajectory: &cli.traj,
            board: board_name,
            run_id,
            end,
            full_distance_m,
            full_duration_s,
            health,
            realtime: rt_status.clone(),
        },
    );
    println!("{report}");
    std::fs::create_dir_all(&cli.out_dir)
        .map_err(|e| format!("--out-dir {}: {e}", cli.out_dir.display()))?;
    let file = cli.out_dir.join(format!("rdbd-{run_id}-report.json"));
    std::fs::write(&file, report.to_json()).map_err(|e| format!("{}: {e}", file.display()))?;
    println!("  report              {}", file.display());
    if !rt_status.is_realtime() {
        eprintln!(
            "rdbd: warning: ran without real-time scheduling: {}",
            rt_status.problems.join("; ")
        );
    }
    let final_mode = stats.final_mode.unwrap_or(ipc::Mode::Idle);
    Ok(if fault == Fault::None && is_final(final_mode) {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
