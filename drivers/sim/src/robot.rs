//! The simulated robot: three worm-geared DC joints, one rolling degree of
//! freedom with carpet rolling resistance, magnets, and the board's analogue
//! channels. Stepped in simulated time, never sleeps, deterministic for a seed.
//!
//! Equations (docs/simulator.md has the derivation and the sources):
//!
//! - Motor j: `i = (V·d − k_e·ω_m)/R_a`, `J_m·ω̇_m = k_t·i − τ_c·sgn ω_m − c·ω_m`,
//!   with a stick test (ω_m stays 0 while |k_t·i| ≤ τ_c). Joint rate
//!   `θ̇ = ω_m/N`. The worm gear is self-locking: link loads never back-drive
//!   the motor, so with d = 0 the joint brakes and holds. Mechanical stops at
//!   the robot's joint limits.
//! - Rolling on the rim: each link's rim is an arc of radius R about its own
//!   frame c (`Kinematics::rim_arcs`); the contact is the lowest point of the
//!   base link's and its neighbours' arcs (`Kinematics::rim_contact`): an arc
//!   bottom (rolling) or a joint corner (pivoting). With d = G − P the CG
//!   relative to the contact and Δx its horizontal part in the world:
//!   `I_P·φ̈ = m·g·Δx + [arc] m·R·Δx·φ̇² − τ_rr − b·φ̇`, `I_P = I_cg + m·|d|²`
//!   (on the base's own arc exactly the disc-with-offset-CG Lagrangian, with
//!   ψ and L from `Kinematics::cg_offset(θ_true, base)`). A new arc becomes
//!   the base (φ re-expressed in its frame c); a contact hop across a notch
//!   is a plastic impact about the new point. Rolling resistance: static
//!   threshold while at rest, kinetic while rolling; semi-implicit Euler with
//!   an explicit stick test at every zero crossing of φ̇.
//! - Walking: exactly one magnet on fixes that foot: φ is frozen and the
//!   robot's position follows the free foot via `gait::foot_two_offset`.

use crate::rng::Rng;
use drivers::Calibration;
use drivers::SimTruth;
use model::kinematics::RimContact;
use model::Vector2;
use model::{Kinematics, Robot};
use rdb_protocol::{AdcReadings, Magnets, PWM_FULL_SCALE};
use serde::Deserialize;
use thiserror::Error;

/// The simulator parameters shipped with rdbd (`drivers/sim/config/sim.toml`).
pub const DEFAULT_SIM_TOML: &str = include_str!("../config/sim.toml");

/// Why simulator parameters were rejected; the message names the key.
#[derive(Debug, Error)]
pub enum SimError {
    /// Not TOML, a key missing or unknown.
    #[error("simulator parameters are not valid TOML or have missing/unknown keys: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value out of range.
    #[error("simulator parameter {key} must be {requirement}, got {value}")]
    Invalid {
        /// Table and key, e.g. `motor.gear_ratio`.
        key: &'static str,
        /// What the value must be.
        requirement: &'static str,
        /// What it was.
        value: f64,
    },
}

/// `[supply]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Supply {
    /// Supply voltage of H-bridges and magnets, V.
    pub voltage_v: f64,
}

/// `[motor]`, the same for all three joints.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Motor {
    /// Armature resistance R_a, Ω.
    pub resistance_ohm: f64,
    /// k_t = k_e, N·m/A.
    pub torque_constant_nm_per_a: f64,
    /// J_m at the motor shaft, kg·m².
    pub rotor_inertia_kgm2: f64,
    /// Worm gear ratio N (motor turns per joint turn).
    pub gear_ratio: f64,
    /// Coulomb friction of the gear at the motor shaft, N·m.
    pub gear_coulomb_nm: f64,
    /// Viscous friction at the motor shaft, N·m·s/rad.
    pub gear_viscous_nm_s: f64,
    /// Quiescent supply current of one H-bridge, A.
    pub bridge_quiescent_a: f64,
}

/// `[magnet]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Magnet {
    /// Coil current of one energised magnet, A.
    pub current_a: f64,
}

/// `[rolling]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rolling {
    /// Radius of gyration about the CG, mm.
    pub gyration_radius_mm: f64,
    /// Static rolling-resistance threshold, N·m.
    pub static_torque_nm: f64,
    /// Kinetic rolling resistance, N·m.
    pub kinetic_torque_nm: f64,
    /// Viscous rolling resistance b, N·m·s/rad.
    pub viscous_nm_s: f64,
    /// g, m/s².
    pub gravity_m_s2: f64,
}

/// `[sensors]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    /// Pot noise, standard deviation in counts.
    pub pot_noise_counts: f64,
    /// Shunt noise, standard deviation in counts.
    pub shunt_noise_counts: f64,
}

/// `[integration]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Integration {
    /// Physics substeps per 1 ms tick.
    pub substeps_per_ms: u32,
}

/// `[initial]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Initial {
    /// Rolling angle at start, degrees.
    pub phi_deg: f64,
    /// Joint angles at start, degrees.
    pub theta_deg: [f64; 3],
}

/// All simulator parameters (`drivers/sim/config/sim.toml`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimParams {
    /// Power supply.
    pub supply: Supply,
    /// Joint actuators.
    pub motor: Motor,
    /// Electromagnets.
    pub magnet: Magnet,
    /// Rolling dynamics.
    pub rolling: Rolling,
    /// ADC noise.
    pub sensors: Sensors,
    /// Integrator.
    pub integration: Integration,
    /// Start state.
    pub initial: Initial,
}

impl Default for SimParams {
    fn default() -> Self {
        SimParams::from_toml_str(DEFAULT_SIM_TOML)
            .expect("the shipped drivers/sim/config/sim.toml is valid")
    }
}

impl SimParams {
    /// Parses and validates parameters.
    pub fn from_toml_str(text: &str) -> Result<SimParams, SimError> {
        let p: SimParams = toml::from_str(text)?;
        p.validate()?;
        Ok(p)
    }

    fn validate(&self) -> Result<(), SimError> {
        let positive = [
            ("supply.voltage_v", self.supply.voltage_v),
            ("motor.resistance_ohm", self.motor.resistance_ohm),
            (
                "motor.torque_constant_nm_per_a",
                self.motor.torque_constant_nm_per_a,
            ),
            ("motor.rotor_inertia_kgm2", self.motor.rotor_inertia_kgm2),
            ("motor.gear_ratio", self.motor.gear_ratio),
            (
                "rolling.gyration_radius_mm",
                self.rolling.gyration_radius_mm,
            ),
            ("rolling.gravity_m_s2", self.rolling.gravity_m_s2),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(SimError::Invalid {
                    key,
                    requirement: "finite and > 0",
                    value,
                });
            }
        }
        let non_negative = [
            ("motor.gear_coulomb_nm", self.motor.gear_coulomb_nm),
            ("motor.gear_viscous_nm_s", self.motor.gear_viscous_nm_s),
            ("motor.bridge_quiescent_a", self.motor.bridge_quiescent_a),
            ("magnet.current_a", self.magnet.current_a),
            ("rolling.static_torque_nm", self.rolling.static_torque_nm),
            ("rolling.kinetic_torque_nm", self.rolling.kinetic_torque_nm),
            ("rolling.viscous_nm_s", self.rolling.viscous_nm_s),
            ("sensors.pot_noise_counts", self.sensors.pot_noise_counts),
            (
                "sensors.shunt_noise_counts",
                self.sensors.shunt_noise_counts,
            ),
            ("initial.phi_deg", self.initial.phi_deg.abs()),
        ];
        for (key, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SimError::Invalid {
                    key,
                    requirement: "finite and >= 0",
                    value,
                });
            }
        }
        if self.rolling.kinetic_torque_nm > self.rolling.static_torque_nm {
            return Err(SimError::Invalid {
                key: "rolling.kinetic_torque_nm",
                requirement: "<= rolling.static_torque_nm",
                value: self.rolling.kinetic_torque_nm,
            });
        }
        let n = self.integration.substeps_per_ms;
        if !(1..=1000).contains(&n) {
            return Err(SimError::Invalid {
                key: "integration.substeps_per_ms",
                requirement: "1..=1000",
                value: f64::from(n),
            });
        }
        if self.initial.theta_deg.iter().any(|t| !t.is_finite()) {
            return Err(SimError::Invalid {
                key: "initial.theta_deg",
                requirement: "finite",
                value: f64::NAN,
            });
        }
        Ok(())
    }
}

/// Length of one board tick, s.
pub const TICK_S: f64 = 1e-3;

/// The simulated robot.
#[derive(Debug, Clone)]
pub struct SimRobot {
    params: SimParams,
    kin: Kinematics,
    calibration: Calibration,
    rng: Rng,
    joint_min: [f64; 3],
    joint_max: [f64; 3],
    /// Total mass, kg.
    mass: f64,
    /// Rolling radius R, m.
    radius: f64,
    /// I_cg, kg·m².
    inertia_cg: f64,
    // Inputs.
    duty: [f64; 3],
    magnets: Magnets,
    // State.
    time_s: f64,
    theta: [f64; 3],
    motor_speed: [f64; 3],
    motor_current: [f64; 3],
    phi: f64,
    phi_dot: f64,
    x_mm: f64,
    x0_mm: f64,
    /// Planted foot's position while walking: (which foot, its x).
    anchor: Option<(usize, f64)>,
    motor_energy_j: f64,
    magnet_energy_j: f64,
    cg_length_mm: f64,
    cg_angle: f64,
    /// The link whose frame c φ is measured in: the link whose rim arc is (or
    /// was last) on the ground. It holds its orientation while the joints move.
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
}

/// Contact ties closer than this (mm) count as the same height.
const CONTACT_TOL_MM: f64 = 1e-9;

fn signum0(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

impl SimRobot {
    /// A robot at rest in the start state of `params`, with the board's ADC
    /// channels produced through `calibration`'s inverse, noise from `seed`.
    pub fn new(params: SimParams, robot: &Robot, calibration: Calibration, seed: u64) -> SimRobot {
        let mass = robot.total_mass() / 1000.0;
        let k = params.rolling.gyration_radius_mm / 1000.0;
        let mut sim = SimRobot {
            params,
            kin: Kinematics::new(robot),
            calibration,
            rng: Rng::new(seed),
            joint_min: robot.joint_min,
            joint_max: robot.joint_max,
            mass,
            radius: robot.rolling_radius() / 1000.0,
            inertia_cg: mass * k * k,
            duty: [0.0; 3],
            magnets: Magnets::NONE,
            time_s: 0.0,
            theta: params.initial.theta_deg.map(f64::to_radians),
            motor_speed: [0.0; 3],
            motor_current: [0.0; 3],
            phi: params.initial.phi_deg.to_radians(),
            phi_dot: 0.0,
            x_mm: 0.0,
            x0_mm: 0.0,
            anchor: None,
            motor_energy_j: 0.0,
            magnet_energy_j: 0.0,
            cg_length_mm: 0.0,
            cg_angle: 0.0,
            base: model::grounded_link(params.initial.phi_deg.to_radians()),
            contact: None,
        };
        sim.x_mm = robot.rolling_radius() * sim.phi;
        sim.x0_mm = sim.x_mm;
        sim.update_cg();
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

    /// The parameters in use.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// The calibration the ADC channels are produced with.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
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
        self.motor_speed = [0.0; 3];
        self.contact = None; // a new shape: no contact hop, no impact
        self.update_cg();
    }

    /// Puts the robot at rolling angle `phi` (rad) at rest.
    pub fn set_phi(&mut self, phi: f64) {
        self.phi = phi;
        self.phi_dot = 0.0;
        self.base = model::grounded_link(phi);
        self.contact = None;
        self.update_cg();
    }

    /// True joint angles, rad.
    pub fn theta(&self) -> [f64; 3] {
        self.theta
    }

    /// True joint rates, rad/s.
    pub fn joint_speed(&self) -> [f64; 3] {
        let n = self.params.motor.gear_ratio;
        self.motor_speed.map(|w| w / n)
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
        })
    }

    /// Mechanical energy of the rolling body, J: ½·I_P·φ̇² about the contact
    /// point P plus m·g·(height of the CG above the ground). With no rolling
    /// resistance and the joints still it is conserved, except for the small
    /// loss when the contact jumps across a notch (see docs/simulator.md).
    pub fn rolling_energy_j(&self) -> f64 {
        let c = self
            .kin
            .rim_contact(&self.theta, self.base, self.phi, CONTACT_TOL_MM);
        let g = self.kin.cg_offset(&self.theta, self.base).r;
        let d = (g - c.point()) / 1000.0;
        let (s, co) = self.phi.sin_cos();
        let height = -d.x * s + d.y * co;
        let i_p = self.inertia_cg + self.mass * d.norm_squared();
        0.5 * i_p * self.phi_dot * self.phi_dot
            + self.mass * self.params.rolling.gravity_m_s2 * height
    }

    fn update_cg(&mut self) {
        let cg = self.kin.cg_offset(&self.theta, self.base);
        self.cg_length_mm = cg.length;
        self.cg_angle = cg.angle;
    }

    fn substep(&mut self, dt: f64) {
        self.step_joints(dt);
        let (im, ig) = self.supply_currents();
        let v = self.params.supply.voltage_v;
        self.motor_energy_j += v * im * dt;
        self.magnet_energy_j += v * ig * dt;
        self.update_cg();
        if self.magnets.bits() == 0 {
            self.anchor = None;
            self.step_rolling(dt);
        } else {
            self.contact = None;
            self.phi_dot = 0.0;
            self.step_walking();
        }
        self.time_s += dt;
    }

    fn step_joints(&mut self, dt: f64) {
        let m = self.params.motor;
        let v = self.params.supply.voltage_v;
        let (kt, r, jm) = (
            m.torque_constant_nm_per_a,
            m.resistance_ohm,
            m.rotor_inertia_kgm2,
        );
        for j in 0..3 {
            let w = self.motor_speed[j];
            let i = (v * self.duty[j] - kt * w) / r;
            let drive = kt * i - m.gear_viscous_nm_s * w;
            let w_new = if w == 0.0 && drive.abs() <= m.gear_coulomb_nm {
                // Stuck: the gear's static friction holds (and the worm is
                // self-locking against link loads anyway).
                0.0
            } else {
                let dir = if w != 0.0 { signum0(w) } else { signum0(drive) };
                let acc = (drive - m.gear_coulomb_nm * dir) / jm;
                // Semi-implicit in the electrical damping k_t·k_e/R, which is
                // the stiff term: w' = (w + dt·(a0)) / (1 + dt·kt²/(R·J)).
                let damp = dt * kt * kt / (r * jm);
                let a0 = acc + kt * kt / (r * jm) * w;
                let next = (w + dt * a0) / (1.0 + damp);
                if dir != 0.0 && signum0(next) == -dir {
                    0.0 // crossed zero: stop here, the stick test decides next
                } else {
                    next
                }
            };
            let mut theta = self.theta[j] + dt * w_new / m.gear_ratio;
            let mut w_out = w_new;
            if theta <= self.joint_min[j] && w_out <= 0.0 {
                theta = self.joint_min[j];
                w_out = 0.0;
            } else if theta >= self.joint_max[j] && w_out >= 0.0 {
                theta = self.joint_max[j];
                w_out = 0.0;
            }
            self.theta[j] = theta;
            self.motor_speed[j] = w_out;
            self.motor_current[j] = (v * self.duty[j] - kt * w_out) / r;
        }
    }

    /// Finds the rim feature on the ground (`Kinematics::rim_contact`) and
    /// moves the contact to it: a new arc becomes the base (φ re-expressed in
    /// its frame c), and a jump of the contact point (across a notch) is a
    /// plastic impact that keeps the angular momentum about the new point.
    fn update_contact(&mut self) -> (Feature, Vector2<f64>) {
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
            self.base = b;
            self.contact = None;
            self.update_cg();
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
                    let g = self.kin.cg_offset(&self.theta, self.base).r;
                    let (a, b) = ((g - q_old) / 1000.0, (g - q) / 1000.0);
                    let i_new = self.inertia_cg + self.mass * b.norm_squared();
                    self.phi_dot *= (self.inertia_cg + self.mass * a.dot(&b)) / i_new;
                }
            }
        }
        let q = if let Feature::Arc(link) = feature {
            if link != self.base {
                let arcs = self.kin.rim_arcs(&self.theta, self.base);
                self.phi -= arcs[link].rotation;
                self.base = link;
                self.update_cg();
                let (s, co) = arcs[link].rotation.sin_cos();
                let p = q - arcs[link].centre;
                // Into the new base's frame c (rotate by −ρ).
                Vector2::new(co * p.x + s * p.y, -s * p.x + co * p.y)
            } else {
                q
            }
        } else {
            q
        };
        self.contact = Some((feature, q));
        (feature, q)
    }

    fn step_rolling(&mut self, dt: f64) {
        let p = self.params.rolling;
        let (feature, q) = self.update_contact();
        let m = self.mass;
        // CG relative to the contact point, base frame c, then world.
        let cg = self.kin.cg_offset(&self.theta, self.base).r;
        let d = (cg - q) / 1000.0;
        let (s, c) = self.phi.sin_cos();
        let dx = d.x * c + d.y * s; // CG ahead of the contact, m
        let i_p = self.inertia_cg + m * d.norm_squared();
        let tau_g = m * p.gravity_m_s2 * dx;
        if self.phi_dot == 0.0 && tau_g.abs() <= p.static_torque_nm {
            return; // static rolling resistance holds
        }
        let dir = if self.phi_dot != 0.0 {
            signum0(self.phi_dot)
        } else {
            signum0(tau_g)
        };
        // Rolling on an arc, I_P changes with φ: −½·dI_P/dφ·φ̇² = m·R·Δx·φ̇².
        // Pivoting on a corner, I_P is constant.
        let centripetal = match feature {
            Feature::Arc(_) => m * self.radius * dx * self.phi_dot * self.phi_dot,
            Feature::Corner(_) => 0.0,
        };
        let tau = tau_g + centripetal - p.kinetic_torque_nm * dir - p.viscous_nm_s * self.phi_dot;
        let next = self.phi_dot + dt * tau / i_p;
        self.phi_dot = if signum0(next) == -dir { 0.0 } else { next };
        let dphi = dt * self.phi_dot;
        self.phi += dphi;
        if let Feature::Arc(link) = feature {
            self.x_mm += self.radius * 1000.0 * dphi;
            // The contact has rolled along the arc with φ.
            let a = self.phi - std::f64::consts::FRAC_PI_2;
            self.contact = Some((
                feature,
                Vector2::new(a.cos(), a.sin()) * self.radius * 1000.0,
            ));
            debug_assert_eq!(link, self.base);
        }
    }

    fn step_walking(&mut self) {
        if !self.walking() {
            self.anchor = None; // both feet held: nothing moves
            return;
        }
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
    /// error names the missing one), and every value says where it comes
    /// from. `[integration]` is the integrator's step, not the robot's.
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
        let text =
            DEFAULT_SIM_TOML.replace("kinetic_torque_nm = 0.0006", "kinetic_torque_nm = 0.01");
        let err = SimParams::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("rolling.kinetic_torque_nm"), "{err}");
    }

    #[test]
    fn nominal_ring_stays_put() {
        let mut s = SimRobot::default_rdb(1);
        s.step_ms(2000);
        let t = s.truth();
        assert!(t.phi.abs() < 1e-9, "{}", t.phi);
        assert!(t.cg_length_mm < 1.0, "{}", t.cg_length_mm);
    }

    #[test]
    fn joint_holds_at_zero_duty_and_moves_with_duty() {
        let mut s = SimRobot::default_rdb(1);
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
        // Below the breakaway duty (~8 %) nothing moves.
        s.set_duty([0; 3]);
        s.step_ms(200);
        let t2 = s.theta();
        s.set_duty([500, 0, 0]);
        s.step_ms(500);
        assert_eq!(s.theta(), t2);
    }

    #[test]
    fn joint_speed_is_limited_near_robot_max_speed() {
        let mut s = SimRobot::default_rdb(1);
        s.set_magnets(Magnets::BOTH);
        s.set_duty([PWM_FULL_SCALE, 0, 0]);
        s.step_ms(300);
        let w = s.joint_speed()[0].to_degrees();
        assert!((70.0..95.0).contains(&w), "{w} deg/s");
        let (im, _) = s.supply_currents();
        assert!(im > 0.1 && im < 1.0, "{im} A");
    }

    #[test]
    fn rolls_toward_psi_and_stops() {
        let mut s = SimRobot::default_rdb(1);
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
        // Lightly damped (ζ ≈ 0.02 at L = 10 mm with the calibrated carpet):
        // the swings die out within a minute and a half.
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
        let mut p = SimParams::default();
        p.rolling.static_torque_nm = 0.0;
        p.rolling.kinetic_torque_nm = 0.0;
        p.rolling.viscous_nm_s = 0.0;
        SimRobot::new(p, &Robot::default_rdb(), Calibration::default(), 1)
    }

    /// Swings across the joint-2 corner (φ = 180°) with joint 2 off nominal by
    /// `dtheta_deg`; returns (energy at start, min and max energy on the way,
    /// number of base-link changes, min φ reached).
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

    fn swing_across_joint_2(dtheta_deg: f64) -> (f64, f64, f64, usize, f64) {
        let mut s = frictionless();
        let th = shape_near_joint_2(dtheta_deg);
        s.set_joint_angles(th);
        let psi = Kinematics::new(&Robot::default_rdb())
            .cg_offset(&th, 2)
            .angle;
        s.set_phi(psi + 35f64.to_radians());
        let e0 = s.rolling_energy_j();
        let (mut lo, mut hi, mut switches, mut phi_min) = (e0, e0, 0, s.phi());
        let mut base = s.base_link();
        for _ in 0..3000 {
            s.step_tick();
            let e = s.rolling_energy_j();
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
            let (e0, lo, hi, switches, phi_min) = swing_across_joint_2(dtheta);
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
    fn pivots_on_a_convex_corner_then_rolls_on_the_next_link() {
        let mut s = frictionless();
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

    #[test]
    fn deterministic_for_a_seed() {
        let run = |seed| {
            let mut s = SimRobot::default_rdb(seed);
            s.set_duty([3000, -2000, 1000]);
            (0..500)
                .map(|_| {
                    s.step_tick();
                    s.read_adc()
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
        let mut s = SimRobot::default_rdb(1);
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
}
