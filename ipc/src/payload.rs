//! Shared-memory payloads: `#[repr(C)]`, self-contained (no pointers, no heap),
//! explicit versioned type names, no implicit padding (layout pinned by tests).
//!
//! Enumerations travel as `u8` fields with a `from_u8` decoder: a reader never
//! transmutes a byte it did not write into a Rust enum. Every wire enum has
//! the same face, derived with strum rather than hand-written: `ALL` (wire
//! order), `from_u8` (`RunEndReason`: `from_u32`, it travels in `Event::code`),
//! `name()` and `Display` (the same name). Wire values and names are pinned by
//! `tests/layout.rs`.

use iceoryx2::prelude::ZeroCopySend;
use strum::{FromRepr, IntoStaticStr, VariantArray};

/// Version of this contract. Bumped (together with every `::vN` type name)
/// whenever a payload's layout or meaning changes.
pub const IPC_VERSION: u32 = 3;

/// Number of servo joints (θ1, θ2, θ3).
pub const JOINTS: usize = 3;

/// Controller mode, carried as `State::mode`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, FromRepr, IntoStaticStr, strum::Display, VariantArray,
)]
#[repr(u8)]
pub enum Mode {
    /// Waiting for the first sample; outputs zero.
    Idle = 0,
    /// Moving slowly from the measured pose to the trajectory's first sample.
    Approach = 1,
    /// Following the trajectory.
    Running = 2,
    /// The trajectory has finished: the servo holds its last pose for
    /// `control.hold_s`, then the run is Done.
    Holding = 3,
    /// The run has ended (completed or stopped); outputs zero.
    Done = 4,
    /// A fault latched (or an e-stop); outputs zero until the run ends.
    Fault = 5,
    /// Paused by an operator during Running: playback is frozen and the
    /// servo holds the frozen reference; Resume returns to Running.
    Paused = 6,
    /// `rdbd calibrate`: the loop keeps the link alive with PWM zero and
    /// drives a joint only during the operator's jog pulses; the session
    /// ends it as Done.
    Calibrating = 7,
}

impl Mode {
    /// Every mode, in wire order.
    pub const ALL: &'static [Mode] = Mode::VARIANTS;

    /// Decodes a wire byte; `None` for an unknown value (a newer writer).
    pub const fn from_u8(v: u8) -> Option<Mode> {
        Mode::from_repr(v)
    }

    /// The name used in logs, CSV and `rdb-mon --print`.
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// Bits of `State::fault_flags` (and of `Event::code` for `EventKind::Fault`).
/// The daemon owns their meaning; these names are what readers display.
/// Each says which of rdbd's faults sets it; the ones rdbd never sets are
/// reserved (readers still name them).
pub mod fault {
    /// No new sample for `safety.link_stale_ticks` (PWM held at zero; the
    /// bit clears when samples return), or, latched, none for
    /// `safety.link_fault_ms`.
    pub const LINK_LOST: u32 = 1 << 0;
    /// The board applies none of rdbd's COMMANDs: SAMPLEs came for
    /// `safety.link_fault_ms` of them with `last_command_seq` standing still
    /// (its watchdog trips; the board's status word is `State::board_status`).
    pub const BOARD_WATCHDOG: u32 = 1 << 1;
    /// A joint left its limits (robot description) plus
    /// `safety.joint_limit_margin_deg`.
    pub const JOINT_LIMIT: u32 = 1 << 2;
    /// Motor-supply current above `safety.motor_current_limit_a` for
    /// `safety.motor_current_time_ms`.
    pub const OVERCURRENT: u32 = 1 << 3;
    /// The robot did not reach the path's start within
    /// `control.approach_timeout_s` (rdbd's only tracking check).
    pub const TRACKING_ERROR: u32 = 1 << 4;
    /// `safety.max_consecutive_overruns` late wake-ups in a row.
    pub const DEADLINE: u32 = 1 << 5;
    /// Emergency stop requested (control request, or a second Ctrl-C).
    pub const ESTOP: u32 = 1 << 6;
    /// The board reported SUPPLY_FAULT, or MAGNET_FAULT with a magnet on
    /// (the flags themselves are in `State::board_status`).
    pub const BOARD_STATUS: u32 = 1 << 7;
    /// Reserved: rdbd does not set it (a board reset or protocol error shows
    /// in `State::read_error`, and as `LINK_LOST` once samples stop).
    pub const PROTOCOL: u32 = 1 << 8;

    /// (bit, name) of every known flag.
    pub const NAMES: [(u32, &str); 9] = [
        (LINK_LOST, "LINK_LOST"),
        (BOARD_WATCHDOG, "BOARD_WATCHDOG"),
        (JOINT_LIMIT, "JOINT_LIMIT"),
        (OVERCURRENT, "OVERCURRENT"),
        (TRACKING_ERROR, "TRACKING_ERROR"),
        (DEADLINE, "DEADLINE"),
        (ESTOP, "ESTOP"),
        (BOARD_STATUS, "BOARD_STATUS"),
        (PROTOCOL, "PROTOCOL"),
    ];

    /// Names of the set flags (unknown bits appear as `BIT<n>`).
    pub fn names(flags: u32) -> impl Iterator<Item = std::borrow::Cow<'static, str>> {
        (0..32u32).filter(move |b| flags & (1 << b) != 0).map(|b| {
            match NAMES.iter().find(|(bit, _)| *bit == 1 << b) {
                Some((_, n)) => std::borrow::Cow::Borrowed(*n),
                None => std::borrow::Cow::Owned(format!("BIT{b}")),
            }
        })
    }
}

/// Bits of `State::magnets` (the magnet byte of the command sent this cycle).
pub mod magnet {
    /// Magnet 0 (first foot) energised.
    pub const M0: u8 = 1 << 0;
    /// Magnet 1 (second foot) energised.
    pub const M1: u8 = 1 << 1;
}

/// Timing of the loop's phases, nanoseconds. `wake_latency_ns`, `read_ns`,
/// `update_ns` and `write_ns` are this cycle's (known before it publishes);
/// `publish_ns` is the previous cycle's (a cycle cannot time its own publish).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("rdb::CycleTiming::v3")]
#[repr(C)]
pub struct CycleTiming {
    /// Wake-up time minus the absolute deadline (pace).
    pub wake_latency_ns: u64,
    /// Sense: `board.read()` and the calibration.
    pub read_ns: u64,
    /// Decide: the operator's requests, safety and `controller.update()`.
    pub update_ns: u64,
    /// Act: `board.write()`.
    pub write_ns: u64,
    /// The previous cycle's publish of its state (live: the push into the
    /// bus thread's ring, not iceoryx2's send).
    pub publish_ns: u64,
}

/// Published by rdbd once per cycle on `<prefix>/state`.
///
/// Units: angles rad, lengths mm, time ns, currents A, power W, energy J,
/// duty −1..1. Fields are ordered by alignment; there is no implicit padding.
/// `raw_*`, `board_*` and `cmd_*` are the wire values (docs/protocol.md) so a
/// recording can be replayed bit-exactly.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("rdb::State::v3")]
#[repr(C)]
pub struct State {
    /// Identifier of the run (nonzero, new per run; e.g. start time). 0: no run.
    pub run_id: u64,
    /// Cycles executed since the run started (0, 1, 2, … without gaps: the
    /// periods the loop missed are counted in `missed_ticks`, not skipped
    /// here, so a gap a reader sees is a sample it lost).
    pub cycle: u64,
    /// Host `CLOCK_MONOTONIC` at this cycle's wake-up, ns. Readers on the same
    /// host compare it with [`crate::monotonic_ns`] to detect a stale publisher.
    pub t_ns: u64,
    /// Controller time since the run started, ns: the deadline index × the
    /// period, so it includes the periods missed (a replay reproduces it).
    pub t_run_ns: u64,
    /// Joint reference θ_ref, rad.
    pub theta_ref: [f64; JOINTS],
    /// Measured joints θ_meas (calibrated pots), rad.
    pub theta_meas: [f64; JOINTS],
    /// θ_ref − θ_meas, rad.
    pub error: [f64; JOINTS],
    /// Motor-supply current (shunt), A.
    pub motor_current_a: f64,
    /// Magnet-supply current (shunt), A.
    pub magnet_current_a: f64,
    /// Motor power, W.
    pub motor_power_w: f64,
    /// Magnet power, W.
    pub magnet_power_w: f64,
    /// Motor energy since the run started, J.
    pub motor_energy_j: f64,
    /// Magnet energy since the run started, J.
    pub magnet_energy_j: f64,
    /// Reference rolling angle φ_ref, rad.
    pub phi_ref: f64,
    /// ψ: the rolling angle that the measured joints imply (kinematics), rad.
    pub psi: f64,
    /// Distance travelled along the ground, mm: the simulator's truth, valid
    /// when `has_truth != 0` (0 on hardware, which cannot measure it).
    pub travel_mm: f64,
    /// True φ from the simulator, rad; meaningful only when `has_truth != 0`.
    pub phi_true: f64,
    /// Loop timing (see [`CycleTiming`]).
    pub timing: CycleTiming,
    /// Ticks (deadlines) missed: overruns and late wake-ups, since the run
    /// started. `cycle` counts the cycles executed.
    pub missed_ticks: u64,
    /// Board samples lost on the link (sequence gaps) since the run started.
    pub samples_lost: u64,
    /// PWM duty commanded, −1..1.
    pub duty: [f32; JOINTS],
    /// Proportional gain per joint in use.
    pub kp: [f32; JOINTS],
    /// The latched fault's bit ([`fault`]), plus [`fault::LINK_LOST`] while
    /// samples are stale (latched or not).
    pub fault_flags: u32,
    /// Sequence number of the board sample used this cycle.
    pub board_seq: u32,
    /// Board clock of that sample, µs (wraps).
    pub board_time_us: u32,
    /// The last command sequence number the board had applied.
    pub board_last_command_seq: u32,
    /// SAMPLEs received since the previous one the loop took, this one
    /// included (1 normally; more after a stall). Of the sample used.
    pub board_received: u32,
    /// SAMPLEs missing by sequence number before the sample used.
    pub board_lost: u32,
    /// Frames from the board rejected for their CRC, since the link opened.
    pub link_crc_errors: u32,
    /// Other receive errors (COBS, length, type), since the link opened.
    pub link_frame_errors: u32,
    /// Board resets seen (seq backwards, unsolicited HELLO), since the link opened.
    pub link_board_resets: u32,
    /// Successful re-handshakes after a lost link, since the link opened.
    pub link_reconnects: u32,
    /// Raw potentiometer ADC counts.
    pub raw_pots: [u16; JOINTS],
    /// Raw motor-shunt ADC counts.
    pub raw_motor_shunt: u16,
    /// Raw magnet-shunt ADC counts.
    pub raw_magnet_shunt: u16,
    /// Raw board status word.
    pub board_status: u16,
    /// Duty sent on the wire (signed, board full scale).
    pub cmd_duty: [i16; JOINTS],
    /// [`Mode`] as `u8`.
    pub mode: u8,
    /// Magnets commanded this cycle ([`magnet`] bits; the command's magnet byte).
    pub magnets: u8,
    /// 1 when `phi_true` is valid (simulation), else 0.
    pub has_truth: u8,
    /// What this cycle's `board.read()` brought ([`ReadOutcome`] as `u8`):
    /// the `raw_*` and `board_*` fields are this cycle's sample only when it
    /// is `Fresh`; otherwise they repeat the last one.
    pub read_outcome: u8,
    /// Why the read failed ([`LinkErrorKind`] as `u8`), 0 when it did not.
    pub read_error: u8,
    /// Why this cycle's `board.write()` failed ([`LinkErrorKind`]), 0 when it did not.
    pub write_error: u8,
    /// Control latency of the newest command measured, µs on the board's
    /// clock: from the ADC sampling of the SAMPLE it was computed from to its
    /// application (protocol 1.1's SAMPLE_TIMED). NaN from a 1.0 board, or
    /// before the first. Appended in v3 (so are the four below).
    pub latency_us: f64,
    /// Host clock minus board clock, µs, the link's least delay included
    /// (a minimum filter over 1 s windows, a least-squares line through
    /// them); NaN until the first window.
    pub board_clock_offset_us: f64,
    /// How fast the board's clock gains on the host's, ppm (the line's
    /// slope); NaN until two windows.
    pub board_clock_drift_ppm: f64,
    /// Control latency of the newest command measured, board periods: from
    /// the SAMPLE it was computed from to the first SAMPLE reporting it
    /// applied (1 at the least); 0 before the first.
    pub latency_periods: u32,
    /// Commands measured since the link opened: a new `latency_*` figure
    /// when it grows.
    pub latency_count: u32,
}

/// Calls the macro `$m` with the tokens given, then the name of every
/// [`State`] field in declaration order: the one list for the tests that
/// walk the fields (docs/ipc.md's table, python/rdb_live's ctypes
/// structure). A field added to `State` goes here too.
#[macro_export]
macro_rules! with_state_fields {
    ($m:ident!($($pre:tt)*)) => {
        $m! { $($pre)*
            run_id, cycle, t_ns, t_run_ns, theta_ref, theta_meas, error,
            motor_current_a, magnet_current_a, motor_power_w, magnet_power_w,
            motor_energy_j, magnet_energy_j, phi_ref, psi, travel_mm, phi_true,
            timing, missed_ticks, samples_lost, duty, kp, fault_flags, board_seq,
            board_time_us, board_last_command_seq, board_received, board_lost,
            link_crc_errors, link_frame_errors, link_board_resets, link_reconnects,
            raw_pots, raw_motor_shunt, raw_magnet_shunt, board_status, cmd_duty,
            mode, magnets, has_truth, read_outcome, read_error, write_error,
            latency_us, board_clock_offset_us, board_clock_drift_ppm, latency_periods,
            latency_count,
        }
    };
}

impl State {
    /// The decoded mode, `None` for an unknown byte.
    pub fn mode(&self) -> Option<Mode> {
        Mode::from_u8(self.mode)
    }

    /// True φ if the publisher is a simulation.
    pub fn truth(&self) -> Option<f64> {
        (self.has_truth != 0).then_some(self.phi_true)
    }
}

/// What a cycle's `board.read()` brought (`State::read_outcome`).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    strum::FromRepr,
    strum::IntoStaticStr,
    strum::Display,
    strum::VariantArray,
)]
#[repr(u8)]
pub enum ReadOutcome {
    /// A new sample.
    Fresh = 0,
    /// Nothing new yet.
    Nothing = 1,
    /// The read failed (`State::read_error` says why).
    Failed = 2,
}

impl ReadOutcome {
    /// Every value, in wire order.
    pub const ALL: &'static [ReadOutcome] = ReadOutcome::VARIANTS;

    /// Decodes a wire byte; `None` for an unknown value.
    pub const fn from_u8(v: u8) -> Option<ReadOutcome> {
        ReadOutcome::from_repr(v)
    }

    /// The name in logs and files.
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// Why a board operation failed (`State::read_error`, `State::write_error`):
/// the board driver's error kinds, 0 for none.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    strum::FromRepr,
    strum::IntoStaticStr,
    strum::Display,
    strum::VariantArray,
)]
#[repr(u8)]
pub enum LinkErrorKind {
    /// No failure.
    None = 0,
    /// Nothing arrived in time (the link is lost).
    Timeout = 1,
    /// The byte stream did not form frames.
    Framing = 2,
    /// Frames failed their CRC.
    Checksum = 3,
    /// The port is gone or not open.
    Disconnected = 4,
    /// The board broke the protocol or reset.
    Protocol = 5,
    /// Another operating-system error.
    Io = 6,
}

impl LinkErrorKind {
    /// Every value, in wire order.
    pub const ALL: &'static [LinkErrorKind] = LinkErrorKind::VARIANTS;

    /// Decodes a wire byte; `None` for an unknown value.
    pub const fn from_u8(v: u8) -> Option<LinkErrorKind> {
        LinkErrorKind::from_repr(v)
    }

    /// The name in logs and files.
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// `Event::key` of a `Message` event.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    strum::FromRepr,
    strum::IntoStaticStr,
    strum::Display,
    strum::VariantArray,
)]
#[repr(u8)]
pub enum MessageLevel {
    /// For information.
    Info = 0,
    /// Something a person should look at (e.g. no real-time scheduling).
    Warning = 1,
    /// Something failed.
    Error = 2,
}

impl MessageLevel {
    /// Every value, in wire order.
    pub const ALL: &'static [MessageLevel] = MessageLevel::VARIANTS;

    /// Decodes `Event::key`; `None` for an unknown value.
    pub const fn from_u8(v: u8) -> Option<MessageLevel> {
        MessageLevel::from_repr(v)
    }
}

/// Kind of an [`Event`], carried as `Event::kind`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, FromRepr, IntoStaticStr, strum::Display, VariantArray,
)]
#[repr(u8)]
pub enum EventKind {
    /// A run starts. `text`: trajectory name. `aux`: IPC_VERSION. `values[0]`: period s.
    /// Followed by `RunInfo` events carrying the run's documents.
    RunStart = 1,
    /// A run ends. `code`: [`RunEndReason`]. `values`: [true distance mm (the
    /// simulator's; 0 otherwise), motor J, magnet J, duration s].
    RunEnd = 2,
    /// Mode changed. `key`: new mode, `code`: old mode.
    ModeChange = 3,
    /// Fault latched. `code`: its [`fault`] bit; `text`: description.
    Fault = 4,
    /// A reader's own loss (never published by rdbd; rdb-log records its gaps
    /// with this kind). `aux`: first missing cycle, `code`: number missing.
    Gap = 5,
    /// A request the loop handled, accepted or rejected: each one from
    /// `<prefix>/control` and the stop signal's (up to 17 a cycle; a `Busy`
    /// answer never reached the loop and has none). `aux`: request id,
    /// `code`: request kind, `key`: response status, `values`: [request
    /// value, joint, reject reason, 0], `text`: `control` or `signal`.
    ControlAck = 6,
    /// One part of a run document. `key`: [`RunInfoKey`]; `part` of `parts`; `text`: chunk.
    RunInfo = 7,
    /// Free text (a loop without real-time scheduling, what a replay
    /// replays). `key`: [`MessageLevel`].
    Message = 8,
}

impl EventKind {
    /// Every kind, in wire order.
    pub const ALL: &'static [EventKind] = EventKind::VARIANTS;

    /// Decodes a wire byte; `None` for an unknown value.
    pub const fn from_u8(v: u8) -> Option<EventKind> {
        EventKind::from_repr(v)
    }

    /// Name used in MCAP/CSV.
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// Why a run ended (`Event::code` of `RunEnd`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, FromRepr, IntoStaticStr, strum::Display, VariantArray,
)]
#[repr(u8)]
pub enum RunEndReason {
    /// The trajectory finished.
    Completed = 0,
    /// Stop requested.
    Stopped = 1,
    /// Emergency stop.
    EStop = 2,
    /// A fault.
    Fault = 3,
    /// Reserved: rdbd does not send it (Ctrl-C or SIGTERM stops the run in
    /// order: `Stopped`; a second one: `EStop`).
    Shutdown = 4,
}

impl RunEndReason {
    /// Every reason, in wire order.
    pub const ALL: &'static [RunEndReason] = RunEndReason::VARIANTS;

    /// Decodes `Event::code`; `None` for an unknown value (also above 255).
    pub fn from_u32(v: u32) -> Option<RunEndReason> {
        u8::try_from(v).ok().and_then(RunEndReason::from_repr)
    }

    /// The variant's name (logs, status lines).
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// Which document a `RunInfo` event carries (`Event::key`).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    FromRepr,
    IntoStaticStr,
    strum::Display,
    VariantArray,
)]
// The MCAP metadata keys (`rdbd_version`), not the variant names.
#[strum(serialize_all = "snake_case")]
#[repr(u8)]
pub enum RunInfoKey {
    /// Trajectory name or file.
    Trajectory = 1,
    /// The daemon's configuration, TOML.
    Config = 2,
    /// The robot description, TOML.
    Robot = 3,
    /// rdbd version string.
    #[strum(to_string = "rdbd_version")]
    Version = 4,
    /// Where the samples came from (free text): `serial <port>`, `loopback
    /// simulator`, or `replay of run <id> (<file>)`.
    Board = 5,
    /// The simulator's parameters (TOML), when the samples came from the
    /// in-process simulator (a replay passes its recording's on): what
    /// `rdbd --replay --into-sim` rebuilds it from.
    Simulator = 6,
    /// The run's plan (TOML): trajectory as asked, objective, gains in use,
    /// cycle budget, board kind and seed, and for a replay the run replayed.
    Plan = 7,
}

impl RunInfoKey {
    /// Every key, in wire order.
    pub const ALL: &'static [RunInfoKey] = RunInfoKey::VARIANTS;

    /// Decodes `Event::key`; `None` for an unknown value.
    pub const fn from_u8(v: u8) -> Option<RunInfoKey> {
        RunInfoKey::from_repr(v)
    }

    /// The MCAP metadata key (`rdbd_version` for `Version`).
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// Capacity of `Event::text`, bytes of UTF-8.
pub const EVENT_TEXT_MAX: usize = 1024;

/// Published by rdbd on `<prefix>/events` when something happens (rare; not
/// every cycle). Fixed size, no heap. Field use per kind: see [`EventKind`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("rdb::Event::v3")]
#[repr(C)]
pub struct Event {
    /// The run this event belongs to (`State::run_id`).
    pub run_id: u64,
    /// Cycle index at which it happened.
    pub cycle: u64,
    /// Host `CLOCK_MONOTONIC`, ns.
    pub t_ns: u64,
    /// Kind-specific integer (request id, first missing cycle, IPC version).
    pub aux: u64,
    /// Kind-specific numbers.
    pub values: [f64; 4],
    /// Kind-specific code (fault bits, end reason, old mode, request kind).
    pub code: u32,
    /// Event sequence number of the publisher (0, 1, …): a reader sees its losses.
    pub seq: u32,
    /// [`EventKind`] as `u8`.
    pub kind: u8,
    /// Kind-specific key ([`RunInfoKey`], new mode, response status, level).
    pub key: u8,
    /// `RunInfo`: index of this part (0-based).
    pub part: u16,
    /// `RunInfo`: number of parts of this document.
    pub parts: u16,
    /// Bytes used in `text`.
    pub text_len: u16,
    /// UTF-8, `text_len` bytes used, the rest zero.
    pub text: [u8; EVENT_TEXT_MAX],
}

impl Default for Event {
    fn default() -> Self {
        Event {
            run_id: 0,
            cycle: 0,
            t_ns: 0,
            aux: 0,
            values: [0.0; 4],
            code: 0,
            seq: 0,
            kind: 0,
            key: 0,
            part: 0,
            parts: 0,
            text_len: 0,
            text: [0; EVENT_TEXT_MAX],
        }
    }
}

/// Largest prefix of `s` that fits in `max` bytes and ends on a char boundary.
fn utf8_prefix(s: &str, max: usize) -> &str {
    if s.len() <= max {
        return s;
    }
    let mut end = max;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

impl Event {
    /// An event of `kind` with everything else zero.
    pub fn new(kind: EventKind, run_id: u64, cycle: u64, t_ns: u64) -> Event {
        Event {
            kind: kind as u8,
            run_id,
            cycle,
            t_ns,
            ..Event::default()
        }
    }

    /// The decoded kind, `None` for an unknown byte.
    pub fn kind(&self) -> Option<EventKind> {
        EventKind::from_u8(self.kind)
    }

    /// Sets `text`, truncated at a char boundary to [`EVENT_TEXT_MAX`] bytes.
    /// Returns the number of bytes of `s` stored. Never allocates.
    pub fn set_text(&mut self, s: &str) -> usize {
        let p = utf8_prefix(s, EVENT_TEXT_MAX);
        self.text[..p.len()].copy_from_slice(p.as_bytes());
        self.text[p.len()..].fill(0);
        self.text_len = p.len() as u16;
        p.len()
    }

    /// Builder form of [`Event::set_text`].
    pub fn with_text(mut self, s: &str) -> Event {
        self.set_text(s);
        self
    }

    /// The text; invalid UTF-8 (a foreign writer) yields the valid prefix.
    pub fn text(&self) -> &str {
        let n = (self.text_len as usize).min(EVENT_TEXT_MAX);
        let b = &self.text[..n];
        match core::str::from_utf8(b) {
            Ok(s) => s,
            Err(e) => core::str::from_utf8(&b[..e.valid_up_to()]).unwrap_or(""),
        }
    }

    /// Splits `doc` into `RunInfo` events of at most [`EVENT_TEXT_MAX`] bytes
    /// each, split on char boundaries. An empty document is one empty part.
    /// A document of more than [`RUN_DOCUMENT_MAX_PARTS`] parts (64 MiB) is
    /// refused, before anything is allocated for it. Allocates (a Vec): call
    /// at run start, not in the loop.
    pub fn try_run_info(
        run_id: u64,
        cycle: u64,
        t_ns: u64,
        key: RunInfoKey,
        doc: &str,
    ) -> Result<Vec<Event>, DocumentTooLarge> {
        let parts = run_info_parts(doc).count();
        let too_large = DocumentTooLarge {
            key,
            bytes: doc.len(),
        };
        let parts = u16::try_from(parts).map_err(|_| too_large)?;
        Ok(run_info_parts(doc)
            .enumerate()
            .map(|(i, c)| {
                let mut e = Event::new(EventKind::RunInfo, run_id, cycle, t_ns).with_text(c);
                e.key = key as u8;
                e.part = i as u16;
                e.parts = parts;
                e
            })
            .collect())
    }

    /// [`Event::try_run_info`] for a document known to fit (tests, a fake
    /// rdbd); rdbd itself refuses a document too large with the error.
    ///
    /// # Panics
    /// If `doc` needs more than [`RUN_DOCUMENT_MAX_PARTS`] parts (64 MiB).
    pub fn run_info(run_id: u64, cycle: u64, t_ns: u64, key: RunInfoKey, doc: &str) -> Vec<Event> {
        Event::try_run_info(run_id, cycle, t_ns, key, doc).unwrap_or_else(|e| panic!("{e}"))
    }
}

/// The most parts a run document has (`Event::parts` is a u16): 65535 of
/// [`EVENT_TEXT_MAX`] bytes, 64 MiB.
pub const RUN_DOCUMENT_MAX_PARTS: usize = u16::MAX as usize;

/// A run document that does not fit in [`RUN_DOCUMENT_MAX_PARTS`] parts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "its {} document is {bytes} bytes, more than a run can publish ({RUN_DOCUMENT_MAX_PARTS} parts of {EVENT_TEXT_MAX} bytes, 64 MiB)",
    key.name()
)]
pub struct DocumentTooLarge {
    /// Which document.
    pub key: RunInfoKey,
    /// Its size.
    pub bytes: usize,
}

/// `doc` in the parts of its `RunInfo` events: at most [`EVENT_TEXT_MAX`]
/// bytes each, on char boundaries; an empty document is one empty part.
fn run_info_parts(doc: &str) -> impl Iterator<Item = &str> {
    let mut rest = Some(doc);
    std::iter::from_fn(move || {
        let r = rest?;
        let p = utf8_prefix(r, EVENT_TEXT_MAX);
        let left = &r[p.len()..];
        rest = (!left.is_empty()).then_some(left);
        Some(p)
    })
}

/// One `RunInfo` document of the run a reader follows (the robot
/// description that rdb-log's scene and rdb-mon's robot panel draw): the
/// parts of the current run reassembled, the previous run's forgotten.
#[derive(Debug, Clone)]
pub struct RunDocument {
    key: RunInfoKey,
    run_id: u64,
    info: RunInfoAssembler,
    /// The text last handed out, so that each version is handed out once
    /// (a bad document is then reported once).
    offered: Option<String>,
}

/// What one event did to a [`RunDocument`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunDocumentNews {
    /// The event is of another run than the last: what came from the last
    /// run's document no longer holds.
    pub new_run: bool,
    /// The document's text, the first time it is complete in this version.
    pub complete: Option<String>,
}

impl RunDocument {
    /// Follows the document `key` (nothing yet).
    pub fn new(key: RunInfoKey) -> RunDocument {
        RunDocument {
            key,
            run_id: 0,
            info: RunInfoAssembler::default(),
            offered: None,
        }
    }

    /// Takes one of rdbd's events.
    pub fn on_event(&mut self, e: &Event) -> RunDocumentNews {
        let mut news = RunDocumentNews::default();
        if e.run_id != 0 && e.run_id != self.run_id {
            *self = RunDocument {
                run_id: e.run_id,
                ..RunDocument::new(self.key)
            };
            news.new_run = true;
        }
        if e.kind() != Some(EventKind::RunInfo) || e.key != self.key as u8 {
            return news;
        }
        self.info.push(e);
        let name = self.key.name();
        let Some((_, text)) = self.info.documents().into_iter().find(|(k, _)| k == name) else {
            return news;
        };
        // Missing parts are marked in the text: wait for them.
        if !text.contains("[missing part]") && self.offered.as_ref() != Some(&text) {
            self.offered = Some(text.clone());
            news.complete = Some(text);
        }
        news
    }
}

/// Reassembles `RunInfo` documents from their parts (readers: rdb-log).
#[derive(Debug, Default, Clone)]
pub struct RunInfoAssembler {
    docs: std::collections::BTreeMap<u8, (u16, Vec<Option<String>>)>,
}

impl RunInfoAssembler {
    /// Takes one event; ignores anything but `RunInfo`.
    pub fn push(&mut self, e: &Event) {
        if e.kind() != Some(EventKind::RunInfo) || e.parts == 0 || e.part >= e.parts {
            return;
        }
        let entry = self
            .docs
            .entry(e.key)
            .or_insert_with(|| (e.parts, vec![None; e.parts as usize]));
        if entry.0 != e.parts {
            // A new version of the document: start again.
            *entry = (e.parts, vec![None; e.parts as usize]);
        }
        entry.1[e.part as usize] = Some(e.text().to_owned());
    }

    /// The complete documents as (key name, text); incomplete ones are
    /// returned with a `[missing parts]` marker where parts are absent.
    pub fn documents(&self) -> Vec<(String, String)> {
        self.docs
            .iter()
            .map(|(k, (_, parts))| {
                let name = RunInfoKey::from_u8(*k)
                    .map(|k| k.name().to_owned())
                    .unwrap_or_else(|| format!("info{k}"));
                let mut s = String::new();
                for p in parts {
                    match p {
                        Some(t) => s.push_str(t),
                        None => s.push_str("[missing part]"),
                    }
                }
                (name, s)
            })
            .collect()
    }

    /// Forgets everything (new run).
    pub fn clear(&mut self) {
        self.docs.clear();
    }
}

/// What a control request asks (`ControlRequest::kind`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, FromRepr, IntoStaticStr, strum::Display, VariantArray,
)]
#[repr(u8)]
pub enum ControlKind {
    /// Freeze playback: the servo holds the reference where it is and the
    /// mode stays as it is (Running; from Approach, playback does not start).
    Pause = 1,
    /// Continue playback from where it froze.
    Resume = 2,
    /// End the run in order: PWM zero at once, magnets by
    /// `safety.magnets_on_stop`, mode Done.
    Stop = 3,
    /// Emergency stop: PWM zero at once, mode Fault (ESTOP).
    EStop = 4,
    /// Set Kp of `joint` (or all, [`JOINT_ALL`]) to `value`.
    SetKp = 5,
}

impl ControlKind {
    /// Every kind, in wire order.
    pub const ALL: &'static [ControlKind] = ControlKind::VARIANTS;

    /// Decodes a wire byte; `None` for an unknown value.
    pub const fn from_u8(v: u8) -> Option<ControlKind> {
        ControlKind::from_repr(v)
    }

    /// The variant's name (logs, status lines).
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// `ControlRequest::joint` meaning every joint.
pub const JOINT_ALL: u8 = 255;

/// Sent by a client (rdb-mon) on `<prefix>/control`; rdbd answers with one
/// [`ControlResponse`] carrying the same `id`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("rdb::ControlRequest::v3")]
#[repr(C)]
pub struct ControlRequest {
    /// Chosen by the client, echoed in the response.
    pub id: u64,
    /// `SetKp`: the new gain.
    pub value: f32,
    /// [`ControlKind`] as `u8`.
    pub kind: u8,
    /// `SetKp`: joint 0..=2 or [`JOINT_ALL`].
    pub joint: u8,
    /// Zero.
    pub reserved: [u8; 2],
}

impl ControlRequest {
    /// A request without arguments (Pause, Resume, Stop, EStop).
    pub fn new(id: u64, kind: ControlKind) -> ControlRequest {
        ControlRequest {
            id,
            kind: kind as u8,
            ..ControlRequest::default()
        }
    }

    /// `SetKp` for `joint` (0..=2 or [`JOINT_ALL`]).
    pub fn set_kp(id: u64, joint: u8, value: f32) -> ControlRequest {
        ControlRequest {
            id,
            kind: ControlKind::SetKp as u8,
            joint,
            value,
            reserved: [0; 2],
        }
    }

    /// The decoded kind.
    pub fn kind(&self) -> Option<ControlKind> {
        ControlKind::from_u8(self.kind)
    }
}

/// `ControlResponse::status`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, FromRepr, IntoStaticStr, strum::Display, VariantArray,
)]
#[repr(u8)]
pub enum ResponseStatus {
    /// Applied: the output of the cycle that took it already follows it.
    Accepted = 1,
    /// Refused; see `reason`.
    Rejected = 2,
}

impl ResponseStatus {
    /// Every status, in wire order.
    pub const ALL: &'static [ResponseStatus] = ResponseStatus::VARIANTS;

    /// Decodes a wire byte; `None` for an unknown value.
    pub const fn from_u8(v: u8) -> Option<ResponseStatus> {
        ResponseStatus::from_repr(v)
    }

    /// The variant's name (logs, status lines).
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// `ControlResponse::reason`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, FromRepr, IntoStaticStr, strum::Display, VariantArray,
)]
#[repr(u8)]
pub enum RejectReason {
    /// Accepted.
    None = 0,
    /// `kind` unknown to this rdbd.
    UnknownKind = 1,
    /// `joint` not 0..=2 nor JOINT_ALL.
    BadJoint = 2,
    /// `value` outside the configured range (or not finite).
    OutOfRange = 3,
    /// Not now: the run is over (Done or Fault), or it is a replay (whose
    /// requests are the recording's).
    WrongMode = 4,
    /// rdbd could not take it: its request ring was full, or the loop did
    /// not answer within 100 ms (a run that has ended, or stalls). Try again.
    Busy = 5,
}

impl RejectReason {
    /// Every reason, in wire order.
    pub const ALL: &'static [RejectReason] = RejectReason::VARIANTS;

    /// Decodes a wire byte; `None` for an unknown value.
    pub const fn from_u8(v: u8) -> Option<RejectReason> {
        RejectReason::from_repr(v)
    }

    /// The variant's name (logs, status lines).
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// rdbd's answer to a [`ControlRequest`].
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("rdb::ControlResponse::v3")]
#[repr(C)]
pub struct ControlResponse {
    /// The request's `id`.
    pub id: u64,
    /// Kp per joint after the request.
    pub kp: [f32; JOINTS],
    /// [`ResponseStatus`] as `u8`.
    pub status: u8,
    /// [`RejectReason`] as `u8`.
    pub reason: u8,
    /// [`Mode`] after the request.
    pub mode: u8,
    /// Zero.
    pub reserved: u8,
}

impl ControlResponse {
    /// Accepted, with the state after it.
    pub fn accepted(id: u64, mode: Mode, kp: [f32; JOINTS]) -> ControlResponse {
        ControlResponse {
            id,
            kp,
            status: ResponseStatus::Accepted as u8,
            reason: RejectReason::None as u8,
            mode: mode as u8,
            reserved: 0,
        }
    }

    /// Rejected for `reason`.
    pub fn rejected(
        id: u64,
        reason: RejectReason,
        mode: Mode,
        kp: [f32; JOINTS],
    ) -> ControlResponse {
        ControlResponse {
            id,
            kp,
            status: ResponseStatus::Rejected as u8,
            reason: reason as u8,
            mode: mode as u8,
            reserved: 0,
        }
    }

    /// True when accepted.
    pub fn is_accepted(&self) -> bool {
        self.status == ResponseStatus::Accepted as u8
    }
}

#[cfg(test)]
mod run_document_tests {
    use super::*;

    /// Issue 18: a 100 MB configuration panicked the loop thread ("run
    /// document larger than 64 MiB"); it is an error now, naming the
    /// document and its size, and the largest document that fits still does.
    #[test]
    fn a_document_beyond_65535_parts_is_an_error_and_one_at_the_limit_fits() {
        let largest = "x".repeat(RUN_DOCUMENT_MAX_PARTS * EVENT_TEXT_MAX);
        let parts = Event::try_run_info(1, 0, 0, RunInfoKey::Config, &largest).unwrap();
        assert_eq!(parts.len(), RUN_DOCUMENT_MAX_PARTS);
        assert_eq!(
            parts[parts.len() - 1].part as usize,
            RUN_DOCUMENT_MAX_PARTS - 1
        );
        drop(parts);
        let e =
            Event::try_run_info(1, 0, 0, RunInfoKey::Config, &format!("{largest}y")).unwrap_err();
        assert_eq!(
            e,
            DocumentTooLarge {
                key: RunInfoKey::Config,
                bytes: largest.len() + 1
            }
        );
        assert!(
            e.to_string()
                .starts_with("its config document is 67107841 bytes"),
            "{e}"
        );
        // Parts end on char boundaries: the split is the same as before.
        let text = "é".repeat(EVENT_TEXT_MAX);
        let parts = Event::try_run_info(1, 0, 0, RunInfoKey::Robot, &text).unwrap();
        assert_eq!(parts.len(), 2);
        assert_eq!(format!("{}{}", parts[0].text(), parts[1].text()), text);
        assert_eq!(Event::run_info(1, 0, 0, RunInfoKey::Robot, "").len(), 1);
    }

    #[test]
    fn a_document_is_handed_out_once_when_complete_and_forgotten_with_its_run() {
        let text = "name = \"rdb\"\n".repeat(200); // three parts
        let parts = Event::run_info(7, 0, 0, RunInfoKey::Robot, &text);
        assert!(
            parts.len() > 1,
            "the test needs a document of several parts"
        );
        let mut doc = RunDocument::new(RunInfoKey::Robot);
        let first = doc.on_event(&parts[0]);
        assert!(first.new_run, "the first event of run 7 starts it");
        assert_eq!(
            first.complete, None,
            "one part of several is not a document"
        );
        for p in &parts[1..parts.len() - 1] {
            assert_eq!(doc.on_event(p), RunDocumentNews::default());
        }
        let last = doc.on_event(&parts[parts.len() - 1]);
        assert_eq!(last.complete.as_deref(), Some(text.as_str()));
        // The same version again is not handed out again; other keys are not this one.
        assert_eq!(doc.on_event(&parts[0]).complete, None);
        let config = Event::run_info(7, 0, 0, RunInfoKey::Config, "kp = 1");
        assert_eq!(doc.on_event(&config[0]), RunDocumentNews::default());
        // A new run forgets it: the same text is handed out again once whole.
        let again = Event::run_info(8, 0, 0, RunInfoKey::Robot, &text);
        assert!(doc.on_event(&again[0]).new_run);
        let news: Vec<_> = again[1..].iter().map(|p| doc.on_event(p)).collect();
        assert_eq!(
            news.last().unwrap().complete.as_deref(),
            Some(text.as_str())
        );
    }
}
