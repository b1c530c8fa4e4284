//! rdbd's real-time core: the 1 kHz loop around the `Board` seam
//! ([`run`]), the controller and its safety checks, timing, real-time set-up
//! ([`rt`]), the bus to shared memory ([`bus`]), a live run's thread
//! ([`live`]), calibration, configuration and the run report.
//!
//! Depends on the robot model, the trajectory catalogue (rdb-traj), the
//! drivers, the simulator (for `--loopback`), rdb-ipc and rdb-files, never on recording or presentation: no MCAP, zstd, plotting,
//! progress bars or Foxglove (`cargo tree -p rdb-daemon -e normal` shows
//! it). Replay (rdb-replay), the experiment grid (rdb-experiment) and the
//! simulator fit (rdb-fit) build on this crate; the `rdbd` binary
//! (daemon/cli) sits on top of them all.
//! docs/architecture.md draws how the parts fit.

// Index loops over joints 0..3 read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod bus;
pub mod calibrate;
pub mod config;
pub mod controller;
pub mod link_watch;
pub mod live;
pub mod plan;
pub mod report;
pub mod rt;
pub mod run;
pub mod setup;
pub mod stats;
pub mod timing;
