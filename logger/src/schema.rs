//! The messages rdb-log writes: JSON objects described by JSON Schemas
//! (MCAP `message_encoding = "json"`, `schema encoding = "jsonschema"`), which
//! Foxglove, PlotJuggler and Python's `mcap` + `json` decode without plugins.
//!
//! Each message is one struct ([`StateMessage`], [`TimingMessage`],
//! [`EventMessage`]) and its [`Message`] impl (topic, schema name): serde
//! writes and reads it, schemars derives its JSON Schema (draft 2020-12) from
//! the same fields and their doc comments, and the CSV export flattens the
//! same JSON, so writer, schema, reader and CSV cannot disagree.
//!
//! Numbers that may be non-finite are [`Num`]: `null` in JSON, NaN when read
//! back. f64 fields are written as the shortest text that parses back to the
//! same f64 (serde_json's `float_roundtrip` reads it back exactly), f32 fields
//! as their exact f64 value, so [`State::from`] a [`StateMessage`] gives back
//! the recorded State bit for bit (timing comes from the [`TimingMessage`]).

use std::borrow::Cow;

use ipc::{CycleTiming, Event, EventKind, Mode, State};
use schemars::{json_schema, JsonSchema, Schema, SchemaGenerator};
use serde::de::{DeserializeOwned, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// One message type of a run file (or of a live bridge): where it goes and
/// what its schema is called. The struct itself is the JSON layout.
pub trait Message: Serialize + JsonSchema {
    /// MCAP topic.
    const TOPIC: &'static str;
    /// Schema name (the MCAP schema record's name and the JSON Schema's title).
    const SCHEMA_NAME: &'static str;
    /// The kind of message named in decode errors.
    const KIND: &'static str;
}

/// A number that may be non-finite. JSON has no NaN or infinity: they are
/// written as `null` and read back as NaN. Schema `{"type": ["number", "null"]}`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Num(pub f64);

impl Serialize for Num {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.0.is_finite() {
            s.serialize_f64(self.0)
        } else {
            s.serialize_none()
        }
    }
}

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        // Not through `Option`: serde reads a missing `Option` field as None,
        // and a missing field must be an error, not NaN.
        d.deserialize_any(NumVisitor)
    }
}

struct NumVisitor;

impl Visitor<'_> for NumVisitor {
    type Value = Num;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a number or null")
    }

    fn visit_f64<E>(self, v: f64) -> Result<Num, E> {
        Ok(Num(v))
    }

    fn visit_u64<E>(self, v: u64) -> Result<Num, E> {
        Ok(Num(v as f64))
    }

    fn visit_i64<E>(self, v: i64) -> Result<Num, E> {
        Ok(Num(v as f64))
    }

    fn visit_unit<E>(self) -> Result<Num, E> {
        Ok(Num(f64::NAN))
    }
}

impl JsonSchema for Num {
    fn inline_schema() -> bool {
        true
    }

    fn schema_name() -> Cow<'static, str> {
        "NumberOrNull".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        json_schema!({"type": ["number", "null"]})
    }
}

fn nums(a: &[f64; 3]) -> [Num; 3] {
    a.map(Num)
}

fn f32_nums(a: &[f32; 3]) -> [Num; 3] {
    // f32 -> f64 is exact, and so is the `as f32` on reading back.
    a.map(|x| Num(x.into()))
}

/// rdbd's state of one control cycle (rdb::State::v2), one message per cycle. Angles rad, lengths mm, time ns, currents A, power W, energy J, duty -1..1; non-finite numbers are null.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StateMessage {
    /// Identifier of the run (nonzero, new per run).
    pub run_id: u64,
    /// Cycles executed since the run started (consecutive; missed periods are in missed_cycles).
    pub cycle: u64,
    /// Host CLOCK_MONOTONIC at this cycle's wake-up, ns.
    pub t_ns: u64,
    /// Controller time since the run started, ns (deadline index x period: includes missed periods).
    pub t_run_ns: u64,
    /// Controller time since the run started, s (t_run_ns / 1e9, for plotting).
    pub t: Num,
    /// Controller mode by name (Idle, Approach, Running, Holding, Done, Fault; Unknown for a newer mode_code).
    pub mode: Cow<'static, str>,
    /// Controller mode as its wire byte (0 Idle .. 5 Fault).
    pub mode_code: u8,
    /// Joint reference theta_ref, rad.
    pub theta_ref: [Num; 3],
    /// Measured joints theta_meas (calibrated pots), rad.
    pub theta_meas: [Num; 3],
    /// theta_ref - theta_meas, rad.
    pub error: [Num; 3],
    /// PWM duty commanded, -1..1.
    pub duty: [Num; 3],
    /// Proportional gain per joint in use.
    pub kp: [Num; 3],
    /// Motor-supply current (shunt), A.
    pub motor_current_a: Num,
    /// Magnet-supply current (shunt), A.
    pub magnet_current_a: Num,
    /// Motor power, W.
    pub motor_power_w: Num,
    /// Magnet power, W.
    pub magnet_power_w: Num,
    /// Motor energy since the run started, J.
    pub motor_energy_j: Num,
    /// Magnet energy since the run started, J.
    pub magnet_energy_j: Num,
    /// Reference rolling angle phi_ref, rad.
    pub phi_ref: Num,
    /// The rolling angle psi that the measured joints imply (kinematics), rad.
    pub psi: Num,
    /// Distance travelled along the ground, mm: the simulator's truth, valid when has_truth (0 on hardware).
    pub travel_mm: Num,
    /// True when phi_true is valid (simulation).
    pub has_truth: bool,
    /// True rolling angle phi from the simulator, rad; meaningful only when has_truth.
    pub phi_true: Num,
    /// Magnets commanded this cycle (bit 0: magnet 0, bit 1: magnet 1).
    pub magnets: u8,
    /// The latched fault's bit, plus LINK_LOST (bit 0) while samples are stale.
    pub fault_flags: u32,
    /// Periods missed (overruns, skipped deadlines) since the run started.
    pub missed_cycles: u64,
    /// Board samples lost on the link (sequence gaps) since the run started.
    pub samples_lost: u64,
    /// Sequence number of the board sample used this cycle.
    pub board_seq: u32,
    /// Board clock of that sample, us (wraps).
    pub board_time_us: u32,
    /// The last command sequence number the board had applied.
    pub board_last_command_seq: u32,
    /// Raw potentiometer ADC counts.
    pub raw_pots: [u16; 3],
    /// Raw motor-shunt ADC counts.
    pub raw_motor_shunt: u16,
    /// Raw magnet-shunt ADC counts.
    pub raw_magnet_shunt: u16,
    /// Raw board status word.
    pub board_status: u16,
    /// Duty sent on the wire (signed, board full scale).
    pub cmd_duty: [i16; 3],
    /// SAMPLEs received since the previous one the loop took, this one included.
    pub board_received: u32,
    /// SAMPLEs missing by sequence number before the sample used.
    pub board_lost: u32,
    /// Frames from the board rejected for their CRC, since the link opened.
    pub link_crc_errors: u32,
    /// Other receive errors (COBS, length, type), since the link opened.
    pub link_frame_errors: u32,
    /// Board resets seen, since the link opened.
    pub link_board_resets: u32,
    /// Re-handshakes after a lost link, since the link opened.
    pub link_reconnects: u32,
    /// What this cycle's board read brought: 0 a new sample (the raw and board fields are this cycle's), 1 nothing new (they repeat the last), 2 the read failed.
    pub read_outcome: u8,
    /// Why the read failed: 0 none, 1 Timeout, 2 Framing, 3 Checksum, 4 Disconnected, 5 Protocol, 6 Io.
    pub read_error: u8,
    /// Why this cycle's command could not be written (same codes as read_error).
    pub write_error: u8,
}

impl Message for StateMessage {
    const TOPIC: &'static str = "/rdb/state";
    const SCHEMA_NAME: &'static str = "rdb.State";
    const KIND: &'static str = "state";
}

impl From<&State> for StateMessage {
    fn from(s: &State) -> Self {
        StateMessage {
            run_id: s.run_id,
            cycle: s.cycle,
            t_ns: s.t_ns,
            t_run_ns: s.t_run_ns,
            t: Num(s.t_run_ns as f64 * 1e-9),
            mode: Cow::Borrowed(Mode::from_u8(s.mode).map(Mode::name).unwrap_or("Unknown")),
            mode_code: s.mode,
            theta_ref: nums(&s.theta_ref),
            theta_meas: nums(&s.theta_meas),
            error: nums(&s.error),
            duty: f32_nums(&s.duty),
            kp: f32_nums(&s.kp),
            motor_current_a: Num(s.motor_current_a),
            magnet_current_a: Num(s.magnet_current_a),
            motor_power_w: Num(s.motor_power_w),
            magnet_power_w: Num(s.magnet_power_w),
            motor_energy_j: Num(s.motor_energy_j),
            magnet_energy_j: Num(s.magnet_energy_j),
            phi_ref: Num(s.phi_ref),
            psi: Num(s.psi),
            travel_mm: Num(s.travel_mm),
            has_truth: s.has_truth != 0,
            phi_true: Num(s.phi_true),
            magnets: s.magnets,
            fault_flags: s.fault_flags,
            missed_cycles: s.missed_cycles,
            samples_lost: s.samples_lost,
            board_seq: s.board_seq,
            board_time_us: s.board_time_us,
            board_last_command_seq: s.board_last_command_seq,
            raw_pots: s.raw_pots,
            raw_motor_shunt: s.raw_motor_shunt,
            raw_magnet_shunt: s.raw_magnet_shunt,
            board_status: s.board_status,
            cmd_duty: s.cmd_duty,
            board_received: s.board_received,
            board_lost: s.board_lost,
            link_crc_errors: s.link_crc_errors,
            link_frame_errors: s.link_frame_errors,
            link_board_resets: s.link_board_resets,
            link_reconnects: s.link_reconnects,
            read_outcome: s.read_outcome,
            read_error: s.read_error,
            write_error: s.write_error,
        }
    }
}

/// The recorded State (replay). `t` and `mode` are derived fields and not
/// read; `timing` is zero (it travels in the [`TimingMessage`]).
impl From<&StateMessage> for State {
    fn from(m: &StateMessage) -> Self {
        let f32s = |a: &[Num; 3]| a.map(|x| x.0 as f32);
        State {
            run_id: m.run_id,
            cycle: m.cycle,
            t_ns: m.t_ns,
            t_run_ns: m.t_run_ns,
            theta_ref: m.theta_ref.map(|x| x.0),
            theta_meas: m.theta_meas.map(|x| x.0),
            error: m.error.map(|x| x.0),
            motor_current_a: m.motor_current_a.0,
            magnet_current_a: m.magnet_current_a.0,
            motor_power_w: m.motor_power_w.0,
            magnet_power_w: m.magnet_power_w.0,
            motor_energy_j: m.motor_energy_j.0,
            magnet_energy_j: m.magnet_energy_j.0,
            phi_ref: m.phi_ref.0,
            psi: m.psi.0,
            travel_mm: m.travel_mm.0,
            phi_true: m.phi_true.0,
            timing: CycleTiming::default(),
            missed_cycles: m.missed_cycles,
            samples_lost: m.samples_lost,
            duty: f32s(&m.duty),
            kp: f32s(&m.kp),
            fault_flags: m.fault_flags,
            board_seq: m.board_seq,
            board_time_us: m.board_time_us,
            board_last_command_seq: m.board_last_command_seq,
            board_received: m.board_received,
            board_lost: m.board_lost,
            link_crc_errors: m.link_crc_errors,
            link_frame_errors: m.link_frame_errors,
            link_board_resets: m.link_board_resets,
            link_reconnects: m.link_reconnects,
            raw_pots: m.raw_pots,
            raw_motor_shunt: m.raw_motor_shunt,
            raw_magnet_shunt: m.raw_magnet_shunt,
            board_status: m.board_status,
            cmd_duty: m.cmd_duty,
            mode: m.mode_code,
            magnets: m.magnets,
            has_truth: m.has_truth.into(),
            read_outcome: m.read_outcome,
            read_error: m.read_error,
            write_error: m.write_error,
        }
    }
}

/// rdbd's loop timing of one cycle, ns: this cycle's wake latency, read, update and write; the previous cycle's publish.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct TimingMessage {
    /// Cycle index since the run started (the state message of the same cycle).
    pub cycle: u64,
    /// Host CLOCK_MONOTONIC at this cycle's wake-up, ns.
    pub t_ns: u64,
    /// Wake-up time minus the absolute deadline, ns.
    pub wake_latency_ns: u64,
    /// Sense phase: board read and calibration, ns.
    pub read_ns: u64,
    /// Decide phase: requests, safety and the controller update, ns.
    pub update_ns: u64,
    /// Act phase: board write, ns.
    pub write_ns: u64,
    /// The previous cycle's publish of its state (into the bus thread's ring), ns.
    pub publish_ns: u64,
    /// Periods missed since the run started.
    pub missed_cycles: u64,
}

impl Message for TimingMessage {
    const TOPIC: &'static str = "/rdb/timing";
    const SCHEMA_NAME: &'static str = "rdb.Timing";
    const KIND: &'static str = "timing";
}

impl From<&State> for TimingMessage {
    fn from(s: &State) -> Self {
        TimingMessage {
            cycle: s.cycle,
            t_ns: s.t_ns,
            wake_latency_ns: s.timing.wake_latency_ns,
            read_ns: s.timing.read_ns,
            update_ns: s.timing.update_ns,
            write_ns: s.timing.write_ns,
            publish_ns: s.timing.publish_ns,
            missed_cycles: s.missed_cycles,
        }
    }
}

impl From<&TimingMessage> for CycleTiming {
    fn from(m: &TimingMessage) -> Self {
        CycleTiming {
            wake_latency_ns: m.wake_latency_ns,
            read_ns: m.read_ns,
            update_ns: m.update_ns,
            write_ns: m.write_ns,
            publish_ns: m.publish_ns,
        }
    }
}

/// Who published an event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
// `type` beside schemars' `oneOf` of consts: readers that only look at the type see a string.
#[schemars(inline, extend("type" = "string"))]
pub enum Source {
    /// The daemon.
    #[serde(rename = "rdbd")]
    Rdbd,
    /// rdb-log itself (its Gap events).
    #[serde(rename = "rdb-log")]
    RdbLog,
}

/// An event (rdb::Event::v2) from rdbd, or a Gap event of rdb-log's own. Field use per kind: docs/ipc.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EventMessage<'a> {
    /// Who published it: rdbd, or rdb-log for its own Gap events.
    pub source: Source,
    /// The kind by name (RunStart, RunEnd, ModeChange, Fault, Gap, ControlAck, RunInfo, Message; Unknown for a newer kind_code).
    pub kind: Cow<'a, str>,
    /// The kind as its wire byte.
    pub kind_code: u8,
    /// The run it belongs to.
    pub run_id: u64,
    /// Cycle index at which it happened.
    pub cycle: u64,
    /// Host CLOCK_MONOTONIC, ns.
    pub t_ns: u64,
    /// Kind-specific integer (request id, first missing cycle, IPC version).
    pub aux: u64,
    /// Kind-specific numbers.
    pub values: [Num; 4],
    /// Kind-specific code (fault bits, end reason, old mode, request kind, cycles missing).
    pub code: u32,
    /// Event sequence number of the publisher.
    pub seq: u32,
    /// Kind-specific key (run document, new mode, response status, level).
    pub key: u8,
    /// RunInfo: index of this part (0-based).
    pub part: u16,
    /// RunInfo: number of parts of this document.
    pub parts: u16,
    /// Text (trajectory name, document chunk, description).
    pub text: Cow<'a, str>,
}

impl Message for EventMessage<'_> {
    const TOPIC: &'static str = "/rdb/events";
    const SCHEMA_NAME: &'static str = "rdb.Event";
    const KIND: &'static str = "event";
}

/// The recorded Event (replay): every field back, `text` truncated to the
/// event's capacity as it was when published.
impl From<&EventMessage<'_>> for Event {
    fn from(m: &EventMessage<'_>) -> Self {
        let mut e = Event::new(EventKind::Gap, m.run_id, m.cycle, m.t_ns);
        e.kind = m.kind_code;
        e.aux = m.aux;
        e.values = m.values.map(|x| x.0);
        e.code = m.code;
        e.seq = m.seq;
        e.key = m.key;
        e.part = m.part;
        e.parts = m.parts;
        e.set_text(&m.text);
        e
    }
}

impl<'a> EventMessage<'a> {
    /// The message of `e`, borrowing its text.
    pub fn new(e: &'a Event, source: Source) -> Self {
        let kind = EventKind::from_u8(e.kind)
            .map(EventKind::name)
            .unwrap_or("Unknown");
        EventMessage {
            source,
            kind: Cow::Borrowed(kind),
            kind_code: e.kind,
            run_id: e.run_id,
            cycle: e.cycle,
            t_ns: e.t_ns,
            aux: e.aux,
            values: e.values.map(Num),
            code: e.code,
            seq: e.seq,
            key: e.key,
            part: e.part,
            parts: e.parts,
            text: Cow::Borrowed(e.text()),
        }
    }
}

/// The JSON Schema (draft 2020-12) of `M`, titled [`Message::SCHEMA_NAME`],
/// descriptions from the struct's doc comments.
pub fn json_schema<M: Message>() -> String {
    let mut schema = schemars::schema_for!(M);
    schema.insert("title".into(), M::SCHEMA_NAME.into());
    schema.to_value().to_string()
}

/// Writes `msg` as one JSON object into `out` (cleared first). Allocates only
/// while `out` grows to a message's size.
pub fn write_json<M: Message>(msg: &M, out: &mut Vec<u8>) -> serde_json::Result<()> {
    out.clear();
    serde_json::to_writer(out, msg)
}

/// Why a JSON message could not be read back.
#[derive(Debug)]
pub struct DecodeError {
    /// Message kind ([`Message::KIND`]).
    pub message: &'static str,
    /// The field, with the index into an array (`theta_ref[2]`); empty when
    /// the message as a whole is wrong (not JSON, not an object).
    pub field: String,
    /// What was wrong (serde's message, with the column in the JSON text).
    pub problem: String,
}

impl std::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        if !self.field.is_empty() {
            write!(f, "field {:?} of ", self.field)?;
        }
        write!(f, "a {} message: {}", self.message, self.problem)
    }
}

impl std::error::Error for DecodeError {}

/// Reads one message of type `M` from its JSON text. Unknown fields are
/// ignored; a missing field, a wrong type or an integer out of range is a
/// [`DecodeError`] naming the field.
pub fn from_json<M: Message + DeserializeOwned>(json: &[u8]) -> Result<M, DecodeError> {
    let mut de = serde_json::Deserializer::from_slice(json);
    let error = |field: String, e: serde_json::Error| DecodeError {
        message: M::KIND,
        field,
        problem: e.to_string(),
    };
    let m: M = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let e = e.into_inner();
        // A missing field is reported at the object that lacks it; `?` means
        // the error came while reading a key (broken JSON).
        let field = match path.as_str() {
            "." => missing_field(&e).unwrap_or_default(),
            "?" => String::new(),
            _ => path,
        };
        error(field, e)
    })?;
    de.end().map_err(|e| error(String::new(), e))?;
    Ok(m)
}

/// The name in serde's "missing field `name`" message.
fn missing_field(e: &serde_json::Error) -> Option<String> {
    let text = e.to_string();
    let rest = text.strip_prefix("missing field `")?;
    Some(rest.split('`').next()?.to_owned())
}
