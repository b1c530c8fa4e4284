//! Issue 18 item 1: an e-stop no number of control clients or state readers
//! can lock out. The tests hold every client `<prefix>/control` allows (real
//! iceoryx2 ports, as eight monitors would), and `rdb-mon --send estop` still
//! stops a running rdbd: over SIGUSR1 to the rdbd that holds the prefix. The
//! second also holds every reader of `<prefix>/state`, and the TUI of one
//! monitor more, on a real pseudo-terminal (`script`), still starts, says
//! why it shows no run, and its e-stop key stops the run.

use ipc::{control_qos, state_qos, Mode, ServicePrefix, SubscribeOptions};
use kit::dir::temp_dir;
use kit::process::{bin, wait_with_limit, KillOnDrop};
use kit::rig::{rdbd_loopback, read_report};
use kit::wait;
use std::io::{Read, Write};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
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

/// `rdbd --loopback` playing a 36 s run under `prefix`.
fn rdbd_running(out: &Path, prefix: &ServicePrefix) -> KillOnDrop {
    let daemon = rdbd_loopback("8mm_10dps", out, prefix);
    wait::state(prefix, "rdbd playing", Duration::from_secs(60), |s| {
        s.mode == Mode::Running as u8
    });
    daemon
}

/// Every client `<prefix>/control` allows (as eight monitors would hold),
/// held until the returned value is dropped.
fn hold_every_control_client(prefix: &ServicePrefix) -> impl Sized {
    let (node, _) = ipc::create_node("estop-full-control").expect("iceoryx2 node");
    let held: Vec<_> = (0..control_qos::MAX_CLIENTS)
        .map(|_| ipc::control_client(&node, prefix).expect("a client within the limit"))
        .collect();
    assert!(
        ipc::control_client(&node, prefix).is_err(),
        "control took more than its {} clients",
        control_qos::MAX_CLIENTS
    );
    (held, node)
}

#[test]
fn an_estop_stops_the_run_when_every_control_client_is_taken() {
    let out = temp_dir("estop-full");
    let prefix = ServicePrefix::unique("efull");
    let mut daemon = rdbd_running(&out, &prefix);

    let held = hold_every_control_client(&prefix);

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

/// What a TUI wrote, as text: each escape sequence (colours, cursor moves
/// over unchanged cells) becomes a space, runs of white space one space.
fn screen_text(raw: &[u8]) -> String {
    let raw = String::from_utf8_lossy(raw);
    let mut text = String::new();
    let mut chars = raw.chars();
    while let Some(c) = chars.next() {
        if c == '\x1b' {
            if chars.next() == Some('[') {
                for c in chars.by_ref() {
                    if ('@'..='~').contains(&c) {
                        break;
                    }
                }
            }
            text.push(' ');
        } else {
            text.push(c);
        }
    }
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The rdb-mon UI on a pseudo-terminal of 240×40 (wide enough that
/// no line of the e-stop-only screen wraps) (`script`), and all it
/// has written so far.
fn rdb_mon_tui(prefix: &ServicePrefix) -> (KillOnDrop, Arc<Mutex<Vec<u8>>>) {
    let mon = format!(
        "stty cols 240 rows 40; exec '{}' --prefix '{}'",
        bin("rdb-mon").display(),
        prefix.as_str()
    );
    let mut child = Command::new("script")
        .args(["-qefc", &mon, "/dev/null"])
        .env("TERM", "xterm")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("script (util-linux) runs rdb-mon on a pty");
    let written = Arc::new(Mutex::new(Vec::new()));
    let mut out = child.stdout.take().expect("stdout");
    let sink = written.clone();
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while let Ok(n @ 1..) = out.read(&mut buf) {
            sink.lock().unwrap().extend_from_slice(&buf[..n]);
        }
    });
    (KillOnDrop(child), written)
}

/// Waits until the screen shows `what`; fails at once if the UI exited.
#[track_caller]
fn wait_screen(ui: &mut Child, written: &Mutex<Vec<u8>>, what: &str) -> String {
    wait_screen_all(ui, written, &[what])
}

/// Waits until every one of `all` is on the screen: rdb-mon draws the
/// state's refusal before its control client is refused, so a screen read
/// as soon as "E-STOP ONLY" appears may not say "control is full" yet (seen
/// once in a CI rehearsal).
#[track_caller]
fn wait_screen_all(ui: &mut Child, written: &Mutex<Vec<u8>>, all: &[&str]) -> String {
    wait::until(
        &format!("{all:?} on rdb-mon's screen"),
        Duration::from_secs(20),
        || {
            let text = screen_text(&written.lock().unwrap());
            if let Some(status) = ui.try_wait().expect("try_wait") {
                panic!("rdb-mon's UI exited ({status}) before showing {all:?}:\n{text}");
            }
            all.iter().all(|said| text.contains(said)).then_some(text)
        },
    )
}

fn press(ui: &mut Child, key: &str) {
    let stdin = ui.stdin.as_mut().expect("stdin");
    stdin.write_all(key.as_bytes()).expect("a key to rdb-mon");
    stdin.flush().expect("a key to rdb-mon");
}

#[test]
fn the_monitor_beyond_every_state_reader_and_control_client_still_estops_from_its_ui() {
    let out = temp_dir("estop-state-full");
    let prefix = ServicePrefix::unique("esfull");
    let mut daemon = rdbd_running(&out, &prefix);

    // Every reader of the state (as rdb-log and seven monitors would), and
    // every control client.
    let (node, _) = ipc::create_node("estop-state-full").expect("iceoryx2 node");
    let readers: Vec<_> = (0..state_qos::MAX_SUBSCRIBERS)
        .map(|_| {
            ipc::state_subscriber(&node, &prefix, SubscribeOptions::STATE_LOGGER)
                .expect("a reader within the limit")
        })
        .collect();
    let refused = ipc::state_subscriber(&node, &prefix, SubscribeOptions::STATE_LOGGER)
        .err()
        .expect("state took more than its readers")
        .to_string();
    assert!(
        refused.contains("ExceedsMaxSupportedSubscribers"),
        "{refused}"
    );
    let clients = hold_every_control_client(&prefix);

    // A script's --print has no e-stop key: it fails, saying why.
    let o = Command::new(bin("rdb-mon"))
        .args(["--print", "--duration", "1", "--prefix", prefix.as_str()])
        .output()
        .expect("rdb-mon --print");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("state is full: it already has its 8 readers")
            && err.contains("`rdb-mon --send estop` still stops the run"),
        "{err}"
    );

    let (mut ui, written) = rdb_mon_tui(&prefix);
    wait_screen_all(
        &mut ui,
        &written,
        &[
            "E-STOP ONLY",
            "state is full: it already has its 8 readers",
            "cannot show the run",
            "control is full",
            "Press e, then y, to e-stop the run",
        ],
    );
    press(&mut ui, "e");
    wait_screen(&mut ui, &written, "Send? y/n");
    press(&mut ui, "y");
    wait_with_limit(&mut daemon, Duration::from_secs(20));
    wait_screen(&mut ui, &written, "as SIGUSR1");
    press(&mut ui, "q");
    let status = wait_with_limit(&mut ui, Duration::from_secs(10));
    assert!(status.success(), "rdb-mon after q: {status}");
    drop((readers, clients));
    let r = read_report(&out);
    assert_eq!(r["end"], "Fault: e-stop", "{r:#}");
    assert!(r["playback_s"].as_f64().unwrap() < 30.0, "{r:#}");
}
