//! rdbd's I/O boards: the [`Board`] trait (the daemon's only I/O seam) and its
//! implementations, with the calibration that turns raw counts into SI units.
//!
//! - [`Board`]: `read()` the newest SAMPLE, `write()` a COMMAND, `health()` of
//!   the link, and for simulators `sim_truth()`. Values stay raw (ADC counts,
//!   PWM duty units) as the wire protocol carries them; [`Calibration`] converts.
//! - [`SimBoard`]: the simulated robot ([`SimRobot`]) behind the real board-side
//!   state machine ([`rdb_protocol::BoardEndpoint`]), in process, exchanging
//!   encoded bytes, stepped in lockstep with the caller (no sleeping).
//! - [`SerialBoard`]: a USB-serial I/O board (or `rdb-sim --pty`), non-blocking,
//!   with handshake, gap counting and reconnection.
//!
//! The wire protocol itself is the `rdb-protocol` crate (`drivers/protocol`),
//! re-exported here as [`protocol`].

#![warn(missing_docs)]

pub mod board;
pub mod calibration;
mod host;
mod low_latency;
pub mod pty;
pub mod rng;
pub mod serial;
pub mod sim;
pub mod sim_board;

pub use board::{Board, BoardError, ErrorKind, LinkHealth, RawCommand, RawSample, SimTruth};
pub use calibration::{Calibration, CalibrationError, DEFAULT_CALIBRATION_TOML};
pub use host::ExpectedBoard;
pub use rdb_protocol as protocol;
pub use serial::{SerialBoard, SerialConfig};
pub use sim::{SimError, SimParams, SimRobot, DEFAULT_SIM_TOML};
pub use sim_board::SimBoard;
