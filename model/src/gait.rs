//! Walking gaits of Section IV.C: flipping and inchworm, as keyframe sequences.
//! As in the paper each step has two trajectory points, the initial and the final
//! configuration: the set point jumps and the servo drives the joints there, with
//! no path in between. The second pose and the settle time of each gait are the
//! robot description's `[gaits]` ([`GaitParams`]); step lengths come from the
//! kinematics of the two poses.
//!
//! Poses with both feet flat on the plate (x₃ ∥ x₀, O₃ level with O₋₁):
//! - outward arch A(β) = (180°−β, 2β, 180°−β): links 0 and 3 point away from each
//!   other, links 1-2 form the arch; β = 60° is the closed ring. Foot two stands
//!   behind foot one (against the walking direction, −x₀). The inchworm
//!   stretches to one (A(45°) shipped).
//! - inward arch B(α) = (α, −2α, α): links 0 and 3 point toward each other; foot
//!   two stands ahead of foot one (+x₀); B(0) is the chain straight. The flip
//!   lands in one (B(0) shipped), the free foot passing over the planted one.
//!
//! Walking direction: +x₀ of foot one, i.e. from foot two toward foot one in the
//! closed ring.

use crate::kinematics::Kinematics;
use crate::robot::Robot;
use crate::trajectory::Setpoint;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GaitKind {
    Flip,
    Inchworm,
}

impl GaitKind {
    pub fn name(self) -> &'static str {
        match self {
            GaitKind::Flip => "flip",
            GaitKind::Inchworm => "inchworm",
        }
    }

    /// Steps in the named gait without a count (with the shipped poses the
    /// flip walks 1.5 m, the inchworm 0.55 m).
    pub fn default_steps(self) -> u32 {
        match self {
            GaitKind::Flip => 6,
            GaitKind::Inchworm => 16,
        }
    }
}

/// One trajectory point: hold `theta` and `magnets` for `dwell` seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keyframe {
    pub theta: [f64; 3],
    pub magnets: [bool; 2],
    pub dwell: f64,
}

/// A gait ready to play.
#[derive(Debug, Clone, PartialEq)]
pub struct Gait {
    pub kind: GaitKind,
    pub steps: u32,
    pub keyframes: Vec<Keyframe>,
    /// Start time of each keyframe (s), for O(log n) lookup during playback.
    starts: Vec<f64>,
    /// How far the robot (the midpoint of its feet) advances per step, mm.
    pub step_length: f64,
    /// How far the free foot travels per step, mm.
    pub free_foot_travel: f64,
}

/// Time for the magnets to grip or release before the next move (s).
pub const MAGNET_SETTLE: f64 = 0.25;

/// The gaits' definition, from `[gaits]` of the robot description
/// (docs/robot.md, "Gaits"): per gait, the second of its two trajectory
/// points and the servo's settle time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitParams {
    pub flip: GaitStep,
    pub inchworm: GaitStep,
}

/// One gait's step: from the closed ring to `pose` (or back), then settle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitStep {
    /// θ₁..θ₃ (rad): the flip's landing pose, the inchworm's stretch.
    pub pose: [f64; 3],
    /// Margin on the slowest joint's travel time, for the servo to settle (s).
    pub move_settle: f64,
}

impl GaitParams {
    pub fn of(&self, kind: GaitKind) -> &GaitStep {
        match kind {
            GaitKind::Flip => &self.flip,
            GaitKind::Inchworm => &self.inchworm,
        }
    }
}

/// Why `pose` cannot be the second trajectory point of `kind` on `robot`
/// (its joint limits aside, which the description's reader names per joint):
/// both feet must stand flat on the plate with the chain above it, and the
/// free foot must move the way the gait walks (+x₀): the flip lands foot two
/// ahead of where the closed ring holds it, the inchworm's stretch puts foot
/// two behind.
pub fn pose_problem(robot: &Robot, kind: GaitKind, pose: &[f64; 3]) -> Option<String> {
    let kin = Kinematics::new(robot);
    let (offset, flat) = foot_two_offset(&kin, pose);
    if !flat {
        let p = kin.chain_points(pose);
        let tilt = pose.iter().sum::<f64>().to_degrees();
        return Some(format!(
            "foot two does not stand flat on the plate (soles {:.1} mm apart in height, \
             foot two turned by θ₁+θ₂+θ₃ = {tilt:.1}°, which must be a multiple of 360°)",
            p[6].y - p[0].y
        ));
    }
    // The links are straight between these points: above the plate at
    // every point, above it everywhere.
    let p = kin.chain_points(pose);
    let names = ["O₋₁", "O₀", "O₁", "O₂", "O₃"];
    if let Some(low) = (1..6).find(|&i| p[i].y <= p[0].y) {
        return Some(format!(
            "the chain reaches through the plate ({} at or below the soles)",
            names[low - 1]
        ));
    }
    let (closed, _) = foot_two_offset(&kin, &robot.nominal_joints());
    let ahead = offset - closed;
    match kind {
        GaitKind::Flip if ahead <= 0.0 => Some(format!(
            "the flip must land foot two ahead of the closed ring's (+x₀), this pose moves it {ahead:.1} mm"
        )),
        GaitKind::Inchworm if ahead >= 0.0 => Some(format!(
            "the inchworm's stretch must put foot two behind the closed ring's (−x₀), this pose moves it {ahead:+.1} mm"
        )),
        _ => None,
    }
}

/// Outward arch A(β).
pub fn outward_arch(beta: f64) -> [f64; 3] {
    let pi = std::f64::consts::PI;
    [pi - beta, 2.0 * beta, pi - beta]
}

/// Inward arch B(α).
pub fn inward_arch(alpha: f64) -> [f64; 3] {
    [alpha, -2.0 * alpha, alpha]
}

/// Where foot two's sole stands relative to foot one's along x₀ (mm), with foot
/// one flat on the plate; and whether foot two is flat too (level and parallel).
pub fn foot_two_offset(kin: &Kinematics, theta: &[f64; 3]) -> (f64, bool) {
    let p = kin.chain_points(theta);
    let (sole_one, sole_two) = (p[0], p[6]);
    let turn = (theta.iter().sum::<f64>() / std::f64::consts::TAU).round() * std::f64::consts::TAU;
    let parallel = (theta.iter().sum::<f64>() - turn).abs() < 1e-9;
    let level = (sole_two.y - sole_one.y).abs() < 1e-6;
    (sole_two.x - sole_one.x, parallel && level)
}

impl Gait {
    pub fn new(robot: &Robot, kind: GaitKind, steps: u32) -> Gait {
        let kin = Kinematics::new(robot);
        let closed = robot.nominal_joints();
        let step = robot.gaits.of(kind);
        let other = step.pose;
        let (s_closed, _) = foot_two_offset(&kin, &closed);
        let (s_other, _) = foot_two_offset(&kin, &other);
        let free_foot_travel = (s_other - s_closed).abs();
        let move_time = |from: &[f64; 3], to: &[f64; 3]| {
            let travel = (0..3).map(|j| (to[j] - from[j]).abs()).fold(0.0, f64::max);
            travel / robot.joint_max_speed + step.move_settle
        };
        let mut keyframes = vec![Keyframe {
            theta: closed,
            magnets: [true, true],
            dwell: MAGNET_SETTLE,
        }];
        let mut pose = closed;
        // Inchworm: foot one (front) goes first, stretching; then foot two follows.
        // Flip: foot two (rear) flips over foot one first; then foot one over foot two.
        let mut free = match kind {
            GaitKind::Inchworm => 0,
            GaitKind::Flip => 1,
        };
        for _ in 0..steps {
            let target = if pose == closed { other } else { closed };
            let mut magnets = [true, true];
            magnets[free] = false;
            keyframes.push(Keyframe {
                theta: pose,
                magnets,
                dwell: MAGNET_SETTLE,
            });
            keyframes.push(Keyframe {
                theta: target,
                magnets,
                dwell: move_time(&pose, &target),
            });
            keyframes.push(Keyframe {
                theta: target,
                magnets: [true, true],
                dwell: MAGNET_SETTLE,
            });
            pose = target;
            free = 1 - free;
        }
        let mut starts = Vec::with_capacity(keyframes.len());
        let mut t = 0.0;
        for k in &keyframes {
            starts.push(t);
            t += k.dwell;
        }
        Gait {
            kind,
            steps,
            keyframes,
            starts,
            step_length: free_foot_travel / 2.0,
            free_foot_travel,
        }
    }

    pub fn duration(&self) -> f64 {
        self.starts.last().copied().unwrap_or(0.0) + self.keyframes.last().map_or(0.0, |k| k.dwell)
    }

    /// Distance walked over the whole gait, mm.
    pub fn distance(&self) -> f64 {
        self.step_length * self.steps as f64
    }

    pub fn setpoint(&self, t: f64) -> Setpoint {
        let i = self.starts.partition_point(|&s| s <= t).saturating_sub(1);
        let k = &self.keyframes[i];
        Setpoint {
            theta: k.theta,
            magnets: k.magnets,
            phi_ref: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_poses_stand_on_both_feet() {
        let robot = Robot::default_rdb();
        let kin = Kinematics::new(&robot);
        for theta in [
            robot.nominal_joints(),
            outward_arch(0.5),
            inward_arch(1.0),
            inward_arch(0.7),
        ] {
            let (_, flat) = foot_two_offset(&kin, &theta);
            assert!(flat, "{theta:?}");
        }
        // Closed ring: the soles 1 mm past each other (Table 1 rounding).
        let (s, _) = foot_two_offset(&kin, &robot.nominal_joints());
        assert!((s - 1.0).abs() < 1e-9, "{s}");
        // Outward arch puts foot two behind, inward arch ahead.
        assert!(foot_two_offset(&kin, &outward_arch(0.5)).0 < 0.0);
        assert!(foot_two_offset(&kin, &inward_arch(1.0)).0 > 168.0);
    }

    /// The shipped robot with `[gaits]` edited as text.
    fn robot_with(edit: impl Fn(String) -> String) -> Robot {
        Robot::from_toml_str(&edit(crate::robot::DEFAULT_ROBOT_TOML.to_string())).unwrap()
    }

    #[test]
    fn step_lengths_follow_from_the_poses() {
        let robot = Robot::default_rdb();
        let inch = Gait::new(&robot, GaitKind::Inchworm, 4);
        // A(45°): 334·cos45° − 168 behind; closed ring: 1 mm ahead.
        let expected = 334.0 * 45f64.to_radians().cos() - 168.0 + 1.0;
        assert!(
            (inch.free_foot_travel - expected).abs() < 1e-6,
            "{}",
            inch.free_foot_travel
        );
        // Straight: 84 + 167 + 167 + 84 = 502 mm ahead.
        let flip = Gait::new(&robot, GaitKind::Flip, 4);
        assert!((flip.free_foot_travel - (502.0 - 1.0)).abs() < 1e-6);
        assert!(flip.step_length > inch.step_length);
    }

    /// The description's `[gaits]` reach the gait: another landing pose gives
    /// the step its kinematics say, another settle time the dwell.
    #[test]
    fn the_descriptions_gait_parameters_reach_the_gait() {
        let robot = robot_with(|s| {
            s.replace(
                "landing_deg = [0.0, 0.0, 0.0]",
                "landing_deg = [60.0, -120.0, 60.0]",
            )
            .replace(
                "move_settle_s = 0.25\n\n[gaits.inchworm]",
                "move_settle_s = 1.5\n\n[gaits.inchworm]",
            )
            .replace(
                "stretch_deg = [135.0, 90.0, 135.0]",
                "stretch_deg = [150.0, 60.0, 150.0]",
            )
        });
        let flip = Gait::new(&robot, GaitKind::Flip, 2);
        // B(60°): 334·cos60° + 168 ahead.
        assert!((flip.free_foot_travel - (334.0 * 0.5 + 168.0 - 1.0)).abs() < 1e-6);
        assert_eq!(flip.keyframes[2].theta, inward_arch(60f64.to_radians()));
        // Joint 2 from 120° to −120° at 90 °/s, then the 1.5 s settle.
        assert!((flip.keyframes[2].dwell - (240.0 / 90.0 + 1.5)).abs() < 1e-9);
        let inch = Gait::new(&robot, GaitKind::Inchworm, 2);
        let expected = 334.0 * 30f64.to_radians().cos() - 168.0 + 1.0;
        assert!((inch.free_foot_travel - expected).abs() < 1e-6);
        // The inchworm keeps its own settle.
        assert!((inch.keyframes[2].dwell - (60.0 / 90.0 + 0.25)).abs() < 1e-9);
    }

    /// docs/robot.md's key table states the flip's landing pose; the gait
    /// lands there.
    #[test]
    fn the_default_flip_lands_in_the_documented_pose() {
        let doc = include_str!("../../docs/robot.md");
        let row = doc
            .lines()
            .find(|l| l.starts_with("| `gaits.flip.landing_deg`"))
            .expect("docs/robot.md lists gaits.flip.landing_deg");
        let default = row.split('|').nth(3).unwrap().trim();
        let deg: Vec<f64> = default
            .trim_matches(|c| c == '[' || c == ']')
            .split(',')
            .map(|v| v.trim().parse().unwrap())
            .collect();
        let flip = Gait::new(&Robot::default_rdb(), GaitKind::Flip, 1);
        let landed = flip.keyframes.last().unwrap().theta.map(f64::to_degrees);
        assert_eq!(landed.to_vec(), deg, "{row}");
    }

    #[test]
    fn each_step_releases_one_foot_and_plants_it_again() {
        let robot = Robot::default_rdb();
        let g = Gait::new(&robot, GaitKind::Flip, 3);
        assert_eq!(g.keyframes.len(), 1 + 3 * 3);
        // Never both magnets off; alternate free feet.
        assert!(g.keyframes.iter().all(|k| k.magnets[0] || k.magnets[1]));
        let frees: Vec<usize> = g
            .keyframes
            .iter()
            .filter_map(|k| k.magnets.iter().position(|m| !m))
            .collect();
        assert_eq!(frees, vec![1, 1, 0, 0, 1, 1]);
        // Playback walks through the keyframes in order.
        let mut t = 0.0;
        for k in &g.keyframes {
            assert_eq!(g.setpoint(t + 1e-6).theta, k.theta);
            t += k.dwell;
        }
        assert!((g.duration() - t).abs() < 1e-12);
        assert_eq!(g.setpoint(1e9).theta, g.keyframes.last().unwrap().theta);
    }
}
