//! Issue 18 item 6: a run whose daemon stalled (SIGSTOP, a hypervisor
//! pause) is still one run: one file, the silence a `Gap` event, however
//! long it lasts while the daemon is alive. Stepped time, no processes.

use ipc::State;
use rdb_log::read::read_run;
use rdb_log::recorder::{Recorder, RecorderConfig};

const MS: u64 = 1_000_000;

fn st(cycle: u64, t_ns: u64) -> State {
    State {
        run_id: 7,
        cycle,
        t_ns,
        ..State::default()
    }
}

#[test]
fn a_stall_longer_than_stale_with_the_daemon_alive_stays_in_one_file_as_a_gap() {
    let d = std::env::temp_dir().join(format!("rdb-log-stall-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let mut r = Recorder::new(RecorderConfig::new(d.clone()));
    r.set_publisher_alive(true);
    let mut t = 10_000 * MS;
    for c in 0..100 {
        t += MS;
        r.on_state(&st(c, t), t).unwrap();
    }
    // 5 s without a state: ticks pass the stale limit, the daemon lives.
    for _ in 0..100 {
        t += 50 * MS;
        r.on_tick(t).unwrap();
    }
    assert!(r.recording(), "a stalled daemon's run file stays open");
    for c in 100..200 {
        t += MS;
        r.on_state(&st(c, t), t).unwrap();
    }
    r.shutdown("test").unwrap();
    let f = r.take_finished();
    assert_eq!(f.len(), 1, "one file: {f:?}");
    assert_eq!((f[0].states, f[0].lost, f[0].gaps), (200, 0, 0));
    let run = read_run(&f[0].path).unwrap();
    assert_eq!(run.metadata["silences"], "1");
    assert_eq!(run.metadata["longest_silence_ms"], "5001");
    let gap = run
        .events
        .iter()
        .find(|e| e["kind"] == "Gap")
        .expect("the silence as a Gap event");
    assert_eq!(
        (gap["source"].as_str(), gap["code"].as_u64()),
        (Some("rdb-log"), Some(0))
    );
    assert_eq!(gap["cycle"], 100);

    // The daemon gone: the same silence ends the run (as before).
    r.set_publisher_alive(false);
    for c in 0..10 {
        t += MS;
        r.on_state(&st(1000 + c, t), t).unwrap();
    }
    r.on_tick(t + 2500 * MS).unwrap();
    assert!(!r.recording());
    assert_eq!(r.take_finished()[0].end_reason, "stale: no state for 2 s");
    let _ = std::fs::remove_dir_all(&d);
}
