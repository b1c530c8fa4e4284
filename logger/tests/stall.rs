//! Issue 18 item 6: a run whose daemon stalled (SIGSTOP, a hypervisor
//! pause) is still one run: one file, the silence a `Gap` event, however
//! long it lasts while the daemon is stopped. Stepped time; a real stopped
//! process where the stopped state is what is tested.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use ipc::State;
use kit::dir::temp_dir;
use kit::process::KillOnDrop;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use rdb_log::read::read_run;
use rdb_log::receive::process_stopped;
use rdb_log::recorder::{Recorder, RecorderConfig};
use rdb_log::recover::{recover, RecoverOptions};
use rdb_log::writer::CHUNK_MAX_AGE_NS;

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
fn a_stall_longer_than_stale_with_the_daemon_stopped_stays_in_one_file_as_a_gap() {
    let d = temp_dir("stall-gap");
    let mut r = Recorder::new(RecorderConfig::new(d.to_path_buf()));
    r.set_publisher_stopped(true);
    let mut t = 10_000 * MS;
    for c in 0..100 {
        t += MS;
        r.on_state(&st(c, t), t).unwrap();
    }
    // 5 s without a state: ticks pass the stale limit, the daemon is stopped.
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

    // The daemon gone (or running): the same silence ends the run.
    r.set_publisher_stopped(false);
    for c in 0..10 {
        t += MS;
        r.on_state(&st(1000 + c, t), t).unwrap();
    }
    r.on_tick(t + 2500 * MS).unwrap();
    assert!(!r.recording());
    assert_eq!(r.take_finished()[0].end_reason, "stale: no state for 2 s");
}

/// 100 states, then `silence_ms` without one (ticking every 50 ms, the
/// publisher stopped or not as `stopped` says at each tick, given the ms
/// into the silence), then 100 more if the file is still open. Returns the
/// time after the last input.
fn run_with_silence(r: &mut Recorder, silence_ms: u64, stopped: impl Fn(u64) -> bool) -> u64 {
    let mut t = 10_000 * MS;
    for c in 0..100 {
        t += MS;
        r.on_state(&st(c, t), t).unwrap();
    }
    for i in 1..=silence_ms / 50 {
        t += 50 * MS;
        r.set_publisher_stopped(stopped(i * 50));
        r.on_tick(t).unwrap();
    }
    if r.recording() {
        for c in 100..200 {
            t += MS;
            r.on_state(&st(c, t), t).unwrap();
        }
    }
    t
}

#[test]
fn a_recovered_stalled_run_counts_its_silence_as_the_live_file_does() {
    let d = temp_dir("stall-recover");
    let mut r = Recorder::new(RecorderConfig::new(d.to_path_buf()));
    let t = run_with_silence(&mut r, 3000, |_| true);
    // A tick flushes the chunk (as rdb-log does), then rdb-log is killed.
    r.on_tick(t + CHUNK_MAX_AGE_NS).unwrap();
    std::mem::forget(r);
    let part = d.join(format!(".run_7_{}.mcap.part", std::process::id()));
    let rec = recover(&part, &RecoverOptions::default()).unwrap();
    assert_eq!(rec.states, 200);
    let md = read_run(&rec.out.unwrap()).unwrap().metadata;
    assert_eq!(
        (
            md["silences"].as_str(),
            md["longest_silence_ms"].as_str(),
            md["gaps"].as_str(),
            md["lost_cycles"].as_str()
        ),
        ("1", "3001", "0", "0"),
        "{md:?}"
    );
}

fn wait_until(what: &str, ok: impl Fn() -> bool) {
    kit::wait::until(what, Duration::from_secs(10), || ok().then_some(()));
}

#[test]
fn a_living_daemon_that_publishes_nothing_ends_the_file_a_stopped_one_does_not() {
    let d = temp_dir("stall-wedged");
    let daemon = KillOnDrop(Command::new("sleep").arg("60").spawn().unwrap());
    let pid = daemon.0.id();
    let stopped = |_| process_stopped(pid);
    assert!(Path::new(&format!("/proc/{pid}")).exists());

    // Running (a wedged loop, a lost RunEnd): 2 s without a state end the file.
    let mut r = Recorder::new(RecorderConfig::new(d.to_path_buf()));
    run_with_silence(&mut r, 3000, stopped);
    assert!(!r.recording(), "a running daemon's silence ends the file");
    let f = r.take_finished();
    assert_eq!((f.len(), f[0].states), (1, 100), "{f:?}");
    assert_eq!(f[0].end_reason, "stale: no state for 2 s");

    // SIGSTOP: the file stays open through the silence, one run.
    kill(Pid::from_raw(pid as i32), Signal::SIGSTOP).unwrap();
    wait_until("the sleeper stopped", || stopped(0));
    let mut r = Recorder::new(RecorderConfig::new(d.to_path_buf()));
    run_with_silence(&mut r, 3000, stopped);
    assert!(r.recording(), "a stopped daemon's run file stays open");
    r.shutdown("test").unwrap();
    let f = r.take_finished();
    assert_eq!((f.len(), f[0].states), (1, 200), "{f:?}");

    // Continued, it runs again: not stopped.
    kill(Pid::from_raw(pid as i32), Signal::SIGCONT).unwrap();
    wait_until("the sleeper continued", || !stopped(0));
}

#[test]
fn a_daemon_continued_after_a_long_stop_has_the_stale_time_to_publish_again() {
    let d = temp_dir("stall-continued");
    let mut r = Recorder::new(RecorderConfig::new(d.to_path_buf()));
    // Stopped for 3 s, continued, its first state 1.5 s later: one run.
    run_with_silence(&mut r, 4500, |ms| ms <= 3000);
    assert!(r.recording(), "the file stays open");
    r.shutdown("test").unwrap();
    let f = r.take_finished();
    assert_eq!((f.len(), f[0].states), (1, 200), "{f:?}");

    // Continued and then silent for 2 s: wedged, the file ends.
    let mut r = Recorder::new(RecorderConfig::new(d.to_path_buf()));
    run_with_silence(&mut r, 5100, |ms| ms <= 3000);
    let f = r.take_finished();
    assert_eq!((f.len(), f[0].states), (1, 100), "{f:?}");
}
