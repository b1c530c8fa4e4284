//! The messages rdb-log writes: JSON objects described by JSON Schemas
//! (MCAP `message_encoding = "json"`, `schema encoding = "jsonschema"`), which
//! Foxglove, PlotJuggler and Python's `mcap` + `json` decode without plugins.
//!
//! Each message is one struct ([`StateMessage`], [`TimingMessage`],
//! [`EventMessage`], [`SceneMessage`]) and its [`Message`] impl (topic,
//! schema name): serde writes and reads it, schemars derives its JSON Schema
//! (draft 2020-12) from the same fields and their doc comments, and the CSV
//! export flattens the same JSON, so writer, schema, reader and CSV cannot
//! disagree. rdb-bridge sends the same messages with the same schemas live.
//! The scene ([`SceneBuilder`]) draws the robot from `model::scene`.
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

/// Cycles between two scene messages: every cycle whose index is a multiple
/// of this gets one (≈ 30 Hz at 1 kHz). A picture at 1 kHz would be 30
/// times the bytes of no use to an eye (docs/foxglove.md).
pub const SCENE_EVERY_CYCLES: u64 = 33;

/// The scene's frame of reference (`frame_id`): x along the ground, y up,
/// metres; the robot's contact with the ground at x = 0.
pub const SCENE_FRAME: &str = "rdb_ground";

/// How far to the right of the measured robot the reference pose stands, mm.
pub const SCENE_REFERENCE_OFFSET_MM: f64 = model::scene::REFERENCE_OFFSET_MM;

/// The scene's ids of its entities: the ground, the measured pose, the reference pose.
pub const SCENE_ENTITIES: [&str; 3] = ["ground", "measured", "reference"];

/// A time as Foxglove's JSON messages write it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneTime {
    /// Seconds since the Unix epoch.
    pub sec: u64,
    /// Nanoseconds, 0..1e9.
    pub nsec: u32,
}

impl SceneTime {
    /// `ns` since the Unix epoch.
    pub fn from_ns(ns: u64) -> SceneTime {
        SceneTime {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// A point or vector, metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneVector {
    /// x, m (along the ground).
    pub x: f64,
    /// y, m (up).
    pub y: f64,
    /// z, m (0: the robot is planar).
    pub z: f64,
}

/// An orientation as a quaternion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneQuaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl SceneQuaternion {
    /// A turn by `angle` (rad) about z.
    pub fn about_z(angle: f64) -> SceneQuaternion {
        let (s, c) = (angle / 2.0).sin_cos();
        SceneQuaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }
}

/// A position and orientation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct ScenePose {
    /// Position, m.
    pub position: SceneVector,
    /// Orientation.
    pub orientation: SceneQuaternion,
}

impl ScenePose {
    /// At `position`, turned by `angle` (rad) about z.
    pub fn at(position: SceneVector, angle: f64) -> ScenePose {
        ScenePose {
            position,
            orientation: SceneQuaternion::about_z(angle),
        }
    }
}

/// A colour, each component 0..1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneColor {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Alpha (opacity).
    pub a: f64,
}

/// A polyline (foxglove.LinePrimitive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneLine {
    /// 0 line strip (connected points), 1 line loop, 2 line list (pairs).
    #[serde(rename = "type")]
    pub kind: u8,
    /// Origin of the points.
    pub pose: ScenePose,
    /// Width in screen pixels (scale_invariant).
    pub thickness: f64,
    /// True: thickness is in pixels.
    pub scale_invariant: bool,
    /// The points, m.
    pub points: Vec<SceneVector>,
    /// Colour of the whole line.
    pub color: SceneColor,
    /// Per-point colours (empty: `color`).
    pub colors: Vec<SceneColor>,
    /// Indices into points (empty: all in order).
    pub indices: Vec<u32>,
}

/// A sphere (foxglove.SpherePrimitive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneSphere {
    /// Centre.
    pub pose: ScenePose,
    /// Diameter along each axis, m.
    pub size: SceneVector,
    /// Colour.
    pub color: SceneColor,
}

/// An arrow from its pose along its x axis (foxglove.ArrowPrimitive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneArrow {
    /// Tail, and the direction as a turn of +x.
    pub pose: ScenePose,
    /// Shaft length, m.
    pub shaft_length: f64,
    /// Shaft diameter, m.
    pub shaft_diameter: f64,
    /// Head length, m.
    pub head_length: f64,
    /// Head diameter, m.
    pub head_diameter: f64,
    /// Colour.
    pub color: SceneColor,
}

/// A label (foxglove.TextPrimitive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneText {
    /// Where the text is.
    pub pose: ScenePose,
    /// True: always faces the camera.
    pub billboard: bool,
    /// Font size (pixels when scale_invariant).
    pub font_size: f64,
    /// True: font_size is in pixels.
    pub scale_invariant: bool,
    /// Colour.
    pub color: SceneColor,
    /// The text.
    pub text: String,
}

/// A key and its value.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneKeyValue {
    /// Key.
    pub key: Cow<'static, str>,
    /// Value.
    pub value: String,
}

/// A primitive kind the scene never uses (cubes, cylinders, triangles,
/// models): its lists are always empty.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneUnused {}

/// A deletion (foxglove.SceneEntityDeletion); the scene sends none, each
/// entity replaces the one of its id.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneDeletion {
    /// Entities older than this are deleted.
    pub timestamp: SceneTime,
    /// 0: the entity `id`, 1: all.
    #[serde(rename = "type")]
    pub kind: u8,
    /// The entity to delete.
    pub id: String,
}

/// One thing drawn (foxglove.SceneEntity): the ground, the measured pose or the reference pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneEntity {
    /// Wall-clock time of the cycle drawn.
    pub timestamp: SceneTime,
    /// Frame of reference: rdb_ground.
    pub frame_id: Cow<'static, str>,
    /// ground, measured or reference: each replaces the previous entity of its id.
    pub id: Cow<'static, str>,
    /// Zero: shown until replaced.
    pub lifetime: SceneTime,
    /// False.
    pub frame_locked: bool,
    /// What was drawn, in degrees and mm: cycle, theta_deg, phi_deg, L_mm, psi_deg, grounded_link, robot.
    pub metadata: Vec<SceneKeyValue>,
    /// The CG offset vector, from the rolling centre (its tail) to the CG.
    pub arrows: Vec<SceneArrow>,
    /// Unused (empty).
    #[schemars(extend("maxItems" = 0))]
    pub cubes: Vec<SceneUnused>,
    /// Joints 1..3, then the CG.
    pub spheres: Vec<SceneSphere>,
    /// Unused (empty).
    #[schemars(extend("maxItems" = 0))]
    pub cylinders: Vec<SceneUnused>,
    /// A pose: links 0..3 (closed outlines: rim arc and chord), then foot one and foot two. The ground: its line, then its tick marks.
    pub lines: Vec<SceneLine>,
    /// Unused (empty).
    #[schemars(extend("maxItems" = 0))]
    pub triangles: Vec<SceneUnused>,
    /// A label naming the pose and its angles in degrees.
    pub texts: Vec<SceneText>,
    /// Unused (empty).
    #[schemars(extend("maxItems" = 0))]
    pub models: Vec<SceneUnused>,
}

/// The robot drawn in the plane (foxglove.SceneUpdate), every 33rd cycle: the measured pose (theta_meas rolled to psi) with its contact at x = 0, the reference pose (theta_ref rolled to phi_ref) 0.25 m to its right, the ground; metres, frame rdb_ground (x along the ground, y up).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneMessage {
    /// Entities to delete: none (each entity replaces the one of its id).
    pub deletions: Vec<SceneDeletion>,
    /// The entities: ground, measured, reference.
    pub entities: Vec<SceneEntity>,
}

impl Message for SceneMessage {
    const TOPIC: &'static str = "/rdb/scene";
    // Foxglove's 3D panel draws a channel of this schema name.
    const SCHEMA_NAME: &'static str = "foxglove.SceneUpdate";
    const KIND: &'static str = "scene";
}

/// mm to m, rounded to 0.01 mm: shorter JSON, far below what a screen
/// shows. `+ 0.0` writes −0 as 0.
fn metres(mm: f64) -> f64 {
    (mm * 100.0).round() / 100_000.0 + 0.0
}

fn point(p: model::Vector2<f64>) -> SceneVector {
    SceneVector {
        x: metres(p.x),
        y: metres(p.y),
        z: 0.0,
    }
}

const IDENTITY: SceneQuaternion = SceneQuaternion {
    x: 0.0,
    y: 0.0,
    z: 0.0,
    w: 1.0,
};

fn origin() -> ScenePose {
    ScenePose {
        position: SceneVector::default(),
        orientation: IDENTITY,
    }
}

fn line(kind: u8, points: Vec<SceneVector>, thickness: f64, color: SceneColor) -> SceneLine {
    SceneLine {
        kind,
        pose: origin(),
        thickness,
        scale_invariant: true,
        points,
        color,
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn sphere(at: model::Vector2<f64>, diameter_mm: f64, color: SceneColor) -> SceneSphere {
    let d = metres(diameter_mm);
    SceneSphere {
        pose: ScenePose::at(point(at), 0.0),
        size: SceneVector { x: d, y: d, z: d },
        color,
    }
}

fn colour(r: f64, g: f64, b: f64, a: f64) -> SceneColor {
    SceneColor { r, g, b, a }
}

fn kv(key: &'static str, value: String) -> SceneKeyValue {
    SceneKeyValue {
        key: Cow::Borrowed(key),
        value,
    }
}

fn degrees3(a: &[f64; 3]) -> String {
    format!(
        "[{:.2},{:.2},{:.2}]",
        a[0].to_degrees(),
        a[1].to_degrees(),
        a[2].to_degrees()
    )
}

/// How one pose is coloured.
struct Style {
    links: SceneColor,
    feet: SceneColor,
    joints: SceneColor,
    cg: SceneColor,
}

fn empty_entity(id: &'static str, stamp: SceneTime) -> SceneEntity {
    SceneEntity {
        timestamp: stamp,
        frame_id: Cow::Borrowed(SCENE_FRAME),
        id: Cow::Borrowed(id),
        lifetime: SceneTime::default(),
        frame_locked: false,
        metadata: Vec::new(),
        arrows: Vec::new(),
        cubes: Vec::new(),
        spheres: Vec::new(),
        cylinders: Vec::new(),
        lines: Vec::new(),
        triangles: Vec::new(),
        texts: Vec::new(),
        models: Vec::new(),
    }
}

/// The entity of one pose; with no pose (an angle not finite) an entity
/// without primitives, so that the last picture does not linger.
fn pose_entity(
    id: &'static str,
    stamp: SceneTime,
    pose: Option<&model::scene::RobotPose>,
    label: &str,
    style: &Style,
) -> SceneEntity {
    let mut e = empty_entity(id, stamp);
    let Some(p) = pose else {
        e.metadata
            .push(kv("drawn", "no (an angle is not finite)".into()));
        return e;
    };
    for outline in &p.links {
        e.lines.push(line(
            0,
            outline.iter().map(|q| point(*q)).collect(),
            2.0,
            style.links,
        ));
    }
    for foot in &p.feet {
        e.lines.push(line(
            0,
            foot.iter().map(|q| point(*q)).collect(),
            4.0,
            style.feet,
        ));
    }
    for j in p.joints {
        e.spheres.push(sphere(j, 6.0, style.joints));
    }
    e.spheres.push(sphere(p.cg, 8.0, style.cg));
    let v = p.offset_vector();
    let length = metres(v.norm());
    e.arrows.push(SceneArrow {
        pose: ScenePose::at(point(p.centre), v.y.atan2(v.x)),
        shaft_length: length * 0.7,
        shaft_diameter: 0.001,
        head_length: length * 0.3,
        head_diameter: 0.0025,
        color: style.cg,
    });
    let r = (p.centre - p.contact).norm();
    let above = p.contact + model::Vector2::new(0.0, 2.0 * r + 40.0);
    e.texts.push(SceneText {
        pose: ScenePose::at(point(above), 0.0),
        billboard: true,
        font_size: 14.0,
        scale_invariant: true,
        color: style.links,
        text: format!(
            "{label}  θ {:.1}° {:.1}° {:.1}°  φ {:.1}°  L {:.2} mm  ψ {:.1}°",
            p.theta[0].to_degrees(),
            p.theta[1].to_degrees(),
            p.theta[2].to_degrees(),
            p.phi.to_degrees(),
            p.offset.length,
            p.offset.angle.to_degrees()
        ),
    });
    e.metadata.extend([
        kv("theta_deg", degrees3(&p.theta)),
        kv("phi_deg", format!("{:.3}", p.phi.to_degrees())),
        kv("L_mm", format!("{:.3}", p.offset.length)),
        kv("psi_deg", format!("{:.3}", p.offset.angle.to_degrees())),
        kv("grounded_link", p.grounded.to_string()),
    ]);
    e
}

/// Builds the scene messages of a stream (rdb-log's files, rdb-bridge): it
/// follows the runs' events for the robot description rdbd ran with (the
/// `robot` RunInfo document), and draws the default robot until one comes
/// or when one does not parse (saying so once).
#[derive(Debug, Clone)]
pub struct SceneBuilder {
    kin: model::Kinematics,
    robot: String,
    description: ipc::RunDocument,
}

impl Default for SceneBuilder {
    fn default() -> Self {
        SceneBuilder::new()
    }
}

impl SceneBuilder {
    /// Draws the default robot (`robots/rdb.toml`) until a run says otherwise.
    pub fn new() -> SceneBuilder {
        SceneBuilder {
            kin: model::Kinematics::new(&model::Robot::default_rdb()),
            robot: "default".into(),
            description: ipc::RunDocument::new(ipc::RunInfoKey::Robot),
        }
    }

    /// The robot drawn: `default`, or the name in the run's description.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// Takes one of rdbd's events: a new run starts from the default robot,
    /// its `robot` RunInfo document (once complete) replaces it.
    pub fn on_event(&mut self, e: &Event) {
        let news = self.description.on_event(e);
        if news.new_run {
            self.kin = model::Kinematics::new(&model::Robot::default_rdb());
            self.robot = "default".into();
        }
        let Some(text) = news.complete else {
            return;
        };
        match model::Robot::from_toml_str(&text) {
            Ok(robot) => {
                self.kin = model::Kinematics::new(&robot);
                self.robot = robot.name;
            }
            Err(error) => tracing::warn!(
                run_id = e.run_id,
                %error,
                "the run's robot description does not parse: the scene draws the default robot"
            ),
        }
    }

    /// Whether state `s` gets a scene ([`SCENE_EVERY_CYCLES`]).
    pub fn due(s: &State) -> bool {
        s.cycle % SCENE_EVERY_CYCLES == 0
    }

    /// The measured pose of `s`: θ_meas rolled to ψ in the frame rdbd
    /// measured ψ in (the link grounded at φ_ref), contact at x = 0 (mm).
    pub fn measured(&self, s: &State) -> Option<model::scene::RobotPose> {
        model::scene::measured_pose(&self.kin, &s.theta_meas, s.psi, s.phi_ref, 0.0)
    }

    /// The reference pose of `s`: θ_ref rolled to φ_ref, contact at
    /// x = [`SCENE_REFERENCE_OFFSET_MM`].
    pub fn reference(&self, s: &State) -> Option<model::scene::RobotPose> {
        model::scene::pose(
            &self.kin,
            &s.theta_ref,
            s.phi_ref,
            SCENE_REFERENCE_OFFSET_MM,
        )
    }

    /// The scene of state `s`, stamped `wall_ns` (its log time).
    pub fn build(&self, s: &State, wall_ns: u64) -> SceneMessage {
        let stamp = SceneTime::from_ns(wall_ns);
        let measured = self.measured(s);
        let reference = self.reference(s);
        let mut ground = empty_entity(SCENE_ENTITIES[0], stamp);
        let (from, to) = (-180.0, SCENE_REFERENCE_OFFSET_MM + 180.0);
        let grey = colour(0.45, 0.45, 0.45, 1.0);
        ground.lines.push(line(
            0,
            vec![
                point(model::Vector2::new(from, 0.0)),
                point(model::Vector2::new(to, 0.0)),
            ],
            2.0,
            grey,
        ));
        let phi = if s.psi.is_finite() { s.psi } else { s.phi_ref };
        let ticks = model::scene::ground_ticks(
            self.kin.rolling_radius(),
            phi,
            from,
            to,
            model::scene::GROUND_TICK_MM,
        );
        ground.lines.push(line(
            2,
            ticks
                .iter()
                .flat_map(|&x| {
                    [
                        point(model::Vector2::new(x, 0.0)),
                        point(model::Vector2::new(x, -8.0)),
                    ]
                })
                .collect(),
            1.0,
            grey,
        ));
        let mut m = pose_entity(
            SCENE_ENTITIES[1],
            stamp,
            measured.as_ref(),
            "measured",
            &Style {
                links: colour(0.10, 0.45, 0.85, 1.0),
                feet: colour(0.15, 0.15, 0.15, 1.0),
                joints: colour(0.15, 0.15, 0.15, 1.0),
                cg: colour(0.85, 0.10, 0.10, 1.0),
            },
        );
        let mut r = pose_entity(
            SCENE_ENTITIES[2],
            stamp,
            reference.as_ref(),
            "reference",
            &Style {
                links: colour(0.5, 0.5, 0.5, 0.45),
                feet: colour(0.5, 0.5, 0.5, 0.45),
                joints: colour(0.5, 0.5, 0.5, 0.45),
                cg: colour(0.85, 0.4, 0.4, 0.45),
            },
        );
        for e in [&mut m, &mut r] {
            e.metadata.insert(0, kv("cycle", s.cycle.to_string()));
            e.metadata.push(kv("robot", self.robot.clone()));
        }
        SceneMessage {
            deletions: Vec::new(),
            entities: vec![ground, m, r],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    fn state(cycle: u64) -> State {
        let deg = f64::to_radians;
        State {
            run_id: 7,
            cycle,
            theta_meas: [deg(118.0), deg(125.0), deg(121.0)],
            psi: deg(100.0),
            theta_ref: [deg(119.0), deg(124.0), deg(121.5)],
            phi_ref: deg(101.0),
            ..State::default()
        }
    }

    fn encode(m: &SceneMessage) -> Vec<u8> {
        let mut buf = Vec::new();
        write_json(m, &mut buf).unwrap();
        buf
    }

    fn entity<'a>(m: &'a SceneMessage, id: &str) -> &'a SceneEntity {
        m.entities.iter().find(|e| e.id == id).unwrap()
    }

    #[test]
    fn the_scene_schema_is_foxglove_scene_update_and_self_contained() {
        assert_eq!(SceneMessage::SCHEMA_NAME, "foxglove.SceneUpdate");
        assert_eq!(SceneMessage::TOPIC, "/rdb/scene");
        let text = json_schema::<SceneMessage>();
        assert!(!text.contains("$ref") && !text.contains("$defs"), "{text}");
        let schema: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(schema["title"], "foxglove.SceneUpdate");
        let entity = &schema["properties"]["entities"]["items"];
        // What Foxglove's own schema requires of an entity, in its order.
        let required: Vec<&str> = entity["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        assert_eq!(
            required,
            [
                "timestamp",
                "frame_id",
                "id",
                "lifetime",
                "frame_locked",
                "metadata",
                "arrows",
                "cubes",
                "spheres",
                "cylinders",
                "lines",
                "triangles",
                "texts",
                "models"
            ]
        );
        let line = &entity["properties"]["lines"]["items"]["required"];
        assert_eq!(
            line,
            &serde_json::json!([
                "type",
                "pose",
                "thickness",
                "scale_invariant",
                "points",
                "color",
                "colors",
                "indices"
            ])
        );
        for (name, p) in entity["properties"].as_object().unwrap() {
            assert!(
                p["description"].is_string(),
                "entity.{name} has no description"
            );
        }
    }

    #[test]
    fn the_outlines_are_the_model_s_in_metres_and_read_back() {
        let b = SceneBuilder::new();
        let s = state(66);
        assert!(SceneBuilder::due(&s) && !SceneBuilder::due(&state(67)));
        let m = b.build(&s, 1_700_000_000_123_456_789);
        let json = encode(&m);
        // ≈ 13 KB (≈ 2 KB compressed, 64 bytes per cycle on disk): docs/foxglove.md.
        assert!(json.len() < 15_000, "{} bytes", json.len());
        let back: SceneMessage = from_json(&json).unwrap();
        assert_eq!(back, m);
        let kin = model::Kinematics::new(&model::Robot::default_rdb());
        let g = model::kinematics::psi_link(s.phi_ref);
        for (id, theta, phi, x, g) in [
            ("measured", s.theta_meas, s.psi, 0.0, g),
            (
                "reference",
                s.theta_ref,
                s.phi_ref,
                SCENE_REFERENCE_OFFSET_MM,
                model::kinematics::grounded_link(s.phi_ref),
            ),
        ] {
            let want = model::scene::pose_on(&kin, &theta, g, phi, x).unwrap();
            let e = entity(&back, id);
            assert_eq!(e.frame_id, SCENE_FRAME);
            assert_eq!(
                e.timestamp,
                SceneTime {
                    sec: 1_700_000_000,
                    nsec: 123_456_789
                }
            );
            assert_eq!(e.lines.len(), 6, "4 links and 2 feet");
            for (line, outline) in e.lines.iter().zip(&want.links) {
                assert_eq!(line.points.len(), outline.len());
                for (p, q) in line.points.iter().zip(outline) {
                    assert!(
                        (p.x - q.x / 1000.0).abs() <= 5e-6 && (p.y - q.y / 1000.0).abs() <= 5e-6
                    );
                }
            }
            let cycle = &e.metadata[0];
            assert_eq!((&*cycle.key, cycle.value.as_str()), ("cycle", "66"));
            let cg = e.spheres[3].pose.position;
            assert!((cg.x - want.cg.x / 1000.0).abs() <= 5e-6, "{cg:?}");
        }
        assert_eq!(entity(&back, "ground").lines.len(), 2);
    }

    #[test]
    fn no_measurement_empties_its_pose() {
        let b = SceneBuilder::new();
        let mut s = state(0);
        s.theta_meas[1] = f64::NAN;
        let m = b.build(&s, 0);
        let e = entity(&m, "measured");
        assert!(e.lines.is_empty() && e.spheres.is_empty() && e.texts.is_empty());
        assert_eq!(entity(&m, "reference").lines.len(), 6);
        // NaN never reaches the JSON (it would be null where a number is required).
        assert!(!String::from_utf8(encode(&m)).unwrap().contains("null"));
    }

    #[test]
    fn the_run_s_robot_description_is_drawn() {
        let mut robot = model::Robot::default_rdb();
        robot.name = "longer feet".into();
        robot.foot_length = 60.0;
        let mut b = SceneBuilder::new();
        for e in Event::run_info(9, 0, 0, ipc::RunInfoKey::Robot, &robot.to_toml_string()) {
            b.on_event(&e);
        }
        assert_eq!(b.robot(), "longer feet");
        let foot = b.measured(&state(0)).unwrap().feet[0];
        assert!(((foot[1] - foot[0]).norm() - 60.0).abs() < 1e-9);
        // A description that does not parse: the default robot.
        for e in Event::run_info(10, 0, 0, ipc::RunInfoKey::Robot, "radius = 1") {
            b.on_event(&e);
        }
        assert_eq!(b.robot(), "default");
        // Another run starts from the default too.
        for e in Event::run_info(11, 0, 0, ipc::RunInfoKey::Robot, &robot.to_toml_string()) {
            b.on_event(&e);
        }
        assert_eq!(b.robot(), "longer feet");
        b.on_event(&Event::new(EventKind::RunStart, 12, 0, 0));
        assert_eq!(b.robot(), "default");
    }
}
