//! rdb-runfile: reading rdb-log's run files back (one MCAP file per run),
//! for replay, the tests, the fuzz targets, recovery and the CSV export.
//!
//! Every length is bounded by the file (and [`RECORD_LIMIT_FLOOR`] a
//! record) and every chunk's CRC is checked, so a damaged file is an error
//! that names the damage, never a panic or an unbounded allocation.
//!
//! Depends on rdb-contract (the messages), rdb-ipc (the State payload) and
//! the mcap crate; not on rdb-log, so that the replay (and so rdbd) reads
//! recordings without linking the recorder. rdb-log's writer takes the file
//! format's names from here ([`RUN_METADATA`]).

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use ipc::State;
use mcap::read::ChannelAccumulator;
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::McapResult;
use serde::de::{MapAccess, Visitor};
use serde_json::Value;

use contract::{EventMessage, Message, StateMessage, TimingMessage};

/// Name of the metadata record that describes a run.
pub const RUN_METADATA: &str = "rdb_run";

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
    /// The file is damaged (a CRC that does not match, a length beyond the
    /// file, cut short).
    #[error("{}: {damage}", path.display())]
    Damaged {
        /// File.
        path: PathBuf,
        /// Where, and what the reader found.
        damage: Damage,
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
        "{path}: recorded with IPC version {found}; this build reads version 2 up to version \
         {expected} (the State layout changed between them: replay it with the rdbd that \
         recorded it)"
    )]
    IpcVersion {
        /// File.
        path: PathBuf,
        /// The version the file says.
        found: u64,
        /// This build's `ipc::IPC_VERSION`.
        expected: u32,
    },
    /// The CSV to write is the run file itself (`./run.mcap`, a symlink
    /// to it): writing it would destroy the recording.
    #[error(
        "--csv {}: is the run file being exported ({}); writing the CSV over it would destroy \
         the recording: give another --csv",
        csv.display(),
        run.display()
    )]
    CsvIsInput {
        /// The CSV path given.
        csv: PathBuf,
        /// The run file.
        run: PathBuf,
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

impl ReadError {
    /// Whether the file's bytes are wrong (not MCAP, damaged records or
    /// chunks), as opposed to the file not being readable now (an I/O
    /// error, permissions, larger than [`files::RECORDING`]): only a
    /// damaged file is worth setting aside for good.
    pub fn is_damage(&self) -> bool {
        match self {
            ReadError::NotMcap { .. }
            | ReadError::Mcap { .. }
            | ReadError::Damaged { .. }
            | ReadError::Message { .. } => true,
            ReadError::Io { .. }
            | ReadError::Csv { .. }
            | ReadError::IpcVersion { .. }
            | ReadError::CsvIsInput { .. } => false,
        }
    }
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

/// Reads a finished run file: any damage is an error.
pub fn read_run(path: &Path) -> Result<RecordedRun, ReadError> {
    let (run, damage) = read_run_until_damage(path)?;
    match damage {
        None => Ok(run),
        Some(damage) => Err(ReadError::Damaged {
            path: path.to_owned(),
            damage,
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
        }?;
        if is_checksum_error(&self.source) {
            f.write_str(" (its bytes were altered after they were written)")?;
        }
        Ok(())
    }
}

/// Whether `e` is a CRC that does not match its bytes.
pub fn is_checksum_error(e: &mcap::McapError) -> bool {
    use mcap::McapError as E;
    matches!(
        e,
        E::BadChunkCrc { .. } | E::BadDataCrc { .. } | E::BadSummaryCrc { .. }
    )
}

/// Reads the whole file at `path`. Every reader of run files opens them here.
pub fn read_file(path: &Path) -> Result<Vec<u8>, ReadError> {
    files::read(path, files::RECORDING).map_err(|source| ReadError::Io {
        path: path.to_owned(),
        source,
    })
}

/// A record can be no larger than this, or the file, whichever is larger:
/// rdb-log's chunks hold rdb-log's `CHUNK_SIZE` bytes plus one message,
/// so a larger length is damage, not something to allocate.
pub const RECORD_LIMIT_FLOOR: usize = 16 << 20;

/// The records of an MCAP file that a reader of run files uses.
#[derive(Debug)]
pub enum Item {
    /// The header record: the library that wrote the file (`rdb-log 0.1.0`).
    Header {
        /// Its `library` field.
        library: String,
    },
    /// A message, linked to its channel.
    Message(mcap::Message<'static>),
    /// A metadata record.
    Metadata(mcap::records::Metadata),
}

/// The records of an MCAP file's bytes in file order, every length checked
/// against the file and every CRC against its bytes: a chunk's before any
/// of its messages is yielded, the data and summary sections' at their end.
///
/// A damaged chunk (bad CRC, data that does not decompress or parse) is one
/// error, and reading goes on with the record after it; damage to the
/// records between chunks (a length, the magic, a section CRC, the file
/// cut short) is the last item.
pub struct Records<'a> {
    /// The whole file.
    buf: &'a [u8],
    /// The bytes of `buf` not yet handed to `outer`.
    unread: &'a [u8],
    /// Where the next record between chunks starts in `buf`.
    offset: usize,
    /// The records between chunks; chunks whole.
    outer: LinearReader,
    /// The records of the chunk being read, and its bytes.
    chunk: Option<(LinearReader, &'a [u8])>,
    channels: ChannelAccumulator<'static>,
    done: bool,
}

impl<'a> Records<'a> {
    /// Reads `buf`, the bytes of an MCAP file.
    pub fn new(buf: &'a [u8]) -> Self {
        let outer = LinearReader::new_with_options(
            reader_options(buf)
                .with_emit_chunks(true)
                .with_validate_data_section_crc(true)
                .with_validate_summary_section_crc(true),
        );
        Records {
            buf,
            unread: buf,
            offset: mcap::MAGIC.len(),
            outer,
            chunk: None,
            channels: ChannelAccumulator::default(),
            done: false,
        }
    }

    /// Where the last whole record between chunks ends in the file: where a
    /// file cut short stopped being readable.
    pub fn whole_until(&self) -> usize {
        self.offset.min(self.buf.len())
    }

    /// The next record of the chunk being read, if one is.
    fn next_in_chunk(&mut self) -> Option<McapResult<Item>> {
        loop {
            let (reader, bytes) = self.chunk.as_mut()?;
            let event = match reader.next_event() {
                None => {
                    self.chunk = None;
                    return None;
                }
                Some(Err(e)) => {
                    self.chunk = None;
                    return Some(Err(e));
                }
                Some(Ok(event)) => event,
            };
            match event {
                LinearReadEvent::ReadRequest(need) => feed(reader, bytes, need),
                LinearReadEvent::Record { opcode, data } => {
                    match link(&mut self.channels, opcode, data) {
                        Ok(None) => {}
                        Ok(Some(item)) => return Some(Ok(item)),
                        Err(e) => {
                            self.chunk = None;
                            return Some(Err(e));
                        }
                    }
                }
            }
        }
    }

    fn next_outer(&mut self) -> Option<McapResult<Item>> {
        loop {
            let event = match self.outer.next_event() {
                Some(Ok(event)) => event,
                // Past damage between chunks nothing can be told apart.
                Some(Err(e)) => {
                    self.done = true;
                    return Some(Err(unfinished_is_cut(e)));
                }
                None => {
                    self.done = true;
                    return None;
                }
            };
            let (opcode, data) = match event {
                LinearReadEvent::ReadRequest(need) => {
                    feed(&mut self.outer, &mut self.unread, need);
                    continue;
                }
                LinearReadEvent::Record { opcode, data } => (opcode, data),
            };
            let start = self.offset;
            self.offset += RECORD_HEAD + data.len();
            if opcode == mcap::records::op::CHUNK {
                if let Err(e) = records_fit_in_chunk(data) {
                    // A damaged chunk: said, and read on after it.
                    return Some(Err(e));
                }
                // Whole and checked before its first record (a chunk
                // that declares CRC 0 has none to check).
                let reader = LinearReader::new_with_options(
                    reader_options(self.buf)
                        .with_skip_start_magic(true)
                        .with_skip_end_magic(true)
                        .with_prevalidate_chunk_crcs(true),
                );
                self.chunk = Some((reader, &self.buf[start..self.offset]));
                match self.next_in_chunk() {
                    None => continue,
                    item => return item,
                }
            }
            match link(&mut self.channels, opcode, data) {
                Ok(None) => {}
                Ok(Some(item)) => return Some(Ok(item)),
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            }
        }
    }
}

impl Iterator for Records<'_> {
    type Item = McapResult<Item>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        match self.next_in_chunk() {
            Some(item) => Some(item),
            None => self.next_outer(),
        }
    }
}

/// mcap's reader takes an uncompressed chunk's records on trust: one that
/// runs past the chunk's records length underflows its count of what is
/// left (a panic with overflow checks, found by `make fuzz`; a count that
/// wraps without). So each record of an uncompressed chunk must fit in what
/// is left of the chunk's records before mcap reads them. `data` is the
/// chunk record's body: start and end time, uncompressed size (u64 each),
/// CRC (u32), compression (u32 length and bytes), records length (u64),
/// records. A header too short to hold that is left to mcap to report.
fn records_fit_in_chunk(data: &[u8]) -> McapResult<()> {
    let u64_at = |at: usize| {
        data.get(at..at.checked_add(8)?)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
    };
    let Some(name) = data.get(28..32) else {
        return Ok(());
    };
    if name != [0; 4] {
        // Compressed: mcap counts the compressed bytes it feeds itself.
        return Ok(());
    }
    let at = 32;
    let Some(records_len) = u64_at(at) else {
        return Ok(());
    };
    let records = &data[at + 8..];
    let (mut rest, mut pos) = (records_len, 0usize);
    while rest > 0 {
        let Some(len) = records.get(pos + 1..pos + 9) else {
            return if rest < 9 {
                Err(mcap::McapError::UnexpectedEoc)
            } else {
                Ok(())
            };
        };
        let len = u64::from_le_bytes(len.try_into().expect("8 bytes"));
        if rest < 9 || len > rest - 9 {
            return Err(mcap::McapError::UnexpectedEoc);
        }
        rest -= 9 + len;
        pos = pos.saturating_add(9).saturating_add(len as usize);
    }
    Ok(())
}

/// A chunk record whose length is still the writer's placeholder (all
/// ones) is the chunk rdb-log was writing when it stopped: the file is cut
/// there.
fn unfinished_is_cut(e: mcap::McapError) -> mcap::McapError {
    match e {
        mcap::McapError::RecordTooLarge {
            opcode: mcap::records::op::CHUNK,
            len: u64::MAX,
        } => mcap::McapError::UnexpectedEof,
        e => e,
    }
}

/// Hands `reader` the `need` bytes it asks for from `rest` (fewer at the
/// end: the reader then knows the file ends).
fn feed(reader: &mut LinearReader, rest: &mut &[u8], need: usize) {
    let n = need.min(rest.len());
    reader.insert(n).copy_from_slice(&rest[..n]);
    reader.notify_read(n);
    *rest = &rest[n..];
}

/// An MCAP record's opcode and length.
const RECORD_HEAD: usize = 9;

/// The limits every reader of `buf` keeps.
fn reader_options(buf: &[u8]) -> LinearReaderOptions {
    LinearReaderOptions::default().with_record_length_limit(buf.len().max(RECORD_LIMIT_FLOOR))
}

/// The record `opcode`/`data` as an [`Item`], channels and schemas linked.
fn link(
    channels: &mut ChannelAccumulator<'static>,
    opcode: u8,
    data: &[u8],
) -> McapResult<Option<Item>> {
    Ok(match mcap::parse_record(opcode, data)? {
        Record::Header(h) => Some(Item::Header { library: h.library }),
        Record::Schema { header, data } => {
            channels.add_schema_from_slice(header, &data)?;
            None
        }
        Record::Channel(c) => {
            channels.add_channel(c)?;
            None
        }
        Record::Message { header, data } => {
            let channel =
                channels
                    .get(header.channel_id)
                    .ok_or(mcap::McapError::UnknownChannel(
                        header.sequence,
                        header.channel_id,
                    ))?;
            Some(Item::Message(mcap::Message {
                channel,
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: Cow::Owned(data.into_owned()),
            }))
        }
        Record::Metadata(m) => Some(Item::Metadata(m)),
        _ => None,
    })
}

/// Reads a run file as far as it is readable: a file cut short (rdb-log
/// killed, a full disk) or damaged (a CRC that does not match, a length
/// beyond the file) yields what came before the damage, and where it
/// stopped. The metadata record is written last, so a cut file has none;
/// its run documents are still in the RunInfo events. An error only for a
/// file that cannot be read at all or is not MCAP, or a message that does
/// not decode.
pub fn read_run_until_damage(path: &Path) -> Result<(RecordedRun, Option<Damage>), ReadError> {
    read_run_from_bytes(path, &read_file(path)?)
}

/// [`read_run_until_damage`] on the bytes of the file `path`.
pub fn read_run_from_bytes(
    path: &Path,
    buf: &[u8],
) -> Result<(RecordedRun, Option<Damage>), ReadError> {
    if !buf.starts_with(mcap::MAGIC) {
        return Err(ReadError::NotMcap {
            path: path.to_owned(),
        });
    }
    let version_error = |found: u64| ReadError::IpcVersion {
        path: path.to_owned(),
        found,
        expected: ipc::IPC_VERSION,
    };
    let mut run = RecordedRun::default();
    let mut by_cycle: HashMap<u64, usize> = HashMap::new();
    let mut damage = None;
    // A message of another build may not decode: its metadata, written
    // last, then says so better.
    let mut undecodable = None;
    let mut index = 0;
    for item in Records::new(buf) {
        let msg = match item {
            Ok(Item::Message(m)) => m,
            Ok(Item::Metadata(m)) => {
                if m.name == RUN_METADATA {
                    run.metadata = m.metadata;
                }
                continue;
            }
            Ok(Item::Header { .. }) => continue,
            Err(source) => {
                damage = Some(Damage {
                    messages_read: index,
                    last_cycle: run.states.last().map(|s| s.cycle),
                    source,
                });
                break;
            }
        };
        index += 1;
        if undecodable.is_some() {
            continue;
        }
        match take_message(&mut run, &mut by_cycle, &msg) {
            Ok(()) => {}
            Err(Bad::Version(found)) => return Err(version_error(found)),
            Err(Bad::Message(detail)) => {
                undecodable = Some(ReadError::Message {
                    path: path.to_owned(),
                    topic: msg.channel.topic.clone(),
                    index: index - 1,
                    detail,
                })
            }
        }
    }
    if let Some(v) = run.metadata.get("ipc_version") {
        match v.parse::<u64>() {
            Ok(found) if readable_ipc_version(found) => {}
            Ok(found) => return Err(version_error(found)),
            Err(_) => return Err(version_error(0)),
        }
    }
    match undecodable {
        Some(e) => Err(e),
        None => Ok((run, damage)),
    }
}

/// The oldest IPC version whose recordings read: v3 only appended State
/// fields (the control latency), which a v2 recording's messages lack and
/// read as not known (NaN, 0), so v2 recordings read and replay unchanged.
pub const OLDEST_READABLE_IPC_VERSION: u32 = 2;

/// Whether a recording of IPC version `found` reads with this build.
pub fn readable_ipc_version(found: u64) -> bool {
    (u64::from(OLDEST_READABLE_IPC_VERSION)..=u64::from(ipc::IPC_VERSION)).contains(&found)
}

/// Why a message cannot be taken.
enum Bad {
    /// Recorded by rdbd of this IPC version.
    Version(u64),
    /// Not the JSON its schema says: what is wrong.
    Message(String),
}

/// Adds `msg` to `run`.
fn take_message(
    run: &mut RecordedRun,
    by_cycle: &mut HashMap<u64, usize>,
    msg: &mcap::Message<'_>,
) -> Result<(), Bad> {
    let bad = |e: &dyn std::fmt::Display| Bad::Message(e.to_string());
    match msg.channel.topic.as_str() {
        StateMessage::TOPIC => {
            let m: StateMessage = contract::from_json(&msg.data).map_err(|e| bad(&e))?;
            let s = State::from(&m);
            by_cycle.insert(s.cycle, run.states.len());
            run.states.push(s);
            run.state_sequences.push(msg.sequence);
        }
        TimingMessage::TOPIC => {
            let m: TimingMessage = contract::from_json(&msg.data).map_err(|e| bad(&e))?;
            if let Some(&i) = by_cycle.get(&m.cycle) {
                run.states[i].timing = (&m).into();
            }
        }
        EventMessage::TOPIC => {
            let m: EventMessage = contract::from_json(&msg.data).map_err(|e| bad(&e))?;
            let e = ipc::Event::from(&m);
            // A cut file has no metadata: its RunStart says the version.
            if e.kind() == Some(ipc::EventKind::RunStart) && !readable_ipc_version(e.aux) {
                return Err(Bad::Version(e.aux));
            }
            match m.source {
                contract::Source::Rdbd => run.rdbd_events.push(e),
                contract::Source::RdbLog => run.gaps.push(e),
            }
            let v = serde_json::from_slice(&msg.data).map_err(|e| bad(&e))?;
            run.events.push(v);
        }
        _ => {}
    }
    Ok(())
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
    let flat = contract::write_json(msg, &mut json).and_then(|()| {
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
/// Refuses a `csv_path` that is `mcap_path` itself.
pub fn export_csv(mcap_path: &Path, csv_path: &Path) -> Result<usize, ReadError> {
    if files::same_file(mcap_path, csv_path) {
        return Err(ReadError::CsvIsInput {
            csv: csv_path.to_owned(),
            run: mcap_path.to_owned(),
        });
    }
    let run = read_run(mcap_path)?;
    let mut failed = None;
    // Through a temporary file and a rename, so a full disk leaves an
    // existing CSV as it was (/dev/stdout is written in place).
    files::write_atomically(csv_path, |out| {
        let mut w = csv::Writer::from_writer(out);
        let rows = std::iter::once(csv_columns()).chain(
            run.states
                .iter()
                .map(|s| csv_fields(s).iter().map(|(_, v)| csv_cell(v)).collect()),
        );
        for row in rows {
            w.write_record(row).map_err(|e| {
                let io = std::io::Error::other(e.to_string());
                failed = Some(e);
                io
            })?;
        }
        w.flush()
    })
    .map_err(|source| match failed.take() {
        Some(source) => ReadError::Csv {
            path: csv_path.to_owned(),
            source,
        },
        None => ReadError::Io {
            path: csv_path.to_owned(),
            source,
        },
    })?;
    Ok(run.states.len())
}
