//! The runs aggregated into the paper's Tables 2-5 (pure), and the tables as
//! markdown and CSV, each cell with the paper's value beside it.

use super::grid::{Cell, Gait, GridSpec};
use super::outcome::RunOutcome;
use super::paper::{self, ModeValues};
use daemon::report::COMPLETED;
pub use model::format::csv_text;
use std::fmt::Write as _;

/// A cell's runs, aggregated: means over the runs that have the quantity
/// (Table 2's still frames: the median).
#[derive(Debug, Clone, PartialEq)]
pub struct CellSummary {
    pub cell: Cell,
    /// Runs made.
    pub runs: u32,
    /// Runs whose success is known (a true or measured rolling angle), and
    /// how many of them succeeded.
    pub judged: u32,
    pub successes: u32,
    /// Table 2 as the paper measured it: the rolling angle error RMS at 12
    /// still frames per revolution, the median of the successful runs (the
    /// paper filmed one run of each five); of all runs that have still
    /// frames when none succeeded.
    pub still_frame_rms_deg: Option<f64>,
    /// rdbd's rolling angle error RMS over every cycle of playback, the
    /// mean of the runs: shown beside Table 2.
    pub cycle_rms_deg: Option<f64>,
    pub motor_j_per_m: Option<f64>,
    pub magnet_j_per_m: Option<f64>,
    pub total_j_per_m: Option<f64>,
    pub speed_m_s: Option<f64>,
    /// A gait's steps, and the mean of the steps completed.
    pub steps: Option<u32>,
    pub steps_completed: Option<f64>,
    pub distance_m: Option<f64>,
    pub distance_true_m: Option<f64>,
    /// The runs' keys, in run order.
    pub keys: Vec<String>,
    /// Runs left out of every value above because they did not complete
    /// (stopped by the operator, or a fault): (key, end).
    pub left_out: Vec<(String, String)>,
}

/// The median of the values that are there.
fn median(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let mut v: Vec<f64> = values.flatten().collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        n if n % 2 == 1 => Some(v[n / 2]),
        n => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

/// The mean of the values that are there.
fn mean(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let (sum, n) = values
        .flatten()
        .fold((0.0, 0u32), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / f64::from(n))
}

impl CellSummary {
    /// `runs`: the outcomes of `cell`'s runs. Only runs that completed
    /// count: a stopped or faulted run did not play the path the cell is.
    pub fn of(cell: Cell, all: &[&RunOutcome]) -> CellSummary {
        let (runs, left): (Vec<&RunOutcome>, Vec<&RunOutcome>) =
            all.iter().partition(|r| r.end == COMPLETED);
        let judged = runs.iter().filter(|r| r.success.is_some()).count() as u32;
        let successes = runs.iter().filter(|r| r.success == Some(true)).count() as u32;
        let m = |f: fn(&RunOutcome) -> Option<f64>| mean(runs.iter().map(|r| f(r)));
        CellSummary {
            cell,
            runs: runs.len() as u32,
            judged,
            successes,
            still_frame_rms_deg: {
                let frames = |ok: bool| {
                    median(
                        runs.iter()
                            .filter(|r| !ok || r.success == Some(true))
                            .map(|r| r.still_frame_error_rms_deg),
                    )
                };
                frames(true).or_else(|| frames(false))
            },
            cycle_rms_deg: m(|r| r.rolling_angle_error_rms_deg),
            motor_j_per_m: m(|r| r.motor_j_per_m),
            magnet_j_per_m: m(|r| r.magnet_j_per_m),
            total_j_per_m: m(|r| r.total_j_per_m),
            speed_m_s: m(|r| r.speed_m_s),
            steps: runs.iter().find_map(|r| r.steps),
            steps_completed: m(|r| r.steps_completed.map(f64::from)),
            distance_m: m(|r| Some(r.distance_m)),
            distance_true_m: m(|r| r.distance_true_m),
            keys: runs.iter().map(|r| r.key.clone()).collect(),
            left_out: left
                .iter()
                .map(|r| (r.key.clone(), r.end.clone()))
                .collect(),
        }
    }

    /// Succeeded in more than half of the judged runs (the paper's 3 of 5);
    /// `None` when no run was judged.
    pub fn majority_success(&self) -> Option<bool> {
        (self.judged > 0).then_some(2 * self.successes > self.judged)
    }

    /// The paper's Tables 2-4 for this cell, if it is a rolling cell the paper ran.
    pub fn paper(&self) -> Option<paper::RollingValues> {
        match self.cell {
            Cell::Rolling { l_max_mm, rate_dps } => paper::rolling_values(l_max_mm, rate_dps),
            Cell::Gait { .. } => None,
        }
    }
}

/// Which rolling cells Table 5's rolling columns were picked from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PickPool {
    /// The cells that rolled in a majority of their runs (the paper's picks
    /// all rolled 5 of 5).
    MajoritySuccess,
    /// No cell rolled in a majority of its runs: all cells.
    NoneSucceeded,
    /// No run's rolling angle is known (hardware without measurements): all cells.
    SuccessUnknown,
}

/// One column of Table 5: what this grid measured and the paper's value.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeColumn {
    /// The paper's heading: "Flipping", "Efficient Rolling", …
    pub title: &'static str,
    /// The CSV's name for it: `flipping`, `efficient_rolling`, …
    pub id: &'static str,
    pub measured: Option<CellSummary>,
    pub paper: ModeValues,
    /// The paper's cell for it: `flip`, `2mm_30dps`, …
    pub paper_cell: String,
}

/// Tables 2-5 of one grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Tables {
    pub grid: GridSpec,
    /// Columns of Tables 2-4, ascending.
    pub lengths_mm: Vec<f64>,
    /// Rows of Tables 2-4, descending (the paper's order).
    pub rates_dps: Vec<f64>,
    /// Every rolling cell with at least one run.
    pub rolling: Vec<CellSummary>,
    /// Every gait with at least one run.
    pub gaits: Vec<CellSummary>,
    /// Flipping, Inchworm, Efficient, Fast, Best Tracking.
    pub table5: Vec<ModeColumn>,
    pub pool: PickPool,
}

impl Tables {
    /// Aggregates `outcomes` (any order; runs of cells outside `grid` are
    /// left out) into the tables of `grid`.
    pub fn build(grid: &GridSpec, outcomes: &[RunOutcome]) -> Tables {
        let summaries: Vec<CellSummary> = grid
            .cells()
            .into_iter()
            .filter_map(|cell| {
                let mut runs: Vec<&RunOutcome> =
                    outcomes.iter().filter(|o| o.cell == cell).collect();
                runs.sort_by_key(|o| o.run);
                (!runs.is_empty()).then(|| CellSummary::of(cell, &runs))
            })
            .collect();
        let (rolling, gaits): (Vec<_>, Vec<_>) =
            summaries.into_iter().partition(|s| s.cell.is_rolling());
        let mut lengths_mm = grid.lengths_mm.clone();
        lengths_mm.sort_by(f64::total_cmp);
        let mut rates_dps = grid.rates_dps.clone();
        rates_dps.sort_by(|a, b| b.total_cmp(a));
        let (picks, pool) = pick_rolling(&rolling);
        let gait = |g: Gait| {
            gaits
                .iter()
                .find(|s| s.cell == Cell::Gait { gait: g })
                .cloned()
        };
        let pick = |i: Option<usize>| i.map(|i| rolling[i].clone());
        let name = |(l, r): (f64, f64)| {
            Cell::Rolling {
                l_max_mm: l,
                rate_dps: r,
            }
            .name()
        };
        let table5 = vec![
            ModeColumn {
                title: "Flipping",
                id: "flipping",
                measured: gait(Gait::Flip),
                paper: paper::TABLE5_FLIPPING,
                paper_cell: "flip".into(),
            },
            ModeColumn {
                title: "Inchworm",
                id: "inchworm",
                measured: gait(Gait::Inchworm),
                paper: paper::TABLE5_INCHWORM,
                paper_cell: "inchworm".into(),
            },
            ModeColumn {
                title: "Efficient Rolling",
                id: "efficient_rolling",
                measured: pick(picks[0]),
                paper: paper::TABLE5_EFFICIENT,
                paper_cell: name(paper::TABLE5_PICKS[0]),
            },
            ModeColumn {
                title: "Fast rolling",
                id: "fast_rolling",
                measured: pick(picks[1]),
                paper: paper::TABLE5_FAST,
                paper_cell: name(paper::TABLE5_PICKS[1]),
            },
            ModeColumn {
                title: "Best Tracking Rolling",
                id: "best_tracking_rolling",
                measured: pick(picks[2]),
                paper: paper::TABLE5_BEST_TRACKING,
                paper_cell: name(paper::TABLE5_PICKS[2]),
            },
        ];
        Tables {
            grid: grid.clone(),
            lengths_mm,
            rates_dps,
            rolling,
            gaits,
            table5,
            pool,
        }
    }

    /// The rolling cell at (L_max, rate), if it has runs.
    pub fn rolling_cell(&self, l_max_mm: f64, rate_dps: f64) -> Option<&CellSummary> {
        self.rolling
            .iter()
            .find(|s| s.cell == Cell::Rolling { l_max_mm, rate_dps })
    }

    /// Every run left out of the tables (not completed): (key, end).
    pub fn left_out(&self) -> Vec<(String, String)> {
        self.rolling
            .iter()
            .chain(&self.gaits)
            .flat_map(|s| s.left_out.iter().cloned())
            .collect()
    }

    /// Table 5's column `id`.
    pub fn mode(&self, id: &str) -> Option<&ModeColumn> {
        self.table5.iter().find(|c| c.id == id)
    }
}

/// Table 5's rolling picks as the paper made them (Section IV.D): the most
/// efficient (least total energy per metre), the fastest (highest speed;
/// the paper's rates tie across L_max, and the tie goes to less energy, as
/// the paper's 2 mm at 30 °/s), the best tracking (least Table 2 value). Picked among the cells that rolled in a majority of their
/// runs, as all of the paper's picks did; among all cells if none did or
/// success is unknown.
pub fn pick_rolling(cells: &[CellSummary]) -> ([Option<usize>; 3], PickPool) {
    let any_judged = cells.iter().any(|c| c.judged > 0);
    let majority: Vec<usize> = (0..cells.len())
        .filter(|&i| cells[i].majority_success() == Some(true))
        .collect();
    let (pool, kind) = if !any_judged {
        ((0..cells.len()).collect(), PickPool::SuccessUnknown)
    } else if majority.is_empty() {
        ((0..cells.len()).collect(), PickPool::NoneSucceeded)
    } else {
        (majority, PickPool::MajoritySuccess)
    };
    let best = |key: &dyn Fn(&CellSummary) -> Option<(f64, f64)>| {
        pool.iter()
            .copied()
            .filter_map(|i| key(&cells[i]).map(|k| (i, k)))
            .min_by(|a, b| a.1 .0.total_cmp(&b.1 .0).then(a.1 .1.total_cmp(&b.1 .1)))
            .map(|(i, _)| i)
    };
    let energy = |c: &CellSummary| c.total_j_per_m;
    let efficient = best(&|c| energy(c).map(|e| (e, 0.0)));
    // Speeds equal to the mm/s are a tie (the same rate over the same revolution).
    let fast = best(&|c| {
        c.speed_m_s
            .map(|s| (-(s * 1000.0).round(), energy(c).unwrap_or(f64::INFINITY)))
    });
    // Table 2's still frames; rdbd's per-cycle RMS where no cell has them
    // (hardware: no true rolling angle).
    let frames = pool.iter().any(|&i| cells[i].still_frame_rms_deg.is_some());
    let tracking = best(&|c| {
        if frames {
            c.still_frame_rms_deg
        } else {
            c.cycle_rms_deg
        }
        .map(|r| (r, 0.0))
    });
    ([efficient, fast, tracking], kind)
}

/// `v` with `digits` decimals, or `n/a`.
fn num(v: Option<f64>, digits: usize) -> String {
    v.map_or("n/a".into(), |x| format!("{x:.digits$}"))
}

/// `2`, `2.5`: a length or rate as the tables head it.
fn short(x: f64) -> String {
    format!("{x}")
}

/// A CSV number: shortest round-trip form, empty when missing.
fn csv_num(v: Option<f64>) -> String {
    v.map_or(String::new(), |x| format!("{x}"))
}

/// Which of Tables 2-4.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Grid {
    /// Table 2: rolling angle error RMS.
    Rms,
    /// Table 3: successes.
    Successes,
    /// Table 4: motor energy per metre.
    Energy,
}

impl Grid {
    pub const ALL: [Grid; 3] = [Grid::Rms, Grid::Successes, Grid::Energy];

    pub fn number(self) -> u32 {
        match self {
            Grid::Rms => 2,
            Grid::Successes => 3,
            Grid::Energy => 4,
        }
    }

    fn title(self) -> &'static str {
        match self {
            Grid::Rms => {
                "rolling angle error RMS (°) as the paper measured it, at 12 still frames per revolution \
                 (φ_ref = 30°, 60°, …, 360°), the median of the cell's successful runs (of all its runs when \
                 none succeeded); after the slash, rdbd's RMS over every cycle of playback, the mean over the \
                 runs (not compared with the paper)"
            }
            Grid::Successes => {
                "successes (maximum rolling angle > 330°) out of the runs made; the paper ran 5"
            }
            Grid::Energy => {
                "motor energy per metre travelled (J/m, one revolution = 2πR), the mean over the runs"
            }
        }
    }

    /// One cell as markdown: measured (paper).
    fn cell(self, s: Option<&CellSummary>, l: f64, r: f64) -> String {
        let p = paper::rolling_values(l, r);
        match self {
            Grid::Rms => format!(
                "{} ({}) / {}",
                s.map_or("—".into(), |s| num(s.still_frame_rms_deg, 0)),
                p.map_or("—".into(), |p| format!("{:.0}", p.rms_deg)),
                s.map_or("—".into(), |s| num(s.cycle_rms_deg, 0)),
            ),
            Grid::Successes => format!(
                "{} ({})",
                s.map_or("—".into(), |s| if s.judged == 0 {
                    format!("n/a of {}", s.runs)
                } else {
                    format!("{}/{}", s.successes, s.judged)
                }),
                p.map_or("—".into(), |p| format!(
                    "{}/{}",
                    p.successes,
                    paper::TABLE3_RUNS
                ))
            ),
            Grid::Energy => format!(
                "{} ({})",
                s.map_or("—".into(), |s| num(s.motor_j_per_m, 0)),
                p.map_or("—".into(), |p| format!("{:.0}", p.motor_j_per_m))
            ),
        }
    }
}

impl Tables {
    /// Table 2, 3 or 4 as markdown.
    pub fn grid_markdown(&self, which: Grid) -> String {
        let mut out = format!("## Table {}: {}\n\n", which.number(), which.title());
        out.push_str("| CG Offset Angle rate (°/s) |");
        for l in &self.lengths_mm {
            let _ = write!(out, " {} mm |", short(*l));
        }
        out.push_str("\n| ---: |");
        out.push_str(&" ---: |".repeat(self.lengths_mm.len()));
        out.push('\n');
        for &r in &self.rates_dps {
            let _ = write!(out, "| {} |", short(r));
            for &l in &self.lengths_mm {
                let _ = write!(out, " {} |", which.cell(self.rolling_cell(l, r), l, r));
            }
            out.push('\n');
        }
        out
    }

    /// Table 2, 3 or 4 as CSV: one row per rate, per L_max the measured
    /// value and the paper's (`2mm`, `2mm_paper`; Table 3 also `2mm_runs`,
    /// Table 2 also rdbd's per-cycle RMS, `2mm_per_cycle`).
    pub fn grid_csv(&self, which: Grid) -> String {
        let mut header = vec!["rate_dps".to_string()];
        for l in &self.lengths_mm {
            let l = short(*l);
            let suffixes: &[&str] = match which {
                Grid::Successes => &["", "_runs", "_paper"],
                Grid::Rms => &["", "_paper", "_per_cycle"],
                _ => &["", "_paper"],
            };
            header.extend(suffixes.iter().map(|x| format!("{l}mm{x}")));
        }
        let mut records = vec![header];
        for &r in &self.rates_dps {
            let mut record = vec![short(r)];
            for &l in &self.lengths_mm {
                let s = self.rolling_cell(l, r);
                let p = paper::rolling_values(l, r);
                record.extend(match which {
                    Grid::Rms => vec![
                        csv_num(s.and_then(|s| s.still_frame_rms_deg)),
                        csv_num(p.map(|p| p.rms_deg)),
                        csv_num(s.and_then(|s| s.cycle_rms_deg)),
                    ],
                    Grid::Successes => vec![
                        s.filter(|s| s.judged > 0)
                            .map_or(String::new(), |s| s.successes.to_string()),
                        s.map_or(String::new(), |s| s.judged.to_string()),
                        p.map_or(String::new(), |p| p.successes.to_string()),
                    ],
                    Grid::Energy => vec![
                        csv_num(s.and_then(|s| s.motor_j_per_m)),
                        csv_num(p.map(|p| p.motor_j_per_m)),
                    ],
                });
            }
            records.push(record);
        }
        csv_text(records)
    }

    /// Table 5 as markdown, with the walking runs' steps and distance.
    pub fn table5_markdown(&self) -> String {
        let mut out =
            String::from("## Table 5: comparison of locomotion modes, measured (paper)\n\n| |");
        for c in &self.table5 {
            let _ = write!(out, " {} |", c.title);
        }
        out.push_str("\n| --- |");
        out.push_str(&" ---: |".repeat(self.table5.len()));
        out.push_str("\n| cell |");
        for c in &self.table5 {
            let _ = write!(
                out,
                " {} ({}) |",
                c.measured.as_ref().map_or("—".into(), |m| m.cell.name()),
                c.paper_cell
            );
        }
        out.push('\n');
        type Row = (
            &'static str,
            fn(&CellSummary) -> Option<f64>,
            fn(&ModeValues) -> Option<f64>,
            usize,
        );
        let rows: [Row; 4] = [
            (
                "Energy, motors (J/m)",
                |m| m.motor_j_per_m,
                |p| Some(p.motors_j_per_m),
                0,
            ),
            (
                "Energy, magnets (J/m)",
                |m| m.magnet_j_per_m,
                |p| p.magnets_j_per_m,
                0,
            ),
            (
                "Energy, TOTAL (J/m)",
                |m| m.total_j_per_m,
                |p| Some(p.total_j_per_m),
                0,
            ),
            (
                "Average translational speed (m/s)",
                |m| m.speed_m_s,
                |p| Some(p.speed_m_s),
                3,
            ),
        ];
        for (name, measured, paper, digits) in rows {
            let _ = write!(out, "| {name} |");
            for c in &self.table5 {
                let _ = write!(
                    out,
                    " {} ({}) |",
                    c.measured
                        .as_ref()
                        .map_or("—".into(), |m| num(measured(m), digits)),
                    paper(&c.paper).map_or("NA".into(), |v| format!("{v:.digits$}"))
                );
            }
            out.push('\n');
        }
        out.push('\n');
        out.push_str(match self.pool {
            PickPool::MajoritySuccess => {
                "Rolling columns picked as the paper did, among the cells that rolled in a majority of their runs"
            }
            PickPool::NoneSucceeded => {
                "No rolling cell rolled in a majority of its runs: rolling columns picked among all cells"
            }
            PickPool::SuccessUnknown => {
                "No run's rolling angle is known: rolling columns picked among all cells"
            }
        });
        out.push_str(
            ": efficient = least total energy per metre, fast = highest speed (a tie goes to less energy), \
             best tracking = least rolling angle error RMS at the still frames (Table 2).\n",
        );
        if !self.gaits.is_empty() {
            out.push_str("\n| walking | runs | steps completed (mean) | distance by the steps (m) | simulated robot travelled (m) |\n| --- | ---: | ---: | ---: | ---: |\n");
            for g in &self.gaits {
                let _ = writeln!(
                    out,
                    "| {} | {} | {} of {} | {} | {} |",
                    g.cell.name(),
                    g.runs,
                    num(g.steps_completed, 1),
                    g.steps.map_or("?".into(), |s| s.to_string()),
                    num(g.distance_m, 3),
                    num(g.distance_true_m, 3)
                );
            }
        }
        out
    }

    /// Table 5 as CSV: one row per quantity, per mode the measured value and
    /// the paper's (`flipping`, `flipping_paper`, …); the first row names
    /// the cells.
    pub fn table5_csv(&self) -> String {
        let mut header = vec!["quantity".to_string()];
        let mut cells = vec!["cell".to_string()];
        for c in &self.table5 {
            header.extend([c.id.to_string(), format!("{}_paper", c.id)]);
            cells.extend([
                c.measured.as_ref().map_or(String::new(), |m| m.cell.name()),
                c.paper_cell.to_string(),
            ]);
        }
        let mut records = vec![header, cells];
        type Row = (
            &'static str,
            fn(&CellSummary) -> Option<f64>,
            fn(&ModeValues) -> Option<f64>,
        );
        let rows: [Row; 4] = [
            (
                "motors_j_per_m",
                |m| m.motor_j_per_m,
                |p| Some(p.motors_j_per_m),
            ),
            (
                "magnets_j_per_m",
                |m| m.magnet_j_per_m,
                |p| p.magnets_j_per_m,
            ),
            (
                "total_j_per_m",
                |m| m.total_j_per_m,
                |p| Some(p.total_j_per_m),
            ),
            ("speed_m_s", |m| m.speed_m_s, |p| Some(p.speed_m_s)),
        ];
        for (name, measured, paper) in rows {
            let mut record = vec![name.to_string()];
            for c in &self.table5 {
                record.extend([
                    csv_num(c.measured.as_ref().and_then(measured)),
                    csv_num(paper(&c.paper)),
                ]);
            }
            records.push(record);
        }
        csv_text(records)
    }
}

/// The index: one row per run, saying which cell it made and where its
/// report is.
pub fn index_csv(outcomes: &[RunOutcome]) -> String {
    let header = "key,cell,kind,l_max_mm,rate_dps,gait,run,seed,report,end,success,max_rolling_angle_deg,angle_source,\
         rolling_angle_error_rms_deg,still_frame_error_rms_deg,energy_window,motor_j_per_m,magnet_j_per_m,total_j_per_m,speed_m_s,steps,steps_completed,\
         distance_m,distance_true_m";
    let mut records: Vec<Vec<String>> = vec![header.split(',').map(str::to_string).collect()];
    for o in outcomes {
        let (kind, l, r, g) = match o.cell {
            Cell::Rolling { l_max_mm, rate_dps } => {
                ("rolling", short(l_max_mm), short(rate_dps), String::new())
            }
            Cell::Gait { gait } => ("gait", String::new(), String::new(), gait.name().into()),
        };
        let opt = |v: Option<String>| v.unwrap_or_default();
        let fields = [
            o.key.clone(),
            o.cell.name(),
            kind.into(),
            l,
            r,
            g,
            o.run.to_string(),
            opt(o.seed.map(|s| s.to_string())),
            o.report.clone(),
            o.end.clone(),
            opt(o.success.map(|s| s.to_string())),
            csv_num(o.max_rolling_angle_deg),
            opt(o.angle_source.map(|s| s.name().to_string())),
            csv_num(o.rolling_angle_error_rms_deg),
            csv_num(o.still_frame_error_rms_deg),
            o.energy_window.name().into(),
            csv_num(o.motor_j_per_m),
            csv_num(o.magnet_j_per_m),
            csv_num(o.total_j_per_m),
            csv_num(o.speed_m_s),
            opt(o.steps.map(|s| s.to_string())),
            opt(o.steps_completed.map(|s| s.to_string())),
            csv_num(Some(o.distance_m)),
            csv_num(o.distance_true_m),
        ];
        records.push(fields.into());
    }
    csv_text(records)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::grid::Selection;

    /// A rolling outcome of `cell` with max angle `max`, RMS `rms`, motor `j`.
    pub(crate) fn rolling(l: f64, r: f64, run: u32, max: f64, rms: f64, j: f64) -> RunOutcome {
        let cell = Cell::Rolling {
            l_max_mm: l,
            rate_dps: r,
        };
        RunOutcome {
            key: crate::grid::run_key(&cell, run),
            cell,
            run,
            seed: Some(u64::from(run)),
            report: format!("runs/{}.json", crate::grid::run_key(&cell, run)),
            end: "Completed".into(),
            rolling_angle_error_rms_deg: Some(rms + 1.0),
            still_frame_error_rms_deg: Some(rms),
            max_rolling_angle_deg: Some(max),
            angle_source: Some(super::super::outcome::AngleSource::Simulator),
            success: Some(max > 330.0),
            energy_window: super::super::outcome::EnergyWindow::Playback,
            motor_j_per_m: Some(j),
            magnet_j_per_m: Some(0.0),
            total_j_per_m: Some(j),
            speed_m_s: Some(0.0505 * r / 30.0),
            steps: None,
            steps_completed: None,
            distance_m: 0.606,
            distance_true_m: Some(0.6),
        }
    }

    pub(crate) fn gait(g: Gait, run: u32, motor: f64, magnet: f64, speed: f64) -> RunOutcome {
        let cell = Cell::Gait { gait: g };
        RunOutcome {
            key: crate::grid::run_key(&cell, run),
            cell,
            run,
            seed: Some(u64::from(run)),
            report: String::new(),
            end: COMPLETED.into(),
            rolling_angle_error_rms_deg: None,
            still_frame_error_rms_deg: None,
            max_rolling_angle_deg: None,
            angle_source: None,
            success: None,
            energy_window: super::super::outcome::EnergyWindow::Playback,
            motor_j_per_m: Some(motor),
            magnet_j_per_m: Some(magnet),
            total_j_per_m: Some(motor + magnet),
            speed_m_s: Some(speed),
            steps: Some(6),
            steps_completed: Some(6 - run % 2),
            distance_m: 1.0,
            distance_true_m: None,
        }
    }

    fn two_by_two() -> GridSpec {
        Selection {
            lengths: Some(vec!["2".into(), "8".into()]),
            rates: Some(vec!["10".into(), "30".into()]),
            gaits: Some(vec!["flip".into()]),
            runs: Some(2),
            seed: None,
        }
        .apply(GridSpec::paper())
        .unwrap()
    }

    #[test]
    fn cells_average_their_runs_and_count_successes() {
        let outcomes = [
            rolling(8.0, 30.0, 1, 400.0, 10.0, 50.0),
            rolling(8.0, 30.0, 2, 100.0, 30.0, 60.0),
            rolling(2.0, 10.0, 1, 50.0, 150.0, 80.0),
            gait(Gait::Flip, 1, 40.0, 100.0, 0.1),
            gait(Gait::Flip, 2, 60.0, 110.0, 0.2),
        ];
        let t = Tables::build(&two_by_two(), &outcomes);
        assert_eq!(t.rates_dps, [30.0, 10.0]);
        let c = t.rolling_cell(8.0, 30.0).unwrap();
        assert_eq!((c.runs, c.judged, c.successes), (2, 2, 1));
        // Table 2: the median of the successful runs (the one of two);
        // beside it the mean over every run of the per-cycle RMS.
        assert_eq!(c.still_frame_rms_deg, Some(10.0));
        assert_eq!(c.cycle_rms_deg, Some(21.0));
        let none = t.rolling_cell(2.0, 10.0).unwrap();
        assert_eq!(
            none.still_frame_rms_deg,
            Some(150.0),
            "no success: all runs"
        );
        assert_eq!(c.motor_j_per_m, Some(55.0));
        assert_eq!(c.majority_success(), Some(false), "1 of 2 is no majority");
        assert_eq!(c.keys, ["8mm_30dps-run1", "8mm_30dps-run2"]);
        assert!(t.rolling_cell(2.0, 30.0).is_none(), "no runs, no cell");
        let flip = t.mode("flipping").unwrap().measured.as_ref().unwrap();
        assert_eq!(flip.total_j_per_m, Some(155.0));
        assert_eq!(flip.steps_completed, Some(5.5));

        let md = t.grid_markdown(Grid::Successes);
        assert!(md.contains("| 30 | — (5/5) | 1/2 (5/5) |"), "{md}");
        assert!(md.contains("| 10 | 0/1 (0/5) | — (5/5) |"), "{md}");
        let md = t.grid_markdown(Grid::Rms);
        assert!(md.contains("| 30 | — (65) / — | 10 (36) / 21 |"), "{md}");
        assert!(md.contains("12 still frames per revolution"), "{md}");
        let csv = t.grid_csv(Grid::Rms);
        assert_eq!(
            csv,
            "rate_dps,2mm,2mm_paper,2mm_per_cycle,8mm,8mm_paper,8mm_per_cycle\n30,,65,,10,36,21\n10,150,152,151,,26,\n"
        );
        let csv = t.grid_csv(Grid::Energy);
        assert_eq!(
            csv,
            "rate_dps,2mm,2mm_paper,8mm,8mm_paper\n30,,38,55,63\n10,80,67,,111\n"
        );
        let csv = t.grid_csv(Grid::Successes);
        assert!(
            csv.starts_with(
                "rate_dps,2mm,2mm_runs,2mm_paper,8mm,8mm_runs,8mm_paper\n30,,,5,1,2,5\n"
            ),
            "{csv}"
        );
        let csv = t.table5_csv();
        assert!(csv.contains("\nmotors_j_per_m,50,44,,82,"), "{csv}");
        assert!(csv.contains("\ncell,flip,flip,,inchworm,"), "{csv}");
    }

    #[test]
    fn runs_that_did_not_complete_are_left_out_and_named() {
        let mut stopped = rolling(2.0, 30.0, 2, 400.0, 1.0, 5.0);
        stopped.end = "Stopped".into();
        let mut faulted = gait(Gait::Flip, 2, 1.0, 1.0, 9.0);
        faulted.end = "Fault: joint limit".into();
        let outcomes = [
            rolling(2.0, 30.0, 1, 400.0, 10.0, 50.0),
            stopped,
            rolling(8.0, 30.0, 1, 400.0, 12.0, 40.0),
            gait(Gait::Flip, 1, 40.0, 100.0, 0.1),
            faulted,
        ];
        let t = Tables::build(&two_by_two(), &outcomes);
        let c = t.rolling_cell(2.0, 30.0).unwrap();
        assert_eq!((c.runs, c.judged, c.successes), (1, 1, 1));
        assert_eq!(c.motor_j_per_m, Some(50.0));
        assert_eq!(c.keys, ["2mm_30dps-run1"]);
        // The stopped run's low energy would have made 2 mm Table 5's
        // efficient rolling (27.5 J/m); without it, 8 mm is (40 < 50).
        let efficient = t.mode("efficient_rolling").unwrap();
        assert_eq!(
            efficient.measured.as_ref().unwrap().cell.name(),
            "8mm_30dps"
        );
        let flip = t.mode("flipping").unwrap().measured.as_ref().unwrap();
        assert_eq!((flip.runs, flip.speed_m_s), (1, Some(0.1)));
        assert_eq!(
            t.left_out(),
            [
                ("2mm_30dps-run2".to_string(), "Stopped".to_string()),
                ("flip-run2".to_string(), "Fault: joint limit".to_string())
            ]
        );
        let md = crate::files::tables_markdown(
            &t,
            &crate::Scorecard::of(&t),
            &crate::Provenance {
                board: "test".into(),
                config: "test".into(),
                objective: "test".into(),
                energy_window: crate::EnergyWindow::WholeRun,
            },
        );
        assert!(
            md.contains("Left out of every table below, as they did not complete: 2mm_30dps-run2 (Stopped), flip-run2 (Fault: joint limit)."),
            "{md}"
        );
    }

    #[test]
    fn table5_picks_among_the_cells_that_mostly_rolled() {
        // 2 mm at 30 °/s is cheapest but never rolls; 8 mm at 30 °/s rolls.
        let outcomes = [
            rolling(2.0, 30.0, 1, 100.0, 200.0, 30.0),
            rolling(2.0, 30.0, 2, 100.0, 200.0, 30.0),
            rolling(8.0, 30.0, 1, 400.0, 40.0, 55.0),
            rolling(8.0, 30.0, 2, 400.0, 40.0, 55.0),
            rolling(8.0, 10.0, 1, 400.0, 12.0, 110.0),
            rolling(8.0, 10.0, 2, 400.0, 12.0, 110.0),
            rolling(2.0, 10.0, 1, 400.0, 12.0, 90.0),
            rolling(2.0, 10.0, 2, 100.0, 12.0, 90.0),
        ];
        let t = Tables::build(&two_by_two(), &outcomes);
        assert_eq!(t.pool, PickPool::MajoritySuccess);
        let name = |id| t.mode(id).unwrap().measured.as_ref().map(|m| m.cell.name());
        assert_eq!(name("efficient_rolling").as_deref(), Some("8mm_30dps"));
        assert_eq!(name("fast_rolling").as_deref(), Some("8mm_30dps"));
        assert_eq!(name("best_tracking_rolling").as_deref(), Some("8mm_10dps"));
        assert_eq!(name("flipping"), None);
        let md = t.table5_markdown();
        assert!(
            md.contains("| cell | — (flip) | — (inchworm) | 8mm_30dps (2mm_30dps) |"),
            "{md}"
        );
        assert!(
            md.contains("| Energy, magnets (J/m) | — (105) | — (253) | 0 (NA) |"),
            "{md}"
        );

        // Nothing rolls: all cells; the tie in speed goes to less energy.
        let none: Vec<RunOutcome> = outcomes
            .iter()
            .cloned()
            .map(|mut o| {
                o.success = Some(false);
                o
            })
            .collect();
        let t = Tables::build(&two_by_two(), &none);
        assert_eq!(t.pool, PickPool::NoneSucceeded);
        let name = |id| t.mode(id).unwrap().measured.as_ref().map(|m| m.cell.name());
        assert_eq!(name("efficient_rolling").as_deref(), Some("2mm_30dps"));
        assert_eq!(name("fast_rolling").as_deref(), Some("2mm_30dps"));
    }

    #[test]
    fn the_index_names_every_run_and_quotes_what_needs_it() {
        let mut faulted = gait(Gait::Flip, 1, 40.0, 100.0, 0.1);
        faulted.end = "Fault: link lost, after a board reset".into();
        let outcomes = [rolling(8.0, 30.0, 1, 400.0, 10.0, 50.0), faulted];
        let csv = index_csv(&outcomes);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 3);
        let header: Vec<&str> = lines[0].split(',').collect();
        let row: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(header.len(), row.len());
        let at = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
        assert_eq!(at("cell"), "8mm_30dps");
        assert_eq!(at("report"), "runs/8mm_30dps-run1.json");
        assert_eq!(at("success"), "true");
        assert_eq!(at("motor_j_per_m"), "50");
        assert!(
            lines[2].contains(",\"Fault: link lost, after a board reset\","),
            "{}",
            lines[2]
        );
    }
}
