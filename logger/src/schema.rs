//! The messages rdb-log writes: JSON objects described by JSON Schemas
//! (MCAP `message_encoding = "json"`, `schema encoding = "jsonschema"`), which
//! Foxglove, PlotJuggler and Python's `mcap` + `json` decode without plugins.
//!
//! One list of fields per message ([`visit_state`], [`visit_timing`]) drives
//! the JSON writer, the schema and the CSV columns, so they cannot disagree;
//! [`state_from_json`] reads a State back (replay), pinned by a round-trip test.

use std::io::Write;

use ipc::{Event, EventKind, Mode, State};
use serde_json::Value;

/// MCAP topic of the per-cycle state.
pub const STATE_TOPIC: &str = "/rdb/state";
/// MCAP topic of the loop timing (one message per cycle).
pub const TIMING_TOPIC: &str = "/rdb/timing";
/// MCAP topic of events (rdbd's, and rdb-log's own `Gap`).
pub const EVENTS_TOPIC: &str = "/rdb/events";
/// Schema names.
pub const STATE_SCHEMA: &str = "rdb.State";
/// Schema name of timing messages.
pub const TIMING_SCHEMA: &str = "rdb.Timing";
/// Schema name of event messages.
pub const EVENT_SCHEMA: &str = "rdb.Event";

/// A field's JSON shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Non-negative integer.
    Uint,
    /// Signed integer.
    Int,
    /// Number (NaN and ±inf are written as `null`).
    Number,
    /// true/false.
    Bool,
    /// Text.
    Str,
}

/// Receives the fields of a message in order.
pub trait Visitor {
    /// An unsigned integer.
    fn uint(&mut self, name: &'static str, v: u64);
    /// A signed integer.
    fn int(&mut self, name: &'static str, v: i64);
    /// A number.
    fn num(&mut self, name: &'static str, v: f64);
    /// A boolean.
    fn boolean(&mut self, name: &'static str, v: bool);
    /// A string (no escaping needed: callers pass identifiers).
    fn str(&mut self, name: &'static str, v: &str);
    /// A fixed-length array of unsigned integers.
    fn uints(&mut self, name: &'static str, v: &[u64]);
    /// A fixed-length array of signed integers.
    fn ints(&mut self, name: &'static str, v: &[i64]);
    /// A fixed-length array of numbers.
    fn nums(&mut self, name: &'static str, v: &[f64]);
}

fn f32s(a: &[f32; 3]) -> [f64; 3] {
    // f32 -> f64 is exact, and so is the `as f32` on reading back.
    [a[0] as f64, a[1] as f64, a[2] as f64]
}

/// The fields of a `/rdb/state` message, in order. `t` is run time in seconds
/// (for plotting); `mode` the mode's name, `mode_code` its byte.
pub fn visit_state(s: &State, v: &mut impl Visitor) {
    v.uint("run_id", s.run_id);
    v.uint("cycle", s.cycle);
    v.uint("t_ns", s.t_ns);
    v.uint("t_run_ns", s.t_run_ns);
    v.num("t", s.t_run_ns as f64 * 1e-9);
    v.str(
        "mode",
        Mode::from_u8(s.mode).map(Mode::name).unwrap_or("Unknown"),
    );
    v.uint("mode_code", s.mode as u64);
    v.nums("theta_ref", &s.theta_ref);
    v.nums("theta_meas", &s.theta_meas);
    v.nums("error", &s.error);
    v.nums("duty", &f32s(&s.duty));
    v.nums("kp", &f32s(&s.kp));
    v.num("motor_current_a", s.motor_current_a);
    v.num("magnet_current_a", s.magnet_current_a);
    v.num("motor_power_w", s.motor_power_w);
    v.num("magnet_power_w", s.magnet_power_w);
    v.num("motor_energy_j", s.motor_energy_j);
    v.num("magnet_energy_j", s.magnet_energy_j);
    v.num("phi_ref", s.phi_ref);
    v.num("psi", s.psi);
    v.num("travel_mm", s.travel_mm);
    v.boolean("has_truth", s.has_truth != 0);
    v.num("phi_true", s.phi_true);
    v.uint("magnets", s.magnets as u64);
    v.uint("fault_flags", s.fault_flags as u64);
    v.uint("missed_cycles", s.missed_cycles);
    v.uint("samples_lost", s.samples_lost);
    v.uint("board_seq", s.board_seq as u64);
    v.uint("board_time_us", s.board_time_us as u64);
    v.uint("board_last_command_seq", s.board_last_command_seq as u64);
    v.uints("raw_pots", &s.raw_pots.map(u64::from));
    v.uint("raw_motor_shunt", s.raw_motor_shunt as u64);
    v.uint("raw_magnet_shunt", s.raw_magnet_shunt as u64);
    v.uint("board_status", s.board_status as u64);
    v.ints("cmd_duty", &s.cmd_duty.map(i64::from));
}

/// The fields of a `/rdb/timing` message (from the same State), in order.
pub fn visit_timing(s: &State, v: &mut impl Visitor) {
    v.uint("cycle", s.cycle);
    v.uint("t_ns", s.t_ns);
    v.uint("wake_latency_ns", s.timing.wake_latency_ns);
    v.uint("read_ns", s.timing.read_ns);
    v.uint("update_ns", s.timing.update_ns);
    v.uint("write_ns", s.timing.write_ns);
    v.uint("publish_ns", s.timing.publish_ns);
    v.uint("missed_cycles", s.missed_cycles);
}

/// Writes a message as one JSON object into a reused buffer. No heap after
/// the buffer has grown to a message's size.
pub struct JsonWriter<'a> {
    out: &'a mut Vec<u8>,
    first: bool,
}

impl<'a> JsonWriter<'a> {
    /// Starts `{` in `out` (cleared).
    pub fn new(out: &'a mut Vec<u8>) -> Self {
        out.clear();
        out.push(b'{');
        JsonWriter { out, first: true }
    }

    /// Writes the closing `}`.
    pub fn finish(self) {
        self.out.push(b'}');
    }

    fn key(&mut self, name: &str) {
        if !self.first {
            self.out.push(b',');
        }
        self.first = false;
        self.out.push(b'"');
        self.out.extend_from_slice(name.as_bytes());
        self.out.extend_from_slice(b"\":");
    }

    fn number(&mut self, v: f64) {
        if v.is_finite() {
            // Rust prints the shortest text that parses back to the same f64,
            // without exponent: valid JSON.
            let _ = write!(self.out, "{v}");
        } else {
            self.out.extend_from_slice(b"null");
        }
    }

    /// `"name":[a,b,…]`, each element written by `element`.
    fn array<T>(&mut self, name: &'static str, v: &[T], mut element: impl FnMut(&mut Self, &T)) {
        self.key(name);
        self.out.push(b'[');
        for (i, x) in v.iter().enumerate() {
            if i > 0 {
                self.out.push(b',');
            }
            element(self, x);
        }
        self.out.push(b']');
    }

    /// Writes a raw string field, escaping `"` and `\` and control characters.
    pub fn text(&mut self, name: &'static str, v: &str) {
        self.key(name);
        write_json_string(self.out, v);
    }
}

/// Appends `v` as a JSON string literal.
pub fn write_json_string(out: &mut Vec<u8>, v: &str) {
    out.push(b'"');
    for c in v.chars() {
        match c {
            '"' => out.extend_from_slice(b"\\\""),
            '\\' => out.extend_from_slice(b"\\\\"),
            '\n' => out.extend_from_slice(b"\\n"),
            '\r' => out.extend_from_slice(b"\\r"),
            '\t' => out.extend_from_slice(b"\\t"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => {
                let mut b = [0; 4];
                out.extend_from_slice(c.encode_utf8(&mut b).as_bytes());
            }
        }
    }
    out.push(b'"');
}

impl Visitor for JsonWriter<'_> {
    fn uint(&mut self, name: &'static str, v: u64) {
        self.key(name);
        let _ = write!(self.out, "{v}");
    }
    fn int(&mut self, name: &'static str, v: i64) {
        self.key(name);
        let _ = write!(self.out, "{v}");
    }
    fn num(&mut self, name: &'static str, v: f64) {
        self.key(name);
        self.number(v);
    }
    fn boolean(&mut self, name: &'static str, v: bool) {
        self.key(name);
        self.out
            .extend_from_slice(if v { b"true" } else { b"false" });
    }
    fn str(&mut self, name: &'static str, v: &str) {
        self.text(name, v);
    }
    fn uints(&mut self, name: &'static str, v: &[u64]) {
        self.array(name, v, |w, x| {
            let _ = write!(w.out, "{x}");
        });
    }
    fn ints(&mut self, name: &'static str, v: &[i64]) {
        self.array(name, v, |w, x| {
            let _ = write!(w.out, "{x}");
        });
    }
    fn nums(&mut self, name: &'static str, v: &[f64]) {
        self.array(name, v, |w, x| w.number(*x));
    }
}

/// Collects (name, kind, array length or 0) of every field.
#[derive(Debug, Default)]
pub struct FieldList(pub Vec<(&'static str, Kind, usize)>);

impl Visitor for FieldList {
    fn uint(&mut self, name: &'static str, _: u64) {
        self.0.push((name, Kind::Uint, 0));
    }
    fn int(&mut self, name: &'static str, _: i64) {
        self.0.push((name, Kind::Int, 0));
    }
    fn num(&mut self, name: &'static str, _: f64) {
        self.0.push((name, Kind::Number, 0));
    }
    fn boolean(&mut self, name: &'static str, _: bool) {
        self.0.push((name, Kind::Bool, 0));
    }
    fn str(&mut self, name: &'static str, _: &str) {
        self.0.push((name, Kind::Str, 0));
    }
    fn uints(&mut self, name: &'static str, v: &[u64]) {
        self.0.push((name, Kind::Uint, v.len()));
    }
    fn ints(&mut self, name: &'static str, v: &[i64]) {
        self.0.push((name, Kind::Int, v.len()));
    }
    fn nums(&mut self, name: &'static str, v: &[f64]) {
        self.0.push((name, Kind::Number, v.len()));
    }
}

/// Fields of `/rdb/state`.
pub fn state_fields() -> FieldList {
    let mut f = FieldList::default();
    visit_state(&State::default(), &mut f);
    f
}

/// Fields of `/rdb/timing`.
pub fn timing_fields() -> FieldList {
    let mut f = FieldList::default();
    visit_timing(&State::default(), &mut f);
    f
}

fn kind_schema(k: Kind) -> Value {
    match k {
        Kind::Uint => serde_json::json!({"type": "integer", "minimum": 0}),
        Kind::Int => serde_json::json!({"type": "integer"}),
        Kind::Number => serde_json::json!({"type": ["number", "null"]}),
        Kind::Bool => serde_json::json!({"type": "boolean"}),
        Kind::Str => serde_json::json!({"type": "string"}),
    }
}

/// JSON Schema (draft 2020-12) of a field list.
pub fn json_schema(title: &str, description: &str, fields: &FieldList) -> String {
    let mut props = serde_json::Map::new();
    for (name, kind, len) in &fields.0 {
        let s = if *len == 0 {
            kind_schema(*kind)
        } else {
            serde_json::json!({"type": "array", "items": kind_schema(*kind), "minItems": len, "maxItems": len})
        };
        props.insert((*name).to_owned(), s);
    }
    let required: Vec<&str> = fields.0.iter().map(|f| f.0).collect();
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "required": required,
    })
    .to_string()
}

/// Schema of `/rdb/state` messages.
pub fn state_schema() -> String {
    json_schema(
        STATE_SCHEMA,
        "rdbd per-cycle state (rdb::State::v1). Angles rad, lengths mm, time ns, currents A, power W, energy J, duty -1..1.",
        &state_fields(),
    )
}

/// Schema of `/rdb/timing` messages.
pub fn timing_schema() -> String {
    json_schema(
        TIMING_SCHEMA,
        "rdbd loop timing per cycle, ns: this cycle's wake latency/read/update/write, the previous cycle's publish.",
        &timing_fields(),
    )
}

/// Schema of `/rdb/events` messages.
pub fn event_schema() -> String {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": EVENT_SCHEMA,
        "description": "rdbd events (rdb::Event::v1) and rdb-log's own Gap events (source = rdb-log).",
        "type": "object",
        "properties": {
            "source": {"type": "string"},
            "kind": {"type": "string"},
            "kind_code": {"type": "integer"},
            "run_id": {"type": "integer"},
            "cycle": {"type": "integer"},
            "t_ns": {"type": "integer"},
            "aux": {"type": "integer"},
            "values": {"type": "array", "items": {"type": ["number", "null"]}, "minItems": 4, "maxItems": 4},
            "code": {"type": "integer"},
            "seq": {"type": "integer"},
            "key": {"type": "integer"},
            "part": {"type": "integer"},
            "parts": {"type": "integer"},
            "text": {"type": "string"}
        },
        "required": ["source", "kind", "kind_code", "run_id", "cycle", "t_ns", "aux", "values", "code", "seq", "key", "part", "parts", "text"]
    })
    .to_string()
}

/// Writes a `/rdb/state` message into `out`.
pub fn state_json(s: &State, out: &mut Vec<u8>) {
    let mut w = JsonWriter::new(out);
    visit_state(s, &mut w);
    w.finish();
}

/// Writes a `/rdb/timing` message into `out`.
pub fn timing_json(s: &State, out: &mut Vec<u8>) {
    let mut w = JsonWriter::new(out);
    visit_timing(s, &mut w);
    w.finish();
}

/// Writes a `/rdb/events` message into `out`; `source` is `rdbd` or `rdb-log`.
pub fn event_json(e: &Event, source: &'static str, out: &mut Vec<u8>) {
    let mut w = JsonWriter::new(out);
    w.str("source", source);
    w.str(
        "kind",
        EventKind::from_u8(e.kind)
            .map(EventKind::name)
            .unwrap_or("Unknown"),
    );
    w.uint("kind_code", e.kind as u64);
    w.uint("run_id", e.run_id);
    w.uint("cycle", e.cycle);
    w.uint("t_ns", e.t_ns);
    w.uint("aux", e.aux);
    w.nums("values", &e.values);
    w.uint("code", e.code as u64);
    w.uint("seq", e.seq as u64);
    w.uint("key", e.key as u64);
    w.uint("part", e.part as u64);
    w.uint("parts", e.parts as u64);
    w.text("text", e.text());
    w.finish();
}

/// Why a JSON message could not be read back.
#[derive(Debug, thiserror::Error)]
#[error("field {field:?} of a {message} message: {problem}")]
pub struct DecodeError {
    /// Message kind.
    pub message: &'static str,
    /// Field name.
    pub field: String,
    /// What was wrong.
    pub problem: &'static str,
}

struct Reader<'a> {
    v: &'a Value,
    message: &'static str,
}

impl Reader<'_> {
    fn get(&self, f: &str) -> Result<&Value, DecodeError> {
        self.v.get(f).ok_or_else(|| DecodeError {
            message: self.message,
            field: f.to_owned(),
            problem: "missing",
        })
    }
    fn err(&self, f: &str, problem: &'static str) -> DecodeError {
        DecodeError {
            message: self.message,
            field: f.to_owned(),
            problem,
        }
    }
    fn u(&self, f: &str) -> Result<u64, DecodeError> {
        self.get(f)?
            .as_u64()
            .ok_or_else(|| self.err(f, "not an unsigned integer"))
    }
    fn num(v: &Value) -> Option<f64> {
        if v.is_null() {
            Some(f64::NAN)
        } else {
            v.as_f64()
        }
    }
    fn f(&self, f: &str) -> Result<f64, DecodeError> {
        Self::num(self.get(f)?).ok_or_else(|| self.err(f, "not a number"))
    }
    fn arr<const N: usize, T: Copy + Default>(
        &self,
        f: &str,
        conv: impl Fn(&Value) -> Option<T>,
    ) -> Result<[T; N], DecodeError> {
        let a = self
            .get(f)?
            .as_array()
            .ok_or_else(|| self.err(f, "not an array"))?;
        if a.len() != N {
            return Err(self.err(f, "wrong array length"));
        }
        let mut out = [T::default(); N];
        for (o, x) in out.iter_mut().zip(a) {
            *o = conv(x).ok_or_else(|| self.err(f, "wrong element type"))?;
        }
        Ok(out)
    }
}

/// Reads a `/rdb/state` message back into a State (exact for every field:
/// f64 via shortest round-trip text, f32 via its exact f64 value).
pub fn state_from_json(v: &Value) -> Result<State, DecodeError> {
    let r = Reader {
        v,
        message: "state",
    };
    let narrow = |f: &'static str, x: u64, max: u64| {
        if x <= max {
            Ok(x)
        } else {
            Err(r.err(f, "out of range"))
        }
    };
    let f32v = |x: &Value| Reader::num(x).map(|v| v as f32);
    Ok(State {
        run_id: r.u("run_id")?,
        cycle: r.u("cycle")?,
        t_ns: r.u("t_ns")?,
        t_run_ns: r.u("t_run_ns")?,
        theta_ref: r.arr("theta_ref", Reader::num)?,
        theta_meas: r.arr("theta_meas", Reader::num)?,
        error: r.arr("error", Reader::num)?,
        motor_current_a: r.f("motor_current_a")?,
        magnet_current_a: r.f("magnet_current_a")?,
        motor_power_w: r.f("motor_power_w")?,
        magnet_power_w: r.f("magnet_power_w")?,
        motor_energy_j: r.f("motor_energy_j")?,
        magnet_energy_j: r.f("magnet_energy_j")?,
        phi_ref: r.f("phi_ref")?,
        psi: r.f("psi")?,
        travel_mm: r.f("travel_mm")?,
        phi_true: r.f("phi_true")?,
        timing: Default::default(),
        missed_cycles: r.u("missed_cycles")?,
        samples_lost: r.u("samples_lost")?,
        duty: r.arr("duty", f32v)?,
        kp: r.arr("kp", f32v)?,
        fault_flags: narrow("fault_flags", r.u("fault_flags")?, u32::MAX as u64)? as u32,
        board_seq: narrow("board_seq", r.u("board_seq")?, u32::MAX as u64)? as u32,
        board_time_us: narrow("board_time_us", r.u("board_time_us")?, u32::MAX as u64)? as u32,
        board_last_command_seq: narrow(
            "board_last_command_seq",
            r.u("board_last_command_seq")?,
            u32::MAX as u64,
        )? as u32,
        raw_pots: r.arr("raw_pots", |x| {
            x.as_u64().and_then(|v| u16::try_from(v).ok())
        })?,
        raw_motor_shunt: narrow("raw_motor_shunt", r.u("raw_motor_shunt")?, u16::MAX as u64)?
            as u16,
        raw_magnet_shunt: narrow(
            "raw_magnet_shunt",
            r.u("raw_magnet_shunt")?,
            u16::MAX as u64,
        )? as u16,
        board_status: narrow("board_status", r.u("board_status")?, u16::MAX as u64)? as u16,
        cmd_duty: r.arr("cmd_duty", |x| {
            x.as_i64().and_then(|v| i16::try_from(v).ok())
        })?,
        mode: narrow("mode_code", r.u("mode_code")?, u8::MAX as u64)? as u8,
        magnets: narrow("magnets", r.u("magnets")?, u8::MAX as u64)? as u8,
        has_truth: r
            .get("has_truth")?
            .as_bool()
            .ok_or_else(|| r.err("has_truth", "not a boolean"))? as u8,
        reserved: [0; 3],
    })
}

/// Reads the timing fields of a `/rdb/timing` message into `s.timing`.
pub fn timing_into(v: &Value, s: &mut State) -> Result<(), DecodeError> {
    let r = Reader {
        v,
        message: "timing",
    };
    s.timing.wake_latency_ns = r.u("wake_latency_ns")?;
    s.timing.read_ns = r.u("read_ns")?;
    s.timing.update_ns = r.u("update_ns")?;
    s.timing.write_ns = r.u("write_ns")?;
    s.timing.publish_ns = r.u("publish_ns")?;
    Ok(())
}
