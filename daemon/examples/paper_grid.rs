//! The paper's experiments (Tables 2-5 of Phipps & Minor 2007) on the
//! simulated robot: the real loop (`run_loop`, the daemon's controller and
//! servo, as `daemon::run::run_simulated` runs it) in batch mode on a
//! simulated clock, over SimBoard, with the simulator's per-run perturbations
//! drawn from each run's seed. The rolling grid is L_max = 2, 4, 6, 8 mm ×
//! 30, 20, 10 °/s, five seeds per cell as the paper ran five; the gaits are
//! flipping and inchworm, ten seeds each as the paper ran ten. Prints the
//! tables next to the paper's and a scorecard against the calibration
//! targets (docs/simulator.md, "Calibration").
//!
//! ```text
//! cargo run --release -p rdbd --example paper_grid -- [--seeds N] [--gait-seeds N]
//!     [--sim FILE] [--set TABLE.KEY=VALUE]... [--config FILE] [--kp K]
//!     [--no-gaits] [--only CELL,...] [--summary]
//! cargo run --release -p rdbd --example paper_grid -- --trace NAME [--seed S] [--every MS]
//! ```
//!
//! - `--sim` replaces drivers/sim/config/sim.toml; `--set` then changes one
//!   of its keys (repeatable), e.g. `--set rolling.static_torque_nm=0.0012`:
//!   what the calibration sweeps (scripts/sim-sweep.sh) vary.
//! - `--config` replaces daemon/config/rdbd.toml, `--kp` the P gain (duty per
//!   degree, all joints).
//! - `--summary` prints the scorecard only, on one line (for sweeps).
//! - `--only 8mm_10dps,...` runs only those cells of the rolling grid (the
//!   scorecard then counts the missing cells as failures: for a look at
//!   single cells with many `--seeds`, not for the scorecard).
//! - `--trace NAME` runs one experiment and prints its time series every
//!   `--every` ms (default 100): mode, φ_ref, true φ − φ₀, ψ of the measured
//!   shape; the simulator's base link, contact, true φ, φ̇, ψ and L; θ_ref,
//!   θ, duty, motor current, distance.
//!
//! Measures, per run, over the playback (mode Running), as the paper's
//! experiments cover the motion and not rdbd's approach and final hold:
//!
//! - rolling-angle error RMS: true φ − φ₀ − φ_ref as the paper measured it
//!   from video, at 12 still frames per revolution (φ_ref = 30°, 60°, …,
//!   360°), the median of the cell's successful runs (the paper filmed one
//!   run of five; all runs when none succeeded). The
//!   paper also counted the final resting angle; rdbd's run ends about 2 s
//!   after playback, often with the robot still rolling, so it is left out;
//!   Table 2b gives the mean over the runs of the error over every cycle
//!   of playback, as rdbd's report does;
//! - success: max φ − φ₀ > 330° over the whole run (the paper's criterion);
//! - energy per metre: energy drawn during playback over the planned distance
//!   (one revolution 2πR for rolling: "we assume exactly one revolution is
//!   completed"; the gait's steps × step length for walking);
//! - speed: planned distance over playback time.
//!
//! Paths come from the rdbd path cache (generated on first use).

// Index loops over the grid read like the tables they print.
#![allow(clippy::needless_range_loop)]

use daemon::bus::Bus;
use daemon::config::Config;
use daemon::controller::Controller;
use daemon::run::requests::NoOperator;
use daemon::run::{run_loop, LoopParams};
use daemon::stats::RunStats;
use drivers::protocol::Hello;
use drivers::{Board, BoardError, Calibration, LinkHealth, Plant, RawCommand, RawSample};
use drivers::{SimHooks, SimTruth};
use ipc::{Event, Mode, State};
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
/// Paper Table 5, walking: (motor J/m, magnet J/m, total J/m, speed m/s).
const PAPER_FLIP: [f64; 4] = [44., 105., 149., 0.136];
const PAPER_INCHWORM: [f64; 4] = [82., 253., 335., 0.032];
const GAITS: [&str; 2] = ["flip", "inchworm"];

/// The paper's still frames: 12 per revolution (Section IV.A).
const FRAME_DEG: f64 = 30.0;

/// One run's outcome.
#[derive(Debug, Clone, Copy, Default)]
struct Outcome {
    /// Over every cycle of playback, as rdbd's run report.
    rms_deg: f64,
    /// As the paper measured it: at the 12 still frames of the revolution.
    frame_rms_deg: f64,
    max_phi_deg: f64,
    motor_j: f64,
    magnet_j: f64,
    playback_s: f64,
}

/// Keeps what the measures need from the published states: the energies
/// when playback starts and ends, and every `every`-th state for a trace.
struct Window {
    start: Option<(f64, f64)>,
    end: (f64, f64),
    every: u64,
    trace: Vec<State>,
    /// True φ of the first state (the run's φ₀).
    phi0: Option<f64>,
    /// The paper's still frames: (φ − φ₀) − φ_ref when φ_ref first reaches
    /// each multiple of 30° during playback.
    frames: Vec<f64>,
}

impl Bus for Window {
    fn publish_state(&mut self, s: &State) {
        let phi0 = *self.phi0.get_or_insert(s.phi_true);
        if s.mode == Mode::Running as u8 {
            let now = (s.motor_energy_j, s.magnet_energy_j);
            self.start.get_or_insert(now);
            self.end = now;
            let next = FRAME_DEG.to_radians() * (self.frames.len() + 1) as f64;
            if s.phi_ref.is_finite() && s.phi_ref >= next - 1e-9 {
                self.frames.push(s.phi_true - phi0 - s.phi_ref);
            }
        }
        if self.every > 0 && s.cycle.is_multiple_of(self.every) {
            self.trace.push(*s);
        }
    }
    fn publish_event(&mut self, _: &Event) {}
}

/// One traced tick: the truth, the base link, what touches the ground.
type TraceRow = (SimTruth, usize, Option<(usize, bool)>);

/// SimBoard, keeping what only the simulator knows every `every` reads
/// (for `--trace`): the true state, the base link and what touches the ground.
struct Traced {
    board: sim::SimBoard,
    every: u64,
    reads: u64,
    rows: Vec<TraceRow>,
}

impl Board for Traced {
    fn read(&mut self) -> Result<Option<RawSample>, BoardError> {
        let r = self.board.read();
        if self.every > 0 && self.reads.is_multiple_of(self.every) {
            let robot = self.board.robot();
            self.rows
                .push((robot.truth(), robot.base_link(), robot.contact()));
        }
        self.reads += 1;
        r
    }
    fn write(&mut self, cmd: &RawCommand) -> Result<(), BoardError> {
        self.board.write(cmd)
    }
    fn health(&self) -> LinkHealth {
        self.board.health()
    }
    fn hello(&self) -> Option<Hello> {
        self.board.hello()
    }
}

impl SimHooks for Traced {
    fn truth(&self) -> SimTruth {
        self.board.truth()
    }
    fn skip_periods(&mut self, periods: u64) {
        self.board.skip_periods(periods)
    }
}

/// `daemon::run::run_simulated`, with a bus that keeps the playback window.
fn run(
    trajectory: &Trajectory,
    robot: &Robot,
    config: &Config,
    sim: SimParams,
    seed: u64,
    every: u64,
) -> (RunStats, Window, Traced) {
    let calibration = Calibration::default();
    let board = sim::SimBoard::new(sim::SimRobot::new(sim, robot, calibration.clone(), seed))
        .expect("the simulated board handshakes");
    let mut board = Traced {
        board,
        every,
        reads: 0,
        rows: Vec::new(),
    };
    let mut controller = Controller::new(trajectory, config, robot);
    let params = LoopParams::new(calibration, robot, config, seed);
    let mut stats = RunStats::new(params.period_ns);
    let mut window = Window {
        start: None,
        end: (0.0, 0.0),
        every,
        trace: Vec::new(),
        phi0: None,
        frames: Vec::new(),
    };
    run_loop(
        &mut Plant::Simulated(&mut board),
        &mut daemon::timing::SimulatedClock::default(),
        &mut window,
        &mut NoOperator,
        &mut controller,
        &params,
        &mut stats,
    );
    (stats, window, board)
}

fn run_one(
    robot: &Robot,
    sim: SimParams,
    config: &Config,
    trajectory: &Trajectory,
    seed: u64,
) -> Outcome {
    let (stats, w, _) = run(trajectory, robot, config, sim, seed, 0);
    let start = w.start.unwrap_or(w.end);
    let frame_rms = match trajectory {
        Trajectory::Rolling(_) if !w.frames.is_empty() => {
            let n = w.frames.len() as f64;
            (w.frames.iter().map(|e| e * e).sum::<f64>() / n).sqrt()
        }
        _ => f64::NAN,
    };
    Outcome {
        rms_deg: stats.phi_error_rms().unwrap_or(f64::NAN).to_degrees(),
        frame_rms_deg: frame_rms.to_degrees(),
        max_phi_deg: stats.phi_max.to_degrees(),
        motor_j: w.end.0 - start.0,
        magnet_j: w.end.1 - start.1,
        playback_s: stats.running_cycles as f64 * 1e-3,
    }
}

/// Distance the trajectory covers, m: one revolution per revolution, the
/// gait's steps.
fn planned_distance_m(robot: &Robot, t: &Trajectory) -> f64 {
    match t {
        Trajectory::Rolling(r) => {
            f64::from(r.revolutions()) * std::f64::consts::TAU * robot.rolling_radius() / 1000.0
        }
        Trajectory::Gait(g) => g.distance() / 1000.0,
    }
}

/// Replaces `key = …` in `[table]` of a TOML text (`table.key=value`).
fn set_key(text: &str, assignment: &str) -> String {
    let (path, value) = assignment
        .split_once('=')
        .unwrap_or_else(|| panic!("--set {assignment}: expected TABLE.KEY=VALUE"));
    let (table, key) = path
        .split_once('.')
        .unwrap_or_else(|| panic!("--set {assignment}: expected TABLE.KEY=VALUE"));
    let mut current = String::new();
    let mut done = false;
    let out: Vec<String> = text
        .lines()
        .map(|line| {
            let t = line.trim();
            if let Some(name) = t.strip_prefix('[') {
                current = name.trim_end_matches(']').to_string();
            } else if current == table && t.split_once('=').map(|(k, _)| k.trim()) == Some(key) {
                done = true;
                return format!("{key} = {value}");
            }
            line.to_string()
        })
        .collect();
    assert!(done, "--set {assignment}: no key {key} in [{table}]");
    out.join("\n") + "\n"
}

/// Spearman's rank correlation (no ties expected).
fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let rank = |v: &[f64]| {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
        let mut r = vec![0.0; v.len()];
        // Average ranks over ties.
        let mut k = 0;
        while k < idx.len() {
            let mut e = k;
            while e + 1 < idx.len() && v[idx[e + 1]] == v[idx[k]] {
                e += 1;
            }
            for &i in &idx[k..=e] {
                r[i] = (k + e) as f64 / 2.0;
            }
            k = e + 1;
        }
        r
    };
    let (ra, rb) = (rank(a), rank(b));
    let n = a.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

fn ratio(a: f64, b: f64) -> f64 {
    (a / b).max(b / a)
}

fn trace(robot: &Robot, sim: SimParams, config: &Config, name: &str, seed: u64, every: u64) {
    let cache = traj::PathCache::new(traj::default_cache_dir());
    let t = traj::load(name, robot, &cache, model::Objective::MinArticulation)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .trajectory;
    let (stats, w, board) = run(&t, robot, config, sim, seed, every);
    println!(
        "# {name}, seed {seed}: max φ − φ0 {:.1}°",
        stats.phi_max.to_degrees()
    );
    println!(
        "t_s mode phi_ref phi psi_meas | base contact phi_true phi_dot psi_true L_mm | \
         theta_ref[3] theta[3] duty[3] motor_a travel_mm"
    );
    let phi0 = w.trace.first().map_or(0.0, |s| s.phi_true);
    let d = f64::to_degrees;
    for (s, (truth, base, contact)) in w.trace.iter().zip(&board.rows) {
        println!(
            "{:.2} {} {:.1} {:.1} {:.1} | {} {} {:.1} {:.1} {:.1} {:.2} | {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.3} {:.1}",
            s.t_run_ns as f64 * 1e-9,
            s.mode,
            d(s.phi_ref),
            d(s.phi_true - phi0),
            d(s.psi),
            base,
            match contact {
                Some((g, false)) => format!("arc{g}"),
                Some((g, true)) => format!("corner{g}"),
                None => "-".into(),
            },
            d(truth.phi),
            d(truth.phi_dot),
            d(truth.cg_angle),
            truth.cg_length_mm,
            d(s.theta_ref[0]),
            d(s.theta_ref[1]),
            d(s.theta_ref[2]),
            d(s.theta_meas[0]),
            d(s.theta_meas[1]),
            d(s.theta_meas[2]),
            s.duty[0],
            s.duty[1],
            s.duty[2],
            s.motor_current_a,
            s.travel_mm,
        );
    }
}

fn main() {
    let (mut seeds, mut gait_seeds) = (5u64, 10u64);
    let mut sim_text = sim::DEFAULT_SIM_TOML.to_string();
    let mut sets = Vec::new();
    let mut config = Config::default_config();
    let (mut gaits, mut summary) = (true, false);
    let mut only: Vec<String> = Vec::new();
    let (mut trace_name, mut trace_seed, mut every) = (None, 1u64, 100u64);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--seeds" => seeds = value().parse().expect("--seeds N"),
            "--gait-seeds" => gait_seeds = value().parse().expect("--gait-seeds N"),
            "--sim" => {
                let f = value();
                sim_text = std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{f}: {e}"));
            }
            "--set" => sets.push(value()),
            "--config" => {
                let f = value();
                let text = std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{f}: {e}"));
                config = Config::from_toml_str(&text).unwrap_or_else(|e| panic!("{f}: {e}"));
            }
            "--kp" => {
                let k: f64 = value().parse().expect("--kp K");
                config.control.kp_per_deg = [k; 3];
            }
            "--no-gaits" => gaits = false,
            "--only" => only = value().split(',').map(str::to_string).collect(),
            "--summary" => summary = true,
            "--trace" => trace_name = Some(value()),
            "--seed" => trace_seed = value().parse().expect("--seed S"),
            "--every" => every = value().parse().expect("--every MS"),
            other => panic!("unknown argument {other}"),
        }
    }
    for s in &sets {
        sim_text = set_key(&sim_text, s);
    }
    let sim = SimParams::from_toml_str(&sim_text).unwrap_or_else(|e| panic!("--sim/--set: {e}"));
    let robot = Robot::default_rdb();
    if let Some(name) = trace_name {
        return trace(&robot, sim, &config, &name, trace_seed, every.max(1));
    }
    let cache = traj::PathCache::new(traj::default_cache_dir());
    // Trajectories first (path generation is the slow part, once per L).
    let mut jobs = Vec::new();
    for (li, l) in LENGTHS_MM.iter().enumerate() {
        for (ri, rate) in RATES_DPS.iter().enumerate() {
            let name = format!("{l}mm_{rate}dps");
            if !only.is_empty() && !only.contains(&name) {
                continue;
            }
            let t = traj::load(&name, &robot, &cache, model::Objective::MinArticulation)
                .unwrap_or_else(|e| panic!("{name}: {e}"))
                .trajectory;
            for seed in 1..=seeds {
                jobs.push((li, ri, t.clone(), seed));
            }
        }
    }
    if gaits {
        for (gi, name) in GAITS.iter().enumerate() {
            let t = traj::load(name, &robot, &cache, model::Objective::MinArticulation)
                .unwrap_or_else(|e| panic!("{name}: {e}"))
                .trajectory;
            for seed in 1..=gait_seeds {
                jobs.push((4, gi, t.clone(), seed));
            }
        }
    }
    let wall = std::time::Instant::now();
    let results: Vec<(usize, usize, Outcome, f64)> =
        traj::parallel_map(&jobs, |_, (li, ri, t, seed)| {
            let o = run_one(&robot, sim, &config, t, *seed);
            (*li, *ri, o, planned_distance_m(&robot, t))
        });
    let wall_s = wall.elapsed().as_secs_f64();

    let cell = |li: usize, ri: usize| results.iter().filter(move |r| r.0 == li && r.1 == ri);
    let mean = |v: Vec<f64>| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let majority = |n: usize, of: u64| 2 * n as u64 > of;
    let successes = |li, ri| cell(li, ri).filter(|r| r.2.max_phi_deg > 330.0).count();
    // The paper's Table 2 is one run of each five filmed ("still frame
    // analysis was used on one of each set of five experiments"): the
    // cell's median run stands for it.
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        match v.len() {
            0 => f64::NAN,
            n if n % 2 == 1 => v[n / 2],
            n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
        }
    };
    // Tracking is compared where a run rolled the revolution: the median of
    // the cell's successful runs (of all, when none succeeded).
    let rms = |li, ri| {
        let ok: Vec<f64> = cell(li, ri)
            .filter(|r| r.2.max_phi_deg > 330.0)
            .map(|r| r.2.frame_rms_deg)
            .collect();
        if ok.is_empty() {
            median(cell(li, ri).map(|r| r.2.frame_rms_deg).collect())
        } else {
            median(ok)
        }
    };
    let rms_cycles = |li, ri| mean(cell(li, ri).map(|r| r.2.rms_deg).collect());
    let jpm = |li, ri| mean(cell(li, ri).map(|r| r.2.motor_j / r.3).collect());

    // Scorecard.
    let mut t3_agree = 0;
    let (mut sim4, mut paper4) = (Vec::new(), Vec::new());
    let mut t4_worst: f64 = 0.0;
    let mut t2_worst: f64 = 0.0;
    for li in 0..4 {
        for ri in 0..3 {
            let (s, p) = (successes(li, ri), PAPER_SUCCESS[ri][li]);
            let (sim_ok, paper_ok) = (majority(s, seeds), p >= 3);
            t3_agree += usize::from(sim_ok == paper_ok);
            sim4.push(jpm(li, ri));
            paper4.push(PAPER_J_PER_M[ri][li]);
            t4_worst = t4_worst.max(ratio(jpm(li, ri), PAPER_J_PER_M[ri][li]));
            if sim_ok && paper_ok {
                t2_worst = t2_worst.max(ratio(rms(li, ri), PAPER_RMS[ri][li]));
            }
        }
    }
    let rho = spearman(&sim4, &paper4);
    let gait = |gi: usize| {
        let runs: Vec<_> = cell(4, gi).collect();
        let m = mean(runs.iter().map(|r| r.2.motor_j / r.3).collect());
        let g = mean(runs.iter().map(|r| r.2.magnet_j / r.3).collect());
        let v = mean(runs.iter().map(|r| r.3 / r.2.playback_s).collect());
        [m, g, m + g, v]
    };
    // The paper's "efficient rolling" is its least energy per metre.
    let rolling_best = sim4.iter().copied().fold(f64::INFINITY, f64::min);
    let line = if gaits {
        let (f, w) = (gait(0), gait(1));
        format!(
            "T3 {t3_agree}/12 | T4 rho {rho:.2} worst {t4_worst:.2}x | T2 worst {t2_worst:.2}x | \
             T5 roll/flip {:.2} flip {:.0}/{:.0}/{:.0} J/m {:.3} m/s inch {:.0}/{:.0}/{:.0} J/m {:.3} m/s | {wall_s:.1} s",
            rolling_best / f[2],
            f[0],
            f[1],
            f[2],
            f[3],
            w[0],
            w[1],
            w[2],
            w[3]
        )
    } else {
        format!(
            "T3 {t3_agree}/12 | T4 rho {rho:.2} worst {t4_worst:.2}x | T2 worst {t2_worst:.2}x | {wall_s:.1} s"
        )
    };
    if summary {
        // Table 3 compactly: per rate, the successes at 2, 4, 6, 8 mm.
        let t3: Vec<String> = RATES_DPS
            .iter()
            .enumerate()
            .map(|(ri, rate)| {
                let row: String = (0..4).map(|li| successes(li, ri).to_string()).collect();
                format!("{rate}:{row}")
            })
            .collect();
        // What daemon/tests/paper_outcomes.rs pins (seed 1): 8 mm at 10 and
        // 30 °/s succeed, 2 mm at 10 °/s does not.
        let seed1 =
            |li: usize, ri: usize| cell(li, ri).next().map_or(f64::NAN, |r| r.2.max_phi_deg);
        let pinned = seed1(3, 2) > 330.0 && seed1(3, 0) > 330.0 && seed1(0, 2) < 330.0;
        println!(
            "{} | {line} | {} | pinned {}",
            sets.join(" "),
            t3.join(" "),
            if pinned { "ok" } else { "FAIL" }
        );
        return;
    }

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
    header("Table 2: rolling-angle error RMS (deg), 12 still frames, median successful run");
    for (ri, rate) in RATES_DPS.iter().enumerate() {
        print!("  {rate:>2}°/s ");
        for li in 0..4 {
            print!("| {:>6.0} ({:>4.0}) ", rms(li, ri), PAPER_RMS[ri][li]);
        }
        println!();
    }
    header("Table 2b: over every cycle of playback (rdbd's run report), mean of the runs");
    for (ri, rate) in RATES_DPS.iter().enumerate() {
        print!("  {rate:>2}°/s ");
        for li in 0..4 {
            print!(
                "| {:>6.0} ({:>4.0}) ",
                rms_cycles(li, ri),
                PAPER_RMS[ri][li]
            );
        }
        println!();
    }
    header(&format!(
        "Table 3: successes (max φ − φ0 > 330°) out of {seeds}, paper out of 5"
    ));
    for (ri, rate) in RATES_DPS.iter().enumerate() {
        print!("  {rate:>2}°/s ");
        for li in 0..4 {
            print!("| {:>6} ({:>4}) ", successes(li, ri), PAPER_SUCCESS[ri][li]);
        }
        println!();
    }
    header("Table 4: motor energy per metre (J/m, one revolution)");
    for (ri, rate) in RATES_DPS.iter().enumerate() {
        print!("  {rate:>2}°/s ");
        for li in 0..4 {
            print!("| {:>6.0} ({:>4.0}) ", jpm(li, ri), PAPER_J_PER_M[ri][li]);
        }
        println!();
    }
    if gaits {
        println!("Table 5: walking, {gait_seeds} seeds each; sim (paper)");
        println!("  gait     | motor J/m  | magnet J/m | total J/m  | speed m/s");
        for (gi, (name, paper)) in GAITS.iter().zip([PAPER_FLIP, PAPER_INCHWORM]).enumerate() {
            let g = gait(gi);
            println!(
                "  {name:<8} | {:>4.0} ({:>3.0}) | {:>4.0} ({:>3.0}) | {:>4.0} ({:>3.0}) | {:.3} ({:.3})",
                g[0], paper[0], g[1], paper[1], g[2], paper[2], g[3], paper[3]
            );
        }
    }
    println!("\nScorecard: {line}");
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
