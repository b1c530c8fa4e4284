//! rdb-log: records rdbd's shared-memory stream into one MCAP file per run.
//!
//! * The messages it writes and reads (`/rdb/state`, `/rdb/timing`,
//!   `/rdb/events`, `/rdb/scene`) and their JSON Schemas are rdb-contract's.
//! * [`recorder::Recorder`]: run splitting (RunStart/RunEnd, gaps, cycle
//!   resets, stale daemon) and loss counting; pure given its inputs and time.
//! * [`writer::RunFile`]: one MCAP file, zstd chunks flushed as they fill,
//!   metadata record; [`writer::SpaceReserve`] for closing it on a full disk.
//! * [`read`]: reading a run back (replay, tests) and CSV export: the
//!   rdb-runfile crate, which the replay uses without linking rdb-log.
//! * [`recover`]: finishing the `.part` files a killed rdb-log left.
//! * [`receive`]: the receive loop the binary runs.
//!
//! Diagnostics go through `tracing` (once per run, per error, per gap; never
//! per cycle); the binary installs rdb-logging's subscriber.

#![warn(missing_docs)]

/// Reading runs back (the rdb-runfile crate).
pub use runfile as read;
pub mod receive;
pub mod recorder;
pub mod recover;
pub mod writer;
