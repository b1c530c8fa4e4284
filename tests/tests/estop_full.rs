//! Issue 18 item 1: an e-stop no number of control clients can lock out.
//! This test holds every client `<prefix>/control` allows (real iceoryx2
//! ports, as eight monitors would), and `rdb-mon --send estop` still stops
//! a running rdbd: over SIGUSR1 to the rdbd that holds the prefix.

use ipc::{control_qos, Mode, ServicePrefix};
use kit::dir::temp_dir;
use kit::process::{bin, wait_with_limit};
use kit::rig::{rdbd_loopback, read_report};
use kit::wait;
use std::process::Command;
use std::time::Duration;

fn rdb_mon_send(prefix: &ServicePrefix, what: &str) -> (bool, String) {
    let o = Command::new(bin("rdb-mon"))
        .args(["--prefix", prefix.as_str(), "--send", what])
        .output()
        .expect("rdb-mon --send");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.success(), text)
}

#[test]
fn an_estop_stops_the_run_when_every_control_client_is_taken() {
    let out = temp_dir("estop-full");
    let prefix = ServicePrefix::unique("efull");
    let mut daemon = rdbd_loopback("8mm_10dps", &out, &prefix);
    wait::state(&prefix, "rdbd playing", Duration::from_secs(60), |s| {
        s.mode == Mode::Running as u8
    });

    let (node, _) = ipc::create_node("estop-full").expect("iceoryx2 node");
    let held: Vec<_> = (0..control_qos::MAX_CLIENTS)
        .map(|_| ipc::control_client(&node, &prefix).expect("a client within the limit"))
        .collect();
    assert!(
        ipc::control_client(&node, &prefix).is_err(),
        "control took more than its {} clients",
        control_qos::MAX_CLIENTS
    );

    // Other requests need a client: refused, saying why and what still works.
    let (ok, text) = rdb_mon_send(&prefix, "pause");
    assert!(!ok, "a pause went through a full control service: {text}");
    assert!(
        text.contains("control is full") && text.contains("--send estop"),
        "{text}"
    );

    let (ok, text) = rdb_mon_send(&prefix, "estop");
    assert!(ok, "rdb-mon --send estop failed: {text}");
    assert!(
        text.contains("control is full") && text.contains("SIGUSR1"),
        "{text}"
    );
    wait_with_limit(&mut daemon, Duration::from_secs(20));
    drop(held);
    let r = read_report(&out);
    assert_eq!(r["end"], "Fault: e-stop", "{r:#}");
    assert!(r["playback_s"].as_f64().unwrap() < 30.0, "{r:#}");
}
