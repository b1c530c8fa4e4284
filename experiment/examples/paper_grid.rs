//! The simulator's calibration tool: `rdbd experiment`'s simulated grid
//! (`experiment`: the same runs, seeds, measures, tables and
//! scorecard), with what the calibration sweeps need on top: the
//! simulator's parameters changed key by key, a one-line scorecard, single
//! cells, and a trace of one run with what only the simulator knows
//! (docs/simulator.md, "Calibration"; scripts/sim-sweep.sh).
//!
//! ```text
//! cargo run --release -p rdb-experiment --example paper_grid -- [--runs N] [--lengths MM,...]
//!     [--rates DPS,...] [--gaits GAIT,...|--no-gaits] [--seed BASE] [--out DIR]
//!     [--sim FILE] [--set TABLE.KEY=VALUE]... [--config FILE] [--kp K]
//!     [--only CELL,...] [--summary]
//! cargo run --release -p rdb-experiment --example paper_grid -- --trace NAME [--run K | --trace-seed S]
//!     [--seed BASE] [--every MS] [--sim FILE] [--set ...] [--config FILE] [--kp K]
//! ```
//!
//! - `--runs`, `--lengths`, `--rates`, `--gaits`, `--seed`, `--out` are
//!   `rdbd experiment`'s: for the same flags and parameters this prints what
//!   `rdbd experiment` prints (run count and time, the cells, the scorecard
//!   and its one-line form), after Tables 2-5 and each run's max φ − φ₀.
//!   A run's seed depends on the base seed, its cell and its number only
//!   (`experiment::grid::run_seed`). `--no-gaits` is `--gaits none`;
//!   `--seeds N` and `--gait-seeds N` set the runs of rolling cells and of
//!   gaits apart. Without `--out` nothing is written.
//! - `--sim` replaces drivers/sim/config/sim.toml; `--set` then changes one
//!   of its keys (repeatable), e.g. `--set rolling.static_torque_nm=0.0012`.
//! - `--config` replaces daemon/config/rdbd.toml, `--kp` the P gain (duty per
//!   degree, all joints).
//! - `--only 8mm_10dps,...` runs only those cells of the selected grid (each
//!   run keeps its seed; the scorecard judges the cells run).
//! - `--summary` prints one line: the `--set`s, the scorecard's one-line
//!   form, the time, and `pinned ok/FAIL`: whether the runs
//!   experiment/tests/paper_outcomes.rs pins (seed 3, not grid runs) come out as
//!   pinned with these parameters. The full output prints the pinned runs too.
//! - `--trace NAME` runs run K (default 1) of cell NAME with the grid's seed
//!   for it (or seed S) and prints its time series every `--every` ms
//!   (default 100): mode, φ_ref, true φ − φ₀, ψ of the measured shape; the
//!   simulator's base link, contact, true φ, φ̇, ψ and L; θ_ref, θ, duty,
//!   motor current, distance.

use daemon::bus::Bus;
use daemon::setup;
use drivers::protocol::Hello;
use drivers::{Board, BoardError, LinkHealth, RawCommand, RawSample};
use drivers::{SimHooks, SimTruth};
use experiment::{self, batch, console, files, grid, sweep, GridSpec, Selection};
use ipc::{Event, State};
use model::Objective;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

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

/// The command line.
#[derive(Default)]
struct Args {
    selection: Selection,
    rolling_runs: Option<u32>,
    gait_runs: Option<u32>,
    out: Option<PathBuf>,
    sim: Option<PathBuf>,
    sets: Vec<String>,
    config: Option<PathBuf>,
    kp: Option<f64>,
    only: Vec<String>,
    summary: bool,
    trace: Option<String>,
    run: Option<u32>,
    trace_seed: Option<u64>,
    every: u64,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        every: 100,
        ..Args::default()
    };
    let list = |v: String| v.split(',').map(str::to_string).collect::<Vec<_>>();
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let mut value = || args.next().ok_or(format!("{flag} needs a value"));
        let number = |v: String| {
            v.parse::<u64>()
                .map_err(|_| format!("{flag} {v:?}: not a whole number"))
        };
        match flag.as_str() {
            "--runs" => a.selection.runs = Some(number(value()?)? as u32),
            "--seeds" => a.rolling_runs = Some(number(value()?)? as u32),
            "--gait-seeds" => a.gait_runs = Some(number(value()?)? as u32),
            "--lengths" => a.selection.lengths = Some(list(value()?)),
            "--rates" => a.selection.rates = Some(list(value()?)),
            "--gaits" => a.selection.gaits = Some(list(value()?)),
            "--no-gaits" => a.selection.gaits = Some(vec!["none".into()]),
            "--seed" => a.selection.seed = Some(number(value()?)?),
            "--out" => a.out = Some(value()?.into()),
            "--sim" => a.sim = Some(value()?.into()),
            "--set" => a.sets.push(value()?),
            "--config" => a.config = Some(value()?.into()),
            "--kp" => {
                let v = value()?;
                a.kp = Some(v.parse().map_err(|_| format!("--kp {v:?}: not a number"))?);
            }
            "--only" => a.only = list(value()?),
            "--summary" => a.summary = true,
            "--trace" => a.trace = Some(value()?),
            "--run" => a.run = Some(number(value()?)? as u32),
            "--trace-seed" => a.trace_seed = Some(number(value()?)?),
            "--every" => a.every = number(value()?)?.max(1),
            other => return Err(format!("unknown argument {other} (see the example's doc)")),
        }
    }
    Ok(a)
}

/// The simulator's parameters: `--sim` or the shipped ones, with the `--set`s.
fn sim_params(a: &Args) -> Result<sim::SimParams, String> {
    let mut text = match &a.sim {
        Some(f) => std::fs::read_to_string(f).map_err(|e| format!("--sim {}: {e}", f.display()))?,
        None => sim::DEFAULT_SIM_TOML.to_string(),
    };
    for s in &a.sets {
        text = sweep::set_key(&text, s).map_err(|e| e.to_string())?;
    }
    sim::SimParams::from_toml_str(&text).map_err(|e| format!("--sim/--set: {e}"))
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("paper_grid: {e}");
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<(), String> {
    let a = parse_args()?;
    let sim = sim_params(&a)?;
    let robot = setup::load_robot(None).map_err(|e| e.to_string())?;
    let mut config = setup::load_config(a.config.as_deref()).map_err(|e| e.to_string())?;
    if let Some(k) = a.kp {
        config.config.control.kp_per_deg = [k; 3];
    }
    if let Some(name) = &a.trace {
        return trace(&a, name, &robot, &config, sim);
    }
    let mut grid = a
        .selection
        .apply(GridSpec::paper())
        .map_err(|e| e.to_string())?;
    for (flag, n, runs) in [
        ("--seeds", a.rolling_runs, &mut grid.rolling_runs),
        ("--gait-seeds", a.gait_runs, &mut grid.gait_runs),
    ] {
        match n {
            Some(n) if (1..=grid::MAX_RUNS).contains(&n) => *runs = n,
            Some(n) => return Err(format!("{flag} {n}: must be within 1..={}", grid::MAX_RUNS)),
            None => {}
        }
    }
    let names: Vec<String> = grid.cells().iter().map(|c| c.name()).collect();
    if let Some(bad) = a.only.iter().find(|c| !names.contains(c)) {
        return Err(format!(
            "--only {bad}: not a cell of the selected grid ({})",
            names.join(", ")
        ));
    }
    let specs: Vec<_> = grid
        .runs()
        .into_iter()
        .filter(|s| a.only.is_empty() || a.only.contains(&s.cell.name()))
        .collect();
    let cells = batch::prepare(&grid, &robot, &config.config, Objective::MinArticulation)
        .map_err(|e| e.to_string())?;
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
                    "batch simulator (paper_grid{}{}), a seed per run",
                    a.sim
                        .as_ref()
                        .map_or(String::new(), |f| format!(" --sim {}", f.display())),
                    a.sets
                        .iter()
                        .map(|s| format!(" --set {s}"))
                        .collect::<String>()
                ),
                config: config.name.clone(),
                objective: Objective::MinArticulation.name().to_string(),
                energy_window: experiment::EnergyWindow::Playback,
            };
            let o = experiment::write_batch(dir, &grid, &runs, &robot, &cells, &from)
                .map_err(|e| e.to_string())?;
            (o.outcomes, o.tables, o.scorecard)
        }
        None => experiment::assess(&grid, &runs),
    };
    let pinned = sweep::pinned(&robot, &config.config, sim).map_err(|e| e.to_string())?;
    let pinned_ok = pinned.iter().all(|p| p.2);
    if a.summary {
        println!(
            "{} | {} | {ran_s:.1} s | pinned {}",
            a.sets.join(" "),
            experiment::score::line(&tables),
            if pinned_ok { "ok" } else { "FAIL" }
        );
        return Ok(());
    }
    // Tables 2-5 (tables.md's), each run's max φ − φ₀, then what rdbd prints.
    if !tables.rolling.is_empty() {
        for g in experiment::tables::Grid::ALL {
            println!("{}", tables.grid_markdown(g));
        }
    }
    println!("{}", tables.table5_markdown());
    println!("max φ − φ0 per run (deg):");
    for c in &tables.rolling {
        let v: Vec<String> = outcomes
            .iter()
            .filter(|o| o.cell == c.cell)
            .map(|o| {
                o.max_rolling_angle_deg
                    .map_or("?".into(), |m| format!("{m:.0}"))
            })
            .collect();
        println!("  {}: {}", c.cell.name(), v.join(" "));
    }
    println!();
    println!("{}", console::ran_line(&grid, runs.len(), ran_s));
    print!("{}", console::cells_text(&tables));
    print!("{}", console::scorecard_text(&tables, &card));
    let words: Vec<String> = pinned
        .iter()
        .map(|(n, max, ok)| format!("{n} {max:.0}°{}", if *ok { "" } else { " (!)" }))
        .collect();
    println!(
        "pinned (experiment/tests/paper_outcomes.rs, seed {}): {} — {}",
        sweep::PINNED_SEED,
        if pinned_ok { "ok" } else { "FAIL" },
        words.join(", ")
    );
    Ok(())
}

/// `--trace NAME`: one run through the grid's loop, printed every `--every` ms.
fn trace(
    a: &Args,
    name: &str,
    robot: &model::Robot,
    config: &setup::LoadedConfig,
    sim: sim::SimParams,
) -> Result<(), String> {
    let cell = match model::TrajectoryName::parse(name).map_err(|e| format!("--trace: {e}"))? {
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
            _ => return Err(format!("--trace {name}: not a cell of the grid")),
        },
    };
    if a.selection.seed.is_some() && a.run.is_none() && a.trace_seed.is_none() {
        // paper_grid's --seed was the traced run's own seed before it was
        // rdbd experiment's base seed: say which is meant.
        return Err(
            "--trace with --seed: give --run K (run K of the cell under that base seed) \
             or --trace-seed S (seed S itself)"
                .into(),
        );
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
    let prepared = batch::prepare(&one, robot, &config.config, Objective::MinArticulation)
        .map_err(|e| e.to_string())?;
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
fn closed_pipe(e: std::io::Error) -> Result<(), String> {
    match e.kind() {
        std::io::ErrorKind::BrokenPipe => Ok(()),
        _ => Err(format!("stdout: {e}")),
    }
}
