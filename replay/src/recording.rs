//! A recorded run as a replay needs it: every cycle from 0 with the wire
//! values the loop saw, the requests that steered it, and the documents that
//! describe it, checked; the part after any damage or gap cut off, and said.

use daemon::plan::PlanDoc;
use daemon::run::requests::RequestSource;
use ipc::{ControlRequest, Event, EventKind, RunInfoAssembler, RunInfoKey, State};
use runfile::{read_run_until_damage, ReadError};
use std::path::{Path, PathBuf};

/// One recorded request, as the loop applied it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordedRequest {
    /// The cycle it was applied at.
    pub cycle: u64,
    pub request: ControlRequest,
    pub source: RequestSource,
}

/// The run's documents (RunInfo).
#[derive(Debug, Clone, Default)]
pub struct Documents {
    pub trajectory: Option<String>,
    pub config: Option<String>,
    pub robot: Option<String>,
    pub plan: Option<String>,
    pub simulator: Option<String>,
    pub board: Option<String>,
    pub version: Option<String>,
}

/// A recording, ready to replay.
#[derive(Debug)]
pub struct Recording {
    pub path: PathBuf,
    pub run_id: u64,
    /// Cycles 0, 1, 2, … consecutive: those a replay can use.
    pub states: Vec<State>,
    /// rdbd's events of those cycles (ModeChange, Fault, ControlAck, …).
    pub events: Vec<Event>,
    /// The requests that steered the run, in order.
    pub requests: Vec<RecordedRequest>,
    pub documents: Documents,
    pub plan: PlanDoc,
    /// Cycles in the file (the whole of it, before any cut).
    pub cycles_in_file: usize,
    /// Why the replay ends before the recorded run did, if it does.
    pub cut: Option<String>,
}

/// Why a file cannot be replayed. Each says what is wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error(
        "{}: not an rdbd recording: it has no /rdb/state messages and no rdbd events \
         (an MCAP file of rdb-log's has /rdb/state, /rdb/timing and /rdb/events)",
        path.display()
    )]
    NotRdbd { path: PathBuf },
    #[error("{}: the recording has no {what} document (RunInfo `{what}`): {why}", path.display())]
    MissingDocument {
        path: PathBuf,
        what: &'static str,
        why: &'static str,
    },
    #[error("{}: {source}", path.display())]
    Plan {
        path: PathBuf,
        source: daemon::plan::PlanError,
    },
    #[error(
        "{}: the recording starts at cycle {first}: rdb-log attached after the run began, \
         and a replay needs the run from cycle 0",
        path.display()
    )]
    StartsLate { path: PathBuf, first: u64 },
    #[error("{}: the recording has no usable cycle: {why}", path.display())]
    Empty { path: PathBuf, why: String },
    #[error(
        "{}: a recorded {kind} request at cycle {cycle} is not one this build knows \
         (code {code}, source {source_text:?})",
        path.display()
    )]
    BadRequest {
        path: PathBuf,
        kind: &'static str,
        cycle: u64,
        code: u32,
        source_text: String,
    },
}

impl Recording {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Recording, RecordingError> {
        let (run, damage) = read_run_until_damage(path)?;
        if run.states.is_empty() && run.rdbd_events.is_empty() {
            if let Some(d) = damage {
                return Err(RecordingError::Empty {
                    path: path.to_owned(),
                    why: d.to_string(),
                });
            }
            return Err(RecordingError::NotRdbd {
                path: path.to_owned(),
            });
        }
        let documents = documents(&run.rdbd_events, &run.metadata);
        let plan_text = documents
            .plan
            .as_deref()
            .ok_or(RecordingError::MissingDocument {
                path: path.to_owned(),
                what: "plan",
                why: "rdbd before IPC version 2 did not record it",
            })?;
        let plan = PlanDoc::from_toml(plan_text).map_err(|source| RecordingError::Plan {
            path: path.to_owned(),
            source,
        })?;
        let first = run.states.first().map(|s| s.cycle);
        if let Some(first) = first.filter(|&c| c != 0) {
            return Err(RecordingError::StartsLate {
                path: path.to_owned(),
                first,
            });
        }
        let cycles_in_file = run.states.len();
        let (states, mut cut) = consecutive(run.states);
        if let Some(d) = &damage {
            cut.get_or_insert_with(|| d.to_string());
        }
        if states.is_empty() {
            return Err(RecordingError::Empty {
                path: path.to_owned(),
                why: cut.unwrap_or_else(|| "no state messages".into()),
            });
        }
        let last = states.len() as u64 - 1;
        let events: Vec<Event> = run
            .rdbd_events
            .into_iter()
            .filter(|e| e.cycle <= last)
            .collect();
        let requests = requests(path, &events)?;
        let run_id = states[0].run_id;
        Ok(Recording {
            path: path.to_owned(),
            run_id,
            states,
            events,
            requests,
            documents,
            plan,
            cycles_in_file,
            cut,
        })
    }

    /// The recorded run's length, s: its last cycle's run time (for real-time factors).
    pub fn duration_s(&self) -> f64 {
        let last = self.states.last().map_or(0, |s| s.t_run_ns);
        last as f64 * 1e-9
    }
}

/// The leading run of consecutive cycles, and why it ends early if it does.
fn consecutive(states: Vec<State>) -> (Vec<State>, Option<String>) {
    let end = states
        .windows(2)
        .position(|w| w[1].cycle != w[0].cycle + 1)
        .map(|i| i + 1);
    match end {
        None => (states, None),
        Some(n) => {
            let (last, next) = (states[n - 1].cycle, states[n].cycle);
            let why = if next > last {
                format!(
                    "cycles {}..={} are missing from the recording (rdb-log's subscription \
                     lost them): the replay stops after cycle {last}",
                    last + 1,
                    next - 1
                )
            } else {
                format!(
                    "cycle {next} follows cycle {last}: the file holds more than one run; \
                     the replay stops after cycle {last}"
                )
            };
            let mut states = states;
            states.truncate(n);
            (states, Some(why))
        }
    }
}

fn documents(events: &[Event], metadata: &std::collections::BTreeMap<String, String>) -> Documents {
    let mut assembler = RunInfoAssembler::default();
    for e in events {
        assembler.push(e);
    }
    let mut docs: std::collections::BTreeMap<String, String> =
        assembler.documents().into_iter().collect();
    // A finished file also has them in its metadata record.
    for key in RunInfoKey::ALL {
        if let Some(v) = metadata.get(key.name()) {
            docs.entry(key.name().to_string())
                .or_insert_with(|| v.clone());
        }
    }
    let take = |k: RunInfoKey| docs.get(k.name()).cloned();
    Documents {
        trajectory: take(RunInfoKey::Trajectory),
        config: take(RunInfoKey::Config),
        robot: take(RunInfoKey::Robot),
        plan: take(RunInfoKey::Plan),
        simulator: take(RunInfoKey::Simulator),
        board: take(RunInfoKey::Board),
        version: take(RunInfoKey::Version),
    }
}

/// The requests the loop applied, from its ControlAck events.
fn requests(path: &Path, events: &[Event]) -> Result<Vec<RecordedRequest>, RecordingError> {
    events
        .iter()
        .filter(|e| e.kind() == Some(EventKind::ControlAck))
        .map(|e| {
            let bad = || RecordingError::BadRequest {
                path: path.to_owned(),
                kind: "ControlAck",
                cycle: e.cycle,
                code: e.code,
                source_text: e.text().to_string(),
            };
            let source = RequestSource::from_name(e.text()).ok_or_else(bad)?;
            let kind = u8::try_from(e.code).map_err(|_| bad())?;
            let request = ControlRequest {
                id: e.aux,
                value: e.values[0] as f32,
                kind,
                joint: e.values[1] as u8,
                reserved: [0; 2],
            };
            Ok(RecordedRequest {
                cycle: e.cycle,
                request,
                source,
            })
        })
        .collect()
}
