//! The workspace's binaries as the end-to-end tests run them: each on its
//! own shared-memory prefix (`ipc::ServicePrefix::unique`) and directory
//! ([`crate::dir::temp_dir`]), so tests run in parallel and beside a real
//! rdbd; and rdbd's JSON report read back.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};

use ipc::ServicePrefix;

use crate::process::{bin, KillOnDrop, Lines};

/// A running `rdb-sim --pty` and the pty path it printed; killed on drop.
pub struct Sim {
    /// The simulator process.
    pub child: Child,
    /// Its pseudo-terminal, for `rdbd --port`.
    pub pty: String,
}

impl Sim {
    /// Starts `rdb-sim --pty <extra>` and reads the `PTY <path>` line (and,
    /// on a thread, whatever it prints after).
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
        let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
        stdout.read_line(&mut line).expect("rdb-sim prints its pty");
        // Keep reading: rdb-sim prints a new `PTY` line when it reopens (a
        // closed stdout would end it at the reconnect).
        std::thread::spawn(move || {
            let mut sink = String::new();
            while stdout.read_line(&mut sink).is_ok_and(|n| n > 0) {
                sink.clear();
            }
        });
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
pub fn rdbd_loopback_command(traj: &str, out: &Path, prefix: &ServicePrefix) -> Command {
    let mut cmd = Command::new(bin("rdbd"));
    cmd.args(["--loopback", "--traj", traj, "--out-dir"])
        .arg(out)
        .env("RDB_IPC_PREFIX", prefix.as_str())
        .env("RDBD_CACHE_DIR", out.join("cache"))
        .stdin(Stdio::null())
        .stdout(Stdio::null());
    cmd
}

/// The `rdbd --port <port> --traj <traj>` command publishing under
/// `prefix`, its report in `out`, its path cache in `cache`.
pub fn rdbd_port_command(
    port: &Path,
    traj: &str,
    out: &Path,
    cache: &Path,
    prefix: &ServicePrefix,
) -> Command {
    let mut cmd = Command::new(bin("rdbd"));
    cmd.arg("--port")
        .arg(port)
        .args(["--traj", traj, "--out-dir"])
        .arg(out)
        .env("RDB_IPC_PREFIX", prefix.as_str())
        .env("RDBD_CACHE_DIR", cache)
        .stdin(Stdio::null())
        .stdout(Stdio::null());
    cmd
}

/// `rdbd --loopback --traj <traj>` publishing under `prefix`, its report and
/// path cache in `out`.
pub fn rdbd_loopback(traj: &str, out: &Path, prefix: &ServicePrefix) -> KillOnDrop {
    KillOnDrop(
        rdbd_loopback_command(traj, out, prefix)
            .spawn()
            .expect("spawn rdbd"),
    )
}

/// The `rdb-log` command recording the runs published under `prefix` into `dir`.
pub fn logger_command(dir: &Path, prefix: &ServicePrefix) -> Command {
    let mut cmd = Command::new(bin("rdb-log"));
    cmd.arg("--out-dir")
        .arg(dir)
        .arg("--prefix")
        .arg(prefix.as_str())
        .stdout(Stdio::null());
    cmd
}

/// `rdb-log` recording the runs published under `prefix` into `dir`.
pub fn logger(dir: &Path, prefix: &ServicePrefix) -> KillOnDrop {
    KillOnDrop(logger_command(dir, prefix).spawn().expect("spawn rdb-log"))
}

/// The `rdb-mon --print` command on `prefix`.
pub fn monitor_command(prefix: &ServicePrefix) -> Command {
    let mut cmd = Command::new(bin("rdb-mon"));
    cmd.args(["--print", "--prefix", prefix.as_str()]);
    cmd
}

/// `rdb-mon --print` on `prefix`, and its lines as they come.
pub fn monitor(prefix: &ServicePrefix) -> (KillOnDrop, Lines) {
    let mut child = monitor_command(prefix)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn rdb-mon");
    let lines = Lines::read(child.stdout.take().expect("stdout"));
    (KillOnDrop(child), lines)
}

/// The value of `key` in an `rdb-mon --print` line (`t=1.234 cycle=… mode=…`).
pub fn print_value<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    line.split(' ')
        .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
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
    let file = report_file(dir);
    serde_json::from_str(&std::fs::read_to_string(&file).expect("read report"))
        .expect("report is JSON")
}

/// The one report rdbd wrote in `dir` (`rdbd-<run>-report.json`, or
/// `-replay`, `-into-sim`, `-what-if` for its replays): by name, not "the
/// first .json", since tests keep other JSON beside it (rdb-sim's truth),
/// and directory order is the file system's hash order (a test read the
/// truth as the report about one run in ten).
fn report_file(dir: &Path) -> std::path::PathBuf {
    let reports: Vec<_> = std::fs::read_dir(dir)
        .expect("report dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_report_name(p))
        .collect();
    match reports.as_slice() {
        [one] => one.clone(),
        [] => panic!("no rdbd-*.json report in {}", dir.display()),
        more => panic!("{} reports in {}: {more:?}", more.len(), dir.display()),
    }
}

fn is_report_name(p: &Path) -> bool {
    p.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with("rdbd-") && n.ends_with(".json"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_is_found_by_name_beside_other_json() {
        let dir = crate::dir::temp_dir("kit-report");
        // Twenty other JSON files: in hash order the report comes first in
        // about one directory of 21, so "the first .json" fails here.
        let mut others: Vec<String> = (0..19).map(|i| format!("truth{i}.json")).collect();
        others.push("rdbd-1-report.json.tmp".into());
        others.push("rdb-sim-truth.json".into());
        for other in &others {
            std::fs::write(dir.join(other), "{\"control_latency\": null}").unwrap();
        }
        std::fs::write(dir.join("rdbd-42-report.json"), "{\"run_id\": 42}").unwrap();
        assert_eq!(read_report(&dir)["run_id"], 42);
    }

    #[test]
    fn print_value_finds_whole_keys_only() {
        let line = "t=4.250 cycle=4250 mode=Running kp=[4.000,4.000,4.000] stale=0";
        assert_eq!(print_value(line, "t"), Some("4.250"));
        assert_eq!(print_value(line, "mode"), Some("Running"));
        assert_eq!(print_value(line, "kp"), Some("[4.000,4.000,4.000]"));
        assert_eq!(print_value(line, "cy"), None, "a key's prefix is no key");
        assert_eq!(print_value(line, "missed"), None);
    }

    #[test]
    fn missed_beyond_machine_subtracts_stolen_time_or_pauses() {
        let stolen = serde_json::json!({"cycles": {"missed": 120, "stolen_ms": 149.6}});
        assert_eq!(missed_beyond_machine(&stolen), -30);
        let pauses = serde_json::json!({"cycles": {"missed": 120, "stolen_ms": null, "missed_in_pauses": 100}});
        assert_eq!(missed_beyond_machine(&pauses), 20);
    }
}
