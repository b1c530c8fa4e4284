//! Checking a trajectory against the robot before it runs: every joint
//! inside its limits, every rolling shape within Δθ_allow of nominal, and a
//! path the actuators can follow at the chosen rate.
//!
//! "Can follow" is judged as a joint would: one moving at its top speed
//! toward the reference lags behind where the path jumps. A lag beyond the
//! servo's saturation error (1/Kp degrees: the servo is at full duty and
//! still falls behind) means the path outruns the actuator. Peaks alone would
//! refuse the paper's own 8 mm at 30 °/s (a 9°/° jump near φ_crit asks for
//! 270 °/s for a few milliseconds); the lag does not (3.6° at 30 °/s, 13.6° at
//! 90 °/s against 10° for Kp = 0.1).

use crate::{Gait, Robot, RollingPlayback, Trajectory};
use std::fmt;

/// Joint-angle slack of the limit checks, rad (a sample exactly at a limit
/// passes; float noise of the generator does not fail it).
const SLACK: f64 = 1e-6;

/// What is wrong with a trajectory, and where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathProblem {
    /// Sample (rolling paths) or keyframe (gaits), 0-based.
    pub sample: usize,
    /// The sample's rolling angle, degrees (rolling paths).
    pub phi_deg: Option<f64>,
    /// Joint, 1-based (θ1..θ3 as the paper numbers them).
    pub joint: usize,
    pub kind: ProblemKind,
}

/// The ways a trajectory can be wrong for a robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProblemKind {
    /// Outside the joint's mechanical limits.
    OutsideLimits {
        theta_deg: f64,
        min_deg: f64,
        max_deg: f64,
    },
    /// Farther from θ_nom than the robot's Δθ_allow.
    BeyondAllow { deviation_deg: f64, allow_deg: f64 },
    /// A joint at its top speed lags the path by more than the servo's
    /// saturation error.
    TooFast {
        lag_deg: f64,
        bound_deg: f64,
        /// The speed the path asks for there, °/s.
        needed_dps: f64,
        max_dps: f64,
    },
}

impl fmt::Display for PathProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let at = match self.phi_deg {
            Some(phi) => format!("sample {} (φ = {phi:.1}°)", self.sample),
            None => format!("keyframe {}", self.sample),
        };
        let j = self.joint;
        match self.kind {
            ProblemKind::OutsideLimits {
                theta_deg,
                min_deg,
                max_deg,
            } => write!(
                f,
                "{at}: joint {j} at {theta_deg:.1}° is outside its limits [{min_deg:.1}°, {max_deg:.1}°]"
            ),
            ProblemKind::BeyondAllow {
                deviation_deg,
                allow_deg,
            } => write!(
                f,
                "{at}: joint {j} is {deviation_deg:.1}° from nominal, beyond Δθ_allow = {allow_deg:.1}°"
            ),
            ProblemKind::TooFast {
                lag_deg,
                bound_deg,
                needed_dps,
                max_dps,
            } => write!(
                f,
                "{at}: joint {j} cannot follow: the path asks for {needed_dps:.0} °/s there, and a \
                 joint at its top speed of {max_dps:.0} °/s lags it by {lag_deg:.1}°, beyond the \
                 {bound_deg:.1}° at which the servo saturates; play it at a lower rate"
            ),
        }
    }
}

impl std::error::Error for PathProblem {}

/// Checks `trajectory` against `robot`; `saturation_error` (rad) is the error
/// at which the servo reaches full duty (1/Kp).
pub fn check(
    trajectory: &Trajectory,
    robot: &Robot,
    saturation_error: f64,
) -> Result<(), PathProblem> {
    match trajectory {
        Trajectory::Rolling(r) => check_rolling(r, robot, saturation_error),
        Trajectory::Gait(g) => check_gait(g, robot),
    }
}

fn limits(theta: &[f64; 3], robot: &Robot) -> Option<(usize, ProblemKind)> {
    (0..3).find_map(|j| {
        let (lo, hi) = (robot.joint_min[j], robot.joint_max[j]);
        (theta[j] < lo - SLACK || theta[j] > hi + SLACK).then(|| {
            (
                j,
                ProblemKind::OutsideLimits {
                    theta_deg: theta[j].to_degrees(),
                    min_deg: lo.to_degrees(),
                    max_deg: hi.to_degrees(),
                },
            )
        })
    })
}

/// A rolling path: limits and Δθ_allow at every sample, then the follower.
pub fn check_rolling(
    path: &RollingPlayback,
    robot: &Robot,
    saturation_error: f64,
) -> Result<(), PathProblem> {
    let samples = path.samples();
    let step = path.step();
    let problem = |sample: usize, joint: usize, kind| PathProblem {
        sample,
        phi_deg: Some((sample as f64 * step).to_degrees()),
        joint: joint + 1,
        kind,
    };
    for (i, theta) in samples.iter().enumerate() {
        if let Some((j, kind)) = limits(theta, robot) {
            return Err(problem(i, j, kind));
        }
        for j in 0..3 {
            let deviation = (theta[j] - robot.theta_nom).abs();
            if deviation > robot.delta_theta_allow + SLACK {
                return Err(problem(
                    i,
                    j,
                    ProblemKind::BeyondAllow {
                        deviation_deg: deviation.to_degrees(),
                        allow_deg: robot.delta_theta_allow.to_degrees(),
                    },
                ));
            }
        }
    }
    // A joint at top speed, from the path's start, toward each sample in turn.
    let dt = step / path.rate();
    let reach = robot.joint_max_speed * dt;
    let Some(first) = samples.first() else {
        return Ok(());
    };
    let mut joint = *first;
    for (i, theta) in samples.iter().enumerate() {
        for j in 0..3 {
            joint[j] += (theta[j] - joint[j]).clamp(-reach, reach);
            let lag = (theta[j] - joint[j]).abs();
            if lag > saturation_error {
                let needed = i
                    .checked_sub(1)
                    .map_or(0.0, |p| (theta[j] - samples[p][j]).abs() / dt);
                return Err(problem(
                    i,
                    j,
                    ProblemKind::TooFast {
                        lag_deg: lag.to_degrees(),
                        bound_deg: saturation_error.to_degrees(),
                        needed_dps: needed.to_degrees(),
                        max_dps: robot.joint_max_speed.to_degrees(),
                    },
                ));
            }
        }
    }
    Ok(())
}

/// A gait: every keyframe inside the limits (its moves are timed by the
/// joint speed when the gait is built).
pub fn check_gait(gait: &Gait, robot: &Robot) -> Result<(), PathProblem> {
    for (i, k) in gait.keyframes.iter().enumerate() {
        if let Some((j, kind)) = limits(&k.theta, robot) {
            return Err(PathProblem {
                sample: i,
                phi_deg: None,
                joint: j + 1,
                kind,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{GaitKind, JointPath, PathSpec};
    use std::sync::OnceLock;

    fn robot() -> Robot {
        Robot::default_rdb()
    }

    fn path_8mm() -> &'static JointPath {
        static P: OnceLock<JointPath> = OnceLock::new();
        P.get_or_init(|| crate::generate(&robot(), &PathSpec::new(8.0), |_, _| {}))
    }

    const KP_DEG: f64 = 0.1;

    fn saturation() -> f64 {
        (1.0 / KP_DEG).to_radians()
    }

    #[test]
    fn the_papers_rates_pass_and_a_rate_the_actuators_cannot_follow_is_refused() {
        let r = robot();
        for rate in [10.0, 20.0, 30.0] {
            let p = RollingPlayback::new(path_8mm(), rate);
            assert_eq!(check_rolling(&p, &r, saturation()), Ok(()), "{rate} °/s");
        }
        let fast = RollingPlayback::new(path_8mm(), 90.0);
        let e = check_rolling(&fast, &r, saturation()).unwrap_err();
        let ProblemKind::TooFast {
            lag_deg,
            needed_dps,
            ..
        } = e.kind
        else {
            panic!("{e}");
        };
        assert!(lag_deg > 10.0 && needed_dps > 90.0, "{e}");
        let text = e.to_string();
        assert!(
            text.contains(&format!("joint {}", e.joint)) && text.contains("sample"),
            "{text}"
        );
    }

    #[test]
    fn a_sample_outside_the_limits_or_beyond_allow_is_named() {
        let r = robot();
        let mut path = path_8mm().clone();
        path.samples[1234].theta[0] = 500f64.to_radians();
        let p = RollingPlayback::new(&path, 10.0);
        let e = check_rolling(&p, &r, saturation()).unwrap_err();
        assert_eq!((e.sample, e.joint), (1234, 1));
        assert!(matches!(e.kind, ProblemKind::OutsideLimits { .. }), "{e}");
        assert!(e.to_string().contains("500.0°"), "{e}");
        let mut path = path_8mm().clone();
        path.samples[40].theta[2] = r.theta_nom + 31f64.to_radians();
        let e = check_rolling(&RollingPlayback::new(&path, 10.0), &r, saturation()).unwrap_err();
        assert_eq!((e.sample, e.joint), (40, 3));
        assert!(matches!(e.kind, ProblemKind::BeyondAllow { .. }), "{e}");
    }

    #[test]
    fn the_gaits_pass_and_a_keyframe_outside_the_limits_is_named() {
        let r = robot();
        for kind in [GaitKind::Flip, GaitKind::Inchworm] {
            assert_eq!(check_gait(&Gait::new(&r, kind, 2), &r), Ok(()));
        }
        let mut g = Gait::new(&r, GaitKind::Flip, 1);
        g.keyframes[1].theta[1] = -170f64.to_radians();
        let e = check_gait(&g, &r).unwrap_err();
        assert_eq!((e.sample, e.joint, e.phi_deg), (1, 2, None));
        assert!(e.to_string().starts_with("keyframe 1: joint 2"), "{e}");
    }
}
