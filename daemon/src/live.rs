//! One live run, start to end, on its own real-time thread: the bus thread
//! first (while the thread is still an ordinary one), then SCHED_FIFO and the
//! rest of the real-time set-up, the run's start events, the loop, the end
//! event. What `rdbd` runs; the binary only parses flags and prints.

use crate::bus::{Bus, NullBus};
use crate::config::Config;
use crate::controller::{Controller, Fault, DT};
use crate::rt::{self, RtStatus};
use crate::run::requests::{LiveOperator, StopSignal};
use crate::run::{self, LoopParams};
use crate::setup::OpenBoard;
use crate::stats::RunStats;
use crate::timing::MonotonicClock;
use drivers::{Calibration, LinkHealth};
use ipc::{Event, EventKind, RunEndReason, RunInfoKey, ServicePrefix};
use model::{Robot, Trajectory};
use std::sync::atomic::Ordering;
use std::sync::Arc;

/// What to run.
pub struct LivePlan {
    pub trajectory: Trajectory,
    /// The name it was asked by (`8mm_10dps`), for events and the report.
    pub trajectory_name: String,
    pub robot: Robot,
    pub config: Config,
    /// The configuration's text, recorded with the run.
    pub config_text: String,
    pub calibration: Calibration,
    pub run_id: u64,
    /// Stop in order after this many cycles.
    pub max_cycles: Option<u64>,
    /// How the board is named in the run's record ("serial /dev/ttyACM0").
    pub board_name: String,
    /// What the run records about itself for a replay.
    pub plan: crate::plan::PlanDoc,
    /// The simulator's parameters (TOML), when the board is the simulator.
    pub simulator: Option<String>,
}

/// How to run it.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// SCHED_FIFO priority of the loop thread.
    pub priority: u8,
    /// The loop thread's CPU (the bus thread keeps off it).
    pub cpu: usize,
    /// Refuse to run without SCHED_FIFO and locked memory.
    pub require_rt: bool,
    /// Shared memory for readers, or none (`--no-ipc`).
    pub ipc: Option<ServicePrefix>,
}

/// What a live run ended with.
pub struct LiveOutcome {
    pub stats: RunStats,
    pub health: LinkHealth,
    pub realtime: RtStatus,
    pub fault: Fault,
    /// Ended by an operator stop rather than completing.
    pub stopped: bool,
}

/// Why a live run could not run.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("shared memory: {0}")]
    Ipc(#[from] ipc::IpcError),
    #[error("--require-rt: {0}")]
    NotRealtime(String),
    #[error("starting the loop thread: {0}")]
    Spawn(std::io::Error),
    #[error("the loop thread panicked")]
    Panicked,
    #[error("the run cannot start: {0}")]
    Document(#[from] ipc::DocumentTooLarge),
}

/// How the run ended, as RunEnd says it.
pub fn end_reason(fault: Fault, stopped: bool) -> RunEndReason {
    match (fault, stopped) {
        (Fault::None, false) => RunEndReason::Completed,
        (Fault::None, true) => RunEndReason::Stopped,
        (Fault::EStop, _) => RunEndReason::EStop,
        _ => RunEndReason::Fault,
    }
}

/// Runs `plan` on `board` on a new real-time thread and waits for it.
pub fn run_live(
    plan: LivePlan,
    board: OpenBoard,
    options: LiveOptions,
    stop: Arc<StopSignal>,
) -> Result<LiveOutcome, LiveError> {
    // Before the loop thread starts: a document too large to publish is
    // refused here, not found on the real-time thread.
    let documents = document_events(&plan)?;
    let thread = std::thread::Builder::new()
        .name("rdbd-loop".into())
        .stack_size(8 << 20)
        .spawn(move || loop_thread(plan, &documents, board, options, &stop))
        .map_err(LiveError::Spawn)?;
    thread.join().map_err(|_| LiveError::Panicked)?
}

fn loop_thread(
    plan: LivePlan,
    documents: &[Event],
    mut board: OpenBoard,
    options: LiveOptions,
    stop: &StopSignal,
) -> Result<LiveOutcome, LiveError> {
    // The bus thread first, while this thread is still an ordinary one:
    // threads inherit their creator's policy and CPU, and the bus thread
    // must be neither SCHED_FIFO nor on the loop's CPU.
    let (mut bus, control, bus_thread): (Box<dyn Bus>, _, _) = match &options.ipc {
        None => (Box::new(NullBus), None, None),
        Some(prefix) => {
            let (ring, control, thread) =
                crate::bus::spawn_bus_thread(prefix.clone(), Some(options.cpu))?;
            (Box::new(ring), Some(control), Some(thread))
        }
    };
    let mut realtime = RtStatus::default();
    let _dma = rt::lock_memory_and_latency(&mut realtime);
    rt::make_current_thread_realtime(options.priority, Some(options.cpu), &mut realtime);
    if !(realtime.is_realtime() && realtime.memory_locked) {
        let problems = realtime.problems.join("; ");
        if options.require_rt {
            return Err(LiveError::NotRealtime(problems));
        }
        tracing::warn!(%problems, "running without real-time scheduling: expect late cycles");
    }
    rt::prefault_stack(1 << 20);
    publish_start(bus.as_mut(), &plan, documents, &realtime);

    let mut controller = Controller::new(&plan.trajectory, &plan.config, &plan.robot);
    let params = LoopParams {
        max_cycles: plan.max_cycles,
        ..LoopParams::new(
            plan.calibration.clone(),
            &plan.robot,
            &plan.config,
            plan.run_id,
        )
    };
    let mut stats = RunStats::new(params.period_ns);
    let stolen_before = rt::stolen_ns(options.cpu);
    run::run_loop(
        &mut board.plant(),
        &mut MonotonicClock,
        bus.as_mut(),
        &mut LiveOperator::new(stop, control),
        &mut controller,
        &params,
        &mut stats,
    );
    stats.stolen_ns = stolen_before
        .zip(rt::stolen_ns(options.cpu))
        .map(|(before, after)| after.saturating_sub(before));
    let (fault, stopped) = (controller.fault(), controller.stopped());
    publish_end(
        bus.as_mut(),
        plan.run_id,
        &stats,
        end_reason(fault, stopped),
    );
    if let Some(t) = bus_thread {
        let dropped = t.counters.states_dropped.load(Ordering::Relaxed);
        if dropped > 0 {
            tracing::warn!(dropped, "states not published: the bus thread fell behind");
        }
        t.finish()?;
    }
    let health = board.health();
    if let Some(r) = health.refused_hello {
        tracing::error!(
            differs = %drivers::host::hello_differences(&r.before, &r.after),
            "the board answered a reconnect with another HELLO, which was refused"
        );
    }
    Ok(LiveOutcome {
        stats,
        health,
        realtime,
        fault,
        stopped,
    })
}

/// The run's documents as RunInfo events.
fn document_events(plan: &LivePlan) -> Result<Vec<Event>, ipc::DocumentTooLarge> {
    let t = ipc::monotonic_ns;
    let documents = [
        (RunInfoKey::Trajectory, plan.trajectory_name.clone()),
        (RunInfoKey::Config, plan.config_text.clone()),
        (RunInfoKey::Robot, plan.robot.to_toml_string()),
        (
            RunInfoKey::Version,
            concat!("rdbd ", env!("CARGO_PKG_VERSION")).to_string(),
        ),
        (RunInfoKey::Board, plan.board_name.clone()),
        (RunInfoKey::Plan, plan.plan.to_toml()),
    ];
    let simulator = plan
        .simulator
        .iter()
        .map(|s| (RunInfoKey::Simulator, s.clone()));
    let mut events = Vec::new();
    for (key, doc) in documents.iter().cloned().chain(simulator) {
        events.extend(Event::try_run_info(plan.run_id, 0, t(), key, &doc)?);
    }
    Ok(events)
}

/// RunStart, the run's `documents` (RunInfo), and a warning Message when the
/// loop is not real-time (so monitors show it too).
fn publish_start(bus: &mut dyn Bus, plan: &LivePlan, documents: &[Event], realtime: &RtStatus) {
    let t = ipc::monotonic_ns;
    let mut start =
        Event::new(EventKind::RunStart, plan.run_id, 0, t()).with_text(&plan.trajectory_name);
    start.aux = u64::from(ipc::IPC_VERSION);
    start.values[0] = DT;
    bus.publish_event(&start);
    for e in documents {
        bus.publish_event(e);
    }
    if !realtime.is_realtime() {
        let mut m = Event::new(EventKind::Message, plan.run_id, 0, t()).with_text(&format!(
            "running without real-time scheduling: {}",
            realtime.problems.join("; ")
        ));
        m.key = ipc::MessageLevel::Warning as u8;
        bus.publish_event(&m);
    }
}

fn publish_end(bus: &mut dyn Bus, run_id: u64, stats: &RunStats, reason: RunEndReason) {
    let mut end = Event::new(
        EventKind::RunEnd,
        run_id,
        // The last cycle's index, so readers can close the run at once.
        stats.executed.saturating_sub(1),
        ipc::monotonic_ns(),
    );
    end.code = reason as u32;
    end.values = [
        stats.truth_distance_mm.unwrap_or(0.0),
        stats.motor_energy_j,
        stats.magnet_energy_j,
        (stats.executed + stats.missed) as f64 * DT,
    ];
    bus.publish_event(&end);
}
