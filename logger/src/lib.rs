//! rdb-log: records rdbd's shared-memory stream into one MCAP file per run.
//!
//! * [`schema`]: the JSON messages and their JSON Schemas (`/rdb/state`,
//!   `/rdb/timing`, `/rdb/events`).
//! * [`recorder::Recorder`]: run splitting (RunStart/RunEnd, gaps, cycle
//!   resets, stale daemon) and loss counting; pure given its inputs and time.
//! * [`writer::RunFile`]: one MCAP file, zstd chunks, metadata record.
//! * [`read`]: reading a run back (replay, tests) and CSV export.
//! * [`receive`]: the receive loop the binary runs.

#![warn(missing_docs)]

pub mod read;
pub mod receive;
pub mod recorder;
pub mod schema;
pub mod writer;
