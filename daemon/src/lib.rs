//! rdbd's real-time core: the 1 kHz loop around the `Board` seam
//! ([`run`]), the controller and its safety checks, timing, real-time set-up
//! ([`rt`]), the bus to shared memory ([`bus`]), a live run's thread
//! ([`live`]), calibration, configuration and the run report.
//!
//! Depends on the robot model, the drivers, the simulator (for `--loopback`)
//! and rdb-ipc, never on recording or presentation: no MCAP, zstd, plotting,
//! progress bars or Foxglove (`cargo tree -p rdb-daemon -e normal` shows
//! it). Replay (rdb-replay) and the experiment grid (rdb-experiment) build on
//! this crate; the `rdbd` binary (daemon/cli) sits on top of all three.
//! docs/architecture.md draws how the parts fit.

// Index loops over joints 0..3 read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod bus;
pub mod calibrate;
pub mod config;
pub mod controller;
pub mod live;
pub mod plan;
pub mod report;
pub mod rt;
pub mod run;
pub mod setup;
pub mod stats;
pub mod timing;
