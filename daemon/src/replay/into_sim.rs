//! `--into-sim`: the recorded commands played into the simulator, and the
//! simulated sensors set against the recorded ones: how well the simulator
//! matches the robot (or, on a run recorded from the simulator with the same
//! seed, that it reproduces it exactly).

use super::board::recorded_sample;
use drivers::protocol::Magnets;
use drivers::{Board, Calibration, RawCommand, SimHooks};
use ipc::State;
use sim::{SimBoard, SimParams, SimRobot};

/// Simulated against recorded, over the cycles whose read was fresh in both.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SimComparison {
    /// Cycles played.
    pub cycles: usize,
    /// Cycles with a fresh sample in both, compared.
    pub compared: usize,
    /// Of those, samples whose raw pots and shunts are identical.
    pub identical_samples: usize,
    /// Per joint, simulated − recorded angle: RMS and largest |·|, degrees.
    pub joint_error_rms_deg: [f64; 3],
    pub joint_error_max_deg: [f64; 3],
    /// Motor and magnet current, simulated − recorded: RMS, A.
    pub motor_current_error_rms_a: f64,
    pub magnet_current_error_rms_a: f64,
    /// Rolling angle, simulated − recorded true φ (runs recorded from the
    /// simulator only): RMS and largest |·|, degrees.
    pub rolling_angle_error_rms_deg: Option<f64>,
    pub rolling_angle_error_max_deg: Option<f64>,
}

impl SimComparison {
    /// Every compared sample identical: the simulator reproduced the run.
    pub fn exact(&self) -> bool {
        self.compared > 0 && self.identical_samples == self.compared
    }
}

#[derive(Default)]
struct Rms {
    sq: f64,
    max: f64,
    n: usize,
}

impl Rms {
    fn add(&mut self, d: f64) {
        self.sq += d * d;
        self.max = self.max.max(d.abs());
        self.n += 1;
    }
    fn rms(&self) -> f64 {
        (self.sq / self.n.max(1) as f64).sqrt()
    }
}

/// Plays `states`' commands into a simulator of `robot` built from `params`
/// and `seed`, whose ADC counts mean what `calibration` says.
pub fn play_into_sim(
    states: &[State],
    params: SimParams,
    robot: &model::Robot,
    calibration: &Calibration,
    seed: u64,
) -> Result<SimComparison, drivers::BoardError> {
    let mut board = SimBoard::new(SimRobot::new(params, robot, calibration.clone(), seed))?;
    let mut joints = [Rms::default(), Rms::default(), Rms::default()];
    let (mut motor, mut magnet, mut phi) = (Rms::default(), Rms::default(), Rms::default());
    let (mut compared, mut identical) = (0, 0);
    let mut missed_before = 0;
    for s in states {
        // The recorded loop woke this many periods late and advanced the
        // simulator over them before its read: so does this one.
        let missed = s.missed_cycles.saturating_sub(missed_before);
        missed_before = s.missed_cycles;
        if missed > 0 {
            board.skip_periods(missed);
        }
        let simulated = board.read().ok().flatten();
        let fresh = s.read_outcome == ipc::ReadOutcome::Fresh as u8;
        if let (Some(sim), true) = (simulated, fresh) {
            let rec = recorded_sample(s);
            compared += 1;
            let same = sim.pots == rec.pots
                && sim.motor_shunt == rec.motor_shunt
                && sim.magnet_shunt == rec.magnet_shunt;
            identical += usize::from(same);
            let (a, b) = (
                calibration.joint_angles(sim.pots),
                calibration.joint_angles(rec.pots),
            );
            for j in 0..3 {
                joints[j].add((a[j] - b[j]).to_degrees());
            }
            let (sm, sg) = calibration.currents(sim.motor_shunt, sim.magnet_shunt);
            let (rm, rg) = calibration.currents(rec.motor_shunt, rec.magnet_shunt);
            motor.add(sm - rm);
            magnet.add(sg - rg);
        }
        if s.has_truth != 0 {
            phi.add((board.truth().phi - s.phi_true).to_degrees());
        }
        let _ = board.write(&RawCommand {
            duty: s.cmd_duty,
            magnets: Magnets::from_bits(s.magnets),
        });
    }
    let known = phi.n > 0;
    Ok(SimComparison {
        cycles: states.len(),
        compared,
        identical_samples: identical,
        joint_error_rms_deg: [0, 1, 2].map(|j| joints[j].rms()),
        joint_error_max_deg: [0, 1, 2].map(|j| joints[j].max),
        motor_current_error_rms_a: motor.rms(),
        magnet_current_error_rms_a: magnet.rms(),
        rolling_angle_error_rms_deg: known.then(|| phi.rms()),
        rolling_angle_error_max_deg: known.then_some(phi.max),
    })
}
