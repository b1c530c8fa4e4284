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

#[test]
fn a_recording_made_before_the_stall_keys_replays_and_verifies() {
    let dir = temp_dir("replay-old");
    let o = Command::new(bin("rdbd"))
        .arg("--replay")
        .arg(fixture())
        .args(["--verify", "--speed", "max", "--no-ipc", "--out-dir"])
        .arg(dir.join("out"))
        // A cold cache: the path is generated as the earlier rdbd's was.
        .env("RDBD_CACHE_DIR", dir.join("cache"))
        .output()
        .expect("rdbd runs");
    let text = format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(o.status.code(), Some(0), "{text}");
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
