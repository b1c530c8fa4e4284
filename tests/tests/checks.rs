//! What rdbd refuses before anything moves, and small things a user runs into:
//! a trajectory the robot cannot play (too fast, a cached path file edited
//! out of the joint limits), `--revolutions` on a gait, a listing read by
//! `head`, and pause as an operator sees it (its own mode, once).

use ipc::ServicePrefix;
use kit::dir::temp_dir;
use kit::process::{bin, wait_with_limit};
use kit::rig::{monitor, print_value, rdbd_loopback};
use kit::wait;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

const LIMIT: Duration = Duration::from_secs(60);

fn rdbd(cache: &Path, args: &[&str]) -> Output {
    Command::new(bin("rdbd"))
        .args(args)
        .env("RDBD_CACHE_DIR", cache)
        .env("RDB_IPC_PREFIX", ServicePrefix::unique("checks").as_str())
        .stdin(Stdio::null())
        .output()
        .expect("rdbd")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[test]
fn a_path_faster_than_the_joints_is_refused_naming_joint_and_sample() {
    let dir = temp_dir("check-fast");
    let o = rdbd(dir.path(), &["--traj", "8mm_90dps", "--dry-run"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("8mm_90dps") && err.contains("joint") && err.contains("sample"),
        "{err}"
    );
    assert!(
        err.contains("cannot follow") && err.contains("90 °/s"),
        "{err}"
    );
    // The paper's rates of the same path are fine.
    let o = rdbd(dir.path(), &["--traj", "8mm_30dps", "--dry-run"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_cached_path_edited_out_of_the_joint_limits_is_refused() {
    let dir = temp_dir("check-cache");
    let o = rdbd(dir.path(), &["--traj", "8mm_10dps", "--dry-run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let file = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.to_string_lossy().contains("8mm"))
        .expect("the cached 8 mm path");
    // θ1 of sample 1200 to 500°.
    let text = std::fs::read_to_string(&file).unwrap();
    let header = text
        .lines()
        .find(|l| !l.starts_with('#'))
        .unwrap()
        .split(',')
        .collect::<Vec<_>>();
    let col = header.iter().position(|c| *c == "theta1_deg").unwrap();
    let mut data = 0;
    let edited: Vec<String> = text
        .lines()
        .map(|l| {
            if l.starts_with('#')
                || l.starts_with("phi_deg")
                || l.split(',').count() != header.len()
            {
                return l.to_string();
            }
            data += 1;
            if data != 1201 {
                return l.to_string();
            }
            let mut f: Vec<String> = l.split(',').map(str::to_string).collect();
            f[col] = "500".into();
            f.join(",")
        })
        .collect();
    std::fs::write(&file, edited.join("\n") + "\n").unwrap();
    let o = rdbd(dir.path(), &["--traj", "8mm_10dps", "--dry-run"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("sample 1200") && err.contains("joint 1") && err.contains("500.0°"),
        "{err}"
    );
}

#[test]
fn revolutions_on_a_gait_are_refused() {
    let dir = temp_dir("check-revs");
    let o = rdbd(
        dir.path(),
        &["--traj", "flip", "--revolutions", "3", "--dry-run"],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--revolutions 3"), "{}", stderr(&o));
}

#[test]
fn a_listing_read_by_head_ends_quietly() {
    let mut child = Command::new(bin("rdbd"))
        .arg("--list-traj")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before rdbd writes (as `| head` may).
    drop(child.stdout.take());
    let status = wait_with_limit(&mut child, LIMIT);
    assert!(status.success(), "{status}: a broken pipe is not a crash");
}

fn send(prefix: &ServicePrefix, what: &str) -> (bool, String) {
    let o = Command::new(bin("rdb-mon"))
        .args(["--prefix", prefix.as_str(), "--send", what])
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).to_string(),
    )
}

#[test]
fn a_pause_shows_as_paused_and_a_second_pause_is_rejected() {
    let dir = temp_dir("check-pause");
    let prefix = ServicePrefix::unique("checkpause");
    let (_mon, mut shown) = monitor(&prefix);
    wait::attached(&prefix, "rdb-mon attached", LIMIT, |a| {
        a.state_subscribers >= 1
    });
    let mut daemon = rdbd_loopback("8mm_30dps", dir.path(), &prefix);
    shown.wait_for("Running", LIMIT, |l| {
        print_value(l, "mode") == Some("Running")
    });
    let (ok, answer) = send(&prefix, "pause");
    assert!(ok, "{answer}");
    shown.wait_for("Paused", LIMIT, |l| {
        print_value(l, "mode") == Some("Paused")
    });
    let (ok, answer) = send(&prefix, "pause");
    assert!(
        !ok && answer.contains("WrongMode"),
        "second pause: {answer}"
    );
    let (ok, answer) = send(&prefix, "resume");
    assert!(ok, "{answer}");
    shown.wait_for("Running again", LIMIT, |l| {
        print_value(l, "mode") == Some("Running")
    });
    let (ok, answer) = send(&prefix, "resume");
    assert!(
        !ok && answer.contains("WrongMode"),
        "resume when running: {answer}"
    );
    let (ok, _) = send(&prefix, "stop");
    assert!(ok);
    assert!(wait_with_limit(&mut daemon, LIMIT).success());
}
