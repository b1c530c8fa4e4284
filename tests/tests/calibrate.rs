//! `rdbd calibrate` as an operator runs it, against a real rdb-sim process over
//! a real pty: the test plays the operator on rdbd's stdin, jogs each joint
//! with the motor, reads the joint's true angle from the simulator's truth log
//! (the "jig") and types it; the written file must hold the simulator's
//! calibration (drivers/config/default.toml: zero 1700 counts, 0.1 °/count).
//! And the calibration's loop is a run that readers see: rdb-mon shows its
//! mode and the joint a jog moves.

use ipc::ServicePrefix;
use kit::dir::temp_dir;
use kit::process::{bin, wait_with_limit};
use kit::rig::{monitor, print_value, Sim};
use kit::wait;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Generous: a noisy 2-vCPU VM may stall for seconds.
const LIMIT: Duration = Duration::from_secs(60);

struct Operator {
    stdin: ChildStdin,
    lines: mpsc::Receiver<String>,
    transcript: Vec<String>,
}

impl Operator {
    fn send(&mut self, line: &str) {
        self.transcript.push(format!(">>> {line}"));
        writeln!(self.stdin, "{line}").expect("rdbd's stdin");
        self.stdin.flush().unwrap();
    }

    /// Waits for an output line containing `what`; returns it.
    fn expect(&mut self, what: &str) -> String {
        let until = Instant::now() + LIMIT;
        loop {
            let left = until.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    self.transcript.push(l.clone());
                    if l.contains(what) {
                        return l;
                    }
                }
                Err(e) => panic!(
                    "no line containing {what:?} ({e:?}); transcript:\n{}",
                    self.transcript.join("\n")
                ),
            }
        }
    }
}

/// `rdbd calibrate --port <pty> --config <out>` publishing under `prefix`,
/// its stderr into `stderr`, and the operator at its stdin and stdout.
fn start_calibrate(
    pty: &str,
    out: &Path,
    prefix: &ServicePrefix,
    stderr: &Path,
) -> (Child, Operator) {
    let mut child = Command::new(bin("rdbd"))
        .args(["calibrate", "--port", pty, "--config"])
        .arg(out)
        .env("RDB_IPC_PREFIX", prefix.as_str())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(stderr).unwrap())
        .spawn()
        .expect("spawn rdbd calibrate");
    let (tx, rx) = mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let op = Operator {
        stdin: child.stdin.take().unwrap(),
        lines: rx,
        transcript: Vec::new(),
    };
    (child, op)
}

/// Complete data lines of the truth log.
fn truth_lines(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    complete.lines().skip(1).map(str::to_string).collect()
}

/// The true angle of `joint` (0-based), degrees, from a truth-log line
/// written well after the joint stopped: rdb-sim's log is buffered (~1 s), so
/// wait for 250 more lines (2.5 s of simulated time) than when it stopped.
fn true_angle_deg(path: &Path, lines_at_stop: usize, joint: usize) -> f64 {
    let want = lines_at_stop + 250;
    let last = wait::until(&format!("{want} lines in the truth log"), LIMIT, || {
        let lines = truth_lines(path);
        (lines.len() >= want).then(|| lines[lines.len() - 1].clone())
    });
    let rad: f64 = last
        .split(',')
        .nth(3 + joint)
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("truth line {last:?}"));
    rad.to_degrees()
}

/// `name = [a, b, c]` from the file.
fn array(text: &str, name: &str) -> [f64; 3] {
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with(&format!("{name} =")))
        .unwrap_or_else(|| panic!("no {name} in\n{text}"));
    let inner = &line[line.find('[').unwrap() + 1..line.find(']').unwrap()];
    let v: Vec<f64> = inner
        .split(',')
        .map(|x| x.trim().parse().unwrap())
        .collect();
    [v[0], v[1], v[2]]
}

/// The shipped simulator parameters with the robot set down exactly in the
/// closed ring. Step 1 of calibrate takes the ring as 120° on every joint (on
/// the robot it is a mechanical closure); the shipped file places the start
/// pose anywhere within half a count of it (the calibration's own error, for
/// experiments), which the zero's extrapolation 1200 counts from the ring
/// would amplify past the count this test allows.
fn exact_closed_ring_sim_config(dir: &Path) -> std::path::PathBuf {
    let shipped = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../drivers/sim/config/sim.toml"
    );
    let text = std::fs::read_to_string(shipped).expect("the shipped sim.toml");
    let key = "start_theta_halfwidth_deg = ";
    let line = text
        .lines()
        .find(|l| l.starts_with(key))
        .unwrap_or_else(|| panic!("{shipped} has no `{key}` line"));
    let path = dir.join("sim.toml");
    std::fs::write(&path, text.replace(line, &format!("{key}0.0"))).unwrap();
    path
}

#[test]
fn calibrate_against_rdb_sim_recovers_the_simulators_calibration() {
    let dir = temp_dir("calibrate");
    let truth = dir.join("truth.csv");
    let out = dir.join("OUT.toml");
    let stderr = dir.join("rdbd.stderr");
    let sim_config = exact_closed_ring_sim_config(&dir);
    let sim = Sim::start(&[
        "--truth-log",
        truth.to_str().unwrap(),
        "--sim-config",
        sim_config.to_str().unwrap(),
    ]);
    let prefix = ServicePrefix::unique("cal");
    let (mut child, mut op) = start_calibrate(&sim.pty, &out, &prefix, &stderr);

    op.expect("Step 1 of 4");
    op.send("");
    op.expect("joint 3: ");
    // Joints 1 and 2 jogged up, joint 3 down: 20 % duty moves a joint about
    // 10-13° per 1 s pulse in the simulator; 30° or more keeps the zero, extrapolated
    // 1200 counts from the ring, well within a count.
    let jogs: [&[&str]; 3] = [
        &["++", "++", "++", "+"],
        &["++", "++", "++"],
        &["--", "--", "--", "-"],
    ];
    let mut typed = [0.0; 3];
    for (j, seq) in jogs.iter().enumerate() {
        let name = j + 1;
        op.expect(&format!("joint {name}>"));
        if j == 0 {
            op.send("abc");
            op.expect("error: \"abc\" is not a number");
            op.expect("joint 1>");
            op.send("121");
            let e = op.expect("error: \"121\"");
            assert!(e.contains("only 1.0° from the closed ring"), "{e}");
            op.expect("joint 1>");
        }
        for (k, jog) in seq.iter().enumerate() {
            if k > 0 {
                op.expect(&format!("joint {name}>"));
            }
            op.send(jog);
            op.expect(&format!("jogged joint {name}"));
        }
        let at_stop = truth_lines(&truth).len();
        let deg = true_angle_deg(&truth, at_stop, j);
        assert!(
            (deg - 120.0).abs() > 20.0,
            "joint {name} only reached {deg:.2}°; transcript:\n{}",
            op.transcript.join("\n")
        );
        op.expect(&format!("joint {name}>"));
        typed[j] = deg;
        op.send(&format!("{deg:.4}"));
        op.expect(&format!("joint {name} at"));
        op.expect(&format!("joint {name}: zero_counts"));
    }
    op.expect("wrote [calibration.pots]");
    let status = wait_with_limit(&mut child, LIMIT);
    drop(sim);
    let transcript = op.transcript.join("\n");
    eprintln!("{transcript}");
    let err = std::fs::read_to_string(&stderr).unwrap();
    assert!(status.success(), "{status}: {err}\n{transcript}");
    assert!(!err.contains("warning"), "{err}");
    assert!(typed[0] > 120.0 && typed[2] < 120.0, "{typed:?}");

    let text = std::fs::read_to_string(&out).unwrap();
    let zero = array(&text, "zero_counts");
    let gain = array(&text, "gain_deg_per_count");
    for j in 0..3 {
        assert!(
            (zero[j] - 1700.0).abs() < 1.0,
            "joint {}: zero_counts {} (expected 1700 ± 1)\n{transcript}",
            j + 1,
            zero[j]
        );
        assert!(
            (gain[j] / 0.1 - 1.0).abs() < 0.005,
            "joint {}: gain_deg_per_count {} (expected 0.1 ± 0.5 %)\n{transcript}",
            j + 1,
            gain[j]
        );
    }
    // The rest of the shipped configuration is there, comments included, and
    // rdbd loads the file.
    assert!(text.contains("[control]") && text.contains("# Proportional gain per joint"));
    assert!(text.contains("[calibration.motor_shunt]"));
    let o = Command::new(bin("rdbd"))
        .args([
            "--loopback",
            "--dry-run",
            "--no-ipc",
            "--traj",
            "flip",
            "--config",
        ])
        .arg(&out)
        .env("RDBD_CACHE_DIR", dir.join("cache"))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "rdbd --config {}: {}",
        out.display(),
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn calibrate_refuses_a_bad_existing_config_before_touching_the_board() {
    let dir = temp_dir("calibrate-bad");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[control]\nkp_per_deg = 1\n").unwrap();
    let o = Command::new(bin("rdbd"))
        .args(["calibrate", "--port", "/dev/does-not-exist", "--config"])
        .arg(&bad)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("--config") && err.contains("bad.toml"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(&bad).unwrap(),
        "[control]\nkp_per_deg = 1\n"
    );
    let o = Command::new(bin("rdbd"))
        .args(["calibrate", "--port", "/dev/does-not-exist", "--config"])
        .arg(dir.join("new.toml"))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("--port /dev/does-not-exist"), "{err}");
    assert!(!dir.join("new.toml").exists());
}

/// Joint `j`'s angle (rad) in an `rdb-mon --print` line's `theta_meas`.
fn theta_meas(line: &str, j: usize) -> Option<f64> {
    let v = print_value(line, "theta_meas")?;
    v.trim_matches(|c| c == '[' || c == ']')
        .split(',')
        .nth(j)?
        .parse()
        .ok()
}

/// Issue 19: `rdbd calibrate` ran a 1 kHz loop of its own that published
/// nothing, so a calibration was invisible to rdb-mon, rdb-log and
/// rdb-bridge. Now it is the run loop with a calibration deciding: rdb-mon
/// attached to its prefix shows mode Calibrating and joint 1 moving as the
/// operator jogs it, and Done when the operator quits.
#[test]
fn a_calibration_is_seen_live_in_rdb_mon() {
    let dir = temp_dir("calibrate-live");
    let out = dir.join("OUT.toml");
    let stderr = dir.join("rdbd.stderr");
    let sim = Sim::start(&[]);
    let prefix = ServicePrefix::unique("calmon");
    let (mut child, mut op) = start_calibrate(&sim.pty, &out, &prefix, &stderr);
    op.expect("Step 1 of 4");
    let (_mon, mut shown) = monitor(&prefix);
    let calibrating = |l: &str| print_value(l, "mode") == Some("Calibrating");
    let before = shown.wait_for("mode=Calibrating", LIMIT, |l| {
        calibrating(l) && theta_meas(l, 0).is_some()
    });
    let start = theta_meas(&before, 0).unwrap();
    op.send("");
    op.expect("joint 1>");
    op.send("++");
    op.expect("jogged joint 1");
    // A 1 s pulse at 20 % moves a joint about 10-13° in the simulator.
    let moved = shown.wait_for("joint 1 jogged 5° or more", LIMIT, |l| {
        calibrating(l) && theta_meas(l, 0).is_some_and(|t| (t - start).to_degrees() > 5.0)
    });
    op.expect("joint 1>");
    op.send("q");
    shown.wait_for("mode=Done", LIMIT, |l| {
        print_value(l, "mode") == Some("Done")
    });
    let status = wait_with_limit(&mut child, LIMIT);
    drop(sim);
    let err = std::fs::read_to_string(&stderr).unwrap();
    assert_eq!(
        status.code(),
        Some(2),
        "{err}\n{}",
        op.transcript.join("\n")
    );
    assert!(err.contains("aborted (q): nothing written"), "{err}");
    assert!(
        !out.exists(),
        "nothing written, yet {} exists",
        out.display()
    );
    assert!(theta_meas(&moved, 0).is_some_and(|t| t > start), "{moved}");
}
