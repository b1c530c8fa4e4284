//! `rdbd experiment`: the command line of the paper's grid, on the simulated
//! robot in batch (the default) or on the robot with `--port`
//! (docs/operating.md, "Reproducing the paper's experiments").

mod sim_sweep;

use super::CliError;
use daemon::live::LiveOptions;
use daemon::run::requests::{StopLevel, StopSignal};
use daemon::setup;
use experiment::{
    self, batch, console, files, hardware, BatchInputs, EnergyWindow, GridSpec, Provenance,
    Scorecard, Selection,
};
use indicatif::{ProgressBar, ProgressStyle};
use model::Objective;
use sim_sweep::SimSweepArgs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex};

/// Runs the paper's experiments (Section IV): the rolling grid, Max. CG
/// Offset Length 2, 4, 6, 8 mm x 10, 20, 30 °/s, five runs each, and the
/// flipping and inchworm gaits, ten runs each. Writes Tables 2-5 (markdown
/// and CSV, the paper's value beside each cell), every run's report, an
/// index of which run made which cell, the series for the plots, and prints
/// a scorecard against the paper.
///
/// Without --port: every run on the simulated robot, through the same loop
/// and controller as a live run, in batch on the simulated clock, each with
/// its own seed (its perturbations and sensor noise); the plots are drawn by
/// `rdb-traj plot-experiments DIR` when rdb-traj sits beside rdbd.
///
/// With --port: one run at a time on the robot, asking the operator to reset
/// it before each (Enter runs, s skips, r redoes the previous run, q quits);
/// every finished run is saved at once, and the same command resumes a grid
/// that was quit or interrupted.
#[derive(clap::Args, Debug, Clone)]
#[command(verbatim_doc_comment, args_conflicts_with_subcommands = true)]
pub struct ExperimentArgs {
    /// The simulator's calibration tool, hidden from --help (it is not the
    /// paper's experiments): `rdbd experiment sim-sweep --help`.
    #[command(subcommand)]
    pub mode: Option<ExperimentMode>,
    /// The grid to start from; --runs, --lengths, --rates and --gaits narrow it.
    #[arg(long, default_value = "paper", value_parser = ["paper"])]
    pub grid: String,
    #[command(flatten)]
    pub selection: SelectionArgs,
    /// Where the tables, reports, index and plots go.
    #[arg(long, default_value = "out/experiments", value_name = "DIR")]
    pub out: PathBuf,
    /// Run the grid on the robot behind this serial port, one run at a time with the operator.
    #[arg(long, value_name = "PATH")]
    pub port: Option<String>,
    /// Configuration file (gains, limits, calibration); default: the shipped one.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Robot description (TOML); default: the shipped robots/rdb.toml.
    #[arg(long, value_name = "FILE")]
    pub robot: Option<PathBuf>,
    /// Simulator parameters (TOML); default: the shipped drivers/sim/config/sim.toml.
    #[arg(long, value_name = "FILE", conflicts_with = "port")]
    pub sim_config: Option<PathBuf>,
    /// Path objective: least articulation at L_max, or the paper's plain max-L.
    #[arg(long, default_value = "min-articulation", value_parser = ["min-articulation", "paper"])]
    pub objective: String,
    /// Do not draw the plots (the series are written all the same).
    #[arg(long)]
    pub no_plots: bool,
    /// With --port: do not publish over shared memory (no rdb-log / rdb-mon).
    #[arg(long, requires = "port")]
    pub no_ipc: bool,
}

/// `rdbd experiment`'s other modes.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum ExperimentMode {
    #[command(hide = true)]
    SimSweep(Box<SimSweepArgs>),
}

/// Which runs of the paper's grid (`rdbd experiment`'s and its
/// `sim-sweep`'s: the same flags select the same runs with the same seeds).
#[derive(clap::Args, Debug, Clone)]
pub struct SelectionArgs {
    /// Runs per cell (1 to 100), rolling and gaits alike [default: 5 per rolling cell, 10 per gait].
    #[arg(
        long,
        value_name = "N",
        value_parser = clap::value_parser!(u32).range(1..=i64::from(experiment::grid::MAX_RUNS))
    )]
    pub runs: Option<u32>,
    /// Max. CG Offset Lengths, mm, comma-separated, or `none` [default: 2,4,6,8].
    #[arg(
        long,
        value_name = "MM,...",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub lengths: Option<Vec<String>>,
    /// CG Offset Angle rates, °/s (1 to 90), comma-separated, or `none` [default: 10,20,30].
    #[arg(
        long,
        value_name = "DPS,...",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub rates: Option<Vec<String>>,
    /// Walking gaits: flip, inchworm, comma-separated, or `none` [default: flip,inchworm].
    #[arg(long, value_name = "GAIT,...", value_delimiter = ',')]
    pub gaits: Option<Vec<String>>,
    /// Base seed: every run's simulator seed is derived from it, the cell and the run [default: 1].
    #[arg(long, value_name = "SEED")]
    pub seed: Option<u64>,
}

impl SelectionArgs {
    pub fn selection(&self) -> Selection {
        Selection {
            runs: self.runs,
            lengths: self.lengths.clone(),
            rates: self.rates.clone(),
            gaits: self.gaits.clone(),
            seed: self.seed,
        }
    }
}

impl ExperimentArgs {
    fn objective(&self) -> Objective {
        // clap's value list admits only names Objective knows.
        Objective::from_name(&self.objective).unwrap_or_default()
    }
}

/// `rdbd experiment`: exit code 0 when every selected run was made (the
/// scorecard is a finding, not a failure); 1 when a hardware grid stopped
/// with runs not done.
pub fn run(args: &ExperimentArgs) -> Result<ExitCode, CliError> {
    if let Some(ExperimentMode::SimSweep(sweep)) = &args.mode {
        return sim_sweep::run(sweep);
    }
    let grid = args.selection.selection().apply(GridSpec::paper())?;
    setup::check_dir_of("--out", &args.out)?;
    let robot = setup::load_robot(args.robot.as_deref())?;
    let config = setup::load_config(args.config.as_deref())?;
    let objective = args.objective();
    let cells = batch::prepare(&grid, &robot, &config.config, objective)?;
    match &args.port {
        Some(port) => on_the_robot(args, &grid, port, &robot, &config, objective, &cells),
        None => simulated(args, &grid, &robot, &config, objective, &cells),
    }
}

/// The `--out` of a simulated grid (`rdbd experiment`, `sim-sweep`),
/// refused before the runs, not after them: a directory rdbd can write
/// into, not a grid on the robot's, holding no file a grid did not write.
fn check_simulated_out(out: &Path) -> Result<(), CliError> {
    setup::check_dir_of("--out", out)?;
    if hardware::state_file(out).is_some() {
        return Err(experiment::ExperimentError::HardwareDir {
            dir: out.to_owned(),
        }
        .into());
    }
    files::check_only_grid_files(out)?;
    Ok(())
}

/// The simulator's parameters: `--sim-config`, or the shipped ones.
fn sim_params(args: &ExperimentArgs) -> Result<(sim::SimParams, String), CliError> {
    let params = setup::load_sim_params(args.sim_config.as_deref())?;
    let from = match &args.sim_config {
        Some(file) => format!("--sim-config {}", file.display()),
        None => "shipped parameters".into(),
    };
    Ok((params, from))
}

fn simulated(
    args: &ExperimentArgs,
    grid: &GridSpec,
    robot: &model::Robot,
    config: &setup::LoadedConfig,
    objective: Objective,
    cells: &[batch::Prepared],
) -> Result<ExitCode, CliError> {
    check_simulated_out(&args.out)?;
    let (sim, sim_name) = sim_params(args)?;
    let specs = grid.runs();
    let started = std::time::Instant::now();
    let bar = progress_bar(specs.len() as u64);
    let inputs = BatchInputs {
        robot,
        config: &config.config,
        calibration: &config.calibration,
        sim,
        cells,
    };
    let runs = experiment::run_batch(&specs, &inputs, |_, spec| {
        bar.set_message(spec.key());
        bar.inc(1);
    });
    bar.finish_and_clear();
    let ran_s = started.elapsed().as_secs_f64();
    let from = Provenance {
        board: format!("batch simulator ({sim_name}), a seed per run"),
        config: config.name.clone(),
        objective: objective.name().to_string(),
        energy_window: EnergyWindow::Playback,
    };
    let outcome = experiment::write_batch(&args.out, grid, &runs, robot, cells, &from)?;
    say!("{}", console::ran_line(grid, runs.len(), ran_s));
    let cells = console::cells_text(&outcome.tables);
    if !cells.is_empty() {
        say!("{}", cells.trim_end());
    }
    let plotted = if args.no_plots {
        None
    } else {
        Some(plot(&args.out))
    };
    say!(
        "{}",
        console::scorecard_text(&outcome.tables, &outcome.scorecard).trim_end()
    );
    say!(
        "  tables              {}",
        args.out.join("tables.md").display()
    );
    say!(
        "  index               {} (which run made which cell; reports in {})",
        args.out.join("index.csv").display(),
        args.out.join(files::RUNS_DIR).display()
    );
    match plotted {
        Some(Ok(pngs)) => say!("  plots               {}", pngs.join(", ")),
        Some(Err(why)) => say!("  plots               not drawn: {why}"),
        None => {}
    }
    Ok(ExitCode::SUCCESS)
}

/// One indicatif bar on stderr (hidden when stderr is not a terminal).
fn progress_bar(runs: u64) -> ProgressBar {
    let bar = ProgressBar::new(runs);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} runs {elapsed} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix("experiment");
    bar
}

fn print_scorecard(card: &Scorecard) {
    say!("scorecard against the paper (issue 10's targets):");
    say!("{card}");
}

/// Runs `rdb-traj plot-experiments DIR`, found beside this executable or
/// on PATH (rdbd itself links no plotting); the PNGs it wrote, or why not.
fn plot(dir: &Path) -> Result<Vec<String>, String> {
    let plotter = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.join("rdb-traj")))
        .filter(|p| p.exists())
        .unwrap_or_else(|| PathBuf::from("rdb-traj"));
    let out = std::process::Command::new(&plotter)
        .arg("plot-experiments")
        .arg(dir)
        .stderr(std::process::Stdio::inherit())
        .output();
    match out {
        Ok(o) if o.status.success() => Ok(String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter_map(|l| l.strip_prefix("wrote "))
            .map(|l| l.split(" (").next().unwrap_or(l).to_string())
            .collect()),
        Ok(o) => Err(format!(
            "`{} plot-experiments {}` failed ({})",
            plotter.display(),
            dir.display(),
            o.status
        )),
        Err(e) => Err(format!(
            "`{} plot-experiments {}` did not run ({e}): build rdb-traj-cli",
            plotter.display(),
            dir.display()
        )),
    }
}

/// The stop signal of the run under way, if any: Ctrl-C during a run stops
/// it in order (twice: at once); at a prompt it ends rdbd, the grid being
/// saved after every run.
#[derive(Default)]
struct RunStops {
    current: Mutex<Option<Arc<StopSignal>>>,
    presses: AtomicU8,
}

impl RunStops {
    fn install() -> Result<Arc<RunStops>, CliError> {
        // SIGUSR1 (rdb-mon's e-stop when control is full) e-stops the run.
        daemon::run::requests::install_estop_signal()
            .map_err(|e| ctrlc::Error::System(e.into()))?;
        let stops = Arc::new(RunStops::default());
        let handler = stops.clone();
        ctrlc::set_handler(move || {
            let current = handler.current.lock().map(|c| c.clone()).ok().flatten();
            match current {
                Some(signal) => match handler.presses.fetch_add(1, Ordering::SeqCst) {
                    0 => signal.raise(StopLevel::Orderly),
                    1 => signal.raise(StopLevel::Now),
                    _ => std::process::exit(130),
                },
                None => {
                    eprintln!("\nrdbd experiment: stopped; the same command resumes the grid");
                    std::process::exit(130)
                }
            }
        })?;
        Ok(stops)
    }

    /// A fresh signal for the next run.
    fn start(&self) -> Arc<StopSignal> {
        let signal = Arc::new(StopSignal::new());
        self.presses.store(0, Ordering::SeqCst);
        if let Ok(mut c) = self.current.lock() {
            *c = Some(signal.clone());
        }
        signal
    }

    fn end(&self) {
        if let Ok(mut c) = self.current.lock() {
            *c = None;
        }
    }
}

fn on_the_robot(
    args: &ExperimentArgs,
    grid: &GridSpec,
    port: &str,
    robot: &model::Robot,
    config: &setup::LoadedConfig,
    objective: Objective,
    cells: &[batch::Prepared],
) -> Result<ExitCode, CliError> {
    let cpus = daemon::rt::cpu_count();
    let options = LiveOptions {
        priority: 80,
        cpu: cpus - 1,
        require_rt: false,
        ipc: if args.no_ipc {
            None
        } else {
            Some(ipc::ServicePrefix::from_env().map_err(daemon::live::LiveError::from)?)
        },
    };
    let inputs = hardware::LiveInputs {
        port: port.to_string(),
        robot,
        config,
        objective,
        options,
        cells,
    };
    let from = Provenance {
        board: format!("serial {port}, one run at a time with the operator"),
        config: config.name.clone(),
        objective: objective.name().to_string(),
        energy_window: EnergyWindow::WholeRun,
    };
    let grid_setup = hardware::GridSetup::new(config, robot, objective);
    hardware::check_dir(&args.out, &grid_setup)?;
    files::write_paths(&args.out, robot, cells)?;
    let stops = RunStops::install()?;
    let mut last_card = None;
    let end = hardware::run_session(
        grid,
        &grid_setup,
        &args.out,
        std::io::stdin().lock(),
        std::io::stdout(),
        |spec| {
            let signal = stops.start();
            let report = hardware::live_run(spec, &inputs, signal);
            stops.end();
            report
        },
        |runs| {
            last_card = Some(experiment::write_hardware_tables(
                &args.out, grid, runs, &from,
            )?);
            Ok(())
        },
    )?;
    let card = match last_card {
        Some(c) => c,
        // No run finished, in this session or before: no tables (tables
        // without a state file would read as a simulated grid's).
        None if hardware::state_file(&args.out).is_none() => {
            say!("no run is finished: no tables written");
            return Ok(exit_code(end));
        }
        // Nothing ran in this session: the tables of what earlier sessions made.
        None => {
            let state = hardware::HardwareState::load(&args.out)?;
            experiment::write_hardware_tables(&args.out, grid, &state.runs, &from)?
        }
    };
    print_scorecard(&card);
    say!(
        "  tables              {}",
        args.out.join("tables.md").display()
    );
    if !args.no_plots {
        match plot(&args.out) {
            Ok(pngs) => say!("  plots               {}", pngs.join(", ")),
            Err(why) => say!("  plots               not drawn: {why}"),
        }
    }
    Ok(exit_code(end))
}

fn exit_code(end: experiment::SessionEnd) -> ExitCode {
    match end {
        experiment::SessionEnd::Finished => ExitCode::SUCCESS,
        experiment::SessionEnd::Quit { .. } => ExitCode::from(1),
    }
}
