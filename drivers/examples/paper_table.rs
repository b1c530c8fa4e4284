//! Plays the paper's rolling trajectories (out/paths/path_<L>mm.csv, made by
//! `rdb-traj`) on SimBoard with a P servo, and prints what Tables 2-4 report:
//! rolling-angle error RMS, success (max φ > 330°), motor energy per metre.
//! A preview for calibrating drivers/config/sim.toml against the paper.
//!
//! cargo run --release -p rdb-drivers --example paper_table [-- KP_PERCENT_PER_DEG [SIM_TOML]]

use drivers::protocol::Magnets;
use drivers::{Board, Calibration, RawCommand, SimBoard, SimParams, SimRobot};
use model::RollingPlayback;

fn main() {
    let kp_pct: f64 = std::env::args()
        .nth(1)
        .map_or(6.0, |s| s.parse().expect("KP"));
    let params = std::env::args()
        .nth(2)
        .map_or_else(SimParams::default, |p| {
            SimParams::from_toml_str(&std::fs::read_to_string(&p).expect("sim toml"))
                .expect("sim toml")
        });
    let robot = model::Robot::default_rdb();
    let cal = Calibration::default();
    let r_mm = model::Robot::default_rdb().rolling_radius();
    println!("P gain {kp_pct} %/deg. L_mm rate_dps: err_rms_deg max_phi_deg final_phi_deg J_per_m(1 rev)");
    for l in [2, 4, 6, 8] {
        let path_file = format!("out/paths/path_{l}mm.csv");
        let Ok(text) = std::fs::read_to_string(&path_file) else {
            eprintln!("{path_file} missing: run rdb-traj first");
            continue;
        };
        let (path, _) = model::format::from_csv(&text).expect("path file");
        for rate in [30.0, 20.0, 10.0] {
            let play = RollingPlayback::new(&path, rate);
            let mut b = SimBoard::new(SimRobot::new(params, &robot, cal.clone(), 1)).unwrap();
            let n = ((play.duration() + 5.0) * 1000.0) as usize;
            let kp = kp_pct * 100.0 / 1f64.to_radians();
            let mut theta = cal.joint_angles(b.read().unwrap().unwrap().pots);
            let (mut se, mut count, mut max_phi) = (0.0, 0, 0f64);
            for k in 0..n {
                let t = k as f64 * 1e-3;
                let sp = play.setpoint(t);
                let duty = [0, 1, 2]
                    .map(|j| (kp * (sp.theta[j] - theta[j])).clamp(-10000.0, 10000.0) as i16);
                b.write(&RawCommand {
                    duty,
                    magnets: Magnets::NONE,
                })
                .unwrap();
                if let Some(s) = b.read().unwrap() {
                    theta = cal.joint_angles(s.pots);
                }
                let truth = b.sim_truth().unwrap();
                max_phi = max_phi.max(truth.phi);
                if k % 10 == 0 && t <= play.duration() {
                    se += (truth.phi - sp.phi_ref.unwrap()).powi(2);
                    count += 1;
                }
            }
            let truth = b.sim_truth().unwrap();
            let metres = std::f64::consts::TAU * r_mm / 1000.0;
            println!(
                "{l} {rate:>2}: {:6.1} {:6.1} {:6.1} {:6.1}",
                (se / f64::from(count)).sqrt().to_degrees(),
                max_phi.to_degrees(),
                truth.phi.to_degrees(),
                truth.motor_energy_j / metres
            );
        }
    }
}
