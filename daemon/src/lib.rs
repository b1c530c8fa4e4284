//! rdbd: the 1 kHz loop around the `Board` seam, the controller, safety, timing
//! and the run report. The binary (`src/main.rs`) is a thin CLI over this.

// Index loops over joints 0..3 read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod bus;
pub mod calibrate;
pub mod config;
pub mod controller;
pub mod live;
pub mod plan;
pub mod replay;
pub mod report;
pub mod rt;
pub mod run;
pub mod setup;
pub mod stats;
pub mod timing;
