//! `rdbd experiment --port`: the grid on a robot, one run at a time with the
//! operator on stdin, quit after one run and resumed by the same command
//! (issue 10). The robot is the simulated one behind the reference board
//! endpoint on a real pseudo-terminal, ticking on the wall clock, so the runs
//! take the serial path and real time (2 mm at 60 °/s: 6 s of playback each).

use sim::pty::{serve_on_thread, Pty};
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// `rdbd experiment --port PORT` on the 2 mm, 60 °/s cell, two runs, into `dir`.
fn command(port: &str, dir: &Path) -> Command {
    let mut cmd = Command::new(kit::process::bin("rdbd"));
    cmd.args([
        "experiment",
        "--port",
        port,
        "--lengths",
        "2",
        "--rates",
        "60",
    ])
    .args([
        "--gaits",
        "none",
        "--runs",
        "2",
        "--no-ipc",
        "--no-plots",
        "--out",
    ])
    .arg(dir)
    .stdin(Stdio::piped())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    cmd
}

/// One session of the operator: `answers` on stdin; (exit code, stdout).
fn session(port: &str, dir: &Path, answers: &str) -> (Option<i32>, String) {
    let mut child = command(port, dir).spawn().expect("rdbd starts");
    // All answers at once: rdbd reads one line per prompt.
    child
        .stdin
        .take()
        .unwrap()
        .write_all(answers.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    (
        out.status.code(),
        format!("{stdout}\n--- stderr ---\n{stderr}"),
    )
}

#[test]
fn a_grid_on_the_robot_is_quit_after_a_run_and_resumed_by_the_same_command() {
    let pty = Pty::open().unwrap();
    let port = pty.path().to_str().unwrap().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let server = serve_on_thread(pty, 5, stop.clone());
    let dir = kit::dir::temp_dir("experiment-hw");

    // Session 1: run 1 (the operator measured 350° on the video), then quit.
    let (code, out) = session(&port, &dir, "\n350\nq\n");
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("[1/2] 2mm_60dps-run1"), "{out}");
    assert!(out.contains("running 2mm_60dps-run1 on the robot"), "{out}");
    assert!(
        out.contains("the maximum rolling angle, in degrees"),
        "{out}"
    );
    assert!(
        out.contains("max rolling angle 350° (> 330°: success)"),
        "{out}"
    );
    assert!(out.contains("stopped with 1 of 2 runs not done"), "{out}");
    assert!(out.contains("scorecard against the paper"), "{out}");
    assert!(dir.join("state.json").is_file());
    assert!(dir.join("runs/2mm_60dps-run1.json").is_file());
    let md = std::fs::read_to_string(dir.join("tables.md")).unwrap();
    assert!(md.contains("| 60 | 1/1 (—) |"), "{md}");
    assert!(md.contains("over the whole run"), "{md}");

    // Another objective does not resume it: refused, before anything is
    // written.
    let state = std::fs::read_to_string(dir.join("state.json")).unwrap();
    let out = command(&port, &dir)
        .args(["--objective", "paper"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("state.json")
            && err.contains("--objective: started with min-articulation, now paper"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("state.json")).unwrap(),
        state
    );

    // Session 2 resumes at run 2 (not measured) and finishes the grid.
    let (code, out) = session(&port, &dir, "\n\n");
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("resuming the grid in"), "{out}");
    assert!(out.contains("1 of 2 runs done"), "{out}");
    assert!(out.contains("running 2mm_60dps-run2 on the robot"), "{out}");
    assert!(!out.contains("2mm_60dps-run1 on the robot"), "{out}");
    assert!(out.contains("the grid is done: all 2 runs"), "{out}");
    stop.store(true, Ordering::Relaxed);
    server.join().unwrap();

    let index = std::fs::read_to_string(dir.join("index.csv")).unwrap();
    let rows: Vec<&str> = index.lines().skip(1).collect();
    assert_eq!(rows.len(), 2, "{index}");
    assert!(rows[0].starts_with("2mm_60dps-run1,"), "{index}");
    assert!(rows[0].contains(",true,350,operator,"), "{index}");
    assert!(rows[0].contains(",whole_run,"), "{index}");
    assert!(rows[1].starts_with("2mm_60dps-run2,"), "{index}");
    assert!(rows.iter().all(|r| r.contains(",Completed,")), "{index}");
    let md = std::fs::read_to_string(dir.join("tables.md")).unwrap();
    assert!(md.contains("| 60 | 1/1 (—) |"), "run 2 not measured: {md}");
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("runs/2mm_60dps-run2.json")).unwrap(),
    )
    .unwrap();
    assert!(
        report["board"].as_str().unwrap().starts_with("serial "),
        "{report}"
    );
    assert!(report["success"].is_null(), "no true φ on a robot");
}

/// rdbd's stdout, line by line, as it comes.
struct Lines {
    rx: std::sync::mpsc::Receiver<String>,
    seen: String,
}

impl Lines {
    fn of(stdout: std::process::ChildStdout) -> Lines {
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            use std::io::BufRead;
            for line in std::io::BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
            {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Lines {
            rx,
            seen: String::new(),
        }
    }

    /// Waits (at most 60 s) for a line containing `what`; returns it.
    fn until(&mut self, what: &str) -> String {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push_str(&line);
                    self.seen.push('\n');
                    if line.contains(what) {
                        return line;
                    }
                }
                Err(_) => panic!("no line with {what:?} in:\n{}", self.seen),
            }
        }
    }
}

fn ctrl_c(child: &std::process::Child) {
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).unwrap();
}

/// Ctrl-C during a run stops it, and the run is not done (offered again, out
/// of the tables); Ctrl-C at the rolling-angle prompt after a run that
/// completed ends rdbd with that run saved, not measured.
#[test]
fn ctrl_c_stops_a_run_which_is_not_done_and_at_the_angle_prompt_loses_nothing() {
    let pty = Pty::open().unwrap();
    let port = pty.path().to_str().unwrap().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let server = serve_on_thread(pty, 5, stop.clone());
    let dir = kit::dir::temp_dir("experiment-hw-int");

    let mut child = command(&port, &dir).spawn().expect("rdbd starts");
    let mut stdin = child.stdin.take().unwrap();
    let mut lines = Lines::of(child.stdout.take().unwrap());
    lines.until("2mm_60dps-run1>");
    stdin.write_all(b"\n").unwrap();
    lines.until("running 2mm_60dps-run1 on the robot");
    std::thread::sleep(Duration::from_secs(2));
    ctrl_c(&child);
    let line = lines.until(": not done");
    assert!(
        line.contains("2mm_60dps-run1: Stopped: not done (not in the tables"),
        "{line}"
    );
    assert!(dir.join("runs/2mm_60dps-run1-not-completed.json").is_file());
    assert!(
        !dir.join("state.json").exists(),
        "a stopped run is not done"
    );
    // Offered again: this time it completes, and Ctrl-C comes at the angle prompt.
    lines.until("2mm_60dps-run1>");
    stdin.write_all(b"\n").unwrap();
    lines.until("saved, 1 of 2 runs done");
    lines.until("the maximum rolling angle, in degrees");
    ctrl_c(&child);
    let status = child.wait().unwrap();
    stop.store(true, Ordering::Relaxed);
    server.join().unwrap();
    let stderr = {
        let mut e = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut e).unwrap();
        e
    };
    assert_eq!(status.code(), Some(130), "{}\n{stderr}", lines.seen);
    assert!(
        stderr.contains("the same command resumes the grid"),
        "{stderr}"
    );

    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("state.json")).unwrap()).unwrap();
    let runs = state["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 1, "{state}");
    assert_eq!(runs[0]["key"], "2mm_60dps-run1");
    assert_eq!(runs[0]["end"], "Completed");
    assert!(runs[0]["success"].is_null(), "not measured: {state}");
    assert!(dir.join("runs/2mm_60dps-run1.json").is_file());
    let index = std::fs::read_to_string(dir.join("index.csv")).unwrap();
    assert_eq!(index.lines().count(), 2, "{index}");
    let md = std::fs::read_to_string(dir.join("tables.md")).unwrap();
    assert!(md.contains("| 60 | n/a of 1 (—) |"), "{md}");
}

/// A grid on the robot is refused where a simulated grid was written (both
/// default to out/experiments), naming the directory and what to do.
#[test]
fn a_grid_on_the_robot_refuses_a_simulated_grids_directory() {
    let dir = kit::dir::temp_dir("experiment-hw-sim");
    let out = Command::new(kit::process::bin("rdbd"))
        .args([
            "experiment",
            "--lengths",
            "2",
            "--rates",
            "60",
            "--gaits",
            "none",
        ])
        .args(["--runs", "1", "--no-plots", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = command("/dev/null-no-such-port", &dir).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "--out {}: holds a simulated grid (experiment.json, no state.json)",
            dir.display()
        )),
        "{stderr}"
    );
    assert!(stderr.contains("give it another --out"), "{stderr}");
    assert!(!dir.join("state.json").exists());
}
