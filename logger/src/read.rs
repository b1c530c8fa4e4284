//! Reading run files back: for replay, tests and the CSV export.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

use ipc::State;
use serde_json::Value;

use crate::schema::{self, Visitor};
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
    /// Not a valid (finished) MCAP file.
    #[error("{path}: not a readable MCAP file: {source}")]
    Mcap {
        /// File.
        path: PathBuf,
        /// mcap's error.
        source: mcap::McapError,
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
    let buf = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mc = |source| ReadError::Mcap {
        path: path.to_owned(),
        source,
    };
    let mut run = RecordedRun::default();
    if let Some(summary) = mcap::read::Summary::read(&buf).map_err(mc)? {
        for idx in &summary.metadata_indexes {
            if idx.name == RUN_METADATA {
                let m = mcap::read::metadata(&buf, idx).map_err(mc)?;
                run.metadata = m.metadata;
            }
        }
    }
    let mut by_cycle: HashMap<u64, usize> = HashMap::new();
    for (index, msg) in mcap::MessageStream::new(&buf).map_err(mc)?.enumerate() {
        let msg = msg.map_err(mc)?;
        let bad = |detail: String| ReadError::Message {
            path: path.to_owned(),
            topic: msg.channel.topic.clone(),
            index,
            detail,
        };
        let v: Value = serde_json::from_slice(&msg.data).map_err(|e| bad(e.to_string()))?;
        match msg.channel.topic.as_str() {
            schema::STATE_TOPIC => {
                let s = schema::state_from_json(&v).map_err(|e| bad(e.to_string()))?;
                by_cycle.insert(s.cycle, run.states.len());
                run.states.push(s);
                run.state_sequences.push(msg.sequence);
            }
            schema::TIMING_TOPIC => {
                let cycle = v
                    .get("cycle")
                    .and_then(Value::as_u64)
                    .ok_or_else(|| bad("no cycle".into()))?;
                if let Some(&i) = by_cycle.get(&cycle) {
                    schema::timing_into(&v, &mut run.states[i]).map_err(|e| bad(e.to_string()))?;
                }
            }
            schema::EVENTS_TOPIC => run.events.push(v),
            _ => {}
        }
    }
    Ok(run)
}

struct CsvHeader<'a>(&'a mut Vec<String>);

impl Visitor for CsvHeader<'_> {
    fn uint(&mut self, n: &'static str, _: u64) {
        self.0.push(n.into());
    }
    fn int(&mut self, n: &'static str, _: i64) {
        self.0.push(n.into());
    }
    fn num(&mut self, n: &'static str, _: f64) {
        self.0.push(n.into());
    }
    fn boolean(&mut self, n: &'static str, _: bool) {
        self.0.push(n.into());
    }
    fn str(&mut self, n: &'static str, _: &str) {
        self.0.push(n.into());
    }
    fn uints(&mut self, n: &'static str, v: &[u64]) {
        (0..v.len()).for_each(|i| self.0.push(format!("{n}_{i}")));
    }
    fn ints(&mut self, n: &'static str, v: &[i64]) {
        (0..v.len()).for_each(|i| self.0.push(format!("{n}_{i}")));
    }
    fn nums(&mut self, n: &'static str, v: &[f64]) {
        (0..v.len()).for_each(|i| self.0.push(format!("{n}_{i}")));
    }
}

struct CsvRow<'a> {
    out: &'a mut Vec<u8>,
    first: bool,
}

impl CsvRow<'_> {
    fn sep(&mut self) {
        if !self.first {
            self.out.push(b',');
        }
        self.first = false;
    }
    fn f(&mut self, v: f64) {
        self.sep();
        if v.is_finite() {
            let _ = write!(self.out, "{v}");
        } else {
            self.out.extend_from_slice(b"NaN");
        }
    }
}

impl Visitor for CsvRow<'_> {
    fn uint(&mut self, _: &'static str, v: u64) {
        self.sep();
        let _ = write!(self.out, "{v}");
    }
    fn int(&mut self, _: &'static str, v: i64) {
        self.sep();
        let _ = write!(self.out, "{v}");
    }
    fn num(&mut self, _: &'static str, v: f64) {
        self.f(v);
    }
    fn boolean(&mut self, _: &'static str, v: bool) {
        self.sep();
        self.out.push(if v { b'1' } else { b'0' });
    }
    fn str(&mut self, _: &'static str, v: &str) {
        self.sep();
        self.out.extend_from_slice(v.as_bytes());
    }
    fn uints(&mut self, n: &'static str, v: &[u64]) {
        v.iter().for_each(|x| self.uint(n, *x));
    }
    fn ints(&mut self, n: &'static str, v: &[i64]) {
        v.iter().for_each(|x| self.int(n, *x));
    }
    fn nums(&mut self, _: &'static str, v: &[f64]) {
        v.iter().for_each(|x| self.f(*x));
    }
}

/// The timing columns added after the state columns.
fn visit_timing_extra(s: &State, v: &mut impl Visitor) {
    v.uint("wake_latency_ns", s.timing.wake_latency_ns);
    v.uint("read_ns", s.timing.read_ns);
    v.uint("update_ns", s.timing.update_ns);
    v.uint("write_ns", s.timing.write_ns);
    v.uint("publish_ns", s.timing.publish_ns);
}

/// The CSV header: state fields (arrays as `name_0..`), then timing.
pub fn csv_columns() -> Vec<String> {
    let mut cols = Vec::new();
    let s = State::default();
    schema::visit_state(&s, &mut CsvHeader(&mut cols));
    visit_timing_extra(&s, &mut CsvHeader(&mut cols));
    cols
}

/// Writes one row per recorded cycle with named columns ([`csv_columns`]);
/// non-finite numbers as `NaN`, booleans as 0/1. Returns the number of rows.
pub fn export_csv(mcap_path: &Path, csv_path: &Path) -> Result<usize, ReadError> {
    let run = read_run(mcap_path)?;
    let io = |source| ReadError::Io {
        path: csv_path.to_owned(),
        source,
    };
    let file = std::fs::File::create(csv_path).map_err(io)?;
    let mut w = std::io::BufWriter::new(file);
    writeln!(w, "{}", csv_columns().join(",")).map_err(io)?;
    let mut line = Vec::with_capacity(1024);
    for s in &run.states {
        line.clear();
        let mut row = CsvRow {
            out: &mut line,
            first: true,
        };
        schema::visit_state(s, &mut row);
        visit_timing_extra(s, &mut row);
        line.push(b'\n');
        w.write_all(&line).map_err(io)?;
    }
    w.flush().map_err(io)?;
    Ok(run.states.len())
}
