//! How a message is JSON: the [`Message`] trait (topic, schema name), numbers
//! that may be non-finite ([`Num`]), the schema text ([`json_schema`]), and
//! writing ([`write_json`]) and reading ([`from_json`]) one message.

use std::borrow::Cow;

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
