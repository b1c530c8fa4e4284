//! Reading run files back: for replay, tests and the CSV export.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use ipc::State;
use serde::de::{MapAccess, Visitor};
use serde_json::Value;

use crate::schema::{self, EventMessage, Message, StateMessage, TimingMessage};
use crate::writer::RUN_METADATA;

/// Errors reading a run file; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// The file does not even start like an MCAP file.
    #[error("{path}: not a readable MCAP file: it does not start with the MCAP magic bytes")]
    NotMcap {
        /// File.
        path: PathBuf,
    },
    /// Not a valid (finished) MCAP file.
    #[error("{path}: not a readable MCAP file: {source}")]
    Mcap {
        /// File.
        path: PathBuf,
        /// mcap's error.
        source: mcap::McapError,
    },
    /// Writing the CSV file failed.
    #[error("{path}: {source}")]
    Csv {
        /// File.
        path: PathBuf,
        /// csv's error (I/O).
        source: csv::Error,
    },
    /// The file was written by an rdbd of another shared-memory contract
    /// version: its messages have other fields.
    #[error(
        "{path}: recorded with IPC version {found}; this build reads version {expected} \
         (the State layout changed between them: replay it with the rdbd that recorded it)"
    )]
    IpcVersion {
        /// File.
        path: PathBuf,
        /// The version the file says.
        found: u64,
        /// This build's `ipc::IPC_VERSION`.
        expected: u32,
    },
    /// A message is not the JSON its schema says.
    #[error("{path}: message {index} on {topic}: {detail}")]
    Message {
        /// File.
        path: PathBuf,
        /// Topic.
        topic: String,
        /// Index of the message in the file.
        index: usize,
        /// What was wrong.
        detail: String,
    },
}

/// A run read back.
#[derive(Debug, Default)]
pub struct RecordedRun {
    /// rdbd's events (not rdb-log's Gap events) decoded, in file order.
    pub rdbd_events: Vec<ipc::Event>,
    /// rdb-log's own Gap events: cycles its subscription missed.
    pub gaps: Vec<ipc::Event>,
    /// The `rdb_run` metadata record (trajectory, config, robot, rdbd_version, counts…).
    pub metadata: BTreeMap<String, String>,
    /// Every recorded cycle in file order, timing merged in.
    pub states: Vec<State>,
    /// Events as JSON objects (see the `rdb.Event` schema).
    pub events: Vec<Value>,
    /// MCAP `sequence` of each state message (the cycle index, truncated to u32).
    pub state_sequences: Vec<u32>,
}

/// Reads a finished run file.
pub fn read_run(path: &Path) -> Result<RecordedRun, ReadError> {
    let (run, damage) = read_run_until_damage(path)?;
    match damage {
        None => Ok(run),
        Some(d) => Err(ReadError::Mcap {
            path: path.to_owned(),
            source: d.source,
        }),
    }
}

/// Where a damaged run file stops being readable.
#[derive(Debug)]
pub struct Damage {
    /// Messages read before it.
    pub messages_read: usize,
    /// The last cycle read before it, if any.
    pub last_cycle: Option<u64>,
    /// What the MCAP reader found.
    pub source: mcap::McapError,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.last_cycle {
            Some(c) => write!(
                f,
                "the file is damaged after cycle {c} ({} messages read): {}",
                self.messages_read, self.source
            ),
            None => write!(
                f,
                "the file is damaged before its first state ({} messages read): {}",
                self.messages_read, self.source
            ),
        }
    }
}

/// Reads a run file as far as it is readable: a file cut short (rdb-log
/// killed, a full disk) yields what came before the damage, and where it
/// stopped. The metadata record is written last, so a cut file has none;
/// its run documents are still in the RunInfo events. An error only for a
/// file that cannot be read at all or is not MCAP, or a message that does
/// not decode.
pub fn read_run_until_damage(path: &Path) -> Result<(RecordedRun, Option<Damage>), ReadError> {
    let buf = files::read(path, files::RECORDING).map_err(|source| ReadError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mc = |source| ReadError::Mcap {
        path: path.to_owned(),
        source,
    };
    if !buf.starts_with(mcap::MAGIC) {
        return Err(ReadError::NotMcap {
            path: path.to_owned(),
        });
    }
    let mut run = RecordedRun::default();
    // A cut file has no summary (or an unreadable one): its metadata is lost.
    if let Ok(Some(summary)) = mcap::read::Summary::read(&buf) {
        for idx in &summary.metadata_indexes {
            if idx.name == RUN_METADATA {
                let m = mcap::read::metadata(&buf, idx).map_err(mc)?;
                run.metadata = m.metadata;
            }
        }
    }
    let version_error = |found: u64| ReadError::IpcVersion {
        path: path.to_owned(),
        found,
        expected: ipc::IPC_VERSION,
    };
    if let Some(v) = run.metadata.get("ipc_version") {
        match v.parse::<u64>() {
            Ok(found) if found == u64::from(ipc::IPC_VERSION) => {}
            Ok(found) => return Err(version_error(found)),
            Err(_) => return Err(version_error(0)),
        }
    }
    let mut by_cycle: HashMap<u64, usize> = HashMap::new();
    let mut damage = None;
    for (index, msg) in mcap::MessageStream::new(&buf).map_err(mc)?.enumerate() {
        let msg = match msg {
            Ok(m) => m,
            Err(source) => {
                damage = Some(Damage {
                    messages_read: index,
                    last_cycle: run.states.last().map(|s| s.cycle),
                    source,
                });
                break;
            }
        };
        let bad = |detail: String| ReadError::Message {
            path: path.to_owned(),
            topic: msg.channel.topic.clone(),
            index,
            detail,
        };
        match msg.channel.topic.as_str() {
            StateMessage::TOPIC => {
                let m: StateMessage =
                    schema::from_json(&msg.data).map_err(|e| bad(e.to_string()))?;
                let s = State::from(&m);
                by_cycle.insert(s.cycle, run.states.len());
                run.states.push(s);
                run.state_sequences.push(msg.sequence);
            }
            TimingMessage::TOPIC => {
                let m: TimingMessage =
                    schema::from_json(&msg.data).map_err(|e| bad(e.to_string()))?;
                if let Some(&i) = by_cycle.get(&m.cycle) {
                    run.states[i].timing = (&m).into();
                }
            }
            EventMessage::TOPIC => {
                let m: EventMessage =
                    schema::from_json(&msg.data).map_err(|e| bad(e.to_string()))?;
                let e = ipc::Event::from(&m);
                // A cut file has no metadata: its RunStart says the version.
                if e.kind() == Some(ipc::EventKind::RunStart)
                    && e.aux != u64::from(ipc::IPC_VERSION)
                {
                    return Err(version_error(e.aux));
                }
                match m.source {
                    schema::Source::Rdbd => run.rdbd_events.push(e),
                    schema::Source::RdbLog => run.gaps.push(e),
                }
                let v = serde_json::from_slice(&msg.data).map_err(|e| bad(e.to_string()))?;
                run.events.push(v);
            }
            _ => {}
        }
    }
    Ok((run, damage))
}

/// The fields of one JSON object in written order, arrays flattened into
/// `name_0..name_n`.
struct FlatFields;

impl<'de> Visitor<'de> for FlatFields {
    type Value = Vec<(String, Value)>;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON object")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let mut out = Vec::new();
        while let Some((name, value)) = map.next_entry::<String, Value>()? {
            match value {
                Value::Array(items) => {
                    for (i, x) in items.into_iter().enumerate() {
                        out.push((format!("{name}_{i}"), x));
                    }
                }
                v => out.push((name, v)),
            }
        }
        Ok(out)
    }
}

fn flat_fields<M: Message>(msg: &M) -> Vec<(String, Value)> {
    let mut json = Vec::new();
    let flat = schema::write_json(msg, &mut json).and_then(|()| {
        serde::Deserializer::deserialize_map(
            &mut serde_json::Deserializer::from_slice(&json),
            FlatFields,
        )
    });
    // Our own messages always encode to objects.
    flat.expect("a message encodes as a JSON object")
}

/// The columns of one cycle: the `/rdb/state` message's fields, then the
/// `/rdb/timing` fields it does not have. Built from the messages' JSON so
/// the CSV follows the MCAP layout.
fn csv_fields(s: &State) -> Vec<(String, Value)> {
    let mut fields = flat_fields(&StateMessage::from(s));
    let timing = flat_fields(&TimingMessage::from(s));
    let extra: Vec<_> = timing
        .into_iter()
        .filter(|(name, _)| fields.iter().all(|(n, _)| n != name))
        .collect();
    fields.extend(extra);
    fields
}

/// A CSV cell: numbers as JSON writes them, `null` (non-finite) as `NaN`,
/// booleans 0/1, strings as they are.
fn csv_cell(v: &Value) -> String {
    match v {
        Value::Null => "NaN".into(),
        Value::Bool(b) => if *b { "1" } else { "0" }.into(),
        Value::String(s) => s.clone(),
        v => v.to_string(),
    }
}

/// The CSV header: state fields (arrays as `name_0..`), then timing.
pub fn csv_columns() -> Vec<String> {
    csv_fields(&State::default())
        .into_iter()
        .map(|(name, _)| name)
        .collect()
}

/// Writes one row per recorded cycle with named columns ([`csv_columns`]);
/// non-finite numbers as `NaN`, booleans as 0/1. Returns the number of rows.
pub fn export_csv(mcap_path: &Path, csv_path: &Path) -> Result<usize, ReadError> {
    let run = read_run(mcap_path)?;
    let err = |source| ReadError::Csv {
        path: csv_path.to_owned(),
        source,
    };
    let mut w = csv::Writer::from_path(csv_path).map_err(err)?;
    w.write_record(csv_columns()).map_err(err)?;
    for s in &run.states {
        let row = csv_fields(s);
        w.write_record(row.iter().map(|(_, v)| csv_cell(v)))
            .map_err(err)?;
    }
    w.flush().map_err(|source| ReadError::Io {
        path: csv_path.to_owned(),
        source,
    })?;
    Ok(run.states.len())
}
