//! Which runs an experiment makes (pure): the paper's grid of Section IV, or
//! a selection of it, its cells, its runs and each run's seed.

use model::trajectory::{MAX_LENGTH_MM, MAX_RATE_DPS};
use model::{GaitKind, TrajectoryName};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Runs per rolling cell in the paper (Section IV.B: "five experiments were
/// performed for each trajectory").
pub const PAPER_ROLLING_RUNS: u32 = 5;

/// Runs per gait in the paper (Section IV.C: "ten experiments were performed
/// for each gait type").
pub const PAPER_GAIT_RUNS: u32 = 10;

/// At most this many runs per cell.
pub const MAX_RUNS: u32 = 100;

/// The least `--rates` value, °/s: one revolution in 6 min. Slower rates
/// make runs of hours (0.001 °/s: 100 h) without saying anything new.
pub const MIN_RATE_DPS: f64 = 1.0;

/// A walking gait of Section IV.C, played with its default step count
/// (about a metre).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Gait {
    Flip,
    Inchworm,
}

impl Gait {
    pub fn kind(self) -> GaitKind {
        match self {
            Gait::Flip => GaitKind::Flip,
            Gait::Inchworm => GaitKind::Inchworm,
        }
    }

    /// `flip`, `inchworm`: also the trajectory's name.
    pub fn name(self) -> &'static str {
        self.kind().name()
    }

    /// The paper's name for it in Table 5.
    pub fn paper_name(self) -> &'static str {
        match self {
            Gait::Flip => "Flipping",
            Gait::Inchworm => "Inchworm",
        }
    }
}

/// One cell of the tables: a rolling trajectory (a Max. CG Offset Length at a
/// CG Offset Angle rate) or a gait.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Cell {
    Rolling { l_max_mm: f64, rate_dps: f64 },
    Gait { gait: Gait },
}

impl Cell {
    /// The trajectory's name, which is also the cell's: `8mm_30dps`, `flip`.
    pub fn name(&self) -> String {
        match *self {
            Cell::Rolling { l_max_mm, rate_dps } => {
                TrajectoryName::Rolling { l_max_mm, rate_dps }.to_string()
            }
            Cell::Gait { gait } => gait.name().to_string(),
        }
    }

    pub fn is_rolling(&self) -> bool {
        matches!(self, Cell::Rolling { .. })
    }
}

impl fmt::Display for Cell {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

/// One run of a cell: run `run` (from 1) of `cell`, and the simulator seed
/// it draws its perturbations and noise from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSpec {
    pub cell: Cell,
    pub run: u32,
    pub seed: u64,
}

impl RunSpec {
    /// `8mm_30dps-run2`: the run's name in files, the index and the state.
    pub fn key(&self) -> String {
        run_key(&self.cell, self.run)
    }
}

/// `8mm_30dps-run2`.
pub fn run_key(cell: &Cell, run: u32) -> String {
    format!("{}-run{run}", cell.name())
}

/// What an experiment runs: every L_max × rate as a rolling cell, every gait
/// as a cell of its own, each so many times.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridSpec {
    /// Max. CG Offset Lengths, mm (columns of Tables 2-4).
    pub lengths_mm: Vec<f64>,
    /// CG Offset Angle rates, °/s (rows of Tables 2-4).
    pub rates_dps: Vec<f64>,
    pub gaits: Vec<Gait>,
    pub rolling_runs: u32,
    pub gait_runs: u32,
    /// The base seed every run's seed is derived from ([`run_seed`]).
    pub seed: u64,
}

impl GridSpec {
    /// The paper's: 2, 4, 6, 8 mm × 10, 20, 30 °/s, five runs each, and the
    /// flipping and inchworm gaits, ten runs each (60 + 20 runs); seed 1.
    pub fn paper() -> GridSpec {
        GridSpec {
            lengths_mm: model::trajectory::PAPER_LENGTHS_MM.to_vec(),
            rates_dps: model::trajectory::PAPER_RATES_DPS.to_vec(),
            gaits: vec![Gait::Flip, Gait::Inchworm],
            rolling_runs: PAPER_ROLLING_RUNS,
            gait_runs: PAPER_GAIT_RUNS,
            seed: 1,
        }
    }

    /// The cells: rolling by L_max, then rate (both ascending), then the gaits.
    pub fn cells(&self) -> Vec<Cell> {
        let mut lengths = self.lengths_mm.clone();
        lengths.sort_by(f64::total_cmp);
        let mut rates = self.rates_dps.clone();
        rates.sort_by(f64::total_cmp);
        let mut gaits = self.gaits.clone();
        gaits.sort();
        let rolling = lengths.iter().flat_map(|&l_max_mm| {
            rates
                .iter()
                .map(move |&rate_dps| Cell::Rolling { l_max_mm, rate_dps })
        });
        rolling
            .chain(gaits.into_iter().map(|gait| Cell::Gait { gait }))
            .collect()
    }

    /// Runs of `cell`.
    pub fn runs_of(&self, cell: &Cell) -> u32 {
        if cell.is_rolling() {
            self.rolling_runs
        } else {
            self.gait_runs
        }
    }

    /// Every run, cell by cell (all runs of a cell one after the other, as
    /// an operator makes them).
    pub fn runs(&self) -> Vec<RunSpec> {
        self.cells()
            .into_iter()
            .flat_map(|cell| {
                (1..=self.runs_of(&cell)).map(move |run| RunSpec {
                    cell,
                    run,
                    seed: run_seed(self.seed, &cell, run),
                })
            })
            .collect()
    }
}

/// The seed of run `run` of `cell` under base seed `base`: distinct for
/// every run of every cell, and the same whichever selection of the grid is
/// run (it depends on the cell's name, not on its place in the grid). Kept
/// below 2^53 so that JSON readers that hold numbers as doubles (Python,
/// JavaScript) read it exactly.
pub fn run_seed(base: u64, cell: &Cell, run: u32) -> u64 {
    // FNV-1a of the name, then splitmix64's finaliser over the three inputs.
    let name = model::format::fnv1a(cell.name().as_bytes());
    let mut z = base
        .wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add(name)
        .wrapping_add(u64::from(run).wrapping_mul(0xd1b5_4a32_d192_ed03));
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    (z ^ (z >> 31)) & ((1 << 53) - 1)
}

/// Why a grid selection was refused; each names the flag and the value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    #[error("--{flag} {value:?}: not a number")]
    NotANumber { flag: &'static str, value: String },
    #[error("--{flag} {value}: must be within (0, {max}]")]
    OutOfRange {
        flag: &'static str,
        value: f64,
        max: f64,
    },
    #[error("--rates {value}: must be within [{MIN_RATE_DPS}, {max}] °/s (below {MIN_RATE_DPS} °/s a run takes over 6 minutes)")]
    RateOutOfRange { value: f64, max: f64 },
    #[error("--{flag} {value}: given twice")]
    Twice { flag: &'static str, value: String },
    #[error("--gaits {0:?}: not a gait (flip, inchworm, or none)")]
    NotAGait(String),
    #[error("--{flag}: `none` cannot be combined with other values")]
    NoneWithOthers { flag: &'static str },
    #[error("--runs {0}: must be within 1..={MAX_RUNS}")]
    Runs(u32),
    #[error("nothing to run: the selection has no rolling cell and no gait")]
    Empty,
}

/// `none` alone selects nothing; otherwise every value once.
fn values<'a>(flag: &'static str, given: &'a [String]) -> Result<Vec<&'a str>, GridError> {
    let v: Vec<&str> = given.iter().map(|s| s.trim()).collect();
    if v.contains(&"none") {
        return if v.len() == 1 {
            Ok(Vec::new())
        } else {
            Err(GridError::NoneWithOthers { flag })
        };
    }
    for (i, a) in v.iter().enumerate() {
        if v[..i].contains(a) {
            return Err(GridError::Twice {
                flag,
                value: a.to_string(),
            });
        }
    }
    Ok(v)
}

fn numbers(flag: &'static str, given: &[String], max: f64) -> Result<Vec<f64>, GridError> {
    let mut out: Vec<f64> = Vec::new();
    for v in values(flag, given)? {
        let x: f64 = v.parse().map_err(|_| GridError::NotANumber {
            flag,
            value: v.to_string(),
        })?;
        if !(x > 0.0 && x <= max) {
            return Err(GridError::OutOfRange {
                flag,
                value: x,
                max,
            });
        }
        if out.contains(&x) {
            return Err(GridError::Twice {
                flag,
                value: v.to_string(),
            });
        }
        out.push(x);
    }
    Ok(out)
}

/// What `--runs`, `--lengths`, `--rates`, `--gaits` and `--seed` select from
/// `base`; each list as given on the command line (`none` for an empty one).
#[derive(Debug, Clone, Default)]
pub struct Selection {
    pub runs: Option<u32>,
    pub lengths: Option<Vec<String>>,
    pub rates: Option<Vec<String>>,
    pub gaits: Option<Vec<String>>,
    pub seed: Option<u64>,
}

impl Selection {
    /// `base` narrowed (or widened) by what was given. `--runs` sets the
    /// runs of rolling cells and gaits alike.
    pub fn apply(&self, base: GridSpec) -> Result<GridSpec, GridError> {
        let mut g = base;
        if let Some(l) = &self.lengths {
            g.lengths_mm = numbers("lengths", l, MAX_LENGTH_MM)?;
        }
        if let Some(r) = &self.rates {
            g.rates_dps = numbers("rates", r, MAX_RATE_DPS).map_err(|e| match e {
                GridError::OutOfRange { value, max, .. } => {
                    GridError::RateOutOfRange { value, max }
                }
                e => e,
            })?;
            if let Some(&value) = g.rates_dps.iter().find(|&&r| r < MIN_RATE_DPS) {
                return Err(GridError::RateOutOfRange {
                    value,
                    max: MAX_RATE_DPS,
                });
            }
        }
        if let Some(gaits) = &self.gaits {
            g.gaits = values("gaits", gaits)?
                .into_iter()
                .map(|v| match v {
                    "flip" => Ok(Gait::Flip),
                    "inchworm" => Ok(Gait::Inchworm),
                    other => Err(GridError::NotAGait(other.to_string())),
                })
                .collect::<Result<_, _>>()?;
        }
        if let Some(n) = self.runs {
            if !(1..=MAX_RUNS).contains(&n) {
                return Err(GridError::Runs(n));
            }
            (g.rolling_runs, g.gait_runs) = (n, n);
        }
        if let Some(s) = self.seed {
            g.seed = s;
        }
        if g.runs().is_empty() {
            return Err(GridError::Empty);
        }
        Ok(g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn list(v: &[&str]) -> Option<Vec<String>> {
        Some(v.iter().map(|s| s.to_string()).collect())
    }

    #[test]
    fn the_paper_grid_is_60_rolling_runs_and_20_gait_runs() {
        let runs = GridSpec::paper().runs();
        assert_eq!(runs.len(), 80);
        assert_eq!(runs.iter().filter(|r| r.cell.is_rolling()).count(), 60);
        assert_eq!(runs[0].key(), "2mm_10dps-run1");
        assert_eq!(runs[4].key(), "2mm_10dps-run5");
        assert_eq!(runs[5].key(), "2mm_20dps-run1");
        assert_eq!(runs[59].key(), "8mm_30dps-run5");
        assert_eq!(runs[60].key(), "flip-run1");
        assert_eq!(runs[79].key(), "inchworm-run10");
    }

    #[test]
    fn every_run_has_its_own_seed_whatever_the_selection() {
        let all = GridSpec::paper().runs();
        let mut seeds: Vec<u64> = all.iter().map(|r| r.seed).collect();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!(seeds.len(), all.len(), "seeds repeat");
        assert!(seeds.iter().all(|&s| s < 1 << 53));
        let some = Selection {
            lengths: list(&["8"]),
            rates: list(&["30"]),
            gaits: list(&["none"]),
            ..Selection::default()
        }
        .apply(GridSpec::paper())
        .unwrap()
        .runs();
        let same: Vec<u64> = all
            .iter()
            .filter(|r| r.cell.name() == "8mm_30dps")
            .map(|r| r.seed)
            .collect();
        assert_eq!(some.iter().map(|r| r.seed).collect::<Vec<_>>(), same);
        // Another base seed, other seeds.
        let other = Selection {
            seed: Some(2),
            ..Selection::default()
        }
        .apply(GridSpec::paper())
        .unwrap()
        .runs();
        assert!(other.iter().zip(&all).all(|(a, b)| a.seed != b.seed));
    }

    #[test]
    fn a_selection_narrows_the_grid_and_names_what_is_wrong() {
        let g = Selection {
            runs: Some(2),
            lengths: list(&["8", "2"]),
            rates: list(&["30"]),
            gaits: list(&["flip"]),
            seed: None,
        }
        .apply(GridSpec::paper())
        .unwrap();
        let keys: Vec<String> = g.runs().iter().map(RunSpec::key).collect();
        assert_eq!(
            keys,
            [
                "2mm_30dps-run1",
                "2mm_30dps-run2",
                "8mm_30dps-run1",
                "8mm_30dps-run2",
                "flip-run1",
                "flip-run2"
            ]
        );
        let bad = |s: Selection| s.apply(GridSpec::paper()).unwrap_err().to_string();
        let e = bad(Selection {
            lengths: list(&["8", "x"]),
            ..Selection::default()
        });
        assert_eq!(e, "--lengths \"x\": not a number");
        let e = bad(Selection {
            rates: list(&["100"]),
            ..Selection::default()
        });
        assert_eq!(
            e,
            "--rates 100: must be within [1, 90] °/s (below 1 °/s a run takes over 6 minutes)"
        );
        let e = bad(Selection {
            rates: list(&["10", "0.001"]),
            ..Selection::default()
        });
        assert!(
            e.starts_with("--rates 0.001: must be within [1, 90] °/s"),
            "{e}"
        );
        let e = bad(Selection {
            rates: list(&["-5"]),
            ..Selection::default()
        });
        assert!(
            e.starts_with("--rates -5: must be within [1, 90] °/s"),
            "{e}"
        );
        let e = bad(Selection {
            lengths: list(&["4", "4"]),
            ..Selection::default()
        });
        assert_eq!(e, "--lengths 4: given twice");
        let e = bad(Selection {
            gaits: list(&["walk"]),
            ..Selection::default()
        });
        assert!(e.contains("\"walk\": not a gait"), "{e}");
        let e = bad(Selection {
            gaits: list(&["none", "flip"]),
            ..Selection::default()
        });
        assert!(e.contains("`none` cannot be combined"), "{e}");
        let e = bad(Selection {
            runs: Some(0),
            ..Selection::default()
        });
        assert!(e.starts_with("--runs 0"), "{e}");
        let e = bad(Selection {
            lengths: list(&["none"]),
            gaits: list(&["none"]),
            ..Selection::default()
        });
        assert!(e.starts_with("nothing to run"), "{e}");
    }
}
