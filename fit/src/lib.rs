//! `rdbd fit`: the simulator's parameters identified from recorded runs. Each
//! recording's commands are played into a simulator built from candidate
//! parameters ([`replay::into_sim::play_commands`], the `--into-sim`
//! machinery), and the selected parameters ([`keys`]) are fitted so that the
//! simulated sensors follow the recorded ones; the result ([`FitReport`])
//! gives each value with an interval, says which the data cannot identify,
//! and is written as a sim.toml that `--sim-config` takes ([`write_sim_toml`]).
//!
//! [`paper`] (`rdbd fit --paper`) fits the same keys to the paper's Tables
//! 2-4 instead: the simulated grid of rdb-experiment on training base
//! seeds, Nelder-Mead on a continuous surrogate of the scorecard, the
//! scorecard reported on held-out seeds (its module doc says why).
//!
//! Depends on rdb-replay's into-sim and recording reader, rdb-sim, rdb-model
//! and rdb-drivers' calibration; the fit to recordings runs no loop (the
//! recorded commands are played as recorded); the fit to the paper runs
//! rdb-experiment's batch (the daemon's loop on the simulated clock).
//!
//! The optimiser of the fit to recordings is the levenberg-marquardt crate (MINPACK's lmder, on
//! nalgebra 0.34, the workspace's nalgebra too). Least squares fits the problem's shape:
//! residuals per sample, a few parameters, and every evaluation a whole
//! simulation, so the few tens of evaluations Levenberg-Marquardt takes
//! matter against the hundreds CMA-ES would; its Jacobian at the optimum is
//! the one the intervals need. The objective is not smooth (Coulomb friction
//! sticks and slips, the ADC rounds to counts), so the Jacobian is a forward
//! difference over a step of [`FD_STEP`] in log space, far wider than one
//! stick-slip or one count, not the analytic one at a point; the residuals
//! are in log-parameter space relative to the start, which keeps every
//! parameter positive and the trust region's first step in proportion.

pub mod keys;
pub mod paper;

use drivers::Calibration;
use ipc::State;
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, Owned};
use replay::recording::Recording;
use sim::SimParams;
use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Forward-difference step of the Jacobian, in log-parameter space (10 %):
/// wide against the jitter of stick-slip and counts.
pub const FD_STEP: f64 = 0.1;

/// How a degree of rolling-angle error counts: 0.1°, about one pot count,
/// so that a degree of rolling weighs as a degree of joint angle (the
/// recorded true φ of a simulator run has no noise of its own).
pub const ROLLING_ANGLE_SCALE_DEG: f64 = 0.1;

/// A parameter is identifiable when its 95 % interval (±2σ in log space)
/// is within ±10 % and no other fitted parameter correlates with it
/// beyond [`MAX_CORRELATION`].
pub const MAX_RELATIVE_HALF_WIDTH: f64 = 0.10;
pub const MAX_CORRELATION: f64 = 0.95;

/// A fit that follows its recordings ends near a mean square of 1 (the
/// residuals are the sensors' noise); one that ends above this (3× the
/// noise's RMS) did not: a local minimum, or physics the simulator lacks.
pub const FAR_ABOVE_NOISE: f64 = 9.0;

/// The further starts of a fit that ends far above the noise: the first
/// start with one parameter at a time divided, then multiplied, by this
/// (the paper fit's first simplex steps by the same factor).
pub const RESTART_FACTOR: f64 = 1.5;

/// Why a fit could not run.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error(transparent)]
    Recording(#[from] replay::recording::RecordingError),
    #[error(transparent)]
    Replay(#[from] replay::ReplayError),
    #[error(transparent)]
    Key(#[from] keys::KeyError),
    #[error(
        "{}: the recording has no fresh board sample (joint angles and motor current) to fit to",
        path.display()
    )]
    NoSamples { path: PathBuf },
    #[error("{}: the simulator did not start: {source}", path.display())]
    Simulator {
        path: PathBuf,
        source: drivers::BoardError,
    },
    #[error(
        "{key} is {value} in the start parameters: a fit in log space needs a positive start \
         (set one in --sim-config START.toml)"
    )]
    NotPositive { key: &'static str, value: f64 },
    #[error("--hold-out {hold_out} of {files} recordings leaves none to fit to")]
    HoldOut { hold_out: usize, files: usize },
    #[error("the fitted parameters are not valid: {0}")]
    Invalid(#[from] sim::SimError),
    #[error("{what}: {why}")]
    SimToml { what: String, why: String },
    #[error(
        "--test-seeds and --train-seeds share base seed(s) {}: a held-out seed must be one the fit never saw",
        seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")
    )]
    SeedsOverlap { seeds: Vec<u64> },
    #[error("--weights {value:?}: {why}")]
    Weights { value: String, why: String },
    #[error("{flag} {value:?}: {why}")]
    Seeds {
        flag: &'static str,
        value: String,
        why: String,
    },
    #[error(
        "rdbd fit --paper fits to Tables 2, 3 and 4: the selection has no rolling cell of the paper's grid"
    )]
    NoPaperCell,
}

/// One recording, ready to be simulated: its cycles, what its ADC counts
/// mean, and the scale of each residual.
pub struct Case {
    pub path: PathBuf,
    states: Vec<State>,
    robot: model::Robot,
    calibration: Calibration,
    seed: u64,
    /// The residual block of each fresh recorded sample, by state index.
    slots: Vec<Option<usize>>,
    samples: usize,
    /// Whether the recording has the true rolling angle (a simulator run).
    pub has_rolling_angle: bool,
    /// Per channel (joints 0-2, motor current, rolling angle): the scale a
    /// difference is divided by, in deg or A.
    scales: Vec<f64>,
}

/// The channels of a residual block, in order, with their units.
pub const CHANNELS: [(&str, &str); 5] = [
    ("joint 0", "deg"),
    ("joint 1", "deg"),
    ("joint 2", "deg"),
    ("motor current", "A"),
    ("rolling angle", "deg"),
];

impl Case {
    /// Reads `path`; the residuals are scaled by the sensor noise of
    /// `assumed` (its `[sensors]`) and one count's rounding.
    pub fn load(path: &Path, assumed: &SimParams) -> Result<Case, FitError> {
        let recording = Recording::load(path)?;
        if let Some(cut) = &recording.cut {
            tracing::warn!("{}: {cut}", path.display());
        }
        let setup = replay::into_sim::recorded_sim_setup(&recording)?;
        let mut slots = vec![None; recording.states.len()];
        let mut samples = 0;
        for (i, s) in recording.states.iter().enumerate() {
            if s.read_outcome == ipc::ReadOutcome::Fresh as u8 {
                slots[i] = Some(samples);
                samples += 1;
            }
        }
        if samples == 0 {
            return Err(FitError::NoSamples {
                path: path.to_owned(),
            });
        }
        let has_rolling_angle = recording.states.iter().any(|s| s.has_truth != 0);
        let cal = &setup.calibration;
        // One count, and the noise plus rounding (uniform: 1/12 count²).
        let pot_deg = |j: usize| {
            let (a, b) = (cal.joint_angles([2048; 3]), cal.joint_angles([2049; 3]));
            (b[j] - a[j]).to_degrees().abs()
        };
        let shunt_a = (cal.currents(2049, 0).0 - cal.currents(2048, 0).0).abs();
        let sensors = assumed.sensors;
        let pot_sd = (sensors.pot_noise_counts.powi(2) + 1.0 / 12.0).sqrt();
        let shunt_sd = (sensors.shunt_noise_counts.powi(2) + 1.0 / 12.0).sqrt();
        let mut scales: Vec<f64> = (0..3).map(|j| pot_deg(j) * pot_sd).collect();
        scales.push(shunt_a * shunt_sd);
        if has_rolling_angle {
            scales.push(ROLLING_ANGLE_SCALE_DEG);
        }
        Ok(Case {
            path: path.to_owned(),
            states: recording.states,
            robot: setup.robot,
            calibration: setup.calibration,
            seed: setup.seed,
            slots,
            samples,
            has_rolling_angle,
            scales,
        })
    }

    /// Channels per sample.
    fn channels(&self) -> usize {
        self.scales.len()
    }

    /// Residuals: simulated − recorded over every fresh sample, each
    /// divided by its channel's scale, sample by sample.
    pub fn residuals(&self, params: SimParams) -> Result<Vec<f64>, FitError> {
        let k = self.channels();
        let mut r = vec![0.0; self.samples * k];
        let cal = &self.calibration;
        replay::into_sim::play_commands(&self.states, params, &self.robot, cal, self.seed, |p| {
            let Some(slot) = self.slots[p.index] else {
                return;
            };
            let block = &mut r[slot * k..(slot + 1) * k];
            // The model's joint angles before the pots' noise and
            // rounding: a count that flips is not a change of the fit.
            let (a, b) = (p.truth.theta, cal.joint_angles(p.recorded.pots));
            for j in 0..3 {
                block[j] = (a[j] - b[j]).to_degrees() / self.scales[j];
            }
            let (sm, _) = cal.currents(p.simulated.motor_shunt, p.simulated.magnet_shunt);
            let (rm, _) = cal.currents(p.recorded.motor_shunt, p.recorded.magnet_shunt);
            block[3] = (sm - rm) / self.scales[3];
            if self.has_rolling_angle && p.state.has_truth != 0 {
                block[4] = (p.truth.phi - p.state.phi_true).to_degrees() / self.scales[4];
            }
        })
        .map_err(|source| FitError::Simulator {
            path: self.path.clone(),
            source,
        })?;
        // A diverged simulation is a bad fit, not a reason to stop.
        for x in &mut r {
            if !x.is_finite() {
                *x = 1e6;
            }
        }
        Ok(r)
    }

    /// RMS of each channel, in its unit, of `residuals` (this case's).
    pub fn channel_rms(&self, residuals: &[f64]) -> Vec<(usize, f64)> {
        let k = self.channels();
        (0..k)
            .map(|c| {
                let sq: f64 = residuals.iter().skip(c).step_by(k).map(|x| x * x).sum();
                (c, (sq / self.samples as f64).sqrt() * self.scales[c])
            })
            .collect()
    }
}

/// `f(0..jobs)` over every core, in order.
pub fn parallel_map<T: Send>(jobs: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(jobs.max(1));
    let next = AtomicUsize::new(0);
    let mut out: Vec<(usize, T)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= jobs {
                            return done;
                        }
                        done.push((i, f(i)));
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a fit worker panicked"))
            .collect()
    });
    out.sort_by_key(|(i, _)| *i);
    out.into_iter().map(|(_, t)| t).collect()
}

/// The parameters at `x` (log of each selected value over its start).
fn params_at(start: &SimParams, keys: &[&'static str], x: &[f64]) -> SimParams {
    let mut p = *start;
    for (key, xi) in keys.iter().zip(x) {
        let v = keys::get(start, key).expect("selected keys are known") * xi.exp();
        p = keys::set(&p, key, v).expect("fittable keys take any positive value");
    }
    p
}

/// Every case's residuals at `params`, one simulation per core, concatenated.
fn all_residuals(cases: &[Case], params: SimParams) -> Result<Vec<f64>, FitError> {
    let parts = parallel_map(cases.len(), |i| cases[i].residuals(params));
    let mut r = Vec::new();
    for p in parts {
        r.extend(p?);
    }
    Ok(r)
}

/// The least-squares problem the optimiser sees.
struct Problem<'a> {
    cases: &'a [Case],
    start: SimParams,
    keys: &'a [&'static str],
    x: DVector<f64>,
    /// The residuals at the last few `x` the optimiser tried (it goes back
    /// to the best after a rejected step).
    seen: RefCell<Vec<(DVector<f64>, DVector<f64>)>>,
    error: RefCell<Option<FitError>>,
    evaluations: AtomicUsize,
}

impl Problem<'_> {
    fn residuals_at(&self, x: &[f64]) -> Option<Vec<f64>> {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        match all_residuals(self.cases, params_at(&self.start, self.keys, x)) {
            Ok(r) => Some(r),
            Err(e) => {
                self.error.replace(Some(e));
                None
            }
        }
    }

    /// The Jacobian at `x` by forward differences, every (parameter,
    /// recording) simulation a job of its own.
    fn jacobian_at(&self, r0: &DVector<f64>) -> Option<DMatrix<f64>> {
        let n = self.keys.len();
        let cases = self.cases.len();
        // Only what the workers need (the caches are not shared).
        let (all, start, keys, x0) = (self.cases, &self.start, self.keys, self.x.as_slice());
        let columns = parallel_map(n * cases, |job| {
            let (k, c) = (job / cases, job % cases);
            let mut x = x0.to_vec();
            x[k] += FD_STEP;
            all[c].residuals(params_at(start, keys, &x))
        });
        self.evaluations.fetch_add(n, Ordering::Relaxed);
        let mut j = DMatrix::zeros(r0.len(), n);
        let mut parts = columns.into_iter();
        for k in 0..n {
            let mut row = 0;
            for _ in 0..cases {
                let part = match parts.next()? {
                    Ok(p) => p,
                    Err(e) => {
                        self.error.replace(Some(e));
                        return None;
                    }
                };
                for v in part {
                    j[(row, k)] = (v - r0[row]) / FD_STEP;
                    row += 1;
                }
            }
        }
        Some(j)
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.x.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        if let Some((_, r)) = self.seen.borrow().iter().find(|(x, _)| *x == self.x) {
            return Some(r.clone());
        }
        let r = DVector::from_vec(self.residuals_at(self.x.as_slice())?);
        let values: Vec<String> = self
            .keys
            .iter()
            .zip(values(
                &params_at(&self.start, self.keys, self.x.as_slice()),
                self.keys,
            ))
            .map(|(k, v)| format!("{k} = {v:.4e}"))
            .collect();
        tracing::info!(
            "fit: {} simulations, cost {:.4e} at {}",
            self.evaluations.load(Ordering::Relaxed),
            r.norm_squared() / r.len() as f64,
            values.join(", ")
        );
        let mut seen = self.seen.borrow_mut();
        if seen.len() >= 4 {
            seen.remove(0);
        }
        seen.push((self.x.clone(), r.clone()));
        Some(r)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let r0 = self.residuals()?;
        self.jacobian_at(&r0)
    }
}

/// The values of `keys` in `params`.
fn values(params: &SimParams, keys: &[&'static str]) -> Vec<f64> {
    keys.iter()
        .map(|k| keys::get(params, k).expect("selected keys are known"))
        .collect()
}

/// What to fit.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// The selected parameters ([`keys::select`]).
    pub keys: Vec<&'static str>,
    /// The parameters the fit starts from (and keeps for the others).
    pub start: SimParams,
    /// The last this many recordings are held out of the fit.
    pub hold_out: usize,
    /// At most this many simulations per parameter and recording (the
    /// optimiser's patience).
    pub patience: usize,
    /// At most this many further starts ([`further_starts`]) when a fit
    /// ends above [`FAR_ABOVE_NOISE`]; the first that ends below it stops
    /// them, and the least mean square of all is the result.
    pub restarts: usize,
}

/// One start of a fit and where it ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Start {
    /// "the start", or the parameter moved and how ("rolling.viscous_nm_s ÷1.5").
    pub what: String,
    /// Mean squared scaled residual at its end (1 is the sensor noise).
    pub cost: f64,
    pub simulations: usize,
}

/// The further starts in the order they are tried, in log space relative
/// to the first, each with its description: every parameter divided by
/// [`RESTART_FACTOR`], then multiplied, one at a time (2 per parameter).
pub fn further_starts(keys: &[&'static str]) -> Vec<(String, DVector<f64>)> {
    let step = RESTART_FACTOR.ln();
    let n = keys.len();
    keys.iter()
        .enumerate()
        .flat_map(|(k, key)| {
            [(-step, '÷'), (step, '×')].map(|(dx, sign)| {
                let mut x = DVector::zeros(n);
                x[k] = dx;
                (format!("{key} {sign}{RESTART_FACTOR}"), x)
            })
        })
        .collect()
}

impl Fitted {
    /// The 95 % interval as the report and the written header say it, or
    /// `unbounded` for a parameter the data do not bound.
    pub fn interval_text(&self) -> String {
        if self.high.is_finite() && self.low > 0.0 {
            format!("{:.4e}..{:.4e}", self.low, self.high)
        } else {
            "unbounded".to_string()
        }
    }
}

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Fitted {
    pub key: &'static str,
    pub start: f64,
    pub value: f64,
    /// The 95 % interval, ±2σ in log space mapped back.
    pub low: f64,
    pub high: f64,
    /// σ of ln(value).
    pub log_sd: f64,
    /// The largest |correlation| with another fitted parameter, and which.
    pub max_correlation: Option<(&'static str, f64)>,
    pub identifiable: bool,
}

/// The error on a set of recordings, before and after the fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Errors {
    /// Mean squared scaled residual (1 is the sensor noise).
    pub cost_before: f64,
    pub cost_after: f64,
    /// Per channel ([`CHANNELS`]'s index), RMS in its unit, over the
    /// recordings that have it: before, after.
    pub channels: Vec<(usize, f64, f64)>,
}

/// What a fit found.
#[derive(Debug, Clone)]
pub struct FitReport {
    pub fitted: Vec<Fitted>,
    pub params: SimParams,
    pub fit_files: Vec<PathBuf>,
    pub held_out_files: Vec<PathBuf>,
    pub fit_errors: Errors,
    pub held_out_errors: Option<Errors>,
    /// The singular values of the scaled Jacobian at the optimum.
    pub singular_values: Vec<f64>,
    /// The optimiser's reason to stop (on the start the result came from),
    /// and the simulations every start took together.
    pub termination: String,
    pub simulations: usize,
    /// Each start tried, the first one first; more than one when the first
    /// ended above [`FAR_ABOVE_NOISE`].
    pub starts: Vec<Start>,
    /// Which of `starts` the result is.
    pub best_start: usize,
}

fn errors(cases: &[Case], before: &SimParams, after: &SimParams) -> Result<Errors, FitError> {
    let per_case = parallel_map(cases.len() * 2, |job| {
        let p = if job % 2 == 0 { before } else { after };
        cases[job / 2].residuals(*p)
    });
    let (mut cost, mut n) = ([0.0; 2], 0usize);
    let mut sums: Vec<[f64; 3]> = vec![[0.0; 3]; CHANNELS.len()];
    for (job, r) in per_case.into_iter().enumerate() {
        let r = r?;
        let case = &cases[job / 2];
        cost[job % 2] += r.iter().map(|x| x * x).sum::<f64>();
        if job % 2 == 0 {
            n += r.len();
        }
        for (c, rms) in case.channel_rms(&r) {
            sums[c][job % 2] += rms * rms * case.samples as f64;
            if job % 2 == 0 {
                sums[c][2] += case.samples as f64;
            }
        }
    }
    let n = n.max(1) as f64;
    Ok(Errors {
        cost_before: cost[0] / n,
        cost_after: cost[1] / n,
        channels: sums
            .iter()
            .enumerate()
            .filter(|(_, s)| s[2] > 0.0)
            .map(|(c, s)| (c, (s[0] / s[2]).sqrt(), (s[1] / s[2]).sqrt()))
            .collect(),
    })
}

/// Fits `options.keys` to the recordings in `files`.
pub fn fit(files: &[PathBuf], options: &FitOptions) -> Result<FitReport, FitError> {
    if options.hold_out >= files.len() {
        return Err(FitError::HoldOut {
            hold_out: options.hold_out,
            files: files.len(),
        });
    }
    for key in &options.keys {
        let value = keys::get(&options.start, key)?;
        if !(value.is_finite() && value > 0.0) {
            return Err(FitError::NotPositive { key, value });
        }
    }
    let cases = files
        .iter()
        .map(|f| Case::load(f, &options.start))
        .collect::<Result<Vec<_>, _>>()?;
    let (fit_cases, held_out) = cases.split_at(files.len() - options.hold_out);
    let n = options.keys.len();
    let first = minimize_from(fit_cases, options, DVector::zeros(n))?;
    let mut starts = vec![Start {
        what: "the start".into(),
        cost: first.cost,
        simulations: first.simulations,
    }];
    let mut best = first;
    let mut best_start = 0;
    if best.cost.is_nan() || best.cost > FAR_ABOVE_NOISE {
        for (what, x0) in further_starts(&options.keys)
            .into_iter()
            .take(options.restarts)
        {
            tracing::info!(
                "fit: ended at {:.3e} times the noise; starting again with {what}",
                best.cost
            );
            let m = minimize_from(fit_cases, options, x0)?;
            starts.push(Start {
                what,
                cost: m.cost,
                simulations: m.simulations,
            });
            // NaN never wins: a start that followed nothing is not a result.
            let better = m.cost < best.cost || best.cost.is_nan();
            let done = m.cost <= FAR_ABOVE_NOISE;
            if better {
                best = m;
                best_start = starts.len() - 1;
            }
            if done {
                break;
            }
        }
    }
    let Minimized {
        problem,
        termination,
        ..
    } = best;
    let params = params_at(&options.start, &options.keys, problem.x.as_slice());
    let r = problem
        .residuals()
        .expect("the optimum's residuals were computed");
    let j = problem
        .jacobian()
        .ok_or_else(|| problem.error.take().expect("a failed Jacobian says why"))?;
    let (fitted, singular_values) = intervals(&options.keys, &options.start, &params, &r, &j);
    // The intervals' Jacobian counts with the start it was taken at.
    starts[best_start].simulations = problem.evaluations.load(Ordering::Relaxed) * fit_cases.len();
    let fit_errors = errors(fit_cases, &options.start, &params)?;
    let held_out_errors = if held_out.is_empty() {
        None
    } else {
        Some(errors(held_out, &options.start, &params)?)
    };
    Ok(FitReport {
        fitted,
        params,
        fit_files: fit_cases.iter().map(|c| c.path.clone()).collect(),
        held_out_files: held_out.iter().map(|c| c.path.clone()).collect(),
        fit_errors,
        held_out_errors,
        singular_values,
        termination,
        simulations: starts.iter().map(|s| s.simulations).sum(),
        starts,
        best_start,
    })
}

/// One Levenberg-Marquardt run and where it ended.
struct Minimized<'a> {
    problem: Problem<'a>,
    termination: String,
    /// Mean squared scaled residual at the end.
    cost: f64,
    simulations: usize,
}

/// Levenberg-Marquardt from `x0` (log space relative to `options.start`).
fn minimize_from<'a>(
    cases: &'a [Case],
    options: &'a FitOptions,
    x0: DVector<f64>,
) -> Result<Minimized<'a>, FitError> {
    let problem = Problem {
        cases,
        start: options.start,
        keys: &options.keys,
        x: x0,
        seen: RefCell::new(Vec::new()),
        error: RefCell::new(None),
        evaluations: AtomicUsize::new(0),
    };
    let (problem, report) = LevenbergMarquardt::new()
        // Unscaled: the trust region is then in log space itself, its first
        // radius 0.5 (a factor 1.65); MINPACK's scaling by the Jacobian's
        // column norms would shrink it to nothing from x = 0.
        .with_scale_diag(false)
        .with_stepbound(0.5)
        .with_xtol(1e-4)
        .with_ftol(1e-6)
        .with_patience(options.patience.max(1))
        .minimize(problem);
    if let Some(e) = problem.error.take() {
        return Err(e);
    }
    let r = problem
        .residuals()
        .expect("the optimum's residuals were computed");
    let cost = r.norm_squared() / r.len().max(1) as f64;
    let simulations = problem.evaluations.load(Ordering::Relaxed) * cases.len();
    Ok(Minimized {
        problem,
        termination: format!("{:?}", report.termination),
        cost,
        simulations,
    })
}

/// Each parameter's interval from the Jacobian `j` at the optimum:
/// covariance s²(JᵀJ)⁻¹ in log space, s² the residuals' mean square per
/// degree of freedom but at least 1 (the residuals are scaled by the sensor
/// noise: a fit better than the noise does not make the data better). A
/// direction whose singular value is below 1e-9 of the largest has no
/// information: every parameter in it gets an infinite interval.
pub fn intervals(
    keys: &[&'static str],
    start: &SimParams,
    fitted: &SimParams,
    r: &DVector<f64>,
    j: &DMatrix<f64>,
) -> (Vec<Fitted>, Vec<f64>) {
    let (m, n) = (j.nrows(), j.ncols());
    let dof = m.saturating_sub(n).max(1) as f64;
    let s2 = (r.norm_squared() / dof).max(1.0);
    let svd = j.clone().svd(false, true);
    let v_t = svd.v_t.expect("asked for V");
    let largest = svd.singular_values.max();
    let mut cov = DMatrix::<f64>::zeros(n, n);
    let mut unidentified = vec![false; n];
    for (i, &sv) in svd.singular_values.iter().enumerate() {
        let v = v_t.row(i);
        if sv.is_nan() || sv <= 1e-9 * largest {
            for (k, flag) in unidentified.iter_mut().enumerate() {
                *flag |= v[k].abs() > 1e-3;
            }
            continue;
        }
        cov += v.transpose() * v * (s2 / (sv * sv));
    }
    let fitted_values: Vec<Fitted> = (0..n)
        .map(|k| {
            let value = keys::get(fitted, keys[k]).expect("known");
            let log_sd = if unidentified[k] {
                f64::INFINITY
            } else {
                cov[(k, k)].sqrt()
            };
            let max_correlation = (0..n)
                .filter(|&l| l != k)
                .map(|l| {
                    let rho = cov[(k, l)] / (cov[(k, k)] * cov[(l, l)]).sqrt();
                    (keys[l], if rho.is_finite() { rho } else { 1.0 })
                })
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
            let width = (2.0 * log_sd).exp() - 1.0;
            let identifiable = width <= MAX_RELATIVE_HALF_WIDTH
                && max_correlation.is_none_or(|(_, rho)| rho.abs() <= MAX_CORRELATION);
            Fitted {
                key: keys[k],
                start: keys::get(start, keys[k]).expect("known"),
                value,
                // From log_sd, so a parameter the data say nothing of gets
                // 0..inf, not the interval of the other directions.
                low: value * (-2.0 * log_sd).exp(),
                high: value * (2.0 * log_sd).exp(),
                log_sd,
                max_correlation,
                identifiable,
            }
        })
        .collect();
    (fitted_values, svd.singular_values.iter().copied().collect())
}

/// `start_text` (a sim.toml) with `report`'s fitted values, its comments and
/// layout kept, under a header that names the command that made it; checked
/// by parsing it back as `--sim-config` does.
pub fn write_sim_toml(
    start_text: &str,
    report: &FitReport,
    command: &str,
) -> Result<String, FitError> {
    let mut header = format!(
        "# Fitted by `rdbd fit` (rdbd {}):\n#   {command}\n",
        env!("CARGO_PKG_VERSION")
    );
    for f in &report.fitted {
        header += &format!(
            "#   {} = {:.5e} (95 % {}{}), from {:.5e}\n",
            f.key,
            f.value,
            f.interval_text(),
            if f.identifiable {
                ""
            } else {
                ", NOT identifiable"
            },
            f.start
        );
    }
    if let Some(start) = report.starts.get(report.best_start) {
        header += &format!(
            "#   mean square {:.4e} on the fitted recordings (1 = the sensors' noise), from {} of {} start(s)\n",
            report.fit_errors.cost_after,
            start.what,
            report.starts.len()
        );
    }
    header += "#\n";
    let values: Vec<(&str, f64)> = report.fitted.iter().map(|f| (f.key, f.value)).collect();
    Ok(sim_toml_with(start_text, &values, &header)?.0)
}

/// `start_text` (a sim.toml) with `values` set, its comments and layout
/// kept, under `header`; and the parameters it reads back as, checked as
/// `--sim-config` checks a file (so an invalid combination is refused by
/// name before it is simulated or written).
pub fn sim_toml_with(
    start_text: &str,
    values: &[(&str, f64)],
    header: &str,
) -> Result<(String, SimParams), FitError> {
    let bad = |why: String| FitError::SimToml {
        what: "the start sim.toml".into(),
        why,
    };
    let mut doc: toml_edit::DocumentMut = start_text.parse().map_err(|e| bad(format!("{e}")))?;
    for &(key, value) in values {
        let (table, name) = key.split_once('.').expect("dotted keys");
        let item = doc
            .get_mut(table)
            .and_then(|t| t.get_mut(name))
            .and_then(|i| i.as_value_mut())
            .ok_or_else(|| bad(format!("it has no {key}")))?;
        let decor = item.decor().clone();
        // Six significant digits: more than any interval supports.
        let rounded: f64 = format!("{value:.5e}").parse().expect("a number");
        *item = toml_edit::Value::from(rounded);
        *item.decor_mut() = decor;
    }
    let text = header.to_string() + &doc.to_string();
    let back = SimParams::from_toml_str(&text)?;
    for &(key, value) in values {
        let v = keys::get(&back, key)?;
        if (v - value).abs() > 1e-5 * value.abs() {
            return Err(FitError::SimToml {
                what: "the fitted sim.toml".into(),
                why: format!("{key} reads back as {v}, not {value}"),
            });
        }
    }
    Ok((text, back))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parallel_map_keeps_the_order() {
        assert_eq!(parallel_map(7, |i| i * i), [0, 1, 4, 9, 16, 25, 36]);
        assert!(parallel_map(0, |i| i).is_empty());
    }

    fn report(fitted: Vec<Fitted>) -> FitReport {
        FitReport {
            fitted,
            params: SimParams::default(),
            fit_files: vec![],
            held_out_files: vec![],
            fit_errors: Errors {
                cost_before: 0.0,
                cost_after: 0.0,
                channels: vec![],
            },
            held_out_errors: None,
            singular_values: vec![],
            termination: String::new(),
            simulations: 0,
            starts: vec![],
            best_start: 0,
        }
    }

    #[test]
    fn the_written_sim_toml_keeps_the_start_file_and_takes_the_fitted_values() {
        let shipped = SimParams::default().rolling.viscous_nm_s;
        let f = Fitted {
            key: "rolling.viscous_nm_s",
            start: shipped,
            value: 0.003_123_456_789,
            low: 0.003,
            high: 0.0032,
            log_sd: 0.01,
            max_correlation: None,
            identifiable: true,
        };
        let text =
            write_sim_toml(sim::DEFAULT_SIM_TOML, &report(vec![f]), "rdbd fit a.mcap").unwrap();
        assert!(text.starts_with("# Fitted by `rdbd fit`"), "{text}");
        assert!(text.contains("#   rdbd fit a.mcap\n"));
        assert!(text.contains(sim::DEFAULT_SIM_TOML.lines().nth(1).unwrap()));
        let p = SimParams::from_toml_str(&text).unwrap();
        assert_eq!(p.rolling.viscous_nm_s, 0.00312346);
        assert_eq!(
            keys::set(&p, "rolling.viscous_nm_s", shipped).unwrap(),
            SimParams::default()
        );
    }

    #[test]
    fn an_invalid_fitted_value_is_refused_before_it_is_written() {
        let f = Fitted {
            key: "rolling.kinetic_torque_nm",
            start: SimParams::default().rolling.kinetic_torque_nm,
            value: 0.01,
            low: 0.009,
            high: 0.011,
            log_sd: 0.01,
            max_correlation: None,
            identifiable: true,
        };
        let e = write_sim_toml(sim::DEFAULT_SIM_TOML, &report(vec![f]), "x").unwrap_err();
        assert!(e.to_string().contains("rolling.kinetic_torque_nm"), "{e}");
    }

    #[test]
    fn intervals_follow_the_jacobian_and_flag_what_it_cannot_see() {
        let keys = [
            "motor.gear_coulomb_nm",
            "rolling.viscous_nm_s",
            "motor.gear_ratio",
        ];
        let p = SimParams::default();
        // Residuals at the noise (s² = 1); column 0 sees a lot, column 1
        // little, column 2 the same as column 0 (no way to tell them apart).
        let m = 400;
        let j = DMatrix::from_fn(m, 3, |i, k| {
            let a = if i % 2 == 0 { 1.0 } else { -1.0 };
            match k {
                0 | 2 => 10.0 * a,
                _ => 0.001 * ((i % 3) as f64 - 1.0),
            }
        });
        let r = DVector::from_element(m, 0.5);
        let (f, sv) = intervals(&keys, &p, &p, &r, &j);
        assert_eq!(sv.len(), 3);
        assert!(!f[0].identifiable && !f[2].identifiable, "{f:?}");
        assert!(f[0].log_sd.is_infinite());
        // Review (2026-12-25): the interval of an unseen parameter was the
        // other directions' (a few 1e-4 wide); it is unbounded.
        for unseen in [&f[0], &f[2]] {
            assert_eq!(
                (unseen.low, unseen.high),
                (0.0, f64::INFINITY),
                "{unseen:?}"
            );
        }
        assert!(!f[1].identifiable, "{f:?}");
        // The two that can be told apart, alone.
        let (f, _) = intervals(&keys[..1], &p, &p, &r, &j.columns(0, 1).into_owned());
        assert!(f[0].identifiable, "{f:?}");
        // σ = 1/sqrt(Σ 10²) = 1/200 in log space.
        assert!((f[0].log_sd - 0.005).abs() < 1e-12, "{f:?}");
        assert!((f[0].high / f[0].value - (0.01f64).exp()).abs() < 1e-12);
    }

    #[test]
    fn further_starts_move_one_parameter_at_a_time_both_ways() {
        let keys = ["motor.gear_coulomb_nm", "rolling.viscous_nm_s"];
        let starts = further_starts(&keys);
        let step = RESTART_FACTOR.ln();
        let expected = [
            ("motor.gear_coulomb_nm ÷1.5", [-step, 0.0]),
            ("motor.gear_coulomb_nm ×1.5", [step, 0.0]),
            ("rolling.viscous_nm_s ÷1.5", [0.0, -step]),
            ("rolling.viscous_nm_s ×1.5", [0.0, step]),
        ];
        assert_eq!(starts.len(), expected.len());
        for ((what, x), (want, wx)) in starts.iter().zip(expected) {
            assert_eq!(what, want);
            assert_eq!(x.as_slice(), wx);
        }
        assert!(further_starts(&[]).is_empty());
    }
}
