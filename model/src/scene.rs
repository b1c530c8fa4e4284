//! The robot drawn in the plane: for joint angles θ and a rolling angle φ, the
//! outlines of the four links, the feet, the joints, the rolling centre, the
//! CG and the contact with the ground, in a world frame whose x axis is the
//! ground and whose y axis points up (mm). One geometry for every picture of
//! the robot: the MCAP and live scene channel, rdb-mon's panel and the PNGs.
//!
//! Link g is its chord (from the joint or foot before it to the joint or foot
//! after it) and its rim arc ([`Kinematics::rim_arcs`]: radius R about the
//! origin of link g's own frame c, over the rolling angles [`rim_span`]`(g)`),
//! drawn as one closed polyline. The robot stands on the ground where
//! [`Kinematics::rim_contact`] says, with frame c of the grounded link turned
//! by −φ, and that contact point is placed at `(x, 0)`: the picture stays
//! where the caller puts it while the robot rolls, and [`ground_ticks`] shows
//! the ground sliding by instead.

use crate::kinematics::{grounded_link, psi_link, rim_span, CgOffset, Kinematics};
use nalgebra::{Matrix3, Vector2, Vector3};
use std::f64::consts::FRAC_PI_2;

/// Arcs are sampled at most this far apart, rad (6°: a chord of a 96 mm rim
/// then strays 0.13 mm from the arc, less than a pixel of a picture).
pub const ARC_STEP: f64 = 6.0 * std::f64::consts::PI / 180.0;

/// Contact ties within this distance (mm) prefer the grounded link's arc
/// ([`Kinematics::rim_contact`]).
const CONTACT_TOL_MM: f64 = 1e-6;

/// One pose of the robot in the world frame (mm; x along the ground, y up).
#[derive(Debug, Clone, PartialEq)]
pub struct RobotPose {
    /// Joint angles θ₁..θ₃ drawn, rad.
    pub theta: [f64; 3],
    /// Rolling angle φ drawn, rad.
    pub phi: f64,
    /// The link whose frame c is turned by −φ (eq. 1's grounded link): the
    /// one grounded at φ for [`pose`], at φ_ref for [`measured_pose`].
    pub grounded: usize,
    /// Link outlines 0..3, each a closed polyline (its last point repeats
    /// the first): the rim arc, then the chord back. Links 0 and 3 also pass
    /// through the point where their foot is attached (O₋₁, O₃).
    pub links: [Vec<Vector2<f64>>; 4],
    /// Foot one (O₋₁ → O₋₂) and foot two (O₃ → O₄), as Table 1 places them.
    pub feet: [[Vector2<f64>; 2]; 2],
    /// Joints 1..3 (O₀, O₁, O₂).
    pub joints: [Vector2<f64>; 3],
    /// The rolling centre: origin of the grounded link's frame c.
    pub centre: Vector2<f64>,
    /// The robot's CG.
    pub cg: Vector2<f64>,
    /// Where the rim touches the ground: `(x, 0)`.
    pub contact: Vector2<f64>,
    /// The CG offset (eqs 1-3) in the grounded link's frame c: L and ψ.
    pub offset: CgOffset,
}

impl RobotPose {
    /// The CG offset vector in the world, from the rolling centre to the CG.
    pub fn offset_vector(&self) -> Vector2<f64> {
        self.cg - self.centre
    }

    /// Smallest and largest world coordinates of everything drawn.
    pub fn bounds(&self) -> (Vector2<f64>, Vector2<f64>) {
        let mut lo = Vector2::repeat(f64::INFINITY);
        let mut hi = Vector2::repeat(f64::NEG_INFINITY);
        let points = self
            .links
            .iter()
            .flatten()
            .chain(self.feet.iter().flatten())
            .chain([&self.centre, &self.cg, &self.contact]);
        for p in points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        (lo, hi)
    }
}

fn apply(t: &Matrix3<f64>, p: Vector2<f64>) -> Vector2<f64> {
    let h = t * Vector3::new(p.x, p.y, 1.0);
    Vector2::new(h.x, h.y)
}

/// The inverse of a rigid planar transform (rotation and translation).
fn rigid_inverse(t: &Matrix3<f64>) -> Matrix3<f64> {
    let (c, s, x, y) = (t[(0, 0)], t[(1, 0)], t[(0, 2)], t[(1, 2)]);
    Matrix3::new(c, s, -(c * x + s * y), -s, c, s * x - c * y, 0.0, 0.0, 1.0)
}

/// Draws the robot at joint angles `theta` rolled to `phi`, its contact with
/// the ground at `(x, 0)`, frame c of the link grounded at φ ([`grounded_link`])
/// turned by −φ. None when an angle is not finite (no measurement).
pub fn pose(k: &Kinematics, theta: &[f64; 3], phi: f64, x: f64) -> Option<RobotPose> {
    pose_on(k, theta, grounded_link(phi), phi, x)
}

/// The measured pose as rdbd reports it: joint angles `theta` rolled to `psi`
/// (`State.psi`) in frame c of the link rdbd measured ψ in, the one grounded
/// at the reference angle `phi_ref` ([`psi_link`]). ψ and φ_ref may fall in
/// different links: the link must be the one ψ belongs to, or the CG is drawn
/// beside the contact.
pub fn measured_pose(
    k: &Kinematics,
    theta: &[f64; 3],
    psi: f64,
    phi_ref: f64,
    x: f64,
) -> Option<RobotPose> {
    pose_on(k, theta, psi_link(phi_ref), psi, x)
}

/// Draws the robot at joint angles `theta` with frame c of link `base` turned
/// by −`phi`, its contact with the ground at `(x, 0)`. None when an angle is
/// not finite (no measurement) or `base` is not a link.
pub fn pose_on(
    k: &Kinematics,
    theta: &[f64; 3],
    base: usize,
    phi: f64,
    x: f64,
) -> Option<RobotPose> {
    if !(theta.iter().all(|t| t.is_finite()) && phi.is_finite() && x.is_finite()) || base > 3 {
        return None;
    }
    let g = base;
    let r = k.rolling_radius();
    let frames = k.frames(theta);
    let c_from_0 = k.c_from_link(g) * rigid_inverse(&frames[g]);
    let contact_c = k.rim_contact(theta, g, phi, CONTACT_TOL_MM).point();
    // Frame c turned by −φ, the contact point moved to (x, 0).
    let (s, c) = phi.sin_cos();
    let world = |p: Vector2<f64>| {
        let d = p - contact_c;
        Vector2::new(x + d.x * c + d.y * s, -d.x * s + d.y * c)
    };
    let chain = k.chain_points(theta).map(|p| world(apply(&c_from_0, p)));
    let arcs = k.rim_arcs(theta, g);
    let links = [0, 1, 2, 3].map(|i| {
        let (a, b) = rim_span(i);
        let n = ((b - a) / ARC_STEP).ceil().max(1.0) as usize;
        let arc = arcs[i];
        let mut outline: Vec<Vector2<f64>> = (0..=n)
            .map(|j| {
                let dir = a + (b - a) * j as f64 / n as f64 - FRAC_PI_2 + arc.rotation;
                world(arc.centre + Vector2::new(dir.cos(), dir.sin()) * r)
            })
            .collect();
        // The chord back: links 0 and 3 through their foot's attachment.
        match i {
            0 => outline.push(chain[1]),
            3 => outline.push(chain[5]),
            _ => {}
        }
        outline.push(outline[0]);
        outline
    });
    let offset = k.cg_offset(theta, g);
    Some(RobotPose {
        theta: *theta,
        phi,
        grounded: g,
        links,
        feet: [[chain[1], chain[0]], [chain[5], chain[6]]],
        joints: [chain[2], chain[3], chain[4]],
        centre: world(Vector2::zeros()),
        cg: world(offset.r),
        contact: world(contact_c),
        offset,
    })
}

/// How far to the right of the measured robot every picture of it (the
/// scene channel, rdb-mon's panel, `rdb-traj scene`) puts the reference
/// pose, mm.
pub const REFERENCE_OFFSET_MM: f64 = 250.0;

/// Spacing of the ground's tick marks in every picture, mm.
pub const GROUND_TICK_MM: f64 = 50.0;

/// Where the ground's tick marks are, between `from` and `to` (mm), `spacing`
/// apart, for a robot of rolling radius `r` rolled to `phi` and drawn with its
/// contact in one place: the ground moves back by the arc length rolled, R·φ.
pub fn ground_ticks(r: f64, phi: f64, from: f64, to: f64, spacing: f64) -> Vec<f64> {
    if !(phi.is_finite() && spacing > 0.0 && from <= to) {
        return Vec::new();
    }
    let shift = (r * phi).rem_euclid(spacing);
    let first = ((from + shift) / spacing).ceil() as i64;
    let last = ((to + shift) / spacing).floor() as i64;
    (first..=last).map(|i| i as f64 * spacing - shift).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::rim_candidates;
    use crate::Robot;
    use proptest::prelude::*;
    use std::f64::consts::TAU;

    fn kin() -> Kinematics {
        Kinematics::new(&Robot::default_rdb())
    }

    fn nominal() -> [f64; 3] {
        [120f64.to_radians(); 3]
    }

    fn close(a: Vector2<f64>, b: Vector2<f64>, tol: f64) -> bool {
        (a - b).norm() <= tol
    }

    #[test]
    fn the_closed_ring_stands_on_its_feet_on_one_circle() {
        let k = kin();
        let r = Robot::default_rdb().rolling_radius();
        let p = pose(&k, &nominal(), 0.0, 10.0).unwrap();
        assert_eq!(p.grounded, 0);
        assert!(
            close(p.contact, Vector2::new(10.0, 0.0), 1e-9),
            "{}",
            p.contact
        );
        assert!(close(p.centre, Vector2::new(10.0, r), 1e-9), "{}", p.centre);
        // Every arc point and every joint on the rolling circle.
        for (i, outline) in p.links.iter().enumerate() {
            let (a, b) = rim_span(i);
            let n = ((b - a) / ARC_STEP).ceil() as usize;
            for q in &outline[..=n] {
                assert!(((q - p.centre).norm() - r).abs() < 1e-9, "link {i}: {q}");
            }
            assert_eq!(outline.first(), outline.last(), "link {i} is closed");
        }
        for j in p.joints {
            assert!(((j - p.centre).norm() - r).abs() < 1e-9, "{j}");
        }
        // Joint 2 at the top (φ = 180°), the feet hanging to the ground.
        assert!(close(p.joints[1], Vector2::new(10.0, 2.0 * r), 1e-9));
        for foot in p.feet {
            assert!(foot[1].y.abs() < 1.0, "{:?}", foot);
        }
        // The nominal CG offset: L = 0.404 mm (docs/robot.md).
        assert!((p.offset_vector().norm() - 0.404).abs() < 5e-4);
    }

    #[test]
    fn rolling_half_a_turn_puts_joint_2_on_the_ground() {
        let p = pose(&kin(), &nominal(), 180f64.to_radians(), 0.0).unwrap();
        assert!(
            close(p.joints[1], Vector2::zeros(), 1e-9),
            "{}",
            p.joints[1]
        );
        assert!(p.feet[0][1].y > 150.0, "the feet are up: {:?}", p.feet);
    }

    /// A state of 8mm_30dps (cycle 9999) where ψ (280.2°, measured in link
    /// 3's frame, φ_ref = 300.9°) falls in link 2's range: drawn on link 3
    /// as rdbd measured it, the CG hangs straight below link 3's rolling
    /// centre and the label is the state's ψ. Link 3's arc is not on the
    /// ground at 280°: the contact is link 2's arc or joint 3, beside it.
    #[test]
    fn the_measured_pose_rolls_the_frame_psi_was_measured_in() {
        let k = kin();
        let theta = [2.1240656996770992, 2.1956241990088667, 2.075196480621258];
        let phi_ref = 5.251695719250937;
        let psi = k.psi(&theta, phi_ref);
        assert!((psi - 4.890158798647901).abs() < 1e-9, "rdbd's ψ {psi}");
        assert_eq!(psi_link(phi_ref), 3);
        assert_eq!(
            grounded_link(psi),
            2,
            "ψ {}° is in another link",
            psi.to_degrees()
        );
        let p = measured_pose(&k, &theta, psi, phi_ref, 0.0).unwrap();
        assert_eq!(p.grounded, 3);
        assert_eq!(p.offset.angle, psi);
        assert_eq!(p.phi, psi);
        assert!(close(p.contact, Vector2::zeros(), 1e-9), "{}", p.contact);
        let v = p.offset_vector();
        assert!(
            v.x.abs() < 1e-9 && v.y < 0.0,
            "CG not below the centre: {v}"
        );
        // Link 3's frame turned by −ψ: its chord O₂→O₃ points along the
        // direction frame c gives it, turned by −ψ.
        let c = k.chain_points(&theta);
        let in_c = |q: Vector2<f64>| {
            let frames = k.frames(&theta);
            apply(&(k.c_from_link(3) * rigid_inverse(&frames[3])), q)
        };
        let want = in_c(c[5]) - in_c(c[4]);
        let got = p.links[3][p.links[3].len() - 2] - p.joints[2];
        let turn = (got.y.atan2(got.x) - want.y.atan2(want.x) + psi).rem_euclid(TAU);
        assert!(
            turn.min(TAU - turn) < 1e-9,
            "link 3 turned by {turn} rad too much"
        );
        // The old drawing, the link chosen by ψ, put the CG off that line.
        let wrong = pose(&k, &theta, psi, 0.0).unwrap();
        assert_eq!(wrong.grounded, 2);
        assert!(wrong.offset_vector().x.abs() > 0.1, "{}", wrong.cg);
    }

    #[test]
    fn no_measurement_draws_nothing() {
        let k = kin();
        assert!(pose(&k, &[f64::NAN, 2.0, 2.0], 0.0, 0.0).is_none());
        assert!(pose(&k, &nominal(), f64::INFINITY, 0.0).is_none());
        assert!(pose_on(&k, &nominal(), 4, 0.0, 0.0).is_none());
        assert!(measured_pose(&k, &nominal(), f64::NAN, 1.0, 0.0).is_none());
    }

    #[test]
    fn ground_ticks_slide_back_by_the_arc_rolled() {
        assert_eq!(
            ground_ticks(100.0, 0.0, -100.0, 100.0, 50.0),
            [-100.0, -50.0, 0.0, 50.0, 100.0]
        );
        // Rolled 0.1 rad: 10 mm; the marks moved back by 10 mm.
        let t = ground_ticks(100.0, 0.1, -100.0, 100.0, 50.0);
        let want = [-60.0, -10.0, 40.0, 90.0];
        assert_eq!(t.len(), want.len(), "{t:?}");
        for (a, b) in t.iter().zip(want) {
            assert!((a - b).abs() < 1e-9, "{t:?}");
        }
        assert!(ground_ticks(100.0, f64::NAN, 0.0, 1.0, 1.0).is_empty());
    }

    proptest! {
        #[test]
        fn outlines_follow_the_kinematics(
            t1 in 1.6f64..2.6, t2 in 1.6f64..2.6, t3 in 1.6f64..2.6,
            phi in 0.0f64..std::f64::consts::TAU, x in -500.0f64..500.0
        ) {
            let k = kin();
            let robot = Robot::default_rdb();
            let theta = [t1, t2, t3];
            let p = pose(&k, &theta, phi, x).unwrap();
            let r = k.rolling_radius();
            // Rigid: the links keep their lengths (Table 1) and the feet theirs.
            let chain = k.chain_points(&theta);
            for (i, (a, b)) in [(1usize, 2usize), (2, 3), (3, 4), (4, 5)].into_iter().enumerate() {
                let world = match i {
                    0 => (p.links[0][p.links[0].len() - 2], p.joints[0]),
                    1 => (p.joints[0], p.joints[1]),
                    2 => (p.joints[1], p.joints[2]),
                    _ => (p.joints[2], p.links[3][p.links[3].len() - 2]),
                };
                prop_assert!(((world.0 - world.1).norm() - (chain[b] - chain[a]).norm()).abs() < 1e-9);
                prop_assert!(((world.0 - world.1).norm() - robot.links[i].a).abs() < 1e-9);
            }
            for foot in p.feet {
                prop_assert!(((foot[1] - foot[0]).norm() - robot.foot_length).abs() < 1e-9);
            }
            // Each link's arc runs from the joint (or foot) before it to the one after.
            prop_assert!(close(p.links[1][0], p.joints[0], 1e-9));
            prop_assert!(close(p.links[2][0], p.joints[1], 1e-9));
            prop_assert!(close(p.links[3][0], p.joints[2], 1e-9));
            prop_assert!(close(p.links[0][p.links[0].len() - 3], p.joints[0], 1e-9));
            // The grounded link's arc is a circle of radius R about the centre.
            let (a, b) = rim_span(p.grounded);
            let n = ((b - a) / ARC_STEP).ceil() as usize;
            for q in &p.links[p.grounded][..=n] {
                prop_assert!(((q - p.centre).norm() - r).abs() < 1e-9);
            }
            // Standing on the ground: the contact at (x, 0), no arc that can touch it below.
            prop_assert!(close(p.contact, Vector2::new(x, 0.0), 1e-9));
            for g in rim_candidates(p.grounded) {
                let (a, b) = rim_span(g);
                let n = ((b - a) / ARC_STEP).ceil() as usize;
                for q in &p.links[g][..=n] {
                    prop_assert!(q.y >= -1e-6, "link {} dips below the ground: {}", g, q);
                }
            }
            // The CG sits L from the rolling centre, as eq. (2) says, and
            // where the links' masses put it.
            prop_assert!(((p.offset_vector().norm()) - k.cg_offset_at(&theta, phi).length).abs() < 1e-9);
            let cg0 = k.cg_frame0(&theta);
            let j1 = chain[2];
            prop_assert!(((p.cg - p.joints[0]).norm() - (cg0 - j1).norm()).abs() < 1e-9);
        }

        #[test]
        fn at_psi_the_cg_is_straight_above_the_contact(
            t1 in 1.9f64..2.3, t2 in 1.9f64..2.3, t3 in 1.9f64..2.3, start in 0usize..4
        ) {
            let k = kin();
            let theta = [t1, t2, t3];
            // ψ is measured in the grounded link's frame, which ψ chooses.
            let mut g = start;
            for _ in 0..4 {
                g = grounded_link(k.cg_offset(&theta, g).angle);
            }
            let psi = k.cg_offset(&theta, g).angle;
            prop_assume!(grounded_link(psi) == g);
            let p = pose(&k, &theta, psi, 0.0).unwrap();
            // Rolling on the grounded link's arc, the centre is above the contact.
            prop_assume!((p.centre.x - p.contact.x).abs() < 1e-9);
            prop_assert!((p.cg.x - p.contact.x).abs() < 1e-9, "{} vs {}", p.cg, p.contact);
            prop_assert!(p.cg.y > 0.0);
        }
    }
}
