//! One MCAP file: zstd chunks, JSON messages with JSON Schemas, a metadata
//! record written when the run ends. Written as `<name>.mcap.part` and
//! renamed to `<name>.mcap` once finished, so a complete name means a
//! complete file.
//!
//! Surviving a crash: chunks are small ([`CHUNK_SIZE`]) and the file is
//! flushed to the kernel at every chunk boundary, so a killed rdb-log leaves
//! a `.part` readable up to the chunk it was filling (`crate::recover`
//! finishes it). Surviving a full disk: a [`SpaceReserve`] holds back the
//! space that closing the file needs and is given up when the disk is full.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, ErrorKind, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use ipc::{Event, State};
use mcap::records::{MessageHeader, Metadata};

use contract::{
    EventMessage, Message, SceneBuilder, SceneMessage, Source, StateMessage, TimingMessage,
};

/// Name of the metadata record that describes a run (the reader's).
pub use runfile::RUN_METADATA;

/// Uncompressed message bytes per chunk: ≈ 100 cycles, 0.1 s at 1 kHz. The
/// file is flushed at every chunk boundary, so a kill -9 loses at most the
/// chunk being filled. Smaller chunks compress worse and index more
/// (32 KiB: +5 % bytes per cycle); larger ones lose more (docs/ipc.md).
pub const CHUNK_SIZE: u64 = 128 * 1024;

/// A chunk not full after this long is flushed anyway (a slow stream), ns.
pub const CHUNK_MAX_AGE_NS: u64 = 1_000_000_000;

/// Space a [`SpaceReserve`] starts with: what closing a file needs besides
/// its chunk indexes and documents (the buffered and the unfinished chunk,
/// at most 64 KiB + [`CHUNK_SIZE`]; the summary's schemas, ~11 KiB).
pub const RESERVE_BYTES: u64 = 512 * 1024;

/// Summary bytes per chunk (its chunk index, ~110 bytes), kept in reserve.
const RESERVE_PER_CHUNK: u64 = 128;

/// The reserve grows in steps of this much.
const RESERVE_STEP: u64 = 64 * 1024;

/// Bytes buffered before a write to the kernel; a compressed chunk is ~20 KiB.
const BUFFER: usize = 64 * 1024;

/// An MCAP message record's bytes besides its data (opcode, length,
/// channel, sequence, log and publish time).
const MESSAGE_RECORD_HEADER: u64 = 31;

/// Errors writing a run file; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// Creating or renaming the file failed.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: MCAP: {}", mcap_detail(source))]
    Mcap {
        /// File.
        path: PathBuf,
        /// mcap's error.
        source: mcap::McapError,
    },
    /// A message could not be encoded as JSON.
    #[error("{path}: encoding a {message} message: {source}")]
    Encode {
        /// File.
        path: PathBuf,
        /// Message kind.
        message: &'static str,
        /// serde_json's error.
        source: serde_json::Error,
    },
    /// The output directory cannot take run files.
    #[error("--out-dir {}: {problem}", dir.display())]
    OutDir {
        /// The directory.
        dir: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// The disk of the output directory is full: recording stopped.
    #[error(
        "no space left on the disk of {}: recording stopped; {}",
        dir.display(),
        full_disk_outcome(path.as_deref(), *finished)
    )]
    DiskFull {
        /// The directory.
        dir: PathBuf,
        /// The run file: finished (`.mcap`) or left unfinished (`.part`);
        /// None when no file could be opened.
        path: Option<PathBuf>,
        /// Whether the file could be finished.
        finished: bool,
    },
}

fn full_disk_outcome(path: Option<&Path>, finished: bool) -> String {
    match (path, finished) {
        (Some(p), true) => format!("{} is finished with the run up to there", p.display()),
        (Some(p), false) => format!(
            "{} could not be finished (it is readable up to its last complete chunk: \
             `rdb-log recover` it, or the next rdb-log start does, once there is space)",
            p.display()
        ),
        (None, _) => "no run file could be opened".into(),
    }
}

/// mcap's message, with the OS error it wraps (its own says only "I/O error").
fn mcap_detail(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => format!("{e}: {io}"),
        e => e.to_string(),
    }
}

/// True for "no space left on device" and "disk quota exceeded".
pub fn is_disk_full(e: &std::io::Error) -> bool {
    matches!(e.kind(), ErrorKind::StorageFull | ErrorKind::QuotaExceeded)
}

impl WriteError {
    /// True for a full disk, however it surfaced.
    pub fn is_disk_full(&self) -> bool {
        match self {
            WriteError::DiskFull { .. } => true,
            WriteError::Io { source, .. } => is_disk_full(source),
            WriteError::Mcap {
                source: mcap::McapError::Io(io),
                ..
            } => is_disk_full(io),
            _ => false,
        }
    }
}

/// Disk space held for closing run files on a full disk: a hidden file
/// `.rdb-log-<pid>.reserve` in the output directory, deleted when a write
/// finds the disk full so that the open file can still be finished, and
/// when rdb-log exits. Grows with the open file's chunk count. Clones share
/// the one file.
#[derive(Debug, Clone)]
pub struct SpaceReserve(Arc<Mutex<ReserveFile>>);

#[derive(Debug)]
struct ReserveFile {
    path: PathBuf,
    len: u64,
    held: bool,
}

impl Drop for ReserveFile {
    fn drop(&mut self) {
        if self.held {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// File name of the reserve of process `pid`.
pub fn reserve_name(pid: u32) -> String {
    format!(".rdb-log-{pid}.reserve")
}

impl SpaceReserve {
    /// Checks that `dir` can take run files (creating it if missing) and
    /// reserves [`RESERVE_BYTES`] in it. The errors say what is wrong with
    /// the directory: not one, cannot be created, cannot be written, full.
    pub fn create(dir: &Path) -> Result<SpaceReserve, WriteError> {
        let bad = |problem: String| WriteError::OutDir {
            dir: dir.to_owned(),
            problem,
        };
        if dir.exists() && !dir.is_dir() {
            return Err(bad("is not a directory".into()));
        }
        std::fs::create_dir_all(dir).map_err(|e| bad(format!("cannot be created: {e}")))?;
        let path = dir.join(reserve_name(std::process::id()));
        let reserve = SpaceReserve(Arc::new(Mutex::new(ReserveFile {
            path,
            len: 0,
            held: true,
        })));
        reserve.grow_to(RESERVE_BYTES).map_err(|e| {
            if is_disk_full(&e) {
                bad(format!(
                    "no space left: rdb-log needs {} KiB free to start (to close a file on a \
                     full disk): {e}",
                    RESERVE_BYTES / 1024
                ))
            } else {
                bad(format!("cannot be written: {e}"))
            }
        })?;
        Ok(reserve)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, ReserveFile> {
        // A panic while holding it leaves plain numbers: still usable.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The reserve file.
    pub fn path(&self) -> PathBuf {
        self.lock().path.clone()
    }

    /// Bytes held now (0 once given up).
    pub fn held(&self) -> u64 {
        let r = self.lock();
        if r.held {
            r.len
        } else {
            0
        }
    }

    /// Grows the file to `len` bytes (never shrinks); a no-op once given up.
    fn grow_to(&self, len: u64) -> std::io::Result<()> {
        let mut r = self.lock();
        if !r.held || len <= r.len {
            return Ok(());
        }
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&r.path)?;
        // Not zeros: a compressing file system would store those in nothing.
        let mut block = vec![0u8; RESERVE_STEP as usize];
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for b in block.iter_mut() {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            *b = x as u8;
        }
        while r.len < len {
            let n = (len - r.len).min(RESERVE_STEP) as usize;
            f.write_all(&block[..n])?;
            r.len += n as u64;
        }
        Ok(())
    }

    /// Deletes the file, freeing its space. True if it held any.
    fn release(&self) -> bool {
        let mut r = self.lock();
        if !r.held {
            return false;
        }
        r.held = false;
        let _ = std::fs::remove_file(&r.path);
        r.len > 0
    }
}

/// The run file under the MCAP writer: on a full disk it gives up the
/// reserve and retries once, so the writer never sees the first "no
/// space", and it tells the [`RunFile`] to close.
struct DiskFile {
    file: File,
    reserve: Option<SpaceReserve>,
    full: Arc<AtomicBool>,
}

impl Write for DiskFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self.file.write(buf) {
            Err(e) if is_disk_full(&e) => {
                self.full.store(true, Ordering::SeqCst);
                if self.reserve.as_ref().is_some_and(SpaceReserve::release) {
                    self.file.write(buf)
                } else {
                    Err(e)
                }
            }
            r => r,
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for DiskFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.file.seek(pos)
    }
}

/// How a [`RunFile`] is written.
#[derive(Debug, Clone)]
pub struct FileOptions {
    /// Uncompressed message bytes per chunk.
    pub chunk_size: u64,
    /// Space held for closing the file on a full disk (none: a full disk
    /// is an MCAP error and the file stays a `.part`).
    pub reserve: Option<SpaceReserve>,
}

impl Default for FileOptions {
    fn default() -> Self {
        FileOptions {
            chunk_size: CHUNK_SIZE,
            reserve: None,
        }
    }
}

/// An open run file.
pub struct RunFile {
    w: mcap::Writer<BufWriter<DiskFile>>,
    part: PathBuf,
    state_ch: u16,
    timing_ch: u16,
    events_ch: u16,
    scene_ch: u16,
    /// Draws the scene channel's pictures, with the run's robot.
    scene: SceneBuilder,
    buf: Vec<u8>,
    /// Offset added to host CLOCK_MONOTONIC ns to get wall-clock ns (log_time).
    mono_to_wall: i128,
    chunk_size: u64,
    /// Uncompressed bytes in the chunk being filled.
    chunk_bytes: u64,
    /// Chunks written.
    chunks: u64,
    /// Event bytes written: the documents the metadata repeats are among them.
    event_bytes: u64,
    reserve: Option<SpaceReserve>,
    full: Arc<AtomicBool>,
    /// State messages written.
    pub states: u64,
    /// Event messages written (both sources).
    pub events: u64,
}

impl RunFile {
    /// Creates `<dir>/<stem>.mcap.part` with the four channels, chunks of
    /// [`CHUNK_SIZE`], no reserve.
    pub fn create(dir: &Path, stem: &str) -> Result<RunFile, WriteError> {
        Self::create_with(dir, stem, FileOptions::default())
    }

    /// Creates `<dir>/<stem>.mcap.part` with the four channels.
    pub fn create_with(dir: &Path, stem: &str, opts: FileOptions) -> Result<RunFile, WriteError> {
        let part = dir.join(format!("{stem}.mcap.part"));
        let full = Arc::new(AtomicBool::new(false));
        let created = Self::open(&part, dir, &opts, full.clone());
        if let Err(e) = &created {
            // A file that never got its channels holds nothing.
            let _ = std::fs::remove_file(&part);
            if full.load(Ordering::SeqCst) || e.is_disk_full() {
                return Err(WriteError::DiskFull {
                    dir: dir.to_owned(),
                    path: None,
                    finished: false,
                });
            }
        }
        let (w, [state_ch, timing_ch, events_ch, scene_ch]) = created?;
        let mono_to_wall = ipc::wall_ns() as i128 - ipc::monotonic_ns() as i128;
        tracing::debug!(path = %part.display(), "run file created");
        Ok(RunFile {
            w,
            part,
            state_ch,
            timing_ch,
            events_ch,
            scene_ch,
            scene: SceneBuilder::new(),
            buf: Vec::with_capacity(4096),
            mono_to_wall,
            chunk_size: opts.chunk_size.max(1),
            chunk_bytes: 0,
            chunks: 0,
            event_bytes: 0,
            reserve: opts.reserve,
            full,
            states: 0,
            events: 0,
        })
    }

    /// The writer on a new file, with its channels (state, timing, events, scene).
    #[allow(clippy::type_complexity)]
    fn open(
        part: &Path,
        dir: &Path,
        opts: &FileOptions,
        full: Arc<AtomicBool>,
    ) -> Result<(mcap::Writer<BufWriter<DiskFile>>, [u16; 4]), WriteError> {
        let io = |source| WriteError::Io {
            path: part.to_owned(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(io)?;
        let file = File::create(part).map_err(io)?;
        let mc = |source| WriteError::Mcap {
            path: part.to_owned(),
            source,
        };
        let disk = DiskFile {
            file,
            reserve: opts.reserve.clone(),
            full,
        };
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // One compression thread: the writer thread itself. rdbd owns the other CPU.
            .compression_threads(0)
            // Chunks are closed here, by size and age, each followed by a flush.
            .chunk_size(None)
            .profile("")
            .library(concat!("rdb-log ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(BUFFER, disk))
            .map_err(mc)?;
        let meta = BTreeMap::new();
        let state_ch = add_channel::<StateMessage>(&mut w, &meta).map_err(mc)?;
        let timing_ch = add_channel::<TimingMessage>(&mut w, &meta).map_err(mc)?;
        let events_ch = add_channel::<EventMessage>(&mut w, &meta).map_err(mc)?;
        let scene_ch = add_channel::<SceneMessage>(&mut w, &meta).map_err(mc)?;
        // The header and schemas on disk: a file killed before its first chunk is still MCAP.
        w.flush().map_err(mc)?;
        Ok((w, [state_ch, timing_ch, events_ch, scene_ch]))
    }

    /// The `.part` being written.
    pub fn part_path(&self) -> &Path {
        &self.part
    }

    fn log_time(&self, t_ns: u64) -> u64 {
        (t_ns as i128 + self.mono_to_wall).max(0) as u64
    }

    /// The error for `source`: a full disk if a write found one.
    fn mc(&self, source: mcap::McapError) -> WriteError {
        if self.full.load(Ordering::SeqCst) {
            return self.disk_full();
        }
        WriteError::Mcap {
            path: self.part.clone(),
            source,
        }
    }

    fn disk_full(&self) -> WriteError {
        WriteError::DiskFull {
            dir: self.part.parent().unwrap_or(Path::new(".")).to_owned(),
            path: Some(self.part.clone()),
            finished: false,
        }
    }

    /// Encodes `msg` into the reused buffer and writes it on `channel_id`;
    /// closes the chunk once it holds `chunk_size` bytes.
    fn write<M: Message>(
        &mut self,
        msg: &M,
        channel_id: u16,
        sequence: u32,
        t_ns: u64,
    ) -> Result<(), WriteError> {
        contract::write_json(msg, &mut self.buf).map_err(|source| WriteError::Encode {
            path: self.part.clone(),
            message: M::KIND,
            source,
        })?;
        let t = self.log_time(t_ns);
        let h = MessageHeader {
            channel_id,
            sequence,
            log_time: t,
            publish_time: t,
        };
        let r = self.w.write_to_known_channel(&h, &self.buf);
        r.map_err(|e| self.mc(e))?;
        self.chunk_bytes += self.buf.len() as u64 + MESSAGE_RECORD_HEADER;
        if channel_id == self.events_ch {
            self.event_bytes += self.buf.len() as u64;
        }
        if self.chunk_bytes >= self.chunk_size {
            self.flush()?;
        }
        if self.full.load(Ordering::SeqCst) {
            return Err(self.disk_full());
        }
        Ok(())
    }

    /// Uncompressed bytes in the chunk being filled (0: all on disk).
    pub fn pending_bytes(&self) -> u64 {
        self.chunk_bytes
    }

    /// Closes the chunk being filled and hands the file to the kernel: what
    /// was written survives a kill of this process from now on. Keeps the
    /// reserve ahead of what closing the file needs.
    pub fn flush(&mut self) -> Result<(), WriteError> {
        if self.chunk_bytes == 0 {
            return Ok(());
        }
        let r = self.w.flush();
        r.map_err(|e| self.mc(e))?;
        self.chunk_bytes = 0;
        self.chunks += 1;
        if let Some(reserve) = &self.reserve {
            let needed = RESERVE_BYTES + RESERVE_PER_CHUNK * self.chunks + self.event_bytes;
            if reserve.held() < needed {
                if let Err(e) = reserve.grow_to(needed + RESERVE_STEP) {
                    if !is_disk_full(&e) {
                        return Err(WriteError::Io {
                            path: reserve.path(),
                            source: e,
                        });
                    }
                    // The space is gone: close the file while the reserve still covers it.
                    self.full.store(true, Ordering::SeqCst);
                    reserve.release();
                }
            }
        }
        if self.full.load(Ordering::SeqCst) {
            return Err(self.disk_full());
        }
        Ok(())
    }

    /// Writes one cycle: a state and a timing message, `sequence` = cycle,
    /// and on every [`contract::SCENE_EVERY_CYCLES`]th cycle its scene.
    pub fn write_state(&mut self, s: &State) -> Result<(), WriteError> {
        let seq = s.cycle as u32;
        self.write(&StateMessage::from(s), self.state_ch, seq, s.t_ns)?;
        self.write(&TimingMessage::from(s), self.timing_ch, seq, s.t_ns)?;
        if SceneBuilder::due(s) {
            let scene = self.scene.build(s, self.log_time(s.t_ns));
            self.write(&scene, self.scene_ch, seq, s.t_ns)?;
        }
        self.states += 1;
        Ok(())
    }

    /// Writes an event published by `source`. rdbd's RunInfo tells the
    /// scene which robot to draw.
    pub fn write_event(&mut self, e: &Event, source: Source) -> Result<(), WriteError> {
        if source == Source::Rdbd {
            self.scene.on_event(e);
        }
        self.write(&EventMessage::new(e, source), self.events_ch, e.seq, e.t_ns)?;
        self.events += 1;
        Ok(())
    }

    /// Writes the metadata record, the summary, and renames the file to
    /// `<dir>/<final_stem>.mcap` (a numeric suffix if that exists). Returns the path.
    pub fn finish(
        mut self,
        metadata: BTreeMap<String, String>,
        final_stem: &str,
    ) -> Result<PathBuf, WriteError> {
        let m = Metadata {
            name: RUN_METADATA.to_owned(),
            metadata,
        };
        let r = self.w.write_metadata(&m);
        r.map_err(|e| self.mc(e))?;
        let r = self.w.finish();
        r.map_err(|e| self.mc(e))?;
        let part = self.part.clone();
        let io = |source| WriteError::Io {
            path: part.clone(),
            source,
        };
        let inner = self.w.into_inner();
        let disk = inner.into_inner().map_err(|e| io(e.into_error()))?;
        disk.file.sync_all().map_err(io)?;
        let dir = part.parent().unwrap_or(Path::new("."));
        let path = move_to_free_name(&part, dir, final_stem).map_err(io)?;
        tracing::debug!(path = %path.display(), "run file complete");
        Ok(path)
    }
}

/// Moves `from` to `<dir>/<stem>.mcap`, or `<stem>-1.mcap`, `-2`… when that
/// is taken, never replacing a file (a recovery and a live run may finish
/// under the same name): a hard link, which fails if the name exists, then
/// the old name removed. A plain rename where hard links are not supported.
pub fn move_to_free_name(from: &Path, dir: &Path, stem: &str) -> std::io::Result<PathBuf> {
    move_to_free_name_with(from, dir, stem, ".mcap")
}

/// [`move_to_free_name`] to names that end in `suffix` instead of `.mcap`.
pub fn move_to_free_name_with(
    from: &Path,
    dir: &Path,
    stem: &str,
    suffix: &str,
) -> std::io::Result<PathBuf> {
    files::move_to_free_name(from, dir, stem, suffix)
}

/// Adds `M`'s schema (JSON Schema) and its channel (JSON messages on `M::TOPIC`).
fn add_channel<M: Message>(
    w: &mut mcap::Writer<impl Write + Seek>,
    meta: &BTreeMap<String, String>,
) -> Result<u16, mcap::McapError> {
    let schema = contract::json_schema::<M>();
    let id = w.add_schema(M::SCHEMA_NAME, "jsonschema", schema.as_bytes())?;
    w.add_channel(id, M::TOPIC, "json", meta)
}

/// `YYYYMMDD-HHMMSS` (UTC) of a wall-clock time in ns since the epoch.
pub fn utc_stamp(wall_ns: u64) -> String {
    let secs = wall_ns / 1_000_000_000;
    let days = (secs / 86_400) as i64;
    let sod = secs % 86_400;
    // Civil from days (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        sod / 3600,
        (sod / 60) % 60,
        sod % 60
    )
}

/// Keeps `[A-Za-z0-9._-]`, maps the rest to `_`, at most 64 chars.
pub fn sanitize(name: &str) -> String {
    name.chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps() {
        assert_eq!(utc_stamp(0), "19700101-000000");
        // 2026-12-12 06:04:42 UTC
        assert_eq!(utc_stamp(1_797_055_482 * 1_000_000_000), "20261212-060442");
        assert_eq!(sanitize("8mm 10dps/ü"), "8mm_10dps__");
    }
}
