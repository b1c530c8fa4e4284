//! The paper's results (Phipps & Minor 2007, Tables 2-5), cell by cell, for
//! the tables and the scorecard to set beside what a grid measured.

use super::grid::Gait;

/// The tables' columns: Max. CG Offset Length, mm.
pub const LENGTHS_MM: [f64; 4] = [2.0, 4.0, 6.0, 8.0];

/// The tables' rows, in the paper's order: CG Offset Angle rate, °/s.
pub const RATES_DPS: [f64; 3] = [30.0, 20.0, 10.0];

/// Table 2: rolling angle error RMS (°), `[row][column]` as
/// [`RATES_DPS`] × [`LENGTHS_MM`].
pub const TABLE2_RMS_DEG: [[f64; 4]; 3] = [
    [65.0, 61.0, 43.0, 36.0],
    [153.0, 47.0, 43.0, 27.0],
    [152.0, 48.0, 41.0, 26.0],
];

/// Table 3: successes (max rolling angle > 330°) out of
/// [`TABLE3_RUNS`].
pub const TABLE3_SUCCESSES: [[u32; 4]; 3] = [[5, 5, 5, 5], [2, 4, 3, 5], [0, 5, 5, 5]];

/// Table 3's runs per cell.
pub const TABLE3_RUNS: u32 = 5;

/// Table 3's criterion: a run succeeds when its maximum rolling angle
/// exceeds this, degrees.
pub const SUCCESS_DEG: f64 = 330.0;

/// Table 4: energy usage per metre travelled (J/m), motors, averages of five
/// runs.
pub const TABLE4_J_PER_M: [[f64; 4]; 3] = [
    [38.0, 46.0, 53.0, 63.0],
    [56.0, 65.0, 71.0, 78.0],
    [67.0, 102.0, 98.0, 111.0],
];

/// One column of Table 5.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeValues {
    pub motors_j_per_m: f64,
    /// `None`: "NA" (rolling uses no magnets).
    pub magnets_j_per_m: Option<f64>,
    pub total_j_per_m: f64,
    pub speed_m_s: f64,
}

/// Table 5, Flipping.
pub const TABLE5_FLIPPING: ModeValues = ModeValues {
    motors_j_per_m: 44.0,
    magnets_j_per_m: Some(105.0),
    total_j_per_m: 149.0,
    speed_m_s: 0.136,
};

/// Table 5, Inchworm.
pub const TABLE5_INCHWORM: ModeValues = ModeValues {
    motors_j_per_m: 82.0,
    magnets_j_per_m: Some(253.0),
    total_j_per_m: 335.0,
    speed_m_s: 0.032,
};

/// Table 5, Efficient Rolling (2.0 mm at 30 °/s).
pub const TABLE5_EFFICIENT: ModeValues = ModeValues {
    motors_j_per_m: 38.0,
    magnets_j_per_m: None,
    total_j_per_m: 38.0,
    speed_m_s: 0.057,
};

/// Table 5, Fast rolling (2.0 mm at 30 °/s, the same run as Efficient).
pub const TABLE5_FAST: ModeValues = TABLE5_EFFICIENT;

/// Table 5, Best Tracking Rolling (8.0 mm at 10 °/s).
pub const TABLE5_BEST_TRACKING: ModeValues = ModeValues {
    motors_j_per_m: 111.0,
    magnets_j_per_m: None,
    total_j_per_m: 111.0,
    speed_m_s: 0.019,
};

/// The cells the paper picked for Table 5's rolling columns (Section IV.D):
/// efficient, fast, best tracking, as (L_max mm, rate °/s).
pub const TABLE5_PICKS: [(f64, f64); 3] = [(2.0, 30.0), (2.0, 30.0), (8.0, 10.0)];

/// Table 5 for a gait.
pub fn gait_values(gait: Gait) -> ModeValues {
    match gait {
        Gait::Flip => TABLE5_FLIPPING,
        Gait::Inchworm => TABLE5_INCHWORM,
    }
}

/// Row and column of a rolling cell in Tables 2-4, if the paper has it.
pub fn rolling_index(l_max_mm: f64, rate_dps: f64) -> Option<(usize, usize)> {
    let row = RATES_DPS.iter().position(|&r| r == rate_dps)?;
    let col = LENGTHS_MM.iter().position(|&l| l == l_max_mm)?;
    Some((row, col))
}

/// The paper's values for one rolling cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RollingValues {
    pub rms_deg: f64,
    pub successes: u32,
    pub motor_j_per_m: f64,
}

/// Tables 2-4 at (L_max, rate), if the paper ran it.
pub fn rolling_values(l_max_mm: f64, rate_dps: f64) -> Option<RollingValues> {
    rolling_index(l_max_mm, rate_dps).map(|(r, c)| RollingValues {
        rms_deg: TABLE2_RMS_DEG[r][c],
        successes: TABLE3_SUCCESSES[r][c],
        motor_j_per_m: TABLE4_J_PER_M[r][c],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_are_found_by_length_and_rate() {
        let v = rolling_values(2.0, 10.0).unwrap();
        assert_eq!((v.rms_deg, v.successes, v.motor_j_per_m), (152.0, 0, 67.0));
        let v = rolling_values(8.0, 30.0).unwrap();
        assert_eq!((v.rms_deg, v.successes, v.motor_j_per_m), (36.0, 5, 63.0));
        assert_eq!(rolling_values(5.0, 10.0), None);
        assert_eq!(rolling_values(8.0, 40.0), None);
    }

    /// The paper's own statements about its tables (Section IV.D).
    #[test]
    fn table5_agrees_with_the_papers_text() {
        for m in [TABLE5_FLIPPING, TABLE5_INCHWORM] {
            assert_eq!(
                m.motors_j_per_m + m.magnets_j_per_m.unwrap(),
                m.total_j_per_m
            );
        }
        // "the energy required for rolling is 26% of that of a flipping walking gait"
        let share = TABLE5_EFFICIENT.total_j_per_m / TABLE5_FLIPPING.total_j_per_m;
        assert!((share - 0.26).abs() < 0.005, "{share}");
        // The rolling columns are Table 4's cells.
        for ((l, r), m) in
            TABLE5_PICKS
                .iter()
                .zip([TABLE5_EFFICIENT, TABLE5_FAST, TABLE5_BEST_TRACKING])
        {
            assert_eq!(
                rolling_values(*l, *r).unwrap().motor_j_per_m,
                m.motors_j_per_m
            );
        }
    }
}
