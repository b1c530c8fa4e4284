//! Walking gaits of Section IV.C: flipping and inchworm, as keyframe sequences.
//! As in the paper each step has two trajectory points, the initial and the final
//! configuration: the set point jumps and the servo drives the joints there, with
//! no path in between. Step lengths come from the kinematics of the two poses.
//!
//! Poses with both feet flat on the plate (x₃ ∥ x₀, O₃ level with O₋₁):
//! - outward arch A(β) = (180°−β, 2β, 180°−β): links 0 and 3 point away from each
//!   other, links 1-2 form the arch; β = 60° is the closed ring. Foot two stands
//!   behind foot one (against the walking direction, −x₀).
//! - inward arch B(α) = (α, −2α, α): links 0 and 3 point toward each other; foot
//!   two stands ahead of foot one (+x₀). Going A → B flips the free foot over the
//!   planted one; joint 2 reverses.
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

    /// Steps in the named gait without a count: about one metre of walking.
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
/// Margin on the slowest joint's travel time, for the servo to settle (s).
const MOVE_SETTLE: f64 = 0.5;
/// Arch half-angles of the key poses (deg): the inchworm stretches to A(30°),
/// the flip lands in B(60°).
const INCHWORM_STRETCH_DEG: f64 = 30.0;
const FLIP_LANDING_DEG: f64 = 60.0;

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
        let other = match kind {
            GaitKind::Inchworm => outward_arch(INCHWORM_STRETCH_DEG.to_radians()),
            GaitKind::Flip => inward_arch(FLIP_LANDING_DEG.to_radians()),
        };
        let (s_closed, _) = foot_two_offset(&kin, &closed);
        let (s_other, _) = foot_two_offset(&kin, &other);
        let free_foot_travel = (s_other - s_closed).abs();
        let move_time = |from: &[f64; 3], to: &[f64; 3]| {
            let travel = (0..3).map(|j| (to[j] - from[j]).abs()).fold(0.0, f64::max);
            travel / robot.joint_max_speed + MOVE_SETTLE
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

    #[test]
    fn step_lengths_follow_from_the_poses() {
        let robot = Robot::default_rdb();
        let inch = Gait::new(&robot, GaitKind::Inchworm, 4);
        // A(30°): 334·cos30° − 168 behind; closed ring: 1 mm ahead.
        let expected = 334.0 * 30f64.to_radians().cos() - 168.0 + 1.0;
        assert!(
            (inch.free_foot_travel - expected).abs() < 1e-6,
            "{}",
            inch.free_foot_travel
        );
        let flip = Gait::new(&robot, GaitKind::Flip, 4);
        assert!((flip.free_foot_travel - (334.0 * 0.5 + 168.0 - 1.0)).abs() < 1e-6);
        assert!(flip.step_length > inch.step_length);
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
