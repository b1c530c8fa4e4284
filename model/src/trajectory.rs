//! Named trajectories and their playback: a joint path played at a constant CG
//! offset angle rate (`8mm_10dps`), or a walking gait (`flip`, `inchworm`).
//! Playback is allocation-free and O(1) per call: the daemon's loop calls it.

use crate::gait::{Gait, GaitKind};
use crate::pathgen::JointPath;
use std::f64::consts::TAU;
use std::fmt;
use thiserror::Error;

/// The paper's grid of rolling experiments (Section IV.B): L_max in mm × rate in °/s.
pub const PAPER_LENGTHS_MM: [f64; 4] = [2.0, 4.0, 6.0, 8.0];
pub const PAPER_RATES_DPS: [f64; 3] = [10.0, 20.0, 30.0];

/// Accepted ranges for names outside the paper's grid.
pub const MAX_LENGTH_MM: f64 = 20.0;
pub const MAX_RATE_DPS: f64 = 90.0;
pub const MAX_GAIT_STEPS: u32 = 100;

/// A trajectory by name, before anything is generated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrajectoryName {
    /// `<L>mm_<rate>dps`: the path for L_max = L played at `rate` °/s of ψ.
    Rolling { l_max_mm: f64, rate_dps: f64 },
    /// `flip[_<steps>]` or `inchworm[_<steps>]`.
    Gait { kind: GaitKind, steps: u32 },
}

#[derive(Debug, Error, PartialEq)]
pub enum NameError {
    #[error("unknown trajectory {0:?}: expected <L>mm_<rate>dps (e.g. 8mm_10dps), flip[_<steps>] or inchworm[_<steps>]")]
    Unknown(String),
    #[error("trajectory {name:?}: L_max {value} mm is outside (0, {MAX_LENGTH_MM}] mm")]
    Length { name: String, value: f64 },
    #[error("trajectory {name:?}: rate {value} °/s is outside (0, {MAX_RATE_DPS}] °/s")]
    Rate { name: String, value: f64 },
    #[error("trajectory {name:?}: steps must be 1..={MAX_GAIT_STEPS}")]
    Steps { name: String },
}

fn number(s: &str) -> Option<f64> {
    if s.is_empty() || !s.chars().all(|c| c.is_ascii_digit() || c == '.') {
        return None;
    }
    s.parse().ok()
}

impl TrajectoryName {
    pub fn parse(name: &str) -> Result<TrajectoryName, NameError> {
        let unknown = || NameError::Unknown(name.to_string());
        for kind in [GaitKind::Flip, GaitKind::Inchworm] {
            let base = kind.name();
            if let Some(rest) = name.strip_prefix(base) {
                let steps = match rest {
                    "" => kind.default_steps(),
                    r => r
                        .strip_prefix('_')
                        .and_then(|n| n.parse::<u32>().ok())
                        .ok_or_else(unknown)?,
                };
                if steps == 0 || steps > MAX_GAIT_STEPS {
                    return Err(NameError::Steps { name: name.into() });
                }
                return Ok(TrajectoryName::Gait { kind, steps });
            }
        }
        let (l, rate) = name.split_once("mm_").ok_or_else(unknown)?;
        let rate = rate.strip_suffix("dps").ok_or_else(unknown)?;
        let (l, rate) = (
            number(l).ok_or_else(unknown)?,
            number(rate).ok_or_else(unknown)?,
        );
        if !(l > 0.0 && l <= MAX_LENGTH_MM) {
            return Err(NameError::Length {
                name: name.into(),
                value: l,
            });
        }
        if !(rate > 0.0 && rate <= MAX_RATE_DPS) {
            return Err(NameError::Rate {
                name: name.into(),
                value: rate,
            });
        }
        Ok(TrajectoryName::Rolling {
            l_max_mm: l,
            rate_dps: rate,
        })
    }

    /// Every rolling trajectory of the paper and both gaits, in a stable order.
    pub fn catalogue() -> Vec<TrajectoryName> {
        let mut v = Vec::new();
        for l in PAPER_LENGTHS_MM {
            for r in PAPER_RATES_DPS {
                v.push(TrajectoryName::Rolling {
                    l_max_mm: l,
                    rate_dps: r,
                });
            }
        }
        for kind in [GaitKind::Flip, GaitKind::Inchworm] {
            v.push(TrajectoryName::Gait {
                kind,
                steps: kind.default_steps(),
            });
        }
        v
    }
}

impl fmt::Display for TrajectoryName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrajectoryName::Rolling { l_max_mm, rate_dps } => {
                write!(f, "{l_max_mm}mm_{rate_dps}dps")
            }
            TrajectoryName::Gait { kind, steps } if *steps == kind.default_steps() => {
                write!(f, "{}", kind.name())
            }
            TrajectoryName::Gait { kind, steps } => write!(f, "{}_{steps}", kind.name()),
        }
    }
}

/// What the servo should do at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    /// θ_ref (rad).
    pub theta: [f64; 3],
    /// Magnet switches of foot one and foot two.
    pub magnets: [bool; 2],
    /// φ_ref (rad) for rolling: the rolling angle the path is at.
    pub phi_ref: Option<f64>,
}

/// A joint path played back at a constant CG offset angle rate.
#[derive(Debug, Clone, PartialEq)]
pub struct RollingPlayback {
    /// θ per sample, uniform in φ from 0 to 2π.
    theta: Vec<[f64; 3]>,
    step: f64,
    rate: f64,
    revolutions: u32,
}

impl RollingPlayback {
    /// `rate_dps`: CG offset angle rate in °/s.
    pub fn new(path: &JointPath, rate_dps: f64) -> RollingPlayback {
        RollingPlayback {
            theta: path.samples.iter().map(|s| s.theta).collect(),
            step: path.spec.step_deg.to_radians(),
            rate: rate_dps.to_radians(),
            revolutions: 1,
        }
    }

    /// Plays the path `n` times in a row (n ≥ 1): φ_ref runs to n·360°.
    pub fn with_revolutions(mut self, n: u32) -> RollingPlayback {
        self.revolutions = n.max(1);
        self
    }

    pub fn revolutions(&self) -> u32 {
        self.revolutions
    }

    /// θ of each sample, uniform in φ from 0 to 2π.
    pub fn samples(&self) -> &[[f64; 3]] {
        &self.theta
    }

    /// φ between samples, rad.
    pub fn step(&self) -> f64 {
        self.step
    }

    /// The CG offset angle rate, rad/s.
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// n revolutions: n·360°/rate.
    pub fn duration(&self) -> f64 {
        f64::from(self.revolutions) * TAU / self.rate
    }

    /// φ_ref(t), held at 0 before the start and at n·2π after the end.
    pub fn phi_ref(&self, t: f64) -> f64 {
        (self.rate * t).clamp(0.0, f64::from(self.revolutions) * TAU)
    }

    /// θ along the path at rolling angle φ: uniform Catmull-Rom (C¹) between
    /// samples, exact at every sample.
    pub fn theta_at(&self, phi: f64) -> [f64; 3] {
        let last = self.theta.len() - 1;
        let pos = (phi / self.step).clamp(0.0, last as f64);
        let i = (pos.floor() as usize).min(last.saturating_sub(1));
        let u = pos - i as f64;
        let at = |k: isize| self.theta[k.clamp(0, last as isize) as usize];
        let (p0, p1, p2, p3) = (
            at(i as isize - 1),
            at(i as isize),
            at(i as isize + 1),
            at(i as isize + 2),
        );
        let (u2, u3) = (u * u, u * u * u);
        [0, 1, 2].map(|j| {
            0.5 * (2.0 * p1[j]
                + (-p0[j] + p2[j]) * u
                + (2.0 * p0[j] - 5.0 * p1[j] + 4.0 * p2[j] - p3[j]) * u2
                + (-p0[j] + 3.0 * p1[j] - 3.0 * p2[j] + p3[j]) * u3)
        })
    }

    pub fn setpoint(&self, t: f64) -> Setpoint {
        let phi = self.phi_ref(t);
        // Each revolution plays the same path (it starts and ends at the
        // nominal ring); the very end is the path's end, not its start.
        let within = if phi >= TAU && phi.rem_euclid(TAU) == 0.0 {
            TAU
        } else {
            phi.rem_euclid(TAU)
        };
        // Rolling on carpet: the magnets have nothing to hold and stay off.
        Setpoint {
            theta: self.theta_at(within),
            magnets: [false; 2],
            phi_ref: Some(phi),
        }
    }
}

/// A trajectory ready to play.
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    Rolling(RollingPlayback),
    Gait(Gait),
}

impl Trajectory {
    pub fn duration(&self) -> f64 {
        match self {
            Trajectory::Rolling(r) => r.duration(),
            Trajectory::Gait(g) => g.duration(),
        }
    }

    /// The setpoint t seconds after the start of playback; before 0 the first,
    /// after the end the last.
    pub fn setpoint(&self, t: f64) -> Setpoint {
        match self {
            Trajectory::Rolling(r) => r.setpoint(t),
            Trajectory::Gait(g) => g.setpoint(t),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pathgen::{Active, PathSample, PathSpec};

    #[test]
    fn names_parse_and_print() {
        assert_eq!(
            TrajectoryName::parse("8mm_10dps"),
            Ok(TrajectoryName::Rolling {
                l_max_mm: 8.0,
                rate_dps: 10.0
            })
        );
        assert_eq!(
            TrajectoryName::parse("2.5mm_15dps").unwrap().to_string(),
            "2.5mm_15dps"
        );
        assert_eq!(
            TrajectoryName::parse("flip"),
            Ok(TrajectoryName::Gait {
                kind: GaitKind::Flip,
                steps: GaitKind::Flip.default_steps()
            })
        );
        assert_eq!(
            TrajectoryName::parse("inchworm_3"),
            Ok(TrajectoryName::Gait {
                kind: GaitKind::Inchworm,
                steps: 3
            })
        );
        assert_eq!(
            TrajectoryName::parse("inchworm_3").unwrap().to_string(),
            "inchworm_3"
        );
        for n in TrajectoryName::catalogue() {
            assert_eq!(TrajectoryName::parse(&n.to_string()), Ok(n));
        }
    }

    #[test]
    fn bad_names_say_what_is_wrong() {
        assert!(matches!(
            TrajectoryName::parse("8mm"),
            Err(NameError::Unknown(_))
        ));
        assert!(matches!(
            TrajectoryName::parse("-8mm_10dps"),
            Err(NameError::Unknown(_))
        ));
        assert!(matches!(
            TrajectoryName::parse("0mm_10dps"),
            Err(NameError::Length { .. })
        ));
        assert!(matches!(
            TrajectoryName::parse("8mm_0dps"),
            Err(NameError::Rate { .. })
        ));
        assert!(matches!(
            TrajectoryName::parse("8mm_500dps"),
            Err(NameError::Rate { .. })
        ));
        assert!(matches!(
            TrajectoryName::parse("flip_0"),
            Err(NameError::Steps { .. })
        ));
        assert!(TrajectoryName::parse("8mm_500dps")
            .unwrap_err()
            .to_string()
            .contains("rate 500"));
    }

    fn synthetic_path(f: impl Fn(f64) -> f64) -> JointPath {
        let spec = PathSpec::new(1.0);
        let samples = (0..spec.sample_count())
            .map(|k| {
                let phi = (k as f64 * spec.step_deg).to_radians();
                PathSample {
                    phi,
                    theta: [f(phi), 2.0 * f(phi), -f(phi)],
                    delta: [0.0; 3],
                    length: 1.0,
                    psi: phi,
                    psi_residual: 0.0,
                    foot_margin: -1.0,
                    active: Active::default(),
                }
            })
            .collect();
        JointPath {
            spec,
            samples,
            evaluations: 0,
        }
    }

    #[test]
    fn playback_hits_samples_and_interpolates_smoothly() {
        let path = synthetic_path(|phi| phi.sin());
        let play = RollingPlayback::new(&path, 10.0);
        assert!((play.duration() - 36.0).abs() < 1e-12);
        for s in path.samples.iter().step_by(97) {
            let th = play.theta_at(s.phi);
            assert!((th[0] - s.theta[0]).abs() < 1e-12 && (th[1] - s.theta[1]).abs() < 1e-12);
        }
        // Between samples a cubic reproduces a smooth function far better than
        // the sample spacing (0.1° ≈ 1.7e-3 rad).
        for k in 0..1000 {
            let phi = 0.0123 + k as f64 * 0.00617;
            if phi > TAU - 0.01 {
                break;
            }
            assert!((play.theta_at(phi)[0] - phi.sin()).abs() < 1e-8, "{phi}");
        }
        let sp = play.setpoint(18.0);
        assert!((sp.phi_ref.unwrap() - std::f64::consts::PI).abs() < 1e-12);
        assert_eq!(play.setpoint(-1.0).phi_ref, Some(0.0));
        assert_eq!(play.setpoint(1e9).phi_ref, Some(TAU));
        let twice = play.clone().with_revolutions(2);
        assert!((twice.duration() - 72.0).abs() < 1e-12);
        let (a, b) = (twice.setpoint(9.0), twice.setpoint(45.0));
        assert_eq!(a.theta, b.theta, "the second revolution replays the first");
        assert!((b.phi_ref.unwrap() - 2.5 * std::f64::consts::PI).abs() < 1e-12);
    }
}
