//! The arithmetic of a calibration, pure: the statistics of a batch of pot
//! samples, the checks a reading must pass, and the two-point line fit.

/// The two points of a joint must differ by at least this many counts (else
/// the pot does not follow the joint: wrong wiring, slipping coupling).
pub const MIN_SPAN_COUNTS: f64 = 10.0;

/// A reading whose standard deviation exceeds this (counts) is refused: the
/// joint moved while sampling, or the wiring picks up noise. A 12-bit ADC on a
/// pot reads within a count or two.
pub const MAX_NOISE_COUNTS: f64 = 8.0;

/// Mean, spread and extremes of one reading, per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Samples averaged.
    pub n: usize,
    /// Mean counts.
    pub mean: [f64; 3],
    /// Standard deviation, counts.
    pub std_dev: [f64; 3],
    /// Smallest sample, counts.
    pub min: [u16; 3],
    /// Largest sample, counts.
    pub max: [u16; 3],
}

/// Statistics of a batch of pot samples. `samples` must not be empty.
pub fn reading(samples: &[[u16; 3]]) -> Reading {
    assert!(!samples.is_empty(), "a reading needs samples");
    let mut sum = Sums::default();
    for s in samples {
        sum.add(*s);
    }
    sum.reading()
}

/// A reading as it accumulates, one sample at a time, in fixed memory (the
/// loop collects it without keeping the samples). The sums are exact
/// integers, so the mean and spread come out as from the samples themselves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sums {
    n: u64,
    sum: [u64; 3],
    sum_sq: [u128; 3],
    min: [u16; 3],
    max: [u16; 3],
}

impl Default for Sums {
    fn default() -> Self {
        Sums {
            n: 0,
            sum: [0; 3],
            sum_sq: [0; 3],
            min: [u16::MAX; 3],
            max: [0; 3],
        }
    }
}

impl Sums {
    /// Adds one sample's pot counts.
    pub fn add(&mut self, pots: [u16; 3]) {
        self.n += 1;
        for j in 0..3 {
            let c = u64::from(pots[j]);
            self.sum[j] += c;
            self.sum_sq[j] += u128::from(c * c);
            self.min[j] = self.min[j].min(pots[j]);
            self.max[j] = self.max[j].max(pots[j]);
        }
    }

    /// Samples added so far.
    pub fn len(&self) -> usize {
        self.n as usize
    }

    /// Whether no sample was added.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The statistics of the samples added (NaN with none).
    pub fn reading(&self) -> Reading {
        let n = self.n as f64;
        let mean = self.sum.map(|s| s as f64 / n);
        // n·Σc² − (Σc)² = n²·variance, exact in integers.
        let std_dev = [0, 1, 2].map(|j| {
            let n2_var = u128::from(self.n) * self.sum_sq[j] - u128::from(self.sum[j]).pow(2);
            (n2_var as f64 / (n * n)).sqrt()
        });
        Reading {
            n: self.len(),
            mean,
            std_dev,
            min: self.min,
            max: self.max,
        }
    }
}

/// Why a reading of one joint was refused. `joint` is 0-based; the message
/// names it 1-based, as the prompts do.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ReadingError {
    /// A sample at an ADC rail: check the pot's wiring, or bring the joint
    /// back within the pot's travel, and read again.
    #[error(
        "joint {}: the pot reads {counts} at the ADC rail (range 0..={adc_max}): \
         pot disconnected or shorted, or the joint is beyond the pot's travel",
        joint + 1
    )]
    Rail {
        joint: usize,
        /// The rail reached: 0 or `adc_max`.
        counts: u16,
        adc_max: u16,
    },
    /// More spread than a pot has: hold the joint still (or fix the wiring)
    /// and read again.
    #[error(
        "joint {}: noise {std_dev:.1} counts (std dev) is implausible for a pot \
         (at most {max_noise}): the joint moved while sampling, or the wiring is noisy",
        joint + 1
    )]
    Noise {
        joint: usize,
        std_dev: f64,
        max_noise: f64,
    },
}

/// Checks joint `j` of a reading: refused at an ADC rail (0 or `adc_max`:
/// pot disconnected, shorted, or beyond its electrical travel) or with more
/// noise than `max_noise` counts (the joint moved, or bad wiring).
pub fn check_reading(
    r: &Reading,
    j: usize,
    adc_max: u16,
    max_noise: f64,
) -> Result<(), ReadingError> {
    if r.min[j] == 0 || r.max[j] == adc_max {
        return Err(ReadingError::Rail {
            joint: j,
            counts: if r.min[j] == 0 { 0 } else { adc_max },
            adc_max,
        });
    }
    if r.std_dev[j].is_nan() || r.std_dev[j] > max_noise {
        return Err(ReadingError::Noise {
            joint: j,
            std_dev: r.std_dev[j],
            max_noise,
        });
    }
    Ok(())
}

/// One joint's two-point fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointFit {
    /// Counts at θ = 0.
    pub zero_counts: f64,
    /// Degrees per count (negative: the pot turns against the joint).
    pub gain_deg_per_count: f64,
}

/// Why two points give no line.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FitError {
    /// The pot hardly moved between the points: check that it is coupled to
    /// the joint, or move the joint further.
    #[error(
        "the pot moved only {span:.1} counts between {deg_a}° and {deg_b}° (at least \
         {min} needed): is it coupled to this joint?",
        min = MIN_SPAN_COUNTS
    )]
    NoSpan {
        /// |counts_b − counts_a|.
        span: f64,
        deg_a: f64,
        deg_b: f64,
    },
    /// The angles are equal (or not finite): give the second point's own angle.
    #[error("the two angles {deg_a}° and {deg_b}° must differ")]
    SameAngle { deg_a: f64, deg_b: f64 },
}

/// The line through (`counts_a`, `deg_a`) and (`counts_b`, `deg_b`):
/// `deg = (counts − zero) · gain`. Refused if the counts are less than
/// [`MIN_SPAN_COUNTS`] apart or the angles equal.
pub fn fit_two_points(
    counts_a: f64,
    deg_a: f64,
    counts_b: f64,
    deg_b: f64,
) -> Result<JointFit, FitError> {
    let span = counts_b - counts_a;
    if span.is_nan() || span.abs() < MIN_SPAN_COUNTS {
        return Err(FitError::NoSpan {
            span: span.abs(),
            deg_a,
            deg_b,
        });
    }
    if deg_a == deg_b || !(deg_a.is_finite() && deg_b.is_finite()) {
        return Err(FitError::SameAngle { deg_a, deg_b });
    }
    let gain = (deg_b - deg_a) / span;
    Ok(JointFit {
        zero_counts: counts_a - deg_a / gain,
        gain_deg_per_count: gain,
    })
}

/// A fit rounded for the file: zero to 0.01 count, gain to 7 significant
/// digits (both far below the ADC's resolution).
pub fn rounded(f: JointFit) -> JointFit {
    let sig7 = |x: f64| {
        if x == 0.0 {
            return 0.0;
        }
        let scale = 10f64.powi(6 - x.abs().log10().floor() as i32);
        (x * scale).round() / scale
    };
    JointFit {
        zero_counts: (f.zero_counts * 100.0).round() / 100.0,
        gain_deg_per_count: sig7(f.gain_deg_per_count),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_a_line_and_its_sign() {
        for (zero, gain) in [(1700.0, 0.1), (3000.0, -0.08), (-50.0, 0.9)] {
            let counts = |deg: f64| zero + deg / gain;
            let f = fit_two_points(counts(120.0), 120.0, counts(37.5), 37.5).unwrap();
            assert!((f.zero_counts - zero).abs() < 1e-9, "{f:?}");
            assert!((f.gain_deg_per_count - gain).abs() < 1e-12, "{f:?}");
        }
    }

    #[test]
    fn fit_refuses_a_pot_that_did_not_move() {
        let e = fit_two_points(2900.0, 120.0, 2903.0, 140.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("only 3.0 counts"), "{e}");
        assert!(matches!(
            fit_two_points(2900.0, 120.0, 3100.0, 120.0),
            Err(FitError::SameAngle { .. })
        ));
    }

    #[test]
    fn rounding_keeps_seven_digits() {
        let r = rounded(JointFit {
            zero_counts: 1699.98765,
            gain_deg_per_count: -0.100_012_345_6,
        });
        assert_eq!(r.zero_counts, 1699.99);
        assert_eq!(r.gain_deg_per_count, -0.100_012_3);
    }

    #[test]
    fn reading_statistics_and_checks() {
        let r = reading(&[[10, 4095, 500], [12, 4000, 500], [14, 4001, 500]]);
        assert_eq!(r.n, 3);
        assert!((r.mean[0] - 12.0).abs() < 1e-12);
        assert!((r.std_dev[0] - (8.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!((r.min[1], r.max[1]), (4000, 4095));
        assert!(check_reading(&r, 0, 4095, 8.0).is_ok());
        let rail = check_reading(&r, 1, 4095, 100.0).unwrap_err().to_string();
        assert!(rail.contains("joint 2") && rail.contains("rail"), "{rail}");
        let noisy = check_reading(&r, 1, 4096 * 2, 8.0).unwrap_err().to_string();
        assert!(noisy.contains("noise"), "{noisy}");
        assert_eq!(r.std_dev[2], 0.0);
        let zero = check_reading(&reading(&[[0, 1, 1]]), 0, 4095, 8.0)
            .unwrap_err()
            .to_string();
        assert!(zero.contains("reads 0"), "{zero}");
    }
}
