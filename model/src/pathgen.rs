//! Joint-path generation by CG offset length optimisation (paper Section III.A,
//! eqs 4-10): for each rolling angle φ_k, the joint deviations Δθ_k that put the
//! CG at angle ψ_k = φ_k and length L_k up to L_max, inside the tanh envelope of
//! eq. (6), within ±Δθ_allow and without foot interference, warm-started from
//! sample k−1 as the paper does with fmincon.
//!
//! Solver: SLSQP (crate `slsqp`, a pure-Rust port of NLopt's Kraft SLSQP), fed
//! with analytic gradients. Why SLSQP: the problems are tiny (3 variables, 7
//! constraints), smooth and cheap, and SQP converges in a handful of iterations
//! from a warm start, to the 1e-9 accuracy that makes |ψ − φ| ≪ 0.01° routine.
//! The crate only takes inequalities, so ψ = φ is the pair ±p ≤ ε, where p is
//! the CG's component across the wanted direction (mm).

use crate::kinematics::{cg_direction, grounded_link, wrap_pi, Kinematics};
use crate::robot::Robot;
use nalgebra::Vector2;
use slsqp::{minimize, Func, StopTols};
use std::cell::Cell;
use std::f64::consts::PI;

/// What each sample optimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Objective {
    /// rdbd's default: reach L_max, and among the shapes that do, take the one
    /// with the least joint deviation (energy grows with articulation, Section
    /// IV.B). Where L_max is out of reach it maximises L like the paper.
    #[default]
    MinArticulation,
    /// The paper's plain objective: maximise L up to L_max. Degenerate whenever
    /// L_max is reachable: the solver keeps the first such shape it finds.
    MaxLength,
}

impl Objective {
    pub fn name(self) -> &'static str {
        match self {
            Objective::MinArticulation => "min-articulation",
            Objective::MaxLength => "max-length",
        }
    }

    pub fn from_name(s: &str) -> Option<Objective> {
        match s {
            "min-articulation" => Some(Objective::MinArticulation),
            "max-length" | "paper" => Some(Objective::MaxLength),
            _ => None,
        }
    }
}

/// Which version of the per-sample solver made a path. A replay rebuilds a
/// recorded run's path with the generator its plan names, so a recording
/// made before a change to the solver still verifies bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Generator {
    /// Until 2026-12-24: warm start from the previous sample (the nominal
    /// shape only where that fails ψ = φ), the CG at the joint past φ_crit
    /// less the slack. Recordings whose plan names no generator used it.
    WarmStart,
    /// Two starts per sample, the better kept, and the CG past each joint by
    /// [`PAST_THE_JOINT_LEAD_OF_L_MAX`] less the slack (docs/simulator.md,
    /// step 14).
    TwoStartsLead,
}

impl Generator {
    /// What new paths are generated with.
    pub const CURRENT: Generator = Generator::TwoStartsLead;
    /// Every generator this build can run, oldest first.
    pub const ALL: [Generator; 2] = [Generator::WarmStart, Generator::TwoStartsLead];

    pub fn name(self) -> &'static str {
        match self {
            Generator::WarmStart => "warm-start",
            Generator::TwoStartsLead => "two-starts-lead",
        }
    }

    pub fn from_name(s: &str) -> Option<Generator> {
        Generator::ALL.into_iter().find(|g| g.name() == s)
    }
}

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSpec {
    /// Maximum CG offset length L_max, mm.
    pub l_max: f64,
    /// Resolution in φ, degrees (the default 0.1° gives 3601 samples).
    pub step_deg: f64,
    pub objective: Objective,
    pub generator: Generator,
}

impl PathSpec {
    pub const DEFAULT_STEP_DEG: f64 = 0.1;
    /// The finest step a path is generated at: 180 001 samples, about
    /// 26 MiB as a path file (about 150 bytes a sample), well within the
    /// 64 MiB a path file may be read back with. A finer one asked memory
    /// for billions of samples (1e-9: an allocation failure, an abort).
    pub const MIN_STEP_DEG: f64 = 0.002;
    /// The coarsest step (a path file's header refuses more).
    pub const MAX_STEP_DEG: f64 = 10.0;

    pub fn new(l_max: f64) -> PathSpec {
        PathSpec {
            l_max,
            step_deg: Self::DEFAULT_STEP_DEG,
            objective: Objective::default(),
            generator: Generator::CURRENT,
        }
    }

    /// Number of samples from φ = 0° to 360° inclusive.
    pub fn sample_count(&self) -> usize {
        (360.0 / self.step_deg).round() as usize + 1
    }
}

/// Constraints found active (or violated) at a sample. A bit set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Active(pub u8);

impl Active {
    /// L = L_max (within 1e-6 relative).
    pub const AT_L_MAX: u8 = 1 << 0;
    /// Joint i (bit 1 + i) at ±Δθ_allow or its mechanical limit.
    pub const JOINT_BOUND: [u8; 3] = [1 << 1, 1 << 2, 1 << 3];
    /// A foot-interference constraint (eq. 10) at its bound.
    pub const FOOT: u8 = 1 << 4;
    /// The envelope of eq. (6) pins the joints to nominal (φ at φ_crit).
    pub const PINNED: u8 = 1 << 5;
    /// ψ = φ could not be met: the sample is the closest shape there is.
    pub const PSI_UNREACHED: u8 = 1 << 6;

    pub fn has(self, bit: u8) -> bool {
        self.0 & bit != 0
    }

    pub fn any_joint_bound(self) -> bool {
        Self::JOINT_BOUND.iter().any(|&b| self.has(b))
    }
}

/// One solved sample of a joint path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSample {
    /// Rolling angle φ_k (rad).
    pub phi: f64,
    /// Joint angles θ (rad).
    pub theta: [f64; 3],
    /// Decision variables Δθ_k (rad), before the envelope.
    pub delta: [f64; 3],
    /// CG offset length L (mm).
    pub length: f64,
    /// CG offset angle ψ (rad).
    pub psi: f64,
    /// ψ − φ wrapped to (−π, π] (rad): the residual of eq. (5).
    pub psi_residual: f64,
    /// Largest foot interference u_ij (mm, ≤ 0 when the feet clear, eq. 10).
    pub foot_margin: f64,
    pub active: Active,
}

impl PathSample {
    /// Meets eq. (5) to 0.01° and every inequality.
    pub fn feasible(&self) -> bool {
        !self.active.has(Active::PSI_UNREACHED) && self.foot_margin <= FOOT_TOLERANCE
    }
}

/// A generated joint path over one revolution, φ = 0° → 360°.
#[derive(Debug, Clone, PartialEq)]
pub struct JointPath {
    pub spec: PathSpec,
    pub samples: Vec<PathSample>,
    /// Kinematic evaluations the solver used (for the benchmark and the summary).
    pub evaluations: usize,
}

/// ψ = φ counts as met below this residual (rad): the 0.01° bound.
pub const PSI_TOLERANCE: f64 = 0.01 * PI / 180.0;
/// Foot interference counts as met below this (mm).
pub const FOOT_TOLERANCE: f64 = 1e-6;
/// How far inside the foot constraint the solver aims (mm).
const FOOT_AIM: f64 = 5e-5;
/// Half-width of the ψ = φ band given to the solver (mm across the ray).
const EQUALITY_SLACK: f64 = 1e-9;
/// Weight of joint deviation against L in the default objective: small, so that
/// L_max stays the first goal; exact on the set L = L_max where L is constant.
const ARTICULATION_WEIGHT: f64 = 1e-3;
/// Largest change of a joint angle per degree of φ between adjacent samples
/// (rad/deg): 0.9° per 0.1° sample, so paths stay smooth where the optimum would
/// jump (near φ_crit, where the reachable set shrinks fast).
pub const MAX_JOINT_CHANGE_PER_DEG: f64 = 9.0 * PI / 180.0;
/// Envelope values below this pin the joints: nothing left to optimise.
const PINNED_ENVELOPE: f64 = 1e-9;

/// Nearest φ_crit and the envelope factor |tanh(π·|φ − φ_crit| / 30°)| of eq. (6),
/// with n chosen by eq. (7).
pub fn envelope(phi: f64) -> (f64, f64) {
    let d = phi.to_degrees();
    let crit_deg = match d {
        d if d < 30.0 => 0.0,
        d if d < 120.0 => 60.0,
        d if d < 240.0 => 180.0,
        d if d < 330.0 => 300.0,
        _ => 360.0,
    };
    let crit = f64::to_radians(crit_deg);
    let smooth = 30f64.to_radians();
    (crit, (PI * (phi - crit).abs() / smooth).tanh())
}

/// How far behind a joint the CG may sit in the previous link's frame, per
/// degree² of φ past the joint's φ_crit (mm/deg²): 0.5 mm at 10°, 2 mm at
/// 20°, 4.5 mm at 30°, so the constraint lets go smoothly as the envelope
/// frees the joints (a constraint that ends at a fixed φ makes the path
/// jump there, asking 200-270 °/s of joint 3).
pub const BEHIND_SLACK_MM_PER_DEG2: f64 = 0.005;

/// How far past a joint the CG must sit in the previous link's frame, as a
/// fraction of L_max, before the slack lets it go (0.32 mm at 8 mm, 0.08 mm
/// at 2 mm): a robot that reaches φ_crit a degree late and stops there (the
/// carpet's static resistance holds it with the CG 1-2° ahead at L ≈ 5 mm)
/// is then pushed over the joint instead of left on the previous link's arc
/// as the slack grows (docs/simulator.md, step 14). In proportion to L_max
/// because the same offset is a larger angle at small L: 0.2-0.3 mm for
/// every path cost the 2 mm cells runs.
pub const PAST_THE_JOINT_LEAD_OF_L_MAX: f64 = 0.04;

/// rdbd's constraint past a joint: the CG must sit past the joint in frame
/// c of the link before it by `lead_mm − slack_mm` (r·t ≥ lead − slack).
#[derive(Debug, Clone, Copy)]
struct PastTheJoint {
    /// The link before the joint.
    link: usize,
    /// The joint's direction along the ground, t(φ_crit) = (cos, sin).
    along: Vector2<f64>,
    lead_mm: f64,
    slack_mm: f64,
}

impl PastTheJoint {
    /// The constraint's value for the CG at `r` in the previous link's
    /// frame c: ≤ 0 when it holds (r·t ≥ lead − slack).
    fn excess_mm(&self, r: &Vector2<f64>) -> f64 {
        self.lead_mm - self.along.dot(r) - self.slack_mm
    }
}

/// Where [`PastTheJoint`] applies (MinArticulation only; the paper's plain
/// objective keeps eqs 4-10 as they are). Just past φ_crit the paths place
/// the CG for the next link's frame c, and the cheapest way there is to bend
/// the joint at the contact, which moves the next arc's centre rather than
/// the CG: read in the previous link's frame, where a robot that is a
/// little late still is, the CG is then behind the joint and pulls it back
/// (docs/simulator.md, "What the corners do to the paths"). So, past joints
/// 1-3 within their envelope (eq. 6's φ_crit: 60° past joints 1 and 2, 30°
/// past joint 3; not the feet at 0°/360°), the CG must also be past the joint
/// in the previous link's frame, by a lead ([`PAST_THE_JOINT_LEAD_OF_L_MAX`])
/// less a slack growing as (φ − φ_crit)².
fn past_the_joint(phi: f64, crit: f64, spec: &PathSpec) -> Option<PastTheJoint> {
    let (objective, l_max) = (spec.objective, spec.l_max);
    let past = (phi - crit).to_degrees();
    let at_a_joint = crit > 0.0 && crit < 2.0 * PI;
    if objective != Objective::MinArticulation || !at_a_joint || past <= 0.0 {
        return None;
    }
    Some(PastTheJoint {
        link: grounded_link(phi).checked_sub(1)?,
        along: Vector2::new(crit.cos(), crit.sin()),
        lead_mm: match spec.generator {
            Generator::WarmStart => 0.0,
            Generator::TwoStartsLead => PAST_THE_JOINT_LEAD_OF_L_MAX * l_max,
        },
        slack_mm: BEHIND_SLACK_MM_PER_DEG2 * past * past,
    })
}

/// The per-sample problem, in the decision variables x = Δθ_k (rad).
struct SampleProblem<'a> {
    kin: &'a Kinematics,
    grounded: usize,
    envelope: f64,
    theta_nom: f64,
    /// Along and across the direction in which ψ = φ puts the CG.
    along: Vector2<f64>,
    across: Vector2<f64>,
    l_max: f64,
    allow: f64,
    objective: Objective,
    /// Lower and upper bounds on x (Δθ allow, joint limits, joint rate).
    bounds: [(f64, f64); 3],
    /// Past a joint's φ_crit ([`past_the_joint`]).
    behind: Option<PastTheJoint>,
    /// SLSQP asks for the objective and each constraint at the same x in turn:
    /// evaluate the kinematics once per x.
    memo: Cell<Option<([f64; 3], Eval)>>,
    evaluations: Cell<usize>,
}

/// Everything the solver needs at one x.
#[derive(Clone, Copy)]
struct Eval {
    along: f64,
    across: f64,
    d_along: [f64; 3],
    d_across: [f64; 3],
    foot: [f64; 4],
    d_foot: [[f64; 3]; 4],
}

impl SampleProblem<'_> {
    fn theta(&self, x: &[f64]) -> [f64; 3] {
        [0, 1, 2].map(|i| self.theta_nom + self.envelope * x[i])
    }

    fn eval(&self, x: &[f64]) -> Eval {
        let key = [x[0], x[1], x[2]];
        if let Some((k, e)) = self.memo.get() {
            if k == key {
                return e;
            }
        }
        self.evaluations.set(self.evaluations.get() + 1);
        let theta = self.theta(x);
        let (r, jac) = self.kin.cg_jacobian(&theta, self.grounded);
        let mut d_foot = [[0.0; 3]; 4];
        let foot = self.kin.foot_interference(&theta, Some(&mut d_foot));
        let mut e = Eval {
            along: self.along.dot(&r),
            across: self.across.dot(&r),
            d_along: [0.0; 3],
            d_across: [0.0; 3],
            foot,
            d_foot,
        };
        for j in 0..3 {
            let col = jac.column(j) * self.envelope;
            e.d_along[j] = self.along.dot(&col);
            e.d_across[j] = self.across.dot(&col);
            for pair in 0..4 {
                e.d_foot[pair][j] *= self.envelope;
            }
        }
        self.memo.set(Some((key, e)));
        e
    }

    /// CG components along and across the wanted direction, with ∂/∂x.
    fn along_across(&self, x: &[f64]) -> (f64, f64, [f64; 3], [f64; 3]) {
        let e = self.eval(x);
        (e.along, e.across, e.d_along, e.d_across)
    }

    fn objective(&self, x: &[f64], grad: Option<&mut [f64]>) -> f64 {
        let (a, _, da, _) = self.along_across(x);
        let w = match self.objective {
            Objective::MinArticulation => {
                ARTICULATION_WEIGHT * self.envelope.powi(2) / self.allow.powi(2)
            }
            Objective::MaxLength => 0.0,
        };
        if let Some(g) = grad {
            for j in 0..3 {
                g[j] = -da[j] / self.l_max + 2.0 * w * x[j];
            }
        }
        -a / self.l_max + w * x.iter().map(|v| v * v).sum::<f64>()
    }

    fn foot(&self, x: &[f64], pair: usize, grad: Option<&mut [f64]>) -> f64 {
        let e = self.eval(x);
        if let Some(out) = grad {
            out.copy_from_slice(&e.d_foot[pair]);
        }
        // Aim inside: SLSQP stops within its own tolerance of an active
        // constraint, on either side (seen: +1.5e-5 mm, over FOOT_TOLERANCE).
        e.foot[pair] + FOOT_AIM
    }

    /// Whether x keeps the inequality constraints (L ≤ L_max, the feet, past
    /// the joint) within the solver's tolerance.
    fn satisfies(&self, x: &[f64; 3]) -> bool {
        const TOL: f64 = 1e-6;
        let (a, _, _, _) = self.along_across(x);
        let feet_ok = (0..4).all(|pair| self.foot(x, pair, None) - FOOT_AIM <= TOL);
        let behind_ok = self.behind.is_none_or(|b| {
            let (r, _) = self.kin.cg_jacobian(&self.theta(x), b.link);
            b.excess_mm(&r) <= TOL
        });
        a - self.l_max <= TOL && feet_ok && behind_ok
    }

    /// Minimises with SLSQP from `start`; returns the best x it reached.
    fn solve(&self, start: [f64; 3]) -> [f64; 3] {
        let f = |x: &[f64], g: Option<&mut [f64]>, _: &mut ()| self.objective(x, g);
        let c_len = |x: &[f64], g: Option<&mut [f64]>, _: &mut ()| {
            let (a, _, da, _) = self.along_across(x);
            if let Some(g) = g {
                g.copy_from_slice(&da);
            }
            a - self.l_max
        };
        let c_across_hi = |x: &[f64], g: Option<&mut [f64]>, _: &mut ()| {
            let (_, p, _, dp) = self.along_across(x);
            if let Some(g) = g {
                g.copy_from_slice(&dp);
            }
            p - EQUALITY_SLACK
        };
        let c_across_lo = |x: &[f64], g: Option<&mut [f64]>, _: &mut ()| {
            let (_, p, _, dp) = self.along_across(x);
            if let Some(g) = g {
                for j in 0..3 {
                    g[j] = -dp[j];
                }
            }
            -p - EQUALITY_SLACK
        };
        let feet = [0, 1, 2, 3]
            .map(|pair| move |x: &[f64], g: Option<&mut [f64]>, _: &mut ()| self.foot(x, pair, g));
        let c_behind = |x: &[f64], g: Option<&mut [f64]>, _: &mut ()| {
            let b = self.behind.expect("only listed past a joint");
            let (r, jac) = self.kin.cg_jacobian(&self.theta(x), b.link);
            if let Some(g) = g {
                for j in 0..3 {
                    g[j] = -b.along.dot(&jac.column(j)) * self.envelope;
                }
            }
            b.excess_mm(&r)
        };
        let mut cons: Vec<&dyn Func<()>> = vec![
            &c_len,
            &c_across_hi,
            &c_across_lo,
            &feet[0],
            &feet[1],
            &feet[2],
            &feet[3],
        ];
        // Only where it applies: SLSQP's steps change with every constraint
        // listed, even one that can never bind.
        if self.behind.is_some() {
            cons.push(&c_behind);
        }
        let bounds = self.bounds;
        let start = [0, 1, 2].map(|i| start[i].clamp(bounds[i].0, bounds[i].1));
        let tols = StopTols {
            ftol_abs: 1e-10,
            xtol_abs: vec![1e-9; 3],
            ..StopTols::default()
        };
        let x = match minimize(f, &start, &bounds, &cons, (), 200, Some(tols)) {
            Ok((_, x, _)) | Err((_, x, _)) => x,
        };
        [x[0], x[1], x[2]]
    }

    /// Fallback where ψ = φ is out of reach: the shape whose ψ comes closest.
    fn solve_closest(&self, start: [f64; 3]) -> [f64; 3] {
        let f = |x: &[f64], g: Option<&mut [f64]>, _: &mut ()| {
            let (a, p, da, dp) = self.along_across(x);
            // Angle off the wanted direction, and its gradient.
            let ang = p.atan2(a);
            if let Some(g) = g {
                let n2 = a * a + p * p;
                for j in 0..3 {
                    g[j] = 2.0 * ang * (a * dp[j] - p * da[j]) / n2;
                }
            }
            ang * ang
        };
        let feet = [0, 1, 2, 3]
            .map(|pair| move |x: &[f64], g: Option<&mut [f64]>, _: &mut ()| self.foot(x, pair, g));
        let cons: [&dyn Func<()>; 4] = [&feet[0], &feet[1], &feet[2], &feet[3]];
        let bounds = self.bounds;
        let start = [0, 1, 2].map(|i| start[i].clamp(bounds[i].0, bounds[i].1));
        let tols = StopTols {
            ftol_abs: 1e-20,
            xtol_abs: vec![1e-9; 3],
            ..StopTols::default()
        };
        let x = match minimize(f, &start, &bounds, &cons, (), 200, Some(tols)) {
            Ok((_, x, _)) | Err((_, x, _)) => x,
        };
        [x[0], x[1], x[2]]
    }
}

/// Generates the joint path for `spec`, calling `progress(done, total)` as it goes.
pub fn generate(
    robot: &Robot,
    spec: &PathSpec,
    mut progress: impl FnMut(usize, usize),
) -> JointPath {
    let kin = Kinematics::new(robot);
    let n = spec.sample_count();
    let mut samples = Vec::with_capacity(n);
    let mut x = [0.0; 3];
    let mut evaluations = 0;
    for k in 0..n {
        let phi = (k as f64 * spec.step_deg).min(360.0).to_radians();
        let (crit, e) = envelope(phi);
        let previous = samples.last().map(|s: &PathSample| s.theta);
        let bounds = [0, 1, 2].map(|i| {
            let mut lo = ((robot.joint_min[i] - robot.theta_nom) / e).max(-robot.delta_theta_allow);
            let mut hi = ((robot.joint_max[i] - robot.theta_nom) / e).min(robot.delta_theta_allow);
            if let Some(prev) = previous {
                // Adjacent samples may differ by at most the joint-rate limit.
                let reach = MAX_JOINT_CHANGE_PER_DEG * spec.step_deg;
                lo = lo.max((prev[i] - reach - robot.theta_nom) / e);
                hi = hi.min((prev[i] + reach - robot.theta_nom) / e);
            }
            (lo, hi.max(lo))
        });
        let problem = SampleProblem {
            kin: &kin,
            grounded: grounded_link(phi),
            envelope: e,
            theta_nom: robot.theta_nom,
            along: cg_direction(phi),
            across: Vector2::new(phi.cos(), phi.sin()),
            l_max: spec.l_max,
            allow: robot.delta_theta_allow,
            objective: spec.objective,
            bounds,
            behind: past_the_joint(phi, crit, spec),
            memo: Cell::new(None),
            evaluations: Cell::new(0),
        };
        let mut active = Active::default();
        if e < PINNED_ENVELOPE {
            active.0 |= Active::PINNED;
        } else {
            let meets = |x: &[f64; 3]| {
                let (a, p, _, _) = problem.along_across(x);
                p.atan2(a).abs() < PSI_TOLERANCE * 0.1
            };
            // Two starts, warm from sample k−1 and from the nominal shape, the
            // better kept; where both fail, the closest shape there is. The warm
            // start alone tracks whichever local optimum it is in: near φ_crit
            // two lie close, and which one it kept changed with the rounding
            // of one constraint's terms (the 4 mm path 4° apart for 2° of φ,
            // and a grid cell between 5/5 and 0/5; docs/simulator.md, step 14).
            let warm = problem.solve(x);
            // The paper's objective keeps the warm start, as its fmincon did:
            // every shape at L_max ties, and a restart from the nominal one
            // would only pick another of them.
            let two_starts = spec.generator == Generator::TwoStartsLead
                && spec.objective == Objective::MinArticulation;
            let solved = if two_starts {
                let fresh = problem.solve([0.0; 3]);
                let ok = |y: &[f64; 3]| meets(y) && problem.satisfies(y);
                let better = |a: &[f64; 3], b: &[f64; 3]| {
                    problem.objective(a, None) < problem.objective(b, None) - 1e-12
                };
                // Ties (the same optimum from both) keep the warm start.
                match (ok(&warm), ok(&fresh)) {
                    (false, true) => fresh,
                    (true, true) if better(&fresh, &warm) => fresh,
                    _ => warm,
                }
            } else if meets(&warm) {
                warm
            } else {
                let fresh = problem.solve([0.0; 3]);
                if meets(&fresh) {
                    fresh
                } else {
                    warm
                }
            };
            x = if meets(&solved) {
                solved
            } else {
                problem.solve_closest(solved)
            };
        }
        let theta = problem.theta(&x);
        let cg = kin.cg_offset(&theta, problem.grounded);
        let residual = wrap_pi(cg.angle - phi);
        if residual.abs() >= PSI_TOLERANCE {
            active.0 |= Active::PSI_UNREACHED;
        }
        if cg.length >= spec.l_max * (1.0 - 1e-6) {
            active.0 |= Active::AT_L_MAX;
        }
        if e >= PINNED_ENVELOPE {
            let b = problem.bounds;
            for i in 0..3 {
                let span = 1e-6 * robot.delta_theta_allow;
                if x[i] <= b[i].0 + span || x[i] >= b[i].1 - span {
                    active.0 |= Active::JOINT_BOUND[i];
                }
            }
        }
        let foot_margin = kin
            .foot_interference(&theta, None)
            .into_iter()
            .fold(f64::MIN, f64::max);
        if foot_margin > -1e-6 {
            active.0 |= Active::FOOT;
        }
        samples.push(PathSample {
            phi,
            theta,
            delta: x,
            length: cg.length,
            psi: cg.angle,
            psi_residual: residual,
            foot_margin,
            active,
        });
        evaluations += problem.evaluations.get();
        progress(k + 1, n);
    }
    JointPath {
        spec: *spec,
        samples,
        evaluations,
    }
}
