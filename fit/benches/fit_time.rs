//! `make bench`: how long `rdbd fit` takes on this machine, and the number
//! of simulated runs it took, for the two fits of issue 20:
//!
//! - the paper fit (`rdbd fit --paper`, in process): by default a small
//!   budget (two parameters, three evaluations, training base seed 1,
//!   held-out seed 3, the whole grid); FIT_BENCH_EVALUATIONS,
//!   FIT_BENCH_PARAMS, FIT_BENCH_TRAIN_SEEDS and FIT_BENCH_TEST_SEEDS set
//!   them (the full fit: FIT_BENCH_EVALUATIONS=50
//!   FIT_BENCH_PARAMS=default FIT_BENCH_TRAIN_SEEDS=1,2
//!   FIT_BENCH_TEST_SEEDS=3-7);
//! - a 36 s recording (8mm_10dps, one revolution at 10 °/s, by rdbd
//!   --loopback and rdb-log), fitted in two parameters.
//!
//! Each against a reference measured in the same run: one simulated run
//! (a grid run of 8mm_30dps; one simulation of the recording) timed alone,
//! five times (min / median / max), and the fit's time per simulated run as
//! a ratio of it: for the recording, the optimiser's overhead over its
//! simulations; for the grid, also the mix of its runs' lengths. Needs the release binaries (`make bench` builds them).

#[path = "../tests/support/mod.rs"]
mod support;

use daemon::config::Config;
use experiment::{BatchInputs, GridSpec};
use fit::{keys, paper};
use model::{Objective, Robot};
use sim::SimParams;
use std::time::{Duration, Instant};

const ROUNDS: usize = 5;

fn env(name: &str, default: &str) -> String {
    std::env::var(name).unwrap_or_else(|_| default.to_string())
}

/// min / median / max of `f`'s wall time over [`ROUNDS`] rounds, s.
fn timed(mut f: impl FnMut()) -> [f64; 3] {
    let mut t: Vec<f64> = (0..ROUNDS)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    [t[0], t[ROUNDS / 2], t[ROUNDS - 1]]
}

/// The fit's time against `one` (the reference run, `reference` says which).
fn show(what: &str, total_s: f64, runs: usize, one: [f64; 3], reference: &str) {
    println!("{what}: {total_s:.1} s for {runs} simulated runs");
    println!(
        "  reference, {reference}, alone: min {:.3} s, median {:.3} s, max {:.3} s ({ROUNDS} rounds)",
        one[0], one[1], one[2]
    );
    println!(
        "  per simulated run in the fit: {:.3} s = {:.2}x the reference's median",
        total_s / runs.max(1) as f64,
        total_s / runs.max(1) as f64 / one[1]
    );
}

fn paper_fit() {
    let robot = Robot::default_rdb();
    let config = Config::default_config();
    let calibration = drivers::Calibration::default();
    let grid = GridSpec::paper();
    let cells = experiment::prepare(&grid, &robot, &config, Objective::MinArticulation)
        .expect("the paper's cells");
    let inputs = BatchInputs {
        robot: &robot,
        config: &config,
        calibration: &calibration,
        sim: SimParams::default(),
        cells: &cells,
    };
    let one_cell = GridSpec {
        lengths_mm: vec![8.0],
        rates_dps: vec![30.0],
        gaits: Vec::new(),
        rolling_runs: 1,
        ..GridSpec::paper()
    };
    let spec = one_cell.runs()[0];
    let one = timed(|| {
        experiment::run_batch(&[spec], &inputs, |_, _| {});
    });
    let params = match env(
        "FIT_BENCH_PARAMS",
        "motor.gear_coulomb_nm,rolling.viscous_nm_s",
    ) {
        d if d == "default" => keys::DEFAULT_SELECTION.to_string(),
        p => p,
    };
    let options = paper::PaperOptions {
        keys: keys::select(&params).expect("FIT_BENCH_PARAMS"),
        start_text: sim::DEFAULT_SIM_TOML.to_string(),
        grid,
        train_seeds: paper::parse_seeds(
            "FIT_BENCH_TRAIN_SEEDS",
            &env("FIT_BENCH_TRAIN_SEEDS", "1"),
        )
        .expect("FIT_BENCH_TRAIN_SEEDS"),
        test_seeds: paper::parse_seeds("FIT_BENCH_TEST_SEEDS", &env("FIT_BENCH_TEST_SEEDS", "3"))
            .expect("FIT_BENCH_TEST_SEEDS"),
        evaluations: env("FIT_BENCH_EVALUATIONS", "3")
            .parse()
            .expect("FIT_BENCH_EVALUATIONS: a number"),
        weights: paper::Weights::default(),
    };
    let start = Instant::now();
    let r = paper::fit_paper(&options, &inputs).expect("the paper fit");
    let total = start.elapsed().as_secs_f64();
    println!(
        "paper fit: {} parameters, {} evaluations on training seeds {:?}, held out {:?}; loss {:.4} -> {:.4}",
        options.keys.len(),
        r.evaluations,
        options.train_seeds,
        options.test_seeds,
        r.loss_before.total,
        r.loss_after.total
    );
    show(
        "paper fit, fit and held-out scorecards",
        total,
        r.fit_runs + r.held_out_runs,
        one,
        "one 8mm_30dps grid run (12 s of playback; the grid's 10 and 20 °/s runs \
         and the gaits are longer, two run at once on two cores)",
    );
}

fn recording_fit() {
    let dir = kit::dir::temp_dir("fit-bench");
    let made = Instant::now();
    let file = support::record(dir.path(), "8mm_10dps", &[], Duration::from_secs(180));
    println!(
        "36 s recording (8mm_10dps, rdbd --loopback + rdb-log) made in {:.1} s",
        made.elapsed().as_secs_f64()
    );
    let start_params = SimParams::default();
    let case = fit::Case::load(&file, &start_params).expect("the recording");
    let one = timed(|| {
        case.residuals(start_params).expect("a simulation");
    });
    let options = fit::FitOptions {
        keys: vec!["motor.gear_coulomb_nm", "rolling.viscous_nm_s"],
        start: start_params,
        hold_out: 0,
        patience: 10,
        // What `rdbd fit` does by default: two further starts a parameter.
        restarts: 4,
    };
    let start = Instant::now();
    let r = fit::fit(&[file], &options).expect("the recording fit");
    let total = start.elapsed().as_secs_f64();
    println!(
        "recording fit: 2 parameters, {} ({} simulations)",
        r.termination, r.simulations
    );
    show(
        "recording fit",
        total,
        r.simulations,
        one,
        "one simulation of the recording (the fit also simulates it twice for the errors)",
    );
}

fn main() {
    paper_fit();
    recording_fit();
}
