//! The wire protocol between rdbd (the host) and the robot's I/O board.
//!
//! `no_std`, no allocation, no dependencies, no `unsafe`: the same crate
//! serves the host driver, the simulator and the board's firmware.
//!
//! - Framing: `COBS([type u8][payload][CRC-16/CCITT-FALSE, LE]) 0x00`.
//!   [`Frame::encode`] writes one frame into a caller's buffer; [`Decoder`]
//!   takes bytes in any chunking and yields frames or [`DecodeError`]s,
//!   resynchronising at every 0x00.
//! - Frames: [`Hello`], [`Sample`] (board → host); [`HelloRequest`],
//!   [`Command`], START, STOP (host → board). Layouts, timing, handshake and
//!   versioning are specified in `docs/protocol.md` of the repository, whose
//!   hex examples are checked by this crate's tests.
//! - The board's side: [`BoardEndpoint`] over a [`BoardHardware`], driven by
//!   [`BoardEndpoint::on_rx_bytes`] and [`BoardEndpoint::on_tick`].
//! - The host's helpers: [`SeqTracker`] for sample gaps.
//!
//! ```
//! use rdb_protocol::{Command, Decoder, Frame, Magnets, MAX_WIRE_LEN};
//!
//! let cmd = Frame::Command(Command {
//!     seq: 1,
//!     duty: [2500, 0, -2500],
//!     magnets: Magnets::MAGNET_0,
//!     last_sample_seq: 0,
//! });
//! let mut wire = [0u8; MAX_WIRE_LEN];
//! let n = cmd.encode(&mut wire).unwrap();
//!
//! let mut decoder = Decoder::new();
//! let mut frames = decoder.feed(&wire[..n]);
//! assert_eq!(frames.next(), Some(Ok(cmd)));
//! ```
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod board;
pub mod cobs;
pub mod crc;
mod decoder;
mod error;
mod frame;
mod seq;

pub use board::{BoardConfig, BoardCounters, BoardEndpoint, BoardHardware, HELLO_MAX_WAIT_TICKS};
pub use crc::{crc16, crc16_update, CRC_CHECK, CRC_INIT, CRC_POLY};
pub use decoder::{Decoder, Feed, DECODER_BUF_LEN};
pub use error::{DecodeError, EncodeError, Error, ErrorKind};
pub use frame::{
    AdcReadings, Command, Direction, Frame, FrameType, Hello, HelloRequest, MagnetPolicy, Magnets,
    ProtocolVersion, Sample, SampleTimed, StatusFlags, ADC_BITS, COMMAND_PAYLOAD_LEN, CRC_LEN,
    DEFAULT_WATCHDOG_TIMEOUT_MS, DELIMITER_LEN, HELLO_PAYLOAD_LEN, HELLO_REQUEST_PAYLOAD_LEN,
    MAX_INNER_LEN, MAX_PAYLOAD_LEN, MAX_WIRE_LEN, PROTOCOL_VERSION_MAJOR, PROTOCOL_VERSION_MINOR,
    PWM_FULL_SCALE, SAMPLE_PAYLOAD_LEN, SAMPLE_PERIOD_US, SAMPLE_TIMED_PAYLOAD_LEN,
    START_PAYLOAD_LEN, STOP_PAYLOAD_LEN, TYPE_LEN,
};
pub use seq::{SeqEvent, SeqTracker};
