//! `make bench`: how fast a recorded run replays, as the replay's own
//! real-time factor (the recorded run's duration over the replay's wall time,
//! both measured in the same run), in two conditions:
//!
//! - `--speed max --no-ipc`: the loop and controller over the recording, no
//!   shared memory (target: 1000x real time or more);
//! - `--speed max` with rdb-log attached: every replayed state published and
//!   recorded (target: 200x or more, with no cycle lost in the new file).
//!
//! The recording is made first: a loopback 8mm_30dps run (about 14 s) with
//! rdb-log. BENCH_REPLAY_ROUNDS sets the rounds per condition (default 5).
//! Needs the release binaries (`cargo build --release --bins`, which
//! `make bench` runs).

use ipc::ServicePrefix;
use kit::dir::temp_dir;
use kit::process::{bin, interrupt, wait_with_limit};
use kit::rig::{logger_command, rdbd_loopback_command};
use kit::wait;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const LIMIT: Duration = Duration::from_secs(120);

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    v.sort();
    v
}

/// rdb-log on `prefix` into `logs`, quiet, attached.
fn start_logger(logs: &Path, prefix: &ServicePrefix) -> kit::process::KillOnDrop {
    let log = kit::process::KillOnDrop(
        logger_command(logs, prefix)
            .arg("--once")
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn rdb-log"),
    );
    wait::attached(prefix, "rdb-log attached", LIMIT, |a| {
        a.state_subscribers >= 1 && a.event_subscribers >= 1
    });
    log
}

fn record(dir: &Path) -> PathBuf {
    let prefix = ServicePrefix::unique("benchrec");
    let logs = dir.join("recorded");
    let mut log = start_logger(&logs, &prefix);
    let mut rdbd = rdbd_loopback_command("8mm_30dps", dir, &prefix)
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn rdbd");
    assert!(wait_with_limit(&mut rdbd, LIMIT).success());
    let file = wait::until("the recording", LIMIT, || mcap_files(&logs).pop());
    wait_with_limit(&mut log, LIMIT);
    file
}

/// One replay; its report's replay section.
fn replay(file: &Path, out: &Path, prefix: Option<&ServicePrefix>) -> serde_json::Value {
    let _ = std::fs::remove_dir_all(out);
    let mut cmd = Command::new(bin("rdbd"));
    cmd.arg("--replay")
        .arg(file)
        .args(["--speed", "max", "--out-dir"])
        .arg(out)
        .env("RDBD_CACHE_DIR", out.join("cache"))
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    match prefix {
        Some(p) => cmd.env("RDB_IPC_PREFIX", p.as_str()),
        None => cmd.arg("--no-ipc"),
    };
    let status = cmd.status().expect("rdbd --replay");
    assert!(status.success(), "rdbd --replay: {status}");
    let json = std::fs::read_dir(out)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.to_string_lossy().ends_with("-replay.json"))
        .expect("replay report");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    r["replay"].clone()
}

/// State message sequences of a file: every replayed cycle, in order?
fn complete(file: &Path, cycles: u64) -> bool {
    let bytes = std::fs::read(file).unwrap();
    let seq: Vec<u32> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .filter_map(Result::ok)
        .filter(|m| m.channel.topic == "/rdb/state")
        .map(|m| m.sequence)
        .collect();
    seq.len() as u64 == cycles && seq.iter().enumerate().all(|(i, &s)| s as usize == i)
}

fn spread(v: &mut [f64]) -> String {
    v.sort_by(f64::total_cmp);
    format!(
        "min {:.0}x  median {:.0}x  max {:.0}x",
        v[0],
        v[v.len() / 2],
        v[v.len() - 1]
    )
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let rounds: usize = std::env::var("BENCH_REPLAY_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let dir = temp_dir("bench-replay");
    let file = record(dir.path());
    let (mut alone, mut logged) = (Vec::new(), Vec::new());
    let mut lost_runs = 0;
    for round in 0..rounds {
        let r = replay(&file, &dir.join("alone"), None);
        alone.push(r["realtime_factor"].as_f64().unwrap());

        let prefix = ServicePrefix::unique("benchrep");
        let logs = dir.join(format!("logged-{round}"));
        let mut log = start_logger(&logs, &prefix);
        let r = replay(&file, &dir.join("logged"), Some(&prefix));
        logged.push(r["realtime_factor"].as_f64().unwrap());
        let new = wait::until("rdb-log's file of the replay", LIMIT, || {
            mcap_files(&logs).pop()
        });
        interrupt(&log);
        wait_with_limit(&mut log, LIMIT);
        if !complete(&new, r["cycles_replayed"].as_u64().unwrap()) {
            lost_runs += 1;
        }
    }
    let cycles = rdb_log::read::read_run(&file).unwrap().states.len();
    println!(
        "replay of a recorded 8mm_30dps run ({cycles} cycles), {rounds} rounds per condition:"
    );
    println!(
        "  --speed max --no-ipc         {}   (target >= 1000x)",
        spread(&mut alone)
    );
    println!(
        "  --speed max, rdb-log         {}   (target >= 200x; capped at 250x with readers), {} of {rounds} new files missing a cycle",
        spread(&mut logged),
        lost_runs
    );
}
