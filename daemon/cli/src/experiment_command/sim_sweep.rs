//! `rdbd experiment sim-sweep`: the simulator's calibration tool, hidden
//! from `rdbd experiment --help` (docs/simulator.md, "Calibration";
//! scripts/sim-sweep.sh). `rdbd experiment`'s simulated grid (the same runs,
//! seeds, measures, tables and scorecard) with what the calibration sweeps
//! need on top. It lives in rdbd rather than in an example so that
//! `make build` builds it with the workspace's one feature set: a sweep
//! after `make build` compiles nothing.

use super::{CliError, SelectionArgs};
use daemon::bus::Bus;
use daemon::setup;
use drivers::protocol::Hello;
use drivers::{Board, BoardError, LinkHealth, RawCommand, RawSample};
use drivers::{SimHooks, SimTruth};
use experiment::sweep::{self, SweepError};
use experiment::{self, batch, console, files, grid, GridSpec};
use ipc::{Event, State};
use model::Objective;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// The simulator's calibration tool: `rdbd experiment`'s simulated grid
/// (the same runs, seeds, measures, tables and scorecard) with the
/// simulator's parameters changed key by key, a one-line scorecard, single
/// cells, and a trace of one run with what only the simulator knows
/// (docs/simulator.md, "Calibration"; scripts/sim-sweep.sh).
///
/// For the same selection flags and parameters this prints what `rdbd
/// experiment` prints (run count and time, the cells, the scorecard and its
/// one-line form), after Tables 2-5 and each run's max φ − φ₀, then whether
/// the runs experiment/tests/paper_outcomes.rs pins (seed 3, not grid runs)
/// come out as pinned. Without --out nothing is written.
///
/// --trace NAME runs run K (--run, default 1) of cell NAME with the grid's
/// seed for it (or --trace-seed S) and prints its time series every --every
/// ms: mode, φ_ref, true φ − φ₀, ψ of the measured shape; the simulator's
/// base link, contact, true φ, φ̇, ψ and L; θ_ref, θ, duty, motor current,
/// distance.
#[derive(clap::Args, Debug, Clone)]
#[command(verbatim_doc_comment)]
pub struct SimSweepArgs {
    #[command(flatten)]
    selection: SelectionArgs,
    /// Runs per rolling cell (1 to 100; each still seeded by the grid) [default: --runs, or 5].
    #[arg(long, value_name = "N", value_parser = runs_range())]
    seeds: Option<u32>,
    /// Runs per gait (1 to 100) [default: --runs, or 10].
    #[arg(long, value_name = "N", value_parser = runs_range())]
    gait_seeds: Option<u32>,
    /// No gaits: `--gaits none`.
    #[arg(long, conflicts_with = "gaits")]
    no_gaits: bool,
    /// Write the tables, reports and index here, as `rdbd experiment --out` does [default: nothing is written].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Simulator parameters (TOML) [default: the shipped drivers/sim/config/sim.toml].
    #[arg(long, value_name = "FILE")]
    sim: Option<PathBuf>,
    /// Change one key of the simulator's parameters, e.g. rolling.static_torque_nm=0.0012 (repeatable; the key must exist).
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    sets: Vec<String>,
    /// Configuration file (gains, limits, calibration) [default: the shipped daemon/config/rdbd.toml].
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Path objective: least articulation at L_max, or the paper's plain max-L (the pinned runs keep rdbd's default).
    #[arg(long, default_value = "min-articulation", value_parser = ["min-articulation", "paper"])]
    objective: String,
    /// Proportional gain, PWM duty per degree of error, for all joints (overrides the config).
    #[arg(long, value_name = "DUTY_PER_DEG")]
    kp: Option<f64>,
    /// Run only these cells of the selected grid, comma-separated (each run keeps its seed; only their paths are checked against the servo; the scorecard judges the cells run).
    #[arg(
        long,
        value_name = "CELL,...",
        value_delimiter = ',',
        conflicts_with = "trace"
    )]
    only: Vec<String>,
    /// Print one line: the --sets, the scorecard's one-line form, the time, and `pinned ok/FAIL`.
    #[arg(long, conflicts_with = "trace")]
    summary: bool,
    /// Trace one run of this cell (8mm_10dps, flip, inchworm) instead of running the grid.
    #[arg(long, value_name = "CELL")]
    trace: Option<String>,
    /// With --trace: run K of the cell under the base seed (--seed) [default: 1].
    #[arg(long, value_name = "K", requires = "trace", value_parser = runs_range())]
    run: Option<u32>,
    /// With --trace: this simulator seed itself instead of the grid's.
    #[arg(long, value_name = "S", requires = "trace", conflicts_with = "run")]
    trace_seed: Option<u64>,
    /// With --trace: print every this many ms.
    #[arg(long, value_name = "MS", default_value_t = 100, requires = "trace", value_parser = clap::value_parser!(u64).range(1..))]
    every: u64,
}

/// A number of runs, as `--runs` takes it.
fn runs_range() -> clap::builder::RangedI64ValueParser<u32> {
    clap::value_parser!(u32).range(1..=i64::from(grid::MAX_RUNS))
}

/// Keeps every `every`-th published state.
struct Every {
    every: u64,
    states: Vec<State>,
}

impl Bus for Every {
    fn publish_state(&mut self, s: &State) {
        if s.cycle.is_multiple_of(self.every) {
            self.states.push(*s);
        }
    }
    fn publish_event(&mut self, _: &Event) {}
}

/// One traced tick: the truth, the base link, what touches the ground.
type TraceRow = (SimTruth, usize, Option<(usize, bool)>);

/// SimBoard, keeping what only the simulator knows every `every` reads: the
/// true state, the base link and what touches the ground.
struct Traced {
    board: sim::SimBoard,
    every: u64,
    reads: u64,
    rows: Vec<TraceRow>,
}

impl Board for Traced {
    fn read(&mut self) -> Result<Option<RawSample>, BoardError> {
        let r = self.board.read();
        if self.reads.is_multiple_of(self.every) {
            let robot = self.board.robot();
            self.rows
                .push((robot.truth(), robot.base_link(), robot.contact()));
        }
        self.reads += 1;
        r
    }
    fn write(&mut self, cmd: &RawCommand) -> Result<(), BoardError> {
        self.board.write(cmd)
    }
    fn health(&self) -> LinkHealth {
        self.board.health()
    }
    fn hello(&self) -> Option<Hello> {
        self.board.hello()
    }
}

impl SimHooks for Traced {
    fn truth(&self) -> SimTruth {
        self.board.truth()
    }
    fn skip_periods(&mut self, periods: u64) {
        self.board.skip_periods(periods)
    }
}

impl From<SweepError> for CliError {
    fn from(e: SweepError) -> CliError {
        CliError::Experiment(e.into())
    }
}

/// The simulator's parameters: `--sim` or the shipped ones, with the `--set`s.
fn sim_params(a: &SimSweepArgs) -> Result<sim::SimParams, SweepError> {
    let mut text = match &a.sim {
        Some(f) => {
            ::files::read_to_string(f, ::files::CONFIG).map_err(|source| SweepError::Read {
                path: f.clone(),
                source,
            })?
        }
        None => sim::DEFAULT_SIM_TOML.to_string(),
    };
    for s in &a.sets {
        text = sweep::set_key(&text, s)?;
    }
    Ok(sim::SimParams::from_toml_str(&text)?)
}

impl SimSweepArgs {
    fn objective(&self) -> Objective {
        Objective::from_name(&self.objective).unwrap_or_default()
    }
}

/// `rdbd experiment sim-sweep`: the grid (or one traced run), printed.
pub fn run(a: &SimSweepArgs) -> Result<ExitCode, CliError> {
    let sim = sim_params(a)?;
    let robot = setup::load_robot(None)?;
    let mut config = setup::load_config(a.config.as_deref())?;
    if let Some(k) = a.kp {
        crate::set_kp(&mut config, k)?;
    }
    if let Some(name) = &a.trace {
        trace(a, name, &robot, &config, sim)?;
        return Ok(ExitCode::SUCCESS);
    }
    // As `rdbd experiment` does: before the paths are made and the grid runs.
    if let Some(out) = &a.out {
        super::check_simulated_out(out)?;
    }
    let mut selection = a.selection.selection();
    if a.no_gaits {
        selection.gaits = Some(vec!["none".into()]);
    }
    let mut grid = selection.apply(GridSpec::paper())?;
    if let Some(n) = a.seeds {
        grid.rolling_runs = n;
    }
    if let Some(n) = a.gait_seeds {
        grid.gait_runs = n;
    }
    let names: Vec<String> = grid.cells().iter().map(|c| c.name()).collect();
    if let Some(bad) = a.only.iter().find(|c| !names.contains(c)) {
        return Err(SweepError::Only {
            cell: bad.clone(),
            cells: names.join(", "),
        }
        .into());
    }
    let specs: Vec<_> = grid
        .runs()
        .into_iter()
        .filter(|s| a.only.is_empty() || a.only.contains(&s.cell.name()))
        .collect();
    // With --only, only those cells' paths are loaded and checked: a path
    // the servo cannot follow refuses the cells that play it, not the rest.
    let selected = grid
        .cells()
        .into_iter()
        .filter(|c| a.only.is_empty() || a.only.contains(&c.name()));
    let cells = batch::prepare_cells(selected, &robot, &config.config, a.objective())?;
    let inputs = batch::BatchInputs {
        robot: &robot,
        config: &config.config,
        calibration: &config.calibration,
        sim,
        cells: &cells,
    };
    let started = std::time::Instant::now();
    let runs = experiment::run_batch(&specs, &inputs, |_, _| {});
    let ran_s = started.elapsed().as_secs_f64();
    let (outcomes, tables, card) = match &a.out {
        Some(dir) => {
            let from = files::Provenance {
                board: format!(
                    "batch simulator (rdbd experiment sim-sweep{}{}), a seed per run",
                    a.sim
                        .as_ref()
                        .map_or(String::new(), |f| format!(" --sim {}", f.display())),
                    a.sets
                        .iter()
                        .map(|s| format!(" --set {s}"))
                        .collect::<String>()
                ),
                config: config.name.clone(),
                objective: a.objective().name().to_string(),
                energy_window: experiment::EnergyWindow::Playback,
            };
            let o = experiment::write_batch(dir, &grid, &runs, &robot, &cells, &from)?;
            (o.outcomes, o.tables, o.scorecard)
        }
        None => experiment::assess(&grid, &runs),
    };
    let pinned = sweep::pinned(&robot, &config.config, sim).map_err(SweepError::from)?;
    let pinned_ok = pinned.iter().all(|p| p.2);
    if a.summary {
        say!(
            "{} | {} | {ran_s:.1} s | pinned {}",
            a.sets.join(" "),
            experiment::score::line(&tables),
            if pinned_ok { "ok" } else { "FAIL" }
        );
        return Ok(ExitCode::SUCCESS);
    }
    // Tables 2-5 (tables.md's), each run's max φ − φ₀, then what rdbd prints.
    if !tables.rolling.is_empty() {
        for g in experiment::tables::Grid::ALL {
            say!("{}", tables.grid_markdown(g));
        }
    }
    say!("{}", tables.table5_markdown());
    say!("max φ − φ0 per run (deg):");
    for c in &tables.rolling {
        let v: Vec<String> = outcomes
            .iter()
            .filter(|o| o.cell == c.cell)
            .map(|o| {
                o.max_rolling_angle_deg
                    .map_or("?".into(), |m| format!("{m:.0}"))
            })
            .collect();
        say!("  {}: {}", c.cell.name(), v.join(" "));
    }
    say!();
    say!("{}", console::ran_line(&grid, runs.len(), ran_s));
    {
        // Each text ends in its newline already.
        let mut out = std::io::stdout().lock();
        let _ = write!(out, "{}", console::cells_text(&tables));
        let _ = write!(out, "{}", console::scorecard_text(&tables, &card));
    }
    let words: Vec<String> = pinned
        .iter()
        .map(|(n, max, ok)| format!("{n} {max:.0}°{}", if *ok { "" } else { " (!)" }))
        .collect();
    say!(
        "pinned (experiment/tests/paper_outcomes.rs, seed {}): {} — {}",
        sweep::PINNED_SEED,
        if pinned_ok { "ok" } else { "FAIL" },
        words.join(", ")
    );
    Ok(ExitCode::SUCCESS)
}

/// `--trace NAME`: one run through the grid's loop, printed every `--every` ms.
fn trace(
    a: &SimSweepArgs,
    name: &str,
    robot: &model::Robot,
    config: &setup::LoadedConfig,
    sim: sim::SimParams,
) -> Result<(), CliError> {
    let not_a_cell = || SweepError::TraceCell(name.to_string());
    let cell = match model::TrajectoryName::parse(name).map_err(|_| not_a_cell())? {
        model::TrajectoryName::Rolling { l_max_mm, rate_dps } => {
            experiment::Cell::Rolling { l_max_mm, rate_dps }
        }
        _ => match name {
            "flip" => experiment::Cell::Gait {
                gait: experiment::Gait::Flip,
            },
            "inchworm" => experiment::Cell::Gait {
                gait: experiment::Gait::Inchworm,
            },
            _ => return Err(not_a_cell().into()),
        },
    };
    if a.selection.seed.is_some() && a.run.is_none() && a.trace_seed.is_none() {
        // --seed was the traced run's own seed before it was rdbd
        // experiment's base seed: say which is meant.
        return Err(SweepError::TraceSeed.into());
    }
    let base = a.selection.seed.unwrap_or(GridSpec::paper().seed);
    let run = a.run.unwrap_or(1);
    let seed = a
        .trace_seed
        .unwrap_or_else(|| grid::run_seed(base, &cell, run));
    let one = GridSpec {
        lengths_mm: match cell {
            experiment::Cell::Rolling { l_max_mm, .. } => vec![l_max_mm],
            _ => Vec::new(),
        },
        rates_dps: match cell {
            experiment::Cell::Rolling { rate_dps, .. } => vec![rate_dps],
            _ => Vec::new(),
        },
        gaits: match cell {
            experiment::Cell::Gait { gait } => vec![gait],
            _ => Vec::new(),
        },
        ..GridSpec::paper()
    };
    let prepared = batch::prepare(&one, robot, &config.config, a.objective())?;
    let t = &prepared[0].trajectory;
    let mut board = Traced {
        board: batch::sim_board(sim, robot, &config.calibration, seed),
        every: a.every,
        reads: 0,
        rows: Vec::new(),
    };
    let mut bus = Every {
        every: a.every,
        states: Vec::new(),
    };
    let (stats, _, _) = batch::run_on_board(
        &mut board,
        t,
        robot,
        &config.config,
        &config.calibration,
        seed,
        &mut bus,
    );
    let which = match a.trace_seed {
        Some(_) => String::new(),
        None => format!(" (run {run} under base seed {base})"),
    };
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "# {name}, seed {seed}{which}: max φ − φ0 {:.1}°\n\
         t_s mode phi_ref phi psi_meas | base contact phi_true phi_dot psi_true L_mm | \
         theta_ref[3] theta[3] duty[3] motor_a travel_mm",
        stats.phi_max.to_degrees()
    )
    .or_else(closed_pipe)?;
    let phi0 = bus.states.first().map_or(0.0, |s| s.phi_true);
    let d = f64::to_degrees;
    for (s, (truth, base, contact)) in bus.states.iter().zip(&board.rows) {
        let written = writeln!(
            out,
            "{:.2} {} {:.1} {:.1} {:.1} | {} {} {:.1} {:.1} {:.1} {:.2} | {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.3} {:.1}",
            s.t_run_ns as f64 * 1e-9,
            s.mode,
            d(s.phi_ref),
            d(s.phi_true - phi0),
            d(s.psi),
            base,
            match contact {
                Some((g, false)) => format!("arc{g}"),
                Some((g, true)) => format!("corner{g}"),
                None => "-".into(),
            },
            d(truth.phi),
            d(truth.phi_dot),
            d(truth.cg_angle),
            truth.cg_length_mm,
            d(s.theta_ref[0]),
            d(s.theta_ref[1]),
            d(s.theta_ref[2]),
            d(s.theta_meas[0]),
            d(s.theta_meas[1]),
            d(s.theta_meas[2]),
            s.duty[0],
            s.duty[1],
            s.duty[2],
            s.motor_current_a,
            s.travel_mm,
        );
        if let Err(e) = written {
            return closed_pipe(e);
        }
    }
    Ok(())
}

/// A closed pipe (`--trace … | head`) ends the trace quietly; other write
/// errors are errors.
fn closed_pipe(e: std::io::Error) -> Result<(), CliError> {
    match ::files::is_closed_pipe(&e) {
        true => Ok(()),
        false => Err(SweepError::Stdout(e).into()),
    }
}
