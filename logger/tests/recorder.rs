//! Run splitting with stepped time (no IPC, no processes).

use ipc::{Event, EventKind, RunInfoKey, State};
use rdb_log::read::read_run;
use rdb_log::recorder::{Recorder, RecorderConfig};

const MS: u64 = 1_000_000;

fn st(run_id: u64, cycle: u64, t_ns: u64) -> State {
    State {
        run_id,
        cycle,
        t_ns,
        ..State::default()
    }
}

fn dir(tag: &str) -> kit::dir::TestDir {
    kit::dir::temp_dir(&format!("log-rec-{tag}"))
}

#[test]
fn gaps_are_counted_and_recorded_as_events() {
    let d = dir("gaps");
    let mut r = Recorder::new(RecorderConfig::new(d.to_path_buf()));
    let t0 = 10_000 * MS;
    for c in (0..100).chain(150..200) {
        r.on_state(&st(5, c, t0 + c * MS), t0 + c * MS).unwrap();
    }
    r.shutdown("test").unwrap();
    let f = r.take_finished();
    assert_eq!(f.len(), 1);
    assert_eq!((f[0].states, f[0].lost, f[0].gaps), (150, 50, 1));
    let run = read_run(&f[0].path).unwrap();
    assert_eq!(run.metadata["lost_cycles"], "50");
    let gap = run
        .events
        .iter()
        .find(|e| e["kind"] == "Gap")
        .expect("gap event");
    assert_eq!(gap["source"], "rdb-log");
    assert_eq!(gap["aux"], 100);
    assert_eq!(gap["code"], 50);
}

#[test]
fn reset_and_new_run_id_split_files_and_a_pause_does_not() {
    let d = dir("split");
    let mut r = Recorder::new(RecorderConfig::new(d.to_path_buf()));
    let mut t = 10_000 * MS;
    let feed = |r: &mut Recorder, run: u64, cycles: std::ops::Range<u64>, t: &mut u64| {
        for c in cycles {
            *t += MS;
            r.on_state(&st(run, c, *t), *t).unwrap();
        }
    };
    feed(&mut r, 1, 0..100, &mut t);
    feed(&mut r, 1, 0..100, &mut t); // cycle index reset
    t += 1500 * MS; // pause > 1 s: the daemon stalled, the run goes on
    feed(&mut r, 1, 100..200, &mut t);
    feed(&mut r, 2, 0..10, &mut t); // new run id
    feed(&mut r, 0, 0..10, &mut t); // no run: ignored
    r.on_tick(t + 3000 * MS).unwrap(); // stale
    let f = r.take_finished();
    let reasons: Vec<_> = f
        .iter()
        .map(|s| (s.start_reason, s.end_reason, s.states))
        .collect();
    assert_eq!(
        reasons,
        vec![
            ("state", "cycle index reset", 100),
            ("cycle index reset", "new run id", 200),
            ("new run id", "stale: no state for 2 s", 10),
        ]
    );
}

#[test]
fn run_end_waits_for_the_last_cycle_and_ignores_the_rest() {
    let d = dir("end");
    let mut r = Recorder::new(RecorderConfig::new(d.to_path_buf()));
    let t0 = 10_000 * MS;
    let mut start = Event::new(EventKind::RunStart, 9, 0, t0).with_text("traj_a");
    start.seq = 0;
    start.aux = u64::from(ipc::IPC_VERSION);
    r.on_event(&start, t0).unwrap();
    for e in Event::run_info(9, 0, t0, RunInfoKey::Robot, "radius = 1") {
        r.on_event(&e, t0).unwrap();
    }
    for c in 0..50 {
        r.on_state(&st(9, c, t0 + c * MS), t0 + c * MS).unwrap();
    }
    // RunEnd arrives before the last 10 states.
    let end = Event::new(EventKind::RunEnd, 9, 59, t0 + 60 * MS);
    r.on_event(&end, t0 + 60 * MS).unwrap();
    assert!(r.recording());
    for c in 50..60 {
        r.on_state(&st(9, c, t0 + c * MS), t0 + 61 * MS).unwrap();
    }
    assert!(!r.recording(), "closed at the RunEnd's cycle");
    r.on_state(&st(9, 60, t0 + 62 * MS), t0 + 62 * MS).unwrap();
    assert!(!r.recording(), "states after RunEnd are ignored");
    let f = r.take_finished();
    assert_eq!(f.len(), 1);
    assert_eq!(f[0].states, 60);
    assert!(f[0].path.to_str().unwrap().contains("traj_a_9"));
    let run = read_run(&f[0].path).unwrap();
    assert_eq!(run.metadata["robot"], "radius = 1");
    assert_eq!(run.metadata["end_reason"], "RunEnd");
}

#[test]
fn a_run_whose_file_cannot_be_written_fails_once_not_per_cycle() {
    let d = dir("unwritable");
    // A file where the run files should go: every create fails.
    let out = d.join("not-a-dir");
    std::fs::write(&out, "x").unwrap();
    let mut r = Recorder::new(RecorderConfig::new(out));
    let t0 = 10_000 * MS;
    let errors = (0..100)
        .filter(|&c| r.on_state(&st(4, c, t0 + c * MS), t0 + c * MS).is_err())
        .count();
    assert_eq!(
        errors, 1,
        "the run's first state reports it; the rest are dropped"
    );
    assert!(!r.recording());
    // The next run tries again.
    assert!(r.on_state(&st(5, 0, t0 + 200 * MS), t0 + 200 * MS).is_err());
}
