//! rdbd: runs one experiment of the paper on the Rolling Disk Biped — the
//! simulated one by default (`--loopback`), real hardware with `--port`.
//! A thin command line over the `daemon` library: parse, load and check the
//! inputs, open the board, run, report.

use clap::{Parser, Subcommand};
use daemon::live::{new_run_id, LiveOptions, LiveOutcome, LivePlan};
use daemon::plan::PlanDoc;
use daemon::report::{ReportContext, RunReport};
use daemon::run::requests::{StopLevel, StopSignal};
use daemon::setup::{self, BoardSource, LoadedConfig};
use logging::LogFormat;
use model::{Objective, Robot, Trajectory, TrajectoryName};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;

/// rdbd: 1 kHz real-time controller for the Rolling Disk Biped.
///
/// Plays a feed-forward joint path (or a walking gait) with proportional
/// control of the three joints, publishes its state every cycle over shared
/// memory (rdb/state, rdb/events, rdb/control) for rdb-log and rdb-mon, and
/// prints a run report at the end. Ctrl-C stops in order (PWM zero, magnets
/// by policy, report written); a second Ctrl-C stops at once.
///
/// The services' prefix is `rdb` unless RDB_IPC_PREFIX says otherwise (the
/// readers take the same variable, or --prefix). Logs go to stderr
/// (RUST_LOG=debug for more, --log-format json for journald); the report
/// goes to stdout and, as JSON, into --out-dir. `--replay RUN.mcap` replays
/// a recorded run instead (docs/operating.md, "Replaying a run").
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
    /// Trajectory: <L>mm_<rate>dps (e.g. 8mm_10dps, the paper's grid is 2/4/6/8 mm x 10/20/30 °/s), flip[_<N>], inchworm[_<N>] [default: 8mm_10dps; with --replay: the recorded one].
    #[arg(long, value_name = "NAME")]
    traj: Option<String>,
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
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=i64::from(replay::MAX_REVOLUTIONS)))]
    revolutions: u32,
    /// Stop (in order) after this many seconds.
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// Path objective: least articulation at L_max, or the paper's plain max-L [default: min-articulation; with --replay: the recorded one].
    #[arg(long, value_parser = ["min-articulation", "paper"])]
    objective: Option<String>,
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
    /// Seed of the simulator's sensor noise (--loopback) [default: 1; with --replay --into-sim: the recorded one].
    #[arg(long)]
    seed: Option<u64>,
    /// Replay a recorded run (an MCAP file of rdb-log's) through the loop and
    /// controller instead of running the robot. With --kp, --traj, --config or
    /// --objective: a what-if, open loop over the recorded sensors.
    #[arg(long, value_name = "RUN.mcap", conflicts_with_all = ["port", "loopback", "dry_run"])]
    replay: Option<PathBuf>,
    /// With --replay: check that every command, mode change and state equals
    /// the recording bit for bit; exit code 1 at the first divergence.
    #[arg(long, requires = "replay")]
    verify: bool,
    /// With --replay: how fast, as a factor of real time, or `max`.
    #[arg(
        long,
        default_value = "1",
        value_name = "FACTOR|max",
        requires = "replay"
    )]
    speed: replay::clock::Speed,
    /// With --replay: play the recorded commands into the simulator and
    /// compare its sensors with the recorded ones.
    #[arg(long, requires = "replay", conflicts_with_all = ["verify", "kp", "traj", "config", "objective"])]
    into_sim: bool,
    /// Log format on stderr: text, or json (one object per line).
    #[arg(long, default_value_t = LogFormat::Text, value_name = "FORMAT")]
    log_format: LogFormat,
}

/// `println!` that does not panic when stdout is gone (`rdbd … | head`): the
/// run's report is also in its JSON file.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}

mod experiment_command;
mod fit_command;
mod replay_command;

#[derive(Subcommand, Debug)]
enum Command {
    Calibrate(daemon::calibrate::CalibrateArgs),
    Experiment(Box<experiment_command::ExperimentArgs>),
    Fit(Box<fit_command::FitArgs>),
}

/// Why rdbd could not run; each says which flag or file.
#[derive(Debug, thiserror::Error)]
enum CliError {
    #[error(transparent)]
    Setup(#[from] setup::SetupError),
    #[error(transparent)]
    Live(#[from] daemon::live::LiveError),
    #[error(transparent)]
    Calibrate(#[from] daemon::calibrate::CalibrateError),
    #[error("{flag} {value}: {why}")]
    Flag {
        flag: &'static str,
        value: String,
        why: String,
    },
    #[error("{}: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("installing the Ctrl-C handler: {0}")]
    Signal(#[from] ctrlc::Error),
    #[error(transparent)]
    Replay(#[from] replay::ReplayError),
    #[error(transparent)]
    Experiment(#[from] experiment::ExperimentError),
}

impl From<experiment::GridError> for CliError {
    fn from(e: experiment::GridError) -> CliError {
        CliError::Experiment(e.into())
    }
}

fn main() -> ExitCode {
    // An option's value may be a negative number (`--kp -0.1` is refused by
    // --kp's own range, naming it, not read as an unknown flag `-0.1`).
    let cli: Cli = cmdline::parse();
    logging::init(cli.log_format);
    ipc::route_iceoryx2_log();
    match try_main(cli) {
        Ok(code) => code,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(2)
        }
    }
}

fn try_main(cli: Cli) -> Result<ExitCode, CliError> {
    match &cli.command {
        Some(Command::Calibrate(args)) => {
            return match daemon::calibrate::run_cli(args, install_stop_handler()?) {
                Ok(()) => Ok(ExitCode::SUCCESS),
                Err(e) => {
                    tracing::error!("{e}");
                    Ok(ExitCode::from(e.exit_status()))
                }
            };
        }
        Some(Command::Experiment(args)) => return experiment_command::run(args),
        Some(Command::Fit(args)) => return Ok(fit_command::run(args)),
        None => {}
    }
    if cli.print_config {
        // `rdbd --print-config | head`: a reader that has gone ends it quietly.
        return match files::out!("{}", setup::shipped_config_text()) {
            Err(e) if !files::is_closed_pipe(&e) => Err(CliError::Write {
                path: "stdout".into(),
                source: e,
            }),
            _ => Ok(ExitCode::SUCCESS),
        };
    }
    if cli.list_traj {
        list_trajectories();
        return Ok(ExitCode::SUCCESS);
    }
    // Before anything runs: a report that cannot be written is refused now,
    // not lost at the end of the run.
    setup::check_out_dir(&cli.out_dir)?;
    if let Some(file) = &cli.replay {
        return replay_command::run(&cli, file);
    }
    let started = std::time::Instant::now();
    let options = live_options(&cli)?;
    let inputs = load_inputs(&cli)?;
    let source = match &cli.port {
        Some(port) => BoardSource::Serial { port: port.clone() },
        None => BoardSource::Loopback {
            sim_config: cli.sim_config.clone(),
            seed: cli.seed.unwrap_or(daemon::run::DEFAULT_SIM_SEED),
        },
    };
    let expected = setup::expected_board(&inputs.config.config, &inputs.config.calibration);
    let board = setup::open_board_expecting(
        &source,
        &inputs.robot,
        &inputs.config.calibration,
        &expected,
    )?;
    tracing::info!(
        trajectory = %trajectory_name(&cli),
        duration_s = inputs.trajectory.duration(),
        board = %source.describe(),
        load_ms = (started.elapsed().as_secs_f64() * 1000.0).round(),
        "loaded"
    );
    if cli.dry_run {
        if let Some(warning) = board.hello_warning() {
            say!("dry run: warning: {warning}");
        }
        say!("dry run: configuration, robot, trajectory and board are fine");
        return Ok(ExitCode::SUCCESS);
    }
    let stop = install_stop_handler()?;
    let simulator = source.simulator_text()?;
    let plan = plan(&cli, inputs, &source, simulator);
    let run = RunFacts {
        board: source.describe(),
        run_id: plan.run_id,
        distance_m: plan.distance_m,
        duration_s: plan.live.trajectory.duration(),
    };
    let outcome = daemon::live::run_live(plan.live, board, options, stop)?;
    let written = report(&cli, &run, &outcome);
    // The run's own outcome first: a script that looks for 1 sees a fault
    // whether or not its report could be written.
    Ok(ExitCode::from(outcome.exit_status(written)))
}

/// The trajectory of a live run: `--traj`, or 8mm_10dps.
fn trajectory_name(cli: &Cli) -> &str {
    cli.traj.as_deref().unwrap_or("8mm_10dps")
}

/// `--objective`, if given.
fn objective(cli: &Cli) -> Option<Objective> {
    // clap's value list admits only names Objective knows.
    cli.objective
        .as_deref()
        .map(|o| Objective::from_name(o).unwrap_or_default())
}

/// The catalogue on stdout. A reader that stops reading (`| head`) ends the
/// listing quietly: a broken pipe is not an error here.
fn list_trajectories() {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let lines = TrajectoryName::catalogue()
        .into_iter()
        .map(|n| n.to_string())
        .chain(std::iter::once(
            "(any <L>mm_<rate>dps with L in (0, 20] mm and rate in (0, 90] °/s; flip_<N>, inchworm_<N>)"
                .to_string(),
        ));
    for line in lines {
        if writeln!(out, "{line}").is_err() {
            return;
        }
    }
}

/// The robot, configuration (with --kp) and trajectory, checked.
struct Inputs {
    robot: Robot,
    config: LoadedConfig,
    trajectory: Trajectory,
    objective: Objective,
}

/// `--kp` (rdbd's and `experiment sim-sweep`'s): every joint's gain, within
/// the configuration's own bounds (a NaN or a negative gain is refused).
fn set_kp(config: &mut LoadedConfig, kp: f64) -> Result<(), CliError> {
    let (lo, hi) = (config.config.control.kp_min, config.config.control.kp_max);
    if !(lo..=hi).contains(&kp) {
        return Err(CliError::Flag {
            flag: "--kp",
            value: kp.to_string(),
            why: format!("must be within [{lo}, {hi}] duty per degree (control.kp_min/kp_max)"),
        });
    }
    config.config.control.kp_per_deg = [kp; 3];
    Ok(())
}

fn load_inputs(cli: &Cli) -> Result<Inputs, CliError> {
    let robot = setup::load_robot(cli.robot.as_deref())?;
    let mut config = setup::load_config(cli.config.as_deref())?;
    if let Some(kp) = cli.kp {
        set_kp(&mut config, kp)?;
    }
    if let Some(d) = cli.duration {
        if !(d > 0.0 && d.is_finite()) {
            return Err(CliError::Flag {
                flag: "--duration",
                value: d.to_string(),
                why: "must be a positive number of seconds".into(),
            });
        }
    }
    let objective = objective(cli).unwrap_or(Objective::MinArticulation);
    if cli.revolutions != 1
        && matches!(
            TrajectoryName::parse(trajectory_name(cli)),
            Ok(TrajectoryName::Gait { .. })
        )
    {
        return Err(CliError::Flag {
            flag: "--revolutions",
            value: cli.revolutions.to_string(),
            why: format!(
                "applies to rolling paths; a gait's steps are in its name (e.g. {}_3)",
                trajectory_name(cli).split('_').next().unwrap_or("flip")
            ),
        });
    }
    let trajectory =
        setup::load_trajectory(trajectory_name(cli), &robot, objective, cli.revolutions)?;
    setup::check_trajectory(&trajectory, trajectory_name(cli), &robot, &config.config)?;
    Ok(Inputs {
        robot,
        config,
        trajectory,
        objective,
    })
}

/// What the loop thread runs, and the distance the report divides by.
struct Plan {
    live: LivePlan,
    run_id: u64,
    /// The whole trajectory's distance by the paper's convention, m.
    distance_m: f64,
}

fn plan(cli: &Cli, inputs: Inputs, source: &BoardSource, simulator: Option<String>) -> Plan {
    let run_id = new_run_id();
    let distance_m = daemon::report::paper_distance_m(&inputs.trajectory, &inputs.robot);
    let period_s = daemon::timing::period_s(daemon::run::PERIOD_NS);
    let max_cycles = cli.duration.map(|d| (d / period_s).ceil() as u64);
    let record = PlanDoc {
        trajectory: trajectory_name(cli).to_string(),
        objective: inputs.objective.name().to_string(),
        path_generator: Some(model::Generator::CURRENT.name().to_string()),
        revolutions: cli.revolutions,
        kp_per_deg: inputs.config.config.control.kp_per_deg,
        max_cycles,
        period_ns: daemon::run::PERIOD_NS,
        drain_cycles: daemon::run::DRAIN_CYCLES,
        stall_seen_at_wake: true,
        board: source.kind().to_string(),
        seed: source.seed(),
        replay_of_run: None,
        replay_of_file: None,
    };
    Plan {
        live: LivePlan {
            trajectory: inputs.trajectory,
            trajectory_name: trajectory_name(cli).to_string(),
            robot: inputs.robot,
            config: inputs.config.config,
            config_text: inputs.config.text,
            calibration: inputs.config.calibration,
            run_id,
            max_cycles,
            board_name: source.describe(),
            plan: record,
            simulator,
        },
        run_id,
        distance_m,
    }
}

fn live_options(cli: &Cli) -> Result<LiveOptions, CliError> {
    let cpus = daemon::rt::cpu_count();
    let cpu = cli.cpu.unwrap_or(cpus - 1);
    if cpu >= cpus {
        return Err(CliError::Flag {
            flag: "--cpu",
            value: cpu.to_string(),
            why: format!("this machine has CPUs 0..={}", cpus - 1),
        });
    }
    let ipc = if cli.no_ipc {
        None
    } else {
        Some(ipc::ServicePrefix::from_env().map_err(daemon::live::LiveError::from)?)
    };
    Ok(LiveOptions {
        priority: cli.rt_priority,
        cpu,
        require_rt: cli.require_rt,
        ipc,
    })
}

// Exit status of a run (or replay) whose report was printed but could not
// be written into `--out-dir` (a full disk, a file size limit).
use daemon::live::REPORT_NOT_WRITTEN;

/// Writes `text` into `dir/name` (creating `dir`), returns the path. Through
/// a temporary file in `dir` and a rename: a write that fails (a full disk)
/// leaves no file, never half of one.
fn write_json(dir: &Path, name: &str, text: &str) -> Result<PathBuf, CliError> {
    let file = dir.join(name);
    traj::write_atomically(&file, text).map_err(|source| CliError::Write {
        path: file.clone(),
        source,
    })?;
    Ok(file)
}

/// `dir/stem.json`, or `stem-1.json`, `-2`… when that is taken: never over
/// an earlier report (a fsynced temporary file, then a free name).
fn write_new_json(dir: &Path, stem: &str, text: &str) -> Result<PathBuf, CliError> {
    use std::io::Write;
    let tmp = dir.join(format!(".{stem}.json.tmp{}", std::process::id()));
    files::write_atomically(&tmp, |w| w.write_all(text.as_bytes()))
        .and_then(|()| files::move_to_free_name(&tmp, dir, stem, ".json"))
        .map_err(|source| {
            let _ = std::fs::remove_file(&tmp);
            CliError::Write {
                path: dir.join(format!("{stem}.json")),
                source,
            }
        })
}

/// Prints where the report went, or that it could not be written and why
/// (the report itself is printed above it); whether it was written.
fn say_report_file(written: Result<PathBuf, CliError>) -> bool {
    match written {
        Ok(file) => {
            say!("  report              {}", file.display());
            true
        }
        Err(e) => {
            say!("  report              NOT WRITTEN: {e} (the report above is all there is)");
            tracing::error!("the run report could not be written: {e}");
            false
        }
    }
}

/// Ctrl-C (and SIGTERM) once: an orderly stop; twice: stop at once; a
/// third time: exit. SIGUSR1: stop at once (rdb-mon's e-stop when control
/// is full).
fn install_stop_handler() -> Result<Arc<StopSignal>, CliError> {
    let stop = Arc::new(StopSignal::new());
    daemon::run::requests::install_estop_signal().map_err(|e| ctrlc::Error::System(e.into()))?;
    let presses = AtomicU8::new(0);
    let signal = stop.clone();
    ctrlc::set_handler(move || match presses.fetch_add(1, Ordering::SeqCst) {
        0 => signal.raise(StopLevel::Orderly),
        1 => signal.raise(StopLevel::Now),
        _ => std::process::exit(130),
    })?;
    Ok(stop)
}

/// What the report needs to know of the run besides its outcome.
struct RunFacts {
    board: String,
    run_id: u64,
    /// The whole trajectory's distance by the paper's convention, m.
    distance_m: f64,
    /// The whole trajectory's playback time, s.
    duration_s: f64,
}

/// Prints the run report, then writes it as JSON into `--out-dir`; whether
/// the file was written (the report is printed either way).
fn report(cli: &Cli, run: &RunFacts, outcome: &LiveOutcome) -> bool {
    let context = ReportContext {
        trajectory: trajectory_name(cli),
        board: run.board.clone(),
        run_id: run.run_id,
        end: daemon::report::end_text(outcome.fault, outcome.stopped),
        full_distance_m: run.distance_m,
        full_duration_s: run.duration_s,
        health: outcome.health,
        realtime: outcome.realtime.clone(),
    };
    let report = RunReport::new(&outcome.stats, context).with_bus(outcome.bus.clone());
    say!("{report}");
    say_report_file(write_json(
        &cli.out_dir,
        &format!("rdbd-{}-report.json", report.run_id),
        &report.to_json(),
    ))
}
