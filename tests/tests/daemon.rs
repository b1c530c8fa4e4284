//! rdbd as a user runs it: the real binary on the simulated robot, in process
//! (--loopback) and over a real pseudo-terminal to a real rdb-sim process.

use ipc::{Mode, ServicePrefix};
use kit::dir::temp_dir;
use kit::process::{bin, interrupt, wait_with_limit, KillOnDrop};
use kit::rig::{read_report, Sim};
use kit::wait;
use std::process::{Command, Stdio};
use std::time::Duration;

fn rdbd(out: &std::path::Path, prefix: &ServicePrefix) -> Command {
    let mut c = Command::new(bin("rdbd"));
    c.arg("--out-dir")
        .arg(out)
        .env("RDB_IPC_PREFIX", prefix.as_str())
        .env("RDBD_CACHE_DIR", out.join("cache"));
    c.stdin(Stdio::null());
    c
}

#[test]
fn loopback_8mm_30dps_completes_a_revolution_with_success() {
    let out = temp_dir("loopback");
    let mut child = rdbd(&out, &ServicePrefix::unique("lb"))
        .args(["--loopback", "--traj", "8mm_30dps"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let status = wait_with_limit(&mut child, Duration::from_secs(90));
    assert!(status.success(), "{status}");
    let r = read_report(&out);
    assert_eq!(r["end"], "Completed");
    assert_eq!(r["success"], true, "{r:#}");
    assert!(r["max_rolling_angle_deg"].as_f64().unwrap() > 330.0);
    assert!(r["energy"]["motor_j_per_m"].as_f64().unwrap() > 0.0);
    // Every period of the run on the clock was either executed or counted
    // as missed (the report's elapsed_periods is their sum; wall_periods is
    // the clock's, rounded down, so the last cycle's work may add one).
    let c = &r["cycles"];
    let counted = c["executed"].as_u64().unwrap() + c["missed"].as_u64().unwrap();
    let wall = c["wall_periods"].as_u64().unwrap();
    assert!(
        (counted..=counted + 1).contains(&wall),
        "{counted} periods executed or missed, {wall} on the clock\n{r:#}"
    );
}

#[test]
fn serial_port_to_rdb_sim_completes_a_revolution_with_success() {
    let out = temp_dir("serial");
    let truth = out.join("truth.csv");
    let sim = Sim::start(&["--truth-log", truth.to_str().unwrap()]);
    let mut child = rdbd(&out, &ServicePrefix::unique("ser"))
        .args(["--port", &sim.pty, "--traj", "8mm_30dps"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let status = wait_with_limit(&mut child, Duration::from_secs(90));
    drop(sim);
    assert!(status.success(), "{status}");
    let r = read_report(&out);
    assert_eq!(r["end"], "Completed");
    assert!(r["board"].as_str().unwrap().starts_with("serial"));
    assert!(r["link"]["samples_received"].as_u64().unwrap() > 10_000);
    // The real board never reports φ; the simulator's truth log does.
    assert!(r["success"].is_null());
    let text = std::fs::read_to_string(&truth).unwrap();
    let phis: Vec<f64> = text
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(1)?.parse().ok())
        .collect();
    let start = phis[0];
    let max = phis
        .iter()
        .map(|p| (p - start).to_degrees())
        .fold(f64::MIN, f64::max);
    assert!(max > 330.0, "the simulated robot rolled only {max:.1}°");
}

#[test]
fn ctrl_c_stops_in_order_and_still_writes_the_report() {
    let out = temp_dir("sigint");
    let prefix = ServicePrefix::unique("int");
    let mut child = KillOnDrop(
        rdbd(&out, &prefix)
            .args(["--loopback", "--traj", "8mm_10dps"])
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    // Interrupted while it plays the 36 s path.
    wait::state(&prefix, "rdbd playing", Duration::from_secs(60), |s| {
        s.mode == Mode::Running as u8
    });
    interrupt(&child);
    let status = wait_with_limit(&mut child, Duration::from_secs(20));
    assert!(status.success(), "{status}");
    let r = read_report(&out);
    assert_eq!(r["end"], "Stopped");
    let playback = r["playback_s"].as_f64().unwrap();
    assert!(playback > 0.0 && playback < 36.0, "playback_s {playback}");
}

#[test]
fn bad_flags_and_files_get_errors_that_name_them() {
    let out = temp_dir("flags");
    let bad_config = out.join("bad.toml");
    std::fs::write(&bad_config, "[control]\nkp_per_deg = 1\n").unwrap();
    let cases: [(&[&str], &str); 9] = [
        (&["--traj", "8mm_500dps"], "rate 500"),
        (&["--traj", "eight"], "unknown trajectory"),
        (&["--kp", "7"], "--kp 7"),
        // A negative number is the option's value, refused by its own
        // range, not an unknown flag `-0.1`.
        (&["--kp", "-0.1"], "--kp -0.1: must be within [0, 1]"),
        (
            &["--rt-priority", "-1"],
            "invalid value '-1' for '--rt-priority",
        ),
        (&["--rt-priority", "0"], "--rt-priority"),
        (&["--cpu", "999"], "--cpu 999"),
        (&["--config", bad_config.to_str().unwrap()], "bad.toml"),
        (&["--port", "/dev/does-not-exist"], "/dev/does-not-exist"),
    ];
    for (args, expect) in cases {
        let o = rdbd(&out, &ServicePrefix::unique("flags"))
            .args(args)
            .arg("--dry-run")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(expect), "{args:?}: {err}");
    }
    let o = rdbd(&out, &ServicePrefix::unique("flags"))
        .args(["--dry-run", "--traj", "flip"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
