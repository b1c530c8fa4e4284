//! `--into-sim`: the recorded commands played into the simulator, and the
//! simulated sensors set against the recorded ones: how well the simulator
//! matches the robot (or, on a run recorded from the simulator with the same
//! seed, that it reproduces it exactly).

use super::board::{recorded_command, recorded_sample};
use super::recording::Recording;
use super::ReplayError;
use drivers::{Board, Calibration, RawCommand, RawSample, SimHooks};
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
    /// Commands whose board tick the recording cannot pin down: the host
    /// took several SAMPLEs at once (or lost some), so the ones that would
    /// say when the board applied the command were not recorded. Each is
    /// played as late after the sample its cycle had read as the link was
    /// last seen to deliver, so the simulation may run a tick off from
    /// there.
    pub commands_timed_by_guess: usize,
    /// Compared samples before the first guessed command, and how many of
    /// them are identical: on a run recorded from the same simulator, all.
    pub compared_before_first_guess: usize,
    pub identical_before_first_guess: usize,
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

/// What a recording's commands are played into: the recorded robot, the
/// recorded calibration (what its ADC counts mean) and its seed.
pub struct SimSetup {
    pub robot: model::Robot,
    pub calibration: Calibration,
    pub seed: u64,
}

/// The recording's [`SimSetup`], read as `--into-sim` reads it.
pub fn recorded_sim_setup(recording: &Recording) -> Result<SimSetup, ReplayError> {
    let inputs = super::inputs(recording, &super::WhatIf::default())?;
    Ok(SimSetup {
        robot: inputs.robot,
        calibration: inputs.config.calibration,
        seed: recording.plan.seed.unwrap_or(1),
    })
}

/// Plays `states`' commands into a simulator of `robot` built from `params`
/// and `seed`, whose ADC counts mean what `calibration` says, and sets its
/// sensors against the recorded ones ([`play_commands`] says how the
/// commands are timed).
pub fn play_into_sim(
    states: &[State],
    params: SimParams,
    robot: &model::Robot,
    calibration: &Calibration,
    seed: u64,
) -> Result<SimComparison, drivers::BoardError> {
    let mut joints = [Rms::default(), Rms::default(), Rms::default()];
    let (mut motor, mut magnet, mut phi) = (Rms::default(), Rms::default(), Rms::default());
    let (mut compared, mut identical) = (0, 0);
    let (mut compared_before_first_guess, mut identical_before_first_guess) = (0, 0);
    let guessed = play_commands(states, params, robot, calibration, seed, |p| {
        let (sim, rec) = (&p.simulated, &p.recorded);
        compared += 1;
        let same = sim.pots == rec.pots
            && sim.motor_shunt == rec.motor_shunt
            && sim.magnet_shunt == rec.magnet_shunt;
        identical += usize::from(same);
        if !p.after_first_guess {
            compared_before_first_guess += 1;
            identical_before_first_guess += usize::from(same);
        }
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
        if p.state.has_truth != 0 {
            phi.add((p.truth.phi - p.state.phi_true).to_degrees());
        }
    })?;
    let known = phi.n > 0;
    Ok(SimComparison {
        cycles: states.len(),
        compared,
        identical_samples: identical,
        commands_timed_by_guess: guessed,
        compared_before_first_guess,
        identical_before_first_guess,
        joint_error_rms_deg: [0, 1, 2].map(|j| joints[j].rms()),
        joint_error_max_deg: [0, 1, 2].map(|j| joints[j].max),
        motor_current_error_rms_a: motor.rms(),
        magnet_current_error_rms_a: magnet.rms(),
        rolling_angle_error_rms_deg: known.then(|| phi.rms()),
        rolling_angle_error_max_deg: known.then_some(phi.max),
    })
}

/// One simulated sample beside the recorded one of the same board tick.
#[derive(Debug, Clone, Copy)]
pub struct PlayedSample<'a> {
    /// The recorded cycle whose fresh sample this is, and its index in `states`.
    pub state: &'a State,
    pub index: usize,
    pub recorded: RawSample,
    pub simulated: RawSample,
    /// The simulator's true state at that tick (rolling angle, joint
    /// angles before the pots' noise and rounding).
    pub truth: drivers::SimTruth,
    /// Whether a command before it was timed by guess.
    pub after_first_guess: bool,
}

/// Plays `states`' commands into a simulator of `robot` built from `params`
/// and `seed`, whose ADC counts mean what `calibration` says, and hands each
/// simulated sample with the recorded one to `on_sample`; returns how many
/// commands were timed by guess.
///
/// The simulator runs on the recorded *board's* clock, not the host's: it is
/// ticked until it produces the sample with the recorded sequence number,
/// and each recorded COMMAND is applied before the first tick whose sample
/// reported having it (`last_command_seq`) when the recording has that
/// sample. On a loopback recording that is the lockstep the run had; over a
/// real link (rdb-sim on a pty, hardware) it reproduces the link's latency
/// as the board saw it, exactly while the loop took every sample. Where it
/// took several at once, a command the newest one reports could have been
/// applied at any of their ticks: it is played with the link's latency as
/// last pinned down (ticks from the sample its cycle read to the one the
/// board applied it on), never after the sample that reports it, and
/// counted as timed by guess. A board reset (its sequence going back) ends
/// the playback.
pub fn play_commands(
    states: &[State],
    params: SimParams,
    robot: &model::Robot,
    calibration: &Calibration,
    seed: u64,
    mut on_sample: impl FnMut(&PlayedSample),
) -> Result<usize, drivers::BoardError> {
    let mut board = SimBoard::new(SimRobot::new(params, robot, calibration.clone(), seed))?;
    // Commands the recorded loop wrote, host seq = index + 1; how many the
    // simulated board has been given.
    let commands: Vec<RawCommand> = states.iter().map(recorded_command).collect();
    let mut given: u32 = 0;
    let (mut guessed, mut after_first_guess) = (0, false);
    // Ticks from the earliest a command could reach the board to the one it
    // did, as last pinned down: how late the link runs (0 or 1 over a pty).
    let mut link_ticks: u32 = 0;
    // Commands written before the loop had read any sample could have
    // reached the board from its first tick on.
    let first_fresh = states
        .iter()
        .position(|s| s.read_outcome == ipc::ReadOutcome::Fresh as u8)
        .unwrap_or(states.len());
    // Sequence number of the simulator's newest sample.
    let mut sim_seq: Option<u32> = None;
    for (index, s) in states.iter().enumerate() {
        if s.read_outcome != ipc::ReadOutcome::Fresh as u8 {
            continue;
        }
        let rec = recorded_sample(s);
        // The board ticks that made samples first_tick..=rec.seq.
        let first_tick = match sim_seq {
            None => 0,
            Some(seq) if rec.seq > seq => seq + 1,
            Some(_) => break,
        };
        let mut tick = first_tick;
        loop {
            // The commands the board had by rec.seq, each no earlier than
            // the tick after the sample its own cycle had read, and as late
            // after it as the link was last seen to take.
            while given < rec.last_command_seq && (given as usize) < commands.len() {
                let earliest = if (given as usize) < first_fresh {
                    0
                } else {
                    states[given as usize].board_seq.saturating_add(1)
                };
                let planned = earliest.saturating_add(link_ticks).min(rec.seq);
                if tick < planned {
                    break;
                }
                if first_tick.max(earliest) < rec.seq {
                    guessed += 1;
                    after_first_guess = true;
                } else if given + 1 == rec.last_command_seq {
                    // Pinned: the board got it on this very tick.
                    link_ticks = rec.seq.saturating_sub(earliest);
                }
                let _ = board.write(&commands[given as usize]);
                given += 1;
            }
            if tick >= rec.seq {
                break;
            }
            board.step_ms(1);
            tick += 1;
        }
        let Some(sim) = board.read().ok().flatten() else {
            continue;
        };
        sim_seq = Some(sim.seq);
        on_sample(&PlayedSample {
            state: s,
            index,
            recorded: rec,
            simulated: sim,
            truth: board.truth(),
            after_first_guess,
        });
    }
    Ok(guessed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivers::protocol::PWM_FULL_SCALE;

    const SEED: u64 = 5;

    fn board() -> SimBoard {
        let robot = SimRobot::new(
            SimParams::default(),
            &model::Robot::default_rdb(),
            Calibration::default(),
            SEED,
        );
        SimBoard::new(robot).unwrap()
    }

    /// The duty a test loop sends in cycle `i`: every joint moving, reversed
    /// every 200 cycles, so that a reversal played a tick off shows.
    fn duty(i: usize) -> [i16; 3] {
        let sign = [1.0, -1.0][(i / 200) % 2];
        [0.5, 0.4, 0.3].map(|a| (sign * a * f64::from(PWM_FULL_SCALE)) as i16)
    }

    /// The cycles after three reversals (forward, back, forward).
    const AFTER_REVERSALS: [usize; 3] = [401, 601, 801];

    /// What a loop on a simulated board records: a fresh sample a cycle and
    /// a command written after it. Before reading in the cycles in `late`
    /// the board ticks once more, so the loop takes two samples at once; in
    /// the cycles in `slow_link` the previous cycle's command reaches the
    /// board only after that extra tick.
    fn recorded(cycles: usize, late: &[usize], slow_link: &[usize]) -> Vec<State> {
        let mut board = board();
        let mut states: Vec<State> = Vec::with_capacity(cycles);
        let write = |board: &mut SimBoard, s: &State| board.write(&recorded_command(s)).unwrap();
        for i in 0..cycles {
            if late.contains(&i) || slow_link.contains(&i) {
                board.step_ms(1);
            }
            if slow_link.contains(&i) {
                write(&mut board, states.last().unwrap());
            }
            let s = board.read().unwrap().expect("a sample every tick");
            let state = state(i, &s);
            if !slow_link.contains(&(i + 1)) {
                write(&mut board, &state);
            }
            states.push(state);
        }
        states
    }

    /// The cycle-`i` state of a loop that read `s`.
    fn state(i: usize, s: &drivers::RawSample) -> State {
        State {
            board_seq: s.seq,
            board_time_us: s.board_time_us,
            board_last_command_seq: s.last_command_seq,
            board_received: s.received,
            board_lost: s.lost,
            raw_pots: s.pots,
            raw_motor_shunt: s.motor_shunt,
            raw_magnet_shunt: s.magnet_shunt,
            board_status: s.status.bits(),
            cmd_duty: duty(i),
            read_outcome: ipc::ReadOutcome::Fresh as u8,
            ..State::default()
        }
    }

    /// As [`recorded`] with a link that delivers every command a tick late
    /// (the board applies it on the second tick after the sample its cycle
    /// read) until cycle `prompt_from`, and at once from there; the loop is
    /// late in the cycles in `late`.
    fn recorded_over_a_slow_link(cycles: usize, late: &[usize], prompt_from: usize) -> Vec<State> {
        let mut board = board();
        let mut states: Vec<State> = Vec::with_capacity(cycles);
        let mut in_flight: Option<RawCommand> = None;
        for i in 0..cycles {
            if late.contains(&i) {
                board.step_ms(1);
                if let Some(cmd) = in_flight.take() {
                    board.write(&cmd).unwrap();
                }
            }
            let s = board.read().unwrap().expect("a sample every tick");
            if let Some(cmd) = in_flight.take() {
                board.write(&cmd).unwrap();
            }
            let state = state(i, &s);
            let cmd = recorded_command(&state);
            if i >= prompt_from {
                board.write(&cmd).unwrap();
            } else {
                in_flight = Some(cmd);
            }
            states.push(state);
        }
        states
    }

    fn played(states: &[State]) -> SimComparison {
        let robot = model::Robot::default_rdb();
        play_into_sim(
            states,
            SimParams::default(),
            &robot,
            &Calibration::default(),
            SEED,
        )
        .unwrap()
    }

    #[test]
    fn a_loop_that_took_every_sample_is_reproduced_exactly_without_guessing() {
        let c = played(&recorded(1500, &[], &[]));
        assert!(c.exact(), "{c:?}");
        assert_eq!(c.compared, 1500);
        assert_eq!(c.commands_timed_by_guess, 0);
        assert_eq!(c.compared_before_first_guess, 1500);
    }

    #[test]
    fn a_late_loop_on_a_prompt_link_is_reproduced_exactly_though_its_commands_are_guessed() {
        let c = played(&recorded(1500, &AFTER_REVERSALS, &[]));
        assert_eq!(c.commands_timed_by_guess, 3, "{c:?}");
        assert_eq!(c.compared_before_first_guess, 401);
        assert!(c.exact(), "{c:?}");
    }

    #[test]
    fn a_link_a_tick_late_is_still_a_tick_late_across_a_late_loop_s_samples() {
        let c = played(&recorded_over_a_slow_link(1500, &AFTER_REVERSALS, 1500));
        // Two commands in flight at each bunch; played at the earliest tick
        // the newer would be a tick early.
        assert_eq!(c.commands_timed_by_guess, 6, "{c:?}");
        assert!(c.exact(), "{c:?}");
    }

    #[test]
    fn a_link_that_catches_up_is_followed_without_a_guess() {
        let c = played(&recorded_over_a_slow_link(1500, &[], 700));
        assert_eq!(c.commands_timed_by_guess, 0, "{c:?}");
        assert!(c.exact(), "{c:?}");
    }

    #[test]
    fn a_command_a_slow_link_delivered_a_tick_late_is_played_early_and_only_from_there_the_samples_differ(
    ) {
        let c = played(&recorded(1500, &[], &AFTER_REVERSALS));
        assert_eq!(c.commands_timed_by_guess, 3, "{c:?}");
        assert_eq!(c.compared_before_first_guess, 401);
        assert_eq!(c.identical_before_first_guess, 401);
        assert!(!c.exact(), "the guess was wrong: {c:?}");
        // A tick of reversed duty is under a count (0.1°) of offset, and the
        // reversals alternate: it does not add up.
        for j in 0..3 {
            assert!(c.joint_error_max_deg[j] <= 0.1 + 1e-9, "{c:?}");
        }
    }
}
