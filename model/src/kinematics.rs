//! Planar kinematics of the RDB: the CG in the rolling-circle frame (eq. 1), the
//! CG offset length L (eq. 2) and angle ψ (eq. 3), and the foot interference
//! measure u_ij (eqs 8-9). Frames as docs/robot.md reads the paper:
//! `T(θ, a) = Rot_z(θ)·Trans_x(a)`, frame i at the distal end of link i. All
//! angles in radians, lengths in mm.

use crate::robot::Robot;
use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Planar DH transform `Rot_z(θ)·Trans_x(a)` in homogeneous 3x3 form.
pub fn dh(theta: f64, a: f64) -> Matrix3<f64> {
    let (s, c) = theta.sin_cos();
    Matrix3::new(c, -s, a * c, s, c, a * s, 0.0, 0.0, 1.0)
}

/// Pure translation in homogeneous form.
fn trans(x: f64, y: f64) -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, x, 0.0, 1.0, y, 0.0, 0.0, 1.0)
}

/// Inverse of a rigid planar transform: Rᵀ and −Rᵀt, no general 3x3 solve.
fn rigid_inverse(t: &Matrix3<f64>) -> Matrix3<f64> {
    let (c, s, x, y) = (t[(0, 0)], t[(1, 0)], t[(0, 2)], t[(1, 2)]);
    Matrix3::new(c, s, -(c * x + s * y), -s, c, s * x - c * y, 0.0, 0.0, 1.0)
}

fn apply(t: &Matrix3<f64>, p: Vector2<f64>) -> Vector2<f64> {
    let h = t * Vector3::new(p.x, p.y, 1.0);
    Vector2::new(h.x, h.y)
}

fn rotate(t: &Matrix3<f64>, v: Vector2<f64>) -> Vector2<f64> {
    t.fixed_view::<2, 2>(0, 0) * v
}

/// ẑ × v.
fn perp(v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w > PI {
        w - TAU
    } else {
        w
    }
}

/// The grounded link for rolling angle φ (the case split of eq. 1): link 0 on
/// [0°, 60°), link 1 on [60°, 180°), link 2 on [180°, 300°), link 3 on [300°, 360°].
/// φ outside [0°, 360°] is taken modulo one revolution.
pub fn grounded_link(phi: f64) -> usize {
    let p = if (0.0..=TAU).contains(&phi) {
        phi
    } else {
        phi.rem_euclid(TAU)
    };
    match p {
        p if p < 60f64.to_radians() => 0,
        p if p < 180f64.to_radians() => 1,
        p if p < 300f64.to_radians() => 2,
        _ => 3,
    }
}

/// The link in whose frame c rdbd measures ψ (`State.psi`): the one grounded
/// at the reference rolling angle φ_ref, link 0 while there is none (NaN).
/// [`Kinematics::psi`] and the measured scene both use it, so the picture
/// rolls the frame ψ was measured in.
pub fn psi_link(phi_ref: f64) -> usize {
    if phi_ref.is_nan() {
        0
    } else {
        grounded_link(phi_ref)
    }
}

/// Unit vector along which the CG lies, in frame c, when ψ = φ: the CG sits at
/// `L·(sin ψ, −cos ψ)` (eq. 3 inverted).
pub fn cg_direction(phi: f64) -> Vector2<f64> {
    let (s, c) = phi.sin_cos();
    Vector2::new(s, -c)
}

/// CG offset of the robot in the frame c of the grounded link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CgOffset {
    /// ᶜr: CG position in frame c, mm.
    pub r: Vector2<f64>,
    /// L, eq. (2), mm.
    pub length: f64,
    /// ψ, eq. (3), rad, in [0, 2π).
    pub angle: f64,
}

impl CgOffset {
    fn from_r(r: Vector2<f64>) -> CgOffset {
        CgOffset {
            r,
            length: r.norm(),
            angle: (r.y.atan2(r.x) + FRAC_PI_2).rem_euclid(TAU),
        }
    }
}

/// Positions of the chain's named points in frame 0 (mm): the foot edges and the
/// joint origins, in chain order O₋₂, O₋₁, O₀, O₁, O₂, O₃, O₄.
pub type ChainPoints = [Vector2<f64>; 7];

/// Kinematics of one robot, with the constant transforms precomputed.
#[derive(Debug, Clone)]
pub struct Kinematics {
    a: [f64; 4],
    mass: [f64; 4],
    cg: [Vector2<f64>; 4],
    total_mass: f64,
    foot_length: f64,
    /// How far each foot's contact face sits back from its link end along the
    /// link, so that the closed ring shows `closed_ring_gap` between the faces.
    foot_setback: f64,
    /// ᶜT_g = ᶜT₀ · ⁰T_g(θ_nom), g = 0..3.
    c_from_link: [Matrix3<f64>; 4],
    theta_nom: f64,
}

impl Kinematics {
    pub fn new(robot: &Robot) -> Kinematics {
        let r = robot.rolling_radius();
        let c_t_0 = trans(r * (-PI / 6.0).cos(), r * (-PI / 6.0).sin());
        let mut k = Kinematics {
            a: robot.links.map(|l| l.a),
            mass: robot.links.map(|l| l.mass),
            cg: robot.links.map(|l| Vector2::new(l.cg[0], l.cg[1])),
            total_mass: robot.total_mass(),
            foot_length: robot.foot_length,
            foot_setback: 0.0,
            c_from_link: [c_t_0; 4],
            theta_nom: robot.theta_nom,
        };
        let nominal = k.frames(&robot.nominal_joints());
        for g in 0..4 {
            k.c_from_link[g] = c_t_0 * nominal[g];
        }
        // In the closed ring O₃ lies `overlap` past O₋₁ along x₀ (1 mm with the
        // rounded Table 1); set both faces back so that the gap is as described.
        let overlap = k.nominal_foot_overlap();
        k.foot_setback = (robot.closed_ring_gap + overlap) / 2.0;
        k
    }

    /// ⁰T_i for i = 0..3 (⁰T₀ is the identity).
    pub fn frames(&self, theta: &[f64; 3]) -> [Matrix3<f64>; 4] {
        let t1 = dh(theta[0], self.a[1]);
        let t2 = t1 * dh(theta[1], self.a[2]);
        let t3 = t2 * dh(theta[2], self.a[3]);
        [Matrix3::identity(), t1, t2, t3]
    }

    /// The frame c of link g: where the rolling centre sits, fixed to link g,
    /// when the joints are nominal.
    pub fn c_from_link(&self, g: usize) -> &Matrix3<f64> {
        &self.c_from_link[g]
    }

    /// Each link's CG in frame 0.
    fn link_cgs_frame0(&self, frames: &[Matrix3<f64>; 4]) -> [Vector2<f64>; 4] {
        [0, 1, 2, 3].map(|i| apply(&frames[i], self.cg[i]))
    }

    /// The robot's CG in frame 0 (the bracket of eq. 1's first case, over m_t).
    pub fn cg_frame0(&self, theta: &[f64; 3]) -> Vector2<f64> {
        self.cg_of_frames(&self.frames(theta))
    }

    fn cg_of_frames(&self, frames: &[Matrix3<f64>; 4]) -> Vector2<f64> {
        let cgs = self.link_cgs_frame0(frames);
        (0..4).map(|i| cgs[i] * self.mass[i]).sum::<Vector2<f64>>() / self.total_mass
    }

    /// Eq. (1) for grounded link g, then eqs (2)-(3).
    pub fn cg_offset(&self, theta: &[f64; 3], g: usize) -> CgOffset {
        let frames = self.frames(theta);
        let r0 = self.cg_of_frames(&frames);
        CgOffset::from_r(apply(
            &(self.c_from_link[g] * rigid_inverse(&frames[g])),
            r0,
        ))
    }

    /// [`Self::cg_offset`] with the grounded link chosen by the rolling angle φ.
    pub fn cg_offset_at(&self, theta: &[f64; 3], phi: f64) -> CgOffset {
        self.cg_offset(theta, grounded_link(phi))
    }

    /// ψ as rdbd reports it: the CG angle (eq. 3) in frame c of
    /// [`psi_link`]`(phi_ref)`.
    pub fn psi(&self, theta: &[f64; 3], phi_ref: f64) -> f64 {
        self.cg_offset(theta, psi_link(phi_ref)).angle
    }

    /// ᶜr and its Jacobian ∂ᶜr/∂θ (2×3) for grounded link g.
    ///
    /// With link g held fixed, turning joint j (at O_{j−1}) by dθ swings the links
    /// distal to it (i ≥ j) by +dθ when j > g, and the proximal ones (i < j) by
    /// −dθ when j ≤ g; each swung mass moves by ẑ × (p − O_{j−1})·dθ.
    pub fn cg_jacobian(&self, theta: &[f64; 3], g: usize) -> (Vector2<f64>, Matrix2x3<f64>) {
        let frames = self.frames(theta);
        let cgs = self.link_cgs_frame0(&frames);
        let r0 = (0..4).map(|i| cgs[i] * self.mass[i]).sum::<Vector2<f64>>() / self.total_mass;
        let mut jac0 = Matrix2x3::zeros();
        for j in 1..=3 {
            let pivot = frames[j - 1].fixed_view::<2, 1>(0, 2).into_owned();
            let (links, sign) = if j > g { (j..4, 1.0) } else { (0..j, -1.0) };
            let moment: Vector2<f64> = links.map(|i| (cgs[i] - pivot) * self.mass[i]).sum();
            jac0.set_column(j - 1, &(perp(moment) * (sign / self.total_mass)));
        }
        let c_from_0 = self.c_from_link[g] * rigid_inverse(&frames[g]);
        let r = apply(&c_from_0, r0);
        let jac = c_from_0.fixed_view::<2, 2>(0, 0) * jac0;
        (r, jac)
    }

    fn nominal_foot_overlap(&self) -> f64 {
        let p = self.chain_points(&[self.theta_nom; 3]);
        (p[5] - p[1]).x
    }

    /// O₋₂, O₋₁, O₀, O₁, O₂, O₃, O₄ in frame 0 (mm), as Table 1 places them:
    /// the feet on their links' centre lines.
    pub fn chain_points(&self, theta: &[f64; 3]) -> ChainPoints {
        let f = self.frames(theta);
        let origin = |t: &Matrix3<f64>| Vector2::new(t[(0, 2)], t[(1, 2)]);
        let o_m1 = Vector2::new(-self.a[0], 0.0);
        let down0 = Vector2::new(0.0, -self.foot_length);
        let x3 = rotate(&f[3], Vector2::x());
        let o3 = origin(&f[3]);
        // Feet stand perpendicular to their end links, outward (³T₄ = T(−90°, 48)).
        let o4 = o3 - perp(x3) * self.foot_length;
        [
            o_m1 + down0,
            o_m1,
            origin(&f[0]),
            origin(&f[1]),
            origin(&f[2]),
            o3,
            o4,
        ]
    }

    /// [`Self::chain_points`] with the feet's contact faces (O₋₂O₋₁ and O₃O₄)
    /// set back to where the foot geometry puts them: the edges of eqs (8)-(9).
    pub fn foot_edges(&self, theta: &[f64; 3]) -> ChainPoints {
        let mut p = self.chain_points(theta);
        let x3 = rotate(&self.frames(theta)[3], Vector2::x());
        let x0 = Vector2::x();
        p[0] += x0 * self.foot_setback;
        p[1] += x0 * self.foot_setback;
        p[5] -= x3 * self.foot_setback;
        p[6] -= x3 * self.foot_setback;
        p
    }

    /// u_ij of eq. (9) for (i, j) = (−1, 3), (−1, 4), (−2, 3), (−2, 4); positive
    /// means the feet collide (eq. 10 wants all ≤ 0). With gradients ∂u/∂θ when
    /// asked (the measure is piecewise smooth: the gradient of the active case).
    pub fn foot_interference(
        &self,
        theta: &[f64; 3],
        mut grad: Option<&mut [[f64; 3]; 4]>,
    ) -> [f64; 4] {
        let p = self.foot_edges(theta);
        let f = self.frames(theta);
        let x0 = Vector2::x();
        let x3 = rotate(&f[3], Vector2::x());
        let pairs = [(1, 5), (1, 6), (0, 5), (0, 6)];
        let mut u = [0.0; 4];
        for (k, &(i, j)) in pairs.iter().enumerate() {
            let d = p[j] - p[i];
            let (s0, s3) = (x0.dot(&d), x3.dot(&d));
            let (w0, w3) = if s3 >= 0.0 {
                (1.0, 0.0)
            } else if s0 >= 0.0 {
                (0.0, 1.0)
            } else {
                (1.0, 1.0)
            };
            u[k] = w0 * s0 + w3 * s3;
            if let Some(g) = grad.as_deref_mut() {
                for jt in 1..=3 {
                    let pivot = Vector2::new(f[jt - 1][(0, 2)], f[jt - 1][(1, 2)]);
                    // Foot two swings with every joint; foot one is fixed in frame 0.
                    let dd = perp(p[j] - pivot);
                    let ds0 = x0.dot(&dd);
                    let ds3 = perp(x3).dot(&d) + x3.dot(&dd);
                    g[k][jt - 1] = w0 * ds0 + w3 * ds3;
                }
            }
        }
        u
    }

    /// Total mass m_t, g.
    pub fn total_mass(&self) -> f64 {
        self.total_mass
    }

    /// Where each link's rim arc sits, in frame c of link `base`, for the
    /// actual joint angles: link g's rim is the arc of radius R about the
    /// origin of *its own* frame c (`ᶜT_g`, fixed to link g), spanning the
    /// rolling angles [`rim_span`]`(g)`. With the joints nominal every centre is
    /// the origin and every rotation 0 (one circle); otherwise adjacent arcs
    /// still meet at their common joint, at an angle (a corner).
    pub fn rim_arcs(&self, theta: &[f64; 3], base: usize) -> [RimArc; 4] {
        let frames = self.frames(theta);
        let base_from_0 = self.c_from_link[base] * rigid_inverse(&frames[base]);
        [0, 1, 2, 3].map(|g| {
            let link_from_c = rigid_inverse(&self.c_from_link[g]);
            let m = base_from_0 * frames[g] * link_from_c;
            RimArc {
                centre: Vector2::new(m[(0, 2)], m[(1, 2)]),
                rotation: m[(1, 0)].atan2(m[(0, 0)]),
            }
        })
    }

    /// The rim's contact with level ground when frame c of link `base` is at
    /// rolling angle `phi` (turned by −φ in the world): the lowest point over
    /// the arcs of [`Self::rim_arcs`] of `base` and its neighbours across a
    /// joint ([`rim_candidates`]), the lowest point of each arc being
    /// its bottom (direction φ − 90°) when that lies on the arc, else its
    /// nearer end. The end of an arc is a joint (or the feet at 0°/360°): when
    /// it is lowest the robot stands on that corner. Ties within `tol` mm
    /// prefer `base`'s arc, then any arc's interior, then the corner.
    pub fn rim_contact(&self, theta: &[f64; 3], base: usize, phi: f64, tol: f64) -> RimContact {
        let arcs = self.rim_arcs(theta, base);
        let r = self.rolling_radius();
        let (s, c) = phi.sin_cos();
        let height = |q: Vector2<f64>| -q.x * s + q.y * c;
        let mut best: [(f64, Vector2<f64>, bool); 4] =
            [(f64::INFINITY, Vector2::zeros(), false); 4];
        for g in rim_candidates(base) {
            let arc = &arcs[g];
            let (a, b) = rim_span(g);
            let phi_g = phi - arc.rotation;
            let mid = 0.5 * (a + b);
            let d = wrap_pi(phi_g - mid);
            let half = 0.5 * (b - a);
            let (dir, interior) = if d.abs() <= half {
                (phi - FRAC_PI_2, true)
            } else if d > 0.0 {
                (b - FRAC_PI_2 + arc.rotation, false)
            } else {
                (a - FRAC_PI_2 + arc.rotation, false)
            };
            let q = arc.centre + Vector2::new(dir.cos(), dir.sin()) * r;
            best[g] = (height(q), q, interior);
        }
        let best = best;
        let lowest = best.iter().map(|b| b.0).fold(f64::INFINITY, f64::min);
        let near = |g: usize| best[g].0 <= lowest + tol;
        if near(base) && best[base].2 {
            return RimContact::Arc {
                link: base,
                point: best[base].1,
            };
        }
        if let Some(g) = (0..4).find(|&g| near(g) && best[g].2) {
            return RimContact::Arc {
                link: g,
                point: best[g].1,
            };
        }
        let g = if near(base) {
            base
        } else {
            (0..4).find(|&g| near(g)).unwrap_or(base)
        };
        RimContact::Corner {
            link: g,
            point: best[g].1,
        }
    }

    /// R: the circumradius of the nominal joint triangle, mm (the same as
    /// [`Robot::rolling_radius`]).
    pub fn rolling_radius(&self) -> f64 {
        let c = self.c_from_link[0];
        Vector2::new(c[(0, 2)], c[(1, 2)]).norm()
    }
}

/// The links whose rim arcs can touch the ground while link `base`'s frame c
/// measures φ: `base` and its neighbours across a joint. The ring is open at
/// the feet (between links 0 and 3): the robot stands on its feet there,
/// which the rim model does not cover, so link 0's and link 3's arcs end in
/// corners of their own and never hand over to each other.
pub fn rim_candidates(base: usize) -> impl Iterator<Item = usize> {
    (base.saturating_sub(1)..=(base + 1).min(3)).filter(|&g| g < 4)
}

/// The rolling angles over which link g's rim arc is the one on the ground
/// when the joints are nominal (eq. 1's case split): [0°, 60°], [60°, 180°],
/// [180°, 300°], [300°, 360°].
pub fn rim_span(g: usize) -> (f64, f64) {
    let (a, b) = match g {
        0 => (0.0, 60.0),
        1 => (60.0, 180.0),
        2 => (180.0, 300.0),
        _ => (300.0, 360.0),
    };
    (f64::to_radians(a), f64::to_radians(b))
}

/// Link g's rim arc in frame c of a base link (see [`Kinematics::rim_arcs`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RimArc {
    /// Centre of the arc (origin of link g's frame c), mm.
    pub centre: Vector2<f64>,
    /// Rotation of link g's frame c relative to the base's, rad: a direction
    /// β in link g's frame c is β + rotation in the base's. Link g's own
    /// rolling angle is φ_base − rotation.
    pub rotation: f64,
}

/// Where the rim touches the ground ([`Kinematics::rim_contact`]); points in
/// the base link's frame c, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RimContact {
    /// Rolling on link `link`'s arc, touching at `point`.
    Arc {
        /// The link whose arc is down.
        link: usize,
        /// Contact point.
        point: Vector2<f64>,
    },
    /// Standing on the end of link `link`'s arc: a joint (or a foot) corner.
    Corner {
        /// A link the corner belongs to.
        link: usize,
        /// The corner.
        point: Vector2<f64>,
    },
}

impl RimContact {
    /// The contact point in the base link's frame c, mm.
    pub fn point(&self) -> Vector2<f64> {
        match *self {
            RimContact::Arc { point, .. } | RimContact::Corner { point, .. } => point,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn kin() -> Kinematics {
        Kinematics::new(&Robot::default_rdb())
    }

    fn nominal() -> [f64; 3] {
        [120f64.to_radians(); 3]
    }

    #[test]
    fn rigid_inverse_inverts() {
        let t = dh(0.7, 84.0) * dh(-2.1, 167.0) * trans(3.0, -5.0);
        let i = rigid_inverse(&t) * t;
        assert!((i - Matrix3::identity()).norm() < 1e-12);
    }

    #[test]
    fn nominal_cg_matches_table_1_reading() {
        // docs/robot.md: CG in frame c = (0.005, −0.404) mm, L = 0.404, ψ = 0.75°.
        let k = kin();
        for g in 0..4 {
            let cg = k.cg_offset(&nominal(), g);
            assert!((cg.r.x - 0.005).abs() < 5e-4, "g={g} {:?}", cg.r);
            assert!((cg.r.y + 0.404).abs() < 5e-4, "g={g} {:?}", cg.r);
            assert!((cg.length - 0.404).abs() < 5e-4);
            assert!(
                (cg.angle.to_degrees() - 0.75).abs() < 0.01,
                "{}",
                cg.angle.to_degrees()
            );
        }
    }

    #[test]
    fn nominal_ring_is_the_equilateral_triangle_on_the_rolling_circle() {
        let k = kin();
        let r = Robot::default_rdb().rolling_radius();
        let f = k.frames(&nominal());
        for (g, phi_deg) in [(0usize, 60.0f64), (1, 180.0), (2, 300.0)] {
            // Joint g+1 (frame g's origin) lies on the rim at φ − 90° in frame c.
            let o = apply(&k.c_from_link[0], Vector2::new(f[g][(0, 2)], f[g][(1, 2)]));
            let dir = (phi_deg - 90.0).to_radians();
            assert!(
                (o - Vector2::new(r * dir.cos(), r * dir.sin())).norm() < 1e-9,
                "joint {}",
                g + 1
            );
        }
    }

    /// docs/robot.md, "Rolling radius": Table 1's feet (48 mm, on the middle
    /// of the ring's third side) reach the circle through the joints, so the
    /// rim is that circle (96.42 mm), not the 108.9 mm the paper's speeds imply.
    #[test]
    fn the_soles_stand_on_the_rolling_circle() {
        let k = kin();
        let r = Robot::default_rdb().rolling_radius();
        let p = k.chain_points(&nominal());
        for (name, sole) in [("O₋₂", p[0]), ("O₄", p[6])] {
            let from_centre = apply(&k.c_from_link[0], sole).norm();
            assert!(
                (from_centre - r).abs() < 0.3,
                "{name}: {from_centre} mm vs R = {r}"
            );
            assert!((from_centre - 96.2).abs() < 0.05, "{name}: {from_centre}");
        }
    }

    #[test]
    fn literal_table_1_feet_overlap_by_one_millimetre() {
        // With zero gap configured the setback is 0.5 mm per face; the raw ring
        // (Table 1 as printed) has O₃ 1 mm past O₋₁ and u_ij = +1 for all pairs.
        let mut robot = Robot::default_rdb();
        robot.closed_ring_gap = -1.0; // faces exactly where Table 1 puts them
        let k = Kinematics::new(&robot);
        let u = k.foot_interference(&nominal(), None);
        for v in u {
            assert!((v - 1.0).abs() < 1e-9, "{u:?}");
        }
    }

    #[test]
    fn configured_gap_separates_the_feet() {
        let k = kin();
        let gap = Robot::default_rdb().closed_ring_gap;
        // Both projections are −gap, so eq. (9) takes their sum.
        let u = k.foot_interference(&nominal(), None);
        for v in u {
            assert!((v + 2.0 * gap).abs() < 1e-9, "{u:?}");
        }
    }

    #[test]
    fn cg_is_continuous_across_every_grounded_link_switch_at_nominal() {
        let k = kin();
        for (before, after) in [(0, 1), (1, 2), (2, 3)] {
            let a = k.cg_offset(&nominal(), before).r;
            let b = k.cg_offset(&nominal(), after).r;
            assert!((a - b).norm() < 1e-9, "{before}->{after}: {a:?} vs {b:?}");
        }
        // And through φ itself: just below and at each φ_crit.
        for crit in [60.0f64, 180.0, 300.0] {
            let lo = k.cg_offset_at(&nominal(), (crit - 1e-9).to_radians());
            let hi = k.cg_offset_at(&nominal(), crit.to_radians());
            assert!((lo.r - hi.r).norm() < 1e-9);
        }
    }

    #[test]
    fn grounded_link_follows_eq_1() {
        for (deg, g) in [
            (0.0, 0),
            (59.9, 0),
            (60.0, 1),
            (179.9, 1),
            (180.0, 2),
            (299.9, 2),
            (300.0, 3),
            (360.0, 3),
        ] {
            assert_eq!(grounded_link(f64::to_radians(deg)), g, "{deg}");
        }
    }

    /// Independent forward kinematics: walk the chain with plain trigonometry,
    /// starting from grounded link g, and place each link's CG directly.
    fn independent_cg(k: &Kinematics, theta: &[f64; 3], g: usize) -> Vector2<f64> {
        // Link i's direction in frame 0 and its distal end, from plain angles.
        let mut dir = [0.0; 4];
        let mut end = [Vector2::zeros(); 4];
        for i in 1..4 {
            dir[i] = dir[i - 1] + theta[i - 1];
            end[i] = end[i - 1] + Vector2::new(dir[i].cos(), dir[i].sin()) * k.a[i];
        }
        let cg0: Vector2<f64> = (0..4)
            .map(|i| {
                let (s, c) = dir[i].sin_cos();
                let b = k.cg[i];
                (end[i] + Vector2::new(c * b.x - s * b.y, s * b.x + c * b.y)) * k.mass[i]
            })
            .sum::<Vector2<f64>>()
            / k.total_mass;
        // Express in frame g, then in frame c of link g at nominal.
        let rel = cg0 - end[g];
        let (s, c) = dir[g].sin_cos();
        let in_g = Vector2::new(c * rel.x + s * rel.y, -s * rel.x + c * rel.y);
        let nom = 120f64.to_radians();
        let r = 167.0 / 3f64.sqrt();
        let mut gdir = 0.0;
        let mut gend = Vector2::zeros();
        for i in 1..=g {
            gdir += nom;
            gend += Vector2::new(f64::cos(gdir), f64::sin(gdir)) * k.a[i];
        }
        let (s, c) = f64::sin_cos(gdir);
        let c0 = Vector2::new(r * (-PI / 6.0).cos(), r * (-PI / 6.0).sin());
        c0 + gend + Vector2::new(c * in_g.x - s * in_g.y, s * in_g.x + c * in_g.y)
    }

    #[test]
    fn rim_is_one_circle_at_nominal() {
        let k = kin();
        let r = Robot::default_rdb().rolling_radius();
        assert!((k.rolling_radius() - r).abs() < 1e-9);
        for base in 0..4 {
            for arc in k.rim_arcs(&nominal(), base) {
                assert!(arc.centre.norm() < 1e-9 && arc.rotation.abs() < 1e-12);
            }
        }
        for deg in [10.0f64, 59.0, 61.0, 120.0, 179.0, 181.0, 250.0, 330.0] {
            let phi = deg.to_radians();
            let base = grounded_link(phi);
            match k.rim_contact(&nominal(), base, phi, 1e-9) {
                RimContact::Arc { link, point } => {
                    assert_eq!(link, base, "{deg}");
                    let d = phi - FRAC_PI_2;
                    assert!((point - Vector2::new(d.cos(), d.sin()) * r).norm() < 1e-9);
                }
                c => panic!("{deg}: {c:?}"),
            }
        }
    }

    #[test]
    fn bent_joint_makes_a_corner_then_the_next_arc_takes_over() {
        let k = kin();
        let r = k.rolling_radius();
        // Joint 2 (between links 1 and 2, at φ = 180°) off nominal by ±6°:
        // link 2's frame c turns by ρ = ±6° relative to link 1's. One sign
        // makes a convex corner at the joint, the other a notch.
        for dtheta in [6f64.to_radians(), -6f64.to_radians()] {
            let theta = [nominal()[0], nominal()[1] + dtheta, nominal()[2]];
            let arcs = k.rim_arcs(&theta, 1);
            let joint = Vector2::new(0.0, r); // φ = 180°: direction +90°
                                              // Both arcs end at the joint.
            let end1 = arcs[1].centre + Vector2::new(0.0, r);
            let a2 = FRAC_PI_2 + arcs[2].rotation;
            let end2 = arcs[2].centre + Vector2::new(a2.cos(), a2.sin()) * r;
            assert!((end1 - joint).norm() < 1e-9 && (end2 - joint).norm() < 1e-9);
            let rho = arcs[2].rotation;
            assert!((rho.abs() - dtheta.abs()).abs() < 1e-9, "{rho}");
            // Just past 180° on link 1's frame.
            let phi = 180.5f64.to_radians();
            let c = k.rim_contact(&theta, 1, phi, 1e-9);
            if rho > 0.0 {
                // Link 2's own rolling angle is φ − ρ < 180°: not yet down.
                assert!(matches!(c, RimContact::Corner { .. }), "{c:?}");
                assert!((c.point() - joint).norm() < 1e-9);
                // Until φ − ρ passes 180°.
                let later = 180f64.to_radians() + rho + 1e-3;
                let c2 = k.rim_contact(&theta, 1, later, 1e-9);
                assert!(matches!(c2, RimContact::Arc { link: 2, .. }), "{c2:?}");
            } else {
                // Concave: link 2's arc is already lower than the joint.
                assert!(matches!(c, RimContact::Arc { link: 2, .. }), "{c:?}");
            }
        }
    }

    proptest! {
        #[test]
        fn adjacent_rim_arcs_meet_at_their_joint(
            t1 in 1.5f64..2.7, t2 in 1.5f64..2.7, t3 in 1.5f64..2.7, base in 0usize..4
        ) {
            let k = kin();
            let theta = [t1, t2, t3];
            let r = k.rolling_radius();
            let arcs = k.rim_arcs(&theta, base);
            let end = |g: usize, upper: bool| {
                let (a, b) = rim_span(g);
                let d = if upper { b } else { a } - FRAC_PI_2 + arcs[g].rotation;
                arcs[g].centre + Vector2::new(d.cos(), d.sin()) * r
            };
            let f = k.frames(&theta);
            let base_from_0 = k.c_from_link[base] * f[base].try_inverse().unwrap();
            for g in 0..3 {
                prop_assert!((end(g, true) - end(g + 1, false)).norm() < 1e-9);
                // And that point is joint g+1 (frame g's origin).
                let o = apply(&base_from_0, Vector2::new(f[g][(0, 2)], f[g][(1, 2)]));
                prop_assert!((end(g, true) - o).norm() < 1e-9);
            }
            // The contact is never above any arc's lowest point.
            let phi = (t1 * 97.0).rem_euclid(TAU);
            let c = k.rim_contact(&theta, base, phi, 1e-9);
            let (s, co) = phi.sin_cos();
            let h = -c.point().x * s + c.point().y * co;
            for g in rim_candidates(base) {
                let arc = arcs[g];
                let (a, b) = rim_span(g);
                for i in 0..=60 {
                    let beta = a + (b - a) * f64::from(i) / 60.0 - FRAC_PI_2 + arc.rotation;
                    let q = arc.centre + Vector2::new(beta.cos(), beta.sin()) * r;
                    prop_assert!(h <= -q.x * s + q.y * co + 1e-9, "arc {} sample {}", g, i);
                }
            }
        }

        #[test]
        fn eq_1_agrees_with_independent_forward_kinematics(
            t1 in -3.0f64..3.0, t2 in -3.0f64..3.0, t3 in -3.0f64..3.0, g in 0usize..4
        ) {
            let k = kin();
            let theta = [t1, t2, t3];
            let a = k.cg_offset(&theta, g).r;
            let b = independent_cg(&k, &theta, g);
            prop_assert!((a - b).norm() < 1e-9, "{:?} vs {:?}", a, b);
        }

        #[test]
        fn cg_jacobian_matches_finite_differences(
            t1 in 0.5f64..3.0, t2 in 0.5f64..3.0, t3 in 0.5f64..3.0, g in 0usize..4
        ) {
            let k = kin();
            let theta = [t1, t2, t3];
            let (r, jac) = k.cg_jacobian(&theta, g);
            prop_assert!((r - k.cg_offset(&theta, g).r).norm() < 1e-12);
            for j in 0..3 {
                let h = 1e-6;
                let mut tp = theta; tp[j] += h;
                let mut tm = theta; tm[j] -= h;
                let fd = (k.cg_offset(&tp, g).r - k.cg_offset(&tm, g).r) / (2.0 * h);
                prop_assert!((fd - jac.column(j)).norm() < 1e-5, "joint {}: {:?} vs {:?}", j, fd, jac.column(j));
            }
        }

        #[test]
        fn foot_gradient_matches_finite_differences(
            t1 in 1.6f64..2.6, t2 in 1.6f64..2.6, t3 in 1.6f64..2.6
        ) {
            let k = kin();
            let theta = [t1, t2, t3];
            let mut g = [[0.0; 3]; 4];
            let u = k.foot_interference(&theta, Some(&mut g));
            for j in 0..3 {
                let h = 1e-7;
                let mut tp = theta; tp[j] += h;
                let mut tm = theta; tm[j] -= h;
                let (up, um) = (k.foot_interference(&tp, None), k.foot_interference(&tm, None));
                for p in 0..4 {
                    // Skip samples sitting on a case switch of eq. (9).
                    let smooth = (up[p] - u[p]).abs() < 1e-3 && (um[p] - u[p]).abs() < 1e-3;
                    let fd = (up[p] - um[p]) / (2.0 * h);
                    if smooth && ((up[p] - u[p]) - (u[p] - um[p])).abs() < 1e-9 {
                        prop_assert!((fd - g[p][j]).abs() < 1e-4, "pair {} joint {}: {} vs {}", p, j, fd, g[p][j]);
                    }
                }
            }
        }
    }
}
