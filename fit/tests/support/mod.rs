//! For the fit's tests and benchmark: recordings (a real `rdbd --loopback`
//! run recorded by the real rdb-log) and `rdbd fit` run as a user runs it.
// Each test or bench takes what it needs of this module.
#![allow(dead_code)]

use ipc::ServicePrefix;
use kit::process::wait_with_limit;
use kit::rig::{logger, rdbd_loopback_command};
use kit::wait;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

/// `rdbd fit ARGS` with its path cache in `cache`, to its end.
pub fn fit<S: AsRef<OsStr>>(args: &[S], cache: &Path) -> Output {
    Command::new(kit::process::bin("rdbd"))
        .arg("fit")
        .args(args)
        .env("RDBD_CACHE_DIR", cache)
        .stdin(Stdio::null())
        .output()
        .expect("rdbd fit")
}

/// What `o` printed, stdout then stderr.
pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect()
}

/// `rdbd --loopback --traj trajectory` with `args` (e.g. `--sim-config`,
/// `--duration`) in `dir`, recorded by rdb-log; the recording, once
/// rdb-log has finished it. Each step within `limit`.
pub fn record(dir: &Path, trajectory: &str, args: &[&OsStr], limit: Duration) -> PathBuf {
    let logs = dir.join("logs");
    let prefix = ServicePrefix::unique("fitrec");
    let mut log = logger(&logs, &prefix);
    wait::attached(&prefix, "rdb-log attached", limit, |a| {
        a.state_subscribers >= 1 && a.event_subscribers >= 1
    });
    let mut rdbd = rdbd_loopback_command(trajectory, dir, &prefix)
        .args(args)
        .spawn()
        .expect("spawn rdbd");
    assert!(wait_with_limit(&mut rdbd, limit).success());
    let file = wait::until("rdb-log's finished file", limit, || mcap_files(&logs).pop());
    kit::process::interrupt(&log);
    wait_with_limit(&mut log, Duration::from_secs(20));
    file
}
