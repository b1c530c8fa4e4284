//! The robot as the planar multibody it is: four rigid links in an open chain
//! (joints 1..3), each with its mass, CG (Table 1) and moment of inertia
//! ([`crate::inertia`]), on the ground through one link (the *base*): rolling
//! on its rim arc or pivoting on a rim corner, or held by a foot's magnet.
//!
//! Generalised coordinates `q = (φ, θ₁, θ₂, θ₃)`: the rolling angle of the
//! base's frame c (turned by −φ in the world) and the joint angles. Everything
//! is computed in the base's frame, SI units. With P the contact point and, for
//! each link i, `r_i` its CG, the velocity of the CG in the world (expressed
//! in the base frame) is linear in q̇:
//!
//! ```text
//! v_i = −φ̇·ẑ×(r_i − P) + Σ_j s_ij·θ̇_j·ẑ×(r_i − o_j)      ω_i = −φ̇ + Σ_j s_ij·θ̇_j
//! ```
//!
//! (o_j the pivot of joint j, s_ij = ±1 when joint j lies between the base and
//! link i, else 0). The equations of motion are Lagrange's in Kane's form,
//! `M(q)·q̈ = Q(q, q̇) + (motor, friction)`, with
//!
//! ```text
//! M_kl = Σ_i m_i·v_ik·v_il + I_i·w_ik·w_il
//! Q_k  = Σ_i m_i·v_ik·(g⃗ − a⁰_i)
//! a⁰_i = r̈_i − 2·φ̇·ẑ×ṙ_i − φ̇²·(r_i − C)
//! ```
//!
//! where v_ik, w_ik are the partial velocities (the coefficients above), g⃗ is
//! gravity in the base frame, ṙ_i and r̈_i the CG's velocity and acceleration
//! relative to the base at θ̈ = 0, and C the point about which the base frame
//! turns at constant φ̇: the arc's centre (rolling) or the corner (pivoting).
//! docs/simulator.md derives it; on a frozen shape it is the rolling disc with
//! an offset CG of the previous model.

use model::{Kinematics, Robot};
use nalgebra::{Matrix3, Vector2};

type V2 = Vector2<f64>;

/// ẑ × v.
pub(crate) fn perp(v: V2) -> V2 {
    V2::new(-v.y, v.x)
}

/// A planar rigid transform `p ↦ R(angle)·p + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iso {
    c: f64,
    s: f64,
    t: V2,
}

impl Iso {
    /// The identity.
    pub const IDENTITY: Iso = Iso {
        c: 1.0,
        s: 0.0,
        t: V2::new(0.0, 0.0),
    };

    /// The planar DH transform `Rot_z(θ)·Trans_x(a)`.
    pub fn dh(theta: f64, a: f64) -> Iso {
        let (s, c) = theta.sin_cos();
        Iso {
            c,
            s,
            t: V2::new(a * c, a * s),
        }
    }

    /// From a homogeneous 3×3 rigid transform, its translation scaled by
    /// `scale` (mm to m).
    pub fn from_matrix(m: &Matrix3<f64>, scale: f64) -> Iso {
        Iso {
            c: m[(0, 0)],
            s: m[(1, 0)],
            t: V2::new(m[(0, 2)], m[(1, 2)]) * scale,
        }
    }

    /// `self ∘ other`.
    pub fn then(&self, other: &Iso) -> Iso {
        Iso {
            c: self.c * other.c - self.s * other.s,
            s: self.s * other.c + self.c * other.s,
            t: self.apply(other.t),
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Iso {
        let t = -self.rotate_back(self.t);
        Iso {
            c: self.c,
            s: -self.s,
            t,
        }
    }

    /// Applies the transform to a point.
    pub fn apply(&self, p: V2) -> V2 {
        self.rotate(p) + self.t
    }

    fn rotate(&self, v: V2) -> V2 {
        V2::new(self.c * v.x - self.s * v.y, self.s * v.x + self.c * v.y)
    }

    fn rotate_back(&self, v: V2) -> V2 {
        V2::new(self.c * v.x + self.s * v.y, -self.s * v.x + self.c * v.y)
    }

    /// The origin of the transformed frame (its translation).
    pub fn origin(&self) -> V2 {
        self.t
    }
}

/// s_ij: how link `link` turns, relative to link `base`, when joint `joint`
/// (0-based: joint `joint + 1`, between links `joint` and `joint + 1`) turns
/// by +dθ: +1 if it lies beyond the joint away from the base, −1 if the base
/// is beyond the joint (the links before it swing back), 0 if link and base
/// are on the same side.
pub fn sign(base: usize, link: usize, joint: usize) -> f64 {
    let j = joint + 1;
    if j > base {
        if link >= j {
            1.0
        } else {
            0.0
        }
    } else if link < j {
        -1.0
    } else {
        0.0
    }
}

/// The link on the base's side of joint `joint` (0-based): its pivot is a
/// point of that link.
fn base_side(base: usize, joint: usize) -> usize {
    let j = joint + 1;
    if j > base {
        j - 1
    } else {
        j
    }
}

/// The constant mechanical description: masses, CGs, inertias, and the
/// transforms that place each link's frame c (SI units).
#[derive(Debug, Clone)]
pub struct Chain {
    /// DH lengths a_i, m.
    a: [f64; 4],
    /// m_i, kg.
    pub mass: [f64; 4],
    /// Each link's CG in its own frame i, m (Table 1).
    cg: [V2; 4],
    /// I_i about the link's CG, kg·m².
    pub inertia: [f64; 4],
    /// ᶜT_g: link g's frame into its frame c, m.
    c_from_link: [Iso; 4],
}

/// Where the chain is, in a base frame, SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// The base link.
    pub base: usize,
    /// CG of each link, m.
    pub r: [V2; 4],
    /// Pivot of each joint (joint j + 1 at index j), m.
    pub o: [V2; 3],
}

/// How the base touches the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Support {
    /// Rolling or pivoting: base frame c at rolling angle `phi`, turning at
    /// `phi_dot`, about the contact point `contact`; `centre` is the arc's
    /// centre (the origin of the base's frame c) when rolling on the arc, the
    /// contact point itself when pivoting on a corner. Points in m.
    Ground {
        /// φ, rad.
        phi: f64,
        /// φ̇, rad/s.
        phi_dot: f64,
        /// Contact point P, m.
        contact: V2,
        /// Centre C about which the base frame turns at constant φ̇, m.
        centre: V2,
    },
    /// The base held fixed with its frame's y axis up (a foot on the plate).
    Planted,
}

/// The links' part of the equations of motion, slot 0 for φ and 1..3 for
/// θ₁..θ₃ (slot 0 all zero when the base is planted).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Dynamics {
    /// Mass matrix M(q), kg·m².
    pub m: [[f64; 4]; 4],
    /// Generalised forces of gravity and the velocity-product terms, N·m.
    pub q: [f64; 4],
}

impl Chain {
    /// The chain of `robot`, with link inertias from [`crate::inertia`].
    pub fn new(robot: &Robot, kin: &Kinematics) -> Chain {
        let inertia = crate::inertia::link_inertias(robot, kin).map(|l| l.inertia_kgm2);
        Chain {
            a: robot.links.map(|l| l.a / 1000.0),
            mass: robot.links.map(|l| l.mass / 1000.0),
            cg: robot
                .links
                .map(|l| V2::new(l.cg[0] / 1000.0, l.cg[1] / 1000.0)),
            inertia,
            c_from_link: [0, 1, 2, 3].map(|g| Iso::from_matrix(kin.c_from_link(g), 1e-3)),
        }
    }

    /// Total mass, kg.
    pub fn total_mass(&self) -> f64 {
        self.mass.iter().sum()
    }

    /// ⁰T_i for i = 0..3 (m).
    fn frames(&self, theta: &[f64; 3]) -> [Iso; 4] {
        let t1 = Iso::dh(theta[0], self.a[1]);
        let t2 = t1.then(&Iso::dh(theta[1], self.a[2]));
        let t3 = t2.then(&Iso::dh(theta[2], self.a[3]));
        [Iso::IDENTITY, t1, t2, t3]
    }

    /// The pose for joint angles `theta` in the frame of link `base`: its
    /// frame c when `frame_c` (rolling), else its own DH frame (planted).
    pub fn pose(&self, theta: &[f64; 3], base: usize, frame_c: bool) -> Pose {
        let f = self.frames(theta);
        let to_base = f[base].inverse();
        let to_base = if frame_c {
            self.c_from_link[base].then(&to_base)
        } else {
            to_base
        };
        Pose {
            base,
            r: [0, 1, 2, 3].map(|i| to_base.apply(f[i].apply(self.cg[i]))),
            o: [0, 1, 2].map(|j| to_base.apply(f[j].origin())),
        }
    }

    /// M and Q of the links at `pose` with joint rates `theta_dot`.
    pub fn dynamics(
        &self,
        pose: &Pose,
        theta_dot: &[f64; 3],
        support: Support,
        gravity: f64,
    ) -> Dynamics {
        let base = pose.base;
        let s = |i: usize, j: usize| sign(base, i, j);
        // Relative velocities: of each CG, and of each pivot as a point of
        // the link on the base's side of its joint.
        let rdot: [V2; 4] = [0, 1, 2, 3].map(|i| {
            (0..3)
                .map(|j| perp(pose.r[i] - pose.o[j]) * (s(i, j) * theta_dot[j]))
                .sum()
        });
        let odot: [V2; 3] = [0, 1, 2].map(|j| {
            let b = base_side(base, j);
            (0..3)
                .map(|k| perp(pose.o[j] - pose.o[k]) * (s(b, k) * theta_dot[k]))
                .sum()
        });
        let (gvec, phi_dot, contact, centre, ground) = match support {
            Support::Ground {
                phi,
                phi_dot,
                contact,
                centre,
            } => {
                let (sn, cs) = phi.sin_cos();
                (V2::new(sn, -cs) * gravity, phi_dot, contact, centre, true)
            }
            Support::Planted => (V2::new(0.0, -gravity), 0.0, V2::zeros(), V2::zeros(), false),
        };
        let mut d = Dynamics::default();
        for (i, &rdot_i) in rdot.iter().enumerate() {
            let (m, inertia) = (self.mass[i], self.inertia[i]);
            // Acceleration of the CG at q̈ = 0 (relative part, Coriolis, centripetal).
            let rddot: V2 = (0..3)
                .map(|j| perp(rdot_i - odot[j]) * (s(i, j) * theta_dot[j]))
                .sum();
            let a0 =
                rddot - perp(rdot_i) * (2.0 * phi_dot) - (pose.r[i] - centre) * (phi_dot * phi_dot);
            let load = gvec - a0;
            // Partial velocities (v_ik, w_ik).
            let mut v = [V2::zeros(); 4];
            let mut w = [0.0; 4];
            if ground {
                v[0] = -perp(pose.r[i] - contact);
                w[0] = -1.0;
            }
            for j in 0..3 {
                let sij = s(i, j);
                v[j + 1] = perp(pose.r[i] - pose.o[j]) * sij;
                w[j + 1] = sij;
            }
            for k in 0..4 {
                d.q[k] += m * v[k].dot(&load);
                for l in k..4 {
                    let e = m * v[k].dot(&v[l]) + inertia * w[k] * w[l];
                    d.m[k][l] += e;
                    if l != k {
                        d.m[l][k] += e;
                    }
                }
            }
        }
        d
    }

    /// Potential energy of the links on the ground at rolling angle `phi`
    /// with the contact `contact` (on the ground, y = 0), J.
    pub fn potential(&self, pose: &Pose, phi: f64, contact: V2, gravity: f64) -> f64 {
        let (s, c) = phi.sin_cos();
        (0..4)
            .map(|i| {
                let d = pose.r[i] - contact;
                self.mass[i] * gravity * (-s * d.x + c * d.y)
            })
            .sum()
    }

    /// The links' CG in the pose's frame, m.
    pub fn cg(&self, pose: &Pose) -> V2 {
        (0..4).map(|i| pose.r[i] * self.mass[i]).sum::<V2>() / self.total_mass()
    }

    /// Σ_i I_i + m_i·(r_i − a)·(r_i − b): the moment of inertia about the
    /// contact, generalised to two contact points (angular momentum about `b`
    /// of a rotation about `a`), kg·m².
    pub fn inertia_between(&self, pose: &Pose, a: V2, b: V2) -> f64 {
        (0..4)
            .map(|i| self.inertia[i] + self.mass[i] * (pose.r[i] - a).dot(&(pose.r[i] - b)))
            .sum()
    }
}

impl Dynamics {
    /// ½·q̇ᵀ·M·q̇, J.
    pub fn kinetic(&self, qdot: &[f64; 4]) -> f64 {
        let mut t = 0.0;
        for k in 0..4 {
            for l in 0..4 {
                t += qdot[k] * self.m[k][l] * qdot[l];
            }
        }
        0.5 * t
    }
}

/// Solves `A·x = b` on the coordinates marked `free` (the others are held
/// at x = 0): Gaussian elimination with partial pivoting on at most 4×4.
pub fn solve_free(a: &[[f64; 4]; 4], b: &[f64; 4], free: &[bool; 4]) -> [f64; 4] {
    let mut idx = [0usize; 4];
    let mut n = 0;
    for (k, f) in free.iter().enumerate() {
        if *f {
            idx[n] = k;
            n += 1;
        }
    }
    let mut m = [[0.0; 5]; 4];
    for r in 0..n {
        for c in 0..n {
            m[r][c] = a[idx[r]][idx[c]];
        }
        m[r][4] = b[idx[r]];
    }
    for col in 0..n {
        let pivot = (col..n)
            .max_by(|&x, &y| m[x][col].abs().total_cmp(&m[y][col].abs()))
            .unwrap_or(col);
        m.swap(col, pivot);
        let row = m[col];
        for below in m.iter_mut().take(n).skip(col + 1) {
            let f = below[col] / row[col];
            for (x, y) in below.iter_mut().zip(row).skip(col) {
                *x -= f * y;
            }
        }
    }
    let mut x = [0.0; 4];
    for r in (0..n).rev() {
        let mut acc = m[r][4];
        for c in r + 1..n {
            acc -= m[r][c] * x[idx[c]];
        }
        x[idx[r]] = acc / m[r][r];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain() -> (Chain, Kinematics) {
        let robot = Robot::default_rdb();
        let kin = Kinematics::new(&robot);
        (Chain::new(&robot, &kin), kin)
    }

    /// The chain's CG in each base's frame c is eq. (1)'s ᶜr (model crate).
    #[test]
    fn pose_places_the_cg_as_eq_1_does() {
        let (chain, kin) = chain();
        for th in [
            [120.0, 120.0, 120.0],
            [131.0, 104.0, 126.5],
            [95.0, 150.0, 110.0],
        ] {
            let th = th.map(f64::to_radians);
            for g in 0..4 {
                let cg = chain.cg(&chain.pose(&th, g, true)) * 1000.0;
                let want = kin.cg_offset(&th, g).r;
                assert!((cg - want).norm() < 1e-9, "{g}: {cg} vs {want}");
            }
        }
    }

    /// M and Q against finite differences of the world positions, rolling on
    /// the base's arc: X_i = (R·φ, R) + Rot(−φ)·r_i(θ). With ∂X_i/∂q_k and
    /// the acceleration at q̈ = 0 from differences, M_kl = Σ m_i ∂X_i/∂q_k ·
    /// ∂X_i/∂q_l + I_i w_ik w_il and Q_k = Σ m_i ∂X_i/∂q_k · (g⃗ − Ẍ_i).
    #[test]
    fn mass_matrix_and_forces_match_finite_differences() {
        let (chain, kin) = chain();
        let radius = kin.rolling_radius() / 1000.0;
        let g = 9.81;
        let world = |q: &[f64; 4], base: usize| -> [V2; 4] {
            let p = chain.pose(&[q[1], q[2], q[3]], base, true);
            let (s, c) = q[0].sin_cos();
            p.r.map(|r| {
                V2::new(
                    radius * q[0] + c * r.x + s * r.y,
                    radius - s * r.x + c * r.y,
                )
            })
        };
        let q = [
            1.3,
            128f64.to_radians(),
            111f64.to_radians(),
            133f64.to_radians(),
        ];
        let qd = [0.8, 0.7, -1.1, 0.4];
        for base in 0..4 {
            let pose = chain.pose(&[q[1], q[2], q[3]], base, true);
            let phi = q[0];
            let contact = V2::new(phi.sin(), -phi.cos()) * radius;
            let d = chain.dynamics(
                &pose,
                &[qd[1], qd[2], qd[3]],
                Support::Ground {
                    phi,
                    phi_dot: qd[0],
                    contact,
                    centre: V2::zeros(),
                },
                g,
            );
            let h = 1e-6;
            let partial: [[V2; 4]; 4] = [0, 1, 2, 3].map(|k| {
                let (mut a, mut b) = (q, q);
                a[k] += h;
                b[k] -= h;
                let (xa, xb) = (world(&a, base), world(&b, base));
                [0, 1, 2, 3].map(|i| (xa[i] - xb[i]) / (2.0 * h))
            });
            let h2 = 1e-4;
            let at = |t: f64| world(&[0, 1, 2, 3].map(|k| q[k] + qd[k] * t), base);
            let (xp, x0, xm) = (at(h2), at(0.0), at(-h2));
            let acc: [V2; 4] = [0, 1, 2, 3].map(|i| (xp[i] - x0[i] * 2.0 + xm[i]) / (h2 * h2));
            let w = |i: usize, k: usize| if k == 0 { -1.0 } else { sign(base, i, k - 1) };
            for k in 0..4 {
                let qk: f64 = (0..4)
                    .map(|i| chain.mass[i] * partial[k][i].dot(&(V2::new(0.0, -g) - acc[i])))
                    .sum();
                assert!(
                    (d.q[k] - qk).abs() < 1e-5,
                    "base {base} Q[{k}]: {} vs {qk}",
                    d.q[k]
                );
                for l in 0..4 {
                    let mkl: f64 = (0..4)
                        .map(|i| {
                            chain.mass[i] * partial[k][i].dot(&partial[l][i])
                                + chain.inertia[i] * w(i, k) * w(i, l)
                        })
                        .sum();
                    assert!(
                        (d.m[k][l] - mkl).abs() < 1e-8,
                        "base {base} M[{k}][{l}]: {} vs {mkl}",
                        d.m[k][l]
                    );
                }
            }
        }
    }

    #[test]
    fn solve_free_solves_the_free_block_only() {
        let a = [
            [4.0, 1.0, 0.5, 0.0],
            [1.0, 3.0, 0.2, 0.1],
            [0.5, 0.2, 2.0, 0.3],
            [0.0, 0.1, 0.3, 1.0],
        ];
        let b = [1.0, 2.0, 3.0, 4.0];
        let x = solve_free(&a, &b, &[true, false, true, true]);
        assert_eq!(x[1], 0.0);
        for r in [0, 2, 3] {
            let lhs: f64 = [0, 2, 3].iter().map(|&c| a[r][c] * x[c]).sum();
            assert!((lhs - b[r]).abs() < 1e-12, "{r}");
        }
    }

    #[test]
    fn iso_inverse_and_composition() {
        let t = Iso::dh(0.7, 0.3).then(&Iso::dh(-1.2, 0.1));
        let p = V2::new(0.05, -0.02);
        let back = t.inverse().apply(t.apply(p));
        assert!((back - p).norm() < 1e-15);
    }
}
