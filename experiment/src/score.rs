//! The scorecard (pure): how close a grid comes to the paper, target by
//! target, met or not and by how much.
//!
//! The targets (issue 10):
//! - Table 3: majority success (≥ 3 of 5) agrees with the paper's in at
//!   least 10 of 12 cells (for a smaller grid, the same share);
//! - Table 4: Spearman rank correlation with the paper ≥ 0.9 over the cells,
//!   and every cell within 1.5× of the paper's;
//! - Table 2 (at the paper's 12 still frames per revolution, the median of
//!   the successful runs): within 2× of the paper's where both the paper's
//!   and the grid's runs succeed in a majority;
//! - Table 5: efficient rolling's total energy per metre at most a third of
//!   flipping's; flipping's and inchworm's energy (motors, magnets, total)
//!   and speed each within 1.5× of the paper's.

use super::paper;
use super::tables::{CellSummary, Tables};
use std::fmt;

/// One target and how the grid fared.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// "Table 3 majority success".
    pub name: String,
    /// What it asks, in words.
    pub goal: String,
    /// What the grid got, and by how much it met or missed.
    pub result: String,
    /// `None`: the grid has nothing to judge it by.
    pub met: Option<bool>,
}

/// Every target.
#[derive(Debug, Clone, PartialEq)]
pub struct Scorecard {
    pub targets: Vec<Target>,
}

impl Scorecard {
    pub fn of(t: &Tables) -> Scorecard {
        Scorecard {
            targets: vec![
                table3(t),
                table4_rank(t),
                table4_within(t),
                table2(t),
                table5_rolling(t),
                table5_gaits(t),
            ],
        }
    }

    /// (met, judged).
    pub fn count(&self) -> (usize, usize) {
        let judged = self.targets.iter().filter(|t| t.met.is_some()).count();
        let met = self.targets.iter().filter(|t| t.met == Some(true)).count();
        (met, judged)
    }
}

impl fmt::Display for Scorecard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for t in &self.targets {
            let mark = match t.met {
                Some(true) => "met    ",
                Some(false) => "NOT MET",
                None => "n/a    ",
            };
            writeln!(f, "  {mark}  {} (target: {})", t.name, t.goal)?;
            writeln!(f, "           {}", t.result)?;
        }
        let (met, judged) = self.count();
        write!(
            f,
            "  {met} of {} targets met{}",
            self.targets.len(),
            match self.targets.len() - judged {
                0 => String::new(),
                n => format!(", {n} not judged (nothing in the grid to judge by)"),
            }
        )
    }
}

/// The scorecard in one line, for calibration sweeps (`rdbd experiment
/// sim-sweep --summary`, scripts/sim-sweep.sh) and the end of `rdbd experiment`'s
/// output: `T3 agree/compared | T4 rho ρ worst F× | T2 worst F× | T5 …`,
/// then Table 3's successes per rate (`30:5555` at 2, 4, 6, 8 mm; `-` for a
/// cell not run). "Worst" is the largest factor either way off the paper.
pub fn line(t: &Tables) -> String {
    let worst = |r: f64| r.max(1.0 / r);
    let mut compared = 0;
    let mut agree = 0;
    let (mut t2, mut t4) = (None::<f64>, None::<f64>);
    for (s, p) in paper_cells(t) {
        let theirs = 2 * p.successes > paper::TABLE3_RUNS;
        if let Some(ours) = s.majority_success() {
            compared += 1;
            agree += usize::from(ours == theirs);
            if let (true, true, Some(rms)) = (ours, theirs, s.still_frame_rms_deg) {
                t2 = Some(t2.unwrap_or(0.0).max(worst(ratio(rms, p.rms_deg))));
            }
        }
        if let Some(m) = s.motor_j_per_m {
            t4 = Some(t4.unwrap_or(0.0).max(worst(ratio(m, p.motor_j_per_m))));
        }
    }
    let factor = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{v:.2}x"));
    let pairs = table4_pairs(t);
    let a: Vec<f64> = pairs.iter().map(|p| p.1).collect();
    let b: Vec<f64> = pairs.iter().map(|p| p.2).collect();
    let rho = spearman(&a, &b).map_or("n/a".into(), |r| format!("{r:.2}"));
    let mut parts = vec![
        format!("T3 {agree}/{compared}"),
        format!("T4 rho {rho} worst {}", factor(t4)),
        format!("T2 worst {}", factor(t2)),
    ];
    let total = |id| {
        t.mode(id)
            .and_then(|c| c.measured.as_ref())
            .and_then(|m| m.total_j_per_m)
    };
    if !t.gaits.is_empty() {
        let mut t5 = match (total("efficient_rolling"), total("flipping")) {
            (Some(r), Some(f)) => format!("T5 roll/flip {:.2}", r / f),
            _ => "T5 roll/flip n/a".to_string(),
        };
        let n = |v: Option<f64>, d: usize| v.map_or("n/a".into(), |v| format!("{v:.d$}"));
        for g in &t.gaits {
            let short = if g.cell.name() == "flip" {
                "flip"
            } else {
                "inch"
            };
            t5.push_str(&format!(
                " {short} {}/{}/{} J/m {} m/s",
                n(g.motor_j_per_m, 0),
                n(g.magnet_j_per_m, 0),
                n(g.total_j_per_m, 0),
                n(g.speed_m_s, 3)
            ));
        }
        parts.push(t5);
    }
    if !t.rolling.is_empty() {
        let rows: Vec<String> = t
            .rates_dps
            .iter()
            .map(|&r| {
                let counts: Vec<String> = t
                    .lengths_mm
                    .iter()
                    .map(|&l| {
                        t.rolling_cell(l, r)
                            .filter(|c| c.judged > 0)
                            .map_or("-".into(), |c| c.successes.to_string())
                    })
                    .collect();
                let sep = if counts.iter().all(|c| c.len() == 1) {
                    ""
                } else {
                    ","
                };
                format!("{r}:{}", counts.join(sep))
            })
            .collect();
        parts.push(rows.join(" "));
    }
    parts.join(" | ")
}

/// Measured over the paper's value.
fn ratio(measured: f64, paper: f64) -> f64 {
    measured / paper
}

fn within(r: f64, factor: f64) -> bool {
    r.is_finite() && r >= 1.0 / factor && r <= factor
}

/// Ranks from 1, ties sharing their mean rank.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            r[k] = mean;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation (Pearson's over the ranks); `None` for fewer
/// than three pairs or a constant side.
pub fn spearman(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() != b.len() || a.len() < 3 {
        return None;
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    (va > 0.0 && vb > 0.0).then(|| cov / (va * vb).sqrt())
}

/// The rolling cells the paper ran, with their paper values.
fn paper_cells(t: &Tables) -> impl Iterator<Item = (&CellSummary, paper::RollingValues)> {
    t.rolling.iter().filter_map(|s| s.paper().map(|p| (s, p)))
}

fn table3(t: &Tables) -> Target {
    let mut compared = 0;
    let mut disagree = Vec::new();
    for (s, p) in paper_cells(t) {
        let Some(ours) = s.majority_success() else {
            continue;
        };
        compared += 1;
        let theirs = 2 * p.successes > paper::TABLE3_RUNS;
        if ours != theirs {
            disagree.push(format!(
                "{} {}/{} vs paper {}/{}",
                s.cell.name(),
                s.successes,
                s.judged,
                p.successes,
                paper::TABLE3_RUNS
            ));
        }
    }
    let agree = compared - disagree.len();
    // 10 of 12, or the same share of a smaller grid (rounded up).
    let need = (10 * compared).div_ceil(12);
    let goal =
        "majority success (≥ 3 of 5) agrees with the paper in at least 10 of 12 cells".into();
    if compared == 0 {
        return Target {
            name: "Table 3 majority success".into(),
            goal,
            result: "no cell of the paper's grid has a known rolling angle".into(),
            met: None,
        };
    }
    let margin = if agree >= need {
        format!("{} to spare", agree - need)
    } else {
        format!("{} short", need - agree)
    };
    Target {
        name: "Table 3 majority success".into(),
        goal,
        result: format!(
            "agrees in {agree} of {compared} cells (needs {need}: {margin}){}",
            if disagree.is_empty() {
                String::new()
            } else {
                format!("; differs in {}", disagree.join(", "))
            }
        ),
        met: Some(agree >= need),
    }
}

/// (cell, measured, paper) of Table 4's cells.
fn table4_pairs(t: &Tables) -> Vec<(String, f64, f64)> {
    paper_cells(t)
        .filter_map(|(s, p)| s.motor_j_per_m.map(|m| (s.cell.name(), m, p.motor_j_per_m)))
        .collect()
}

fn table4_rank(t: &Tables) -> Target {
    let pairs = table4_pairs(t);
    let a: Vec<f64> = pairs.iter().map(|p| p.1).collect();
    let b: Vec<f64> = pairs.iter().map(|p| p.2).collect();
    let rho = spearman(&a, &b);
    Target {
        name: "Table 4 rank correlation".into(),
        goal: "Spearman's ρ of the motor energy per metre against the paper's ≥ 0.90".into(),
        result: match rho {
            Some(r) => format!(
                "ρ = {r:.3} over {} cells ({:.3} {} 0.90)",
                pairs.len(),
                (r - 0.9).abs(),
                if r >= 0.9 { "above" } else { "below" }
            ),
            None => format!(
                "cannot rank {} cell(s): at least 3 cells of the paper's grid needed",
                pairs.len()
            ),
        },
        met: rho.map(|r| r >= 0.9),
    }
}

fn table4_within(t: &Tables) -> Target {
    let pairs = table4_pairs(t);
    let ratios: Vec<(String, f64)> = pairs
        .iter()
        .map(|(n, m, p)| (n.clone(), ratio(*m, *p)))
        .collect();
    let outside: Vec<String> = ratios
        .iter()
        .filter(|(_, r)| !within(*r, 1.5))
        .map(|(n, r)| format!("{n} {r:.2}×"))
        .collect();
    let (lo, hi) = ratios
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (_, r)| {
            (a.min(*r), b.max(*r))
        });
    Target {
        name: "Table 4 cells within 1.5×".into(),
        goal: "every cell's motor energy per metre within 1.5× of the paper's".into(),
        result: if ratios.is_empty() {
            "no cell of the paper's grid was run".into()
        } else {
            format!(
                "{} of {} cells within (measured/paper {lo:.2}×-{hi:.2}×){}",
                ratios.len() - outside.len(),
                ratios.len(),
                if outside.is_empty() {
                    String::new()
                } else {
                    format!("; outside: {}", outside.join(", "))
                }
            )
        },
        met: (!ratios.is_empty()).then_some(outside.is_empty()),
    }
}

fn table2(t: &Tables) -> Target {
    let mut compared = Vec::new();
    for (s, p) in paper_cells(t) {
        let both = s.majority_success() == Some(true) && 2 * p.successes > paper::TABLE3_RUNS;
        if let (true, Some(rms)) = (both, s.still_frame_rms_deg) {
            compared.push((s.cell.name(), ratio(rms, p.rms_deg)));
        }
    }
    let outside: Vec<String> = compared
        .iter()
        .filter(|(_, r)| !within(*r, 2.0))
        .map(|(n, r)| format!("{n} {r:.2}×"))
        .collect();
    let all: Vec<String> = compared
        .iter()
        .map(|(n, r)| format!("{n} {r:.2}×"))
        .collect();
    Target {
        name: "Table 2 rolling angle error".into(),
        goal: "RMS at the paper's still frames within 2× of the paper's in every cell where both roll in a majority of runs"
            .into(),
        result: if compared.is_empty() {
            "no cell where both the paper's and this grid's runs roll in a majority and still frames were measured".into()
        } else {
            format!(
                "{} of {} cells within (measured/paper: {}){}",
                compared.len() - outside.len(),
                compared.len(),
                all.join(", "),
                if outside.is_empty() {
                    String::new()
                } else {
                    format!("; outside: {}", outside.join(", "))
                }
            )
        },
        met: (!compared.is_empty()).then_some(outside.is_empty()),
    }
}

fn table5_rolling(t: &Tables) -> Target {
    let measured = |id| {
        t.mode(id)
            .and_then(|c| c.measured.as_ref())
            .and_then(|m| m.total_j_per_m.map(|e| (m.cell.name(), e)))
    };
    let paper_share = paper::TABLE5_EFFICIENT.total_j_per_m / paper::TABLE5_FLIPPING.total_j_per_m;
    let goal = "efficient rolling's total energy per metre ≤ 1/3 of flipping's".into();
    match (measured("efficient_rolling"), measured("flipping")) {
        (Some((cell, roll)), Some((_, flip))) => {
            let share = roll / flip;
            Target {
                name: "Table 5 rolling against flipping".into(),
                goal,
                result: format!(
                    "efficient rolling ({cell}) {roll:.0} J/m is {share:.2} of flipping's {flip:.0} J/m \
                     ({} 1/3 by {:.2}; paper {paper_share:.2})",
                    if share <= 1.0 / 3.0 { "below" } else { "above" },
                    (share - 1.0 / 3.0).abs()
                ),
                met: Some(share <= 1.0 / 3.0),
            }
        }
        _ => Target {
            name: "Table 5 rolling against flipping".into(),
            goal,
            result: "needs a rolling cell and the flipping gait in the grid".into(),
            met: None,
        },
    }
}

fn table5_gaits(t: &Tables) -> Target {
    let mut parts = Vec::new();
    let (mut checked, mut inside) = (0, 0);
    for id in ["flipping", "inchworm"] {
        let Some(c) = t.mode(id) else { continue };
        let Some(m) = &c.measured else { continue };
        let quantities = [
            ("motors", m.motor_j_per_m, Some(c.paper.motors_j_per_m)),
            ("magnets", m.magnet_j_per_m, c.paper.magnets_j_per_m),
            ("total", m.total_j_per_m, Some(c.paper.total_j_per_m)),
            ("speed", m.speed_m_s, Some(c.paper.speed_m_s)),
        ];
        let mut words = Vec::new();
        for (name, measured, paper) in quantities {
            let (Some(v), Some(p)) = (measured, paper) else {
                continue;
            };
            let r = ratio(v, p);
            checked += 1;
            if within(r, 1.5) {
                inside += 1;
            }
            words.push(format!("{name} {r:.2}×"));
        }
        parts.push(format!("{}: {}", m.cell.name(), words.join(", ")));
    }
    Target {
        name: "Table 5 walking gaits".into(),
        goal: "flipping's and inchworm's energy per metre (motors, magnets, total) and speed each within 1.5× of the paper's".into(),
        result: if checked == 0 {
            "no gait in the grid".into()
        } else {
            format!(
                "{inside} of {checked} within (measured/paper: {})",
                parts.join("; ")
            )
        },
        met: (checked > 0).then_some(inside == checked),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Gait, GridSpec};
    use crate::outcome::RunOutcome;
    use crate::tables::tests::{gait, rolling};

    #[test]
    fn spearman_ranks_with_ties_and_needs_three_pairs() {
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]), Some(1.0));
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]), Some(-1.0));
        let r = spearman(&[1.0, 2.0, 2.0, 4.0], &[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert!((r - 0.9487).abs() < 1e-3, "{r}");
        assert_eq!(spearman(&[1.0, 2.0], &[1.0, 2.0]), None);
        assert_eq!(spearman(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]), None);
    }

    /// The paper's own numbers, fed back as a grid's, meet every target but
    /// Table 5's one-third (the paper's rolling is 26 % of flipping: met too).
    #[test]
    fn the_papers_own_tables_meet_every_target() {
        let mut outcomes: Vec<RunOutcome> = Vec::new();
        for (ri, &r) in paper::RATES_DPS.iter().enumerate() {
            for (li, &l) in paper::LENGTHS_MM.iter().enumerate() {
                for run in 1..=5 {
                    let ok = run <= paper::TABLE3_SUCCESSES[ri][li];
                    let mut o = rolling(
                        l,
                        r,
                        run,
                        if ok { 350.0 } else { 100.0 },
                        paper::TABLE2_RMS_DEG[ri][li],
                        paper::TABLE4_J_PER_M[ri][li],
                    );
                    o.speed_m_s = Some(0.019 * r / 10.0);
                    outcomes.push(o);
                }
            }
        }
        let f = paper::TABLE5_FLIPPING;
        let i = paper::TABLE5_INCHWORM;
        for run in 1..=10 {
            let mag = |m: paper::ModeValues| m.magnets_j_per_m.unwrap();
            outcomes.push(gait(Gait::Flip, run, f.motors_j_per_m, mag(f), f.speed_m_s));
            outcomes.push(gait(
                Gait::Inchworm,
                run,
                i.motors_j_per_m,
                mag(i),
                i.speed_m_s,
            ));
        }
        let t = Tables::build(&GridSpec::paper(), &outcomes);
        let card = Scorecard::of(&t);
        assert!(card.targets.iter().all(|t| t.met == Some(true)), "{card}");
        assert_eq!(card.count(), (6, 6));
        // The paper's picks come out of its own tables.
        let name = |id| t.mode(id).unwrap().measured.as_ref().unwrap().cell.name();
        assert_eq!(name("efficient_rolling"), "2mm_30dps");
        assert_eq!(name("fast_rolling"), "2mm_30dps");
        assert_eq!(name("best_tracking_rolling"), "8mm_10dps");
        let text = card.to_string();
        assert!(
            text.contains("agrees in 12 of 12 cells (needs 10: 2 to spare)"),
            "{text}"
        );
        assert_eq!(
            line(&t),
            "T3 12/12 | T4 rho 1.00 worst 1.00x | T2 worst 1.00x | T5 roll/flip 0.26 \
             flip 44/105/149 J/m 0.136 m/s inch 82/253/335 J/m 0.032 m/s | \
             30:5555 20:2435 10:0555"
        );
        assert!(text.contains("ρ = 1.000 over 12 cells"), "{text}");
    }

    #[test]
    fn misses_are_reported_with_their_size() {
        // Two cells: 8 mm rolls as in the paper, 2 mm at 30 °/s does not.
        let outcomes = [
            rolling(8.0, 30.0, 1, 400.0, 36.0 * 3.0, 63.0 * 2.0),
            rolling(2.0, 30.0, 1, 100.0, 65.0, 38.0),
            gait(Gait::Flip, 1, 44.0 * 4.0, 105.0, 0.136 / 3.0),
        ];
        let grid = crate::grid::Selection {
            lengths: Some(vec!["2".into(), "8".into()]),
            rates: Some(vec!["30".into()]),
            gaits: Some(vec!["flip".into()]),
            runs: Some(1),
            seed: None,
        }
        .apply(GridSpec::paper())
        .unwrap();
        let card = Scorecard::of(&Tables::build(&grid, &outcomes));
        let by = |name: &str| {
            card.targets
                .iter()
                .find(|t| t.name == name)
                .unwrap()
                .clone()
        };
        let t3 = by("Table 3 majority success");
        assert_eq!(t3.met, Some(false));
        assert!(
            t3.result
                .contains("agrees in 1 of 2 cells (needs 2: 1 short)"),
            "{}",
            t3.result
        );
        assert!(
            t3.result.contains("2mm_30dps 0/1 vs paper 5/5"),
            "{}",
            t3.result
        );
        let t4 = by("Table 4 cells within 1.5×");
        assert_eq!(t4.met, Some(false));
        assert!(
            t4.result.contains("outside: 8mm_30dps 2.00×"),
            "{}",
            t4.result
        );
        assert_eq!(
            by("Table 4 rank correlation").met,
            None,
            "two cells cannot be ranked"
        );
        let t2 = by("Table 2 rolling angle error");
        assert_eq!(t2.met, Some(false));
        assert!(t2.result.contains("8mm_30dps 3.00×"), "{}", t2.result);
        let t5 = by("Table 5 rolling against flipping");
        // Efficient rolling is 8 mm (the only cell that rolled): 126 of 281 J/m.
        assert_eq!(t5.met, Some(false));
        assert!(
            t5.result
                .contains("(8mm_30dps) 126 J/m is 0.45 of flipping's 281 J/m"),
            "{}",
            t5.result
        );
        let g = by("Table 5 walking gaits");
        assert_eq!(g.met, Some(false));
        assert!(g.result.contains("1 of 4 within"), "{}", g.result);
        assert!(
            g.result.contains("motors 4.00×") && g.result.contains("speed 0.33×"),
            "{}",
            g.result
        );
        assert!(card
            .to_string()
            .contains("0 of 6 targets met, 1 not judged"));
        assert_eq!(
            line(&Tables::build(&grid, &outcomes)),
            "T3 1/2 | T4 rho n/a worst 2.00x | T2 worst 3.00x | T5 roll/flip 0.45 \
             flip 176/105/281 J/m 0.045 m/s | 30:01"
        );
    }
}
