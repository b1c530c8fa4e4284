//! Issue 19: a panicked bus thread is not swallowed. `BusThread::finish`
//! returns its panic message with what the bus dropped, a live run's outcome
//! and report say so, its exit status is 5, and the loop itself ran on and
//! ended safely (PWM zero).
//!
//! Where the panic comes from: the bus thread tells the run in log lines,
//! and tracing-subscriber panics (`eprintln!`) when it cannot write one, as
//! on a closed stderr pipe (`rdbd 2>&1 | head -1`). This process's log
//! writer panics with that message on the bus thread (threads by name), so
//! the panic is injected through the logging seam, not through a hook in
//! rdbd's code.

use daemon::bus::{spawn_bus_thread, Bus, STATE_RING};
use daemon::config::Config;
use daemon::live::{run_live, LiveOptions, LivePlan, BUS_PANICKED};
use daemon::plan::PlanDoc;
use daemon::report::{ReportContext, RunReport};
use daemon::run::requests::StopSignal;
use daemon::setup::{open_board, BoardSource};
use drivers::Calibration;
use ipc::{Event, EventKind, Mode, ServicePrefix, State};
use std::io::Write;
use std::sync::{Arc, Once};
use std::time::Duration;

/// What std says when `eprintln!` cannot write to a closed pipe.
const BROKEN_PIPE: &str = "failed printing to stderr: Broken pipe (os error 32)";

/// A log writer that panics as a closed stderr does, on the bus thread only.
struct PanicsOnTheBusThread;

impl Write for PanicsOnTheBusThread {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if std::thread::current().name() == Some("rdbd-bus") {
            panic!("{BROKEN_PIPE}");
        }
        std::io::stderr().write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

fn install_log_writer() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let subscriber = tracing_subscriber::fmt()
            .with_max_level(tracing::Level::INFO)
            .with_writer(|| PanicsOnTheBusThread)
            .finish();
        tracing::subscriber::set_global_default(subscriber).expect("the only subscriber");
    });
}

#[test]
fn finish_returns_the_bus_threads_panic_and_counts_what_the_loop_dropped_after_it() {
    install_log_writer();
    let (mut bus, _control, thread) =
        spawn_bus_thread(ServicePrefix::unique("buspanic"), None).unwrap();
    // The first line the bus thread narrates is its last.
    bus.publish_event(&Event::new(EventKind::Message, 1, 0, 0).with_text("a line to log"));
    kit::wait::until("the bus thread's end", Duration::from_secs(10), || {
        bus.abandoned().then_some(())
    });
    // Nothing empties the ring any more: what does not fit is dropped, counted.
    for _ in 0..STATE_RING + 10 {
        bus.publish_state(&State::default());
    }
    let summary = thread.finish();
    assert_eq!(summary.panicked.as_deref(), Some(BROKEN_PIPE));
    assert_eq!(summary.states_dropped, 10);
}

#[test]
fn a_run_whose_bus_thread_panicked_says_so_in_its_report_and_exit_status_and_ends_safely() {
    install_log_writer();
    let robot = model::Robot::default_rdb();
    let config = Config::default_config();
    let name = "flip_1";
    let trajectory = traj::load(
        name,
        &robot,
        &traj::PathCache::disabled(),
        model::Objective::MinArticulation,
    )
    .unwrap()
    .trajectory;
    let source = BoardSource::Loopback {
        sim_config: None,
        seed: 1,
    };
    let board = open_board(&source, &robot, &Calibration::default()).unwrap();
    let max_cycles = 600;
    let plan = LivePlan {
        trajectory,
        trajectory_name: name.into(),
        robot,
        config_text: daemon::setup::shipped_config_text(),
        config,
        calibration: Calibration::default(),
        run_id: 19,
        max_cycles: Some(max_cycles),
        board_name: source.describe(),
        plan: PlanDoc {
            trajectory: name.into(),
            objective: "min-articulation".into(),
            path_generator: None,
            revolutions: 1,
            kp_per_deg: [0.1; 3],
            max_cycles: Some(max_cycles),
            period_ns: daemon::run::PERIOD_NS,
            drain_cycles: daemon::run::DRAIN_CYCLES,
            stall_seen_at_wake: true,
            board: "loopback".into(),
            seed: Some(1),
            replay_of_run: None,
            replay_of_file: None,
        },
        simulator: None,
    };
    let options = LiveOptions {
        priority: 1,
        cpu: 0,
        require_rt: false,
        ipc: Some(ServicePrefix::unique("runbuspanic")),
    };
    let outcome = run_live(plan, board, options, Arc::new(StopSignal::new())).unwrap();

    // The loop ran its cycles to an orderly end, PWM at zero.
    assert!(outcome.stats.executed > max_cycles);
    let last = outcome.stats.final_output.expect("cycles ran");
    assert_eq!((last.mode, last.duty), (Mode::Done, [0.0; 3]));
    let bus = outcome.bus.clone().expect("the run had shared memory");
    assert_eq!(bus.panicked.as_deref(), Some(BROKEN_PIPE));
    assert_eq!(outcome.exit_status(true), BUS_PANICKED);

    let report = RunReport::new(
        &outcome.stats,
        ReportContext {
            trajectory: name,
            board: "loopback".into(),
            run_id: 19,
            end: daemon::report::end_text(outcome.fault, outcome.stopped),
            full_distance_m: 0.1,
            full_duration_s: 10.0,
            health: outcome.health,
            realtime: outcome.realtime.clone(),
        },
    )
    .with_bus(outcome.bus.clone());
    let text = report.to_string();
    assert!(
        text.contains(&format!("  bus                 panicked: {BROKEN_PIPE}")),
        "{text}"
    );
    let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
    assert_eq!(json["bus"]["panicked"], BROKEN_PIPE);
}
