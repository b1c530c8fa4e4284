//! The simulated robot: the planar multibody of four links and three
//! worm-geared DC joints ([`crate::multibody`]), on carpet through its rim or
//! held by a foot's magnet, and the board's analogue channels. Stepped in
//! simulated time, never sleeps, deterministic for a seed.
//!
//! Equations (docs/simulator.md has the derivation and the sources):
//!
//! - Coordinates q = (φ, θ₁, θ₂, θ₃); `M(q)·q̈ = Q(q, q̇) + τ` with the links'
//!   M and Q from [`Chain::dynamics`] (Lagrange in Kane's form), each joint's
//!   rotor adding N²·J_m to its diagonal, and τ the motors through the gears,
//!   the gear friction and the rolling resistance. Linearly implicit in the
//!   damping terms (back-EMF, viscous), semi-implicit Euler otherwise.
//! - Motor j: `i = (V·d − k_e·N·θ̇_j)/R_a`; at the joint `N·k_t·i`. The worm's
//!   friction is Coulomb, `N·τ_c + μ·|τ_j|` at the joint (τ_j the torque the
//!   gear passes to the links); μ ≥ 1 makes it self-locking: no link load
//!   back-drives it. Stick-slip per coordinate (an active set: a coordinate
//!   at rest stays at rest while the force that holds it is within its
//!   friction). Mechanical stops at the robot's joint limits.
//! - Rolling on the rim: each link's rim is an arc of radius R about its own
//!   frame c (`Kinematics::rim_arcs`); the contact is the lowest point of the
//!   base link's and its neighbours' arcs (`Kinematics::rim_contact`): an arc
//!   bottom (rolling) or a joint corner (pivoting). A new arc becomes the base
//!   (φ and φ̇ re-expressed in its frame c); a contact hop across a notch is a
//!   plastic impact about the new point; with
//!   `rolling.joint_crossing_decrement` > 0 each crossing of a joint takes a
//!   share of the rolling energy (the housing landing on the carpet). With a
//!   contact patch (`rolling.contact_patch_half_angle_deg` > 0) the arcs
//!   share the load
//!   across a joint instead (`ContactPatch`). At the feet, where the ring is open,
//!   the base switches between links 0 and 3 by φ alone (eq. 1), paying the
//!   step in potential energy that makes out of the rolling energy (or
//!   stopping on the feet), never gaining energy from it. Rolling
//!   resistance: static threshold while at rest, kinetic while rolling,
//!   viscous; or, with `rolling.pile_stiffness_nm_per_rad` > 0, the pile's
//!   Dahl law with hysteresis ([`crate::pile`]) in place of the first two.
//! - Walking: exactly one magnet on fixes that foot's link to the plate: φ is
//!   frozen, the other links swing on the joints under gravity, and the
//!   robot's position follows the free foot via `gait::foot_two_offset`.

use crate::multibody::{perp, sign, solve_free, Chain, Dynamics, Support};
use crate::params::{Perturbation, Rolling, SimParams};
use crate::pile::Pile;
use crate::rng::Rng;
use drivers::Calibration;
use drivers::SimTruth;
use model::kinematics::RimContact;
use model::Vector2;
use model::{Kinematics, Robot};
use rdb_protocol::{AdcReadings, Magnets, PWM_FULL_SCALE};

/// Length of one board tick, s.
pub const TICK_S: f64 = 1e-3;

/// What one seed drew from `[perturbation]` ([`SimRobot::drawn`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drawn {
    /// Start rolling angle, rad.
    pub start_phi: f64,
    /// Start joint angles, rad.
    pub start_theta: [f64; 3],
    /// The carpet of this run (rolling resistance after the spread).
    pub rolling: Rolling,
}

/// The simulated robot.
#[derive(Debug, Clone)]
pub struct SimRobot {
    params: SimParams,
    kin: Kinematics,
    chain: Chain,
    calibration: Calibration,
    rng: Rng,
    drawn: Drawn,
    joint_min: [f64; 3],
    joint_max: [f64; 3],
    /// Rolling radius R, m.
    radius: f64,
    // Inputs.
    duty: [f64; 3],
    magnets: Magnets,
    // State.
    time_s: f64,
    theta: [f64; 3],
    /// Joint rates θ̇, rad/s (the motors turn N times faster).
    theta_dot: [f64; 3],
    /// The gears' output angles and rates (rad, rad/s): what the motors
    /// turn, N times slower; the links follow through the drive's spring and
    /// dead band (`motor.compliance_rad_per_nm`, `motor.backlash_deg`). With
    /// a rigid drive they are θ and θ̇.
    gear: [f64; 3],
    gear_dot: [f64; 3],
    motor_current: [f64; 3],
    /// The torque each gear passed to the links in the last step, N·m.
    joint_torque: [f64; 3],
    phi: f64,
    phi_dot: f64,
    /// The carpet pile's torque against φ, N·m (its Dahl law, [`Pile`]; 0
    /// without one).
    pile_torque: f64,
    x_mm: f64,
    x0_mm: f64,
    /// Planted foot's position while walking: (which foot, its x).
    anchor: Option<(usize, f64)>,
    motor_energy_j: f64,
    magnet_energy_j: f64,
    cg_length_mm: f64,
    cg_angle: f64,
    /// The link whose frame c φ is measured in: the link whose rim arc is (or
    /// was last) on the ground.
    base: usize,
    /// The rim feature touching the ground at the last step (arc or corner of
    /// a link) and the contact point in the base's frame c, mm.
    contact: Option<(Feature, Vector2<f64>)>,
}

/// Which part of the rim touches the ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Feature {
    Arc(usize),
    Corner(usize),
    /// The contact patch lies across the joint between the base and this
    /// neighbour: both arcs carry the load ([`ContactPatch`]).
    Patch(usize),
}

/// The rim's contact patch across a joint: the pile under both links' arcs.
/// Each arc's pressure acts along its normals, through its centre, so the
/// resultant passes through `centre`, the arcs' centres weighted by their
/// shares of the load; the robot turns about the point of the ground below
/// it, as on an arc of radius R about `centre`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ContactPatch {
    /// The link across the joint from the base.
    neighbour: usize,
    /// Its share of the load, 0..1.
    share: f64,
    /// The blended centre, base frame c, mm.
    centre: Vector2<f64>,
    /// (∂C/∂q)·n for q = (φ, θ₁, θ₂, θ₃), mm/rad, n the downward normal held
    /// fixed: the base's frame c rises by C·n as the load moves across (the
    /// potential of the blended rim); rolling about C gives the part through
    /// n, this is the part through C.
    lift: [f64; 4],
}

/// Share of the load on the arc past the joint when the joint sits at `u`
/// half-widths behind the patch's middle (u = −1: at its front edge, +1: at
/// its back edge): the integral of a parabolic pressure, p ∝ 1 − x², over
/// the part of the patch past the joint.
fn share_past_joint(u: f64) -> f64 {
    let u = u.clamp(-1.0, 1.0);
    (2.0 + 3.0 * u - u * u * u) / 4.0
}

/// The drive's damping as a time: c = k·t_d of the spring between gear and
/// link (docs/simulator.md, "Backlash and compliance").
const DRIVE_LOSS_TIME_S: f64 = 3e-3;

/// The torque the drive's spring (stiffness `k`, dead band ±`half`) passes
/// from the gear to the link at gear-minus-link angle `delta` (rad) and rate
/// `rate` (rad/s), positive along +θ: zero in the dead band, and never a
/// pull (the damper cannot hold the faces together).
fn drive_torque(delta: f64, rate: f64, k: f64, half: f64) -> f64 {
    let over = delta.abs() - half;
    if over <= 0.0 {
        return 0.0;
    }
    let side = delta.signum();
    side * (k * over + k * DRIVE_LOSS_TIME_S * side * rate).max(0.0)
}

/// What holds the robot during a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hold {
    /// Both magnets off: on the carpet through the rim.
    Rolling,
    /// One magnet on: that foot's link (0 or 3) fixed to the plate.
    Planted(usize),
    /// Both on: nothing moves but the joints (the closed chain is not
    /// modelled: the structure carries the links, the joints turn freely).
    Held,
}

/// Contact ties closer than this (mm) count as the same height.
const CONTACT_TOL_MM: f64 = 1e-9;

/// The links' kinetic energy ½·q̇ᵀ·M·q̇ as a function of φ̇ alone, the
/// joints' rates held: a·φ̇² + b·φ̇ + c, J.
#[derive(Debug, Clone, Copy)]
struct KineticInPhiDot {
    a: f64,
    b: f64,
    c: f64,
}

impl KineticInPhiDot {
    fn of(m: &[[f64; 4]; 4], theta_dot: &[f64; 3]) -> KineticInPhiDot {
        let b = (0..3).map(|j| m[0][j + 1] * theta_dot[j]).sum();
        let c = (0..3)
            .flat_map(|j| (0..3).map(move |k| (j, k)))
            .map(|(j, k)| 0.5 * theta_dot[j] * m[j + 1][k + 1] * theta_dot[k])
            .sum();
        KineticInPhiDot {
            a: 0.5 * m[0][0],
            b,
            c,
        }
    }

    /// The φ̇ of the least energy.
    fn least_phi_dot(&self) -> f64 {
        if self.a > 0.0 {
            -self.b / (2.0 * self.a)
        } else {
            0.0
        }
    }

    fn at(&self, phi_dot: f64) -> f64 {
        (self.a * phi_dot + self.b) * phi_dot + self.c
    }

    /// φ̇ after an impact of logarithmic decrement `decrement` (≥ 0): its
    /// excess over the least-energy φ̇ scales by e^(−decrement), so the
    /// energy above the least, `at(least_phi_dot())`, by e^(−2·decrement).
    /// No decrement makes energy (scaling φ̇ itself would, when the joints'
    /// motion drives the body), and the side of the least φ̇ is kept.
    fn after_decrement(&self, phi_dot: f64, decrement: f64) -> f64 {
        let least = self.least_phi_dot();
        least + (-decrement).exp() * (phi_dot - least)
    }

    /// The φ̇ at which the energy is `energy`, on the side of `near` (the
    /// root nearer it); `None` when no φ̇ gives that little.
    fn phi_dot_for(&self, energy: f64, near: f64) -> Option<f64> {
        let disc = self.b * self.b - 4.0 * self.a * (self.c - energy);
        if !(disc >= 0.0 && self.a > 0.0) {
            return None;
        }
        let root = disc.sqrt();
        let (lo, hi) = (
            (-self.b - root) / (2.0 * self.a),
            (-self.b + root) / (2.0 * self.a),
        );
        Some(if (near - lo).abs() <= (near - hi).abs() {
            lo
        } else {
            hi
        })
    }
}

fn signum0(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// One draw of `[perturbation]` from its own stream of `seed`.
fn draw(params: &SimParams, seed: u64) -> Drawn {
    let p: Perturbation = params.perturbation;
    let mut rng = Rng::new(seed ^ 0x9E27_0B5E_ED5C_A12E);
    let mut cut_normal = |limit: f64| loop {
        let z = rng.gaussian();
        if z.abs() <= limit {
            break z;
        }
    };
    // Forward only: behind φ = 0 the robot would be on link 3's rim, which
    // the paths' first shapes (made for link 0, eq. 1) tip backwards; on the
    // real robot its feet, not modelled, stop that.
    let start_phi = params.initial.phi_deg.to_radians()
        + (p.start_phi_sd_deg * cut_normal(3.0).abs()).to_radians();
    let coulomb = (p.rolling_coulomb_log_sd * cut_normal(2.5)).exp();
    let viscous = (p.rolling_viscous_log_sd * cut_normal(2.5)).exp();
    let start_theta = params
        .initial
        .theta_deg
        .map(|t| (t + p.start_theta_halfwidth_deg * (2.0 * rng.uniform() - 1.0)).to_radians());
    let r = params.rolling;
    Drawn {
        start_phi,
        start_theta,
        rolling: Rolling {
            static_torque_nm: r.static_torque_nm * coulomb,
            kinetic_torque_nm: r.kinetic_torque_nm * coulomb,
            viscous_nm_s: r.viscous_nm_s * viscous,
            ..r
        },
    }
}

impl SimRobot {
    /// A robot at rest in the start state of `params`, perturbed as its
    /// `[perturbation]` says by a draw from `seed`, with the board's ADC
    /// channels produced through `calibration`'s inverse, noise from `seed`.
    pub fn new(params: SimParams, robot: &Robot, calibration: Calibration, seed: u64) -> SimRobot {
        let kin = Kinematics::new(robot);
        let drawn = draw(&params, seed);
        let mut sim = SimRobot {
            params,
            chain: Chain::new(robot, &kin),
            kin,
            calibration,
            rng: Rng::new(seed),
            drawn,
            joint_min: robot.joint_min,
            joint_max: robot.joint_max,
            radius: robot.rolling_radius() / 1000.0,
            duty: [0.0; 3],
            magnets: Magnets::NONE,
            time_s: 0.0,
            theta: drawn.start_theta,
            theta_dot: [0.0; 3],
            gear: drawn.start_theta,
            gear_dot: [0.0; 3],
            motor_current: [0.0; 3],
            joint_torque: [0.0; 3],
            phi: drawn.start_phi,
            phi_dot: 0.0,
            pile_torque: 0.0,
            x_mm: 0.0,
            x0_mm: 0.0,
            anchor: None,
            motor_energy_j: 0.0,
            magnet_energy_j: 0.0,
            cg_length_mm: 0.0,
            cg_angle: 0.0,
            base: model::grounded_link(drawn.start_phi),
            contact: None,
        };
        sim.x_mm = robot.rolling_radius() * sim.phi;
        sim.x0_mm = sim.x_mm;
        sim.update_cg();
        sim.load_drive_springs();
        sim
    }

    /// The default RDB (`robots/rdb.toml`), shipped parameters and calibration.
    pub fn default_rdb(seed: u64) -> SimRobot {
        SimRobot::new(
            SimParams::default(),
            &Robot::default_rdb(),
            Calibration::default(),
            seed,
        )
    }

    /// The parameters in use (before the perturbation: see [`Self::drawn`]).
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// What this robot's seed drew from `[perturbation]`: its start state and
    /// its carpet.
    pub fn drawn(&self) -> &Drawn {
        &self.drawn
    }

    /// The calibration the ADC channels are produced with.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// Each link's moment of inertia about its CG, kg·m² (estimated from the
    /// link geometry, [`crate::inertia`]).
    pub fn link_inertias(&self) -> [f64; 4] {
        self.chain.inertia
    }

    /// Sets the H-bridge duties in protocol units (±10000 = ±100 %; beyond is
    /// clamped).
    pub fn set_duty(&mut self, duty: [i16; 3]) {
        let fs = f64::from(PWM_FULL_SCALE);
        self.duty = duty.map(|d| (f64::from(d) / fs).clamp(-1.0, 1.0));
    }

    /// Switches the magnets.
    pub fn set_magnets(&mut self, magnets: Magnets) {
        self.magnets = magnets.known();
    }

    /// Puts the joints at `theta` (rad) at rest, e.g. a test's start shape.
    pub fn set_joint_angles(&mut self, theta: [f64; 3]) {
        self.theta = theta;
        self.theta_dot = [0.0; 3];
        // The drive's spring unloaded, each gear in the middle of its play
        // (`set_phi` loads it).
        self.gear = theta;
        self.gear_dot = [0.0; 3];
        self.contact = None; // a new shape: no contact hop, no impact
        self.update_cg();
    }

    /// Sets the joint rates (rad/s), e.g. a test's initial swing.
    pub fn set_joint_rates(&mut self, theta_dot: [f64; 3]) {
        self.theta_dot = theta_dot;
        self.gear_dot = theta_dot;
    }

    /// Puts the robot at rolling angle `phi` (rad) at rest, a compliant
    /// drive loaded by the links' weight there (as [`Self::new`] sets it down).
    pub fn set_phi(&mut self, phi: f64) {
        self.phi = phi;
        self.phi_dot = 0.0;
        self.pile_torque = 0.0; // set down on relaxed pile
        self.base = model::grounded_link(phi);
        self.contact = None;
        self.update_cg();
        self.load_drive_springs();
    }

    /// Sets the rolling rate φ̇ (rad/s), e.g. a test's initial swing.
    pub fn set_phi_rate(&mut self, phi_dot: f64) {
        self.phi_dot = phi_dot;
    }

    /// True joint angles, rad.
    pub fn theta(&self) -> [f64; 3] {
        self.theta
    }

    /// True joint rates, rad/s.
    pub fn joint_speed(&self) -> [f64; 3] {
        self.theta_dot
    }

    /// The torque each gear passes to the links (positive along +θ), N·m.
    pub fn joint_torques(&self) -> [f64; 3] {
        self.joint_torque
    }

    /// The gears' output angles, rad: the links' angles ([`Self::theta`])
    /// plus the drive's play and deflection.
    pub fn gear_angles(&self) -> [f64; 3] {
        self.gear
    }

    /// True rolling angle, rad (unwrapped).
    pub fn phi(&self) -> f64 {
        self.phi
    }

    /// Supply currents (motor bridges, magnets) right now, A.
    pub fn supply_currents(&self) -> (f64, f64) {
        let m = &self.params.motor;
        let motor = (0..3)
            .map(|j| self.duty[j].abs() * self.motor_current[j].abs())
            .sum::<f64>()
            + 3.0 * m.bridge_quiescent_a;
        let on = u8::from(self.magnets.is_on(0)) + u8::from(self.magnets.is_on(1));
        (motor, f64::from(on) * self.params.magnet.current_a)
    }

    /// Whether the robot is walking: exactly one magnet holds a foot.
    pub fn walking(&self) -> bool {
        self.magnets.is_on(0) != self.magnets.is_on(1)
    }

    /// Everything the simulator knows.
    pub fn truth(&self) -> SimTruth {
        SimTruth {
            time_s: self.time_s,
            phi: self.phi,
            phi_dot: self.phi_dot,
            theta: self.theta,
            cg_length_mm: self.cg_length_mm,
            cg_angle: self.cg_angle,
            distance_mm: self.x_mm - self.x0_mm,
            motor_energy_j: self.motor_energy_j,
            magnet_energy_j: self.magnet_energy_j,
            walking: self.walking(),
        }
    }

    /// Samples the five ADC channels: the calibration's inverse of the true
    /// angles and currents, plus Gaussian noise, rounded to counts.
    pub fn read_adc(&mut self) -> AdcReadings {
        let s = self.params.sensors;
        let mut pots = self.calibration.pot_counts_exact(self.theta);
        for p in &mut pots {
            *p += s.pot_noise_counts * self.rng.gaussian();
        }
        let (im, ig) = self.supply_currents();
        let (mut cm, mut cg) = self.calibration.shunt_counts_exact(im, ig);
        cm += s.shunt_noise_counts * self.rng.gaussian();
        cg += s.shunt_noise_counts * self.rng.gaussian();
        let q = self.calibration.quantise_counts([cm, cg, 0.0]);
        AdcReadings {
            pots: self.calibration.quantise_counts(pots),
            motor_shunt: q[0],
            magnet_shunt: q[1],
        }
    }

    /// Advances one board tick (1 ms) in substeps.
    pub fn step_tick(&mut self) {
        let n = self.params.integration.substeps_per_ms;
        let dt = TICK_S / f64::from(n);
        for _ in 0..n {
            self.substep(dt);
        }
        self.update_cg();
    }

    /// Advances `ms` ticks.
    pub fn step_ms(&mut self, ms: u32) {
        for _ in 0..ms {
            self.step_tick();
        }
    }

    /// The link whose frame c φ is measured in (its rim arc is on the ground,
    /// or it was until the robot tipped onto a corner).
    pub fn base_link(&self) -> usize {
        self.base
    }

    /// What touches the ground at the last rolling step: `(link, corner)`,
    /// the link's rim arc (`corner` false) or the end of its arc, a joint or
    /// a foot (`corner` true). `None` before the first rolling step.
    pub fn contact(&self) -> Option<(usize, bool)> {
        self.contact.map(|(f, _)| match f {
            Feature::Arc(g) => (g, false),
            Feature::Corner(g) => (g, true),
            // On the patch: the base, which carries the larger share.
            Feature::Patch(_) => (self.base, false),
        })
    }

    /// Mechanical energy while rolling, J: kinetic energy of the links and
    /// the motor rotors plus the links' potential energy above the ground.
    /// With no friction anywhere and the motors unpowered it is conserved,
    /// except for the loss when the contact hops across a notch and, with
    /// `rolling.joint_crossing_decrement` > 0, when the rim crosses a joint
    /// (docs/simulator.md).
    pub fn mechanical_energy_j(&self) -> f64 {
        let (kinetic, potential) = self.energies_j();
        kinetic + potential
    }

    /// The kinetic energy (links, rotors, drive springs) and the potential
    /// of [`SimRobot::mechanical_energy_j`], J.
    fn energies_j(&self) -> (f64, f64) {
        let p = self.contact_point_mm() / 1000.0;
        let pose = self.chain.pose(&self.theta, self.base, true);
        let g = self.params.rolling.gravity_m_s2;
        let support = Support::Ground {
            phi: self.phi,
            phi_dot: self.phi_dot,
            contact: p,
            centre: p,
        };
        let d = self.chain.dynamics(&pose, &self.theta_dot, support, g);
        let qdot = [
            self.phi_dot,
            self.theta_dot[0],
            self.theta_dot[1],
            self.theta_dot[2],
        ];
        let m = &self.params.motor;
        let rotors: f64 = self
            .gear_dot
            .iter()
            .map(|w| 0.5 * m.rotor_inertia_kgm2 * (m.gear_ratio * w).powi(2))
            .sum();
        let springs: f64 = (0..3).map(|j| self.spring_energy_j(j)).sum();
        (
            d.kinetic(&qdot) + rotors + springs,
            self.chain.potential(&pose, self.phi, p, g),
        )
    }

    /// The point of the ground the robot turns about (mm, base frame c):
    /// the patch's, or the rim's lowest point.
    fn contact_point_mm(&self) -> Vector2<f64> {
        match self.contact_patch() {
            Some(patch) => patch.centre + self.bottom_of_arc(),
            None => self
                .kin
                .rim_contact(&self.theta, self.base, self.phi, CONTACT_TOL_MM)
                .point(),
        }
    }

    /// The stiffness k (N·m/rad) and half the dead band b (rad) of the drive
    /// between gear and link; `None` for a rigid drive.
    fn drive_spring(&self) -> Option<(f64, f64)> {
        let m = &self.params.motor;
        (!m.is_rigid()).then(|| {
            (
                1.0 / m.compliance_rad_per_nm,
                0.5 * m.backlash_deg.to_radians(),
            )
        })
    }

    /// Energy stored in joint j's drive spring, ½·k·(|γ − θ| − b)², J.
    fn spring_energy_j(&self, j: usize) -> f64 {
        self.drive_spring().map_or(0.0, |(k, b)| {
            let over = ((self.gear[j] - self.theta[j]).abs() - b).max(0.0);
            0.5 * k * over * over
        })
    }

    /// The drive's spring on joint j's link for the links' step, with the
    /// gear already at its new angle and rate: the torque it passes at the end
    /// of the step is `force − stiffness·θ̈_j` (linearly implicit in the
    /// link's acceleration: the spring's period against a link is far below
    /// a step's accuracy for stiff drives). Zero in the dead band and when
    /// the damper would pull the faces apart (contact only pushes).
    fn spring_on_link(&self, j: usize, dt: f64, k: f64, half: f64) -> (f64, f64) {
        let predicted = self.gear[j] - self.theta[j] - dt * self.theta_dot[j];
        let rate = self.gear_dot[j] - self.theta_dot[j];
        let force = drive_torque(predicted, rate, k, half);
        if force == 0.0 {
            return (0.0, 0.0);
        }
        (k * dt * dt + k * DRIVE_LOSS_TIME_S * dt, force)
    }

    /// One step of each gear's output on its own coordinate γ_j: the rotor's
    /// reflected inertia N²·J_m, the motor drive, back-EMF and viscous damping
    /// (linearly implicit), the worm's friction N·τ_c + μ·|τ_s| with stick-slip
    /// and the drive spring's reaction −τ_s (τ_s the torque it passes to the
    /// link, linearly implicit in the gear's acceleration with the link held;
    /// the link then steps against the gear's new angle, `spring_on_link`).
    /// μ ≥ 1 keeps it self-locking: at rest a link's load |τ_s| never
    /// exceeds the friction it raises.
    fn step_gears(&mut self, dt: f64, k: f64, half: f64) {
        let m = self.params.motor;
        let (n, kt, ra) = (m.gear_ratio, m.torque_constant_nm_per_a, m.resistance_ohm);
        let inertia = n * n * m.rotor_inertia_kgm2;
        let damping = n * n * (kt * kt / ra + m.gear_viscous_nm_s);
        for j in 0..3 {
            let v = self.gear_dot[j];
            // The spring linearly implicit in the gear's acceleration too
            // (the link held): without it a stiff drive, seen by the gear a
            // step late, rings up.
            let rate = v - self.theta_dot[j];
            let tau = drive_torque(self.gear[j] - self.theta[j] + dt * rate, rate, k, half);
            let stiffness = if tau == 0.0 {
                0.0
            } else {
                k * dt * dt + k * DRIVE_LOSS_TIME_S * dt
            };
            let force =
                n * kt * self.params.supply.voltage_v * self.duty[j] / ra - damping * v - tau;
            let friction = m.worm_friction_share(v) * m.breakaway_friction_nm(tau);
            let dir = if v != 0.0 {
                signum0(v)
            } else if force.abs() > friction {
                signum0(force)
            } else {
                0.0
            };
            let next = if dir == 0.0 {
                0.0
            } else {
                let next = v + dt * (force - dir * friction) / (inertia + dt * damping + stiffness);
                if signum0(next) == -dir {
                    0.0
                } else {
                    next
                }
            };
            self.gear_dot[j] = next;
            self.gear[j] += dt * next;
        }
    }

    /// The carpet pile's law of this run (its saturation after the
    /// perturbation's draw).
    fn pile(&self) -> Pile {
        Pile {
            stiffness: self.drawn.rolling.pile_stiffness_nm_per_rad,
            saturation: self.drawn.rolling.kinetic_torque_nm,
        }
    }

    /// The pile's torque against φ, N·m (0 without the pile law).
    pub fn pile_torque(&self) -> f64 {
        self.pile_torque
    }

    /// Energy stored in the deflected pile, J: with
    /// [`Self::mechanical_energy_j`] what the carpet's hysteresis can only
    /// lose.
    pub fn pile_energy_j(&self) -> f64 {
        self.pile().energy_j(self.pile_torque)
    }

    fn update_cg(&mut self) {
        let cg = self.kin.cg_offset(&self.theta, self.base);
        self.cg_length_mm = cg.length;
        self.cg_angle = cg.angle;
    }

    fn hold(&self) -> Hold {
        match (self.magnets.is_on(0), self.magnets.is_on(1)) {
            (false, false) => Hold::Rolling,
            (true, false) => Hold::Planted(0),
            (false, true) => Hold::Planted(3),
            (true, true) => Hold::Held,
        }
    }

    /// The links' ground support for this step (moving the contact to the
    /// rim feature now on the ground) and their equations of motion under
    /// `hold`.
    fn support_and_dynamics(
        &mut self,
        hold: Hold,
    ) -> (Option<(Feature, Option<ContactPatch>, Support)>, Dynamics) {
        let support = if hold == Hold::Rolling {
            self.anchor = None;
            let (feature, q, centre, patch) = self.update_contact();
            Some((
                feature,
                patch,
                Support::Ground {
                    phi: self.phi,
                    phi_dot: self.phi_dot,
                    contact: q / 1000.0,
                    centre: centre / 1000.0,
                },
            ))
        } else {
            self.contact = None;
            self.phi_dot = 0.0;
            None
        };
        let dynamics = match (hold, support) {
            (Hold::Rolling, Some((_, patch, s))) => {
                let pose = self.chain.pose(&self.theta, self.base, true);
                let g = self.drawn.rolling.gravity_m_s2;
                let mut d = self.chain.dynamics(&pose, &self.theta_dot, s, g);
                if let Some(patch) = patch {
                    let weight = self.chain.total_mass() * g;
                    for (q, lift) in d.q.iter_mut().zip(patch.lift) {
                        *q -= weight * lift / 1000.0;
                    }
                }
                d
            }
            (Hold::Planted(g), _) => {
                let pose = self.chain.pose(&self.theta, g, false);
                let gravity = self.drawn.rolling.gravity_m_s2;
                self.chain
                    .dynamics(&pose, &self.theta_dot, Support::Planted, gravity)
            }
            _ => Dynamics::default(),
        };
        (support, dynamics)
    }

    /// The torque each drive passes to hold the links still in their shape,
    /// N·m (positive along +θ): −Q of the links at rest, φ held by the
    /// carpet, as the rigid drive passes it. On a copy, so the contact
    /// search leaves this robot as it was.
    fn static_load(&self) -> [f64; 3] {
        let mut probe = self.clone();
        probe.theta_dot = [0.0; 3];
        probe.phi_dot = 0.0;
        let (_, d) = probe.support_and_dynamics(probe.hold());
        [0, 1, 2].map(|j| -d.q[j + 1])
    }

    /// Sets a compliant drive down loaded: each gear turned from its link by
    /// the play and the deflection that hold the link's load (b + |τ|·c
    /// toward τ), the links where they are. Unloaded, the links would sag
    /// onto their springs in the first milliseconds and the sag's reaction
    /// would turn the body (docs/simulator.md, "Backlash and compliance").
    fn load_drive_springs(&mut self) {
        let Some((k, half)) = self.drive_spring() else {
            return;
        };
        let tau = self.static_load();
        for (j, t) in tau.iter().enumerate() {
            self.gear[j] = self.theta[j] + signum0(*t) * (half + t.abs() / k);
            self.gear_dot[j] = self.theta_dot[j];
        }
    }

    fn substep(&mut self, dt: f64) {
        let hold = self.hold();
        let (support, dynamics) = self.support_and_dynamics(hold);
        if let Some((k, half)) = self.drive_spring() {
            self.step_gears(dt, k, half);
        }
        let dphi = self.integrate(dt, &dynamics, hold == Hold::Rolling);
        match support {
            Some((Feature::Arc(_), ..)) => {
                self.x_mm += self.radius * 1000.0 * dphi;
                // The contact has rolled along the arc with φ.
                if let Some((f, _)) = self.contact {
                    self.contact = Some((f, self.bottom_of_arc()));
                }
            }
            Some((Feature::Patch(g), ..)) => {
                // Off the patch's far edge its centre is the base's own.
                let centre = self.contact_patch().map_or(Vector2::zeros(), |p| p.centre);
                self.move_contact_along_the_ground(
                    Feature::Patch(g),
                    centre + self.bottom_of_arc(),
                );
            }
            _ => {}
        }
        let (im, ig) = self.supply_currents();
        let v = self.params.supply.voltage_v;
        self.motor_energy_j += v * im * dt;
        self.magnet_energy_j += v * ig * dt;
        if let Hold::Planted(_) = hold {
            self.step_walking();
        }
        self.time_s += dt;
    }

    /// One semi-implicit Euler step of `M·q̈ = Q + τ` with stick-slip on
    /// every coordinate (φ only when `rolling`); returns Δφ.
    fn integrate(&mut self, dt: f64, links: &Dynamics, rolling: bool) -> f64 {
        let m = self.params.motor;
        let carpet = self.drawn.rolling;
        let v_supply = self.params.supply.voltage_v;
        let (n, kt, ra) = (m.gear_ratio, m.torque_constant_nm_per_a, m.resistance_ohm);
        // A·q̈ = b: the links' M and Q, plus each rotor (N²·J_m), the motor
        // drive, and the damping terms taken implicitly (A += dt·D, b −= D·q̇).
        let mut a = links.m;
        let mut b = links.q;
        let vel = [
            self.phi_dot,
            self.theta_dot[0],
            self.theta_dot[1],
            self.theta_dot[2],
        ];
        let joint_damping = n * n * (kt * kt / ra + m.gear_viscous_nm_s);
        // With a compliant drive the gears have stepped already
        // (`step_gears`): each link takes its drive spring, linearly implicit
        // (`spring_on_link`: the torque passed is force − stiffness·θ̈_j).
        // Held by both magnets the links have no dynamics here: they turn
        // with their gears.
        let mut springs = [(0.0, 0.0); 3];
        let spring = self.drive_spring();
        for (j, on_link) in springs.iter_mut().enumerate() {
            let k = j + 1;
            if let Some((stiffness, half)) = spring {
                *on_link = if links.m[k][k] > 0.0 {
                    self.spring_on_link(j, dt, stiffness, half)
                } else {
                    (1.0, (self.gear_dot[j] - vel[k]) / dt)
                };
                a[k][k] += on_link.0;
                b[k] += on_link.1;
                continue;
            }
            a[k][k] += n * n * m.rotor_inertia_kgm2 + dt * joint_damping;
            b[k] += n * kt * v_supply * self.duty[j] / ra - joint_damping * vel[k];
        }
        a[0][0] += dt * carpet.viscous_nm_s;
        b[0] -= carpet.viscous_nm_s * vel[0];
        // The pile's torque at the end of the step, linearly implicit in φ̇
        // (τ + dτ/dφ·dt·φ̇'), so a stiff pile against the robot's inertia
        // stays stable; φ is then never held (the pile creeps instead).
        let pile = self.pile();
        let on_pile = rolling && pile.is_on();
        if on_pile {
            let slope = pile.slope(self.pile_torque, signum0(vel[0]));
            a[0][0] += dt * dt * slope;
            b[0] -= self.pile_torque + dt * slope * vel[0];
        }
        // Friction: at the joints N·τ_c + μ·|τ_j| (τ_j the torque the gear
        // passes on), on the carpet the static threshold / kinetic value.
        // Sliding, the worm's friction at its speed (at rest, breaking away:
        // all of it).
        let kinetic = |k: usize, tau: &[f64; 3]| {
            if k == 0 {
                carpet.kinetic_torque_nm
            } else {
                m.worm_friction_share(vel[k]) * m.breakaway_friction_nm(tau[k - 1])
            }
        };
        let holding = |k: usize, tau: &[f64; 3]| {
            if k == 0 {
                carpet.static_torque_nm
            } else {
                m.breakaway_friction_nm(tau[k - 1])
            }
        };
        // A coordinate moving slides against kinetic friction (the load part
        // from the last step's τ); one at rest is held unless the force it
        // takes to hold it exceeds its friction, then it breaks away.
        let mut free = [false; 4];
        let mut resting = [false; 4];
        let mut dir = [0.0; 4];
        for k in 0..4 {
            if k == 0 && !rolling {
                continue;
            }
            if k == 0 && on_pile {
                free[k] = true;
            } else if k > 0 && spring.is_some() {
                // The link: its friction is in the gear.
                free[k] = true;
            } else if vel[k] != 0.0 {
                free[k] = true;
                dir[k] = signum0(vel[k]);
                b[k] -= dir[k] * kinetic(k, &self.joint_torque);
            } else {
                resting[k] = true;
            }
        }
        let torque = |x: &[f64; 4]| {
            [0, 1, 2].map(|j| {
                let k = j + 1;
                (0..4).map(|l| links.m[k][l] * x[l]).sum::<f64>() - links.q[k]
            })
        };
        let mut x = solve_free(&a, &b, &free);
        for _ in 0..4 {
            let tau = torque(&x);
            let mut worst: Option<(usize, f64, f64)> = None;
            for k in (0..4).filter(|&k| resting[k] && !free[k]) {
                let lambda: f64 = (0..4).map(|l| a[k][l] * x[l]).sum::<f64>() - b[k];
                let excess = lambda.abs() - holding(k, &tau);
                if excess > 0.0 && worst.is_none_or(|(_, e, _)| excess > e) {
                    worst = Some((k, excess, lambda));
                }
            }
            let Some((k, _, lambda)) = worst else { break };
            free[k] = true;
            dir[k] = -signum0(lambda);
            b[k] -= dir[k] * kinetic(k, &tau);
            x = solve_free(&a, &b, &free);
        }
        self.joint_torque = if spring.is_some() {
            [0, 1, 2].map(|j| springs[j].1 - springs[j].0 * x[j + 1])
        } else {
            torque(&x)
        };
        // Velocities first, then positions with the new velocities; a
        // coordinate whose velocity would reverse stops (the stick test
        // decides the next step).
        let mut new = [0.0; 4];
        for k in 0..4 {
            if free[k] {
                let next = vel[k] + dt * x[k];
                new[k] = if signum0(next) == -dir[k] { 0.0 } else { next };
            }
        }
        let dphi = dt * new[0];
        self.phi_dot = new[0];
        self.phi += dphi;
        self.pile_torque = if on_pile {
            pile.advance(self.pile_torque, dphi)
        } else {
            0.0
        };
        for j in 0..3 {
            let mut rate = new[j + 1];
            let mut theta = self.theta[j] + dt * rate;
            let stop = if theta <= self.joint_min[j] && rate <= 0.0 {
                Some(self.joint_min[j])
            } else if theta >= self.joint_max[j] && rate >= 0.0 {
                Some(self.joint_max[j])
            } else {
                None
            };
            if let Some(limit) = stop {
                // The stop is inside the robot: the angular momentum about the
                // contact keeps, so the body takes the joint's share.
                if rolling && links.m[0][0] > 0.0 {
                    self.phi_dot += links.m[0][j + 1] * rate / links.m[0][0];
                }
                theta = limit;
                rate = 0.0;
            }
            self.theta[j] = theta;
            self.theta_dot[j] = rate;
            if spring.is_none() {
                self.gear[j] = theta;
                self.gear_dot[j] = rate;
            }
            self.motor_current[j] = (v_supply * self.duty[j] - kt * n * self.gear_dot[j]) / ra;
        }
        dphi
    }

    /// Finds the rim feature on the ground (`Kinematics::rim_contact`) and
    /// moves the contact to it: a new arc becomes the base (φ and φ̇
    /// re-expressed in its frame c), and a jump of the contact point (across
    /// a notch) is a plastic impact that keeps the angular momentum about the
    /// new point (the self-locking joints keep their rates).
    /// Returns the feature, the contact point and the centre the base turns
    /// about (mm, base frame c), and the contact patch when on one.
    fn update_contact(&mut self) -> (Feature, Vector2<f64>, Vector2<f64>, Option<ContactPatch>) {
        // The ring is open at the feet (φ = 0°/360°): there the grounded link
        // switches between 0 and 3 as eq. (1) does, by φ alone (the feet, on
        // which the robot stands there, are not modelled as rim).
        let back = model::kinematics::wrap_pi(self.phi) < 0.0;
        let feet = match self.base {
            0 if back => Some(3),
            3 if !back => Some(0),
            _ => None,
        };
        if let Some(b) = feet {
            self.cross_the_feet(b);
        }
        let mut patch = self.contact_patch();
        if let Some(p) = patch.filter(|p| p.share > 0.5) {
            // The neighbour carries more: its frame c becomes the base's
            // (the same patch, seen from there, has it carry less).
            // Without a last contact the robot was just set down (or came
            // over the feet, or off a magnet): a new base, not a crossing.
            if let Some((f, q)) = self.contact {
                self.contact = Some((f, self.make_base(p.neighbour, q)));
                self.cross_a_joint();
            } else {
                self.make_base(p.neighbour, Vector2::zeros());
            }
            patch = self.contact_patch();
        }
        if let Some(patch) = patch {
            let feature = Feature::Patch(patch.neighbour);
            let q = patch.centre + self.bottom_of_arc();
            self.move_contact_along_the_ground(feature, q);
            return (feature, q, patch.centre, Some(patch));
        }
        let c = self
            .kin
            .rim_contact(&self.theta, self.base, self.phi, CONTACT_TOL_MM);
        let (feature, q) = match c {
            RimContact::Arc { link, point } => (Feature::Arc(link), point),
            RimContact::Corner { link, point } => (Feature::Corner(link), point),
        };
        if let Some((old_feature, q_old)) = self.contact {
            if old_feature != feature {
                let dq = q - q_old;
                let (s, co) = self.phi.sin_cos();
                // Both points are on the ground: the contact moves along it.
                self.x_mm += dq.x * co + dq.y * s;
                if dq.norm() > 1e-6 {
                    let pose = self.chain.pose(&self.theta, self.base, true);
                    let (p_old, p_new) = (q_old / 1000.0, q / 1000.0);
                    self.phi_dot *= self.chain.inertia_between(&pose, p_old, p_new)
                        / self.chain.inertia_between(&pose, p_new, p_new);
                }
            }
        }
        let q = match feature {
            Feature::Arc(link) if link != self.base => {
                let q = self.make_base(link, q);
                // As above: only a contact that was on another arc crosses.
                if self.contact.is_some() {
                    self.cross_a_joint();
                }
                q
            }
            _ => q,
        };
        self.contact = Some((feature, q));
        let centre = match feature {
            Feature::Arc(_) => Vector2::zeros(),
            _ => q,
        };
        (feature, q, centre, None)
    }

    /// The contact is now `feature` at `q` (base frame c, mm): the robot's
    /// position follows the contact point's travel along the ground
    /// (tangent (cos φ, sin φ) in frame c).
    fn move_contact_along_the_ground(&mut self, feature: Feature, q: Vector2<f64>) {
        if let Some((_, q_old)) = self.contact {
            let (s, c) = self.phi.sin_cos();
            self.x_mm += (q - q_old).dot(&Vector2::new(c, s));
        }
        self.contact = Some((feature, q));
    }

    /// Makes link `link` the base: φ and φ̇ re-expressed in its frame c;
    /// returns the point `q` (old base's frame c) in the new one.
    fn make_base(&mut self, link: usize, q: Vector2<f64>) -> Vector2<f64> {
        let arcs = self.kin.rim_arcs(&self.theta, self.base);
        // The new base turns relative to the old one with the joint between
        // them.
        let turning: f64 = (0..3)
            .map(|j| sign(self.base, link, j) * self.theta_dot[j])
            .sum();
        self.phi -= arcs[link].rotation;
        self.phi_dot -= turning;
        self.base = link;
        let (s, co) = arcs[link].rotation.sin_cos();
        let p = q - arcs[link].centre;
        // Into the new base's frame c (rotate by −ρ).
        Vector2::new(co * p.x + s * p.y, -s * p.x + co * p.y)
    }

    /// The bottom of the base's circle at φ (direction φ − 90° in its frame
    /// c, radius R), mm.
    fn bottom_of_arc(&self) -> Vector2<f64> {
        let a = self.phi - std::f64::consts::FRAC_PI_2;
        Vector2::new(a.cos(), a.sin()) * self.radius * 1000.0
    }

    /// The contact patch when it lies across a joint of the base (not the
    /// feet, which are not rim): the half-width of
    /// `rolling.contact_patch_half_angle_deg`, widened to the corner's angle
    /// κ (the joint's deviation from the closed ring) where that is larger,
    /// so a corner the patch cannot span is still crossed inside it. With
    /// κ small the arcs' centres lie κ·R apart across the rim, and blending
    /// them is what compliant pile does; with κ large the blended circle is
    /// at most R·κ²/8 below the corner it replaces.
    fn contact_patch(&self) -> Option<ContactPatch> {
        let half = self.drawn.rolling.contact_patch_half_angle_deg.to_radians();
        if half <= 0.0 {
            return None;
        }
        let r = self.radius * 1000.0;
        let arcs = self.kin.rim_arcs(&self.theta, self.base);
        let (start, end) = model::kinematics::rim_span(self.base);
        let (s, c) = self.phi.sin_cos();
        let (down, along) = (Vector2::new(s, -c), Vector2::new(c, s));
        let joints = [
            (self.base < 3).then(|| (self.base + 1, end, true)),
            (self.base > 0).then(|| (self.base.wrapping_sub(1), start, false)),
        ];
        joints.into_iter().flatten().find_map(|(g, at, ahead)| {
            let joint = Vector2::new(at.sin(), -at.cos()) * r;
            let kink = model::kinematics::wrap_pi(arcs[g].rotation).abs();
            let width = half.max(kink);
            // Measured from the middle of the two centres' bottoms, the same
            // point in either link's frame, so the handover is seamless.
            let middle = arcs[g].centre * 0.5 + down * r;
            let u = -(joint - middle).dot(&along) / (r * width);
            if u.abs() >= 1.0 {
                return None;
            }
            let past = share_past_joint(u);
            let share = if ahead { past } else { 1.0 - past };
            let centre = arcs[g].centre;
            // Derivatives of the share through u (along φ, and through the
            // neighbour's centre, which turns about the joint with θ_j).
            let d_share_du = 0.75 * (1.0 - u * u) * if ahead { 1.0 } else { -1.0 };
            let u_phi = (r + (joint - middle).dot(&down)) / (r * width);
            let j = self.base.min(g);
            let d_centre = perp(centre - joint) * sign(self.base, g, j);
            let mut u_theta = (d_centre * 0.5).dot(&along) / (r * width);
            if kink > half {
                // The width is the corner's angle, which turns with θ_j.
                let rho = model::kinematics::wrap_pi(arcs[g].rotation);
                u_theta -= u / width * sign(self.base, g, j) * rho.signum();
            }
            let mut lift = [0.0; 4];
            lift[0] = d_share_du * u_phi * centre.dot(&down);
            lift[j + 1] = d_share_du * u_theta * centre.dot(&down) + share * d_centre.dot(&down);
            Some(ContactPatch {
                neighbour: g,
                share,
                centre: centre * share,
                lift,
            })
        })
    }

    /// The rim has left one link's arc for the next one's over the joint
    /// between them (the base is the new link): the landing on the new arc,
    /// the joint's housing on the pile, takes the logarithmic decrement
    /// `rolling.joint_crossing_decrement` = δ off the rolling: φ̇'s excess
    /// over the least-energy rate the joints' motion leaves scales by e^(−δ)
    /// ([`KineticInPhiDot::after_decrement`]; 0, off: rigid arcs meeting in
    /// a sharp convex corner are crossed without loss, docs/simulator.md
    /// "Joint crossings"). Across a notch it comes on top of the hop's
    /// plastic impact (`update_contact`), which the same housing makes.
    fn cross_a_joint(&mut self) {
        let decrement = self.drawn.rolling.joint_crossing_decrement;
        if decrement.is_nan() || decrement <= 0.0 {
            return;
        }
        let kinetic = self.kinetic_in_phi_dot(self.base, self.contact_point_mm() / 1000.0);
        self.phi_dot = kinetic.after_decrement(self.phi_dot, decrement);
    }

    /// The links' kinetic energy as a function of φ̇, the joints keeping
    /// their rates, with `base` on the ground at `contact` (m, its frame c).
    fn kinetic_in_phi_dot(&self, base: usize, contact: Vector2<f64>) -> KineticInPhiDot {
        let pose = self.chain.pose(&self.theta, base, true);
        let support = Support::Ground {
            phi: self.phi,
            phi_dot: self.phi_dot,
            contact,
            centre: contact,
        };
        let g = self.drawn.rolling.gravity_m_s2;
        let m = self.chain.dynamics(&pose, &self.theta_dot, support, g).m;
        KineticInPhiDot::of(&m, &self.theta_dot)
    }

    /// Hands the robot over the feet from the base to link `to` (0 or 3), by
    /// φ alone. With the joints off nominal the two feet's arcs are two
    /// circles, so that puts the robot down on the other arc turned by the
    /// sum of the joints' deviations, its CG higher or lower by up to
    /// several millimetres: a step in the potential energy. The feet take
    /// that step (they are not modelled): the robot climbs it with its
    /// rolling energy or, without enough, stops on them where it was; a
    /// drop is absorbed by the landing. The switch makes no energy, but
    /// for the joints' own motion: after a drop the robot lands with at
    /// least the kinetic energy the joints' rates alone hold.
    fn cross_the_feet(&mut self, to: usize) {
        let g = self.drawn.rolling.gravity_m_s2;
        // The potential, and the kinetic energy as a function of φ̇ (the
        // joints keep their rates), on base `base`.
        let on = |s: &SimRobot, base: usize| {
            let p = s
                .kin
                .rim_contact(&s.theta, base, s.phi, CONTACT_TOL_MM)
                .point()
                / 1000.0;
            let pose = s.chain.pose(&s.theta, base, true);
            let v = s.chain.potential(&pose, s.phi, p, g);
            (v, s.kinetic_in_phi_dot(base, p))
        };
        let (v_from, kinetic_from) = on(self, self.base);
        let (v_to, kinetic_to) = on(self, to);
        let climb = v_to - v_from;
        // The energy it brings is about the contact it leaves, and φ̇ after
        // the switch is what leaves that energy (less a climb; a drop is
        // absorbed by the landing) about the new one. With the joints far
        // off nominal the inertias about the two feet's contacts differ
        // severalfold: keeping φ̇ across the switch made ½·ΔI·φ̇² (the
        // paper objective's 4 mm path, joint 3 at 150°: +1.6 J at 720 °/s,
        // a robot spinning up to 10⁵ °/s).
        let left = kinetic_from.at(self.phi_dot) - climb.max(0.0);
        // After a drop the robot lands whatever the joints do: at least at
        // the least energy the new support has (the joints' rates alone).
        let landing = (climb <= 0.0).then(|| kinetic_to.least_phi_dot());
        match kinetic_to.phi_dot_for(left, self.phi_dot).or(landing) {
            Some(phi_dot) => {
                self.phi_dot = phi_dot;
                self.base = to;
                self.contact = None;
            }
            None => {
                // Not enough to climb the step: held on the feet, on the
                // side it came from (φ = 0 is link 0's).
                let turn = (self.phi / std::f64::consts::TAU).round() * std::f64::consts::TAU;
                self.phi = if self.base == 0 { turn } else { turn - 1e-9 };
                self.phi_dot = 0.0;
            }
        }
    }

    fn step_walking(&mut self) {
        let foot = if self.magnets.is_on(0) { 0 } else { 1 };
        let (offset, _) = model::gait::foot_two_offset(&self.kin, &self.theta);
        // Robot position = midpoint of the feet; foot two = foot one + offset.
        let anchor_x = match self.anchor {
            Some((f, x)) if f == foot => x,
            _ => {
                let x = if foot == 0 {
                    self.x_mm - offset / 2.0
                } else {
                    self.x_mm + offset / 2.0
                };
                self.anchor = Some((foot, x));
                x
            }
        };
        self.x_mm = if foot == 0 {
            anchor_x + offset / 2.0
        } else {
            anchor_x - offset / 2.0
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::multibody::Pose;
    use crate::params::DEFAULT_SIM_TOML;

    /// The keys of the shipped file (`table.key`), each with the comment
    /// lines since the previous key of its table (a key right below another
    /// shares its comment).
    fn shipped_keys() -> Vec<(String, String)> {
        let (mut table, mut comment, mut keys) = (String::new(), String::new(), Vec::new());
        for line in DEFAULT_SIM_TOML.lines().map(str::trim) {
            if let Some(t) = line.strip_prefix('[') {
                table = t.trim_end_matches(']').to_string();
                comment.clear();
            } else if let Some(c) = line.strip_prefix('#') {
                comment.push_str(c);
            } else if let Some((key, _)) = line.split_once('=') {
                keys.push((format!("{table}.{}", key.trim()), comment.clone()));
            }
        }
        keys
    }

    /// What the shipped file's header promises: every key is required (the
    /// error names the missing one) but those added after files without
    /// them were written, which are off when absent, and every value says
    /// where it comes from. `[integration]` is the integrator's step, not
    /// the robot's.
    #[test]
    fn every_shipped_key_is_required_and_names_its_source() {
        SimParams::default();
        let keys = shipped_keys();
        let tables: std::collections::BTreeSet<_> = keys
            .iter()
            .map(|(k, _)| k.split('.').next().unwrap())
            .collect();
        assert_eq!(
            tables.into_iter().collect::<Vec<_>>(),
            [
                "initial",
                "integration",
                "magnet",
                "motor",
                "perturbation",
                "rolling",
                "sensors",
                "supply"
            ]
        );
        for (key, comment) in &keys {
            let sourced = ["[paper]", "[datasheet]", "[assumed]"]
                .iter()
                .any(|tag| comment.contains(tag));
            assert!(
                sourced || key.starts_with("integration."),
                "{key}: no source"
            );
            let name = key.rsplit('.').next().unwrap();
            let without: String = DEFAULT_SIM_TOML
                .lines()
                .filter(|l| l.split_once('=').map(|(k, _)| k.trim()) != Some(name))
                .map(|l| format!("{l}\n"))
                .collect();
            if crate::params::KEYS_OFF_WHEN_ABSENT.contains(&key.as_str()) {
                // Absent reads as the same file with the key at 0, its off value.
                let zeroed: String = DEFAULT_SIM_TOML
                    .lines()
                    .map(|l| match l.split_once('=') {
                        Some((k, _)) if k.trim() == name => format!("{name} = 0.0\n"),
                        _ => format!("{l}\n"),
                    })
                    .collect();
                assert_eq!(
                    SimParams::from_toml_str(&without).expect(key),
                    SimParams::from_toml_str(&zeroed).expect(key),
                    "{key}: off when absent"
                );
                continue;
            }
            let e = SimParams::from_toml_str(&without).expect_err(key);
            assert!(e.to_string().contains(name), "{key}: {e}");
        }
    }

    /// The shipped start state is the closed ring of the shipped robot
    /// description (its θ_nom on every joint), at φ = 0.
    #[test]
    fn the_shipped_start_is_the_closed_ring_of_the_robot_description() {
        let p = SimParams::default();
        let nominal = Robot::default_rdb().nominal_joints();
        for (j, (deg, nom)) in p.initial.theta_deg.iter().zip(nominal).enumerate() {
            assert!(
                (deg.to_radians() - nom).abs() < 1e-12,
                "joint {}: {deg}° against θ_nom {}°",
                j + 1,
                nom.to_degrees()
            );
        }
        assert_eq!(p.initial.phi_deg, 0.0);
    }

    #[test]
    fn unknown_key_is_rejected_by_name() {
        let text =
            DEFAULT_SIM_TOML.replace("gear_ratio = 500.0", "gear_ratio = 500.0\ngear_ration = 1");
        let err = SimParams::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("gear_ration"), "{err}");
    }

    #[test]
    fn kinetic_above_static_is_rejected() {
        let p = SimParams::default();
        let text = DEFAULT_SIM_TOML.replace(
            &format!("kinetic_torque_nm = {:?}", p.rolling.kinetic_torque_nm),
            "kinetic_torque_nm = 0.01",
        );
        let err = SimParams::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("rolling.kinetic_torque_nm"), "{err}");
    }

    #[test]
    fn a_negative_pile_stiffness_is_rejected() {
        let text = DEFAULT_SIM_TOML.replace(
            "pile_stiffness_nm_per_rad = ",
            "pile_stiffness_nm_per_rad = -1.0 #",
        );
        let err = SimParams::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("rolling.pile_stiffness_nm_per_rad"), "{err}");
    }

    #[test]
    fn a_negative_or_infinite_joint_crossing_decrement_is_rejected() {
        for bad in ["-0.1", "nan", "inf"] {
            let text = DEFAULT_SIM_TOML.replace(
                "joint_crossing_decrement = ",
                &format!("joint_crossing_decrement = {bad} #"),
            );
            let err = SimParams::from_toml_str(&text).unwrap_err().to_string();
            assert!(
                err.contains("rolling.joint_crossing_decrement"),
                "{bad}: {err}"
            );
        }
    }

    /// Review (2026-12-25): the check took |φ₀|, so a start behind φ = 0,
    /// which docs/simulator.md rules out, was taken.
    #[test]
    fn a_start_rolling_angle_behind_zero_is_rejected() {
        let text = DEFAULT_SIM_TOML.replace("\nphi_deg = 0.0", "\nphi_deg = -5.0");
        assert_ne!(text, DEFAULT_SIM_TOML);
        let err = SimParams::from_toml_str(&text).unwrap_err().to_string();
        assert!(
            err.contains("initial.phi_deg") && err.contains(">= 0"),
            "{err}"
        );
    }

    #[test]
    fn a_contact_patch_wider_than_link_0s_half_arc_is_rejected() {
        let text = DEFAULT_SIM_TOML.replace(
            "contact_patch_half_angle_deg = 0.0",
            "contact_patch_half_angle_deg = 30.0",
        );
        assert_ne!(text, DEFAULT_SIM_TOML);
        let err = SimParams::from_toml_str(&text).unwrap_err().to_string();
        assert!(
            err.contains("rolling.contact_patch_half_angle_deg"),
            "{err}"
        );
        let ok = text.replace("= 30.0", "= 8.0");
        assert!(SimParams::from_toml_str(&ok).is_ok());
    }

    #[test]
    fn a_worm_that_is_not_self_locking_is_rejected() {
        let p = SimParams::default();
        let text = DEFAULT_SIM_TOML.replace(
            &format!("gear_load_friction = {:?}", p.motor.gear_load_friction),
            "gear_load_friction = 0.5",
        );
        let err = SimParams::from_toml_str(&text).unwrap_err().to_string();
        assert!(
            err.contains("motor.gear_load_friction") && err.contains("self-locking"),
            "{err}"
        );
    }

    /// The drive's keys: negative values, play without compliance and a
    /// compliance too stiff for the split step are refused by name.
    #[test]
    fn a_drive_with_bad_backlash_or_compliance_is_rejected() {
        let p = SimParams::default();
        let with = |backlash: f64, compliance: f64| {
            let text = DEFAULT_SIM_TOML
                .replace(
                    &format!("backlash_deg = {:?}", p.motor.backlash_deg),
                    &format!("backlash_deg = {backlash:?}"),
                )
                .replace(
                    &format!(
                        "compliance_rad_per_nm = {:?}",
                        p.motor.compliance_rad_per_nm
                    ),
                    &format!("compliance_rad_per_nm = {compliance:?}"),
                );
            SimParams::from_toml_str(&text).map_err(|e| e.to_string())
        };
        assert!(with(1.0, 0.01).is_ok());
        assert!(with(0.0, 0.0).is_ok_and(|p| p.motor.is_rigid()));
        for (backlash, compliance, key) in [
            (-1.0, 0.01, "motor.backlash_deg"),
            (1.0, -0.01, "motor.compliance_rad_per_nm"),
            (1.0, 0.0, "motor.backlash_deg"),
            (0.0, 1e-6, "motor.compliance_rad_per_nm"),
            (90.0, 0.01, "motor.backlash_deg"),
        ] {
            let err = with(backlash, compliance).unwrap_err();
            assert!(err.contains(key), "{backlash}, {compliance}: {err}");
        }
    }

    fn nominal(seed: u64) -> SimRobot {
        SimRobot::new(
            SimParams::default().nominal().rigid(),
            &Robot::default_rdb(),
            Calibration::default(),
            seed,
        )
    }

    #[test]
    fn nominal_ring_stays_put() {
        let mut s = nominal(1);
        s.step_ms(2000);
        let t = s.truth();
        assert!(t.phi.abs() < 1e-9, "{}", t.phi);
        assert!(t.cg_length_mm < 1.0, "{}", t.cg_length_mm);
    }

    #[test]
    fn joint_holds_at_zero_duty_and_moves_with_duty() {
        let mut s = nominal(1);
        s.set_magnets(Magnets::BOTH); // hold φ: joints only
        let t0 = s.theta();
        s.step_ms(500);
        assert_eq!(s.theta(), t0);
        s.set_duty([5000, -5000, 0]);
        s.step_ms(500);
        let t1 = s.theta();
        assert!(t1[0] > t0[0] + 0.05, "{t1:?}");
        assert!(t1[1] < t0[1] - 0.05, "{t1:?}");
        assert_eq!(t1[2], t0[2]);
        // Below the breakaway duty (~5.6 %) nothing moves.
        s.set_duty([0; 3]);
        s.step_ms(200);
        let t2 = s.theta();
        s.set_duty([500, 0, 0]);
        s.step_ms(500);
        assert_eq!(s.theta(), t2);
    }

    #[test]
    fn joint_speed_is_limited_near_robot_max_speed() {
        let mut s = nominal(1);
        s.set_magnets(Magnets::BOTH);
        s.set_duty([PWM_FULL_SCALE, 0, 0]);
        s.step_ms(300);
        let w = s.joint_speed()[0].to_degrees();
        assert!((70.0..95.0).contains(&w), "{w} deg/s");
        let (im, _) = s.supply_currents();
        assert!(im > 0.1 && im < 1.0, "{im} A");
    }

    /// AGMA's worm friction law as published (Shigley eq. 15-38), at the
    /// sliding speeds the robot's worms see (0-3 m/s).
    #[test]
    fn the_worm_friction_share_is_agmas_law() {
        use crate::params::worm_friction_scale as f;
        let ft_min = |v: f64| v / crate::params::FT_PER_MIN_PER_M_PER_S;
        assert_eq!(f(0.0), 1.0);
        // Sliding at all: the kinetic branch's 0.124 at V_s → 0.
        assert!((f(1e-9) - 0.124 / 0.150).abs() < 1e-4, "{}", f(1e-9));
        // The two branches meet at 10 ft/min within 0.002 of μ.
        let (below, above) = (f(ft_min(10.0)), f(ft_min(10.0) * (1.0 + 1e-9)));
        assert!((below - above).abs() * 0.150 < 0.002, "{below} {above}");
        // The law's values worked by hand: 100 ft/min (0.51 m/s) μ = 0.0550,
        // 1000 ft/min (5.1 m/s) μ = 0.0208.
        assert!(
            (f(ft_min(100.0)) * 0.150 - 0.0550).abs() < 5e-5,
            "{}",
            f(ft_min(100.0)) * 0.150
        );
        assert!(
            (f(ft_min(1000.0)) * 0.150 - 0.0208).abs() < 5e-5,
            "{}",
            f(ft_min(1000.0)) * 0.150
        );
        // It falls with speed, and a direction does not matter.
        let mut last = f(1e-6);
        for k in 1..=300 {
            let v = 0.01 * f64::from(k);
            assert!(f(v) < last, "at {v} m/s");
            assert_eq!(f(v), f(-v));
            last = f(v);
        }
        // Without a pitch radius the friction is the same at every speed.
        let m = SimParams::default().motor;
        let off = crate::params::Motor {
            worm_pitch_radius_mm: 0.0,
            ..m
        };
        assert_eq!(off.worm_friction_share(1.5), 1.0);
    }

    /// With the worm's pitch radius set, the friction at rest (breakaway)
    /// is what the Coulomb and load parameters say, and the running friction
    /// follows AGMA's law: the same duty breaks a joint away at the same
    /// threshold, and at full speed it runs faster on less current.
    #[test]
    fn a_sliding_worm_runs_on_less_friction_than_it_breaks_away_from() {
        let with_radius = |r: f64| {
            let mut p = SimParams::default().nominal().rigid();
            p.motor.worm_pitch_radius_mm = r;
            let mut s = SimRobot::new(p, &Robot::default_rdb(), Calibration::default(), 1);
            s.set_magnets(Magnets::BOTH); // the joints only
            s
        };
        // The smallest duty (in 0.1 % steps) that moves joint 1 from rest.
        let breakaway = |r: f64| {
            (1..200i16)
                .map(|k| k * 10)
                .find(|&d| {
                    let mut s = with_radius(r);
                    let t0 = s.theta();
                    s.set_duty([d, 0, 0]);
                    s.step_ms(50);
                    s.theta() != t0
                })
                .expect("some duty moves the joint")
        };
        assert_eq!(breakaway(0.0), breakaway(3.0));
        let full_speed = |r: f64| {
            let mut s = with_radius(r);
            s.set_duty([PWM_FULL_SCALE, 0, 0]);
            s.step_ms(300);
            (s.joint_speed()[0], s.supply_currents().0)
        };
        let (w_const, i_const) = full_speed(0.0);
        let (w_agma, i_agma) = full_speed(3.0);
        assert!(w_agma > w_const, "{w_agma} against {w_const} rad/s");
        // The compliant drive steps its gears on their own (`step_gears`):
        // the same law there.
        let compliant = |r: f64| {
            let mut p = SimParams::default().nominal();
            p.motor.compliance_rad_per_nm = 1e-3;
            p.motor.worm_pitch_radius_mm = r;
            let mut s = SimRobot::new(p, &Robot::default_rdb(), Calibration::default(), 1);
            s.set_magnets(Magnets::BOTH);
            // Held by both magnets the links load no drive: unloaded
            // springs, as the rigid drive's joints carry nothing.
            s.set_joint_angles(s.theta());
            s.set_duty([PWM_FULL_SCALE, 0, 0]);
            s.step_ms(300);
            (s.joint_speed()[0], s.supply_currents().0)
        };
        let (wc_const, ic_const) = compliant(0.0);
        let (wc_agma, ic_agma) = compliant(3.0);
        assert!(
            wc_agma > wc_const,
            "compliant: {wc_agma} against {wc_const} rad/s"
        );
        assert!(
            (ic_agma - i_agma).abs() < 0.05 * i_agma && (ic_const - i_const).abs() < 0.05 * i_const,
            "compliant {ic_agma} and {ic_const} A, rigid {i_agma} and {i_const} A"
        );
        // The unloaded joint's current is the Coulomb part's and the
        // viscous part's: the Coulomb part falls to the law's share at
        // about 770 rad/s × 3 mm (2.3 m/s: 0.2 of its value at rest).
        let m = SimParams::default().motor;
        let kt = m.torque_constant_nm_per_a;
        let viscous_a = m.gear_viscous_nm_s * w_agma * m.gear_ratio / kt;
        let coulomb_a = i_agma - viscous_a - 3.0 * m.bridge_quiescent_a;
        let share = crate::params::worm_friction_scale(w_agma * m.gear_ratio * 3e-3);
        assert!((0.15..0.3).contains(&share), "{share}");
        assert!(
            (coulomb_a - share * m.gear_coulomb_nm / kt).abs()
                < 0.1 * share * m.gear_coulomb_nm / kt,
            "Coulomb current {coulomb_a} A, the law's {} A",
            share * m.gear_coulomb_nm / kt
        );
        assert!(i_agma < 0.7 * i_const, "{i_agma} against {i_const} A");
    }

    #[test]
    fn rolls_toward_psi_and_stops() {
        let mut s = nominal(1);
        // A shape with L = 10 mm and ψ = 57° on links 0 and 1 (the segment
        // boundaries of the grounded link are at 0° and 60°: start inside).
        let th = [
            120f64.to_radians(),
            130f64.to_radians(),
            110f64.to_radians(),
        ];
        s.set_joint_angles(th);
        s.set_phi(10f64.to_radians());
        let t0 = s.truth();
        assert!(t0.cg_length_mm > 3.0, "{t0:?}");
        // Lightly damped by the carpet: the swings die out within a minute
        // and a half.
        s.step_ms(90_000);
        let t = s.truth();
        assert!(t.phi_dot == 0.0, "{t:?}");
        let err = model::kinematics::wrap_pi(t.phi - t.cg_angle).to_degrees();
        assert!(err.abs() < 5.0, "{err} deg, {t:?}");
        assert!(t.phi.to_degrees() > 50.0, "{t:?}");
        // Distance is about R·Δφ. Not exactly: this shape opens the ring at
        // the feet by ~30 mm, and the robot starts on the corner of link 3's
        // foot, pivots on it to φ ≈ 44° and then rolls on link 0's rim (the
        // contact hops across the gap); rolling on an arc alone it is exact
        // (`pivots_on_a_convex_corner_then_rolls_on_the_next_link`).
        let r = Robot::default_rdb().rolling_radius();
        assert!(
            (t.distance_mm - r * (t.phi - 10f64.to_radians())).abs() < 1.0,
            "{} vs {}",
            t.distance_mm,
            r * (t.phi - 10f64.to_radians()),
        );
    }

    fn frictionless() -> SimRobot {
        frictionless_with_patch(SimParams::default().rolling.contact_patch_half_angle_deg)
    }

    /// No carpet resistance; the contact patch `patch_deg` wide (0: rigid).
    fn frictionless_with_patch(patch_deg: f64) -> SimRobot {
        viscous_carpet(0.0, patch_deg)
    }

    /// The nominal robot on a carpet with viscous resistance `viscous_nm_s`
    /// only, and the contact patch `patch_deg` wide (0: rigid).
    fn viscous_carpet(viscous_nm_s: f64, patch_deg: f64) -> SimRobot {
        SimRobot::new(
            viscous_carpet_params(viscous_nm_s, patch_deg),
            &Robot::default_rdb(),
            Calibration::default(),
            1,
        )
    }

    /// The parameters of [`viscous_carpet`]; the joint crossings take no
    /// decrement (rigid arcs meet in sharp corners: the geometry alone keeps
    /// energy).
    fn viscous_carpet_params(viscous_nm_s: f64, patch_deg: f64) -> SimParams {
        let mut p = SimParams::default().nominal().rigid();
        p.rolling.static_torque_nm = 0.0;
        p.rolling.kinetic_torque_nm = 0.0;
        p.rolling.viscous_nm_s = viscous_nm_s;
        p.rolling.contact_patch_half_angle_deg = patch_deg;
        p.rolling.joint_crossing_decrement = 0.0;
        p
    }

    /// A shape with joint 2 off nominal by `dtheta_deg` whose CG, with link 2
    /// grounded, sits near φ = 180° at L > 3 mm: it swings across joint 2.
    fn shape_near_joint_2(dtheta_deg: f64) -> [f64; 3] {
        let k = Kinematics::new(&Robot::default_rdb());
        let mut best = None;
        for a in 0..=60 {
            for b in 0..=60 {
                let th =
                    [90.0 + a as f64, 120.0 + dtheta_deg, 90.0 + b as f64].map(f64::to_radians);
                let cg = k.cg_offset(&th, 2);
                let err = (cg.angle.to_degrees() - 180.0).abs();
                if cg.length > 3.0 && best.is_none_or(|(e, _)| err < e) {
                    best = Some((err, th));
                }
            }
        }
        best.unwrap().1
    }

    /// Sets `s` down in the shape of [`shape_near_joint_2`] with joint 2 off
    /// by `dtheta_deg`, at φ = ψ + 35° (ψ its CG's angle, link 2 grounded):
    /// it swings across the joint.
    fn set_swinging_across_joint_2(s: &mut SimRobot, dtheta_deg: f64) {
        let th = shape_near_joint_2(dtheta_deg);
        s.set_joint_angles(th);
        let psi = Kinematics::new(&Robot::default_rdb())
            .cg_offset(&th, 2)
            .angle;
        s.set_phi(psi + 35f64.to_radians());
    }

    /// Swings across the joint-2 corner (φ = 180°) with joint 2 off nominal by
    /// `dtheta_deg`; returns (energy at start, min and max energy on the way,
    /// number of base-link changes, min φ reached).
    fn swing_across_joint_2(dtheta_deg: f64, patch_deg: f64) -> (f64, f64, f64, usize, f64) {
        let s = &mut frictionless_with_patch(patch_deg);
        set_swinging_across_joint_2(s, dtheta_deg);
        let e0 = s.mechanical_energy_j();
        let (mut lo, mut hi, mut switches, mut phi_min) = (e0, e0, 0, s.phi());
        let mut base = s.base_link();
        for _ in 0..3000 {
            s.step_tick();
            let e = s.mechanical_energy_j();
            lo = lo.min(e);
            hi = hi.max(e);
            phi_min = phi_min.min(s.phi());
            if s.base_link() != base {
                switches += 1;
                base = s.base_link();
            }
        }
        (e0, lo, hi, switches, phi_min)
    }

    #[test]
    fn energy_is_conserved_rolling_over_a_convex_corner_and_lost_in_a_notch() {
        let mut seen_convex = false;
        for dtheta in [-4.0, 4.0] {
            let (e0, lo, hi, switches, phi_min) = swing_across_joint_2(dtheta, 0.0);
            assert!(switches >= 1, "{dtheta}: never left link 2");
            assert!(phi_min < 178f64.to_radians(), "{dtheta}: {phi_min}");
            // The swing's kinetic energy is ~10 mJ; the integrator's drift is
            // far smaller, and energy never grows.
            assert!(hi - e0 < 1e-5, "{dtheta}: +{} J", hi - e0);
            let arcs =
                Kinematics::new(&Robot::default_rdb()).rim_arcs(&shape_near_joint_2(dtheta), 1);
            if arcs[2].rotation > 0.0 {
                seen_convex = true;
                assert!(e0 - lo < 1e-5, "{dtheta}: convex corner lost {} J", e0 - lo);
            } else {
                assert!(e0 - lo > 1e-5, "{dtheta}: a notch impact dissipates");
            }
        }
        assert!(seen_convex);
    }

    #[test]
    fn energy_is_conserved_across_a_joint_in_the_contact_patch() {
        let patch = 8.0;
        // Convex and concave corners alike: the patch blends the arcs, so a
        // notch is no impact any more. The potential's lift term
        // (ContactPatch::lift) is what keeps this: without it ±4° of joint 2
        // gained or lost 2 mJ of the ~10 mJ swing.
        // (2° with a 4° corner: the patch widened to the corner, κ > w.)
        let cases = [
            (-4.0, patch),
            (-0.5, patch),
            (0.5, patch),
            (4.0, patch),
            (-4.0, 2.0),
            (4.0, 2.0),
        ];
        for (dtheta, patch) in cases {
            let (e0, lo, hi, switches, phi_min) = swing_across_joint_2(dtheta, patch);
            assert!(switches >= 1, "{dtheta}: never left link 2");
            assert!(phi_min < 178f64.to_radians(), "{dtheta}: {phi_min}");
            assert!(hi - e0 < 5e-5, "{dtheta}: +{} J", hi - e0);
            assert!(e0 - lo < 5e-5, "{dtheta}: -{} J", e0 - lo);
        }
    }

    /// A frozen shape whose CG sits just short of joint 2 in link 1's frame
    /// (ψ₁ in 179.2-179.8°) and just past it in link 2's (ψ₂ − ρ in
    /// 180.5-182°): each arc's equilibrium lies on its own side of the joint.
    fn shape_straddling_joint_2() -> ([f64; 3], f64, f64) {
        let k = Kinematics::new(&Robot::default_rdb());
        let mut best = None;
        for a in 0..=80 {
            for d in 0..=40 {
                for b in 0..=80 {
                    let th = [
                        110.0 + 0.5 * a as f64,
                        120.0 - 1.0 + 0.05 * d as f64,
                        110.0 + 0.5 * b as f64,
                    ]
                    .map(f64::to_radians);
                    let (c1, c2) = (k.cg_offset(&th, 1), k.cg_offset(&th, 2));
                    let rot = k.rim_arcs(&th, 1)[2].rotation;
                    let (psi1, psi2) = (c1.angle.to_degrees(), (c2.angle + rot).to_degrees());
                    if c1.length > 3.0
                        && (179.2..179.8).contains(&psi1)
                        && (180.5..182.0).contains(&psi2)
                        && best.is_none_or(|(l, _, _, _)| c1.length > l)
                    {
                        best = Some((c1.length, th, psi1, psi2));
                    }
                }
            }
        }
        let (_, th, psi1, psi2) = best.expect("a shape straddling joint 2");
        (th, psi1.to_radians(), psi2.to_radians())
    }

    /// Where a robot of shape `th` comes to rest when set down 3° short of
    /// its link-1 equilibrium `psi1`, on a carpet with (overdamping) viscous
    /// resistance only: φ in the frame of link 1, and the base link.
    fn settle_straddling_joint_2(th: [f64; 3], psi1: f64, patch_deg: f64) -> (f64, usize) {
        let mut s = viscous_carpet(0.1, patch_deg);
        s.set_joint_angles(th);
        s.set_phi(psi1 - 3f64.to_radians());
        assert_eq!(s.base_link(), 1);
        s.step_ms(20_000);
        let phi = if s.base_link() == 2 {
            s.phi() + Kinematics::new(&Robot::default_rdb()).rim_arcs(&th, 1)[2].rotation
        } else {
            s.phi()
        };
        (phi, s.base_link())
    }

    #[test]
    fn the_contact_patch_rests_a_robot_on_a_joint_that_a_rigid_rim_holds_it_short_of() {
        let (th, psi1, psi2) = shape_straddling_joint_2();
        // Rigid arcs: it rolls forward onto its link-1 equilibrium and stays,
        // short of the joint (the corner between the two arcs is a ridge).
        let (phi, base) = settle_straddling_joint_2(th, psi1, 0.0);
        assert_eq!(base, 1);
        assert!(
            (phi - psi1).abs() < 0.1f64.to_radians(),
            "{} vs {}",
            phi.to_degrees(),
            psi1.to_degrees()
        );
        // In the pile the next arc takes load before the joint reaches the
        // ground: the robot rolls on past link 1's equilibrium and rests
        // between the two arcs' equilibria, on the joint, where the CG is
        // above the centre blended by the arcs' shares.
        let (phi, _) = settle_straddling_joint_2(th, psi1, 8.0);
        let deg = |x: f64| x.to_degrees();
        assert!(
            phi > psi1 + 0.3f64.to_radians(),
            "{} vs {}",
            deg(phi),
            deg(psi1)
        );
        assert!(phi < psi2, "{} vs {}", deg(phi), deg(psi2));
        assert!(
            (phi - std::f64::consts::PI).abs() < 1f64.to_radians(),
            "{}",
            deg(phi)
        );
    }

    #[test]
    fn pivots_on_a_convex_corner_then_rolls_on_the_next_link() {
        let mut s = frictionless_with_patch(0.0);
        let k = Kinematics::new(&Robot::default_rdb());
        // Find the sign of joint 2's error that makes a convex corner.
        let th = [4.0, -4.0]
            .map(shape_near_joint_2)
            .into_iter()
            .find(|th| k.rim_arcs(th, 1)[2].rotation > 0.0)
            .unwrap();
        s.set_joint_angles(th);
        let psi = Kinematics::new(&Robot::default_rdb())
            .cg_offset(&th, 2)
            .angle;
        s.set_phi(psi + 35f64.to_radians());
        assert_eq!(s.base_link(), 2);
        let mut corner_ticks = 0;
        let x_start = s.truth().distance_mm;
        let mut x_corner = None;
        for _ in 0..3000 {
            s.step_tick();
            if let Some((Feature::Corner(_), _)) = s.contact {
                corner_ticks += 1;
                // The contact point does not move on the ground while pivoting.
                let x = s.truth().distance_mm;
                assert!((x - *x_corner.get_or_insert(x)).abs() < 1e-9);
            }
        }
        assert!(corner_ticks > 0);
        assert!(x_corner.unwrap() < x_start);
    }

    /// Nothing dissipates and nothing drives: no carpet resistance, no gear
    /// friction (so no self-locking), motors without torque. The links swing
    /// freely on their joints under gravity while the robot rolls; returns
    /// the largest change of the energy of links and rotors (kinetic plus
    /// potential) over 0.3 s with `substeps` per millisecond.
    fn free_swing_energy_drift(substeps: u32) -> f64 {
        let mut p = SimParams::default().nominal().rigid();
        p.rolling.static_torque_nm = 0.0;
        p.rolling.kinetic_torque_nm = 0.0;
        p.rolling.viscous_nm_s = 0.0;
        p.motor.gear_coulomb_nm = 0.0;
        p.motor.gear_load_friction = 0.0;
        p.motor.gear_viscous_nm_s = 0.0;
        p.motor.torque_constant_nm_per_a = 0.0;
        p.integration.substeps_per_ms = substeps;
        let mut s = SimRobot::new(p, &Robot::default_rdb(), Calibration::default(), 1);
        // ψ = 116° on link 1, L = 4.7 mm: it swings in the middle of the arc.
        s.set_joint_angles([134.0, 125.0, 134.0].map(f64::to_radians));
        s.set_phi(125f64.to_radians());
        s.set_joint_rates([0.5, -0.6, 0.4]);
        s.set_phi_rate(0.3);
        let e0 = s.mechanical_energy_j();
        let (th0, phi0) = (s.theta(), s.phi());
        let mut drift = 0.0f64;
        for _ in 0..300 {
            s.step_tick();
            assert_eq!(s.contact(), Some((1, false)), "left link 1's arc");
            drift = drift.max((s.mechanical_energy_j() - e0).abs());
        }
        let swing: f64 = (0..3).map(|j| (s.theta()[j] - th0[j]).abs()).sum();
        assert!(swing > 0.1, "the joints hardly moved: {:?}", s.theta());
        assert!((s.phi() - phi0).abs() > 0.05, "did not roll");
        drift
    }

    /// The continuous model conserves energy: what the integrator loses
    /// (semi-implicit Euler) is small and shrinks in proportion to the step.
    #[test]
    fn energy_is_conserved_with_friction_and_motors_off() {
        let coarse = free_swing_energy_drift(10);
        let fine = free_swing_energy_drift(40);
        // Against ~30 mJ of kinetic energy moving to and from potential.
        assert!(coarse < 2e-5, "energy drifted by {coarse} J");
        let ratio = fine / coarse;
        assert!(
            (0.2..0.3).contains(&ratio),
            "4x finer steps: drift {fine} J against {coarse} J (first order: 1/4)"
        );
    }

    /// With the joints held (self-locking, no duty) the multibody is the
    /// rolling disc with an offset CG of the previous model, whose equation
    /// is integrated here on its own: I_P·φ̈ = m·g·Δx + m·R·Δx·φ̇² − τ_rr − b·φ̇
    /// with I_P = I_cg + m·|d|² (I_cg of the frozen shape), τ_rr the carpet's
    /// Coulomb law or, with a pile stiffness, the pile's torque (its law
    /// stepped as the simulator steps it, [`Pile`]).
    #[test]
    fn a_frozen_shape_rolls_as_the_rigid_rolling_model() {
        let mut coulomb = SimParams::default().nominal().rigid();
        coulomb.rolling.pile_stiffness_nm_per_rad = 0.0;
        // The old model's joints: a rigid drive.
        coulomb.motor.compliance_rad_per_nm = 0.0;
        coulomb.motor.backlash_deg = 0.0;
        frozen_shape_against_the_rigid_rolling_model(coulomb);
        let mut pile = coulomb;
        pile.rolling.pile_stiffness_nm_per_rad = 0.5;
        pile.rolling.static_torque_nm = 2e-3;
        pile.rolling.kinetic_torque_nm = 2e-3;
        frozen_shape_against_the_rigid_rolling_model(pile);
    }

    fn frozen_shape_against_the_rigid_rolling_model(p: SimParams) {
        let robot = Robot::default_rdb();
        let kin = Kinematics::new(&robot);
        // ψ = 116° on link 1, L = 4.7 mm: it swings in the middle of the arc.
        let th = [134.0f64, 125.0, 134.0].map(f64::to_radians);
        let mut s = SimRobot::new(p, &robot, Calibration::default(), 1);
        s.set_joint_angles(th);
        s.set_phi(95f64.to_radians());
        // The frozen shape as one rigid body: mass, CG and I_cg from the links.
        let m = robot.total_mass() / 1000.0;
        let chain = Chain::new(&robot, &kin);
        let pose = chain.pose(&th, 1, true);
        let g_cg = chain.cg(&pose);
        let i_cg: f64 = (0..4)
            .map(|i| chain.inertia[i] + chain.mass[i] * (pose.r[i] - g_cg).norm_squared())
            .sum();
        let cg = kin.cg_offset(&th, 1);
        let (l, psi) = (cg.length / 1000.0, cg.angle);
        let r = robot.rolling_radius() / 1000.0;
        let c = s.drawn().rolling;
        let pile = Pile {
            stiffness: c.pile_stiffness_nm_per_rad,
            saturation: c.kinetic_torque_nm,
        };
        let (mut phi, mut rate, mut tau_pile) = (95f64.to_radians(), 0.0f64, 0.0);
        let dt = TICK_S / f64::from(s.params().integration.substeps_per_ms);
        let mut worst = 0.0f64;
        let mut pile_worst = 0.0f64;
        for _ in 0..20_000 {
            assert_eq!(s.contact().map_or(1, |c| c.0), 1, "left link 1's arc");
            for _ in 0..s.params().integration.substeps_per_ms {
                let u = phi - psi;
                let dx = -l * u.sin();
                let d2 = r * r + l * l - 2.0 * r * l * u.cos();
                let i_p = i_cg + m * d2;
                let tau_g = m * c.gravity_m_s2 * dx;
                if pile.is_on() {
                    // The pile's torque at the step's end, linearly implicit.
                    let slope = pile.slope(tau_pile, signum0(rate));
                    let tau = tau_g + m * r * dx * rate * rate - tau_pile - dt * slope * rate;
                    rate += dt * (tau - c.viscous_nm_s * rate)
                        / (i_p + dt * c.viscous_nm_s + dt * dt * slope);
                    phi += dt * rate;
                    tau_pile = pile.advance(tau_pile, dt * rate);
                    continue;
                }
                if rate == 0.0 && tau_g.abs() <= c.static_torque_nm {
                    continue;
                }
                let dir = if rate != 0.0 {
                    rate.signum()
                } else {
                    tau_g.signum()
                };
                let tau = tau_g + m * r * dx * rate * rate - c.kinetic_torque_nm * dir;
                // The simulator takes the viscous term implicitly.
                let next = (rate * i_p + dt * tau) / (i_p + dt * c.viscous_nm_s);
                rate = if next.signum() == -dir { 0.0 } else { next };
                phi += dt * rate;
            }
            s.step_tick();
            assert_eq!(s.theta(), th, "the worm gears hold the shape");
            worst = worst.max((s.phi() - phi).abs());
            pile_worst = pile_worst.max((s.pile_torque() - tau_pile).abs());
        }
        assert!((phi - 95f64.to_radians()).abs() > 0.1, "never rolled");
        assert!(worst < 1e-9, "the models part by {worst} rad");
        assert!(pile_worst < 1e-9, "the piles part by {pile_worst} N·m");
    }

    /// A robot on carpet pile of stiffness `stiffness` (N·m/rad) saturating
    /// at `saturation` (N·m), no other resistance, on a rigid drive.
    fn on_pile(stiffness: f64, saturation: f64) -> SimRobot {
        let mut p = SimParams::default().nominal();
        p.motor.compliance_rad_per_nm = 0.0;
        p.motor.backlash_deg = 0.0;
        p.rolling.static_torque_nm = saturation;
        p.rolling.kinetic_torque_nm = saturation;
        p.rolling.viscous_nm_s = 0.0;
        p.rolling.pile_stiffness_nm_per_rad = stiffness;
        SimRobot::new(p, &Robot::default_rdb(), Calibration::default(), 1)
    }

    /// The pile stores energy and its hysteresis only loses it: over a free
    /// rocking of a frozen shape (the worms hold the joints) the energy of
    /// robot and pile never rises from one tick to the next, from a soft
    /// pile to one so stiff (10⁸ N·m/rad: a period of 0.08 ms against the
    /// robot's ~0.02 kg·m² about the contact, under one step) that an
    /// explicit step of its torque chatters (measured: +2.5e-11 J in a tick
    /// on the soft pile, and the stiff one never comes to rest, 1e-5 rad/s
    /// after 6 s); and the rocking dies out.
    #[test]
    fn the_pile_never_creates_energy_over_a_free_rocking() {
        for stiffness in [0.3, 30.0, 1e6, 1e8] {
            let mut s = on_pile(stiffness, 3e-3);
            // ψ = 116° on link 1, L = 4.7 mm, let go 12° from it.
            s.set_joint_angles([134.0, 125.0, 134.0].map(f64::to_radians));
            s.set_phi(128f64.to_radians());
            let energy = |s: &SimRobot| s.mechanical_energy_j() + s.pile_energy_j();
            let e0 = energy(&s);
            let mut rise = 0.0f64;
            let mut last = e0;
            for _ in 0..6000 {
                s.step_tick();
                let e = energy(&s);
                rise = rise.max(e - last);
                last = e;
                assert!(s.pile_torque().abs() <= 3e-3 * (1.0 + 1e-12));
            }
            // ~1.2 mJ of swing, all of it lost; rounding is far smaller.
            assert!(rise < 1e-12, "σ = {stiffness}: rose {rise} J in a tick");
            assert!(
                e0 - last > 1e-3,
                "σ = {stiffness}: lost only {} J",
                e0 - last
            );
            if stiffness >= 1e6 {
                let rate = s.truth().phi_dot;
                assert!(rate.abs() < 1e-9, "σ = {stiffness}: still at {rate} rad/s");
            }
        }
    }

    /// Below its saturation the pile holds the robot elastically: the
    /// gravity torque of a frozen shape set down off its balance deflects
    /// the pile by a few τ_c/σ (where it rests depends on the swing it made
    /// getting there: the loop's history) and no further, at rest with the
    /// pile's torque equal to gravity's (a creep, not a roll); above it the
    /// robot rolls.
    #[test]
    fn a_torque_below_the_piles_saturation_deflects_it_and_above_rolls_it() {
        let (stiffness, saturation) = (1.0, 3e-3);
        let th = [134.0, 125.0, 134.0].map(f64::to_radians);
        let robot = Robot::default_rdb();
        let cg = Kinematics::new(&robot).cg_offset(&th, 1);
        let weight_arm = robot.total_mass() / 1000.0 * 9.81 * cg.length / 1000.0;
        let travel = |torque: f64| {
            let mut s = on_pile(stiffness, saturation);
            // Damped, so that it settles within the test (the hysteresis
            // alone damps a small swing slowly: its loss grows as A³).
            s.drawn.rolling.viscous_nm_s = 0.05;
            s.set_joint_angles(th);
            // Short of ψ the CG is ahead: gravity rolls it forward.
            let start = cg.angle - (torque / weight_arm).asin();
            s.set_phi(start);
            let mut most = 0.0f64;
            for _ in 0..5000 {
                s.step_tick();
                most = most.max((s.phi() - start).abs());
            }
            let at = s.phi() - start;
            s.step_ms(2000);
            (most, at, s.phi() - start, s)
        };
        let creep = saturation / stiffness; // 3 mrad
        let (most, at, later, s) = travel(0.3 * saturation);
        assert!(most < 3.0 * creep, "{most} rad: rolled");
        assert!(at > 0.0, "{at} rad");
        assert!(
            (later - at).abs() < 1e-3 * creep,
            "still creeping: {at} → {later}"
        );
        assert!(s.truth().phi_dot.abs() < 1e-4, "{}", s.truth().phi_dot);
        let gravity = weight_arm * (cg.angle - s.phi()).sin();
        assert!(
            (s.pile_torque() - gravity).abs() < 1e-3 * saturation,
            "pile {} N·m against gravity {gravity} N·m",
            s.pile_torque()
        );
        // Twice the saturation: it rolls on towards ψ until gravity's
        // torque falls to τ_c, ~0.06 rad on, twenty times the creep.
        let (most, ..) = travel(2.0 * saturation);
        assert!(most > 10.0 * creep, "{most} rad: held above saturation");
    }

    /// The pile gives back part of what it stored when the rim stops: a
    /// robot set rolling (in zero gravity: no torque but the carpet's) is
    /// stopped by the pile and then rocks back, as the real robot's rolling
    /// angle fell back after a stop; the Coulomb carpet holds it where it
    /// stops.
    #[test]
    fn a_robot_stopped_by_the_pile_rocks_back() {
        let roll = |mut s: SimRobot| {
            s.params.rolling.gravity_m_s2 = 0.0;
            s.drawn.rolling.gravity_m_s2 = 0.0;
            s.set_phi(120f64.to_radians());
            s.set_phi_rate(0.2);
            let (mut furthest, mut rocked_back) = (s.phi(), 0.0f64);
            for _ in 0..3000 {
                s.step_tick();
                furthest = furthest.max(s.phi());
                rocked_back = rocked_back.max(furthest - s.phi());
            }
            (furthest - 120f64.to_radians(), rocked_back)
        };
        let (stopped, back) = roll(on_pile(1.0, 3e-3));
        assert!(stopped > 0.01, "rolled only {stopped} rad");
        // Saturated at τ_c it stores τ_c²/(2σ): a deflection of ~τ_c/σ.
        assert!(back > 0.3 * 3e-3, "rocked back {back} rad");
        let (stopped, held) = roll(on_pile(0.0, 3e-3));
        assert!(stopped > 0.01, "rolled only {stopped} rad");
        assert_eq!(held, 0.0);
    }

    /// Driving joint 2 with the robot at rest in zero gravity on a carpet
    /// without resistance: links 2 and 3 swing forward (+θ₂) and the body
    /// turns the other way, as the angular momentum about the contact
    /// (zero at rest, no torque about it) demands: φ̈·I_P = θ̈₂·K with
    /// I_P = Σ I_i + m_i·|r_i − P|² and K = Σ_{i=2,3} I_i + m_i·(r_i − P)·(r_i − O₂).
    #[test]
    fn a_shape_change_turns_the_body_the_way_its_momentum_says() {
        let robot = Robot::default_rdb();
        let kin = Kinematics::new(&robot);
        let mut p = SimParams::default().nominal().rigid();
        p.rolling.static_torque_nm = 0.0;
        p.rolling.kinetic_torque_nm = 0.0;
        p.rolling.viscous_nm_s = 0.0;
        p.rolling.gravity_m_s2 = 0.0;
        let mut s = SimRobot::new(p, &robot, Calibration::default(), 1);
        let th = [120f64.to_radians(); 3];
        s.set_joint_angles(th);
        s.set_phi(120f64.to_radians());
        // Link positions in link 1's frame c from the model crate alone.
        let f = kin.frames(&th);
        let c1 = kin.c_from_link(1) * f[1].try_inverse().unwrap();
        let at = |m: &nalgebra::Matrix3<f64>, v: [f64; 2]| {
            let h = m * nalgebra::Vector3::new(v[0], v[1], 1.0);
            Vector2::new(h.x, h.y) / 1000.0
        };
        let cgs: Vec<_> = (0..4)
            .map(|i| at(&(c1 * f[i]), robot.links[i].cg))
            .collect();
        let pivot = at(&(c1 * f[1]), [0.0, 0.0]);
        let contact = Vector2::new(120f64.to_radians().sin(), -120f64.to_radians().cos())
            * (robot.rolling_radius() / 1000.0);
        let inertia = s.link_inertias();
        let mass = robot.links.map(|l| l.mass / 1000.0);
        let i_p: f64 = (0..4)
            .map(|i| inertia[i] + mass[i] * (cgs[i] - contact).norm_squared())
            .sum();
        let k: f64 = (2..4)
            .map(|i| inertia[i] + mass[i] * (cgs[i] - contact).dot(&(cgs[i] - pivot)))
            .sum();
        assert!(k > 0.0);
        s.set_duty([0, 6000, 0]);
        s.step_ms(40);
        let (dphi, dth) = (s.phi() - 120f64.to_radians(), s.theta()[1] - th[1]);
        assert!(dth > 0.01, "joint 2 moved {dth} rad");
        assert!(dphi > 0.0, "the body turned the wrong way: {dphi}");
        let ratio = dphi / dth;
        assert!(
            (ratio / (k / i_p) - 1.0).abs() < 0.02,
            "Δφ/Δθ₂ = {ratio}, momentum says {}",
            k / i_p
        );
        // The shape stops changing: in zero gravity with no resistance the
        // body's turning stops with it, to within the coupling of the
        // rolling contact (the robot keeps a slow drift).
        s.set_duty([0; 3]);
        s.step_ms(100);
        let after = s.truth().phi_dot;
        assert!(
            after.abs() < 0.05 * dphi / 0.04,
            "still turning at {after} rad/s"
        );
    }

    /// A link load never back-drives a self-locking worm: the robot held by
    /// foot one with every other link cantilevered holds its shape with the
    /// motors off, although each joint carries a large gravity torque.
    #[test]
    fn self_locking_joints_hold_a_cantilevered_robot() {
        let mut s = nominal(1);
        let arch = model::gait::outward_arch(30f64.to_radians());
        s.set_joint_angles(arch);
        s.set_magnets(Magnets::MAGNET_0);
        s.step_ms(2000);
        assert_eq!(s.theta(), arch);
        let tau = s.joint_torques();
        assert!(tau[0].abs() > 0.3, "joint 1 carries {} N·m", tau[0]);
    }

    /// The gear passes the links' static gravity moment: at rest with foot one
    /// planted, joint 1 carries links 1..3 about its pivot.
    #[test]
    fn joint_torque_is_the_gravity_moment_of_the_links_beyond() {
        let robot = Robot::default_rdb();
        let kin = Kinematics::new(&robot);
        let mut s = nominal(1);
        let th = model::gait::outward_arch(30f64.to_radians());
        s.set_joint_angles(th);
        s.set_magnets(Magnets::MAGNET_0);
        s.step_ms(10);
        let f = kin.frames(&th);
        let g = 9.81;
        // Frame 0 is the plate's frame, y up; joint j turns links j..3 about O_{j−1}.
        for j in 1..=3 {
            let pivot = f[j - 1].fixed_view::<2, 1>(0, 2).into_owned();
            let moment: f64 = (j..4)
                .map(|i| {
                    let h = f[i]
                        * nalgebra::Vector3::new(robot.links[i].cg[0], robot.links[i].cg[1], 1.0);
                    (h.x - pivot.x) / 1000.0 * robot.links[i].mass / 1000.0 * g
                })
                .sum();
            let tau = s.joint_torques()[j - 1];
            assert!((tau - moment).abs() < 1e-9, "joint {j}: {tau} vs {moment}");
        }
    }

    /// The worm's friction grows with the load: lifting a load takes
    /// k_t·i = τ_c + (1 + μ)·|τ|/N (+ viscous and back-EMF losses), lowering it
    /// still takes τ_c + (μ − 1)·|τ|/N pushing forward (self-locking).
    #[test]
    fn lifting_costs_more_than_lowering_through_the_worm() {
        // With the friction the same at every speed, and with the worm's
        // running friction (a 3 mm worm).
        for r in [0.0, 3.0] {
            let mut p = SimParams::default();
            p.motor.worm_pitch_radius_mm = r;
            lift_and_lower(p);
        }
    }

    fn lift_and_lower(p: SimParams) {
        let (kt, n, mu, tc) = (
            p.motor.torque_constant_nm_per_a,
            p.motor.gear_ratio,
            p.motor.gear_load_friction,
            p.motor.gear_coulomb_nm,
        );
        for (duty, lifting) in [(4000i16, true), (-4000, false)] {
            let mut s = SimRobot::new(
                p.nominal().rigid(),
                &Robot::default_rdb(),
                Calibration::default(),
                1,
            );
            // Links 1..3 stretched out straight and level from foot one:
            // joint 1 carries them; positive θ₁ lifts them.
            s.set_joint_angles([0.0; 3]);
            s.set_magnets(Magnets::MAGNET_0);
            s.set_duty([duty, 0, 0]);
            s.step_ms(150);
            let w = s.joint_speed()[0];
            let tau = s.joint_torques()[0];
            let i = s.motor_current[0];
            assert!(w != 0.0 && w.signum() == f64::from(duty).signum());
            let viscous = p.motor.gear_viscous_nm_s * n * w;
            // The worm's friction at its speed (all of it without a pitch
            // radius); the load's own torque is not friction.
            let share = p.motor.worm_friction_share(w);
            let want = if lifting {
                share * (tc + mu * tau.abs() / n) + tau.abs() / n
            } else {
                share * (tc + mu * tau.abs() / n) - tau.abs() / n
            };
            let got = (kt * i - viscous) * w.signum();
            assert!(
                (got - want).abs() < 0.05 * want.abs(),
                "r {} mm, lifting {lifting}: k_t·i = {got} N·m, gear needs {want}",
                p.motor.worm_pitch_radius_mm
            );
        }
    }

    #[test]
    fn perturbation_is_drawn_from_the_seed_and_stays_within_its_spread() {
        let p = SimParams::default();
        let robot = Robot::default_rdb();
        let make = |seed| SimRobot::new(p, &robot, Calibration::default(), seed);
        assert_eq!(make(3).drawn(), make(3).drawn());
        assert_ne!(make(3).drawn(), make(4).drawn());
        let sd = p.perturbation.start_phi_sd_deg;
        let mut log_coulomb = Vec::new();
        for seed in 0..400 {
            let s = make(seed);
            let d = s.drawn();
            let lean = d.start_phi.to_degrees() - p.initial.phi_deg;
            assert!((0.0..=3.0 * sd + 1e-12).contains(&lean), "{lean}");
            assert_eq!(s.phi(), d.start_phi);
            for j in 0..3 {
                let off = d.start_theta[j].to_degrees() - p.initial.theta_deg[j];
                assert!(off.abs() <= p.perturbation.start_theta_halfwidth_deg + 1e-12);
            }
            let f = d.rolling.static_torque_nm / p.rolling.static_torque_nm;
            let fk = d.rolling.kinetic_torque_nm / p.rolling.kinetic_torque_nm;
            assert!((f - fk).abs() < 1e-12, "one factor for static and kinetic");
            log_coulomb.push(f.ln());
        }
        let n = log_coulomb.len() as f64;
        let mean = log_coulomb.iter().sum::<f64>() / n;
        let var = log_coulomb.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let want = p.perturbation.rolling_coulomb_log_sd;
        assert!(mean.abs() < 0.2 * want, "{mean}");
        assert!(
            (var.sqrt() / want - 1.0).abs() < 0.15,
            "{} vs {want}",
            var.sqrt()
        );
        // Nominal: the start state of [initial], the carpet of [rolling].
        let s = nominal(9);
        assert_eq!(s.drawn().rolling, p.rolling);
        assert_eq!(s.phi(), 0.0);
    }

    /// Rolls over the feet (φ = 0°/360°, where the ring is open) with the
    /// joints held in `theta_deg`, frictionless, starting at `phi_deg` at
    /// `rate_dps`; returns (energy at start, highest energy on the way, the
    /// links that were the base).
    fn roll_over_the_feet(
        theta_deg: [f64; 3],
        phi_deg: f64,
        rate_dps: f64,
    ) -> (f64, f64, Vec<usize>) {
        let mut s = frictionless();
        s.set_joint_angles(theta_deg.map(f64::to_radians));
        s.set_phi(phi_deg.to_radians());
        s.set_phi_rate(rate_dps.to_radians());
        let e0 = s.mechanical_energy_j();
        let (mut hi, mut bases) = (e0, vec![s.base_link()]);
        for _ in 0..400 {
            s.step_tick();
            hi = hi.max(s.mechanical_energy_j());
            if bases.last() != Some(&s.base_link()) {
                bases.push(s.base_link());
            }
        }
        (e0, hi, bases)
    }

    /// With the joints off nominal the two feet's arcs are two circles, and
    /// handing the robot from one to the other by φ alone lifts or drops its
    /// CG by millimetres. Rolling over the feet never gains energy: the robot
    /// climbs that step with its rolling energy, or stops on the feet.
    #[test]
    fn rolling_over_the_feet_creates_no_energy() {
        // The 8 mm path's first shape and one curling the ring the other way,
        // rolling back off link 0; their mirror images (joints 1 and 3
        // swapped) rolling forward off link 3.
        let mut crossed = 0;
        for [a, b, c] in [[124.4, 124.8, 119.3], [117.0, 116.0, 121.0]] {
            for (theta, phi, rate) in [([a, b, c], 8.0, -90.0), ([c, b, a], 352.0, 90.0)] {
                let (e0, hi, bases) = roll_over_the_feet(theta, phi, rate);
                if bases
                    .windows(2)
                    .any(|w| matches!((w[0], w[1]), (0, 3) | (3, 0)))
                {
                    crossed += 1;
                }
                // ~20 mJ of rolling energy; the integrator's drift is far
                // smaller. Before: +81 mJ for the first shape.
                assert!(
                    hi - e0 < 1e-5,
                    "{theta:?} from {phi}°: +{} J over the feet",
                    hi - e0
                );
            }
        }
        // Both ways out: over the step, and held by the feet below it.
        assert!((1..4).contains(&crossed), "{crossed} of 4 crossed the feet");
    }

    /// Regression: with the joints far off nominal (the paper objective's
    /// 4 mm path bends joint 3 to its 150° limit and joint 1 to 94-113°)
    /// the inertia about the other foot's contact differs severalfold, and
    /// the switch kept φ̇: each crossing at speed made ½·ΔI·φ̇² (+1.6 J at
    /// 720 °/s; `rdbd experiment --objective paper` rolled 10¹¹ degrees).
    /// Now, frictionless, a frozen shape rolls revolution after revolution
    /// over the feet at 300-500 °/s without gaining energy.
    #[test]
    fn rolling_over_the_feet_at_speed_far_off_nominal_creates_no_energy() {
        for theta in [
            [100.0, 121.6, 150.0],
            [113.3, 121.6, 149.5],
            [120.0, 120.0, 150.0],
            [100.0, 120.0, 120.0],
        ] {
            let mut s = frictionless();
            s.set_joint_angles(theta.map(f64::to_radians));
            s.set_phi(100f64.to_radians());
            s.set_phi_rate(500f64.to_radians());
            let e0 = s.mechanical_energy_j();
            let (mut hi, mut crossings, mut base) = (e0, 0, s.base_link());
            for _ in 0..3000 {
                s.step_tick();
                hi = hi.max(s.mechanical_energy_j());
                if (base, s.base_link()) == (3, 0) {
                    crossings += 1;
                }
                base = s.base_link();
            }
            assert!(crossings >= 3, "{theta:?}: {crossings} crossings");
            // ~1.7 J, of which ~0.4 J rolling; the step of a switch inside
            // a tick leaves at most ~0.5 mJ. Before: +0.3-1.6 J a crossing.
            assert!(hi - e0 < 1e-3, "{theta:?}: +{} J", hi - e0);
        }
    }

    /// M of a robot whose joints move, and their rates: φ̇ and θ̇ couple.
    const COUPLED_M: [[f64; 4]; 4] = [
        [0.02, 0.004, -0.002, 0.001],
        [0.004, 0.3, 0.0, 0.0],
        [-0.002, 0.0, 0.3, 0.0],
        [0.001, 0.0, 0.0, 0.3],
    ];
    const COUPLED_RATES: [f64; 3] = [0.5, -0.2, 0.3];

    #[test]
    fn the_feet_switchs_phi_dot_has_the_energy_asked_on_the_side_asked() {
        let m = COUPLED_M;
        let k = KineticInPhiDot::of(&m, &COUPLED_RATES);
        let [a, b, c] = COUPLED_RATES;
        // The same as ½·q̇ᵀ·M·q̇ at any φ̇.
        for w in [-7.0, -0.3, 0.0, 2.0, 12.0] {
            let q = [w, a, b, c];
            let full: f64 = (0..4)
                .flat_map(|i| (0..4).map(move |j| (i, j)))
                .map(|(i, j)| 0.5 * q[i] * m[i][j] * q[j])
                .sum();
            assert!((k.at(w) - full).abs() < 1e-12, "{w}: {} vs {full}", k.at(w));
        }
        for near in [-10.0, 10.0] {
            let w = k.phi_dot_for(1.0, near).unwrap();
            assert!((k.at(w) - 1.0).abs() < 1e-9);
            assert_eq!(w.signum(), near.signum(), "the root on near's side");
        }
        // Less than the joints' rates alone hold: no φ̇ gives it.
        let least = k.at(k.least_phi_dot());
        assert!(k.phi_dot_for(least - 1e-6, 1.0).is_none());
        assert!(k.phi_dot_for(least + 1e-6, 1.0).is_some());
    }

    #[test]
    fn a_joint_crossings_decrement_takes_its_share_of_the_energy_above_the_least() {
        let k = KineticInPhiDot::of(&COUPLED_M, &COUPLED_RATES);
        let least = k.least_phi_dot();
        let e_least = k.at(least);
        for w in [-7.0, -0.3, 0.0, 2.0, 12.0] {
            for decrement in [0.0, 0.25, 1.33, 40.0] {
                let after = k.after_decrement(w, decrement);
                let (before_j, after_j) = (k.at(w) - e_least, k.at(after) - e_least);
                let kept = (-2.0 * decrement).exp();
                assert!(
                    (after_j - kept * before_j).abs() < 1e-12,
                    "{w} {decrement}: {after_j} vs {before_j}"
                );
                // On the side it was (of the least φ̇), never past it.
                assert!(
                    (after - least) * (w - least) >= 0.0,
                    "{w} {decrement}: {after}"
                );
            }
        }
        // A φ̇ between rest and the least (the joints' motion drives the
        // body): scaling φ̇ would make energy there, the decrement does not.
        let against = least * 0.5;
        assert!(least != 0.0);
        assert!(k.at(against * (-1.33f64).exp()) > k.at(against));
        assert!(k.at(k.after_decrement(against, 1.33)) < k.at(against));
    }

    /// Frictionless, a convex corner at joint 2, the crossings' decrement
    /// `decrement` and the contact patch `patch_deg` wide: the swing's
    /// energy at each tick and the kinetic energy before it, and the ticks at
    /// which the base changed.
    fn swing_with_decrement(decrement: f64, patch_deg: f64) -> (Vec<(f64, f64)>, Vec<usize>) {
        let mut p = viscous_carpet_params(0.0, patch_deg);
        p.rolling.joint_crossing_decrement = decrement;
        let mut s = SimRobot::new(p, &Robot::default_rdb(), Calibration::default(), 1);
        set_swinging_across_joint_2(&mut s, 4.0);
        let (mut energies, mut switches) = (vec![(s.mechanical_energy_j(), 0.0)], Vec::new());
        let mut base = s.base_link();
        for tick in 1..=4000 {
            let kinetic = s.energies_j().0;
            s.step_tick();
            energies.push((s.mechanical_energy_j(), kinetic));
            if s.base_link() != base {
                switches.push(tick);
                base = s.base_link();
            }
        }
        (energies, switches)
    }

    #[test]
    fn the_housing_takes_its_share_at_every_joint_crossing_and_makes_no_energy() {
        // Without the decrement the swing keeps its energy
        // (`energy_is_conserved_rolling_over_...`); with it each crossing
        // lands on the next arc with e^(−2δ) of its kinetic energy (the
        // joints still: the least is at rest). δ = 0.2554: 0.6 kept.
        let never_grows = |energies: &[(f64, f64)], tolerance: f64| {
            for w in energies.windows(2) {
                let grew = w[1].0 - w[0].0;
                assert!(grew < tolerance, "energy grew by {grew} J");
            }
        };
        let (energies, switches) = swing_with_decrement(0.2554, 0.0);
        assert!(switches.len() >= 2, "{switches:?}");
        never_grows(&energies, 1e-6);
        for &tick in &switches {
            let (before, (after, kinetic)) = (energies[tick - 1].0, energies[tick]);
            // The tick's own steps move it a little more.
            let lost = before - after;
            assert!(
                (lost / kinetic - 0.4).abs() < 0.05,
                "tick {tick}: lost {lost} J of {kinetic} J"
            );
        }
        // With the contact patch the base changes inside the patch, where
        // the load has passed to the next arc: it still only loses, and
        // more than the patch alone does.
        let (patched, switches) = swing_with_decrement(0.2554, 8.0);
        let (alone, _) = swing_with_decrement(0.0, 8.0);
        assert!(!switches.is_empty());
        never_grows(&patched, 1e-5);
        let last = |e: &[(f64, f64)]| e.last().unwrap().0;
        assert!(last(&patched) < last(&alone) - 1e-4);
    }

    #[test]
    fn the_feet_are_not_a_joint_crossing() {
        // Rolling over the feet (links 0 and 3) at speed with a decrement
        // set: the feet keep the energy as without it (`cross_the_feet`).
        let run = |decrement: f64| {
            let mut p = viscous_carpet_params(0.0, 0.0);
            p.rolling.joint_crossing_decrement = decrement;
            let mut s = SimRobot::new(p, &Robot::default_rdb(), Calibration::default(), 1);
            s.set_phi(350f64.to_radians());
            s.set_phi_rate(200f64.to_radians());
            let mut feet = 0;
            let mut base = s.base_link();
            for _ in 0..150 {
                s.step_tick();
                if (base, s.base_link()) == (3, 0) || (base, s.base_link()) == (0, 3) {
                    feet += 1;
                }
                base = s.base_link();
            }
            (feet, s.mechanical_energy_j())
        };
        let (feet, kept) = run(2.0);
        assert!(feet >= 1, "{feet} feet crossings");
        assert_eq!(run(0.0), (feet, kept));
    }

    #[test]
    fn deterministic_for_a_seed() {
        let run = |seed| {
            let mut s = SimRobot::default_rdb(seed);
            s.set_duty([3000, -2000, 1000]);
            (0..500)
                .map(|_| {
                    s.step_tick();
                    (s.read_adc(), s.phi())
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn walking_distance_follows_the_free_foot() {
        let robot = Robot::default_rdb();
        let kin = Kinematics::new(&robot);
        let mut s = nominal(1);
        s.set_magnets(Magnets::MAGNET_0);
        s.step_tick(); // foot one planted at the closed ring
        let closed = s.theta();
        let arch = model::gait::outward_arch(30f64.to_radians());
        s.set_joint_angles(arch);
        s.step_tick();
        let t = s.truth();
        let (off0, _) = model::gait::foot_two_offset(&kin, &closed);
        let (off1, flat) = model::gait::foot_two_offset(&kin, &arch);
        assert!(flat);
        assert!((t.distance_mm - (off1 - off0) / 2.0).abs() < 1e-9, "{t:?}");
        assert_eq!(t.phi, 0.0);
        // Swap feet: foot two planted, return to the ring: the robot moves on.
        s.set_magnets(Magnets::MAGNET_1);
        s.step_tick();
        s.set_joint_angles(closed);
        s.step_tick();
        let t2 = s.truth();
        assert!((t2.distance_mm - (off1 - off0)).abs() < 1e-9, "{t2:?}");
        assert!(s.truth().magnet_energy_j > 0.0);
    }

    /// The nominal robot with a drive of `backlash_deg` (full width) and
    /// `compliance` rad/(N·m), the rest as shipped.
    fn compliant(backlash_deg: f64, compliance: f64) -> SimRobot {
        let mut p = SimParams::default().nominal();
        p.motor.backlash_deg = backlash_deg;
        p.motor.compliance_rad_per_nm = compliance;
        SimRobot::new(p, &Robot::default_rdb(), Calibration::default(), 1)
    }

    /// The smallest inertia a joint's drive spring drives, 1/(M⁻¹)_jj over
    /// the links (every other coordinate free), over shapes from the closed
    /// ring to straight, rolling on each link and planted on either foot.
    fn smallest_link_inertia() -> f64 {
        let robot = Robot::default_rdb();
        let kin = Kinematics::new(&robot);
        let chain = Chain::new(&robot, &kin);
        let arch = model::gait::outward_arch(30f64.to_radians());
        let shapes = [
            [120.0f64; 3].map(f64::to_radians),
            [134.0, 125.0, 134.0].map(f64::to_radians),
            arch,
            [0.0; 3],
            [60.0, 200.0, 60.0].map(f64::to_radians),
        ];
        let mut least = f64::INFINITY;
        for th in shapes {
            let mut cases: Vec<(Pose, Support, [bool; 4])> = (0..4)
                .map(|base| {
                    let support = Support::Ground {
                        phi: 0.0,
                        phi_dot: 0.0,
                        contact: Vector2::new(0.0, -robot.rolling_radius() / 1000.0),
                        centre: Vector2::zeros(),
                    };
                    (chain.pose(&th, base, true), support, [true; 4])
                })
                .collect();
            for foot in [0, 3] {
                let free = [false, true, true, true];
                cases.push((chain.pose(&th, foot, false), Support::Planted, free));
            }
            for (pose, support, free) in cases {
                let d = chain.dynamics(&pose, &[0.0; 3], support, 9.81);
                for k in 1..4 {
                    let mut unit = [0.0; 4];
                    unit[k] = 1.0;
                    least = least.min(1.0 / solve_free(&d.m, &unit, &free)[k]);
                }
            }
        }
        least
    }

    /// A drive spring of a small gear train (0.005-0.02 rad/(N·m)) against
    /// the lightest link it drives: its period is resolved by the 0.1 ms
    /// step (ω·dt well below 1). Stiffer drives, the shipped one among them,
    /// stay stable (linearly implicit), only damped more by the integrator.
    #[test]
    fn the_drive_spring_is_resolved_by_the_step() {
        let p = SimParams::default();
        let least = smallest_link_inertia();
        assert!(least > 1e-4, "{least} kg·m²");
        let dt = TICK_S / f64::from(p.integration.substeps_per_ms);
        for compliance in [0.005, 0.02] {
            let omega = (1.0 / compliance / least).sqrt();
            assert!(
                omega * dt < 0.3,
                "ω = {omega} rad/s against I = {least} kg·m²: ω·dt = {}",
                omega * dt
            );
        }
    }

    /// Motors unpowered, the worm's and the carpet's friction on, drive
    /// springs with a dead band: the links swing against their play while
    /// the robot rolls. The mechanical energy, links, rotors and springs,
    /// never rises above what it was (friction only takes), beyond the
    /// integrator's error.
    #[test]
    fn a_drive_with_backlash_and_compliance_creates_no_energy() {
        for (backlash, compliance) in [(1.0, 0.02), (2.0, 0.002), (0.5, 0.05)] {
            let mut s = compliant(backlash, compliance);
            s.set_phi(125f64.to_radians());
            // After set_phi, which loads the springs: unloaded, each gear in
            // the middle of its play, so the links swing across it.
            s.set_joint_angles([134.0, 125.0, 134.0].map(f64::to_radians));
            s.set_joint_rates([0.5, -0.6, 0.4]);
            s.set_phi_rate(0.3);
            // The links swing against gears that the worm stops at once.
            s.theta_dot = [0.8, -0.9, 0.7];
            let mut least = s.mechanical_energy_j();
            let start = least;
            let mut impacts = 0;
            let mut rise = 0.0f64;
            let mut in_band = [false; 3];
            for _ in 0..300 {
                for _ in 0..10 {
                    s.substep(TICK_S / 10.0);
                    let e = s.mechanical_energy_j();
                    rise = rise.max(e - least);
                    least = least.min(e);
                    for (j, was) in in_band.iter_mut().enumerate() {
                        let band = s.spring_energy_j(j) == 0.0;
                        impacts += usize::from(*was && !band);
                        *was = band;
                    }
                }
            }
            assert!(impacts >= 3, "{backlash}°, {compliance}: {impacts} impacts");
            assert!(
                start - least > 1e-3,
                "nothing dissipated: {start} → {least} J"
            );
            assert!(
                rise < 2e-5,
                "{backlash}°, {compliance} rad/(N·m): energy rose by {rise} J"
            );
        }
    }

    /// A link load deflects the drive: the robot held by foot one with its
    /// links cantilevered, motors off. The gears hold exactly where they were
    /// (the worm self-locks under the spring's torque as it did under the
    /// rigid links'), and each link sags by the play b plus τ·c, τ its
    /// gravity load.
    #[test]
    fn a_static_load_deflects_the_link_by_its_torque_times_the_compliance() {
        let (backlash, compliance) = (1.0, 0.02);
        let half = 0.5 * f64::to_radians(backlash);
        let mut s = compliant(backlash, compliance);
        let arch = model::gait::outward_arch(30f64.to_radians());
        s.set_joint_angles(arch);
        s.set_magnets(Magnets::MAGNET_0);
        s.step_ms(4000);
        assert_eq!(s.gear_angles(), arch, "a link load back-drove the worm");
        let tau = s.joint_torques();
        // The same sagged shape on a rigid drive: its gravity load.
        let mut rigid = nominal(1);
        rigid.set_joint_angles(s.theta());
        rigid.set_magnets(Magnets::MAGNET_0);
        rigid.step_tick();
        for j in 0..3 {
            let sag = arch[j] - s.theta()[j];
            let want = tau[j].signum() * (half + tau[j].abs() * compliance);
            // Still ringing a little: the drive's damping is light.
            assert!(
                (sag - want).abs() < 1e-5,
                "joint {}: sags {sag} rad, b + τ·c = {want}",
                j + 1
            );
            let load = rigid.joint_torques()[j];
            assert!(
                (tau[j] - load).abs() < 1e-3 * load.abs(),
                "joint {}: the spring passes {} N·m, the links weigh {load}",
                j + 1,
                tau[j]
            );
        }
        assert!(tau[0].abs() > 0.3, "joint 1 carries {} N·m", tau[0]);
    }

    /// Set down on a compliant drive the robot stays as it was put: the
    /// springs start loaded by the links' weight, so the links do not sag
    /// and the body does not turn. Unloaded (each gear in the middle of its
    /// play, as `set_joint_angles` leaves it) the same robot sags and turns.
    #[test]
    fn a_robot_set_down_on_a_compliant_drive_stays_put() {
        let settle = |unloaded: bool| {
            let mut s = compliant(0.5, 0.005);
            let (theta0, phi0) = (s.theta(), s.phi());
            if unloaded {
                s.set_joint_angles(theta0);
            }
            s.step_ms(300);
            let sag = (0..3)
                .map(|j| (s.theta()[j] - theta0[j]).abs())
                .fold(0.0, f64::max);
            (sag, (s.phi() - phi0).abs(), s.joint_torques())
        };
        let (sag, turn, tau) = settle(false);
        assert!(
            sag < 1e-9 && turn < 1e-9,
            "loaded: the links sagged {sag} rad, the body turned {turn} rad"
        );
        // The springs pass what the rigid drive holds the same shape with.
        let mut rigid = nominal(1);
        rigid.step_tick();
        for (j, (t, load)) in tau.iter().zip(rigid.joint_torques()).enumerate() {
            assert!(
                (t - load).abs() < 1e-6 * load.abs().max(1e-3),
                "joint {}: the spring passes {t} N·m, the rigid drive {load}",
                j + 1
            );
        }
        assert!(tau[0].abs() > 0.3, "joint 1 carries {} N·m", tau[0]);
        // Unloaded, a link falls through half its play and more (8.5 mrad at
        // 0.5°, 0.005 rad/(N·m)) and the body turns by 0.6 mrad.
        let (sag, turn, _) = settle(true);
        assert!(
            sag > 0.25f64.to_radians() && turn > 1e-4,
            "unloaded: sagged {sag} rad, turned {turn} rad: the test sees nothing"
        );
    }

    /// A reversal crosses the play: the link at rest against the face its gear
    /// last pushed it with (zero gravity, on the carpet, so no load holds it
    /// against either face), the gear driven back. The pot stays flat while
    /// the gear travels the dead band's full width 2b, then the link follows,
    /// lagging the gear by b (at most, and a little more while pushed).
    #[test]
    fn a_reversal_crosses_the_dead_band() {
        for backlash in [1.0f64, 2.0] {
            let width = backlash.to_radians();
            let mut s = compliant(backlash, 0.02);
            s.drawn.rolling.gravity_m_s2 = 0.0;
            s.set_phi(90f64.to_radians());
            s.gear[1] = s.theta[1] + 0.5 * width;
            let (gear0, link0) = (s.gear[1], s.theta[1]);
            s.set_duty([0, -2000, 0]);
            let (mut flat, mut lag) = (None, f64::NEG_INFINITY);
            for _ in 0..400 {
                s.step_tick();
                if flat.is_none() && s.theta[1] != link0 {
                    flat = Some(gear0 - s.gear[1]);
                }
                lag = lag.max(s.theta[1] - s.gear[1]);
            }
            let flat = flat.expect("the link never moved");
            assert!(
                (flat - width).abs() < 0.03 * width,
                "{backlash}°: the pot stayed flat for {}° of gear travel",
                flat.to_degrees()
            );
            // Pushed back, the link trails by b plus the spring's deflection
            // (it rattles between the faces: nothing loads it).
            assert!(
                lag >= 0.5 * width && lag < 0.5 * width + 0.2f64.to_radians(),
                "{backlash}°: the link lags the gear by {}°",
                lag.to_degrees()
            );
        }
    }

    /// A stiff drive without play is the rigid one: the same driven roll,
    /// a joint pushed one way then the other, follows the rigid model's
    /// (1e-4 rad/(N·m), 200 times stiffer than shipped, within 0.3 mrad;
    /// the error grows ∝ c above; below 1e-5 the split step, gear then
    /// link, strays again, which `motor.compliance_rad_per_nm` refuses).
    #[test]
    fn a_stiff_drive_without_play_follows_the_rigid_one() {
        let run = |mut s: SimRobot| {
            s.set_phi(90f64.to_radians());
            let mut path = Vec::new();
            // A second: after it this roll tips over link 1's end, where
            // µrad decide how.
            for t in 0..1000 {
                s.set_duty([1500, if t < 600 { 3000 } else { -3000 }, 0]);
                s.step_tick();
                path.push((s.phi(), s.theta()));
            }
            path
        };
        let rigid = run(nominal(1));
        let stiff = run(compliant(0.0, 1e-4));
        let soft = run(compliant(0.0, 1e-2));
        let worst = |other: &[(f64, [f64; 3])]| {
            rigid
                .iter()
                .zip(other)
                .map(|((p, t), (q, u))| {
                    (0..3).fold((p - q).abs(), |m, j| m.max((t[j] - u[j]).abs()))
                })
                .fold(0.0, f64::max)
        };
        let (stiff, soft) = (worst(&stiff), worst(&soft));
        assert!(
            stiff < 1e-3,
            "a stiff drive strays {stiff} rad from the rigid one"
        );
        assert!(
            soft > 10.0 * stiff,
            "a soft one only {soft} rad: the test sees nothing"
        );
    }
}
