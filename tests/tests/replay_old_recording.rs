//! A recording made by an earlier rdbd still replays, bit for bit.
//!
//! `tests/fixtures/before-stall-keys_8mm_30dps.mcap` was recorded by rdb-log
//! of commit eab8223 (the rdbd before the stall handling of issue 18) from a
//! 0.4 s loopback run of 8mm_30dps, seed 2, on a warm path cache. Its
//! recorded configuration has no `control.approach_max_duty`,
//! `safety.stall_periods` or `safety.after_stall`: a replay that parsed it
//! as a `--config` file refused it ("missing field"); it must replay as that
//! rdbd ran and verify.

use kit::dir::temp_dir;
use kit::process::bin;
use std::path::PathBuf;
use std::process::Command;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/before-stall-keys_8mm_30dps.mcap")
}

/// `rdbd --replay FIXTURE MODE --speed max` in a fresh directory, with a
/// cold path cache (the path is generated as the earlier rdbd's was):
/// its exit code and its stdout and stderr together.
fn replay_fixture(tag: &str, mode: &str) -> (Option<i32>, String) {
    let dir = temp_dir(tag);
    let o = Command::new(bin("rdbd"))
        .arg("--replay")
        .arg(fixture())
        .args([mode, "--speed", "max", "--no-ipc", "--out-dir"])
        .arg(dir.join("out"))
        .env("RDBD_CACHE_DIR", dir.join("cache"))
        .output()
        .expect("rdbd runs");
    let text = format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.code(), text)
}

#[test]
fn a_recording_made_before_the_stall_keys_replays_and_verifies() {
    let (code, text) = replay_fixture("replay-old", "--verify");
    assert_eq!(code, Some(0), "{text}");
    assert!(
        text.contains("verify              OK: every command"),
        "{text}"
    );
    assert!(text.contains("421 executed"), "the whole recording: {text}");
    // The recorded configuration has none of the keys: the case under test.
    let run = rdb_log::read::read_run(&fixture()).expect("the fixture reads");
    let config = &run.metadata["config"];
    assert!(config.contains("[safety]"), "{config}");
    for key in ["approach_max_duty", "stall_periods", "after_stall"] {
        assert!(!config.contains(key), "{key} in {config}");
    }
}

/// Its simulator document has no `backlash_deg`, `compliance_rad_per_nm`,
/// `pile_stiffness_nm_per_rad` or `joint_crossing_decrement` (laws added
/// after it was recorded): a
/// replay into the simulator refused it ("missing field"); those laws are
/// off when absent, as that rdbd ran, and the simulator it describes still
/// makes the recorded run, sample for sample.
#[test]
fn a_recording_made_before_the_newer_simulator_keys_replays_into_the_simulator_it_recorded() {
    let run = rdb_log::read::read_run(&fixture()).expect("the fixture reads");
    let simulator = &run.metadata["simulator"];
    assert!(simulator.contains("[motor]"), "{simulator}");
    for key in [
        "backlash_deg",
        "compliance_rad_per_nm",
        "pile_stiffness_nm_per_rad",
        "joint_crossing_decrement",
    ] {
        assert!(!simulator.contains(key), "{key} in {simulator}");
    }
    let (code, text) = replay_fixture("replay-old-into-sim", "--into-sim");
    assert_eq!(code, Some(0), "{text}");
    assert!(
        text.contains("421 played, 421 samples compared, 421 identical"),
        "{text}"
    );
}
