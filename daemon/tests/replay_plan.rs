//! Issue 18, item 9: a recording whose plan gives a loop period the pacer
//! cannot keep (`period_ns = 0` divided by zero in `Pacer::wait`, and rdbd
//! panicked) is refused, naming the file and the field. The file is written
//! with rdb-log's own writer and replayed by the real rdbd.

use daemon::plan::PlanDoc;
use ipc::{Event, EventKind, RunInfoKey, State};
use rdb_log::schema::Source;
use rdb_log::writer::RunFile;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// A recording of 50 cycles whose plan says `period_ns`, with every
/// document a replay needs.
fn recording(dir: &Path, period_ns: u64) -> PathBuf {
    let plan = PlanDoc {
        trajectory: "8mm_30dps".into(),
        objective: "min-articulation".into(),
        revolutions: 1,
        kp_per_deg: [0.1; 3],
        max_cycles: None,
        period_ns,
        drain_cycles: 20,
        board: "loopback".into(),
        seed: Some(1),
        replay_of_run: None,
        replay_of_file: None,
    };
    let mut f = RunFile::create(dir, "run").unwrap();
    let mut start = Event::new(EventKind::RunStart, 5, 0, 0).with_text("8mm_30dps");
    start.aux = u64::from(ipc::IPC_VERSION);
    f.write_event(&start, Source::Rdbd).unwrap();
    let documents = [
        (RunInfoKey::Trajectory, "8mm_30dps".to_string()),
        (RunInfoKey::Config, daemon::setup::shipped_config_text()),
        (
            RunInfoKey::Robot,
            model::Robot::default_rdb().to_toml_string(),
        ),
        (RunInfoKey::Plan, plan.to_toml()),
    ];
    for (key, doc) in documents {
        for e in Event::run_info(5, 0, 0, key, &doc) {
            f.write_event(&e, Source::Rdbd).unwrap();
        }
    }
    for cycle in 0..50 {
        f.write_state(&State {
            run_id: 5,
            cycle,
            t_run_ns: (cycle + 1) * 1_000_000,
            ..State::default()
        })
        .unwrap();
    }
    f.finish(Default::default(), "run").unwrap()
}

#[test]
fn a_plan_with_a_period_of_zero_is_refused_naming_the_file_and_field() {
    let dir = kit::dir::temp_dir("replay-plan");
    for period_ns in [0, u64::MAX] {
        let file = recording(dir.path(), period_ns);
        let o = Command::new(env!("CARGO_BIN_EXE_rdbd"))
            .arg("--replay")
            .arg(&file)
            .args(["--no-ipc", "--speed", "max", "--out-dir"])
            .arg(dir.path().join("runs"))
            .env("RDBD_CACHE_DIR", dir.path().join("cache"))
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", o.status);
        assert!(
            err.contains(&format!(
                "{}: its plan: period_ns = {period_ns} is not a loop period",
                file.display()
            )),
            "{err}"
        );
        assert!(!err.contains("panicked"), "{err}");
        std::fs::remove_file(&file).unwrap();
    }
}
