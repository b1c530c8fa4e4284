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

use crate::schema;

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
        let ss = w
            .add_schema(
                schema::STATE_SCHEMA,
                "jsonschema",
                schema::state_schema().as_bytes(),
            )
            .map_err(mc)?;
        let ts = w
            .add_schema(
                schema::TIMING_SCHEMA,
                "jsonschema",
                schema::timing_schema().as_bytes(),
            )
            .map_err(mc)?;
        let es = w
            .add_schema(
                schema::EVENT_SCHEMA,
                "jsonschema",
                schema::event_schema().as_bytes(),
            )
            .map_err(mc)?;
        let state_ch = w
            .add_channel(ss, schema::STATE_TOPIC, "json", &meta)
            .map_err(mc)?;
        let timing_ch = w
            .add_channel(ts, schema::TIMING_TOPIC, "json", &meta)
            .map_err(mc)?;
        let events_ch = w
            .add_channel(es, schema::EVENTS_TOPIC, "json", &meta)
            .map_err(mc)?;
        let mono_to_wall = wall_ns() as i128 - ipc::monotonic_ns() as i128;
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

    /// Writes one cycle: a state and a timing message, `sequence` = cycle.
    pub fn write_state(&mut self, s: &State) -> Result<(), WriteError> {
        let t = self.log_time(s.t_ns);
        let mut h = MessageHeader {
            channel_id: self.state_ch,
            sequence: s.cycle as u32,
            log_time: t,
            publish_time: t,
        };
        schema::state_json(s, &mut self.buf);
        let r = self.w.write_to_known_channel(&h, &self.buf);
        r.map_err(|e| self.mc(e))?;
        h.channel_id = self.timing_ch;
        schema::timing_json(s, &mut self.buf);
        let r = self.w.write_to_known_channel(&h, &self.buf);
        r.map_err(|e| self.mc(e))?;
        self.states += 1;
        Ok(())
    }

    /// Writes an event; `source` is `rdbd` or `rdb-log`.
    pub fn write_event(&mut self, e: &Event, source: &'static str) -> Result<(), WriteError> {
        let t = self.log_time(e.t_ns);
        let h = MessageHeader {
            channel_id: self.events_ch,
            sequence: e.seq,
            log_time: t,
            publish_time: t,
        };
        schema::event_json(e, source, &mut self.buf);
        let r = self.w.write_to_known_channel(&h, &self.buf);
        r.map_err(|e| self.mc(e))?;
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
        Ok(path)
    }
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
