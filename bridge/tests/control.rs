//! Operator requests from Foxglove: offered only with --allow-control, each
//! carried to rdbd (real rdbd in loopback) and answered with rdbd's own
//! verdict; malformed ones refused by the bridge, naming what it takes.

mod common;

use std::time::{Duration, Instant};

use common::{decode, rdbd, Bridge, Client, LIMIT};
use ipc::ServicePrefix;
use kit::dir::temp_dir;
use kit::process::wait_with_limit;
use kit::rig::read_report;
use kit::wait;
use serde_json::Value;

#[track_caller]
fn answer(client: &mut Client, service: &str, request: &str) -> Value {
    client
        .call(service, request)
        .unwrap_or_else(|e| panic!("{service} {request}: refused by the bridge: {e}"))
}

#[track_caller]
fn verdict(a: &Value) -> (bool, &str, &str) {
    (
        a["accepted"].as_bool().unwrap(),
        a["reason"].as_str().unwrap(),
        a["mode"].as_str().unwrap(),
    )
}

#[test]
fn requests_reach_rdbd_only_with_allow_control_and_rdbd_decides() {
    let prefix = ServicePrefix::unique("brc");
    let out = temp_dir("bridge-control");
    let cache = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("rdbd-cache");
    let plain = Bridge::start(&prefix, &[]);
    let control = Bridge::start(&prefix, &["--allow-control"]);
    wait::attached(&prefix, "two bridges attached", LIMIT, |a| {
        a.state_subscribers >= 2 && a.event_subscribers >= 2
    });
    let mut watcher = Client::connect(&plain.url, &["/rdb/state"]);
    let mut operator = Client::connect(&control.url, &["/rdb/state"]);
    let until = Instant::now() + LIMIT;
    while operator.services.len() < 4 {
        assert!(
            Instant::now() < until,
            "services offered: {:?}",
            operator.services
        );
        operator.read_for(Duration::from_millis(50));
    }
    // The server greets a client in one go: by now the watcher's greeting is in too.
    watcher.read_for(Duration::from_millis(500));
    assert!(
        watcher.services.is_empty(),
        "offered without --allow-control: {:?}",
        watcher.services
    );
    let names: Vec<&str> = operator.services.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "/rdb/control/pause",
            "/rdb/control/resume",
            "/rdb/control/set_kp",
            "/rdb/control/stop"
        ]
    );

    let state = operator.channels["/rdb/state"].clone();
    operator.subscribe(&["/rdb/state"]);
    let mut daemon = rdbd("8mm_30dps", &out, &cache, &prefix);
    let until = Instant::now() + Duration::from_secs(60);
    'running: loop {
        assert!(Instant::now() < until, "rdbd did not reach Running");
        for m in operator.read_for(Duration::from_millis(50)) {
            if decode(&state, &m.payload)["mode"] == "Running" {
                break 'running;
            }
        }
    }

    // The bridge checks the form only...
    let e = operator
        .call("/rdb/control/set_kp", r#"{"kp": 0.5, "joint": 0}"#)
        .unwrap_err();
    assert!(e.contains("joints are numbered 1..3"), "{e}");
    let e = operator
        .call("/rdb/control/set_kp", r#"{"kp": "high"}"#)
        .unwrap_err();
    assert!(e.contains(r#"the request is not {"kp": number"#), "{e}");
    let e = operator
        .call("/rdb/control/pause", r#"{"now": true}"#)
        .unwrap_err();
    assert!(e.contains("unknown field `now`"), "{e}");
    // ... rdbd decides the rest, as for rdb-mon.
    let a = answer(&mut operator, "/rdb/control/set_kp", r#"{"kp": 5}"#);
    assert_eq!(verdict(&a), (false, "OutOfRange", "Running"), "{a}");
    let a = answer(
        &mut operator,
        "/rdb/control/set_kp",
        r#"{"kp": 0.5, "joint": 7}"#,
    );
    assert_eq!(verdict(&a), (false, "BadJoint", "Running"), "{a}");
    let a = answer(
        &mut operator,
        "/rdb/control/set_kp",
        r#"{"kp": 0.25, "joint": 2}"#,
    );
    assert!(a["accepted"].as_bool().unwrap(), "{a}");
    assert_eq!(a["kp"][1].as_f64(), Some(0.25), "{a}");
    let a = answer(&mut operator, "/rdb/control/pause", "{}");
    assert_eq!(verdict(&a), (true, "None", "Paused"), "{a}");
    let a = answer(&mut operator, "/rdb/control/pause", "{}");
    assert_eq!(
        verdict(&a),
        (false, "WrongMode", "Paused"),
        "a second pause: {a}"
    );
    let a = answer(&mut operator, "/rdb/control/resume", "");
    assert_eq!(verdict(&a), (true, "None", "Running"), "{a}");
    let a = answer(&mut operator, "/rdb/control/stop", "{}");
    assert!(a["accepted"].as_bool().unwrap(), "{a}");

    assert!(wait_with_limit(&mut daemon, Duration::from_secs(60)).success());
    assert_eq!(read_report(&out)["end"], "Stopped");
    let (totals, _) = control.stop();
    assert_eq!(
        totals["requests"], "7",
        "requests carried to rdbd: {totals:?}"
    );
    let (totals, _) = plain.stop();
    assert_eq!(totals["requests"], "0");
}
