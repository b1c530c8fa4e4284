//! End-to-end: a real fake-rdbd *process* (this binary re-executed, see
//! `kit::fake::spawn_child`) publishing at 1 kHz, the real `rdb-log` binary,
//! and the MCAP files read back. `harness = false` so `main` can dispatch the
//! child role; the cases run in parallel threads, each on its own prefix.
//! No timing asserts: only counts, contents, and generous timeouts.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Duration;

use contract::{write_json, StateMessage, TimingMessage};
use ipc::{ServicePrefix, SubscribeOptions};
use kit::dir::temp_dir;
use kit::fake::{parse_report, spawn_child, FakeOptions, FakeReport};
use kit::process::{interrupt, wait_with_limit, KillOnDrop};
use kit::wait;
use nix::sys::signal::Signal;
use nix::unistd::Pid;
use rdb_log::read::{export_csv, read_run};
use serde_json::Value;

/// Generous: a noisy 2-vCPU VM may stall for seconds.
const LIMIT: Duration = Duration::from_secs(30);

/// `rdb-log` on `prefix` into `dir`; killed if the test fails before it ends.
fn logger(prefix: &ServicePrefix, dir: &Path, once: bool) -> KillOnDrop {
    logger_with(prefix, dir, if once { &["--once"] } else { &[] })
}

/// `rdb-log` on `prefix` into `dir` with `args` added.
fn logger_with(prefix: &ServicePrefix, dir: &Path, args: &[&str]) -> KillOnDrop {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rdb-log"));
    c.arg("--out-dir")
        .arg(dir)
        .arg("--prefix")
        .arg(prefix.as_str())
        .args(args);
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

fn logger_paths(child: KillOnDrop, timeout: Duration) -> (Vec<PathBuf>, String) {
    let (status, paths, err) = logger_outcome(child, timeout);
    assert!(status.success(), "rdb-log failed: {status}\n{err}");
    (paths, err)
}

/// Waits for `child` to exit: its status, the paths it printed, its stderr.
fn logger_outcome(mut child: KillOnDrop, timeout: Duration) -> (ExitStatus, Vec<PathBuf>, String) {
    let status = wait_with_limit(&mut child, timeout);
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    let paths = BufReader::new(child.stdout.take().unwrap())
        .lines()
        .map(|l| PathBuf::from(l.unwrap()))
        .collect();
    (status, paths, err)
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

/// The chunk size of rdb-log's files, uncompressed (docs/ipc.md, "MCAP layout").
const CHUNK_BYTES: usize = 128 * 1024;

/// An MCAP message record's bytes besides its data (opcode, length,
/// channel, sequence, log and publish time).
const MESSAGE_RECORD_HEADER: usize = 31;

/// Cycles that fit into one chunk, for states like `s` (a state and a
/// timing message per cycle).
fn cycles_per_chunk(s: &ipc::State) -> u64 {
    let mut buf = Vec::new();
    write_json(&StateMessage::from(s), &mut buf).unwrap();
    let state = buf.len();
    write_json(&TimingMessage::from(s), &mut buf).unwrap();
    let cycle = state + buf.len() + 2 * MESSAGE_RECORD_HEADER;
    CHUNK_BYTES.div_ceil(cycle) as u64
}

/// The finished run files (`*.mcap`) in `dir`.
fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    files
}

fn signal(child: &Child, signal: Signal) {
    nix::sys::signal::kill(Pid::from_raw(child.id() as i32), signal).expect("kill(2)");
}

/// What Python's `mcap` reader finds in `path`: `{"states": n, "last":
/// cycle, "metadata": {name: {key: value}}}`. None, after a line saying
/// why, when python3 or its `mcap` package is missing (.ci/run installs it).
fn python_reads(path: &Path) -> Option<Value> {
    const SCRIPT: &str = r#"
import json, sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    cycles = [json.loads(m.data)["cycle"] for _, _, m in reader.iter_messages(topics=["/rdb/state"])]
    metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
print(json.dumps({"states": len(cycles), "last": cycles[-1] if cycles else None, "metadata": metadata}))
"#;
    match Command::new("python3").args(["-c", "import mcap"]).output() {
        Err(e) => {
            eprintln!(
                "SKIPPED the Python mcap check of {}: python3 cannot be run ({e})",
                path.display()
            );
            return None;
        }
        Ok(o) if !o.status.success() => {
            eprintln!(
                "SKIPPED the Python mcap check of {}: Python's mcap package is missing (pip install mcap)",
                path.display()
            );
            return None;
        }
        Ok(_) => {}
    }
    let out = Command::new("python3")
        .args(["-c", SCRIPT])
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "Python's mcap reader refused {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

/// `rdb-log export FILE --csv OUT`: the number of rows (header excluded).
fn export_rows(file: &Path, csv: &Path) -> usize {
    let out = Command::new(env!("CARGO_BIN_EXE_rdb-log"))
        .arg("export")
        .arg(file)
        .arg("--csv")
        .arg(csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rdb-log export {}: {}",
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read_to_string(csv).unwrap().lines().count() - 1
}

fn kill9_mid_run_is_recovered_by_the_next_start() {
    let prefix = ServicePrefix::unique("log_crash");
    let dir = temp_dir("log-crash");
    let mut first = logger(&prefix, &dir, false);
    let first_pid = first.id();
    settle(&prefix, 1);
    // The test's own reader: the last cycle published before the kill.
    let (node, _) = ipc::create_node("log-crash-test").unwrap();
    let states = ipc::state_subscriber(&node, &prefix, SubscribeOptions::STATE_MONITOR).unwrap();
    let mut last_published = 0;
    let drain = |last: &mut u64| {
        states.drain(|s| *last = (*last).max(s.cycle)).unwrap();
    };
    let fake = spawn_child(&FakeOptions::new(prefix.clone(), 6.0)).unwrap();
    wait::until("cycle 2000 published", LIMIT, || {
        drain(&mut last_published);
        (last_published >= 2000).then_some(())
    });
    // The publisher stops for less than rdb-log's 1 s gap: the run stays
    // open, and rdb-log has time to write everything it received.
    signal(&fake, Signal::SIGSTOP);
    std::thread::sleep(Duration::from_millis(500));
    drain(&mut last_published);
    drop(states);
    drop(node);
    assert_eq!(
        part_files(&dir).len(),
        1,
        "the first rdb-log's open run file"
    );
    first.kill().unwrap(); // SIGKILL
    first.wait().unwrap();
    let second = logger(&prefix, &dir, true);
    settle(&prefix, 1);
    signal(&fake, Signal::SIGCONT);
    let report = finish_fake(fake);
    let (paths, err) = logger_paths(second, LIMIT);
    assert_eq!(paths.len(), 1, "the rest of the run: {paths:?}\n{err}");
    assert!(part_files(&dir).is_empty(), "the .part is recovered\n{err}");
    let recovered: Vec<PathBuf> = mcap_files(&dir)
        .into_iter()
        .filter(|p| *p != paths[0])
        .collect();
    assert_eq!(recovered.len(), 1, "{recovered:?}\n{err}");
    let file = &recovered[0];
    assert!(err.contains("recovered"), "the start says so:\n{err}");

    let run = read_run(file).unwrap();
    for (i, s) in run.states.iter().enumerate() {
        assert_eq!(s.cycle, i as u64, "every cycle up to the damage");
        assert_eq!(s.run_id, report.run_id);
    }
    let last = run.states.last().expect("states recovered").cycle;
    let chunk = cycles_per_chunk(run.states.last().unwrap());
    eprintln!(
        "kill -9 recovery: cycles 0..={last} of 0..={last_published} received; one chunk holds {chunk}"
    );
    assert!(last <= last_published);
    assert!(
        last + chunk >= last_published,
        "recovered up to cycle {last}: {} cycles short of the last one rdb-log received \
         ({last_published}); one chunk holds {chunk}",
        last_published - last
    );
    let md = &run.metadata;
    assert_eq!(md["trajectory"], "fake_8mm_10dps");
    assert_eq!(md["config"], kit::fake::FAKE_CONFIG_TOML);
    assert_eq!(md["robot"], kit::fake::FAKE_ROBOT_TOML);
    assert_eq!(md["run_id"], report.run_id.to_string());
    assert_eq!(md["states"], run.states.len().to_string());
    assert_eq!(md["last_cycle"], last.to_string());
    assert_eq!(md["end_reason"], "recovered");
    let part_name = format!(".run_{}_{first_pid}.mcap.part", report.run_id);
    assert_eq!(md["recovered_from"], part_name);
    assert!(
        md["recovered_stopped_at"].contains(&format!("after cycle {last}")),
        "{md:?}"
    );
    assert!(file
        .file_name()
        .unwrap()
        .to_str()
        .unwrap()
        .ends_with(&format!("_fake_8mm_10dps_{}.mcap", report.run_id)));

    if let Some(py) = python_reads(file) {
        assert_eq!(py["states"], run.states.len());
        assert_eq!(py["last"], last);
        assert_eq!(py["metadata"]["rdb_run"]["recovered_from"], part_name);
    }
    assert_eq!(
        export_rows(file, &dir.join("recovered.csv")),
        run.states.len()
    );
}

/// A tmpfs mounted for one test, unmounted when the test ends.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// Mounts a tmpfs with `options` (`size=2m`, `ro`) on `dir`; the error
    /// is mount's message.
    fn mount(dir: &Path, options: &str) -> Result<Tmpfs, String> {
        std::fs::create_dir_all(dir).unwrap();
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", options, "tmpfs"])
            .arg(dir)
            .output()
            .map_err(|e| format!("mount: {e}"))?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).trim().to_owned());
        }
        Ok(Tmpfs(dir.to_owned()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn a_full_disk_is_reported_once_and_closes_a_valid_file() {
    let dir = temp_dir("log-full");
    let disk = match Tmpfs::mount(&dir.join("disk"), "size=2m") {
        Ok(d) => d,
        Err(e) => {
            eprintln!("SKIPPED the full-disk test: cannot mount a tmpfs here ({e})");
            return;
        }
    };
    let out = disk.0.clone();
    // Half of the 2 MiB taken: the run fills the rest within seconds.
    std::fs::write(out.join("filler"), vec![1u8; 1 << 20]).unwrap();
    let prefix = ServicePrefix::unique("log_full");
    let log = logger_with(&prefix, &out, &["--log-format", "json"]);
    settle(&prefix, 1);
    let _fake = KillOnDrop(spawn_child(&FakeOptions::new(prefix.clone(), 30.0)).unwrap());
    let (status, paths, err) = logger_outcome(log, LIMIT);
    assert!(
        !status.success(),
        "rdb-log stops on a full disk: {status}\n{err}"
    );
    let errors: Vec<Value> = err
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|j| j["level"] == "ERROR")
        .collect();
    assert_eq!(errors.len(), 1, "one error for the full disk:\n{err}");
    let text = errors[0]["fields"].to_string();
    assert_eq!(paths.len(), 1, "the file it closed: {paths:?}\n{err}");
    let file = &paths[0];
    for what in [
        "no space left",
        out.to_str().unwrap(),
        file.to_str().unwrap(),
    ] {
        assert!(text.contains(what), "the error names {what}: {text}");
    }
    let mut left: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    let mut expected = vec![
        "filler".to_owned(),
        file.file_name().unwrap().to_string_lossy().into_owned(),
    ];
    expected.sort();
    assert_eq!(left, expected, "nothing else left behind");

    let run = read_run(file).unwrap();
    assert!(run.states.len() > 100, "{} states", run.states.len());
    for (i, s) in run.states.iter().enumerate() {
        assert_eq!(s.cycle, i as u64);
    }
    assert_eq!(run.metadata["end_reason"], "disk full");
    assert_eq!(run.metadata["trajectory"], "fake_8mm_10dps");
    if let Some(py) = python_reads(file) {
        assert_eq!(py["states"], run.states.len());
    }
}

fn an_out_dir_that_cannot_be_written_is_refused_at_start() {
    let dir = temp_dir("log-outdir");
    let file = dir.join("a-file");
    std::fs::write(&file, "not a directory").unwrap();
    let mut cases = vec![
        (file.clone(), "is not a directory"),
        (file.join("runs"), "cannot be created"),
    ];
    // Root writes through permission bits: a read-only mount stops it.
    let mut mounts = Vec::new();
    if nix::unistd::geteuid().is_root() {
        match Tmpfs::mount(&dir.join("ro"), "ro") {
            Ok(m) => {
                cases.push((m.0.clone(), "cannot be written"));
                cases.push((m.0.join("runs"), "cannot be created"));
                mounts.push(m);
            }
            Err(e) => eprintln!("SKIPPED the read-only out-dir case: cannot mount a tmpfs ({e})"),
        }
        match Tmpfs::mount(&dir.join("tiny"), "size=64k") {
            Ok(m) => {
                cases.push((m.0.clone(), "no space left"));
                mounts.push(m);
            }
            Err(e) => eprintln!("SKIPPED the full out-dir case: cannot mount a tmpfs ({e})"),
        }
    } else {
        let locked = dir.join("locked");
        std::fs::create_dir(&locked).unwrap();
        std::fs::set_permissions(&locked, std::os::unix::fs::PermissionsExt::from_mode(0o555))
            .unwrap();
        cases.push((locked, "cannot be written"));
    }
    for (out, why) in &cases {
        let prefix = ServicePrefix::unique("log_outdir");
        let mut log = logger(&prefix, out, false);
        // Refused at once, not after a run: no rdbd is needed to see it.
        let status = wait_with_limit(&mut log, Duration::from_secs(10));
        let mut err = String::new();
        std::io::Read::read_to_string(&mut log.stderr.take().unwrap(), &mut err).unwrap();
        assert!(
            !status.success(),
            "--out-dir {}: {status}\n{err}",
            out.display()
        );
        assert!(
            err.contains(&out.display().to_string()) && err.contains(why),
            "--out-dir {}: the error says {why:?}:\n{err}",
            out.display()
        );
    }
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
        (
            "kill9_mid_run_is_recovered_by_the_next_start",
            kill9_mid_run_is_recovered_by_the_next_start,
        ),
        (
            "a_full_disk_is_reported_once_and_closes_a_valid_file",
            a_full_disk_is_reported_once_and_closes_a_valid_file,
        ),
        (
            "an_out_dir_that_cannot_be_written_is_refused_at_start",
            an_out_dir_that_cannot_be_written_is_refused_at_start,
        ),
    ]);
}
