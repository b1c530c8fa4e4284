//! Raw ADC counts to SI units (and back, for the simulator).
//!
//! Potentiometers are linear: `θ = (counts − zero) · gain`. Shunts are read
//! through a difference amplifier: `counts = offset + I·R·G / V_ref · 2^bits`.
//! The forward functions are what the daemon uses; the inverse functions are
//! what the simulator uses to produce counts, so that both agree by
//! construction (`inverse ∘ forward` is the identity within one count).

use serde::Deserialize;
use thiserror::Error;

/// The calibration shipped with rdbd (`drivers/config/default.toml`), which
/// matches the simulator.
pub const DEFAULT_CALIBRATION_TOML: &str = include_str!("../config/default.toml");

/// Why a calibration was rejected; each message names the key at fault.
#[derive(Debug, Error)]
pub enum CalibrationError {
    /// Not TOML, a key missing or unknown, or no `[calibration]` table.
    #[error("calibration is not valid TOML or has missing/unknown keys: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value out of its range.
    #[error("calibration.{key} {requirement}, got {value}")]
    Invalid {
        /// The key, e.g. `pots.gain_deg_per_count[1]`.
        key: String,
        /// What the value must be.
        requirement: &'static str,
        /// What it was.
        value: f64,
    },
}

/// One shunt channel: resistance, amplifier gain, amplifier offset.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shunt {
    /// Shunt resistance, Ω.
    pub resistance_ohm: f64,
    /// Difference-amplifier gain, V/V.
    pub amp_gain: f64,
    /// ADC counts at zero current.
    pub offset_counts: f64,
}

/// Potentiometer channels, joints 1..3.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pots {
    /// Counts at θ = 0.
    pub zero_counts: [f64; 3],
    /// Degrees per count (negative: the pot turns against the joint).
    pub gain_deg_per_count: [f64; 3],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationFile {
    adc_bits: u8,
    adc_ref_v: f64,
    pots: Pots,
    motor_shunt: Shunt,
    magnet_shunt: Shunt,
}

#[derive(Deserialize)]
struct Document {
    calibration: CalibrationFile,
}

/// A validated calibration of the board's five analogue channels.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    adc_bits: u8,
    adc_ref_v: f64,
    pots: Pots,
    motor_shunt: Shunt,
    magnet_shunt: Shunt,
    /// rad per count, per joint (precomputed from the degree gains).
    pot_gain_rad: [f64; 3],
}

impl Default for Calibration {
    fn default() -> Self {
        Calibration::from_toml_str(DEFAULT_CALIBRATION_TOML)
            .expect("the shipped drivers/config/default.toml is valid")
    }
}

fn check(
    key: impl Into<String>,
    value: f64,
    ok: bool,
    requirement: &'static str,
) -> Result<(), CalibrationError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(CalibrationError::Invalid {
            key: key.into(),
            requirement,
            value,
        })
    }
}

impl Calibration {
    /// Reads the `[calibration]` table of a TOML document (other tables are
    /// ignored, so it can be a section of the daemon's configuration).
    pub fn from_toml_str(text: &str) -> Result<Calibration, CalibrationError> {
        let doc: Document = toml::from_str(text)?;
        Calibration::from_file(doc.calibration)
    }

    fn from_file(f: CalibrationFile) -> Result<Calibration, CalibrationError> {
        let bits = f64::from(f.adc_bits);
        check(
            "adc_bits",
            bits,
            (1..=16).contains(&f.adc_bits),
            "must be 1..=16",
        )?;
        check("adc_ref_v", f.adc_ref_v, f.adc_ref_v > 0.0, "must be > 0")?;
        for j in 0..3 {
            let z = f.pots.zero_counts[j];
            check(format!("pots.zero_counts[{j}]"), z, true, "must be finite")?;
            let g = f.pots.gain_deg_per_count[j];
            check(
                format!("pots.gain_deg_per_count[{j}]"),
                g,
                g != 0.0,
                "must be finite and non-zero",
            )?;
        }
        for (name, s) in [
            ("motor_shunt", &f.motor_shunt),
            ("magnet_shunt", &f.magnet_shunt),
        ] {
            check(
                format!("{name}.resistance_ohm"),
                s.resistance_ohm,
                s.resistance_ohm > 0.0,
                "must be > 0",
            )?;
            check(
                format!("{name}.amp_gain"),
                s.amp_gain,
                s.amp_gain > 0.0,
                "must be > 0",
            )?;
            check(
                format!("{name}.offset_counts"),
                s.offset_counts,
                true,
                "must be finite",
            )?;
        }
        Ok(Calibration {
            adc_bits: f.adc_bits,
            adc_ref_v: f.adc_ref_v,
            pot_gain_rad: f.pots.gain_deg_per_count.map(f64::to_radians),
            pots: f.pots,
            motor_shunt: f.motor_shunt,
            magnet_shunt: f.magnet_shunt,
        })
    }

    /// ADC resolution this calibration is for.
    pub fn adc_bits(&self) -> u8 {
        self.adc_bits
    }

    /// Largest ADC reading, 2^bits − 1.
    pub fn adc_max(&self) -> u16 {
        ((1u32 << self.adc_bits) - 1) as u16
    }

    /// Potentiometer calibration.
    pub fn pots(&self) -> &Pots {
        &self.pots
    }

    /// Joint angles θ₁..θ₃ (rad) from pot counts.
    pub fn joint_angles(&self, counts: [u16; 3]) -> [f64; 3] {
        [0, 1, 2].map(|j| (f64::from(counts[j]) - self.pots.zero_counts[j]) * self.pot_gain_rad[j])
    }

    /// Supply currents (motor, magnet) in A from the two shunt channels.
    pub fn currents(&self, motor_counts: u16, magnet_counts: u16) -> (f64, f64) {
        (
            self.shunt_amps(&self.motor_shunt, motor_counts),
            self.shunt_amps(&self.magnet_shunt, magnet_counts),
        )
    }

    /// Volts per ADC count.
    fn volts_per_count(&self) -> f64 {
        self.adc_ref_v / f64::from(1u32 << self.adc_bits)
    }

    fn shunt_amps(&self, s: &Shunt, counts: u16) -> f64 {
        (f64::from(counts) - s.offset_counts) * self.volts_per_count()
            / (s.resistance_ohm * s.amp_gain)
    }

    fn quantise(&self, counts: f64) -> u16 {
        let max = f64::from(self.adc_max());
        if counts.is_nan() {
            0
        } else {
            counts.round().clamp(0.0, max) as u16
        }
    }

    /// Inverse of [`joint_angles`](Self::joint_angles) before quantisation:
    /// the ideal, real-valued count for each joint (the simulator adds noise
    /// to this, then calls [`quantise_counts`](Self::quantise_counts)).
    pub fn pot_counts_exact(&self, theta: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|j| self.pots.zero_counts[j] + theta[j] / self.pot_gain_rad[j])
    }

    /// Rounds real-valued counts to ADC readings, clamped to 0..=2^bits−1
    /// (a saturated converter).
    pub fn quantise_counts(&self, counts: [f64; 3]) -> [u16; 3] {
        counts.map(|c| self.quantise(c))
    }

    /// Inverse of [`joint_angles`](Self::joint_angles): the ADC readings the
    /// pots give at `theta`.
    pub fn pot_counts(&self, theta: [f64; 3]) -> [u16; 3] {
        self.quantise_counts(self.pot_counts_exact(theta))
    }

    /// Real-valued shunt counts (motor, magnet) for supply currents in A.
    pub fn shunt_counts_exact(&self, motor_a: f64, magnet_a: f64) -> (f64, f64) {
        let c = |s: &Shunt, i: f64| {
            s.offset_counts + i * s.resistance_ohm * s.amp_gain / self.volts_per_count()
        };
        (
            c(&self.motor_shunt, motor_a),
            c(&self.magnet_shunt, magnet_a),
        )
    }

    /// Inverse of [`currents`](Self::currents): the ADC readings (motor,
    /// magnet) for supply currents in A.
    pub fn shunt_counts(&self, motor_a: f64, magnet_a: f64) -> (u16, u16) {
        let (m, g) = self.shunt_counts_exact(motor_a, magnet_a);
        (self.quantise(m), self.quantise(g))
    }

    /// Joint angle per pot count, rad (the quantisation step), per joint.
    pub fn pot_resolution(&self) -> [f64; 3] {
        self.pot_gain_rad.map(f64::abs)
    }

    /// Current per count (motor, magnet), A.
    pub fn shunt_resolution(&self) -> (f64, f64) {
        let r = |s: &Shunt| self.volts_per_count() / (s.resistance_ohm * s.amp_gain);
        (r(&self.motor_shunt), r(&self.magnet_shunt))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The numbers the shipped file's comments give, from its values: a
    /// change of one without the other fails here.
    #[test]
    fn the_shipped_calibration_reads_as_its_comments_say() {
        let c = Calibration::default();
        let near = |got: f64, want: f64, tol: f64| (got - want).abs() <= tol;
        // Pots: θ = 0 at 1700 counts, 0.1°/count, -170 .. +239.5° over the ADC.
        let th = c.joint_angles([1700, 2600, 800]).map(f64::to_degrees);
        assert!(near(th[0], 0.0, 1e-9) && near(th[1], 90.0, 1e-9) && near(th[2], -90.0, 1e-9));
        let (low, high) = (c.joint_angles([0; 3]), c.joint_angles([c.adc_max(); 3]));
        assert!(
            low.iter().all(|a| near(a.to_degrees(), -170.0, 1e-9)),
            "{low:?}"
        );
        assert!(
            high.iter().all(|a| near(a.to_degrees(), 239.5, 1e-9)),
            "{high:?}"
        );
        // Motor shunt: 8.25 A full scale, 2.0 mA per count; magnet shunt:
        // 3.3 A full scale, 0.8 mA per count; no current at zero counts.
        let (motor_fs, magnet_fs) = c.currents(c.adc_max(), c.adc_max());
        assert!(
            near(motor_fs, 8.25, 0.005) && near(magnet_fs, 3.3, 0.005),
            "{motor_fs} {magnet_fs}"
        );
        let (motor_step, magnet_step) = c.shunt_resolution();
        assert!(near(motor_step * 1e3, 2.0, 0.05) && near(magnet_step * 1e3, 0.8, 0.05));
        assert_eq!(c.currents(0, 0), (0.0, 0.0));
    }

    #[test]
    fn unknown_key_is_rejected_by_name() {
        let text =
            DEFAULT_CALIBRATION_TOML.replace("adc_ref_v = 3.3", "adc_ref_v = 3.3\nadc_rev = 1");
        let err = Calibration::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("adc_rev"), "{err}");
    }

    #[test]
    fn zero_gain_is_rejected_by_name() {
        let text = DEFAULT_CALIBRATION_TOML.replace(
            "gain_deg_per_count = [0.1, 0.1, 0.1]",
            "gain_deg_per_count = [0.1, 0.0, 0.1]",
        );
        let err = Calibration::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("pots.gain_deg_per_count[1]"), "{err}");
    }

    #[test]
    fn other_tables_are_ignored() {
        let text = format!("[daemon]\nrate = 1000\n\n{DEFAULT_CALIBRATION_TOML}");
        assert_eq!(
            Calibration::from_toml_str(&text).unwrap(),
            Calibration::default()
        );
    }

    proptest! {
        /// inverse ∘ forward = identity on every ADC reading (exactly: counts
        /// are integers, the maps are affine).
        #[test]
        fn counts_roundtrip(p0 in 0u16..4096, p1 in 0u16..4096, p2 in 0u16..4096,
                            m in 0u16..4096, g in 0u16..4096) {
            let c = Calibration::default();
            prop_assert_eq!(c.pot_counts(c.joint_angles([p0, p1, p2])), [p0, p1, p2]);
            let (im, ig) = c.currents(m, g);
            prop_assert_eq!(c.shunt_counts(im, ig), (m, g));
        }

        /// forward ∘ inverse = identity within half a count of quantisation,
        /// inside the ADC's range.
        #[test]
        fn angles_roundtrip(t0 in -2.9f64..4.1, t1 in -2.9f64..4.1, t2 in -2.9f64..4.1,
                            im in 0.0f64..8.0, ig in 0.0f64..3.2) {
            let c = Calibration::default();
            let back = c.joint_angles(c.pot_counts([t0, t1, t2]));
            let q = c.pot_resolution();
            for (j, t) in [t0, t1, t2].into_iter().enumerate() {
                prop_assert!((back[j] - t).abs() <= q[j] / 2.0 + 1e-12);
            }
            let (m, g) = c.shunt_counts(im, ig);
            let (bm, bg) = c.currents(m, g);
            let (qm, qg) = c.shunt_resolution();
            prop_assert!((bm - im).abs() <= qm / 2.0 + 1e-12);
            prop_assert!((bg - ig).abs() <= qg / 2.0 + 1e-12);
        }
    }
}
