//! Each link's moment of inertia about its CG, estimated from its geometry.
//!
//! The paper gives masses and CGs (Table 1) but no inertias. Each link is a
//! piece of the rim disc: links 1 and 2 fill the circular segment between
//! their chord (joint to joint) and their rim arc; links 0 and 3 each fill
//! half of the third side's segment (joint 3 to joint 1 through the feet),
//! split at the feet. A uniform plate of that shape has its centroid within
//! 7 mm of Table 1's CG for every link (tests pin it): the mass is spread
//! over the segment, not concentrated at the joints. The estimate is that
//! plate's second moment about Table 1's CG (the motors, gears and magnets
//! inside the segment are not resolved).

use crate::multibody::Iso;
use model::kinematics::rim_span;
use model::{Kinematics, Robot};
use nalgebra::Vector2;
use std::f64::consts::{FRAC_PI_2, TAU};

/// A link's estimated inertia and the plate it comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkInertia {
    /// About the link's CG (Table 1), kg·m².
    pub inertia_kgm2: f64,
    /// The plate's own centroid in the link's frame i, mm (compare Table 1).
    pub centroid_mm: Vector2<f64>,
    /// The plate's area, mm².
    pub area_mm2: f64,
}

/// Rolling angles spanned by the side of the rim that link g's plate belongs
/// to (from joint to joint): its own span for links 1 and 2, the third side
/// (joint 3 to joint 1 through the feet) for links 0 and 3.
fn side(g: usize) -> (f64, f64) {
    match g {
        1 | 2 => rim_span(g),
        _ => (rim_span(3).0 - TAU, rim_span(0).1),
    }
}

/// The four links' inertias of `robot` (its rim radius, spans and Table 1).
pub fn link_inertias(robot: &Robot, kin: &Kinematics) -> [LinkInertia; 4] {
    let r = kin.rolling_radius();
    [0, 1, 2, 3].map(|g| {
        let (lo, hi) = rim_span(g);
        // Link 3 spans [300°, 360°]: the same angles as [−60°, 0°] of its side.
        let (lo, hi) = if g == 3 {
            (lo - TAU, hi - TAU)
        } else {
            (lo, hi)
        };
        let (sa, sb) = side(g);
        let (mid, half) = (0.5 * (sa + sb), 0.5 * (sb - sa));
        let h = r * half.cos(); // the chord's distance from the centre
                                // Polar quadrature over the rolling angle β (direction β − 90° in
                                // frame c): area, first and second moments about the centre.
        let n = 4000;
        let db = (hi - lo) / f64::from(n);
        let (mut area, mut first, mut second) = (0.0, Vector2::zeros(), 0.0);
        for k in 0..n {
            let b = lo + (f64::from(k) + 0.5) * db;
            let r0 = h / (b - mid).cos();
            let dir = Vector2::new((b - FRAC_PI_2).cos(), (b - FRAC_PI_2).sin());
            area += 0.5 * (r * r - r0 * r0) * db;
            first += dir * ((r.powi(3) - r0.powi(3)) / 3.0 * db);
            second += 0.25 * (r.powi(4) - r0.powi(4)) * db;
        }
        let c_from_g = Iso::from_matrix(kin.c_from_link(g), 1.0);
        let link = robot.links[g];
        let cg = c_from_g.apply(Vector2::new(link.cg[0], link.cg[1]));
        let mass = link.mass / 1000.0;
        // ∫|x − cg|² dA = ∫|x|² − 2·cg·∫x + |cg|²·A, in mm⁴; to kg·m².
        let moment = second - 2.0 * cg.dot(&first) + cg.norm_squared() * area;
        LinkInertia {
            inertia_kgm2: mass * moment / area * 1e-6,
            centroid_mm: c_from_g.inverse().apply(first / area),
            area_mm2: area,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plates_put_their_centroids_near_table_1() {
        let robot = Robot::default_rdb();
        let kin = Kinematics::new(&robot);
        let li = link_inertias(&robot, &kin);
        for (g, l) in li.iter().enumerate() {
            let cg = Vector2::new(robot.links[g].cg[0], robot.links[g].cg[1]);
            let miss = (l.centroid_mm - cg).norm();
            assert!(
                miss < 7.0,
                "link {g}: plate centroid {} vs Table 1 {cg}",
                l.centroid_mm
            );
        }
        // The two long links' segments: R²·(2π/3 − sin 120°)/2 each.
        let r = kin.rolling_radius();
        let seg = 0.5 * r * r * (TAU / 3.0 - (TAU / 3.0).sin());
        assert!(
            (li[1].area_mm2 - seg).abs() < 1e-3 * seg,
            "{}",
            li[1].area_mm2
        );
        assert!(
            (li[0].area_mm2 - seg / 2.0).abs() < 1e-3 * seg,
            "{}",
            li[0].area_mm2
        );
    }

    /// A uniform circular segment about its own centroid has a closed form;
    /// link 1 sits 0.5 mm from its centroid, so its estimate is within a
    /// percent of it.
    #[test]
    fn long_link_inertia_is_the_segments() {
        let robot = Robot::default_rdb();
        let kin = Kinematics::new(&robot);
        let li = link_inertias(&robot, &kin);
        let r = kin.rolling_radius();
        let a = TAU / 6.0; // half-angle
        let area = r * r * (a - a.sin() * a.cos());
        // Polar moment about the centre: R⁴/4·(2a − sin 2a ... ) from the
        // sector minus the triangle.
        let sector = r.powi(4) * a / 2.0;
        let h = r * a.cos();
        let w = r * a.sin();
        let triangle = h * w * (h * h / 2.0 + w * w / 6.0);
        let polar = sector - triangle;
        let d = 4.0 * r * a.sin().powi(3) / (3.0 * (2.0 * a - (2.0 * a).sin()));
        let own = (polar - area * d * d) / area; // mm², per unit mass
        let want = robot.links[1].mass / 1000.0 * own * 1e-6;
        let got = li[1].inertia_kgm2;
        assert!((got - want).abs() < 0.01 * want, "{got} vs {want}");
    }
}
