//! The simulator's parameters (`drivers/sim/config/sim.toml`): every key
//! required, unknown keys rejected, each value checked with an error that
//! names its key. docs/simulator.md gives each value's source.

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
    /// Load-independent Coulomb friction of the gear at the motor shaft, N·m.
    pub gear_coulomb_nm: f64,
    /// Load-dependent friction of the worm mesh: μ·|τ_joint|/N at the motor
    /// shaft. μ ≥ 1 is what makes the worm self-locking.
    pub gear_load_friction: f64,
    /// Viscous friction at the motor shaft, N·m·s/rad.
    pub gear_viscous_nm_s: f64,
    /// Pitch radius of the worm, mm: with it the worm's friction (the
    /// Coulomb and the load part, which are their values at rest, breakaway)
    /// follows the mesh's friction coefficient as the sliding speed
    /// ω_motor·r raises it (AGMA's worm-gear law, [`worm_friction_scale`]).
    /// 0: the friction is the same at every speed, and the value of a file
    /// written before the key was (a lab's fitted sim.toml, a recording's
    /// simulator): it loads and runs as it did ([`KEYS_OFF_WHEN_ABSENT`]).
    #[serde(default)]
    pub worm_pitch_radius_mm: f64,
    /// Quiescent supply current of one H-bridge, A.
    pub bridge_quiescent_a: f64,
    /// Backlash of the gear train at its output, the FULL width of the dead
    /// band between the gear's output and the link, degrees (the play one
    /// rocks the link through by hand). Needs a compliance > 0. Off (0) when
    /// absent ([`KEYS_OFF_WHEN_ABSENT`]).
    #[serde(default)]
    pub backlash_deg: f64,
    /// Compliance of gear train and link structure between the gear's output
    /// and the link, rad/(N·m): 1/k of the torsional spring (0: rigid, also
    /// when absent).
    #[serde(default)]
    pub compliance_rad_per_nm: f64,
}

impl Motor {
    /// Whether the drive is rigid: no compliance (and so no backlash), the
    /// link turns with the gear's output.
    pub fn is_rigid(&self) -> bool {
        self.compliance_rad_per_nm == 0.0
    }

    /// The worm's friction at rest (what a joint breaks away from) with the
    /// gear passing `load_nm` to its link, N·m at the gear's output:
    /// N·τ_c + μ·|τ|.
    pub fn breakaway_friction_nm(&self, load_nm: f64) -> f64 {
        self.gear_ratio * self.gear_coulomb_nm + self.gear_load_friction * load_nm.abs()
    }

    /// The worm's friction at gear output rate `gear_rate` (rad/s) as a
    /// share of its friction at rest: [`worm_friction_scale`] of the
    /// worm's sliding speed, 1 without a pitch radius.
    pub fn worm_friction_share(&self, gear_rate: f64) -> f64 {
        if self.worm_pitch_radius_mm == 0.0 {
            return 1.0;
        }
        let sliding_m_s = (gear_rate * self.gear_ratio).abs() * self.worm_pitch_radius_mm * 1e-3;
        worm_friction_scale(sliding_m_s)
    }
}

/// The keys a file may leave out: each law was added after files without
/// it were written (labs' fitted sim.toml files, recordings' simulator
/// documents), and its absence is its off value, 0, the physics those files
/// ran with. Every other key is required.
pub const KEYS_OFF_WHEN_ABSENT: [&str; 6] = [
    "motor.worm_pitch_radius_mm",
    "motor.backlash_deg",
    "motor.compliance_rad_per_nm",
    "rolling.contact_patch_half_angle_deg",
    "rolling.pile_stiffness_nm_per_rad",
    "rolling.joint_crossing_decrement",
];

/// Feet per minute in one m/s.
pub(crate) const FT_PER_MIN_PER_M_PER_S: f64 = 196.850_393_7;

/// The friction coefficient of a worm mesh (steel worm, bronze gear) at
/// sliding speed `v` (m/s), as a share of its value at rest (0.150): AGMA's
/// law (ANSI/AGMA 6034-B92; Shigley's Mechanical Engineering Design, eq.
/// 15-38), with V_s in ft/min:
///
/// ```text
/// f = 0.150                                   V_s = 0
/// f = 0.124·exp(−0.074·V_s^0.645)             0 < V_s ≤ 10 ft/min
/// f = 0.103·exp(−0.110·V_s^0.450) + 0.012     V_s > 10 ft/min
/// ```
///
/// A worm that starts at 30 % efficiency runs at about twice that once it
/// slides at a few m/s: the breakaway friction is not the running one.
pub fn worm_friction_scale(v: f64) -> f64 {
    let vs = v.abs() * FT_PER_MIN_PER_M_PER_S;
    let f = if vs == 0.0 {
        0.150
    } else if vs <= 10.0 {
        0.124 * (-0.074 * vs.powf(0.645)).exp()
    } else {
        0.103 * (-0.110 * vs.powf(0.450)).exp() + 0.012
    };
    f / 0.150
}

/// `[magnet]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Magnet {
    /// Coil current of one energised magnet, A.
    pub current_a: f64,
}

/// `[rolling]`: the carpet under the rim.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rolling {
    /// Static rolling-resistance threshold, N·m.
    pub static_torque_nm: f64,
    /// Kinetic rolling resistance, N·m.
    pub kinetic_torque_nm: f64,
    /// Viscous rolling resistance b, N·m·s/rad.
    pub viscous_nm_s: f64,
    /// Half-width of the rim's contact patch in the pile, as a rolling angle,
    /// degrees: across a joint the load passes from one link's arc to the
    /// next over ± this (0: rigid arcs meeting in a point, also when absent).
    #[serde(default)]
    pub contact_patch_half_angle_deg: f64,
    /// Stiffness σ of the carpet pile's Dahl law on φ, N·m/rad
    /// ([`crate::pile`]): the pile deflects elastically up to the
    /// saturation `kinetic_torque_nm`, with hysteresis (`static_torque_nm`
    /// then unused). 0: no pile law, Coulomb stick-slip (static threshold,
    /// kinetic while rolling; also when absent).
    #[serde(default)]
    pub pile_stiffness_nm_per_rad: f64,
    /// Logarithmic decrement δ of the rolling at each joint crossing, the
    /// rim going from one link's arc to the next: φ̇'s excess over the
    /// least-energy rate the joints' motion leaves scales by e^(−δ), its
    /// energy by e^(−2δ) (the joint's housing landing on the carpet). 0: a
    /// sharp corner crossed without loss, also when absent; ≥ 0 unbounded,
    /// so `rdbd fit` moves it in log space like any other.
    #[serde(default)]
    pub joint_crossing_decrement: f64,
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

/// `[perturbation]`: what differs from one run of an experiment to the next.
/// [`crate::SimRobot::new`] draws each once from its seed (a stream of its
/// own, so the sensor noise of a seed does not depend on these). All zero is
/// the nominal robot on the nominal carpet.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Perturbation {
    /// Start rolling angle: `initial.phi_deg` plus |z|·σ degrees, z standard
    /// normal cut at 3 (the robot leans forward onto link 0's rim): σ.
    pub start_phi_sd_deg: f64,
    /// Start joint angles: uniform within ± this of `initial.theta_deg`, per
    /// joint, degrees.
    pub start_theta_halfwidth_deg: f64,
    /// Coulomb rolling resistance (static and kinetic together, so the
    /// pile's saturation too) times exp(σ·z), z standard normal cut at
    /// ±2.5: σ.
    pub rolling_coulomb_log_sd: f64,
    /// Viscous rolling resistance times exp(σ·z), z as above: σ.
    pub rolling_viscous_log_sd: f64,
}

impl Perturbation {
    /// No perturbation: the nominal robot.
    pub const NONE: Perturbation = Perturbation {
        start_phi_sd_deg: 0.0,
        start_theta_halfwidth_deg: 0.0,
        rolling_coulomb_log_sd: 0.0,
        rolling_viscous_log_sd: 0.0,
    };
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
    /// Rolling resistance and gravity.
    pub rolling: Rolling,
    /// ADC noise.
    pub sensors: Sensors,
    /// Integrator.
    pub integration: Integration,
    /// Start state.
    pub initial: Initial,
    /// Per-run spread of the start state and the carpet.
    pub perturbation: Perturbation,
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

    /// The same parameters without any per-run perturbation: every seed
    /// starts the nominal robot on the nominal carpet (sensor noise remains).
    pub fn nominal(mut self) -> SimParams {
        self.perturbation = Perturbation::NONE;
        self
    }

    /// The same parameters with a rigid drive: no backlash, no compliance.
    pub fn rigid(mut self) -> SimParams {
        self.motor.backlash_deg = 0.0;
        self.motor.compliance_rad_per_nm = 0.0;
        self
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
        let pert = &self.perturbation;
        let non_negative = [
            ("motor.gear_coulomb_nm", self.motor.gear_coulomb_nm),
            ("motor.gear_viscous_nm_s", self.motor.gear_viscous_nm_s),
            (
                "motor.worm_pitch_radius_mm",
                self.motor.worm_pitch_radius_mm,
            ),
            ("motor.bridge_quiescent_a", self.motor.bridge_quiescent_a),
            ("motor.backlash_deg", self.motor.backlash_deg),
            (
                "motor.compliance_rad_per_nm",
                self.motor.compliance_rad_per_nm,
            ),
            ("magnet.current_a", self.magnet.current_a),
            ("rolling.static_torque_nm", self.rolling.static_torque_nm),
            ("rolling.kinetic_torque_nm", self.rolling.kinetic_torque_nm),
            ("rolling.viscous_nm_s", self.rolling.viscous_nm_s),
            (
                "rolling.pile_stiffness_nm_per_rad",
                self.rolling.pile_stiffness_nm_per_rad,
            ),
            (
                "rolling.contact_patch_half_angle_deg",
                self.rolling.contact_patch_half_angle_deg,
            ),
            (
                "rolling.joint_crossing_decrement",
                self.rolling.joint_crossing_decrement,
            ),
            ("sensors.pot_noise_counts", self.sensors.pot_noise_counts),
            (
                "sensors.shunt_noise_counts",
                self.sensors.shunt_noise_counts,
            ),
            ("initial.phi_deg", self.initial.phi_deg),
            ("perturbation.start_phi_sd_deg", pert.start_phi_sd_deg),
            (
                "perturbation.start_theta_halfwidth_deg",
                pert.start_theta_halfwidth_deg,
            ),
            (
                "perturbation.rolling_coulomb_log_sd",
                pert.rolling_coulomb_log_sd,
            ),
            (
                "perturbation.rolling_viscous_log_sd",
                pert.rolling_viscous_log_sd,
            ),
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
        // μ < 1 would let a link load back-drive the worm (docs/simulator.md).
        let mu = self.motor.gear_load_friction;
        if !(mu.is_finite() && mu >= 1.0) {
            return Err(SimError::Invalid {
                key: "motor.gear_load_friction",
                requirement: "finite and >= 1 (a self-locking worm)",
                value: mu,
            });
        }
        // A rigid drive has no dead band: the play is a spring's free travel.
        if self.motor.backlash_deg > 0.0 && self.motor.is_rigid() {
            return Err(SimError::Invalid {
                key: "motor.backlash_deg",
                requirement: "0 when motor.compliance_rad_per_nm is 0 (a rigid drive)",
                value: self.motor.backlash_deg,
            });
        }
        // Stiffer than this is the rigid drive: the split step (gear, then
        // link) strays from it there (robot.rs, `a_stiff_drive_...`).
        let c = self.motor.compliance_rad_per_nm;
        if c > 0.0 && c < 1e-5 {
            return Err(SimError::Invalid {
                key: "motor.compliance_rad_per_nm",
                requirement: "0 (rigid) or >= 1e-5",
                value: c,
            });
        }
        // A quarter turn of play is no longer a gear train.
        if self.motor.backlash_deg >= 90.0 {
            return Err(SimError::Invalid {
                key: "motor.backlash_deg",
                requirement: "< 90",
                value: self.motor.backlash_deg,
            });
        }
        // A patch of 30° or more would span a whole link's arc at the feet.
        let patch = self.rolling.contact_patch_half_angle_deg;
        if patch >= 30.0 {
            return Err(SimError::Invalid {
                key: "rolling.contact_patch_half_angle_deg",
                requirement: "< 30 (half of link 0's arc)",
                value: patch,
            });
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
