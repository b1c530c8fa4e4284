//! Helpers for the end-to-end tests: find the workspace's binaries (built by
//! `cargo build --workspace --bins`, which `make test` runs first), give each
//! test its own directory and shared-memory prefix, and run processes with
//! time limits so that a hang fails the test instead of wedging CI.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// `target/<profile>/<name>`, next to the test executable's `deps/`.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is not built: run `cargo build --workspace --bins` first (make test does)",
        path.display()
    );
    path
}

/// A fresh directory for one test.
pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rdb-e2e-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create temp dir");
    d
}

/// A shared-memory service prefix no other test (or real rdbd) uses.
pub fn ipc_prefix(tag: &str) -> String {
    format!("rdbtest{tag}{}", std::process::id())
}

/// Waits for `child` up to `limit`, killing it after; returns its status.
pub fn wait_with_limit(child: &mut Child, limit: Duration) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("process {} did not finish within {limit:?}", child.id());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Sends SIGINT (as Ctrl-C does).
pub fn interrupt(child: &Child) {
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .expect("SIGINT");
}

/// Sends SIGKILL (kill -9).
pub fn kill9(child: &mut Child) {
    let _ = child.kill();
    let _ = child.wait();
}

/// A running `rdb-sim --pty` and the pty path it printed.
pub struct Sim {
    pub child: Child,
    pub pty: String,
}

impl Sim {
    pub fn start(extra: &[&str]) -> Sim {
        let mut child = Command::new(bin("rdb-sim"))
            .arg("--pty")
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn rdb-sim");
        let mut line = String::new();
        BufReader::new(child.stdout.take().expect("stdout"))
            .read_line(&mut line)
            .expect("rdb-sim prints its pty");
        let pty = line
            .trim()
            .strip_prefix("PTY ")
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
            .to_string();
        Sim { child, pty }
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The `rdbd --loopback --traj <traj>` command publishing under `prefix`, its
/// report and path cache in `out`.
pub fn rdbd_loopback_command(traj: &str, out: &Path, prefix: &str) -> Command {
    let mut cmd = Command::new(bin("rdbd"));
    cmd.args(["--loopback", "--traj", traj, "--out-dir"])
        .arg(out)
        .env("RDB_IPC_PREFIX", prefix)
        .env("RDBD_CACHE_DIR", out.join("cache"))
        .stdin(Stdio::null())
        .stdout(Stdio::null());
    cmd
}

/// `rdbd --loopback --traj <traj>` publishing under `prefix`, its report and
/// path cache in `out`.
pub fn rdbd_loopback(traj: &str, out: &Path, prefix: &str) -> KillOnDrop {
    KillOnDrop(
        rdbd_loopback_command(traj, out, prefix)
            .spawn()
            .expect("spawn rdbd"),
    )
}

/// The `rdb-log` command recording the runs published under `prefix` into `dir`.
pub fn logger_command(dir: &Path, prefix: &str) -> Command {
    let mut cmd = Command::new(bin("rdb-log"));
    cmd.arg("--out-dir")
        .arg(dir)
        .arg("--prefix")
        .arg(prefix)
        .stdout(Stdio::null());
    cmd
}

/// `rdb-log` recording the runs published under `prefix` into `dir`.
pub fn logger(dir: &Path, prefix: &str) -> KillOnDrop {
    KillOnDrop(logger_command(dir, prefix).spawn().expect("spawn rdb-log"))
}

/// The `rdb-mon --print` command on `prefix`.
pub fn monitor_command(prefix: &str) -> Command {
    let mut cmd = Command::new(bin("rdb-mon"));
    cmd.args(["--print", "--prefix", prefix]);
    cmd
}

/// `rdb-mon --print` on `prefix`, its lines collected on a thread.
pub fn monitor(prefix: &str) -> (KillOnDrop, std::thread::JoinHandle<Vec<String>>) {
    let mut child = monitor_command(prefix)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn rdb-mon");
    let out = child.stdout.take().expect("stdout");
    let lines =
        std::thread::spawn(move || BufReader::new(out).lines().map_while(Result::ok).collect());
    (KillOnDrop(child), lines)
}

/// Missed periods less the hypervisor's stolen time on the loop's CPU (in
/// periods of 1 ms), or, where the kernel does not report steal, less the
/// periods lost in pauses of 10 ms or more: an estimate of the loop's own
/// misses. Signed, not floored like the report's `missed_beyond_stolen`: a
/// few periods below zero are the 10 ms resolution of the steal counter and
/// stolen time that cost no period, and a run with more stolen time than
/// misses must not get credit that would hide misses of its own.
pub fn missed_beyond_machine(report: &serde_json::Value) -> i64 {
    let c = &report["cycles"];
    let missed = c["missed"].as_i64().expect("cycles.missed");
    match c["stolen_ms"].as_f64() {
        Some(ms) => missed - ms.round() as i64,
        None => {
            missed
                - c["missed_in_pauses"]
                    .as_i64()
                    .expect("cycles.missed_in_pauses")
        }
    }
}

/// The JSON report rdbd wrote into `dir`.
pub fn read_report(dir: &Path) -> serde_json::Value {
    let file = std::fs::read_dir(dir)
        .expect("report dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "json"))
        .unwrap_or_else(|| panic!("no report in {}", dir.display()));
    serde_json::from_str(&std::fs::read_to_string(&file).expect("read report"))
        .expect("report is JSON")
}

/// A child process that is killed when the test ends, passing or not, so a
/// failed assertion never leaves a logger holding the test's output pipe.
pub struct KillOnDrop(pub Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl std::ops::Deref for KillOnDrop {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for KillOnDrop {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}
