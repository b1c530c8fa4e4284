//! `rdbd experiment`: the paper's experiments (Section IV of Phipps & Minor
//! 2007) with one command. The rolling grid (Max. CG Offset Length 2, 4, 6,
//! 8 mm × 10, 20, 30 °/s, five runs each) and the flipping and inchworm
//! gaits (ten runs each), with the same loop and controller as live runs:
//! in batch mode on the simulated clock, or one run at a time on the robot
//! (`--port`). Out come Tables 2-5 with the paper's values beside, every
//! run's report, an index, the series for the plots, and a scorecard.
//!
//! One concern per file:
//! - `grid`: which runs, and each run's seed (pure);
//! - `paper`: the paper's values, cell by cell;
//! - `outcome`: what the tables take from a run's report;
//! - `tables`: the runs aggregated into Tables 2-5, as markdown and CSV (pure);
//! - `score`: the scorecard against the paper (pure);
//! - `console`: what a simulated grid prints (`rdbd experiment` and
//!   `rdbd experiment sim-sweep` alike);
//! - `sweep`: what the simulator's calibration sweeps add (`--set`, the
//!   pinned outcomes);
//! - `batch`: the grid on the simulated robot, over every core;
//! - `hardware`: the grid on the robot, with the operator, resumable;
//! - `files`: the output directory.
//!
//! Depends on rdb-daemon (every run of the grid is the daemon's loop and
//! controller, in batch on the simulated clock or live on the robot), the
//! simulator and the trajectory cache; not on rdb-log (it reads run reports,
//! not recordings) nor on any plotting (rdb-traj draws the figures from the
//! files written here). Only the `rdbd` binary depends on it.

pub mod batch;
pub mod console;
pub mod files;
pub mod grid;
pub mod hardware;
pub mod outcome;
pub mod paper;
pub mod score;
pub mod sweep;
pub mod tables;

pub use batch::{prepare, run_batch, BatchInputs, BatchRun, Prepared, TracePoint};
pub use files::Provenance;
pub use grid::{Cell, Gait, GridError, GridSpec, RunSpec, Selection};
pub use hardware::{run_session, LiveInputs, SessionEnd};
pub use outcome::{EnergyWindow, RunOutcome};
pub use score::Scorecard;
pub use tables::Tables;

use std::path::{Path, PathBuf};

/// Why an experiment could not run or could not write its results; each
/// names the flag, file or what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error(transparent)]
    Grid(#[from] GridError),
    #[error(transparent)]
    Setup(#[from] daemon::setup::SetupError),
    #[error(transparent)]
    Live(#[from] daemon::live::LiveError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A cell of the selection cannot be played on this robot.
    #[error("cell {cell} of the grid: {problem}; leave it out of --lengths, --rates or --gaits (sim-sweep: or of --only)")]
    Cell { cell: String, problem: String },
    /// The state file of a hardware grid cannot be used.
    #[error("{}: {problem}", path.display())]
    State { path: PathBuf, problem: String },
    /// A simulated grid asked to write where a hardware grid is kept.
    #[error(
        "--out {}: holds a grid run on the robot ({}); a simulated grid would overwrite its tables: give it another --out",
        dir.display(), files::STATE_FILE
    )]
    HardwareDir { dir: PathBuf },
    /// A grid on the robot asked to write where a simulated grid is kept.
    #[error(
        "--out {}: holds a simulated grid ({}, no {}); a grid on the robot would stand beside its reports and plots: give it another --out, or remove that directory first",
        dir.display(), files::EXPERIMENT_FILE, files::STATE_FILE
    )]
    SimulatedDir { dir: PathBuf },
    /// `--out` holds a file no grid wrote there: nothing is removed.
    #[error(
        "--out {}: holds {}, which no grid of rdbd experiment wrote there (it is not in {}); a grid replaces only its own files, so nothing was removed or written: give another --out, or move that file away",
        dir.display(), file.display(), files::MANIFEST
    )]
    ForeignFile { dir: PathBuf, file: PathBuf },
    /// Reading the operator's answers or writing the prompts failed.
    #[error("terminal: {0}")]
    Terminal(std::io::Error),
    /// A calibration sweep's flags (`rdbd experiment sim-sweep`).
    #[error(transparent)]
    Sweep(#[from] sweep::SweepError),
}

/// What a finished simulated grid produced.
pub struct BatchOutcome {
    pub tables: Tables,
    pub scorecard: Scorecard,
    pub outcomes: Vec<RunOutcome>,
}

/// What the tables take from each of a simulated grid's runs (their
/// reports named as [`write_batch`] keeps them), the tables and the
/// scorecard: what `rdbd experiment` and `rdbd experiment sim-sweep` both show.
pub fn assess(grid: &GridSpec, runs: &[BatchRun]) -> (Vec<RunOutcome>, Tables, Scorecard) {
    let outcomes: Vec<RunOutcome> = runs
        .iter()
        .map(|r| {
            RunOutcome::new(
                &r.spec,
                Some(r.spec.seed),
                &r.report,
                &files::report_file(&r.spec.key()),
                None,
            )
        })
        .collect();
    let tables = Tables::build(grid, &outcomes);
    let scorecard = Scorecard::of(&tables);
    (outcomes, tables, scorecard)
}

/// Writes everything a simulated grid's runs give into `dir`: each run's
/// report, the index, the tables, the scorecard, the rolling-angle series
/// and the joint paths. `runs` in grid order.
pub fn write_batch(
    dir: &Path,
    grid: &GridSpec,
    runs: &[BatchRun],
    robot: &model::Robot,
    cells: &[Prepared],
    from: &Provenance,
) -> Result<BatchOutcome, ExperimentError> {
    if hardware::state_file(dir).is_some() {
        return Err(ExperimentError::HardwareDir {
            dir: dir.to_owned(),
        });
    }
    // Refused before anything is written; the earlier grid stays whole
    // until the new one is all written (into the staging folder).
    files::check_only_grid_files(dir)?;
    let staging = files::fresh_staging(dir)?;
    let written = (|| {
        let at = staging.as_path();
        for r in runs {
            files::write(at, &files::report_file(&r.spec.key()), &r.report.to_json())?;
        }
        let (outcomes, tables, scorecard) = assess(grid, runs);
        files::write_tables(at, &tables, &scorecard, &outcomes, from)?;
        let series: Vec<(Cell, u32, &[TracePoint])> = runs
            .iter()
            .map(|r| (r.spec.cell, r.spec.run, r.trace.as_slice()))
            .collect();
        files::write(
            at,
            files::ROLLING_ANGLE_CSV,
            &files::rolling_angle_csv(&series),
        )?;
        files::write_paths(at, robot, cells)?;
        Ok(BatchOutcome {
            tables,
            scorecard,
            outcomes,
        })
    })();
    match written {
        Ok(outcome) => {
            files::replace_grid(dir, &staging)?;
            Ok(outcome)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            Err(e)
        }
    }
}

/// The tables and scorecard of a hardware grid's finished runs, written
/// into `dir` (after every run, so an interrupted grid has its tables too).
pub fn write_hardware_tables(
    dir: &Path,
    grid: &GridSpec,
    runs: &[RunOutcome],
    from: &Provenance,
) -> Result<Scorecard, ExperimentError> {
    // In grid order; runs of cells outside this selection stay in the state only.
    let in_grid: Vec<RunOutcome> = grid
        .runs()
        .iter()
        .filter_map(|s| runs.iter().find(|r| r.key == s.key()).cloned())
        .collect();
    let tables = Tables::build(grid, &in_grid);
    let scorecard = Scorecard::of(&tables);
    files::write_tables(dir, &tables, &scorecard, &in_grid, from)?;
    // No true φ on hardware: the header alone, so the plotter says why.
    files::write(
        dir,
        files::ROLLING_ANGLE_CSV,
        &files::rolling_angle_csv(&[]),
    )?;
    Ok(scorecard)
}
