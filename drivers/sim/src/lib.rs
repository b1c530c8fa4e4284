//! The simulated Rolling Disk Biped and its I/O board, so that rdbd runs and
//! is tested without hardware.
//!
//! - [`SimRobot`] ([`robot`]): the physics (DC motors on worm gears, rolling
//!   with rim contact, carpet friction, walking) and the board's ADC view of
//!   it; `config/sim.toml` holds its parameters.
//! - [`SimBoard`] ([`board`]): the simulated robot behind the real board-side
//!   state machine ([`rdb_protocol::BoardEndpoint`]), in process, exchanging
//!   encoded bytes, stepped in lockstep with the caller (no sleeping). It is a
//!   [`drivers::Board`] and offers [`drivers::SimHooks`].
//! - [`pty`]: the pseudo-terminal `rdb-sim --pty` serves, so that
//!   `rdbd --port` runs the real serial code path against the simulator.

#![warn(missing_docs)]

pub mod board;
pub mod pty;
pub mod rng;
pub mod robot;

pub use board::{SimBoard, SimHardware, TxFaults};
pub use robot::{SimError, SimParams, SimRobot, DEFAULT_SIM_TOML};
