//! What the generated paths must show (docs/robot.md, "Path generation"), at the
//! default 0.1° resolution with the shipped robot description.

use model::{generate, JointPath, Objective, PathSpec, PathSummary, Robot};
use std::sync::OnceLock;

fn robot() -> Robot {
    Robot::default_rdb()
}

fn path(l_max: f64) -> &'static JointPath {
    static PATHS: OnceLock<Vec<JointPath>> = OnceLock::new();
    let paths = PATHS.get_or_init(|| {
        std::thread::scope(|s| {
            let hs: Vec<_> = [2.0, 8.0, 10.0]
                .map(|l| s.spawn(move || generate(&robot(), &PathSpec::new(l), |_, _| {})))
                .into();
            hs.into_iter().map(|h| h.join().unwrap()).collect()
        })
    });
    paths
        .iter()
        .find(|p| p.spec.l_max == l_max)
        .expect("generated above")
}

fn summary(l_max: f64) -> PathSummary {
    PathSummary::of(path(l_max), robot().theta_nom)
}

#[test]
fn two_mm_holds_l_max_over_95_percent() {
    let s = summary(2.0);
    assert!(s.fraction_at_l_max >= 0.95, "{s}");
}

#[test]
fn eight_mm_holds_l_max_over_80_percent() {
    let s = summary(8.0);
    assert!(s.fraction_at_l_max >= 0.80, "{s}");
}

#[test]
fn ten_mm_loses_a_clearly_larger_band_than_eight() {
    let (s8, s10) = (summary(8.0), summary(10.0));
    assert!(
        s10.fraction_at_l_max < s8.fraction_at_l_max - 0.15,
        "{s8}\n{s10}"
    );
    // The loss is a wide band around φ = 180° (docs/robot.md, "Δθ_allow").
    let widest = s10
        .short_spans
        .iter()
        .max_by(|a, b| (a.to_deg - a.from_deg).total_cmp(&(b.to_deg - b.from_deg)))
        .unwrap();
    assert!(
        widest.from_deg < 150.0 && widest.to_deg > 210.0,
        "{widest:?}"
    );
    // Every sample in the band is short of L_max, and the summary names it.
    let p10 = path(10.0);
    let in_band = p10.samples.iter().filter(|s| {
        let d = s.phi.to_degrees();
        d >= widest.from_deg && d <= widest.to_deg
    });
    for s in in_band {
        assert!(
            s.length < 0.99 * 10.0,
            "φ {:.1}°: L {}",
            s.phi.to_degrees(),
            s.length
        );
    }
    let band = format!("{:.1}°–{:.1}°", widest.from_deg, widest.to_deg);
    assert!(s10.to_string().contains(&band), "{band} not in\n{s10}");
}

#[test]
fn every_feasible_sample_meets_psi_equals_phi_to_a_hundredth_of_a_degree() {
    for l in [2.0, 8.0, 10.0] {
        let p = path(l);
        for s in p.samples.iter().filter(|s| s.feasible()) {
            assert!(
                s.psi_residual.abs().to_degrees() < 0.01,
                "L {l} φ {:.1}: residual {:e}°",
                s.phi.to_degrees(),
                s.psi_residual.to_degrees()
            );
        }
        // Infeasible samples exist only next to φ_crit, and are marked.
        for s in p.samples.iter().filter(|s| !s.feasible()) {
            let d = s.phi.to_degrees();
            let near = [0.0, 60.0, 180.0, 300.0, 360.0]
                .iter()
                .any(|c| (d - c).abs() <= 1.0);
            assert!(
                near || l > 8.0,
                "L {l}: infeasible sample at φ {d:.1}° away from φ_crit"
            );
        }
    }
}

#[test]
fn joints_stay_within_the_allowed_deviation_and_move_less_than_a_degree_per_sample() {
    let r = robot();
    for l in [2.0, 8.0, 10.0] {
        let p = path(l);
        for s in &p.samples {
            for t in s.theta {
                assert!(
                    (t - r.theta_nom).abs() <= r.delta_theta_allow + 1e-9,
                    "L {l} φ {:.1}",
                    s.phi.to_degrees()
                );
            }
        }
        for w in p.samples.windows(2) {
            for j in 0..3 {
                assert!(
                    (w[1].theta[j] - w[0].theta[j]).abs().to_degrees() < 1.0,
                    "L {l} joint {} at φ {:.1}",
                    j + 1,
                    w[0].phi.to_degrees()
                );
            }
        }
    }
}

#[test]
fn joints_are_pinned_to_nominal_at_every_phi_crit() {
    let r = robot();
    let p = path(8.0);
    for crit in [0.0, 60.0, 180.0, 300.0, 360.0] {
        let s = p
            .samples
            .iter()
            .min_by(|a, b| {
                (a.phi.to_degrees() - crit)
                    .abs()
                    .total_cmp(&(b.phi.to_degrees() - crit).abs())
            })
            .unwrap();
        for t in s.theta {
            assert!((t - r.theta_nom).abs() < 1e-12, "φ_crit {crit}");
        }
    }
}

#[test]
fn generation_is_deterministic() {
    let spec = PathSpec {
        step_deg: 1.0,
        ..PathSpec::new(6.0)
    };
    let a = generate(&robot(), &spec, |_, _| {});
    let b = generate(&robot(), &spec, |_, _| {});
    assert_eq!(a, b);
}

#[test]
fn least_articulation_objective_moves_the_joints_less_than_the_papers() {
    let spec = PathSpec {
        step_deg: 0.5,
        ..PathSpec::new(2.0)
    };
    let articulation = |p: &JointPath| -> f64 {
        p.samples
            .iter()
            .map(|s| {
                s.theta
                    .iter()
                    .map(|t| (t - robot().theta_nom).powi(2))
                    .sum::<f64>()
            })
            .sum()
    };
    let ours = generate(&robot(), &spec, |_, _| {});
    let paper = generate(
        &robot(),
        &PathSpec {
            objective: Objective::MaxLength,
            ..spec
        },
        |_, _| {},
    );
    let (so, sp) = (
        PathSummary::of(&ours, robot().theta_nom),
        PathSummary::of(&paper, robot().theta_nom),
    );
    // Both reach L_max as often; ours with less joint motion.
    assert!(
        (so.fraction_at_l_max - sp.fraction_at_l_max).abs() < 0.02,
        "{so}\n{sp}"
    );
    assert!(
        articulation(&ours) < 0.5 * articulation(&paper),
        "{so}\n{sp}"
    );
}

/// How far the CG sits behind joint `crit_deg` in frame c of `link`, mm
/// (positive: behind, toward the side the robot came from).
fn behind_joint_mm(kin: &model::Kinematics, theta: &[f64; 3], link: usize, crit_deg: f64) -> f64 {
    let c = kin.cg_offset(theta, link);
    // ψ = atan2(r) + 90°: r = L·(sin ψ, −cos ψ); the joint's direction along
    // the ground is t = (cos φ_crit, sin φ_crit).
    let (s, co) = c.angle.sin_cos();
    let r = model::Vector2::new(s, -co) * c.length;
    let t = model::Vector2::new(crit_deg.to_radians().cos(), crit_deg.to_radians().sin());
    -r.dot(&t)
}

#[test]
fn past_a_joint_the_cg_stays_past_it_in_the_previous_links_frame_too() {
    use model::pathgen::{BEHIND_SLACK_MM_PER_DEG2, PAST_THE_JOINT_LEAD_OF_L_MAX};
    // (joint's φ_crit, link before it): a robot a little late is still on
    // that link's arc, and must find its CG past the joint there by the
    // lead (a share of L_max) less the slack.
    let joints = [(60.0, 0), (180.0, 1), (300.0, 2)];
    let kin = model::Kinematics::new(&robot());
    let worst = |p: &JointPath, l_max: f64| -> f64 {
        let lead = PAST_THE_JOINT_LEAD_OF_L_MAX * l_max;
        let mut worst: f64 = f64::MIN;
        for s in &p.samples {
            // Past the joint whose envelope the sample is in (eq. 6's φ_crit);
            // within 1° of it the envelope still all but pins the joints, and
            // the constraint cannot hold with ψ = φ (as infeasible samples
            // exist only there).
            let crit = model::pathgen::envelope(s.phi).0.to_degrees();
            let past = s.phi.to_degrees() - crit;
            for &(joint, link) in &joints {
                if (crit - joint).abs() < 1e-9 && past > 1.0 {
                    let excess = behind_joint_mm(&kin, &s.theta, link, crit) + lead
                        - BEHIND_SLACK_MM_PER_DEG2 * past * past;
                    worst = worst.max(excess);
                }
            }
        }
        worst
    };
    for l in [2.0, 8.0] {
        assert!(worst(path(l), l) < 1e-4, "L {l}: {} mm", worst(path(l), l));
    }
    // The paper's plain objective has no such constraint and breaks it (by
    // 0.35 mm at 4 mm): the double well docs/simulator.md describes.
    let paper = generate(
        &robot(),
        &PathSpec {
            step_deg: 0.5,
            objective: Objective::MaxLength,
            ..PathSpec::new(4.0)
        },
        |_, _| {},
    );
    assert!(worst(&paper, 0.0) > 0.2, "{} mm", worst(&paper, 0.0));
}
