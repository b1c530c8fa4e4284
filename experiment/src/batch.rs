//! A grid on the simulated robot: every run through the real loop and
//! controller in batch mode on the simulated clock (as
//! [`daemon::run::run_simulated`]), the runs spread over every core, each with
//! its own seed, and the rolling angle kept over time for Fig. 6.
//!
//! How the runs of one cell differ is whatever the simulator's parameters and
//! a run's seed make of them: `sim::SimRobot::new(params, robot, calibration,
//! seed)` draws the run's perturbations (the `[perturbation]` table of
//! drivers/sim/config/sim.toml) and its sensor noise from the seed.

use super::grid::{Cell, GridSpec, RunSpec};
use super::ExperimentError;
use daemon::bus::Bus;
use daemon::config::Config;
use daemon::controller::{Controller, Fault};
use daemon::report::{ReportContext, RunReport, StillFrame};
use daemon::run::requests::NoOperator;
use daemon::run::{run_loop, LoopParams};
use daemon::setup::SetupError;
use daemon::stats::RunStats;
use drivers::{Board, Calibration, LinkHealth, Plant, SimulatedBoard};
use ipc::{Event, Mode, State};
use model::{JointPath, Objective, Robot, Trajectory};

/// The rolling angle of a run at one instant, for Fig. 6.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TracePoint {
    /// Since playback started, s.
    pub t_s: f64,
    /// True φ − φ₀, degrees.
    pub phi_deg: f64,
    /// φ_ref during playback, degrees; `None` after it.
    pub phi_ref_deg: Option<f64>,
}

/// Fig. 6's sampling interval: 10 per second (the paper read 12 still
/// frames per revolution, every 1-3 s).
pub const TRACE_INTERVAL_NS: u64 = 100_000_000;

/// The paper's still frames: 12 per revolution of φ_ref (Section IV.A).
pub const STILL_FRAME_DEG: f64 = 30.0;

/// A bus that keeps the true rolling angle from the start of playback, every
/// [`TRACE_INTERVAL_NS`], the paper's still frames (the first cycle of
/// playback where φ_ref reaches each multiple of [`STILL_FRAME_DEG`]; the
/// last cycle of playback for the one it ends at), and
/// the energy counters at the first and the last cycle of playback; it
/// drops everything else.
#[derive(Debug, Default)]
struct PhiTrace {
    phi0: Option<f64>,
    running_since_ns: Option<u64>,
    next_ns: u64,
    points: Vec<TracePoint>,
    frames: Vec<StillFrame>,
    /// The latest cycle in Running (time since playback started, φ_ref,
    /// φ − φ₀) and φ_ref's step to it from the cycle before.
    last_running: Option<(u64, f64, f64, f64)>,
    /// Playback has ended (the first cycle out of Running after it).
    ended: bool,
    /// (motor J, magnet J) at the first and the latest cycle in Running.
    energy_window: Option<((f64, f64), (f64, f64))>,
}

impl Bus for PhiTrace {
    fn publish_state(&mut self, s: &State) {
        let running = Mode::from_u8(s.mode) == Some(Mode::Running);
        if running {
            let now = (s.motor_energy_j, s.magnet_energy_j);
            let first = self.energy_window.map_or(now, |w| w.0);
            self.energy_window = Some((first, now));
        }
        let Some(phi) = s.truth() else { return };
        let phi0 = *self.phi0.get_or_insert(phi);
        let start = match self.running_since_ns {
            Some(t) => t,
            None if running => *self.running_since_ns.insert(s.t_run_ns),
            None => return,
        };
        let since = s.t_run_ns - start;
        let frame = self.frames.len() as u32 + 1;
        let target = (STILL_FRAME_DEG * f64::from(frame)).to_radians();
        if running && s.phi_ref.is_finite() {
            if s.phi_ref >= target - 1e-9 {
                self.frames.push(StillFrame {
                    frame,
                    t_s: since as f64 * 1e-9,
                    phi_ref_deg: s.phi_ref.to_degrees(),
                    phi_deg: (phi - phi0).to_degrees(),
                });
            }
            let step = self
                .last_running
                .map_or(0.0, |(_, prev, _, _)| (s.phi_ref - prev).abs());
            self.last_running = Some((since, s.phi_ref, (phi - phi0).to_degrees(), step));
        } else if !running && !self.ended {
            self.ended = true;
            // The trajectory's last sample (φ_ref = 360°) is where playback
            // ends, so no Running cycle reaches it: its last cycle, one step
            // short, is that frame. A run ended early is not one step short.
            if let Some((t, phi_ref, phi_deg, step)) = self.last_running {
                if phi_ref < target - 1e-9 && phi_ref + step >= target - 1e-9 {
                    self.frames.push(StillFrame {
                        frame,
                        t_s: t as f64 * 1e-9,
                        phi_ref_deg: phi_ref.to_degrees(),
                        phi_deg,
                    });
                }
            }
        }
        if since < self.next_ns {
            return;
        }
        self.next_ns = since + TRACE_INTERVAL_NS - since % TRACE_INTERVAL_NS;
        self.points.push(TracePoint {
            t_s: since as f64 * 1e-9,
            phi_deg: (phi - phi0).to_degrees(),
            phi_ref_deg: (running && !s.phi_ref.is_nan()).then(|| s.phi_ref.to_degrees()),
        });
    }

    fn publish_event(&mut self, _: &Event) {}
}

/// What one batch run ended with.
#[derive(Debug, Clone)]
pub struct SimulatedRun {
    pub stats: RunStats,
    pub health: LinkHealth,
    pub fault: Fault,
    pub stopped: bool,
    pub trace: Vec<TracePoint>,
    /// The paper's still frames of the rolling angle.
    pub frames: Vec<StillFrame>,
    /// Energy drawn during playback, (motors J, magnets J); `None` if the
    /// trajectory never played.
    pub playback_energy_j: Option<(f64, f64)>,
}

/// The loop of a batch run on `board`, publishing to `bus`: the
/// controller, loop parameters and simulated clock of
/// [`daemon::run::run_simulated`], with `calibration`. What every batch run
/// (and `rdbd experiment sim-sweep --trace`, over a board that keeps the
/// simulator's internals) goes through. Returns the statistics and the controller's
/// fault and stop.
#[allow(clippy::too_many_arguments)]
pub fn run_on_board<X: Bus + ?Sized>(
    board: &mut dyn SimulatedBoard,
    trajectory: &Trajectory,
    robot: &Robot,
    config: &Config,
    calibration: &Calibration,
    seed: u64,
    bus: &mut X,
) -> (RunStats, Fault, bool) {
    let params = LoopParams::new(calibration.clone(), robot, config, seed);
    let mut controller = Controller::new(trajectory, config, robot, params.period_ns);
    let mut stats = RunStats::new(params.period_ns);
    run_loop(
        &mut Plant::Simulated(board),
        &mut daemon::timing::SimulatedClock::default(),
        bus,
        &mut NoOperator,
        &mut controller,
        &params,
        &mut stats,
    );
    (stats, controller.fault(), controller.stopped())
}

/// The simulated board of a batch run: `sim` with the run's seed.
pub fn sim_board(
    sim: sim::SimParams,
    robot: &Robot,
    calibration: &Calibration,
    seed: u64,
) -> sim::SimBoard {
    sim::SimBoard::new(sim::SimRobot::new(sim, robot, calibration.clone(), seed))
        .expect("the simulated board handshakes")
}

/// [`daemon::run::run_simulated`] with the rolling angle traced: the same
/// board, controller, loop parameters and clock, a bus that keeps φ instead
/// of dropping everything (a test holds the two to the same statistics),
/// and the configuration's `calibration` where `run_simulated` takes the
/// shipped one (a loopback run, `rdbd --config`, takes the file's).
pub fn run_traced(
    trajectory: &Trajectory,
    robot: &Robot,
    config: &Config,
    calibration: &Calibration,
    sim: sim::SimParams,
    seed: u64,
) -> SimulatedRun {
    let mut board = sim_board(sim, robot, calibration, seed);
    // Ten points a second of playback and hold; room for a slow approach.
    let mut trace = PhiTrace {
        points: Vec::with_capacity((trajectory.duration() * 10.0) as usize + 100),
        ..PhiTrace::default()
    };
    let (stats, fault, stopped) = run_on_board(
        &mut board,
        trajectory,
        robot,
        config,
        calibration,
        seed,
        &mut trace,
    );
    SimulatedRun {
        stats,
        health: board.health(),
        fault,
        stopped,
        trace: trace.points,
        frames: trace.frames,
        playback_energy_j: trace.energy_window.map(|(a, b)| (b.0 - a.0, b.1 - a.1)),
    }
}

/// A cell's trajectory, loaded and checked, and its joint path (rolling).
#[derive(Debug, Clone)]
pub struct Prepared {
    pub cell: Cell,
    pub trajectory: Trajectory,
    pub path: Option<JointPath>,
}

/// Every cell's trajectory for `robot`, from the path cache (generated on
/// first use), checked against the robot and the servo of `config` as a
/// live run checks it; a cell that fails is named.
pub fn prepare(
    grid: &GridSpec,
    robot: &Robot,
    config: &Config,
    objective: Objective,
) -> Result<Vec<Prepared>, ExperimentError> {
    prepare_cells(grid.cells(), robot, config, objective)
}

/// [`prepare`] for some of a grid's cells (`rdbd experiment sim-sweep
/// --only`): a cell left out is neither loaded nor checked, so a servo that
/// cannot follow one cell's path refuses only a selection that runs it.
pub fn prepare_cells(
    cells: impl IntoIterator<Item = Cell>,
    robot: &Robot,
    config: &Config,
    objective: Objective,
) -> Result<Vec<Prepared>, ExperimentError> {
    let cache = traj::PathCache::new(traj::default_cache_dir());
    cells
        .into_iter()
        .map(|cell| {
            let name = cell.name();
            let refused = |problem: String| ExperimentError::Cell {
                cell: name.clone(),
                problem,
            };
            let loaded =
                traj::load(&name, robot, &cache, objective).map_err(|e| refused(e.to_string()))?;
            daemon::setup::check_trajectory(&loaded.trajectory, &name, robot, config).map_err(
                |e| match e {
                    SetupError::Path { problem, .. } => refused(problem.to_string()),
                    other => refused(other.to_string()),
                },
            )?;
            Ok(Prepared {
                cell,
                trajectory: loaded.trajectory,
                path: loaded.path,
            })
        })
        .collect()
}

/// What a batch grid runs with.
pub struct BatchInputs<'a> {
    pub robot: &'a Robot,
    pub config: &'a Config,
    /// The configuration's calibration: the simulated board measures with
    /// it and the loop converts with it, as in a loopback run.
    pub calibration: &'a Calibration,
    pub sim: sim::SimParams,
    /// Every cell the runs play ([`prepare`], or [`prepare_cells`] for some).
    pub cells: &'a [Prepared],
}

/// One run of a batch grid.
#[derive(Debug, Clone)]
pub struct BatchRun {
    pub spec: RunSpec,
    pub report: RunReport,
    pub trace: Vec<TracePoint>,
}

/// How a batch run's board is named in its report.
pub fn batch_board_name(seed: u64) -> String {
    format!("batch simulator, seed {seed}")
}

/// Runs `spec` and makes its report.
pub fn run_one(spec: &RunSpec, inputs: &BatchInputs<'_>) -> BatchRun {
    let prepared = inputs
        .cells
        .iter()
        .find(|p| p.cell == spec.cell)
        .expect("every run's cell was prepared");
    let t = &prepared.trajectory;
    let run = run_traced(
        t,
        inputs.robot,
        inputs.config,
        inputs.calibration,
        inputs.sim,
        spec.seed,
    );
    let report = RunReport::new(
        &run.stats,
        ReportContext {
            trajectory: &spec.cell.name(),
            board: batch_board_name(spec.seed),
            run_id: spec.seed,
            end: daemon::report::end_text(run.fault, run.stopped),
            full_distance_m: daemon::report::paper_distance_m(t, inputs.robot),
            full_duration_s: t.duration(),
            health: run.health,
            realtime: daemon::rt::RtStatus::default(),
        },
    );
    let report = match run.playback_energy_j {
        Some((motor, magnet)) => report.with_playback_energy(motor, magnet),
        None => report,
    };
    let report = if spec.cell.is_rolling() {
        report.with_still_frames(run.frames)
    } else {
        report
    };
    BatchRun {
        spec: *spec,
        report,
        // φ is frozen while walking: nothing for Fig. 6.
        trace: if spec.cell.is_rolling() {
            run.trace
        } else {
            Vec::new()
        },
    }
}

/// Every run of `specs` on every core, the longest first (so that no core
/// is left with a long run at the end); `progress(done, spec)` after each
/// run finishes, from the worker that ran it. The results in `specs`' order.
pub fn run_batch(
    specs: &[RunSpec],
    inputs: &BatchInputs<'_>,
    progress: impl Fn(usize, &RunSpec) + Sync,
) -> Vec<BatchRun> {
    let duration = |s: &RunSpec| {
        inputs
            .cells
            .iter()
            .find(|p| p.cell == s.cell)
            .map_or(0.0, |p| p.trajectory.duration())
    };
    let mut order: Vec<usize> = (0..specs.len()).collect();
    order.sort_by(|&a, &b| duration(&specs[b]).total_cmp(&duration(&specs[a])));
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results = traj::parallel_map(&order, |_, &i| {
        let run = run_one(&specs[i], inputs);
        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress(n, &specs[i]);
        (i, run)
    });
    let mut out: Vec<Option<BatchRun>> = vec![None; specs.len()];
    for (i, run) in results {
        out[i] = Some(run);
    }
    out.into_iter().map(|r| r.expect("every run ran")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trajectory(name: &str, robot: &Robot) -> Trajectory {
        traj::load(
            name,
            robot,
            &traj::PathCache::disabled(),
            Objective::MinArticulation,
        )
        .unwrap()
        .trajectory
    }

    /// The traced run is `run_simulated`, bit for bit, plus the trace.
    #[test]
    fn a_traced_run_is_run_simulated_with_a_trace() {
        let robot = Robot::default_rdb();
        let config = Config::default_config();
        let t = trajectory("8mm_30dps", &robot);
        let sim = sim::SimParams::default();
        let plain = daemon::run::run_simulated(&t, &robot, &config, sim, 7);
        let traced = run_traced(&t, &robot, &config, &Calibration::default(), sim, 7);
        let s = &traced.stats;
        assert_eq!(s.executed, plain.executed);
        assert_eq!(s.motor_energy_j.to_bits(), plain.motor_energy_j.to_bits());
        assert_eq!(s.phi_max.to_bits(), plain.phi_max.to_bits());
        assert_eq!(s.phi_error_sq.to_bits(), plain.phi_error_sq.to_bits());
        assert_eq!(s.final_mode, plain.final_mode);

        // 12 s of playback and 2 s of hold at 10 Hz, from t = 0.
        let tr = &traced.trace;
        assert!((140..=142).contains(&tr.len()), "{} points", tr.len());
        assert_eq!(tr[0].t_s, 0.0);
        assert!((tr[1].t_s - 0.1).abs() < 1e-9);
        assert_eq!(tr[0].phi_ref_deg, Some(0.0));
        let during = tr.iter().filter(|p| p.phi_ref_deg.is_some()).count();
        assert!((119..=121).contains(&during), "{during} points in playback");
        let last_ref = tr.iter().rev().find_map(|p| p.phi_ref_deg).unwrap();
        assert!(last_ref > 355.0, "{last_ref}");
        // The still frames: φ_ref at 30°, 60°, … 360° (the last cycle of
        // playback, one step short of it), 12 a revolution as the paper's.
        let fr = &traced.frames;
        assert_eq!(fr.len(), 12, "{fr:?}");
        for (k, f) in fr.iter().enumerate() {
            assert_eq!(f.frame, k as u32 + 1);
            let at = 30.0 * f64::from(f.frame);
            assert!(
                f.phi_ref_deg >= at - 0.1 && f.phi_ref_deg < at + 1.0,
                "{f:?}"
            );
            assert!(f.t_s > 0.0 && f.t_s <= 12.0, "{f:?}");
        }
        // The trace's maximum is the run's (to within the sampling).
        let max = tr.iter().map(|p| p.phi_deg).fold(f64::MIN, f64::max);
        assert!(max <= s.phi_max.to_degrees() + 1e-9);
        // Playback draws energy, but not all of the run's (approach, hold).
        let (motor, magnet) = traced.playback_energy_j.unwrap();
        assert!(
            motor > 0.0 && motor < s.motor_energy_j,
            "{motor} of {}",
            s.motor_energy_j
        );
        assert!(magnet <= s.magnet_energy_j);
    }

    #[test]
    fn the_batch_keeps_the_runs_order_and_reports_each() {
        let robot = Robot::default_rdb();
        let config = Config::default_config();
        let grid = crate::grid::Selection {
            lengths: Some(vec!["8".into()]),
            rates: Some(vec!["30".into()]),
            gaits: Some(vec!["flip".into()]),
            runs: Some(2),
            seed: None,
        }
        .apply(GridSpec::paper())
        .unwrap();
        let cells = prepare(&grid, &robot, &config, Objective::MinArticulation).unwrap();
        let inputs = BatchInputs {
            robot: &robot,
            config: &config,
            calibration: &Calibration::default(),
            sim: sim::SimParams::default(),
            cells: &cells,
        };
        let specs = grid.runs();
        let seen = std::sync::Mutex::new(Vec::new());
        let runs = run_batch(&specs, &inputs, |n, s| {
            seen.lock().unwrap().push((n, s.key()))
        });
        assert_eq!(runs.len(), 4);
        for (r, s) in runs.iter().zip(&specs) {
            assert_eq!(r.spec, *s);
            assert_eq!(r.report.trajectory, s.cell.name());
            assert_eq!(r.report.run_id, s.seed);
        }
        let mut seen = seen.into_inner().unwrap();
        seen.sort();
        assert_eq!(seen.iter().map(|s| s.0).collect::<Vec<_>>(), [1, 2, 3, 4]);
        // The gait walks: no rolling angle, its steps instead, no trace.
        let flip = &runs[2].report;
        assert_eq!(flip.success, None);
        assert_eq!(flip.walking.map(|w| w.steps), Some(6));
        assert!(runs[2].trace.is_empty());
        assert!(runs[0].report.success.is_some());
    }
}
