//! The receive loop: drains state and events every millisecond on this thread
//! (at once again after a big batch: a fast replay), iceoryx2 ports being
//! `!Send`, and hands them, merged in time order, to a writer thread that
//! owns the [`Recorder`]. The receive side never touches the disk, so a slow
//! disk delays files, not the subscription (whose queue holds 4096 cycles,
//! ≈ 4 s at 1 kHz).
//!
//! Before subscribing, the output directory is checked by reserving space in
//! it ([`SpaceReserve`]), and a thread recovers the `.part` files of rdb-log
//! processes that are gone ([`crate::recover::recover_dead_parts`]). A full
//! disk ends the logger: the file is closed with what fit and
//! [`run_logger`] returns the error.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::Duration;

use ipc::{Event, ServicePrefix, State, SubscribeOptions};

use crate::recorder::{Recorder, RecorderConfig, RunSummary};
use crate::writer::SpaceReserve;

/// More states than this in one drain: poll again without sleeping (a 1 kHz
/// run brings one or two per 1 ms poll; a replay hundreds).
const BUSY_BATCH: usize = 64;

/// What the logger does.
#[derive(Debug, Clone)]
pub struct LogOptions {
    /// Service namespace.
    pub prefix: ServicePrefix,
    /// Run thresholds and output directory.
    pub recorder: RecorderConfig,
    /// Sleep between drains.
    pub poll: Duration,
    /// Exit after the first finished run.
    pub once: bool,
}

/// Totals of a logger session.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogStats {
    /// State samples received.
    pub states: u64,
    /// Events received.
    pub events: u64,
    /// Run files written.
    pub runs: u64,
    /// Cycles lost (gaps in the cycle index), all runs.
    pub lost: u64,
    /// Most samples drained in one poll.
    pub max_batch: usize,
}

/// Errors of the logger; they name the service or file.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// Attaching to the services failed.
    #[error(transparent)]
    Ipc(#[from] ipc::IpcError),
    /// Writing a run failed.
    #[error(transparent)]
    Write(#[from] crate::writer::WriteError),
    /// The writer thread died.
    #[error("rdb-log writer thread panicked")]
    WriterPanicked,
}

/// Lowers the calling thread's priority (nice +9): the receive side must
/// never fall behind (its queue overflows and cycles are lost); the writer
/// and the recovery may (the writer's channel only grows).
fn lower_priority() {
    let low = thread_priority::ThreadPriorityValue::try_from(25u8).expect("25 is a valid priority");
    if let Err(e) = thread_priority::set_current_thread_priority(
        thread_priority::ThreadPriority::Crossplatform(low),
    ) {
        tracing::debug!(error = ?e, "this thread keeps its priority");
    }
}

// States are the common message: boxing them would allocate per cycle.
#[allow(clippy::large_enum_variant)]
enum Input {
    State(State),
    Event(Box<Event>),
    /// Time passes; whether the daemon publishing is stopped (SIGSTOP).
    Tick(u64, bool),
    Shutdown(&'static str),
}

/// Runs until `stop` is set (or, with `once`, a run finished; or the disk
/// is full). Calls `finished` on the writer thread for every run file
/// completed. An output directory that cannot take files is an error at once.
pub fn run_logger(
    opts: LogOptions,
    stop: Arc<AtomicBool>,
    finished: impl FnMut(&RunSummary) + Send + 'static,
) -> Result<LogStats, LogError> {
    let reserve = SpaceReserve::create(&opts.recorder.out_dir)?;
    let recovery = {
        let dir = opts.recorder.out_dir.clone();
        std::thread::Builder::new()
            .name("rdb-log-recover".into())
            .spawn(move || {
                lower_priority();
                crate::recover::recover_dead_parts(&dir);
            })
            .expect("spawning the recovery thread")
    };
    let r = receive(opts, stop, reserve, finished);
    // Joined before the process exits, so no recovery is cut short.
    let _ = recovery.join();
    r
}

fn receive(
    opts: LogOptions,
    stop: Arc<AtomicBool>,
    reserve: SpaceReserve,
    finished: impl FnMut(&RunSummary) + Send + 'static,
) -> Result<LogStats, LogError> {
    let (node, _) = ipc::create_node("rdb-log")?;
    let states = ipc::state_subscriber(&node, &opts.prefix, SubscribeOptions::STATE_LOGGER)?;
    let events = ipc::event_subscriber(&node, &opts.prefix, SubscribeOptions::EVENTS)?;

    let (tx, rx) = mpsc::channel::<Input>();
    let done = Arc::new(AtomicBool::new(false));
    let writer = {
        let done = done.clone();
        let once = opts.once;
        let cfg = opts.recorder.clone();
        std::thread::Builder::new()
            .name("rdb-log-writer".into())
            .spawn(move || {
                // The scheduler prefers receiving when a fast replay keeps
                // both busy on a small machine.
                lower_priority();
                writer_thread(
                    Recorder::with_reserve(cfg, reserve),
                    rx,
                    done,
                    once,
                    finished,
                )
            })
            .expect("spawning the writer thread")
    };

    let mut stats = LogStats::default();
    let mut batch_s: Vec<State> = Vec::with_capacity(2048);
    let mut batch_e: Vec<Event> = Vec::with_capacity(256);
    let mut last_tick = 0u64;
    let mut err = None;
    // A failed send means the writer thread is gone (it panicked): stop, the join reports it.
    'poll: while !stop.load(Ordering::SeqCst) && !done.load(Ordering::SeqCst) {
        batch_s.clear();
        batch_e.clear();
        if let Err(e) = states.drain(|s| batch_s.push(*s)) {
            err = Some(e);
            break;
        }
        if let Err(e) = events.drain(|e| batch_e.push(*e)) {
            err = Some(e);
            break;
        }
        stats.states += batch_s.len() as u64;
        stats.events += batch_e.len() as u64;
        stats.max_batch = stats.max_batch.max(batch_s.len() + batch_e.len());
        // Merge by time: a RunEnd sent after the run's last state is handled after it.
        let (mut i, mut j) = (0, 0);
        while i < batch_s.len() || j < batch_e.len() {
            let take_state =
                j >= batch_e.len() || (i < batch_s.len() && batch_s[i].t_ns <= batch_e[j].t_ns);
            let msg = if take_state {
                i += 1;
                Input::State(batch_s[i - 1])
            } else {
                j += 1;
                Input::Event(Box::new(batch_e[j - 1]))
            };
            if tx.send(msg).is_err() {
                break 'poll;
            }
        }
        let now = ipc::monotonic_ns();
        if now.saturating_sub(last_tick) >= 50_000_000 {
            last_tick = now;
            // Only a stopped rdbd's run goes on through a silence however
            // long; a running one that publishes nothing is wedged.
            let stopped =
                matches!(ipc::prefix_owner(&opts.prefix), Ok(Some(pid)) if process_stopped(pid));
            if tx.send(Input::Tick(now, stopped)).is_err() {
                break;
            }
        }
        // A big batch means a fast publisher (a replay at many times real
        // time): drain again at once, before the queue overflows.
        if batch_s.len() < BUSY_BATCH {
            std::thread::sleep(opts.poll);
        }
    }
    let _ = tx.send(Input::Shutdown(if stop.load(Ordering::SeqCst) {
        "logger stopped (signal)"
    } else {
        "logger stopped"
    }));
    drop(tx);
    let (runs, lost, werr) = writer.join().map_err(|_| LogError::WriterPanicked)?;
    stats.runs = runs;
    stats.lost = lost;
    if let Some(e) = err {
        return Err(e.into());
    }
    if let Some(e) = werr {
        return Err(e.into());
    }
    Ok(stats)
}

/// Whether process `pid` is stopped by a signal or a tracer (state `T`
/// or `t` in `/proc/<pid>/stat`): it will go on when continued. A process
/// that is gone, or a system without `/proc`, is not stopped.
pub fn process_stopped(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    // `pid (comm) S …`: comm may hold spaces and parentheses.
    let state = stat
        .rsplit_once(')')
        .and_then(|(_, rest)| rest.split_whitespace().next());
    matches!(state, Some("T" | "t"))
}

fn writer_thread(
    mut rec: Recorder,
    rx: mpsc::Receiver<Input>,
    done: Arc<AtomicBool>,
    once: bool,
    mut finished: impl FnMut(&RunSummary),
) -> (u64, u64, Option<crate::writer::WriteError>) {
    let mut runs = 0;
    let mut error = None;
    for input in rx {
        let now = ipc::monotonic_ns();
        let r = match input {
            Input::State(s) => rec.on_state(&s, now),
            Input::Event(e) => rec.on_event(&e, now),
            Input::Tick(t, stopped) => {
                rec.set_publisher_stopped(stopped);
                rec.on_tick(t)
            }
            Input::Shutdown(reason) => {
                let r = rec.shutdown(reason);
                for s in rec.take_finished() {
                    runs += 1;
                    finished(&s);
                }
                if let Err(e) = r {
                    error = Some(e);
                }
                break;
            }
        };
        for s in rec.take_finished() {
            runs += 1;
            finished(&s);
            if once {
                done.store(true, Ordering::SeqCst);
            }
        }
        if let Err(e) = r {
            if e.is_disk_full() {
                // The caller reports it, once; nothing more can be written.
                error = Some(e);
                done.store(true, Ordering::SeqCst);
                break;
            }
            // Once per run (the recorder drops the run): the logger goes on with the next.
            tracing::error!(error = %e, "run file failed; recording goes on with the next run");
            error.get_or_insert(e);
        }
    }
    (runs, rec.total_lost, error)
}
