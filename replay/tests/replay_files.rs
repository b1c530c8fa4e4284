//! Files a replay must refuse or cut, each with a message that says what is
//! wrong: another IPC version, states without the raw board fields, a gap of
//! lost cycles, a recording that starts mid-run, a plan's loop period the
//! pacer cannot keep. Written with rdb-log's own
//! writer (or by hand where rdb-log would never write such a file).

use contract::Source;
use daemon::plan::PlanDoc;
use ipc::{Event, EventKind, RunInfoKey, State};
use rdb_log::writer::RunFile;
use replay::recording::{Recording, RecordingError};
use std::path::{Path, PathBuf};

fn plan() -> PlanDoc {
    PlanDoc {
        trajectory: "8mm_30dps".into(),
        objective: "min-articulation".into(),
        path_generator: None,
        revolutions: 1,
        kp_per_deg: [0.1; 3],
        max_cycles: None,
        period_ns: 1_000_000,
        drain_cycles: 20,
        stall_seen_at_wake: true,
        board: "loopback".into(),
        seed: Some(1),
        replay_of_run: None,
        replay_of_file: None,
    }
}

/// A file with a RunStart of `version`, the plan, and states of `cycles`.
fn write(dir: &Path, version: u32, cycles: impl Iterator<Item = u64>) -> PathBuf {
    write_documents(
        dir,
        version,
        &[(RunInfoKey::Plan, plan().to_toml())],
        cycles,
    )
}

/// A file with a RunStart of `version`, `documents`, and states of `cycles`.
fn write_documents(
    dir: &Path,
    version: u32,
    documents: &[(RunInfoKey, String)],
    cycles: impl Iterator<Item = u64>,
) -> PathBuf {
    let mut f = RunFile::create(dir, "run").unwrap();
    let mut start = Event::new(EventKind::RunStart, 5, 0, 0).with_text("8mm_30dps");
    start.aux = u64::from(version);
    f.write_event(&start, Source::Rdbd).unwrap();
    for (key, doc) in documents {
        for e in Event::run_info(5, 0, 0, *key, doc) {
            f.write_event(&e, Source::Rdbd).unwrap();
        }
    }
    for cycle in cycles {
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

fn dir(tag: &str) -> kit::dir::TestDir {
    kit::dir::temp_dir(&format!("replay-files-{tag}"))
}

#[test]
fn a_recording_of_another_ipc_version_is_refused_with_both_versions() {
    let d = dir("version");
    let file = write(&d, 1, 0..10);
    let e = Recording::load(&file).unwrap_err().to_string();
    assert!(
        e.contains("IPC version 1") && e.contains(&format!("version {}", ipc::IPC_VERSION)),
        "{e}"
    );
    assert!(e.contains(&*file.to_string_lossy()), "{e}");
}

#[test]
fn states_without_the_raw_board_fields_are_refused_naming_the_field() {
    let d = dir("raw");
    let file = d.join("no-raw.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&file).unwrap(),
    ))
    .unwrap();
    let schema = w.add_schema("rdb.State", "jsonschema", b"{}").unwrap();
    let ch = w
        .add_channel(schema, "/rdb/state", "json", &Default::default())
        .unwrap();
    // Every field of a state message but the raw pots.
    let mut msg: serde_json::Value = {
        let mut buf = Vec::new();
        contract::write_json(&contract::StateMessage::from(&State::default()), &mut buf).unwrap();
        serde_json::from_slice(&buf).unwrap()
    };
    msg.as_object_mut().unwrap().remove("raw_pots");
    let header = mcap::records::MessageHeader {
        channel_id: ch,
        sequence: 0,
        log_time: 0,
        publish_time: 0,
    };
    w.write_to_known_channel(&header, msg.to_string().as_bytes())
        .unwrap();
    w.finish().unwrap();
    drop(w);
    let e = Recording::load(&file).unwrap_err().to_string();
    assert!(e.contains("raw_pots") && e.contains("/rdb/state"), "{e}");
}

#[test]
fn a_gap_of_lost_cycles_cuts_the_replay_before_it_and_says_which() {
    let d = dir("gap");
    let file = write(&d, ipc::IPC_VERSION, (0..100).chain(150..200));
    let rec = Recording::load(&file).unwrap();
    assert_eq!(rec.states.len(), 100);
    assert_eq!(rec.cycles_in_file, 150);
    let cut = rec.cut.expect("the cut is said");
    assert!(cut.contains("cycles 100..=149 are missing"), "{cut}");
    assert!(cut.contains("stops after cycle 99"), "{cut}");
}

#[test]
fn a_recording_that_starts_mid_run_is_refused() {
    let d = dir("late");
    let file = write(&d, ipc::IPC_VERSION, 5000..5100);
    match Recording::load(&file) {
        Err(e @ RecordingError::StartsLate { first: 5000, .. }) => {
            assert!(e.to_string().contains("from cycle 0"), "{e}")
        }
        other => panic!("{:?}", other.map(|r| r.states.len())),
    }
}

#[test]
fn a_recording_without_a_plan_says_so() {
    let d = dir("noplan");
    let mut f = RunFile::create(&d, "run").unwrap();
    let mut start = Event::new(EventKind::RunStart, 5, 0, 0).with_text("8mm_30dps");
    start.aux = u64::from(ipc::IPC_VERSION);
    f.write_event(&start, Source::Rdbd).unwrap();
    f.write_state(&State::default()).unwrap();
    let file = f.finish(Default::default(), "run").unwrap();
    let e = Recording::load(&file).unwrap_err().to_string();
    assert!(e.contains("no plan document"), "{e}");
}

/// Issue 18: a plan of `period_ns = 0` divided by zero in `Pacer::wait`
/// and rdbd panicked; such a period (and one that overflows the deadlines)
/// is refused by the real rdbd, naming the file and the field.
#[test]
fn a_plan_with_a_period_of_zero_is_refused_naming_the_file_and_field() {
    let d = dir("period");
    for period_ns in [0, u64::MAX] {
        let documents = [
            (RunInfoKey::Trajectory, "8mm_30dps".to_string()),
            (RunInfoKey::Config, daemon::setup::shipped_config_text()),
            (
                RunInfoKey::Robot,
                model::Robot::default_rdb().to_toml_string(),
            ),
            (
                RunInfoKey::Plan,
                PlanDoc {
                    period_ns,
                    ..plan()
                }
                .to_toml(),
            ),
        ];
        let file = write_documents(&d, ipc::IPC_VERSION, &documents, 0..50);
        let o = std::process::Command::new(kit::process::bin("rdbd"))
            .arg("--replay")
            .arg(&file)
            .args(["--no-ipc", "--speed", "max", "--out-dir"])
            .arg(d.join("runs"))
            .env("RDBD_CACHE_DIR", d.join("cache"))
            .stdin(std::process::Stdio::null())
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
