//! One live run, start to end, on its own real-time thread: the bus thread
//! first (while the thread is still an ordinary one), then SCHED_FIFO and the
//! rest of the real-time set-up, the run's start events, the loop, the end
//! event. What `rdbd` runs; the binary only parses flags and prints.
//! `rdbd calibrate` runs the same way with its own decide phase
//! ([`run_live_strategy`]).

use crate::bus::{Bus, BusSummary, NullBus};
use crate::config::Config;
use crate::controller::{Controller, Fault};
use crate::rt::{self, RtStatus};
use crate::run::requests::{LiveOperator, StopSignal};
use crate::run::{self, LoopParams, Strategy};
use crate::setup::OpenBoard;
use crate::stats::RunStats;
use crate::timing::{period_s, MonotonicClock};
use drivers::{Calibration, LinkHealth};
use ipc::{Event, EventKind, RunEndReason, RunInfoKey, ServicePrefix};
use model::{Robot, Trajectory};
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
    /// What the bus did (`None` with `--no-ipc`), its thread's panic included.
    pub bus: Option<BusSummary>,
}

/// rdbd's exit status for a run whose bus thread panicked (and that did not
/// fault): the run happened, but readers (rdb-log, rdb-mon) and rdb/control
/// lost it from the panic on (docs/operating.md, "Safety").
pub const BUS_PANICKED: u8 = 5;

/// rdbd's exit status for a run whose report was printed but could not be
/// written into `--out-dir` (a full disk, a file size limit).
pub const REPORT_NOT_WRITTEN: u8 = 4;

impl LiveOutcome {
    /// rdbd's exit status (docs/operating.md): the run's own outcome first
    /// (1: a fault, or not ended), then what was lost of its record (a
    /// panicked bus thread, then an unwritten report).
    pub fn exit_status(&self, report_written: bool) -> u8 {
        let final_mode = self.stats.final_mode.unwrap_or(ipc::Mode::Idle);
        let bus_panicked = self.bus.as_ref().is_some_and(|b| b.panicked.is_some());
        if self.fault != Fault::None || !crate::controller::is_final(final_mode) {
            1
        } else if bus_panicked {
            BUS_PANICKED
        } else if !report_written {
            REPORT_NOT_WRITTEN
        } else {
            0
        }
    }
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
    let documents = document_events(plan.run_id, &plan_documents(&plan))?;
    spawn_loop_thread(move || {
        let params = LoopParams {
            max_cycles: plan.max_cycles,
            ..LoopParams::new(
                plan.calibration.clone(),
                &plan.robot,
                &plan.config,
                plan.run_id,
            )
        };
        let mut controller = Controller::new(
            &plan.trajectory,
            &plan.config,
            &plan.robot,
            params.period_ns,
        );
        let name = &plan.trajectory_name;
        loop_thread(
            name,
            &documents,
            &params,
            &mut controller,
            board,
            options,
            &stop,
        )
    })
}

/// A live run that decides with `strategy` instead of a trajectory's
/// controller (`rdbd calibrate`): the same real-time thread, bus thread and
/// loop. `name` is its RunStart's text, `documents` its RunInfo.
pub fn run_live_strategy<S: Strategy + Send + 'static>(
    name: &'static str,
    documents: Vec<(RunInfoKey, String)>,
    params: LoopParams,
    mut strategy: S,
    board: OpenBoard,
    options: LiveOptions,
    stop: Arc<StopSignal>,
) -> Result<LiveOutcome, LiveError> {
    let documents = document_events(params.run_id, &documents)?;
    spawn_loop_thread(move || {
        loop_thread(
            name,
            &documents,
            &params,
            &mut strategy,
            board,
            options,
            &stop,
        )
    })
}

/// Runs `run` on the loop thread and waits for it.
fn spawn_loop_thread(
    run: impl FnOnce() -> Result<LiveOutcome, LiveError> + Send + 'static,
) -> Result<LiveOutcome, LiveError> {
    let thread = std::thread::Builder::new()
        .name("rdbd-loop".into())
        .stack_size(8 << 20)
        .spawn(run)
        .map_err(LiveError::Spawn)?;
    thread.join().map_err(|_| LiveError::Panicked)?
}

fn loop_thread<S: Strategy + ?Sized>(
    name: &str,
    documents: &[Event],
    params: &LoopParams,
    strategy: &mut S,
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
    publish_start(bus.as_mut(), params, name, documents, &realtime);

    let mut stats = RunStats::new(params.period_ns);
    let stolen_before = rt::stolen_ns(options.cpu);
    run::run_loop(
        &mut board.plant(),
        &mut MonotonicClock,
        bus.as_mut(),
        &mut LiveOperator::new(stop, control),
        strategy,
        params,
        &mut stats,
    );
    stats.stolen_ns = stolen_before
        .zip(rt::stolen_ns(options.cpu))
        .map(|(before, after)| after.saturating_sub(before));
    let (fault, stopped) = (strategy.fault(), strategy.stopped());
    publish_end(
        bus.as_mut(),
        params.run_id,
        &stats,
        end_reason(fault, stopped),
    );
    let bus = bus_thread.map(|t| {
        let summary = t.finish();
        log_bus_losses(&summary);
        summary
    });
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
        bus,
    })
}

/// What the bus lost, in the log (the report has it too).
fn log_bus_losses(bus: &BusSummary) {
    if let Some(panic) = &bus.panicked {
        tracing::error!(
            %panic,
            "the bus thread panicked: readers and rdb/control lost the run from there"
        );
    }
    if bus.states_dropped > 0 {
        tracing::warn!(
            dropped = bus.states_dropped,
            "states not published: the bus thread fell behind"
        );
    }
    if bus.acks_dropped > 0 {
        tracing::warn!(
            dropped = bus.acks_dropped,
            late = bus.acks_dropped_by.late,
            client_gone = bus.acks_dropped_by.client_gone,
            "answers to rdb/control requests that did not reach their client"
        );
    }
}

/// The `rdbd_version` document of every run.
pub const VERSION: &str = concat!("rdbd ", env!("CARGO_PKG_VERSION"));

/// A run's documents, by key.
fn plan_documents(plan: &LivePlan) -> Vec<(RunInfoKey, String)> {
    let documents = [
        (RunInfoKey::Trajectory, plan.trajectory_name.clone()),
        (RunInfoKey::Config, plan.config_text.clone()),
        (RunInfoKey::Robot, plan.robot.to_toml_string()),
        (RunInfoKey::Version, VERSION.to_string()),
        (RunInfoKey::Board, plan.board_name.clone()),
        (RunInfoKey::Plan, plan.plan.to_toml()),
    ];
    let simulator = plan
        .simulator
        .iter()
        .map(|s| (RunInfoKey::Simulator, s.clone()));
    documents.into_iter().chain(simulator).collect()
}

/// Run `run_id`'s documents as RunInfo events.
fn document_events(
    run_id: u64,
    documents: &[(RunInfoKey, String)],
) -> Result<Vec<Event>, ipc::DocumentTooLarge> {
    let mut events = Vec::new();
    for (key, doc) in documents {
        events.extend(Event::try_run_info(
            run_id,
            0,
            ipc::monotonic_ns(),
            *key,
            doc,
        )?);
    }
    Ok(events)
}

/// A new run's id: the time it starts, ms since the Unix epoch.
pub fn new_run_id() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_millis() as u64)
}

/// RunStart (its text `name`, its period in s), the run's `documents`
/// (RunInfo), and a warning Message when the loop is not real-time (so
/// monitors show it too).
fn publish_start(
    bus: &mut dyn Bus,
    params: &LoopParams,
    name: &str,
    documents: &[Event],
    realtime: &RtStatus,
) {
    let run_id = params.run_id;
    let t = ipc::monotonic_ns;
    bus.publish_event(&run_start_event(run_id, name, params.period_ns, t()));
    for e in documents {
        bus.publish_event(e);
    }
    if !realtime.is_realtime() {
        let mut m = Event::new(EventKind::Message, run_id, 0, t()).with_text(&format!(
            "running without real-time scheduling: {}",
            realtime.problems.join("; ")
        ));
        m.key = ipc::MessageLevel::Warning as u8;
        bus.publish_event(&m);
    }
}

fn publish_end(bus: &mut dyn Bus, run_id: u64, stats: &RunStats, reason: RunEndReason) {
    bus.publish_event(&run_end_event(run_id, stats, reason, ipc::monotonic_ns()));
}

/// A run's RunStart event: its name, the IPC version and its period in s,
/// stamped `t_ns` (a live run's clock; a replay restamps its events).
pub fn run_start_event(run_id: u64, name: &str, period_ns: u64, t_ns: u64) -> Event {
    let mut start = Event::new(EventKind::RunStart, run_id, 0, t_ns).with_text(name);
    start.aux = u64::from(ipc::IPC_VERSION);
    start.values[0] = period_s(period_ns);
    start
}

/// A run's RunEnd event: why it ended, the truth's distance (0 without a
/// simulator), the energies and the run's length in s, at the last cycle's
/// index so readers can close the run at once.
pub fn run_end_event(run_id: u64, stats: &RunStats, reason: RunEndReason, t_ns: u64) -> Event {
    let mut end = Event::new(
        EventKind::RunEnd,
        run_id,
        stats.executed.saturating_sub(1),
        t_ns,
    );
    end.code = reason as u32;
    end.values = [
        stats.truth_distance_mm.unwrap_or(0.0),
        stats.motor_energy_j,
        stats.magnet_energy_j,
        (stats.executed + stats.missed) as f64 * period_s(stats.period_ns),
    ];
    end
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(final_mode: ipc::Mode, fault: Fault, panicked: Option<&str>) -> LiveOutcome {
        let mut stats = RunStats::new(1_000_000);
        stats.final_mode = Some(final_mode);
        LiveOutcome {
            stats,
            health: LinkHealth::default(),
            realtime: RtStatus::default(),
            fault,
            stopped: false,
            bus: Some(BusSummary {
                panicked: panicked.map(String::from),
                ..BusSummary::default()
            }),
        }
    }

    /// Issue 19: a panicked bus thread is an exit status of its own (5),
    /// after the run's own outcome (a fault is 1) and before an unwritten
    /// report (4).
    #[test]
    fn the_exit_status_says_a_fault_then_a_panicked_bus_then_an_unwritten_report() {
        use ipc::Mode::{Done, Fault as Faulted, Running};
        let ok = outcome(Done, Fault::None, None);
        assert_eq!((ok.exit_status(true), ok.exit_status(false)), (0, 4));
        let panicked = outcome(Done, Fault::None, Some("boom"));
        assert_eq!(panicked.exit_status(true), BUS_PANICKED);
        assert_eq!(panicked.exit_status(false), BUS_PANICKED);
        let faulted = outcome(Faulted, Fault::EStop, Some("boom"));
        assert_eq!(faulted.exit_status(false), 1);
        assert_eq!(outcome(Running, Fault::None, None).exit_status(true), 1);
        let no_ipc = LiveOutcome {
            bus: None,
            ..outcome(Done, Fault::None, None)
        };
        assert_eq!(no_ipc.exit_status(true), 0);
    }
}
