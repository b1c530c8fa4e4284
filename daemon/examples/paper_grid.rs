//! The paper's rolling grid (Tables 2-4 of Phipps & Minor 2007) on the
//! simulated robot: the real loop (`run_loop`, the daemon's controller and
//! servo) in batch mode on a simulated clock, over SimBoard, for L_max = 2, 4,
//! 6, 8 mm × 30, 20, 10 °/s, several seeds each (the paper ran five). Prints
//! the simulated tables next to the paper's.
//!
//! ```text
//! cargo run --release -p rdbd --example paper_grid [-- [--seeds N] [--sim FILE]
//!                                                     [--config FILE] [--kp K]]
//! ```
//!
//! `--sim` replaces drivers/sim/config/sim.toml, `--config` daemon/config/rdbd.toml,
//! `--kp` the P gain (duty per degree, all joints). Paths come from the rdbd
//! path cache (generated on first use).
//!
//! - Rolling-angle error RMS: over playback, true φ − φ_ref (as rdbd's report).
//! - Success: max φ − φ₀ > 330° (the paper's criterion, from video).
//! - Energy: motor-supply energy of the whole run over one revolution 2πR
//!   ("we assume exactly one revolution is completed for all experiments").

// Index loops over the grid read like the tables they print.
#![allow(clippy::needless_range_loop)]

use daemon::config::Config;
use model::{Robot, Trajectory};
use sim::SimParams;

const LENGTHS_MM: [u32; 4] = [2, 4, 6, 8];
const RATES_DPS: [u32; 3] = [30, 20, 10];
/// Paper Table 2, rolling-angle error RMS (°), rows 30/20/10 °/s.
const PAPER_RMS: [[f64; 4]; 3] = [
    [65., 61., 43., 36.],
    [153., 47., 43., 27.],
    [152., 48., 41., 26.],
];
/// Paper Table 3, successes out of five.
const PAPER_SUCCESS: [[u32; 4]; 3] = [[5, 5, 5, 5], [2, 4, 3, 5], [0, 5, 5, 5]];
/// Paper Table 4, motor energy per metre (J/m).
const PAPER_J_PER_M: [[f64; 4]; 3] = [
    [38., 46., 53., 63.],
    [56., 65., 71., 78.],
    [67., 102., 98., 111.],
];

/// One run's outcome.
#[derive(Debug, Clone, Copy)]
struct Outcome {
    rms_deg: f64,
    max_phi_deg: f64,
    j_per_m: f64,
}

fn run_one(
    robot: &Robot,
    sim: SimParams,
    config: &Config,
    trajectory: &Trajectory,
    seed: u64,
) -> Outcome {
    let stats = daemon::run::run_simulated(trajectory, robot, config, sim, seed);
    let revolution_m = std::f64::consts::TAU * robot.rolling_radius() / 1000.0;
    Outcome {
        rms_deg: stats.phi_error_rms().unwrap_or(f64::NAN).to_degrees(),
        max_phi_deg: stats.phi_max.to_degrees(),
        j_per_m: stats.motor_energy_j / revolution_m,
    }
}

fn main() {
    let mut seeds = 5u64;
    let mut sim = SimParams::default();
    let mut config = Config::default_config();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--seeds" => seeds = value().parse().expect("--seeds N"),
            "--sim" => {
                let f = value();
                let text = std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{f}: {e}"));
                sim = SimParams::from_toml_str(&text).unwrap_or_else(|e| panic!("{f}: {e}"));
            }
            "--config" => {
                let f = value();
                let text = std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{f}: {e}"));
                config = Config::from_toml_str(&text).unwrap_or_else(|e| panic!("{f}: {e}"));
            }
            "--kp" => {
                let k: f64 = value().parse().expect("--kp K");
                config.control.kp_per_deg = [k; 3];
            }
            other => panic!("unknown argument {other}"),
        }
    }
    let robot = Robot::default_rdb();
    let cache = traj::PathCache::new(traj::default_cache_dir());
    // Trajectories first (path generation is the slow part, once per L).
    let mut jobs = Vec::new();
    for (li, l) in LENGTHS_MM.iter().enumerate() {
        for (ri, rate) in RATES_DPS.iter().enumerate() {
            let name = format!("{l}mm_{rate}dps");
            let t = traj::load(&name, &robot, &cache, model::Objective::MinArticulation)
                .unwrap_or_else(|e| panic!("{name}: {e}"))
                .trajectory;
            for seed in 1..=seeds {
                jobs.push((li, ri, t.clone(), seed));
            }
        }
    }
    let results: Vec<(usize, usize, Outcome)> =
        traj::parallel_map(&jobs, |_, (li, ri, t, seed)| {
            (*li, *ri, run_one(&robot, sim, &config, t, *seed))
        });

    let cell = |li: usize, ri: usize| results.iter().filter(move |r| r.0 == li && r.1 == ri);
    let mean = |v: Vec<f64>| v.iter().sum::<f64>() / v.len().max(1) as f64;
    println!(
        "rdbd on SimBoard, {seeds} seeds per cell, Kp {:?} duty/deg; each cell: sim (paper)\n",
        config.control.kp_per_deg
    );
    let header = |title: &str| {
        println!("{title}");
        print!("  rate  ");
        for l in LENGTHS_MM {
            print!("| {:>13} ", format!("{l} mm"));
        }
        println!();
    };
    header("Table 2: rolling-angle error RMS (deg)");
    for (ri, rate) in RATES_DPS.iter().enumerate() {
        print!("  {rate:>2}°/s ");
        for li in 0..4 {
            let v = mean(cell(li, ri).map(|r| r.2.rms_deg).collect());
            print!("| {:>6.0} ({:>4.0}) ", v, PAPER_RMS[ri][li]);
        }
        println!();
    }
    header(&format!(
        "Table 3: successes (max φ − φ0 > 330°) out of {seeds}, paper out of 5"
    ));
    for (ri, rate) in RATES_DPS.iter().enumerate() {
        print!("  {rate:>2}°/s ");
        for li in 0..4 {
            let n = cell(li, ri).filter(|r| r.2.max_phi_deg > 330.0).count();
            print!("| {:>6} ({:>4}) ", n, PAPER_SUCCESS[ri][li]);
        }
        println!();
    }
    header("Table 4: motor energy per metre (J/m, one revolution)");
    for (ri, rate) in RATES_DPS.iter().enumerate() {
        print!("  {rate:>2}°/s ");
        for li in 0..4 {
            let v = mean(cell(li, ri).map(|r| r.2.j_per_m).collect());
            print!("| {:>6.0} ({:>4.0}) ", v, PAPER_J_PER_M[ri][li]);
        }
        println!();
    }
    println!("\nmax φ − φ0 per seed (deg):");
    for (li, l) in LENGTHS_MM.iter().enumerate() {
        for (ri, rate) in RATES_DPS.iter().enumerate() {
            let v: Vec<String> = cell(li, ri)
                .map(|r| format!("{:.0}", r.2.max_phi_deg))
                .collect();
            println!("  {l}mm_{rate}dps: {}", v.join(" "));
        }
    }
}
