//! Issue 12 ("Nothing lost, nobody in"), the loop's side: what the run
//! report says when the link fails, and what energy it counts meanwhile. The
//! real loop and controller over the simulated board, on a simulated clock.

use daemon::config::Config;
use daemon::controller::{Controller, Fault};
use daemon::report::{end_text, ReportContext, RunReport};
use daemon::run::requests::NoOperator;
use daemon::run::{run_loop, LoopParams};
use daemon::stats::RunStats;
use daemon::timing::SimulatedClock;
use drivers::{
    Board, BoardError, Calibration, ErrorKind, LinkHealth, Plant, RawCommand, RawSample, SimHooks,
    SimTruth,
};
use model::{Robot, Trajectory};
use sim::SimBoard;

/// The simulated board, which after `fail_after` reads either resets (one
/// Protocol error, then an idle board: nothing, then lost-link Timeouts, as
/// SerialBoard reports a board that reset) or goes silent (a pulled cable:
/// nothing, then Timeouts). The robot keeps being simulated either way.
struct Failing {
    inner: SimBoard,
    reads: u64,
    fail_after: u64,
    reset: bool,
}

impl Board for Failing {
    fn read(&mut self) -> Result<Option<RawSample>, BoardError> {
        self.reads += 1;
        let sample = self.inner.read()?;
        let since = self.reads.saturating_sub(self.fail_after);
        match since {
            0 => Ok(sample),
            1 if self.reset => Err(BoardError::from_static(
                ErrorKind::Protocol,
                "unsolicited HELLO: the board reset (outputs off, magnets released)",
            )),
            n if n < 20 => Ok(None),
            _ => Err(BoardError::from_static(
                ErrorKind::Timeout,
                "no SAMPLE for 20 ms or more: link lost",
            )),
        }
    }
    fn write(&mut self, c: &RawCommand) -> Result<(), BoardError> {
        self.inner.write(c)
    }
    fn health(&self) -> LinkHealth {
        let mut h = self.inner.health();
        if self.reads > self.fail_after {
            h.connected = false;
            h.board_resets += u64::from(self.reset);
        }
        h
    }
    fn hello(&self) -> Option<drivers::protocol::Hello> {
        self.inner.hello()
    }
}

impl SimHooks for Failing {
    fn truth(&self) -> SimTruth {
        self.inner.truth()
    }
    fn skip_periods(&mut self, n: u64) {
        self.inner.skip_periods(n)
    }
}

fn trajectory(robot: &Robot) -> Trajectory {
    traj::load(
        "8mm_30dps",
        robot,
        &traj::PathCache::disabled(),
        model::Objective::MinArticulation,
    )
    .unwrap()
    .trajectory
}

/// Runs 8mm_30dps until the board fails after `fail_after` reads; returns
/// the statistics, the board, and the State of the last read with a sample.
fn run(fail_after: u64, reset: bool) -> (RunStats, Failing, Fault, ipc::State) {
    let robot = Robot::default_rdb();
    let config = Config::default_config();
    let traj = trajectory(&robot);
    let mut controller = Controller::new(&traj, &config, &robot, daemon::run::PERIOD_NS);
    let mut board = Failing {
        inner: SimBoard::default_rdb(9),
        reads: 0,
        fail_after,
        reset,
    };
    let mut bus = StateAt {
        cycle: fail_after,
        state: None,
    };
    let mut stats = RunStats::new(1_000_000);
    run_loop(
        &mut Plant::Simulated(&mut board),
        &mut SimulatedClock::default(),
        &mut bus,
        &mut NoOperator,
        &mut controller,
        &LoopParams {
            drain_cycles: 5,
            ..LoopParams::new(Calibration::default(), &robot, &config, 3)
        },
        &mut stats,
    );
    let fault = controller.fault();
    (
        stats,
        board,
        fault,
        bus.state.expect("the run got that far"),
    )
}

/// Keeps the State of one cycle.
struct StateAt {
    /// Read number (from 1) whose cycle to keep.
    cycle: u64,
    state: Option<ipc::State>,
}

impl daemon::bus::Bus for StateAt {
    fn publish_state(&mut self, s: &ipc::State) {
        if s.cycle + 1 == self.cycle {
            self.state = Some(*s);
        }
    }
    fn publish_event(&mut self, _: &ipc::Event) {}
}

fn report(stats: &RunStats, board: &Failing, fault: Fault) -> RunReport {
    RunReport::new(
        stats,
        ReportContext {
            trajectory: "8mm_30dps",
            board: "test".into(),
            run_id: 3,
            end: end_text(fault, false),
            full_distance_m: 0.6,
            full_duration_s: 12.0,
            health: board.health(),
            realtime: Default::default(),
        },
    )
}

/// Regression (issue 12): a board reset was reported as "link lost" and
/// counted among "board errors"; the report names it.
#[test]
fn a_board_reset_mid_run_is_named_in_the_report() {
    let (stats, board, fault, _) = run(4000, true);
    assert_eq!(fault, Fault::LinkLost);
    let r = report(&stats, &board, fault);
    let text = r.to_string();
    assert!(text.contains("board resets 1"), "{text}");
    assert!(r.end.contains("board reset"), "{}", r.end);
    let json: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
    let link = &json["link"];
    assert_eq!(link["board_resets"], 1, "{link:#}");
    assert_eq!(link["read_failures"]["protocol"], 1, "{link:#}");
    assert!(link["read_failures"]["timeout"].as_u64().unwrap() > 400);
    // One stall: from the reset to the end of the run (the fault after
    // 500 ms without a sample, then the drain cycles).
    assert_eq!(link["stalls"], 1, "{link:#}");
    let longest = link["longest_stall_ms"].as_f64().unwrap();
    assert!((500.0..=530.0).contains(&longest), "{longest} ms");
    assert!(text.contains("stalls 1"), "{text}");
}

/// Regression (issue 12): the energy kept integrating the last current
/// reading through a lost link, for the 500 ms until the fault.
#[test]
fn no_energy_is_counted_from_a_stale_reading() {
    let (stats, _, fault, last) = run(4000, false);
    assert_eq!(fault, Fault::LinkLost);
    assert_eq!(last.read_outcome, ipc::ReadOutcome::Fresh as u8);
    let at_cut = last.motor_energy_j + last.magnet_energy_j;
    let power_w = last.motor_power_w + last.magnet_power_w;
    assert!(at_cut > 0.1 && power_w > 1.0, "{at_cut} J, {power_w} W");
    // The last reading still counts for the one cycle after it without a
    // sample (the link is not stale yet, link_stale_ticks = 2); the 500 ms
    // after that count for nothing (they used to add power_w * 0.5 s).
    let after = stats.motor_energy_j + stats.magnet_energy_j - at_cut;
    let one_period = power_w * 0.001;
    assert!(
        (0.0..=one_period * 1.000_001).contains(&after),
        "{after} J counted after the cut, {one_period} J is one period of the last reading"
    );
}
