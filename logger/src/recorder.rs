//! Splits the stream into runs and writes each into its own file.
//!
//! Rules (docs/ipc.md, "rdb-log"):
//! * A fresh `RunStart` (younger than `stale`) opens a new file.
//! * A state of another run id or a cycle index that went backwards closes
//!   the current file and opens a new one. States with run id 0 (no run
//!   loaded) are not recorded.
//! * A state more than `gap` after the previous one of its run (the daemon
//!   stalled: SIGSTOP, a hypervisor pause) stays in the run's file; the
//!   silence is written as a `Gap` event with no cycle missing.
//! * `RunEnd` closes the file once its last cycle is written (or after
//!   `end_grace`); later states of that run are ignored.
//! * No state for `stale` closes the file (daemon gone, or alive but no
//!   longer publishing: a wedged loop, a lost RunEnd), unless the daemon is
//!   known to be stopped ([`Recorder::set_publisher_stopped`]: SIGSTOP): a
//!   stalled run is still one run.
//! * Each cycle-index gap is counted and written as a `Gap` event.
//! * A chunk not full after [`CHUNK_MAX_AGE_NS`] is flushed on a tick.
//! * A failed write abandons the file (it stays a `.part`, readable up to
//!   its last chunk) and the rest of its run: one error, not one per cycle.
//!   A full disk closes the file with what fit (end reason `disk full`),
//!   and the recorder records nothing more.
//!
//! Time comes in from the caller (`now_ns`, host CLOCK_MONOTONIC), so tests
//! step it.

use std::collections::BTreeMap;
use std::path::PathBuf;

use ipc::{
    Event, EventKind, GapTracker, Observation, RunEndReason, RunInfoAssembler, RunInfoKey, State,
};

use crate::writer::{
    sanitize, utc_stamp, FileOptions, RunFile, SpaceReserve, WriteError, CHUNK_MAX_AGE_NS,
};
use contract::Source;

/// Thresholds of the run rules.
#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// Directory of the run files.
    pub out_dir: PathBuf,
    /// A state this long after the previous one is a silence of the
    /// daemon, recorded as a `Gap` event, ns.
    pub gap_ns: u64,
    /// No state for this long ends the run (daemon gone), ns.
    pub stale_ns: u64,
    /// After RunEnd, wait this long for the run's last states, ns.
    pub end_grace_ns: u64,
}

impl RecorderConfig {
    /// 1 s gap, 2 s stale, 200 ms grace.
    pub fn new(out_dir: PathBuf) -> Self {
        RecorderConfig {
            out_dir,
            gap_ns: 1_000_000_000,
            stale_ns: 2_000_000_000,
            end_grace_ns: 200_000_000,
        }
    }
}

/// A finished run file.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// The file.
    pub path: PathBuf,
    /// Run id.
    pub run_id: u64,
    /// Cycles recorded.
    pub states: u64,
    /// Cycles missing (sum of gaps).
    pub lost: u64,
    /// Number of gaps.
    pub gaps: u64,
    /// Why the file was opened.
    pub start_reason: &'static str,
    /// Why it was closed.
    pub end_reason: &'static str,
}

struct Current {
    file: RunFile,
    run_id: u64,
    tracker: GapTracker,
    info: RunInfoAssembler,
    trajectory: Option<String>,
    start_reason: &'static str,
    opened_wall_ns: u64,
    last_rx_ns: u64,
    /// The last tick that found the daemon stopped, ns: its silence counts
    /// toward `stale` only from when it was continued.
    stopped_seen_ns: u64,
    last_t_ns: Option<u64>,
    first_cycle: Option<u64>,
    last_state: Option<State>,
    pending_end: Option<(u64, u64, Event)>, // (end cycle, deadline ns, event)
    events_seen: Option<u32>,
    events_lost: u64,
    /// Silences of the daemon longer than `gap_ns`, and the longest, ns.
    silences: u64,
    longest_silence_ns: u64,
    /// Logged that the daemon is quiet but alive (once per silence).
    told_quiet: bool,
    /// When the first bytes of the chunk being filled came, ns.
    chunk_since: Option<u64>,
}

impl Current {
    /// Notes when the chunk being filled got its first bytes.
    fn track_chunk(&mut self, now_ns: u64) {
        self.chunk_since = match self.file.pending_bytes() {
            0 => None,
            _ => self.chunk_since.or(Some(now_ns)),
        };
    }
}

/// The run splitter and writer. Feed it states, events and ticks.
pub struct Recorder {
    cfg: RecorderConfig,
    reserve: Option<SpaceReserve>,
    /// The disk filled up: nothing more is recorded.
    halted: bool,
    cur: Option<Current>,
    ended_run: Option<u64>,
    /// Info of runs seen from event history but not (yet) recording.
    pending_info: BTreeMap<u64, (Option<String>, RunInfoAssembler)>,
    finished: Vec<RunSummary>,
    /// The daemon that publishes is stopped (SIGSTOP): no state for
    /// `stale` does not end its run.
    publisher_stopped: bool,
    /// Total cycles lost across runs.
    pub total_lost: u64,
}

impl Recorder {
    /// A recorder writing into `cfg.out_dir`, without a space reserve (a
    /// full disk leaves the file a `.part`).
    pub fn new(cfg: RecorderConfig) -> Self {
        Self::build(cfg, None)
    }

    /// A recorder that closes its file on a full disk into the space
    /// `reserve` holds.
    pub fn with_reserve(cfg: RecorderConfig, reserve: SpaceReserve) -> Self {
        Self::build(cfg, Some(reserve))
    }

    fn build(cfg: RecorderConfig, reserve: Option<SpaceReserve>) -> Self {
        Recorder {
            cfg,
            reserve,
            halted: false,
            cur: None,
            ended_run: None,
            pending_info: BTreeMap::new(),
            finished: Vec::new(),
            publisher_stopped: false,
            total_lost: 0,
        }
    }

    /// Whether the daemon that publishes is stopped (SIGSTOP: it will go
    /// on when continued): while it is, no state for `stale` keeps the
    /// run's file open, and the silence becomes a `Gap` event when states
    /// return. A running daemon that publishes nothing for `stale` (a
    /// wedged loop, a lost RunEnd) ends the file as a gone one does.
    pub fn set_publisher_stopped(&mut self, stopped: bool) {
        self.publisher_stopped = stopped;
    }

    /// Runs finished since the last call.
    pub fn take_finished(&mut self) -> Vec<RunSummary> {
        std::mem::take(&mut self.finished)
    }

    /// True while a file is open.
    pub fn recording(&self) -> bool {
        self.cur.is_some()
    }

    fn open(&mut self, run_id: u64, reason: &'static str, now_ns: u64) -> Result<(), WriteError> {
        let stem = format!(".run_{run_id}_{}", std::process::id());
        let opts = FileOptions {
            reserve: self.reserve.clone(),
            ..FileOptions::default()
        };
        let file = match RunFile::create_with(&self.cfg.out_dir, &stem, opts) {
            Ok(f) => f,
            Err(e) => {
                // One error for the run, not one per state.
                self.ended_run = Some(run_id);
                return Err(e);
            }
        };
        let (trajectory, info) = self.pending_info.remove(&run_id).unwrap_or_default();
        tracing::info!(run_id, reason, "recording run");
        self.pending_info.clear();
        self.cur = Some(Current {
            file,
            run_id,
            tracker: GapTracker::default(),
            info,
            trajectory,
            start_reason: reason,
            opened_wall_ns: ipc::wall_ns(),
            last_rx_ns: now_ns,
            stopped_seen_ns: 0,
            last_t_ns: None,
            first_cycle: None,
            last_state: None,
            pending_end: None,
            events_seen: None,
            events_lost: 0,
            silences: 0,
            longest_silence_ns: 0,
            told_quiet: false,
            chunk_since: None,
        });
        Ok(())
    }

    /// After a failed write: a full disk closes the file with what fit and
    /// halts the recorder; any other error abandons the file (a `.part` for
    /// the next start to recover) and ignores the rest of its run. Returns
    /// the error to report, once.
    fn failed(&mut self, e: WriteError) -> WriteError {
        if !e.is_disk_full() {
            // Not finished (its writer may be broken): the `.part` stays.
            if let Some(c) = self.cur.take() {
                self.ended_run = Some(c.run_id);
            }
            return e;
        }
        self.halted = true;
        let dir = self.cfg.out_dir.clone();
        let Some(part) = self.cur.as_ref().map(|c| c.file.part_path().to_owned()) else {
            return match e {
                WriteError::DiskFull { .. } => e,
                _ => WriteError::DiskFull {
                    dir,
                    path: None,
                    finished: false,
                },
            };
        };
        match self.close("disk full") {
            Ok(()) => WriteError::DiskFull {
                dir,
                path: self.finished.last().map(|s| s.path.clone()),
                finished: true,
            },
            Err(_) => WriteError::DiskFull {
                dir,
                path: Some(part),
                finished: false,
            },
        }
    }

    fn close(&mut self, reason: &'static str) -> Result<(), WriteError> {
        let Some(c) = self.cur.take() else {
            return Ok(());
        };
        let mut md = BTreeMap::new();
        for (k, v) in c.info.documents() {
            md.insert(k, v);
        }
        if let Some(t) = &c.trajectory {
            md.entry("trajectory".to_owned())
                .or_insert_with(|| t.clone());
        }
        md.insert("run_id".into(), c.run_id.to_string());
        md.insert("ipc_version".into(), ipc::IPC_VERSION.to_string());
        md.insert("rdb_log_version".into(), env!("CARGO_PKG_VERSION").into());
        md.insert("start_reason".into(), c.start_reason.into());
        md.insert("end_reason".into(), reason.into());
        md.insert("states".into(), c.file.states.to_string());
        md.insert("lost_cycles".into(), c.tracker.lost.to_string());
        md.insert("gaps".into(), c.tracker.gaps.to_string());
        md.insert("events_lost".into(), c.events_lost.to_string());
        md.insert("silences".into(), c.silences.to_string());
        md.insert(
            "longest_silence_ms".into(),
            (c.longest_silence_ns / 1_000_000).to_string(),
        );
        if let Some(f) = c.first_cycle {
            md.insert("first_cycle".into(), f.to_string());
        }
        if let Some(s) = &c.last_state {
            md.insert("last_cycle".into(), s.cycle.to_string());
            md.insert("daemon_missed_ticks".into(), s.missed_ticks.to_string());
            md.insert("board_samples_lost".into(), s.samples_lost.to_string());
        }
        if let Some((_, _, e)) = &c.pending_end {
            let r = RunEndReason::from_u32(e.code)
                .map(|r| format!("{r:?}"))
                .unwrap_or(e.code.to_string());
            md.insert("run_end_reason".into(), r);
        }
        let traj = c
            .trajectory
            .clone()
            .or_else(|| md.get("trajectory").cloned())
            .map(|t| sanitize(&t))
            .unwrap_or_else(|| "run".into());
        let stem = format!("{}_{}_{}", utc_stamp(c.opened_wall_ns), traj, c.run_id);
        let summary = RunSummary {
            path: PathBuf::new(),
            run_id: c.run_id,
            states: c.file.states,
            lost: c.tracker.lost,
            gaps: c.tracker.gaps,
            start_reason: c.start_reason,
            end_reason: reason,
        };
        self.total_lost += c.tracker.lost;
        let path = c.file.finish(md, &stem)?;
        tracing::info!(
            run_id = c.run_id,
            path = %path.display(),
            end_reason = reason,
            start_reason = c.start_reason,
            states = summary.states,
            lost = summary.lost,
            gaps = summary.gaps,
            events_lost = c.events_lost,
            "run file finished"
        );
        self.finished.push(RunSummary { path, ..summary });
        Ok(())
    }

    /// One state sample, received at `now_ns`.
    pub fn on_state(&mut self, s: &State, now_ns: u64) -> Result<(), WriteError> {
        if self.halted {
            return Ok(());
        }
        let r = self.state(s, now_ns);
        r.map_err(|e| self.failed(e))
    }

    fn state(&mut self, s: &State, now_ns: u64) -> Result<(), WriteError> {
        if s.run_id == 0 || self.ended_run == Some(s.run_id) {
            return Ok(());
        }
        let reopen = match &self.cur {
            None => Some("state"),
            Some(c) if c.run_id != s.run_id => Some("new run id"),
            Some(c) => match c.tracker.last() {
                Some((_, last)) if s.cycle < last => Some("cycle index reset"),
                _ => None,
            },
        };
        if let Some(reason) = reopen {
            if self.cur.is_some() {
                self.close(reason)?;
            }
            self.open(s.run_id, reason, now_ns)?;
        }
        let c = self.cur.as_mut().expect("open");
        c.last_rx_ns = now_ns;
        c.told_quiet = false;
        if let Some(t) = c.last_t_ns.filter(|&t| s.t_ns > t + self.cfg.gap_ns) {
            let silence = s.t_ns - t;
            c.silences += 1;
            c.longest_silence_ns = c.longest_silence_ns.max(silence);
            let ms = silence / 1_000_000;
            tracing::warn!(
                run_id = s.run_id,
                cycle = s.cycle,
                silence_ms = ms,
                "no state for more than 1 s (the daemon stalled); the run goes on in its file"
            );
            let mut g = Event::new(EventKind::Gap, s.run_id, s.cycle, s.t_ns)
                .with_text("rdb-log: no state for a while (the daemon stalled); no cycle missing");
            g.aux = s.cycle;
            g.values = [s.cycle as f64, 0.0, ms as f64, 0.0];
            c.file.write_event(&g, Source::RdbLog)?;
        }
        match c.tracker.observe(s.run_id, s.cycle) {
            Observation::Duplicate => return Ok(()),
            Observation::Gap { first, count } => {
                tracing::warn!(
                    run_id = s.run_id,
                    first_missing = first,
                    count,
                    "cycles missing from the state subscription"
                );
                let mut g = Event::new(EventKind::Gap, s.run_id, s.cycle, s.t_ns)
                    .with_text("rdb-log: cycles missing from its subscription");
                g.aux = first;
                g.code = count.min(u32::MAX as u64) as u32;
                g.values[0] = first as f64;
                g.values[1] = count as f64;
                c.file.write_event(&g, Source::RdbLog)?;
            }
            Observation::NewRun | Observation::Next => {}
        }
        c.first_cycle.get_or_insert(s.cycle);
        c.last_t_ns = Some(s.t_ns);
        c.file.write_state(s)?;
        c.track_chunk(now_ns);
        c.last_state = Some(*s);
        if let Some((end_cycle, _, _)) = c.pending_end {
            if s.cycle >= end_cycle {
                self.end_run("RunEnd")?;
            }
        }
        Ok(())
    }

    fn end_run(&mut self, reason: &'static str) -> Result<(), WriteError> {
        if let Some(c) = &self.cur {
            self.ended_run = Some(c.run_id);
        }
        self.close(reason)
    }

    /// One event, received at `now_ns`.
    pub fn on_event(&mut self, e: &Event, now_ns: u64) -> Result<(), WriteError> {
        if self.halted {
            return Ok(());
        }
        let r = self.event(e, now_ns);
        r.map_err(|e| self.failed(e))
    }

    fn event(&mut self, e: &Event, now_ns: u64) -> Result<(), WriteError> {
        let fresh = now_ns.saturating_sub(e.t_ns) < self.cfg.stale_ns;
        let kind = e.kind();
        let current = self.cur.as_ref().map(|c| c.run_id);
        if kind == Some(EventKind::RunStart) && fresh && current != Some(e.run_id) && e.run_id != 0
        {
            self.close("next RunStart")?;
            if self.ended_run == Some(e.run_id) {
                self.ended_run = None;
            }
            self.open(e.run_id, "RunStart", now_ns)?;
        }
        let Some(c) = self
            .cur
            .as_mut()
            .filter(|c| c.run_id == e.run_id || e.run_id == 0)
        else {
            // Not recording this run: keep its description in case its states come.
            if e.run_id != 0 && self.ended_run != Some(e.run_id) {
                let p = self.pending_info.entry(e.run_id).or_default();
                match kind {
                    Some(EventKind::RunStart) => p.0 = Some(e.text().to_owned()),
                    Some(EventKind::RunInfo) => p.1.push(e),
                    _ => {}
                }
            }
            return Ok(());
        };
        // The event sequence is per publisher: count what we missed.
        if let Some(prev) = c.events_seen {
            if e.seq > prev.wrapping_add(1) && e.seq > prev {
                let missing = (e.seq - prev - 1) as u64;
                c.events_lost += missing;
                tracing::warn!(
                    run_id = c.run_id,
                    after_seq = prev,
                    count = missing,
                    "events missing from the event subscription"
                );
            }
        }
        c.events_seen = Some(e.seq);
        match kind {
            Some(EventKind::RunStart) => c.trajectory = Some(e.text().to_owned()),
            Some(EventKind::RunInfo) => {
                c.info.push(e);
                if e.key == RunInfoKey::Trajectory as u8 && c.trajectory.is_none() {
                    c.trajectory = Some(e.text().to_owned());
                }
            }
            _ => {}
        }
        c.file.write_event(e, Source::Rdbd)?;
        c.track_chunk(now_ns);
        if kind == Some(EventKind::RunEnd) {
            let done = c.last_state.map(|s| s.cycle >= e.cycle).unwrap_or(false);
            c.pending_end = Some((e.cycle, now_ns + self.cfg.end_grace_ns, *e));
            if done {
                self.end_run("RunEnd")?;
            }
        }
        Ok(())
    }

    /// Time passes: flushes a chunk older than [`CHUNK_MAX_AGE_NS`]; closes
    /// a run whose RunEnd grace expired or whose daemon went quiet.
    pub fn on_tick(&mut self, now_ns: u64) -> Result<(), WriteError> {
        if self.halted {
            return Ok(());
        }
        let r = self.tick(now_ns);
        r.map_err(|e| self.failed(e))
    }

    fn tick(&mut self, now_ns: u64) -> Result<(), WriteError> {
        let Some(c) = &mut self.cur else {
            return Ok(());
        };
        if c.chunk_since
            .is_some_and(|t| now_ns.saturating_sub(t) >= CHUNK_MAX_AGE_NS)
        {
            c.file.flush()?;
            c.track_chunk(now_ns);
        }
        if let Some((_, deadline, _)) = c.pending_end {
            if now_ns >= deadline {
                return self.end_run("RunEnd");
            }
        }
        if self.publisher_stopped {
            c.stopped_seen_ns = now_ns;
        }
        if now_ns.saturating_sub(c.last_rx_ns) >= self.cfg.stale_ns {
            let quiet_since = c.last_rx_ns.max(c.stopped_seen_ns);
            if now_ns.saturating_sub(quiet_since) >= self.cfg.stale_ns {
                return self.close("stale: no state for 2 s");
            }
            if self.publisher_stopped && !c.told_quiet {
                c.told_quiet = true;
                tracing::warn!(
                    run_id = c.run_id,
                    "no state for 2 s, but the daemon is stopped (SIGSTOP): the run's file stays open"
                );
            }
        }
        Ok(())
    }

    /// Closes the current run (Ctrl-C, SIGTERM, end of input).
    pub fn shutdown(&mut self, reason: &'static str) -> Result<(), WriteError> {
        if self.halted {
            return Ok(());
        }
        let r = self.close(reason);
        r.map_err(|e| self.failed(e))
    }
}
