//! End-to-end against a real fake-rdbd process (this binary re-executed,
//! `kit::fake::spawn_child`) and the real `rdb-mon` binary. No timing
//! asserts beyond generous timeouts.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use ipc::ServicePrefix;
use kit::fake::{parse_report, spawn_child, FakeOptions, FakeReport};
use kit::process::{wait_with_limit, Lines};
use kit::rig::print_value;
use kit::wait;

/// Generous: a noisy 2-vCPU VM may stall for seconds.
const LIMIT: Duration = Duration::from_secs(30);

fn mon(prefix: &ServicePrefix, args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_rdb-mon"))
        .arg("--prefix")
        .arg(prefix.as_str())
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn rdb-mon")
}

fn finish_fake(mut child: Child) -> FakeReport {
    assert!(wait_with_limit(&mut child, Duration::from_secs(60)).success());
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    parse_report(&line).unwrap_or_else(|| panic!("bad report {line:?}"))
}

fn print_lines_then_stale_after_the_publisher_stops() {
    let prefix = ServicePrefix::unique("mon_print");
    let mut o = FakeOptions::new(prefix.clone(), 2.0);
    o.sim = true;
    let mut m = mon(&prefix, &["--print", "--duration", "4.5"]);
    wait::attached(&prefix, "rdb-mon attached", LIMIT, |a| {
        a.state_subscribers >= 1
    });
    let fake = spawn_child(&o).unwrap();
    let report = finish_fake(fake);
    assert!(wait_with_limit(&mut m, LIMIT).success());
    let lines: Vec<String> = BufReader::new(m.stdout.take().unwrap())
        .lines()
        .map(|l| l.unwrap())
        .collect();
    assert!(lines.len() >= 20, "{} lines", lines.len());
    let parsed: Vec<Vec<(&str, &str)>> = lines.iter().map(|l| rdb_mon::print::parse(l)).collect();
    for p in &parsed {
        let keys: Vec<&str> = p.iter().map(|kv| kv.0).collect();
        assert_eq!(keys, rdb_mon::print::KEYS, "stable key order");
    }
    let get = |p: &Vec<(&str, &str)>, k: &str| p.iter().find(|kv| kv.0 == k).unwrap().1.to_owned();
    let live: Vec<_> = parsed.iter().filter(|p| get(p, "stale") == "0").collect();
    assert!(!live.is_empty(), "some live lines");
    assert!(live.iter().all(|p| get(p, "mode") == "Running"));
    assert!(
        live.iter().all(|p| get(p, "phi_true") != "-"),
        "sim truth shown"
    );
    assert!(live.iter().all(|p| get(p, "rx_lost") == "0"));
    let last = parsed.last().unwrap();
    assert_eq!(get(last, "stale"), "1", "STALE after the publisher stopped");
    assert_eq!(get(last, "cycle"), report.last_cycle.to_string());
    assert_eq!(get(last, "run"), report.run_id.to_string());
}

fn control_requests_are_answered_and_monitors_never_disturb() {
    let prefix = ServicePrefix::unique("mon_ctl");
    let fake = spawn_child(&FakeOptions::new(prefix.clone(), 3.0)).unwrap();
    wait::attached(&prefix, "fake-rdbd's publisher and server", LIMIT, |a| {
        a.state_publishers >= 1 && a.control_servers >= 1
    });
    // A monitor killed with -9 while attached, once it shows live data.
    let mut victim = mon(&prefix, &["--print"]);
    let mut shown = Lines::read(victim.stdout.take().unwrap());
    shown.wait_for("stale=0", LIMIT, |l| print_value(l, "stale") == Some("0"));
    victim.kill().unwrap();
    victim.wait().unwrap();
    drop(shown);
    let send = |what: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_rdb-mon"))
            .args(["--prefix", prefix.as_str(), "--send", what])
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
        )
    };
    let (code, text) = send("pause");
    assert_eq!(code, Some(0), "{text}");
    assert!(
        text.contains("accepted") && text.contains("Running"),
        "{text}"
    );
    let (code, text) = send("kp=2.5@2");
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("4.000/2.500/4.000"), "{text}");
    let (code, text) = send("kp=-1");
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("OutOfRange"), "{text}");
    let report = finish_fake(fake);
    assert_eq!(report.stats.sent, 3000);
    assert_eq!(
        report.stats.loan_failed + report.stats.send_failed,
        0,
        "{report}"
    );
    assert_eq!(report.control_handled, 3);
    // No rdbd: the request times out with exit code 2.
    let (code, _) = send("resume");
    assert_eq!(code, Some(2));
}

fn main() {
    kit::fake::run_test_cases(&[
        (
            "print_lines_then_stale_after_the_publisher_stops",
            print_lines_then_stale_after_the_publisher_stops,
        ),
        (
            "control_requests_are_answered_and_monitors_never_disturb",
            control_requests_are_answered_and_monitors_never_disturb,
        ),
    ]);
}
