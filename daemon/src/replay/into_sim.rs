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
///
/// The simulator runs on the recorded *board's* clock, not the host's: it is
/// ticked until it produces the sample with the recorded sequence number,
/// and each recorded COMMAND is applied before the tick after which the
/// recorded board reported having it (the sample's `last_command_seq`). On a
/// loopback recording that is the lockstep the run had; over a real link
/// (rdb-sim on a pty, hardware) it reproduces the link's latency as the
/// board saw it. A board reset (its sequence going back) ends the comparison.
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
    // Commands the recorded loop wrote, host seq = index + 1; how many the
    // simulated board has been given.
    let commands: Vec<RawCommand> = states
        .iter()
        .map(|s| RawCommand {
            duty: s.cmd_duty,
            magnets: Magnets::from_bits(s.magnets),
        })
        .collect();
    let mut given: u32 = 0;
    // Sequence number of the simulator's newest sample.
    let mut sim_seq: Option<u32> = None;
    for s in states {
        if s.read_outcome != ipc::ReadOutcome::Fresh as u8 {
            continue;
        }
        let rec = recorded_sample(s);
        let ticks = match sim_seq {
            None => 1 + u64::from(rec.seq),
            Some(seq) if rec.seq > seq => u64::from(rec.seq - seq),
            Some(_) => break,
        };
        while given < rec.last_command_seq && (given as usize) < commands.len() {
            let _ = board.write(&commands[given as usize]);
            given += 1;
        }
        board.step_ms((ticks - 1).min(u64::from(u32::MAX)) as u32);
        let Some(sim) = board.read().ok().flatten() else {
            continue;
        };
        sim_seq = Some(sim.seq);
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
        if s.has_truth != 0 {
            phi.add((board.truth().phi - s.phi_true).to_degrees());
        }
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
