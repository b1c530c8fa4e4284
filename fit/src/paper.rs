//! `rdbd fit --paper`: the simulator's parameters fitted to the paper's
//! Tables 2, 3 and 4 on the simulated grid (rdb-experiment's batch, the same
//! runs, seeds, tables and scorecard as `rdbd experiment`), on training base
//! seeds, and the scorecard (all six targets, Table 5 too) reported before
//! and after on base seeds the fit never saw.
//!
//! # The objective: a continuous surrogate of the scorecard
//! The scorecard's targets are step functions (a run rolls past 330° or
//! not, a cell agrees in majority or not), flat almost everywhere: no
//! optimiser can follow them. [`Loss`] is a surrogate made of the numbers
//! the tables themselves are made of ([`experiment::assess`] builds the
//! tables; the loss reads them), each residual scaled so that 1 is the edge
//! of its target:
//! - Table 2, per rolling cell of the paper: ln(still-frame RMS / paper's)
//!   over ln 2 (the target: within 2×); the still-frame RMS is the table's
//!   own (the median of the cell's successful runs);
//! - Table 4, per rolling cell: ln(motor energy per metre / paper's) over
//!   ln 1.5 (the target: within 1.5×);
//! - Table 3, per run: a hinge on the run's maximum rolling angle, signed by
//!   the paper's cell: where the paper rolled in a majority, (330° +
//!   [`T3_MARGIN_DEG`] − max angle) over [`T3_SCALE_DEG`] when positive, 0
//!   else; where it did not, (max angle − 330° + margin) likewise. A run
//!   that falls back at 180° in a cell the paper rolls costs as much as a
//!   Table 2 cell 3.6× off; a run that rolls with margin costs nothing. The
//!   hinge keeps pulling a run that is far on the wrong side (a logistic
//!   would saturate and lose it), and the per-run angle moves with the
//!   parameters where the cell's success count does not.
//!
//! Each table's term is the mean of its squared residuals, and the loss the
//! weighted mean of the three terms ([`Weights`], `--weights`; equal by
//! default), so the tables count as weighted whatever their number of
//! cells or runs. A cell with no value (no completed run) counts
//! [`MISSING_RESIDUAL`] tolerances off. The loss of a parameter set is the
//! mean over the training seeds; each evaluation replays the same seeds
//! (common random numbers), so the objective is deterministic and two
//! evaluations differ by the parameters only (a point visited again is
//! not run again). Table 5 (the gaits) is not
//! in the loss and its runs are not even made on training seeds: it is
//! only reported, on the held-out seeds.
//!
//! # The optimiser: Nelder-Mead (argmin)
//! The surrogate is still piecewise (a run that falls back jumps), and each
//! evaluation is a whole grid (60 runs per training seed, ~7 s on two
//! cores), so a fit has tens of evaluations, not thousands. Levenberg-
//! Marquardt's finite-difference Jacobian would spend n evaluations per
//! step on differences a jump can dominate; CMA-ES wants a population of
//! 4 + 3 ln n (≈ 10) per generation and many generations to adapt its
//! covariance, more than the budget holds. Nelder-Mead needs no derivative,
//! n + 1 evaluations to start and one or two per step after, takes steps
//! as wide as its simplex (wider than a stick-slip's jitter), and only ever
//! compares losses, so a jump misleads it less than a difference quotient.
//! The parameters are in log space relative to the start (each stays
//! positive; the start simplex is ×[`INITIAL_FACTOR`] along each axis),
//! and each evaluation's grid runs on every core through
//! [`experiment::run_batch`] (the optimiser itself is sequential, so the
//! cores are not shared twice). The fit stops when `evaluations` are spent
//! (the last step may take up to n more: a shrink) or the simplex's losses
//! agree within [`LOSS_TOLERANCE`]; the result is the best parameter set
//! evaluated, so the loss after is never above the start's.

use crate::{keys, sim_toml_with, FitError};
use argmin::core::{
    CostFunction, Executor, Problem, Solver, State, TerminationReason, TerminationStatus, KV,
};
use argmin::solver::neldermead::NelderMead;
use daemon::report::COMPLETED;
use experiment::paper::{SUCCESS_DEG, TABLE3_RUNS};
use experiment::{BatchInputs, BatchRun, GridSpec, Scorecard, Tables};
use nalgebra::DVector;
use sim::SimParams;
use std::cell::{Cell, RefCell};

/// The training base seeds when `--train-seeds` is not given.
pub const DEFAULT_TRAIN_SEEDS: &str = "1,2";
/// The held-out base seeds when `--test-seeds` is not given: five, as
/// issue 20 asks.
pub const DEFAULT_TEST_SEEDS: &str = "3-7";
/// Evaluations (whole training grids) when `--evaluations` is not given:
/// about half an hour or more on two cores with two training seeds
/// (20 evaluations took 20 minutes, 40 took 27: docs/operating.md).
pub const DEFAULT_EVALUATIONS: usize = 50;

/// The drive's and the carpet's physics beyond [`keys::DEFAULT_SELECTION`]
/// (the worm's backlash, compliance and running friction, the carpet pile's
/// stiffness, the joint crossings' decrement), which
/// `--paper` fits too by default where the simulator has them.
pub const PHYSICS_KEYS: [&str; 5] = [
    "motor.backlash_deg",
    "motor.compliance_rad_per_nm",
    "motor.worm_pitch_radius_mm",
    "rolling.pile_stiffness_nm_per_rad",
    "rolling.joint_crossing_decrement",
];

/// What `--paper` fits when `--params` is not given: the default selection
/// and each of [`PHYSICS_KEYS`] the simulator has; one at 0 in `start` is
/// left out (log space cannot move it from 0: that law is off), and
/// returned second so the caller can say so.
pub fn default_keys(start: &SimParams) -> (Vec<&'static str>, Vec<&'static str>) {
    let mut chosen = keys::select(keys::DEFAULT_SELECTION).expect("the default selection is known");
    let mut off = Vec::new();
    for key in keys::fittable() {
        if PHYSICS_KEYS.contains(&key) && !chosen.contains(&key) {
            if keys::get(start, key).is_ok_and(|v| v > 0.0) {
                chosen.push(key);
            } else {
                off.push(key);
            }
        }
    }
    (chosen, off)
}

/// Table 2's tolerance: the target's factor of 2, in log.
pub const T2_TOLERANCE: f64 = std::f64::consts::LN_2;
/// Table 4's tolerance: the target's factor of 1.5, in log.
pub const T4_TOLERANCE: f64 = 0.405_465_108_108_164_4; // ln 1.5
/// How far past 330° (on the paper's side) a run must be to cost nothing.
pub const T3_MARGIN_DEG: f64 = 15.0;
/// The Table 3 hinge's scale: a quarter revolution on the wrong side
/// weighs as a Table 2 cell at 2× or a Table 4 cell at 1.5×.
pub const T3_SCALE_DEG: f64 = 90.0;
/// A cell without the value (no completed run): this many tolerances off.
pub const MISSING_RESIDUAL: f64 = 3.0;
/// The loss of parameters sim.toml's checks refuse (never simulated).
pub const INVALID_LOSS: f64 = 1e3;
/// The start simplex: each parameter × this, one vertex per parameter.
pub const INITIAL_FACTOR: f64 = 1.5;
/// Nelder-Mead stops when its vertices' losses' standard deviation is below this.
pub const LOSS_TOLERANCE: f64 = 1e-4;

/// How much each table's term counts in the loss (`--weights`): the loss
/// is the weighted mean of the terms, so only the ratios matter and equal
/// weights (the default) are the plain mean.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    pub table2: f64,
    pub table3: f64,
    pub table4: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Weights {
            table2: 1.0,
            table3: 1.0,
            table4: 1.0,
        }
    }
}

impl Weights {
    /// The weighted mean of the three terms.
    pub fn total(&self, table2: f64, table3: f64, table4: f64) -> f64 {
        (self.table2 * table2 + self.table3 * table3 + self.table4 * table4)
            / (self.table2 + self.table3 + self.table4)
    }

    /// `T2=W,T3=W,T4=W`, comma-separated, any subset (a table not named
    /// keeps weight 1); each weight a finite number >= 0, not all 0.
    pub fn parse(text: &str) -> Result<Weights, FitError> {
        let bad = |why: String| FitError::Weights {
            value: text.into(),
            why,
        };
        let mut w = Weights::default();
        let mut named: Vec<&str> = Vec::new();
        for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let Some((table, weight)) = part.split_once('=') else {
                return Err(bad(format!(
                    "{part:?} is not TABLE=WEIGHT (e.g. T3=3; the tables are T2, T3 and T4)"
                )));
            };
            let table = table.trim();
            let slot = match table.to_ascii_uppercase().as_str() {
                "T2" => &mut w.table2,
                "T3" => &mut w.table3,
                "T4" => &mut w.table4,
                _ => {
                    return Err(bad(format!(
                        "{table:?} is not a table of the loss (T2, T3 or T4; Table 5 is held out)"
                    )))
                }
            };
            if named.iter().any(|n| n.eq_ignore_ascii_case(table)) {
                return Err(bad(format!("{table} is given twice")));
            }
            named.push(table);
            *slot = match weight.trim().parse::<f64>() {
                Ok(v) if v.is_finite() && v >= 0.0 => v,
                _ => {
                    return Err(bad(format!(
                        "{table}'s weight {:?} is not a finite number >= 0",
                        weight.trim()
                    )))
                }
            };
        }
        if named.is_empty() {
            return Err(bad("no table given (e.g. T2=1,T3=3,T4=1)".into()));
        }
        if w.table2 + w.table3 + w.table4 <= 0.0 {
            return Err(bad("every weight is 0: nothing would be fitted".into()));
        }
        Ok(w)
    }
}

impl std::fmt::Display for Weights {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "T2={},T3={},T4={}",
            self.table2, self.table3, self.table4
        )
    }
}

/// The surrogate loss of one parameter set, each table's term and their
/// weighted mean.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Loss {
    pub total: f64,
    pub table2: f64,
    pub table3: f64,
    pub table4: f64,
}

impl Loss {
    const INVALID: Loss = Loss {
        total: INVALID_LOSS,
        table2: INVALID_LOSS,
        table3: INVALID_LOSS,
        table4: INVALID_LOSS,
    };

    /// The surrogate of one grid's runs (`runs` of `grid`, as
    /// [`experiment::assess`] makes its tables), the terms weighted by
    /// `weights`.
    pub fn of(grid: &GridSpec, runs: &[BatchRun], weights: &Weights) -> Loss {
        let (outcomes, tables, _) = experiment::assess(grid, runs);
        let (mut t2, mut t3, mut t4) = (Vec::new(), Vec::new(), Vec::new());
        let residual = |v: Option<f64>, paper: f64, tolerance: f64| {
            v.map_or(MISSING_RESIDUAL, |v| (v / paper).ln() / tolerance)
        };
        for s in &tables.rolling {
            let Some(p) = s.paper() else { continue };
            t2.push(residual(s.still_frame_rms_deg, p.rms_deg, T2_TOLERANCE));
            t4.push(residual(s.motor_j_per_m, p.motor_j_per_m, T4_TOLERANCE));
            // +1: the paper rolled this cell in a majority of its runs.
            let side = if 2 * p.successes > TABLE3_RUNS {
                1.0
            } else {
                -1.0
            };
            for o in outcomes.iter().filter(|o| o.cell == s.cell) {
                t3.push(match o.max_rolling_angle_deg {
                    Some(a) if o.end == COMPLETED => {
                        (T3_MARGIN_DEG - side * (a - SUCCESS_DEG)).max(0.0) / T3_SCALE_DEG
                    }
                    _ => MISSING_RESIDUAL,
                });
            }
        }
        let mean_square = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64;
        let (table2, table3, table4) = (mean_square(&t2), mean_square(&t3), mean_square(&t4));
        Loss {
            total: weights.total(table2, table3, table4),
            table2,
            table3,
            table4,
        }
    }

    /// The mean of `losses` (one per training seed).
    fn mean(losses: &[Loss]) -> Loss {
        let n = losses.len().max(1) as f64;
        let m = |f: fn(&Loss) -> f64| losses.iter().map(f).sum::<f64>() / n;
        Loss {
            total: m(|l| l.total),
            table2: m(|l| l.table2),
            table3: m(|l| l.table3),
            table4: m(|l| l.table4),
        }
    }
}

/// Base seeds: comma-separated numbers or ranges `A-B` (both ends in).
pub fn parse_seeds(flag: &'static str, text: &str) -> Result<Vec<u64>, FitError> {
    let bad = |why: &str| FitError::Seeds {
        flag,
        value: text.into(),
        why: why.into(),
    };
    let mut seeds = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let number = |s: &str| {
            s.trim()
                .parse::<u64>()
                .map_err(|_| bad(&format!("{s:?} is not a base seed (a whole number >= 0)")))
        };
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (number(a)?, number(b)?),
            None => (number(part)?, number(part)?),
        };
        if a > b || b - a >= 1000 {
            return Err(bad(&format!(
                "{part:?} is not a range A-B with A <= B (at most 1000 seeds)"
            )));
        }
        for s in a..=b {
            if seeds.contains(&s) {
                return Err(bad(&format!("base seed {s} is given twice")));
            }
            seeds.push(s);
        }
    }
    if seeds.is_empty() {
        return Err(bad("no base seed given"));
    }
    Ok(seeds)
}

/// What `rdbd fit --paper` fits.
#[derive(Debug, Clone)]
pub struct PaperOptions {
    /// The selected parameters ([`keys::select`]).
    pub keys: Vec<&'static str>,
    /// The start sim.toml's text: the fit starts from it, keeps it for the
    /// other parameters, and checks every candidate by writing it into it.
    pub start_text: String,
    /// The grid's cells and runs per cell (its seed is replaced by each base
    /// seed; its gaits are run on the held-out seeds only).
    pub grid: GridSpec,
    pub train_seeds: Vec<u64>,
    pub test_seeds: Vec<u64>,
    /// At most this many evaluations (whole training grids), and at least
    /// the start simplex's n + 1.
    pub evaluations: usize,
    /// How the tables' terms count in the loss.
    pub weights: Weights,
}

impl PaperOptions {
    /// What can be refused before any run: held-out seeds among the
    /// training ones, a start sim.toml that is not valid, a selected
    /// parameter at 0 (log space cannot move it), no rolling cell of the
    /// paper's. The start parameters.
    pub fn check(&self) -> Result<SimParams, FitError> {
        let shared: Vec<u64> = self
            .test_seeds
            .iter()
            .copied()
            .filter(|s| self.train_seeds.contains(s))
            .collect();
        if !shared.is_empty() {
            return Err(FitError::SeedsOverlap { seeds: shared });
        }
        let start = SimParams::from_toml_str(&self.start_text)?;
        for key in &self.keys {
            let value = keys::get(&start, key)?;
            if !(value.is_finite() && value > 0.0) {
                return Err(FitError::NotPositive { key, value });
            }
        }
        let paper_cell = self.grid.cells().into_iter().any(|c| match c {
            experiment::Cell::Rolling { l_max_mm, rate_dps } => {
                experiment::paper::rolling_values(l_max_mm, rate_dps).is_some()
            }
            experiment::Cell::Gait { .. } => false,
        });
        if !paper_cell {
            return Err(FitError::NoPaperCell);
        }
        Ok(start)
    }
}

/// One fitted parameter: where it started, where it ended.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperFitted {
    pub key: &'static str,
    pub start: f64,
    pub value: f64,
}

/// The scorecard on one held-out base seed, before and after.
#[derive(Debug, Clone)]
pub struct HeldOut {
    pub seed: u64,
    pub before: Scorecard,
    pub after: Scorecard,
    /// [`experiment::score::line`] of each.
    pub line_before: String,
    pub line_after: String,
}

/// What `rdbd fit --paper` found.
#[derive(Debug, Clone)]
pub struct PaperReport {
    pub fitted: Vec<PaperFitted>,
    pub params: SimParams,
    pub train_seeds: Vec<u64>,
    /// The weights the losses below were made with.
    pub weights: Weights,
    /// On the training seeds, at the start and at the fitted parameters.
    pub loss_before: Loss,
    pub loss_after: Loss,
    pub evaluations: usize,
    /// Simulated runs the fit took (training grids), and the report's
    /// held-out grids besides.
    pub fit_runs: usize,
    pub held_out_runs: usize,
    /// Why the optimiser stopped.
    pub termination: String,
    pub held_out: Vec<HeldOut>,
}

/// Every run of `grid` at each of `seeds` under `sim`, in one batch over
/// every core, split back by seed.
fn run_seeds(
    grid: &GridSpec,
    seeds: &[u64],
    inputs: &BatchInputs<'_>,
    sim: SimParams,
) -> Vec<(GridSpec, Vec<BatchRun>)> {
    let grids: Vec<GridSpec> = seeds
        .iter()
        .map(|&seed| GridSpec {
            seed,
            ..grid.clone()
        })
        .collect();
    let specs: Vec<_> = grids.iter().flat_map(GridSpec::runs).collect();
    let inputs = BatchInputs { sim, ..*inputs };
    let mut runs = experiment::run_batch(&specs, &inputs, |_, _| {}).into_iter();
    grids
        .into_iter()
        .map(|g| {
            let n = g.runs().len();
            (g, runs.by_ref().take(n).collect())
        })
        .collect()
}

/// The training grids' surrogate, as the optimiser sees it.
struct Surrogate<'a> {
    options: &'a PaperOptions,
    inputs: &'a BatchInputs<'a>,
    start: SimParams,
    train: GridSpec,
    /// Every evaluation: (log-space point, loss), each point once.
    seen: &'a RefCell<Vec<(Vec<f64>, Loss)>>,
    runs: &'a Cell<usize>,
}

impl Surrogate<'_> {
    fn values_at(&self, x: &[f64]) -> Vec<(&'static str, f64)> {
        self.options
            .keys
            .iter()
            .zip(x)
            .map(|(k, xi)| {
                let v = keys::get(&self.start, k).expect("selected keys are known");
                (*k, v * xi.exp())
            })
            .collect()
    }

    fn loss_at(&self, x: &[f64]) -> Loss {
        // The objective is deterministic (the same seeds every time):
        // a point Nelder-Mead comes back to costs no second grid.
        if let Some((_, loss)) = self.seen.borrow().iter().find(|(y, _)| y == x) {
            return *loss;
        }
        let values = self.values_at(x);
        let loss = match sim_toml_with(&self.options.start_text, &values, "") {
            Ok((_, params)) => {
                let per_seed =
                    run_seeds(&self.train, &self.options.train_seeds, self.inputs, params);
                self.runs
                    .set(self.runs.get() + per_seed.iter().map(|s| s.1.len()).sum::<usize>());
                let losses: Vec<Loss> = per_seed
                    .iter()
                    .map(|(g, r)| Loss::of(g, r, &self.options.weights))
                    .collect();
                Loss::mean(&losses)
            }
            Err(e) => {
                tracing::info!("fit --paper: candidate refused without a run: {e}");
                Loss::INVALID
            }
        };
        let mut seen = self.seen.borrow_mut();
        seen.push((x.to_vec(), loss));
        let best = seen.iter().map(|s| s.1.total).fold(f64::INFINITY, f64::min);
        let shown: Vec<String> = values
            .iter()
            .map(|(k, v)| format!("{k} = {v:.4e}"))
            .collect();
        tracing::info!(
            "fit --paper: evaluation {}/{} ({} simulated runs), loss {:.4} (T2 {:.4}, T3 {:.4}, T4 {:.4}), best {:.4}, at {}",
            seen.len(),
            self.options.evaluations,
            self.runs.get(),
            loss.total,
            loss.table2,
            loss.table3,
            loss.table4,
            best,
            shown.join(", ")
        );
        loss
    }
}

impl CostFunction for Surrogate<'_> {
    type Param = DVector<f64>;
    type Output = f64;

    fn cost(&self, x: &DVector<f64>) -> Result<f64, argmin::core::Error> {
        Ok(self.loss_at(x.as_slice()).total)
    }
}

/// A solver that stops when the evaluations are spent.
struct Budgeted<'a, S> {
    inner: S,
    spent: &'a RefCell<Vec<(Vec<f64>, Loss)>>,
    budget: usize,
}

impl<O, I: State, S: Solver<O, I>> Solver<O, I> for Budgeted<'_, S> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn init(
        &mut self,
        problem: &mut Problem<O>,
        state: I,
    ) -> Result<(I, Option<KV>), argmin::core::Error> {
        self.inner.init(problem, state)
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        state: I,
    ) -> Result<(I, Option<KV>), argmin::core::Error> {
        self.inner.next_iter(problem, state)
    }

    fn terminate(&mut self, state: &I) -> TerminationStatus {
        if self.spent.borrow().len() >= self.budget {
            return TerminationStatus::Terminated(TerminationReason::SolverExit(format!(
                "{} evaluations spent",
                self.budget
            )));
        }
        self.inner.terminate(state)
    }
}

/// Fits `options.keys` to the paper's Tables 2-4 on the training seeds and
/// reports the scorecard on the held-out ones. `inputs` gives the robot,
/// configuration and every prepared cell of `options.grid` (its `sim` is
/// replaced by the parameters under test).
pub fn fit_paper(
    options: &PaperOptions,
    inputs: &BatchInputs<'_>,
) -> Result<PaperReport, FitError> {
    let start = options.check()?;
    let train = GridSpec {
        gaits: Vec::new(),
        ..options.grid.clone()
    };
    let n = options.keys.len();
    let seen = RefCell::new(Vec::new());
    let runs = Cell::new(0);
    let surrogate = Surrogate {
        options,
        inputs,
        start,
        train: train.clone(),
        seen: &seen,
        runs: &runs,
    };
    let step = INITIAL_FACTOR.ln();
    let simplex: Vec<DVector<f64>> = (0..=n)
        .map(|i| {
            let mut x = DVector::zeros(n);
            if i > 0 {
                x[i - 1] = step;
            }
            x
        })
        .collect();
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(LOSS_TOLERANCE)
        .expect("a non-negative tolerance");
    let budgeted = Budgeted {
        inner: solver,
        spent: &seen,
        budget: options.evaluations.max(n + 1),
    };
    let result = Executor::new(surrogate, budgeted)
        .run()
        .map_err(|e| FitError::SimToml {
            what: "the optimiser".into(),
            why: e.to_string(),
        })?;
    let termination = match result.state.get_termination_reason() {
        Some(r) => r.text().to_string(),
        None => "stopped".into(),
    };
    drop(result);
    let seen = seen.into_inner();
    // The start is the simplex's first vertex, evaluated first.
    let loss_before = seen[0].1;
    let (best_x, loss_after) = seen
        .iter()
        .min_by(|a, b| a.1.total.total_cmp(&b.1.total))
        .map(|(x, l)| (x.clone(), *l))
        .expect("the start was evaluated");
    let values: Vec<(&'static str, f64)> = options
        .keys
        .iter()
        .zip(&best_x)
        .map(|(k, xi)| (*k, keys::get(&start, k).expect("known") * xi.exp()))
        .collect();
    let (_, params) = sim_toml_with(&options.start_text, &values, "")?;
    let fitted = values
        .iter()
        .map(|&(key, value)| PaperFitted {
            key,
            start: keys::get(&start, key).expect("known"),
            value,
        })
        .collect();
    tracing::info!(
        "fit --paper: the scorecard on held-out base seeds {:?}, before and after",
        options.test_seeds
    );
    let before = run_seeds(&options.grid, &options.test_seeds, inputs, start);
    let after = run_seeds(&options.grid, &options.test_seeds, inputs, params);
    let held_out_runs = before.iter().chain(&after).map(|s| s.1.len()).sum();
    let card = |(grid, runs): &(GridSpec, Vec<BatchRun>)| {
        let (_, tables, card): (_, Tables, _) = experiment::assess(grid, runs);
        (card, experiment::score::line(&tables))
    };
    let held_out = before
        .iter()
        .zip(&after)
        .map(|(b, a)| {
            let ((before, line_before), (after, line_after)) = (card(b), card(a));
            HeldOut {
                seed: b.0.seed,
                before,
                after,
                line_before,
                line_after,
            }
        })
        .collect();
    Ok(PaperReport {
        fitted,
        params,
        train_seeds: options.train_seeds.clone(),
        weights: options.weights,
        loss_before,
        loss_after,
        evaluations: seen.len(),
        fit_runs: runs.get(),
        held_out_runs,
        termination,
        held_out,
    })
}

/// `start_text` with the fitted values, under a header that names the
/// command that made it and what the fit found; checked as `--sim-config`
/// checks a file.
pub fn write_paper_sim_toml(
    start_text: &str,
    report: &PaperReport,
    command: &str,
) -> Result<String, FitError> {
    let mut header = format!(
        "# Fitted to the paper's Tables 2-4 by `rdbd fit --paper` (rdbd {}):\n#   {command}\n\
         # on training base seeds {:?}, weights {}: surrogate loss {:.4} -> {:.4}, {} evaluations, {} simulated runs\n",
        env!("CARGO_PKG_VERSION"),
        report.train_seeds,
        report.weights,
        report.loss_before.total,
        report.loss_after.total,
        report.evaluations,
        report.fit_runs,
    );
    for f in &report.fitted {
        header += &format!("#   {} = {:.5e}, from {:.5e}\n", f.key, f.value, f.start);
    }
    for h in &report.held_out {
        let (met, _) = h.after.count();
        header += &format!(
            "# held-out base seed {}: {met} of {} targets met: {}\n",
            h.seed,
            h.after.targets.len(),
            h.line_after
        );
    }
    header += "#\n";
    let values: Vec<(&str, f64)> = report.fitted.iter().map(|f| (f.key, f.value)).collect();
    Ok(sim_toml_with(start_text, &values, &header)?.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One real run of a cell the paper rolled 5 of 5, on the shipped
    /// carpet and on one forty times as resistant.
    #[test]
    fn the_surrogate_follows_the_runs_the_tables_are_made_of() {
        let robot = model::Robot::default_rdb();
        let config = daemon::config::Config::default_config();
        let grid = experiment::Selection {
            lengths: Some(vec!["8".into()]),
            rates: Some(vec!["30".into()]),
            gaits: Some(vec!["none".into()]),
            runs: Some(1),
            seed: Some(1),
        }
        .apply(GridSpec::paper())
        .unwrap();
        let cells =
            experiment::prepare(&grid, &robot, &config, model::Objective::MinArticulation).unwrap();
        let inputs = BatchInputs {
            robot: &robot,
            config: &config,
            calibration: &drivers::Calibration::default(),
            sim: SimParams::default(),
            cells: &cells,
        };
        let shipped = SimParams::default();
        let mut sticky = shipped;
        sticky.rolling.static_torque_nm *= 40.0;
        sticky.rolling.kinetic_torque_nm *= 40.0;
        let mut loss = Vec::new();
        for sim in [shipped, sticky] {
            let (g, runs) = run_seeds(&grid, &[1], &inputs, sim).remove(0);
            let (outcomes, tables, _) = experiment::assess(&g, &runs);
            let cell = &tables.rolling[0];
            let p = cell.paper().unwrap();
            let l = Loss::of(&g, &runs, &Weights::default());
            // Tables 2 and 4: the tables' own numbers, in tolerances.
            let t2 = (cell.still_frame_rms_deg.unwrap() / p.rms_deg).ln() / T2_TOLERANCE;
            assert!((l.table2 - t2 * t2).abs() < 1e-12, "{l:?}");
            let t4 = (cell.motor_j_per_m.unwrap() / p.motor_j_per_m).ln() / T4_TOLERANCE;
            assert!((l.table4 - t4 * t4).abs() < 1e-12, "{l:?}");
            assert!((l.total - (l.table2 + l.table3 + l.table4) / 3.0).abs() < 1e-12);
            // Weighted: the same terms, Table 3 counting three times.
            let w = Weights::parse("T3=3").unwrap();
            let lw = Loss::of(&g, &runs, &w);
            assert_eq!(
                (lw.table2, lw.table3, lw.table4),
                (l.table2, l.table3, l.table4)
            );
            let weighted = (l.table2 + 3.0 * l.table3 + l.table4) / 5.0;
            assert!((lw.total - weighted).abs() < 1e-12, "{lw:?}");
            loss.push((l, outcomes[0].max_rolling_angle_deg.unwrap()));
        }
        let ((rolls, a), (stuck, b)) = (loss[0], loss[1]);
        assert!(a > SUCCESS_DEG + T3_MARGIN_DEG, "shipped: max {a}°");
        assert_eq!(rolls.table3, 0.0, "{rolls:?}");
        // The paper rolled this cell: a run that does not costs its miss.
        assert!(b < SUCCESS_DEG, "sticky: max {b}°");
        let miss = (SUCCESS_DEG + T3_MARGIN_DEG - b) / T3_SCALE_DEG;
        assert!((stuck.table3 - miss * miss).abs() < 1e-12, "{stuck:?}");
    }

    #[test]
    fn the_default_keys_add_the_physics_the_simulator_has_where_it_is_on() {
        let start = SimParams::default();
        let (chosen, off) = default_keys(&start);
        let default = keys::select(keys::DEFAULT_SELECTION).unwrap();
        assert_eq!(chosen[..default.len()], default[..]);
        for key in PHYSICS_KEYS {
            let known = keys::fittable().contains(&key);
            let on = known && keys::get(&start, key).unwrap() > 0.0;
            assert_eq!(chosen.contains(&key), on, "{key}");
            assert_eq!(off.contains(&key), known && !on, "{key}");
            if known {
                // Switched off in the start file: left out, not refused.
                let zero = keys::set(&start, key, 0.0).unwrap();
                let (chosen, off) = default_keys(&zero);
                assert!(!chosen.contains(&key) && off.contains(&key), "{key}");
            }
        }
    }

    #[test]
    fn weights_are_tables_2_to_4_each_once_finite_and_not_all_zero() {
        assert_eq!(
            Weights::parse("T2=1,T3=1,T4=1").unwrap(),
            Weights::default()
        );
        let w = Weights::parse(" t3 = 3 , T4=0.5").unwrap();
        assert_eq!((w.table2, w.table3, w.table4), (1.0, 3.0, 0.5));
        assert_eq!(w.to_string(), "T2=1,T3=3,T4=0.5");
        assert_eq!(Weights::parse(&w.to_string()).unwrap(), w);
        // The weighted mean: only the ratios count.
        assert_eq!(w.total(2.0, 4.0, 8.0), (2.0 + 12.0 + 4.0) / 4.5);
        assert_eq!(
            Weights::parse("T2=2,T3=2,T4=2")
                .unwrap()
                .total(2.0, 4.0, 8.0),
            Weights::default().total(2.0, 4.0, 8.0)
        );
        assert_eq!(
            Weights::parse("T2=0,T4=0").unwrap().total(2.0, 4.0, 8.0),
            4.0
        );
        for (bad, says) in [
            ("", "no table"),
            ("T3", "TABLE=WEIGHT"),
            ("T5=1", "\"T5\" is not a table"),
            ("T3=3,t3=1", "given twice"),
            ("T3=-1", "finite number >= 0"),
            ("T3=inf", "finite number >= 0"),
            ("T3=x", "finite number >= 0"),
            ("T2=0,T3=0,T4=0", "every weight is 0"),
        ] {
            let e = Weights::parse(bad).unwrap_err().to_string();
            assert!(e.starts_with(&format!("--weights {bad:?}")), "{bad}: {e}");
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn seeds_are_lists_and_ranges_each_once() {
        assert_eq!(parse_seeds("--x", "3-7").unwrap(), [3, 4, 5, 6, 7]);
        assert_eq!(parse_seeds("--x", "1, 2,9").unwrap(), [1, 2, 9]);
        for bad in ["", "a", "7-3", "1,1", "2,1-3", "-1"] {
            let e = parse_seeds("--train-seeds", bad).unwrap_err().to_string();
            assert!(e.starts_with("--train-seeds"), "{bad}: {e}");
        }
    }
}
