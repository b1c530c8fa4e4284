//! What the simulator's calibration sweeps add to a grid
//! (`rdbd experiment sim-sweep`, scripts/sim-sweep.sh; docs/simulator.md,
//! "Calibration"): one key of the simulator's TOML changed at a time, and
//! the check of the outcomes a test pins.

use daemon::config::Config;
use model::{Objective, Robot};
use std::path::PathBuf;

/// Why a `--set TABLE.KEY=VALUE` cannot be applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetError {
    #[error("--set {0:?}: expected TABLE.KEY=VALUE")]
    Form(String),
    #[error("--set {assignment:?}: no key {key} in [{table}] of the simulator's parameters")]
    NoKey {
        assignment: String,
        table: String,
        key: String,
    },
}

/// Why `rdbd experiment sim-sweep` could not run; each names the flag or file.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error(transparent)]
    Set(#[from] SetError),
    #[error("--sim {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("--sim/--set: {0}")]
    Params(#[from] sim::SimError),
    #[error("--only {cell}: not a cell of the selected grid ({cells})")]
    Only { cell: String, cells: String },
    #[error("--trace {0}: not a cell of the grid")]
    TraceCell(String),
    #[error(
        "--trace with --seed: give --run K (run K of the cell under that base seed) \
         or --trace-seed S (seed S itself)"
    )]
    TraceSeed,
    #[error(transparent)]
    Catalogue(#[from] traj::CatalogueError),
    #[error("stdout: {0}")]
    Stdout(std::io::Error),
}

/// `text` (a TOML document) with `key = …` of `[table]` replaced, as
/// `table.key=value` says; the key must be there already (a misspelt key
/// is refused rather than silently added).
pub fn set_key(text: &str, assignment: &str) -> Result<String, SetError> {
    let form = || SetError::Form(assignment.to_string());
    let (path, value) = assignment.split_once('=').ok_or_else(form)?;
    let (table, key) = path.split_once('.').ok_or_else(form)?;
    let (table, key, value) = (table.trim(), key.trim(), value.trim());
    if table.is_empty() || key.is_empty() || value.is_empty() {
        return Err(form());
    }
    let mut current = String::new();
    let mut done = false;
    let out: Vec<String> = text
        .lines()
        .map(|line| {
            let t = line.trim();
            if let Some(name) = t.strip_prefix('[') {
                current = name.trim_end_matches(']').trim().to_string();
            } else if current == table && t.split_once('=').map(|(k, _)| k.trim()) == Some(key) {
                done = true;
                return format!("{key} = {value}");
            }
            line.to_string()
        })
        .collect();
    if !done {
        return Err(SetError::NoKey {
            assignment: assignment.to_string(),
            table: table.to_string(),
            key: key.to_string(),
        });
    }
    Ok(out.join("\n") + "\n")
}

/// The runs experiment/tests/paper_outcomes.rs pins, as (trajectory, rolls a
/// full revolution): `run::run_simulated` with seed [`PINNED_SEED`] (rdbd's
/// default seed: `rdbd --traj 8mm_10dps` with no flag, and `make run`) and
/// the shipped gains.
pub const PINNED: [(&str, bool); 3] = [
    ("8mm_10dps", true),
    ("8mm_30dps", true),
    ("2mm_10dps", false),
];

/// The seed of the pinned runs: the one a user gets with no `--seed` (it was
/// 3 while that one did not roll 8 mm at 10 °/s; docs/simulator.md step 14).
pub const PINNED_SEED: u64 = daemon::run::DEFAULT_SIM_SEED;

/// Would experiment/tests/paper_outcomes.rs pass if `sim` were shipped (with
/// `config` for the shipped gains)? Each pinned run's max φ − φ₀ (degrees)
/// and whether it came out as pinned. These are not runs of the grid: a
/// grid's runs have their own seeds (`grid::run_seed`).
pub fn pinned(
    robot: &Robot,
    config: &Config,
    sim: sim::SimParams,
) -> Result<Vec<(&'static str, f64, bool)>, traj::CatalogueError> {
    let cache = traj::PathCache::new(traj::default_cache_dir());
    let runs = PINNED
        .iter()
        .map(|&(name, rolls)| {
            let t = traj::load(name, robot, &cache, Objective::MinArticulation)?.trajectory;
            Ok((name, rolls, t))
        })
        .collect::<Result<Vec<_>, traj::CatalogueError>>()?;
    Ok(traj::parallel_map(&runs, |_, (name, rolls, t)| {
        let stats = daemon::run::run_simulated(t, robot, config, sim, PINNED_SEED);
        let max = stats.phi_max.to_degrees();
        (*name, max, (max > super::paper::SUCCESS_DEG) == *rolls)
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_changes_one_key_of_one_table_and_refuses_what_is_not_there() {
        let text = "[a]\nx = 1\ny = 2\n[b]\nx = 3\n";
        assert_eq!(
            set_key(text, "b.x=0.5").unwrap(),
            "[a]\nx = 1\ny = 2\n[b]\nx = 0.5\n"
        );
        assert_eq!(
            set_key(text, "a.y = 7").unwrap(),
            "[a]\nx = 1\ny = 7\n[b]\nx = 3\n"
        );
        assert_eq!(
            set_key(text, "b.y=1").unwrap_err().to_string(),
            "--set \"b.y=1\": no key y in [b] of the simulator's parameters"
        );
        assert!(matches!(set_key(text, "x=1"), Err(SetError::Form(_))));
        assert!(matches!(set_key(text, "a.x"), Err(SetError::Form(_))));
        assert!(matches!(set_key(text, "a.x="), Err(SetError::Form(_))));
    }

    /// The shipped simulator's TOML takes a `--set` and still parses, with
    /// the value changed.
    #[test]
    fn the_shipped_parameters_take_a_set() {
        let text = set_key(sim::DEFAULT_SIM_TOML, "supply.voltage_v=12.5").unwrap();
        let p = sim::SimParams::from_toml_str(&text).unwrap();
        assert_eq!(p.supply.voltage_v, 12.5);
    }
}
