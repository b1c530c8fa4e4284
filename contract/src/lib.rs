//! rdb-contract: the message contract of a run as JSON, the one definition
//! that every reader and writer of a run shares: rdb-log writes it into the
//! MCAP files, rdb-bridge sends it live to Foxglove, rdb-log's reader and the
//! replay read it back. The messages are JSON objects described by JSON
//! Schemas (MCAP `message_encoding = "json"`, `schema encoding =
//! "jsonschema"`), which Foxglove, PlotJuggler and Python's `mcap` + `json`
//! decode without plugins.
//!
//! * [`StateMessage`] and [`TimingMessage`] (`/rdb/state`, `/rdb/timing`):
//!   one `ipc::State` per cycle, generated from one field list ([`state`]).
//! * [`EventMessage`] (`/rdb/events`): rdbd's events (RunInfo documents
//!   among them) and rdb-log's own Gap events, with their [`Source`].
//! * [`SceneMessage`] (`/rdb/scene`): the robot drawn as Foxglove's
//!   `foxglove.SceneUpdate` (a copy of the scene types it uses, [`scene`]),
//!   built by [`SceneBuilder`] from `model::scene`.
//!
//! Each message is one struct and its [`Message`] impl (topic, schema name):
//! serde writes and reads it, schemars derives its JSON Schema (draft
//! 2020-12) from the same fields and their doc comments, and rdb-log's CSV
//! export flattens the same JSON, so writer, schema, reader and CSV cannot
//! disagree. Numbers that may be non-finite are [`Num`]: `null` in JSON, NaN
//! when read back.
//!
//! It depends on rdb-ipc (the payloads it encodes), rdb-model (the scene's
//! geometry), serde, serde_json, schemars and tracing, and on nothing that
//! writes or serves files: no mcap, no zstd, no foxglove, no rdb-log, so
//! rdb-bridge and the replay take the contract without the recorder.

#![warn(missing_docs)]

mod event;
mod json;
pub mod scene;
pub mod state;

pub use event::{EventMessage, Source};
pub use json::{from_json, json_schema, write_json, DecodeError, Message, Num};
pub use scene::{
    SceneArrow, SceneBuilder, SceneColor, SceneDeletion, SceneEntity, SceneKeyValue, SceneLine,
    SceneMessage, ScenePose, SceneQuaternion, SceneSphere, SceneText, SceneTime, SceneUnused,
    SceneVector, SCENE_ENTITIES, SCENE_EVERY_CYCLES, SCENE_FRAME, SCENE_REFERENCE_OFFSET_MM,
};
pub use state::{StateMessage, TimingMessage};
