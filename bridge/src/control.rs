//! Operator requests from Foxglove (`--allow-control` only): four Foxglove
//! services, each turned into one `ControlRequest` on `<prefix>/control`,
//! the same rdbd answers rdb-mon. The bridge checks only that a request is
//! well formed JSON (the joint counted from 1, the gain a number); whether it
//! may be applied (mode, range, joint) is rdbd's to say, as for any client.

use std::borrow::Cow;
use std::sync::mpsc::{SyncSender, TrySendError};

use foxglove::websocket::service::{Handler, Request, Responder, Service, ServiceSchema};
use foxglove::Schema;
use ipc::{ControlKind, ControlRequest, ControlResponse, Mode, RejectReason, JOINT_ALL};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The services, in the order they are advertised: name and request kind.
pub const SERVICES: [(&str, ControlKind); 4] = [
    ("/rdb/control/pause", ControlKind::Pause),
    ("/rdb/control/resume", ControlKind::Resume),
    ("/rdb/control/stop", ControlKind::Stop),
    ("/rdb/control/set_kp", ControlKind::SetKp),
];

/// Requests waiting for the receive thread, at most: more are refused at once.
pub const QUEUE: usize = 16;

/// The request of pause, resume and stop: an empty object (Foxglove's Call Service panel sends `{}`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NoArguments {}

/// The request of set_kp: the new proportional gain, for one joint or all three.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SetKp {
    /// The gain; rdbd refuses one outside its configured range.
    pub kp: f32,
    /// Joint 1..3; absent: all three.
    #[serde(default)]
    pub joint: Option<u8>,
}

/// rdbd's answer to a request from Foxglove.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Answer {
    /// The request as asked (pause, resume, stop, set_kp).
    pub request: Cow<'static, str>,
    /// True when rdbd applied it.
    pub accepted: bool,
    /// Accepted or Rejected.
    pub status: Cow<'static, str>,
    /// Why it was rejected: None, UnknownKind, BadJoint, OutOfRange, WrongMode, Busy.
    pub reason: Cow<'static, str>,
    /// rdbd's mode after the request.
    pub mode: Cow<'static, str>,
    /// Kp per joint after the request.
    pub kp: [f32; 3],
}

impl Answer {
    /// The answer to `request` that rdbd gave as `r`.
    pub fn of(request: &'static str, r: &ControlResponse) -> Answer {
        let reason = RejectReason::from_u8(r.reason)
            .map_or(Cow::Owned(format!("reason {}", r.reason)), |x| {
                Cow::Borrowed(x.name())
            });
        Answer {
            request: Cow::Borrowed(request),
            accepted: r.is_accepted(),
            status: Cow::Borrowed(if r.is_accepted() {
                "Accepted"
            } else {
                "Rejected"
            }),
            reason,
            mode: Cow::Borrowed(Mode::from_u8(r.mode).map_or("Unknown", Mode::name)),
            kp: r.kp,
        }
    }
}

/// The short name of a service (`pause` of `/rdb/control/pause`).
pub fn short_name(service: &str) -> &str {
    service.rsplit('/').next().unwrap_or(service)
}

/// Why a request from Foxglove was not sent to rdbd.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RequestError {
    /// Not the JSON the service takes.
    #[error("{service}: the request is not {expected}: {detail}")]
    Json {
        /// The service.
        service: &'static str,
        /// What it takes.
        expected: &'static str,
        /// serde's message.
        detail: String,
    },
    /// Joint 0.
    #[error("{service}: joint 0: joints are numbered 1..3 (leave joint out for all three)")]
    JointZero {
        /// The service.
        service: &'static str,
    },
    /// The request encoding is not JSON.
    #[error("{service}: encoding {encoding:?}: this service takes json")]
    Encoding {
        /// The service.
        service: &'static str,
        /// What the client sent.
        encoding: String,
    },
}

/// The ControlRequest (id 0: the receive thread numbers it) for `kind`'s
/// service and the JSON `payload` a client sent.
pub fn parse(
    service: &'static str,
    kind: ControlKind,
    encoding: &str,
    payload: &[u8],
) -> Result<ControlRequest, RequestError> {
    if encoding != "json" {
        return Err(RequestError::Encoding {
            service,
            encoding: encoding.to_owned(),
        });
    }
    // An empty payload is the empty request.
    let payload = if payload.iter().all(u8::is_ascii_whitespace) {
        &b"{}"[..]
    } else {
        payload
    };
    let json = |expected: &'static str, e: serde_json::Error| RequestError::Json {
        service,
        expected,
        detail: e.to_string(),
    };
    match kind {
        ControlKind::SetKp => {
            let r: SetKp = serde_json::from_slice(payload)
                .map_err(|e| json(r#"{"kp": number, "joint": 1..3 (optional)}"#, e))?;
            let joint = match r.joint {
                None => JOINT_ALL,
                Some(0) => return Err(RequestError::JointZero { service }),
                Some(j) => j - 1,
            };
            Ok(ControlRequest::set_kp(0, joint, r.kp))
        }
        kind => {
            let _: NoArguments = serde_json::from_slice(payload).map_err(|e| json("{}", e))?;
            Ok(ControlRequest::new(0, kind))
        }
    }
}

/// A request on its way to rdbd: what to send, and where the answer goes.
pub struct Call {
    /// The service's short name (pause, …).
    pub request: &'static str,
    /// What to send (its id is set when sent).
    pub control: ControlRequest,
    /// The Foxglove client's call.
    pub responder: Responder,
}

struct ServiceHandler {
    service: &'static str,
    kind: ControlKind,
    calls: SyncSender<Call>,
}

impl Handler for ServiceHandler {
    fn call(&self, request: Request, responder: Responder) {
        let control = match parse(
            self.service,
            self.kind,
            request.encoding(),
            request.payload(),
        ) {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!(service = self.service, error = %e, "request from Foxglove refused");
                return responder.respond_err(e.to_string());
            }
        };
        let call = Call {
            request: short_name(self.service),
            control,
            responder,
        };
        // Never wait here: this runs on the WebSocket server's task.
        match self.calls.try_send(call) {
            Ok(()) => {}
            Err(TrySendError::Full(c)) => c.responder.respond_err(format!(
                "{}: {QUEUE} requests are already waiting for rdbd; try again",
                self.service
            )),
            Err(TrySendError::Disconnected(c)) => c
                .responder
                .respond_err(format!("{}: rdb-bridge is stopping", self.service)),
        }
    }
}

fn json_schema<T: JsonSchema>(name: &str) -> Schema {
    let mut schema = schemars::schema_for!(T);
    schema.insert("title".into(), name.into());
    Schema::new(
        name,
        "jsonschema",
        schema.to_value().to_string().into_bytes(),
    )
}

/// The four services, handing their calls to `calls`.
pub fn services(calls: &SyncSender<Call>) -> Vec<Service> {
    SERVICES
        .iter()
        .map(|&(service, kind)| {
            let request = match kind {
                ControlKind::SetKp => json_schema::<SetKp>("rdb.SetKpRequest"),
                _ => json_schema::<NoArguments>("rdb.NoArguments"),
            };
            let schema = ServiceSchema::new(format!("rdb.{}", short_name(service)))
                .with_request("json", request)
                .with_response("json", json_schema::<Answer>("rdb.ControlAnswer"));
            Service::builder(service, schema).handler(ServiceHandler {
                service,
                kind,
                calls: calls.clone(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_are_parsed_and_bad_ones_named() {
        let set_kp = |body: &[u8]| parse("/rdb/control/set_kp", ControlKind::SetKp, "json", body);
        let r = parse("/rdb/control/pause", ControlKind::Pause, "json", b"{}").unwrap();
        assert_eq!(r.kind(), Some(ControlKind::Pause));
        let r = parse("/rdb/control/stop", ControlKind::Stop, "json", b"").unwrap();
        assert_eq!(r.kind(), Some(ControlKind::Stop));
        let r = set_kp(br#"{"kp": 2.5, "joint": 2}"#).unwrap();
        assert_eq!(
            (r.kind(), r.joint, r.value),
            (Some(ControlKind::SetKp), 1, 2.5)
        );
        let r = set_kp(br#"{"kp": 3}"#).unwrap();
        assert_eq!(r.joint, JOINT_ALL);
        // Out of rdbd's range or a joint it does not have: rdbd says so, not the bridge.
        let r = set_kp(br#"{"kp": -1, "joint": 7}"#).unwrap();
        assert_eq!((r.joint, r.value), (6, -1.0));

        let e = set_kp(br#"{"joint": 1}"#).unwrap_err();
        assert!(e.to_string().contains("missing field `kp`"), "{e}");
        let e = set_kp(br#"{"kp": "high"}"#).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("/rdb/control/set_kp: the request is not {\"kp\""),
            "{e}"
        );
        let e = set_kp(br#"{"kp": 1, "joint": 0}"#).unwrap_err();
        assert_eq!(
            e,
            RequestError::JointZero {
                service: "/rdb/control/set_kp"
            }
        );
        let e = parse(
            "/rdb/control/pause",
            ControlKind::Pause,
            "json",
            br#"{"now": true}"#,
        )
        .unwrap_err();
        assert!(e.to_string().contains("unknown field `now`"), "{e}");
        let e = parse("/rdb/control/pause", ControlKind::Pause, "cbor", b"{}").unwrap_err();
        assert!(e.to_string().contains("takes json"), "{e}");
    }

    #[test]
    fn answers_name_status_reason_and_mode() {
        let ok = ControlResponse::accepted(1, Mode::Paused, [4.0; 3]);
        let a = Answer::of("pause", &ok);
        assert!(a.accepted);
        assert_eq!(
            (&*a.status, &*a.reason, &*a.mode),
            ("Accepted", "None", "Paused")
        );
        let no = ControlResponse::rejected(2, RejectReason::OutOfRange, Mode::Running, [4.0; 3]);
        let a = Answer::of("set_kp", &no);
        assert!(!a.accepted);
        assert_eq!(
            (&*a.status, &*a.reason, &*a.mode),
            ("Rejected", "OutOfRange", "Running")
        );
        assert_eq!(short_name("/rdb/control/set_kp"), "set_kp");
    }
}
