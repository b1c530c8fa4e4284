//! What a simulated grid prints (pure): the same text from `rdbd
//! experiment` and from `rdbd experiment sim-sweep`, so that the two never
//! show different numbers for the same runs.

use super::files::describe;
use super::grid::GridSpec;
use super::score::{self, Scorecard};
use super::tables::Tables;
use std::fmt::Write as _;

/// `rdbd experiment: 80 runs (…) on the simulated robot in 41.2 s`.
pub fn ran_line(grid: &GridSpec, runs: usize, seconds: f64) -> String {
    format!(
        "rdbd experiment: {runs} run{} ({}) on the simulated robot in {seconds:.1} s",
        if runs == 1 { "" } else { "s" },
        describe(grid)
    )
}

/// One line per cell: what the tables hold, briefly.
pub fn cells_text(tables: &Tables) -> String {
    let mut out = String::new();
    let deg = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{v:.0}°"));
    for c in &tables.rolling {
        let _ = writeln!(
            out,
            "  {:<12} rolled {}/{}, rolling angle error RMS {} at the still frames ({} per cycle), motors {}",
            c.cell.name(),
            c.successes,
            c.judged,
            deg(c.still_frame_rms_deg),
            deg(c.cycle_rms_deg),
            c.motor_j_per_m
                .map_or("n/a".into(), |v| format!("{v:.0} J/m"))
        );
    }
    for g in &tables.gaits {
        let _ = writeln!(
            out,
            "  {:<12} {} runs, steps completed {} of {}, {} m by the steps, total {}, {}",
            g.cell.name(),
            g.runs,
            g.steps_completed
                .map_or("n/a".into(), |v| format!("{v:.1}")),
            g.steps.map_or("?".into(), |s| s.to_string()),
            g.distance_m.map_or("n/a".into(), |v| format!("{v:.3}")),
            g.total_j_per_m
                .map_or("n/a".into(), |v| format!("{v:.0} J/m")),
            g.speed_m_s.map_or("n/a".into(), |v| format!("{v:.3} m/s"))
        );
    }
    out
}

/// The scorecard, and the same in one line (what the calibration sweeps print).
pub fn scorecard_text(tables: &Tables, card: &Scorecard) -> String {
    format!(
        "scorecard against the paper (issue 10's targets):\n{card}\n  in one line: {}\n",
        score::line(tables)
    )
}
