//! One MCAP file: zstd chunks, JSON messages with JSON Schemas, a metadata
//! record written when the run ends. Written as `<name>.mcap.part` and
//! renamed to `<name>.mcap` once finished, so a complete name means a
//! complete file.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use ipc::{Event, State};
use mcap::records::{MessageHeader, Metadata};

use crate::schema::{self, EventMessage, Message, Source, StateMessage, TimingMessage};

/// Name of the metadata record that describes a run.
pub const RUN_METADATA: &str = "rdb_run";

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
    #[error("{path}: MCAP: {source}")]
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
}

/// An open run file.
pub struct RunFile {
    w: mcap::Writer<BufWriter<File>>,
    part: PathBuf,
    state_ch: u16,
    timing_ch: u16,
    events_ch: u16,
    buf: Vec<u8>,
    /// Offset added to host CLOCK_MONOTONIC ns to get wall-clock ns (log_time).
    mono_to_wall: i128,
    /// State messages written.
    pub states: u64,
    /// Event messages written (both sources).
    pub events: u64,
}

/// Nanoseconds since the Unix epoch now.
pub fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

impl RunFile {
    /// Creates `<dir>/<stem>.mcap.part` with the three channels.
    pub fn create(dir: &Path, stem: &str) -> Result<RunFile, WriteError> {
        let part = dir.join(format!("{stem}.mcap.part"));
        let io = |source| WriteError::Io {
            path: part.clone(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(io)?;
        let file = File::create(&part).map_err(io)?;
        let mc = |source| WriteError::Mcap {
            path: part.clone(),
            source,
        };
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // One compression thread: the writer thread itself. rdbd owns the other CPU.
            .compression_threads(0)
            .profile("")
            .library(concat!("rdb-log ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(mc)?;
        let meta = BTreeMap::new();
        let state_ch = add_channel::<StateMessage>(&mut w, &meta).map_err(mc)?;
        let timing_ch = add_channel::<TimingMessage>(&mut w, &meta).map_err(mc)?;
        let events_ch = add_channel::<EventMessage>(&mut w, &meta).map_err(mc)?;
        let mono_to_wall = wall_ns() as i128 - ipc::monotonic_ns() as i128;
        tracing::debug!(path = %part.display(), "run file created");
        Ok(RunFile {
            w,
            part,
            state_ch,
            timing_ch,
            events_ch,
            buf: Vec::with_capacity(4096),
            mono_to_wall,
            states: 0,
            events: 0,
        })
    }

    fn log_time(&self, t_ns: u64) -> u64 {
        (t_ns as i128 + self.mono_to_wall).max(0) as u64
    }

    fn mc(&self, source: mcap::McapError) -> WriteError {
        WriteError::Mcap {
            path: self.part.clone(),
            source,
        }
    }

    /// Encodes `msg` into the reused buffer and writes it on `channel_id`.
    fn write<M: Message>(
        &mut self,
        msg: &M,
        channel_id: u16,
        sequence: u32,
        t_ns: u64,
    ) -> Result<(), WriteError> {
        schema::write_json(msg, &mut self.buf).map_err(|source| WriteError::Encode {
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
        r.map_err(|e| self.mc(e))
    }

    /// Writes one cycle: a state and a timing message, `sequence` = cycle.
    pub fn write_state(&mut self, s: &State) -> Result<(), WriteError> {
        let seq = s.cycle as u32;
        self.write(&StateMessage::from(s), self.state_ch, seq, s.t_ns)?;
        self.write(&TimingMessage::from(s), self.timing_ch, seq, s.t_ns)?;
        self.states += 1;
        Ok(())
    }

    /// Writes an event published by `source`.
    pub fn write_event(&mut self, e: &Event, source: Source) -> Result<(), WriteError> {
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
        let inner = self.w.into_inner();
        let file = inner.into_inner().map_err(|e| WriteError::Io {
            path: part.clone(),
            source: e.into_error(),
        })?;
        file.sync_all().map_err(|source| WriteError::Io {
            path: part.clone(),
            source,
        })?;
        let dir = part.parent().unwrap_or(Path::new("."));
        let mut path = dir.join(format!("{final_stem}.mcap"));
        let mut n = 1;
        while path.exists() {
            path = dir.join(format!("{final_stem}-{n}.mcap"));
            n += 1;
        }
        std::fs::rename(&part, &path).map_err(|source| WriteError::Io {
            path: path.clone(),
            source,
        })?;
        tracing::debug!(path = %path.display(), "run file complete");
        Ok(path)
    }
}

/// Adds `M`'s schema (JSON Schema) and its channel (JSON messages on `M::TOPIC`).
fn add_channel<M: Message>(
    w: &mut mcap::Writer<BufWriter<File>>,
    meta: &BTreeMap<String, String>,
) -> Result<u16, mcap::McapError> {
    let schema = schema::json_schema::<M>();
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
