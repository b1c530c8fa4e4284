//! rdbd: the 1 kHz loop around the `Board` seam ([`run`]), the controller
//! and its safety checks, timing, the bus to shared memory ([`bus`]), a live
//! run's thread ([`live`]), replay ([`replay`]), calibration and the run
//! report. The binary (`src/bin/rdbd/main.rs`) is a thin CLI over this;
//! docs/architecture.md draws how the parts fit.

// Index loops over joints 0..3 read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod bus;
pub mod calibrate;
pub mod config;
pub mod controller;
pub mod experiment;
pub mod live;
pub mod plan;
pub mod replay;
pub mod report;
pub mod rt;
pub mod run;
pub mod setup;
pub mod stats;
pub mod timing;
