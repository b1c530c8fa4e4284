//! Finishing the `.run_<id>_<pid>.mcap.part` files that rdb-log leaves when
//! it is killed, crashes, or cannot close a file on a full disk.
//!
//! A `.part` holds complete chunks up to the one being filled (the writer
//! flushes at chunk boundaries), then nothing or a cut chunk. [`recover`]
//! copies every complete message, byte for byte, into a finished MCAP file
//! and writes the `rdb_run` metadata record from what the messages say: the
//! run's documents (RunInfo events), the counts, and where the `.part`
//! stopped (`recovered_from`, `recovered_stopped_at`). [`recover_dead_parts`]
//! does that at every start for the files of processes that are gone.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use ipc::{EventKind, RunEndReason, RunInfoAssembler, State};

use crate::read::{read_file, Damage, Item, ReadError, Records};
use crate::writer::{
    move_to_free_name, move_to_free_name_with, reserve_name, sanitize, utc_stamp, RUN_METADATA,
};
use contract::{EventMessage, Message, Source, StateMessage};

/// The run id and the writer's pid in a `.part` file's name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PartName {
    /// Run id.
    pub run_id: u64,
    /// The rdb-log process that wrote it.
    pub pid: u32,
}

/// Parses `.run_<run_id>_<pid>.mcap.part`.
pub fn parse_part_name(file_name: &str) -> Option<PartName> {
    let rest = file_name
        .strip_prefix(".run_")?
        .strip_suffix(".mcap.part")?;
    let (run_id, pid) = rest.rsplit_once('_')?;
    Some(PartName {
        run_id: run_id.parse().ok()?,
        pid: pid.parse().ok()?,
    })
}

/// Whether process `pid` exists (in this PID namespace). Without `/proc`
/// nothing can be told: every process counts as alive, so no file of a
/// running rdb-log is touched.
pub fn process_alive(pid: u32) -> bool {
    let proc = Path::new("/proc");
    !proc.join("self").exists() || proc.join(pid.to_string()).exists()
}

/// Errors recovering a file; each names it.
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// The file cannot be read, or is not MCAP.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The process that writes it is alive.
    #[error(
        "{}: process {pid} is alive: it may still be writing this file (recover it once that \
         process has stopped; if {pid} is not an rdb-log, recover a copy under another name)",
        path.display()
    )]
    InUse {
        /// File.
        path: PathBuf,
        /// The pid in its name.
        pid: u32,
    },
    /// Not named as an unfinished run file: a finished recording (whose
    /// recovery would rewrite it and remove it) or something else.
    #[error(
        "{}: not an unfinished run file (rdb-log's `.run_<id>_<pid>.mcap.part`): a finished \
         recording needs no recovery, and recover removes the file it finishes; to recover a \
         copy of one (to skip a damaged chunk), name the copy `.run_<id>_<pid>.mcap.part`",
        path.display()
    )]
    NotPart {
        /// File.
        path: PathBuf,
    },
    /// The output exists already.
    #[error("--out {}: exists; not overwritten", path.display())]
    Exists {
        /// The output.
        path: PathBuf,
    },
    /// Writing the output failed (or removing the `.part`).
    #[error("{}: {source}", path.display())]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{}: MCAP: {source}", path.display())]
    Mcap {
        /// The output.
        path: PathBuf,
        /// mcap's error.
        source: mcap::McapError,
    },
}

/// What [`recover`] did.
#[derive(Debug, Clone)]
pub struct Recovered {
    /// The finished file; None when the `.part` held no complete message.
    pub out: Option<PathBuf>,
    /// Messages copied.
    pub messages: usize,
    /// State messages (cycles) among them.
    pub states: u64,
    /// The last cycle copied.
    pub last_cycle: Option<u64>,
    /// Where the `.part` stopped being readable (the `recovered_stopped_at` text).
    pub stopped_at: String,
    /// Where the `.part` was set aside, kept whole, because it is damaged
    /// beyond a cut end (what could be read is in `out`).
    pub set_aside: Option<PathBuf>,
}

/// How to recover.
#[derive(Debug, Clone, Default)]
pub struct RecoverOptions {
    /// The output; default: `<stamp>_<trajectory>_<run_id>.mcap` beside the
    /// `.part` (the name a finished run gets).
    pub out: Option<PathBuf>,
    /// Keep the `.part` (default: removed once the output is on disk; one
    /// that held no complete message is kept whatever this says).
    pub keep_part: bool,
}

/// What the messages say about the run, gathered while copying.
#[derive(Default)]
struct RunFacts {
    info: RunInfoAssembler,
    trajectory: Option<String>,
    ipc_version: Option<u64>,
    run_id: Option<u64>,
    run_end: Option<u32>,
    first_state: Option<State>,
    last_state_json: Vec<u8>,
    states: u64,
    gaps: u64,
    lost: u64,
    /// Silences of the daemon (rdb-log's Gap events with no cycle missing),
    /// and the longest, ms: as the live file counts them.
    silences: u64,
    longest_silence_ms: u64,
    first_log_time: Option<u64>,
    /// The header's `library` (`rdb-log 0.1.0`).
    library: Option<String>,
    /// The `.part`'s own `rdb_run` record (killed between finishing and renaming).
    own_metadata: Option<BTreeMap<String, String>>,
}

impl RunFacts {
    fn state(&mut self, data: &[u8], log_time: u64) {
        self.states += 1;
        if self.first_state.is_none() {
            if let Ok(m) = contract::from_json::<StateMessage>(data) {
                self.first_state = Some(State::from(&m));
                // When the run file was opened, near enough (events may come from history).
                self.first_log_time = Some(log_time);
            }
        }
        self.last_state_json.clear();
        self.last_state_json.extend_from_slice(data);
    }

    fn event(&mut self, data: &[u8]) {
        // Another build's event that does not decode only costs its facts.
        let Ok(m) = contract::from_json::<EventMessage>(data) else {
            return;
        };
        let e = ipc::Event::from(&m);
        self.run_id.get_or_insert(e.run_id);
        match (m.source, e.kind()) {
            // The recorder writes a silence with no cycle missing (code 0,
            // its length in ms in values[2]), a subscription gap with its count.
            (Source::RdbLog, Some(EventKind::Gap)) if e.code == 0 => {
                self.silences += 1;
                let ms = e.values[2];
                if ms.is_finite() && ms > 0.0 {
                    self.longest_silence_ms = self.longest_silence_ms.max(ms as u64);
                }
            }
            (Source::RdbLog, Some(EventKind::Gap)) => {
                self.gaps += 1;
                self.lost += u64::from(e.code);
            }
            (Source::Rdbd, Some(EventKind::RunStart)) => {
                self.trajectory = Some(e.text().to_owned());
                self.ipc_version = Some(e.aux);
            }
            (Source::Rdbd, Some(EventKind::RunInfo)) => self.info.push(&e),
            (Source::Rdbd, Some(EventKind::RunEnd)) => self.run_end = Some(e.code),
            _ => {}
        }
    }

    fn last_state(&self) -> Option<State> {
        let m = contract::from_json::<StateMessage>(&self.last_state_json).ok()?;
        Some(State::from(&m))
    }
}

/// Writes a finished MCAP file from the readable part of `part`: every
/// complete message, byte for byte, and the `rdb_run` metadata record.
/// Refuses a file whose name does not end in `.part` ([`is_part_name`]).
/// Does not check who wrote `part` (see [`process_alive`]).
pub fn recover(part: &Path, opts: &RecoverOptions) -> Result<Recovered, RecoverError> {
    // What it is first (a FIFO, missing), as every reader says it.
    files::check(part, files::RECORDING).map_err(|source| ReadError::Io {
        path: part.to_owned(),
        source,
    })?;
    let name = part.file_name().and_then(|n| n.to_str()).unwrap_or("");
    if !is_part_name(name) {
        return Err(RecoverError::NotPart {
            path: part.to_owned(),
        });
    }
    recover_as(part, name, opts)
}

/// Whether `file_name` is that of an unfinished run file: rdb-log's
/// `.run_<id>_<pid>.mcap.part`, or a copy of one under another `.part`
/// name. A finished run file (`.mcap`) is not: the recovery of one would
/// rewrite it and remove the original.
pub fn is_part_name(file_name: &str) -> bool {
    file_name.ends_with(".part")
}

/// [`recover`], the metadata naming the `.part` `name`.
fn recover_as(part: &Path, name: &str, opts: &RecoverOptions) -> Result<Recovered, RecoverError> {
    let buf = read_file(part)?;
    recover_bytes(part, &buf, name, opts)
}

/// [`recover`] from the bytes of the `.part` `part`.
pub fn recover_bytes(
    part: &Path,
    buf: &[u8],
    name: &str,
    opts: &RecoverOptions,
) -> Result<Recovered, RecoverError> {
    if !buf.starts_with(mcap::MAGIC) {
        return Err(ReadError::NotMcap {
            path: part.to_owned(),
        }
        .into());
    }
    if let Some(out) = &opts.out {
        if out.exists() {
            return Err(RecoverError::Exists { path: out.clone() });
        }
    }
    let dir = match &opts.out {
        Some(out) => out.parent().unwrap_or(Path::new(".")).to_owned(),
        None => part.parent().unwrap_or(Path::new(".")).to_owned(),
    };
    let tmp = dir.join(temp_name(std::process::id(), part));
    let io = |source| RecoverError::Io {
        path: tmp.clone(),
        source,
    };
    let file = File::create(&tmp).map_err(io)?;
    let written = recover_into(buf, name, BufWriter::with_capacity(1 << 16, file))
        .map_err(|source| RecoverError::Mcap {
            path: tmp.clone(),
            source,
        })
        .and_then(|r| {
            let Some(sink) = r.sink else {
                return Ok((r.result, r.damaged, None));
            };
            sink.into_inner()
                .map_err(|e| io(e.into_error()))?
                .sync_all()
                .map_err(io)?;
            let out = match &opts.out {
                Some(out) => move_to(&tmp, out).map(|()| out.clone())?,
                None => {
                    move_to_free_name(&tmp, &dir, &r.stem).map_err(|source| RecoverError::Io {
                        path: dir.join(format!("{}.mcap", r.stem)),
                        source,
                    })?
                }
            };
            Ok((r.result, r.damaged, Some(out)))
        });
    let (mut result, damaged, out) = match written {
        Ok(w) => w,
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
    };
    if out.is_none() {
        let _ = std::fs::remove_file(&tmp);
    }
    // A `.part` damaged beyond its cut end is kept whole: something after
    // the damage may still be of use to someone with other tools. One that
    // gave nothing is kept too: only a finished file on disk replaces it
    // (a start removes those of its dead processes itself).
    match (damaged, opts.keep_part, &out) {
        (_, true, _) => {}
        (false, false, Some(_)) => remove(part)?,
        (false, false, None) => {}
        (true, false, _) => result.set_aside = Some(set_aside(part)?),
    }
    result.out = out;
    Ok(result)
}

/// A recovery written into a sink (see [`recover_into`]).
pub struct Recovery<W: Write> {
    /// What was recovered (`out` and `set_aside` are for [`recover`] to fill).
    pub result: Recovered,
    /// Damage beyond a cut end: the `.part` is worth keeping.
    pub damaged: bool,
    /// The name a finished run file of this run gets, without `.mcap`.
    pub stem: String,
    /// The sink, holding the finished MCAP file; None when the `.part`
    /// held no complete message (nothing was written that is of use).
    pub sink: Option<W>,
}

/// What recovery does without files: the readable messages of the bytes
/// of the `.part` `name`, byte for byte, written into `sink` as a finished
/// MCAP file with the `rdb_run` metadata record. Errors are the sink's;
/// damage in `buf` is in the result.
pub fn recover_into<W: Write + Seek>(
    buf: &[u8],
    name: &str,
    sink: W,
) -> Result<Recovery<W>, mcap::McapError> {
    let Copied {
        writer: mut w,
        facts,
        messages,
        damage,
        damaged,
    } = copy_messages(buf, sink)?;
    let last = facts.last_state();
    let stopped_at = match &damage {
        None => "the end of the file (nothing was cut)".into(),
        Some(d) if messages > d.messages_read => format!(
            "{d}; the damaged part skipped, read on to cycle {}",
            last.map_or(0, |s| s.cycle)
        ),
        Some(d) => d.to_string(),
    };
    let result = Recovered {
        out: None,
        messages,
        states: facts.states,
        last_cycle: last.map(|s| s.cycle),
        stopped_at,
        set_aside: None,
    };
    if messages == 0 {
        return Ok(Recovery {
            result,
            damaged,
            stem: String::new(),
            sink: None,
        });
    }
    let md = metadata(name, &facts, last.as_ref(), &result.stopped_at);
    let stem = format!(
        "{}_{}_{}",
        utc_stamp(facts.first_log_time.unwrap_or(0)),
        md.get("trajectory")
            .map(|t| sanitize(t))
            .unwrap_or_else(|| "run".into()),
        md.get("run_id").map(String::as_str).unwrap_or("0")
    );
    w.write_metadata(&mcap::records::Metadata {
        name: RUN_METADATA.to_owned(),
        metadata: md,
    })?;
    w.finish()?;
    Ok(Recovery {
        result,
        damaged,
        stem,
        sink: Some(w.into_inner()),
    })
}

/// Renames the unusable `.part` `part` (maybe under a claim name) to the
/// visible `run_<id>_<pid>.mcap.part.damaged` beside it, never over
/// another file, so no start tries it again.
pub fn set_aside(part: &Path) -> Result<PathBuf, RecoverError> {
    let name = part.file_name().and_then(|n| n.to_str()).unwrap_or("part");
    let original = parse_claim(name).map_or(name, |(_, original)| original);
    let stem = original
        .trim_start_matches('.')
        .trim_end_matches(".mcap.part");
    let dir = part.parent().unwrap_or(Path::new("."));
    move_to_free_name_with(part, dir, stem, ".mcap.part.damaged").map_err(|source| {
        RecoverError::Io {
            path: part.to_owned(),
            source,
        }
    })
}

/// Moves `from` to `out` unless `out` exists (no file is replaced).
fn move_to(from: &Path, out: &Path) -> Result<(), RecoverError> {
    let io = |source| RecoverError::Io {
        path: out.to_owned(),
        source,
    };
    match std::fs::hard_link(from, out) {
        Ok(()) => std::fs::remove_file(from).map_err(io),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Err(RecoverError::Exists {
            path: out.to_owned(),
        }),
        Err(_) if out.exists() => Err(RecoverError::Exists {
            path: out.to_owned(),
        }),
        // No hard links on this file system.
        Err(_) => std::fs::rename(from, out).map_err(io),
    }
}

fn remove(part: &Path) -> Result<(), RecoverError> {
    std::fs::remove_file(part).map_err(|source| RecoverError::Io {
        path: part.to_owned(),
        source,
    })
}

/// The hidden file a recovery by process `pid` writes before renaming it.
fn temp_name(pid: u32, part: &Path) -> String {
    let name = part.file_name().and_then(|n| n.to_str()).unwrap_or("part");
    format!(".recovering_{pid}_{}.tmp", name.trim_start_matches('.'))
}

/// What [`copy_messages`] copied, and what it found wrong.
struct Copied<W: Write + Seek> {
    writer: mcap::Writer<W>,
    facts: RunFacts,
    messages: usize,
    /// The first damage.
    damage: Option<Damage>,
    /// Damage beyond a cut end: a damaged chunk, a length beyond the file, a
    /// cut far before the end.
    damaged: bool,
}

/// The most a `.part` holds after its last whole record when rdb-log is
/// killed: the chunk being written (its compressed bytes, at most about
/// [`crate::writer::CHUNK_SIZE`]) or the records of closing the file. More
/// is damage.
const MAX_CUT_TAIL: usize = 1 << 20;

/// Copies the readable messages of `buf` into a new MCAP writer on `sink`,
/// returned unfinished. A damaged chunk is skipped; the copy stops at
/// damage between chunks.
fn copy_messages<W: Write + Seek>(buf: &[u8], sink: W) -> Result<Copied<W>, mcap::McapError> {
    let library = header_library(buf);
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(crate::writer::CHUNK_SIZE))
        .profile("")
        .library(
            library
                .clone()
                .unwrap_or_else(|| concat!("rdb-log ", env!("CARGO_PKG_VERSION")).into()),
        )
        .create(sink)?;
    let mut channels: HashMap<u16, u16> = HashMap::new();
    let mut facts = RunFacts {
        library,
        ..RunFacts::default()
    };
    let mut messages = 0;
    let mut first_log_time = None;
    let mut damage = None;
    let mut errors = 0;
    let mut records = Records::new(buf);
    for item in records.by_ref() {
        let msg = match item {
            Ok(Item::Message(m)) => m,
            Ok(Item::Metadata(m)) if m.name == RUN_METADATA => {
                facts.own_metadata = Some(m.metadata);
                continue;
            }
            Ok(_) => continue,
            Err(source) => {
                errors += 1;
                damage.get_or_insert(Damage {
                    messages_read: messages,
                    last_cycle: facts.last_state().map(|s| s.cycle),
                    source,
                });
                continue;
            }
        };
        let id = match channels.get(&msg.channel.id) {
            Some(&id) => id,
            None => {
                let schema_id = match &msg.channel.schema {
                    Some(s) => w.add_schema(&s.name, &s.encoding, &s.data)?,
                    None => 0,
                };
                let ch = &msg.channel;
                let id = w.add_channel(schema_id, &ch.topic, &ch.message_encoding, &ch.metadata)?;
                channels.insert(ch.id, id);
                id
            }
        };
        let h = mcap::records::MessageHeader {
            channel_id: id,
            sequence: msg.sequence,
            log_time: msg.log_time,
            publish_time: msg.publish_time,
        };
        w.write_to_known_channel(&h, &msg.data)?;
        messages += 1;
        first_log_time.get_or_insert(msg.log_time);
        match msg.channel.topic.as_str() {
            StateMessage::TOPIC => facts.state(&msg.data, msg.log_time),
            EventMessage::TOPIC => facts.event(&msg.data),
            _ => {}
        }
    }
    let cut_end = errors == 1
        && damage
            .as_ref()
            .is_some_and(|d| matches!(d.source, mcap::McapError::UnexpectedEof))
        && buf.len() - records.whole_until() <= MAX_CUT_TAIL;
    facts.first_log_time = facts.first_log_time.or(first_log_time);
    Ok(Copied {
        writer: w,
        facts,
        messages,
        damage,
        damaged: errors > 0 && !cut_end,
    })
}

/// The `library` of the file's header record (`rdb-log 0.1.0`).
fn header_library(buf: &[u8]) -> Option<String> {
    match Records::new(buf).next()? {
        Ok(Item::Header { library }) => Some(library),
        _ => None,
    }
}

/// The `rdb_run` record of a recovered file: the `.part`'s own if it got
/// one (killed between finishing and renaming), else what its messages say.
fn metadata(
    name: &str,
    facts: &RunFacts,
    last: Option<&State>,
    stopped_at: &str,
) -> BTreeMap<String, String> {
    let mut md = facts.own_metadata.clone().unwrap_or_default();
    if md.is_empty() {
        md.extend(facts.info.documents());
        if let Some(t) = &facts.trajectory {
            md.entry("trajectory".to_owned())
                .or_insert_with(|| t.clone());
        }
        let run_id = parse_part_name(name)
            .map(|p| p.run_id)
            .or(facts.first_state.map(|s| s.run_id))
            .or(facts.run_id);
        if let Some(id) = run_id {
            md.insert("run_id".into(), id.to_string());
        }
        let writer_version = facts
            .library
            .as_deref()
            .and_then(|l| l.strip_prefix("rdb-log "))
            .map(str::to_owned);
        // Without a RunStart, the version is known only if this build wrote the file.
        let ipc_version = facts.ipc_version.or_else(|| {
            (writer_version.as_deref() == Some(env!("CARGO_PKG_VERSION")))
                .then_some(u64::from(ipc::IPC_VERSION))
        });
        if let Some(v) = ipc_version {
            md.insert("ipc_version".into(), v.to_string());
        }
        if let Some(v) = writer_version {
            md.insert("rdb_log_version".into(), v);
        }
        md.insert("end_reason".into(), "recovered".into());
        md.insert("states".into(), facts.states.to_string());
        md.insert("lost_cycles".into(), facts.lost.to_string());
        md.insert("gaps".into(), facts.gaps.to_string());
        md.insert("silences".into(), facts.silences.to_string());
        md.insert(
            "longest_silence_ms".into(),
            facts.longest_silence_ms.to_string(),
        );
        if let Some(f) = &facts.first_state {
            md.insert("first_cycle".into(), f.cycle.to_string());
        }
        if let Some(s) = last {
            md.insert("last_cycle".into(), s.cycle.to_string());
            md.insert("daemon_missed_ticks".into(), s.missed_ticks.to_string());
            md.insert("board_samples_lost".into(), s.samples_lost.to_string());
        }
        if let Some(code) = facts.run_end {
            let r = RunEndReason::from_u32(code)
                .map(|r| format!("{r:?}"))
                .unwrap_or(code.to_string());
            md.insert("run_end_reason".into(), r);
        }
    }
    md.insert("recovered_from".into(), name.to_owned());
    md.insert("recovered_stopped_at".into(), stopped_at.to_owned());
    md
}

/// Recovers every `.part` in `dir` whose writer is gone (its pid is not
/// alive), and removes the space reserves and recovery leftovers of
/// processes that are gone. A file of a living process is left alone. Each
/// file is claimed first (renamed `.claimed_<this pid>_<name>`), so two
/// rdb-log starting together do not both recover it; a claim whose process
/// is gone is taken over. Logs every file; returns what was recovered.
pub fn recover_dead_parts(dir: &Path) -> Vec<Recovered> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let me = std::process::id();
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .collect();
    names.sort();
    let mut done = Vec::new();
    for name in names {
        let path = dir.join(&name);
        if let Some(pid) = leftover_pid(&name) {
            if pid != me && !process_alive(pid) {
                let _ = std::fs::remove_file(&path);
            }
            continue;
        }
        let (pid, original) = match parse_claim(&name) {
            Some((pid, original)) => (pid, original.to_owned()),
            None => match parse_part_name(&name) {
                Some(p) => (p.pid, name.clone()),
                None => continue,
            },
        };
        if pid == me || process_alive(pid) {
            tracing::debug!(path = %path.display(), pid, "left alone: its process is alive");
            continue;
        }
        let claimed = dir.join(claim_name(me, &original));
        if std::fs::rename(&path, &claimed).is_err() {
            continue; // Another rdb-log claimed it first.
        }
        let path = dir.join(&original);
        match recover_as(&claimed, &original, &RecoverOptions::default()) {
            Ok(r) => {
                match (&r.out, &r.set_aside) {
                    (Some(out), None) => tracing::info!(
                        from = %path.display(),
                        path = %out.display(),
                        states = r.states,
                        last_cycle = ?r.last_cycle,
                        stopped_at = %r.stopped_at,
                        "recovered a run file a stopped rdb-log left unfinished"
                    ),
                    (Some(out), Some(aside)) => tracing::error!(
                        from = %path.display(),
                        path = %out.display(),
                        set_aside = %aside.display(),
                        states = r.states,
                        damage = %r.stopped_at,
                        "an unfinished run file is damaged: what could be read is recovered, \
                         the file itself set aside whole"
                    ),
                    (None, Some(aside)) => tracing::error!(
                        from = %path.display(),
                        set_aside = %aside.display(),
                        damage = %r.stopped_at,
                        "cannot read an unfinished run file: set aside, nothing recovered from it"
                    ),
                    (None, None) => {
                        // Nothing in it: removed, so no later start tries it again.
                        let _ = std::fs::remove_file(&claimed);
                        tracing::warn!(
                            from = %path.display(),
                            stopped_at = %r.stopped_at,
                            "removed an unfinished run file that held no complete message"
                        )
                    }
                }
                done.push(r);
            }
            Err(e) => {
                // Named as the user knows it, not by its claim.
                let error = e
                    .to_string()
                    .replace(&claimed.display().to_string(), &path.display().to_string());
                if matches!(&e, RecoverError::Read(r) if r.is_damage()) {
                    // Damaged: set aside once, so no later start tries it again.
                    match set_aside(&claimed) {
                        Ok(aside) => tracing::error!(
                            error,
                            set_aside = %aside.display(),
                            "cannot read an unfinished run file: set aside, nothing recovered from it"
                        ),
                        Err(aside) => {
                            let _ = std::fs::rename(&claimed, &path);
                            tracing::error!(error, set_aside = %aside, "cannot read an unfinished run file");
                        }
                    }
                } else {
                    // Not readable now (I/O, permissions, too large): back
                    // under its own name, for a later start or `rdb-log recover`.
                    let _ = std::fs::rename(&claimed, &path);
                    tracing::warn!(
                        error,
                        "cannot recover an unfinished run file now; left as it is"
                    );
                }
            }
        }
    }
    done
}

/// The name under which process `pid` recovers the `.part` `original`.
fn claim_name(pid: u32, original: &str) -> String {
    format!(".claimed_{pid}_{original}")
}

/// The pid and the original name in a [`claim_name`].
fn parse_claim(name: &str) -> Option<(u32, &str)> {
    let (pid, original) = name.strip_prefix(".claimed_")?.split_once('_')?;
    parse_part_name(original)?;
    Some((pid.parse().ok()?, original))
}

/// The pid in the name of a space reserve or a recovery's temporary file.
fn leftover_pid(name: &str) -> Option<u32> {
    let reserve = name
        .strip_prefix(".rdb-log-")
        .and_then(|r| r.strip_suffix(".reserve"));
    let temp = name
        .strip_prefix(".recovering_")
        .filter(|_| name.ends_with(".tmp"))
        .and_then(|r| r.split('_').next());
    let pid: u32 = reserve.or(temp)?.parse().ok()?;
    // Only names this crate makes.
    (reserve.is_none() || name == reserve_name(pid)).then_some(pid)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_and_leftover_names() {
        assert_eq!(
            parse_part_name(".run_123_45.mcap.part"),
            Some(PartName {
                run_id: 123,
                pid: 45
            })
        );
        assert_eq!(parse_part_name("run_123_45.mcap.part"), None);
        assert_eq!(parse_part_name(".run_123.mcap.part"), None);
        assert_eq!(parse_part_name(".run_x_45.mcap.part"), None);
        assert_eq!(leftover_pid(".rdb-log-77.reserve"), Some(77));
        assert_eq!(
            leftover_pid(&temp_name(78, Path::new("d/.run_1_2.mcap.part"))),
            Some(78)
        );
        assert_eq!(leftover_pid(".rdb-log-x.reserve"), None);
        assert_eq!(
            parse_claim(&claim_name(9, ".run_1_2.mcap.part")),
            Some((9, ".run_1_2.mcap.part"))
        );
        assert_eq!(parse_claim(".claimed_9_junk"), None);
        assert_eq!(leftover_pid("20260101-000000_a_1.mcap"), None);
        assert!(process_alive(std::process::id()));
    }
}
