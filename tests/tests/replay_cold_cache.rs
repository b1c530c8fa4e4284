//! `rdbd --replay --verify` on a user's first recording of a trajectory: a
//! loopback 8mm_30dps run made on a cold path cache (the path generated
//! during the run's load) and recorded by the real rdb-log.
//!
//! - the replay, which reads the path back from the now warm cache, verifies
//!   bit for bit (it diverged at cycle 7 when the run played the path as
//!   generated and the cache kept it rounded);
//! - a replay stopped with SIGTERM says it was interrupted and verified up to
//!   the cycle of the stop, with exit status 3, not that it diverged.

use ipc::ServicePrefix;
use kit::dir::{temp_dir, TestDir};
use kit::process::{bin, wait_with_limit, KillOnDrop, Lines};
use kit::rig::{logger, rdbd_loopback_command};
use kit::wait;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

const LIMIT: Duration = Duration::from_secs(60);

struct Recorded {
    dir: TestDir,
    file: PathBuf,
}

impl Recorded {
    /// The cache the run filled, cold when it started.
    fn cache(&self) -> PathBuf {
        self.dir.join("cache")
    }
}

fn recorded() -> &'static Recorded {
    static RUN: OnceLock<Recorded> = OnceLock::new();
    RUN.get_or_init(|| {
        let dir = temp_dir("replay-cold");
        let logs = dir.join("logs");
        let prefix = ServicePrefix::unique("replaycold");
        let mut log = logger(&logs, &prefix);
        wait::attached(&prefix, "rdb-log attached", LIMIT, |a| {
            a.state_subscribers >= 1 && a.event_subscribers >= 1
        });
        assert!(!dir.join("cache").exists(), "the cache starts cold");
        let mut daemon = KillOnDrop(
            rdbd_loopback_command("8mm_30dps", &dir, &prefix)
                .args(["--duration", "1.5"])
                .spawn()
                .expect("spawn rdbd"),
        );
        wait_with_limit(&mut daemon, LIMIT);
        let file = wait::until("rdb-log's finished file", LIMIT, || {
            std::fs::read_dir(&logs)
                .ok()?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        });
        kit::process::interrupt(&log);
        wait_with_limit(&mut log, Duration::from_secs(20));
        Recorded { dir, file }
    })
}

/// `rdbd --replay FILE --verify ARGS…` on the recording's own (warm) cache.
fn replay_command(rec: &Recorded, out: &Path, args: &[&str]) -> Command {
    let mut cmd = Command::new(bin("rdbd"));
    cmd.arg("--replay")
        .arg(&rec.file)
        .arg("--verify")
        .args(args)
        .arg("--out-dir")
        .arg(out)
        .env("RDBD_CACHE_DIR", rec.cache())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    cmd
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn the_first_recording_on_a_cold_cache_verifies_on_the_warm_one() {
    let rec = recorded();
    assert!(
        std::fs::read_dir(rec.cache()).unwrap().count() > 0,
        "the run filled the cache"
    );
    let out = temp_dir("replay-cold-verify");
    let o = replay_command(rec, &out, &["--speed", "max", "--no-ipc"])
        .output()
        .expect("rdbd --replay");
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("verify              OK"), "{}", text(&o));
}

#[test]
fn a_replay_stopped_by_sigterm_says_it_was_interrupted_and_how_far_it_verified() {
    let rec = recorded();
    let out = temp_dir("replay-cold-term");
    let prefix = ServicePrefix::unique("replayterm");
    // Half real time: the 1.5 s recording replays for 3 s, time enough to stop it.
    let mut child = KillOnDrop(
        replay_command(rec, &out, &["--speed", "0.5"])
            .env("RDB_IPC_PREFIX", prefix.as_str())
            .spawn()
            .expect("rdbd --replay"),
    );
    let stdout = Lines::read(child.stdout.take().expect("stdout"));
    let stderr = Lines::read(child.stderr.take().expect("stderr"));
    wait::state(&prefix, "the replay at cycle 200", LIMIT, |s| {
        s.cycle >= 200
    });
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .expect("SIGTERM");
    let status = wait_with_limit(&mut child, LIMIT);
    let all = [stdout.all(LIMIT), stderr.all(LIMIT)].concat().join("\n");
    assert_eq!(status.code(), Some(3), "{all}");
    assert!(!all.contains("DIVERGED"), "{all}");
    let line = all
        .lines()
        .find(|l| l.contains("verify              INTERRUPTED at cycle "))
        .unwrap_or_else(|| panic!("no interrupted line: {all}"));
    let at: u64 = line
        .split("INTERRUPTED at cycle ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!((200..1500).contains(&at), "{line}");
    assert!(
        line.contains(&format!("verified up to cycle {at}")),
        "{line}"
    );
    let report = kit::rig::read_report(&out);
    assert_eq!(report["replay"]["verified"], false, "{report:#}");
    assert_eq!(report["replay"]["interrupted_at_cycle"], at, "{report:#}");
    assert!(report["replay"]["divergence"].is_null(), "{report:#}");
}
