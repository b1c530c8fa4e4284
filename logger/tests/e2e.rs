//! End-to-end: a real fake-rdbd *process* (this binary re-executed, see
//! `kit::fake::spawn_child`) publishing at 1 kHz, the real `rdb-log` binary,
//! and the MCAP files read back. `harness = false` so `main` can dispatch the
//! child role; the cases run in parallel threads, each on its own prefix.
//! No timing asserts: only counts, contents, and generous timeouts.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use ipc::ServicePrefix;
use kit::dir::temp_dir;
use kit::fake::{parse_report, spawn_child, FakeOptions, FakeReport};
use kit::process::{interrupt, wait_with_limit, KillOnDrop};
use kit::wait;
use rdb_log::read::{export_csv, read_run};

/// Generous: a noisy 2-vCPU VM may stall for seconds.
const LIMIT: Duration = Duration::from_secs(30);

/// `rdb-log` on `prefix` into `dir`; killed if the test fails before it ends.
fn logger(prefix: &ServicePrefix, dir: &Path, once: bool) -> KillOnDrop {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rdb-log"));
    c.arg("--out-dir")
        .arg(dir)
        .arg("--prefix")
        .arg(prefix.as_str());
    if once {
        c.arg("--once");
    }
    KillOnDrop(
        c.stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn rdb-log"),
    )
}

fn finish_fake(mut child: Child) -> FakeReport {
    let status = wait_with_limit(&mut child, Duration::from_secs(60));
    assert!(status.success(), "fake-rdbd failed: {status}");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    parse_report(&line).unwrap_or_else(|| panic!("bad report {line:?}"))
}

fn logger_paths(mut child: KillOnDrop, timeout: Duration) -> (Vec<PathBuf>, String) {
    let status = wait_with_limit(&mut child, timeout);
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "rdb-log failed: {status}\n{err}");
    let paths = BufReader::new(child.stdout.take().unwrap())
        .lines()
        .map(|l| PathBuf::from(l.unwrap()))
        .collect();
    (paths, err)
}

/// Waits until `n` loggers (living ones: dead ports are cleaned first) are
/// attached to state and events, so the publisher starts only when they listen.
fn settle(prefix: &ServicePrefix, n: usize) {
    wait::attached(prefix, &format!("{n} rdb-log attached"), LIMIT, |a| {
        a.state_subscribers >= n && a.event_subscribers >= n
    });
}

/// The unfinished run files (`*.mcap.part`) in `dir`.
fn part_files(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "part"))
                .collect()
        })
        .unwrap_or_default()
}

fn every_cycle_is_recorded_with_metadata() {
    let prefix = ServicePrefix::unique("log_all");
    let dir = temp_dir("log-all");
    let log = logger(&prefix, &dir, true);
    settle(&prefix, 1);
    let fake = spawn_child(&FakeOptions::new(prefix.clone(), 3.0)).unwrap();
    let report = finish_fake(fake);
    let (paths, err) = logger_paths(log, Duration::from_secs(30));
    assert_eq!(paths.len(), 1, "{err}");
    let run = read_run(&paths[0]).unwrap();
    assert_eq!(report.stats.sent, 3000);
    assert_eq!(run.states.len(), 3000, "every cycle recorded; {err}");
    for (i, s) in run.states.iter().enumerate() {
        assert_eq!(s.cycle, i as u64, "no gap");
        assert_eq!(run.state_sequences[i], i as u32, "MCAP sequence = cycle");
        assert_eq!(s.run_id, report.run_id);
    }
    let md = &run.metadata;
    assert_eq!(md["trajectory"], "fake_8mm_10dps");
    assert_eq!(md["config"], kit::fake::FAKE_CONFIG_TOML);
    assert_eq!(md["robot"], kit::fake::FAKE_ROBOT_TOML);
    assert!(md["rdbd_version"].starts_with("fake-rdbd"));
    assert_eq!(md["lost_cycles"], "0");
    assert_eq!(md["end_reason"], "RunEnd");
    assert_eq!(md["start_reason"], "RunStart");
    let kinds: Vec<&str> = run
        .events
        .iter()
        .filter_map(|e| e["kind"].as_str())
        .collect();
    assert_eq!(kinds.first(), Some(&"RunStart"));
    assert_eq!(kinds.last(), Some(&"RunEnd"));
    assert!(!kinds.contains(&"Gap"));
    assert!(paths[0]
        .file_name()
        .unwrap()
        .to_str()
        .unwrap()
        .contains("fake_8mm_10dps"));

    // Timing merged back; exact values round-trip.
    assert!(run.states.iter().skip(1).any(|s| s.timing.publish_ns > 0));
    let csv = dir.join("run.csv");
    assert_eq!(export_csv(&paths[0], &csv).unwrap(), 3000);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for c in [
        "cycle",
        "t",
        "mode",
        "theta_ref_0",
        "theta_meas_2",
        "error_1",
        "psi",
        "phi_ref",
        "wake_latency_ns",
    ] {
        assert!(header.contains(&c), "column {c} missing: {header:?}");
    }
    let row: Vec<&str> = lines.nth(10).unwrap().split(',').collect();
    assert_eq!(row.len(), header.len());
    let ci = header.iter().position(|c| *c == "cycle").unwrap();
    assert_eq!(row[ci], "10");
}

fn stale_daemon_ends_the_run() {
    let prefix = ServicePrefix::unique("log_stale");
    let dir = temp_dir("log-stale");
    let log = logger(&prefix, &dir, true);
    settle(&prefix, 1);
    let mut o = FakeOptions::new(prefix.clone(), 1.0);
    o.no_run_end = true;
    let report = finish_fake(spawn_child(&o).unwrap());
    let (paths, err) = logger_paths(log, Duration::from_secs(30));
    assert_eq!(paths.len(), 1, "{err}");
    let run = read_run(&paths[0]).unwrap();
    assert_eq!(run.states.len() as u64, report.stats.sent);
    assert!(
        run.metadata["end_reason"].starts_with("stale"),
        "{:?}",
        run.metadata
    );
}

fn kill9_of_a_logger_does_not_disturb_the_publisher() {
    let prefix = ServicePrefix::unique("log_kill");
    let dir = temp_dir("log-kill");
    let mut first = logger(&prefix, &dir, false);
    settle(&prefix, 1);
    let fake = spawn_child(&FakeOptions::new(prefix.clone(), 4.0)).unwrap();
    // Killed while it records: once its run file exists.
    wait::until("the first rdb-log's run file", LIMIT, || {
        part_files(&dir).pop()
    });
    first.kill().unwrap(); // SIGKILL
    first.wait().unwrap();
    // A second logger attaches mid-run: it cleans the dead node and learns
    // the run's documents from the event history.
    let second = logger(&prefix, &dir, true);
    settle(&prefix, 1);
    let report = finish_fake(fake);
    assert_eq!(report.stats.sent, 4000);
    assert_eq!(
        report.stats.loan_failed + report.stats.send_failed,
        0,
        "{report}"
    );
    let (paths, err) = logger_paths(second, Duration::from_secs(30));
    assert_eq!(paths.len(), 1, "{err}");
    let run = read_run(&paths[0]).unwrap();
    assert!(
        run.states.len() > 500,
        "second logger recorded {} cycles",
        run.states.len()
    );
    assert_eq!(run.states.last().unwrap().cycle, 3999);
    assert_eq!(run.metadata["lost_cycles"], "0");
    assert_eq!(
        run.metadata["trajectory"], "fake_8mm_10dps",
        "from event history"
    );
    assert_eq!(run.metadata["start_reason"], "state");
}

fn one_file_per_run_and_sigint_finalises() {
    let prefix = ServicePrefix::unique("log_runs");
    let dir = temp_dir("log-runs");
    let log = logger(&prefix, &dir, false);
    settle(&prefix, 1);
    let mut o = FakeOptions::new(prefix.clone(), 1.0);
    o.runs = 2;
    o.pause = 0.3;
    let _ = finish_fake(spawn_child(&o).unwrap());
    // Third run without RunEnd, then SIGINT while it is still "open".
    let mut o3 = FakeOptions::new(prefix.clone(), 0.5);
    o3.no_run_end = true;
    o3.trajectory = "third".into();
    let _ = finish_fake(spawn_child(&o3).unwrap());
    interrupt(&log);
    let (paths, err) = logger_paths(log, Duration::from_secs(30));
    assert_eq!(paths.len(), 3, "{paths:?}\n{err}");
    let runs: Vec<_> = paths.iter().map(|p| read_run(p).unwrap()).collect();
    assert_eq!(runs[0].states.len(), 1000);
    assert_eq!(runs[1].states.len(), 1000);
    assert_ne!(runs[0].metadata["run_id"], runs[1].metadata["run_id"]);
    assert_eq!(runs[2].metadata["trajectory"], "third");
    assert_eq!(runs[2].metadata["end_reason"], "logger stopped (signal)");
    assert_eq!(runs[2].states.len(), 500);
}

fn main() {
    kit::fake::run_test_cases(&[
        (
            "every_cycle_is_recorded_with_metadata",
            every_cycle_is_recorded_with_metadata,
        ),
        ("stale_daemon_ends_the_run", stale_daemon_ends_the_run),
        (
            "kill9_of_a_logger_does_not_disturb_the_publisher",
            kill9_of_a_logger_does_not_disturb_the_publisher,
        ),
        (
            "one_file_per_run_and_sigint_finalises",
            one_file_per_run_and_sigint_finalises,
        ),
    ]);
}
