//! The calibrated simulator against the paper's key outcomes (Table 3 of
//! Phipps & Minor 2007): the real loop in batch mode, shipped simulator
//! parameters (drivers/sim/config/sim.toml) and shipped gains
//! (daemon/config/rdbd.toml). `rdbd experiment sim-sweep` prints the full grid.
//!
//! - 8 mm rolls a full revolution at the slowest and the fastest rate;
//! - 2 mm at 10 °/s does not (paper: 0 of 5).
//!
//! At rdbd's default simulator seed (`PINNED_SEED`), so the 8 mm run at
//! 10 °/s is the one `rdbd --traj 8mm_10dps` with no flag and `make run`
//! play. The list is `experiment::sweep::PINNED`, which the calibration's
//! sweeps check too (`rdbd experiment sim-sweep --summary`: "pinned ok").

use daemon::config::Config;
use daemon::run::run_simulated;
use experiment::sweep::{PINNED, PINNED_SEED};
use model::Robot;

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
    let stats = run_simulated(
        &trajectory,
        &robot,
        &Config::default_config(),
        sim::SimParams::default(),
        seed,
    );
    stats.phi_max.to_degrees()
}

#[test]
fn eight_mm_succeeds_at_10_and_30_dps_and_two_mm_fails_at_10_dps() {
    assert_eq!(
        PINNED,
        [
            ("8mm_10dps", true),
            ("8mm_30dps", true),
            ("2mm_10dps", false)
        ]
    );
    for (name, rolls) in PINNED {
        let max = max_phi_deg(name, PINNED_SEED);
        if rolls {
            assert!(max > 330.0, "{name}: max φ − φ0 = {max:.1}°");
        } else {
            assert!(max < 330.0, "{name}: max φ − φ0 = {max:.1}°");
        }
    }
}
