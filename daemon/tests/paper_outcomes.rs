//! The calibrated simulator against the paper's key outcomes (Table 3 of
//! Phipps & Minor 2007): the real loop in batch mode, shipped simulator
//! parameters (drivers/config/sim.toml) and shipped gains
//! (daemon/config/rdbd.toml). `examples/paper_grid.rs` prints the full grid.
//!
//! - 8 mm rolls a full revolution at the slowest and the fastest rate;
//! - 2 mm at 10 °/s does not (paper: 0 of 5).

use daemon::config::Config;
use daemon::controller::Controller;
use daemon::run::{run_loop, LoopParams, NullBus};
use daemon::stats::RunStats;
use daemon::timing::SimulatedClock;
use drivers::{Calibration, SimBoard};
use model::{Kinematics, Robot};

/// Max φ − φ₀ (degrees) of one run of `name` with noise seed `seed`.
fn max_phi_deg(name: &str, seed: u64) -> f64 {
    let robot = Robot::default_rdb();
    let trajectory = traj::load(
        name,
        &robot,
        &traj::PathCache::disabled(),
        model::Objective::MinArticulation,
    )
    .unwrap()
    .trajectory;
    let config = Config::default_config();
    let mut controller = Controller::new(&trajectory, &config, &robot);
    let mut board = SimBoard::default_rdb(seed);
    let params = LoopParams {
        calibration: Calibration::default(),
        kinematics: Kinematics::new(&robot),
        period_ns: 1_000_000,
        run_id: seed,
        supply_v: 24.0,
        pwm_full_scale: drivers::protocol::PWM_FULL_SCALE,
        max_consecutive_overruns: 20,
        drain_cycles: 5,
        max_cycles: None,
    };
    let mut stats = RunStats::new(params.period_ns);
    run_loop(
        &mut board,
        &mut SimulatedClock::default(),
        &mut NullBus,
        &mut controller,
        &params,
        &mut stats,
    );
    stats.phi_max.to_degrees()
}

#[test]
fn eight_mm_succeeds_at_10_and_30_dps() {
    for name in ["8mm_10dps", "8mm_30dps"] {
        let max = max_phi_deg(name, 1);
        assert!(max > 330.0, "{name}: max φ − φ0 = {max:.1}°");
    }
}

#[test]
fn two_mm_fails_at_10_dps() {
    let max = max_phi_deg("2mm_10dps", 1);
    assert!(max < 330.0, "2mm_10dps: max φ − φ0 = {max:.1}°");
}
