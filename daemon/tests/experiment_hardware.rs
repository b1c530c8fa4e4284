//! `rdbd experiment --port`: the grid on a robot, one run at a time with the
//! operator on stdin, quit after one run and resumed by the same command
//! (issue 10). The robot is the simulated one behind the reference board
//! endpoint on a real pseudo-terminal, ticking on the wall clock, so the runs
//! take the serial path and real time (2 mm at 60 °/s: 6 s of playback each).

use drivers::protocol::{BoardConfig, BoardEndpoint};
use sim::pty::Pty;
use sim::{SimHardware, SimRobot, TxFaults};
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Serves the board on `pty` at about 1 kHz until `stop`.
fn serve(pty: Pty, stop: Arc<AtomicBool>) -> JoinHandle<()> {
    std::thread::spawn(move || {
        let hw = SimHardware::new(SimRobot::default_rdb(5), TxFaults::default(), 5);
        let mut board = BoardEndpoint::new(hw, BoardConfig::DEFAULT);
        let start = Instant::now();
        let mut rx = [0u8; 4096];
        while !stop.load(Ordering::Relaxed) {
            while let Ok(n @ 1..) = pty.read(&mut rx) {
                board.on_rx_bytes(&rx[..n]);
            }
            board.hardware_mut().robot_mut().step_tick();
            board.on_tick(start.elapsed().as_micros() as u32);
            let hw = board.hardware_mut();
            if let Ok(n) = pty.write(hw.tx_pending()) {
                hw.tx_consume(n);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    })
}

/// One session of the operator: `answers` on stdin; (exit code, stdout).
fn session(port: &str, dir: &Path, answers: &str) -> (Option<i32>, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rdbd"))
        .args([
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
        .stderr(Stdio::piped())
        .spawn()
        .expect("rdbd starts");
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
    let server = serve(pty, stop.clone());
    let dir = std::env::temp_dir().join(format!("rdbd-experiment-hw-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);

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
    std::fs::remove_dir_all(&dir).unwrap();
}
