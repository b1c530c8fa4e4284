//! The sweep behind the defaults in docs/robot.md: generates paths for the
//! L_max values in LS (default 2,8,10 mm) with the foot gap GAP (mm) and
//! Δθ_allow ALLOW (deg) overriding the robot description, and prints the share
//! at L_max, the spans short of it, residuals and joint steps.
//!
//!   GAP=20 LS=2,8 cargo run --release -p rdb-model --example path_sweep [-- -v]
//!   (STEPS=1 lists every joint step above 1° per sample)

use model::*;
fn main() {
    let mut robot = Robot::default_rdb();
    if let Ok(g) = std::env::var("GAP") {
        robot.closed_ring_gap = g.parse().unwrap();
    }
    if let Ok(g) = std::env::var("ALLOW") {
        robot.delta_theta_allow = g.parse::<f64>().unwrap().to_radians();
    }
    let ls: Vec<f64> = std::env::var("LS")
        .map(|v| v.split(',').map(|x| x.parse().unwrap()).collect())
        .unwrap_or(vec![2.0, 8.0, 10.0]);
    for l in ls {
        let t = std::time::Instant::now();
        let p = generate(&robot, &PathSpec::new(l), |_, _| {});
        let el = t.elapsed();
        let n = p.samples.len();
        let at = p
            .samples
            .iter()
            .filter(|s| (s.length - l).abs() <= 0.01 * l)
            .count();
        let infeas = p.samples.iter().filter(|s| !s.feasible()).count();
        let maxres = p
            .samples
            .iter()
            .filter(|s| s.feasible())
            .map(|s| s.psi_residual.abs().to_degrees())
            .fold(0.0, f64::max);
        let mut maxstep: f64 = 0.0;
        for w in p.samples.windows(2) {
            for j in 0..3 {
                let st = (w[1].theta[j] - w[0].theta[j]).abs().to_degrees();
                if st > 1.0 && std::env::var("STEPS").is_ok() {
                    println!("  step {:.2} at phi {:.1} joint {} th {:?}->{:?} act {:07b}->{:07b} L {:.3}->{:.3}", st, w[0].phi.to_degrees(), j+1, w[0].theta.map(|t| (t.to_degrees()*100.0).round()/100.0), w[1].theta.map(|t| (t.to_degrees()*100.0).round()/100.0), w[0].active.0, w[1].active.0, w[0].length, w[1].length);
                }
                maxstep = maxstep.max(st);
            }
        }
        let maxdev = p
            .samples
            .iter()
            .flat_map(|s| {
                s.theta
                    .iter()
                    .map(|t| (t - robot.theta_nom).abs().to_degrees())
            })
            .fold(0.0, f64::max);
        let foot = p
            .samples
            .iter()
            .filter(|s| s.active.has(Active::FOOT))
            .count();
        println!("L={l}: evals={} {:?} at_lmax={:.1}% infeasible={} maxres={:.2e}deg maxstep={:.3} maxdev={:.2} foot_active={}", p.evaluations, el, 100.0*at as f64/n as f64, infeas, maxres, maxstep, maxdev, foot);
        let mut start: Option<f64> = None;
        let mut bands = String::new();
        for s in &p.samples {
            let ok = (s.length - l).abs() <= 0.01 * l;
            let d = s.phi.to_degrees();
            match (ok, start) {
                (false, None) => start = Some(d),
                (true, Some(a)) => {
                    bands += &format!(" [{a:.1},{d:.1})");
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(a) = start {
            bands += &format!(" [{a:.1},360]");
        }
        println!("   short of L_max:{bands}");
        if std::env::args().any(|a| a == "-v") {
            for s in p.samples.iter().step_by(50) {
                println!(
                    "{:6.1} th=({:7.2},{:7.2},{:7.2}) L={:6.3} res={:9.2e} act={:07b}",
                    s.phi.to_degrees(),
                    s.theta[0].to_degrees(),
                    s.theta[1].to_degrees(),
                    s.theta[2].to_degrees(),
                    s.length,
                    s.psi_residual.to_degrees(),
                    s.active.0
                );
            }
        }
    }
}
