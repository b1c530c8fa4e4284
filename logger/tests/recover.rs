//! Files that survive a crash: flushed at chunk boundaries while written,
//! and `rdb-log recover` (by hand, and at every start) turning a `.part`
//! left by a killed rdb-log into a finished MCAP file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use ipc::{Event, EventKind, RunInfoKey, ServicePrefix, State};
use kit::dir::temp_dir;
use kit::process::{interrupt, wait_with_limit, KillOnDrop};
use kit::wait;
use rdb_log::read::{read_run, read_run_until_damage};
use rdb_log::recorder::{Recorder, RecorderConfig};
use rdb_log::schema::{write_json, Source, StateMessage, TimingMessage};
use rdb_log::writer::RunFile;

const MS: u64 = 1_000_000;

/// The chunk size of rdb-log's files, uncompressed (docs/ipc.md, "MCAP layout").
const CHUNK_BYTES: usize = 128 * 1024;

/// Cycles that fit into one chunk, for states like `s`: a state and a
/// timing message, each with its 31-byte MCAP record header.
fn cycles_per_chunk(s: &State) -> usize {
    let mut buf = Vec::new();
    write_json(&StateMessage::from(s), &mut buf).unwrap();
    let state = buf.len();
    write_json(&TimingMessage::from(s), &mut buf).unwrap();
    CHUNK_BYTES.div_ceil(state + buf.len() + 2 * 31)
}

/// A state of cycle `c` with numbers in every field a run fills.
fn state(run_id: u64, c: u64) -> State {
    let t = c as f64 * 1e-3;
    let mut s = State {
        run_id,
        cycle: c,
        t_ns: 10_000 * MS + c * MS,
        t_run_ns: c * MS,
        mode: 2,
        kp: [4.0; 3],
        ..State::default()
    };
    for j in 0..3 {
        s.theta_ref[j] = 0.5 * ((1.0 + j as f64) * t).sin();
        s.theta_meas[j] = s.theta_ref[j] - 0.001 * (t * 7.0).cos();
        s.error[j] = s.theta_ref[j] - s.theta_meas[j];
    }
    s.psi = 0.2 * t;
    s.timing.wake_latency_ns = 15_000 + (c * 7919) % 20_000;
    s
}

/// The pid of a process that has exited.
fn dead_pid() -> u32 {
    let mut c = Command::new("true").spawn().unwrap();
    let pid = c.id();
    c.wait().unwrap();
    pid
}

/// The `.part` an rdb-log with `pid` leaves when killed after `cycles`
/// cycles of run `run_id`: what it still held in memory is lost.
fn part_of_a_killed_logger(dir: &Path, run_id: u64, pid: u32, cycles: u64) -> PathBuf {
    let stem = format!(".run_{run_id}_{pid}");
    let mut f = RunFile::create(dir, &stem).unwrap();
    let mut start = Event::new(EventKind::RunStart, run_id, 0, 10_000 * MS).with_text("traj_x");
    start.aux = u64::from(ipc::IPC_VERSION);
    f.write_event(&start, Source::Rdbd).unwrap();
    for (key, doc) in [
        (RunInfoKey::Robot, "radius = 1"),
        (RunInfoKey::Config, "kp = 4"),
    ] {
        for e in Event::run_info(run_id, 0, 10_000 * MS, key, doc) {
            f.write_event(&e, Source::Rdbd).unwrap();
        }
    }
    for c in 0..cycles {
        f.write_state(&state(run_id, c)).unwrap();
    }
    // As kill -9: no destructor, no flush.
    std::mem::forget(f);
    dir.join(format!("{stem}.mcap.part"))
}

fn rdb_log(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rdb-log"))
        .args(args)
        .output()
        .unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_file_is_readable_up_to_its_last_chunk_while_it_is_written() {
    let d = temp_dir("log-flush");
    let mut f = RunFile::create(&d, ".run_1_1").unwrap();
    let n = 1500;
    for c in 0..n {
        f.write_state(&state(1, c)).unwrap();
    }
    // Read while the writer still holds the file open, as after a kill -9.
    let (run, damage) = read_run_until_damage(&d.join(".run_1_1.mcap.part")).unwrap();
    assert!(damage.is_some(), "an unfinished file");
    for (i, s) in run.states.iter().enumerate() {
        assert_eq!(s.cycle, i as u64);
    }
    assert_eq!(
        rdb_log::writer::CHUNK_SIZE,
        CHUNK_BYTES as u64,
        "as docs/ipc.md says"
    );
    let chunk = cycles_per_chunk(&state(1, n - 1));
    assert!(
        run.states.len() + chunk >= n as usize,
        "{} of {n} cycles readable; one chunk holds {chunk}",
        run.states.len()
    );
    drop(f);
}

#[test]
fn a_quiet_run_is_flushed_within_a_second() {
    let d = temp_dir("log-quiet");
    let mut r = Recorder::new(RecorderConfig::new(d.to_path_buf()));
    let t0 = 10_000 * MS;
    for c in 0..10 {
        r.on_state(&state(3, c), t0 + c * MS).unwrap();
    }
    r.on_tick(t0 + 1100 * MS).unwrap();
    assert!(r.recording(), "not stale yet");
    let part = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_str().unwrap().ends_with(".mcap.part"))
        .expect("the open run file");
    let (run, _) = read_run_until_damage(&part).unwrap();
    assert_eq!(run.states.len(), 10, "the 10 cycles are on disk");
    std::mem::forget(r);
}

#[test]
fn recover_finishes_a_part_up_to_the_damage() {
    let d = temp_dir("log-recover");
    let part = part_of_a_killed_logger(&d, 77, dead_pid(), 3000);
    let (before, damage) = read_run_until_damage(&part).unwrap();
    assert!(damage.is_some(), "a cut file");
    assert!(!before.states.is_empty());
    let out = d.join("recovered.mcap");
    let o = rdb_log(&["recover", s(&part), "--out", s(&out)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_eq!(text(&o.stdout).trim(), s(&out), "the path alone on stdout");
    assert!(!part.exists(), "the .part is removed once recovered");

    let run = read_run(&out).unwrap();
    assert_eq!(
        run.states, before.states,
        "every complete message, bit for bit"
    );
    assert_eq!(run.state_sequences, before.state_sequences);
    assert_eq!(run.events, before.events);
    let last = before.states.last().unwrap().cycle;
    let md = &run.metadata;
    assert_eq!(md["robot"], "radius = 1");
    assert_eq!(md["config"], "kp = 4");
    assert_eq!(md["trajectory"], "traj_x");
    assert_eq!(md["run_id"], "77");
    assert_eq!(md["ipc_version"], ipc::IPC_VERSION.to_string());
    assert_eq!(md["end_reason"], "recovered");
    assert_eq!(md["states"], before.states.len().to_string());
    assert_eq!(md["first_cycle"], "0");
    assert_eq!(md["last_cycle"], last.to_string());
    assert_eq!(
        md["recovered_from"],
        part.file_name().unwrap().to_str().unwrap()
    );
    assert!(
        md["recovered_stopped_at"].contains(&format!("after cycle {last}")),
        "{md:?}"
    );
    // A finished file reads back whole.
    let (_, damage) = read_run_until_damage(&out).unwrap();
    assert!(damage.is_none());
}

#[test]
fn recover_names_the_file_like_a_finished_run_and_keep_keeps_the_part() {
    let d = temp_dir("log-recover-name");
    let part = part_of_a_killed_logger(&d, 78, dead_pid(), 1000);
    let o = rdb_log(&["recover", s(&part), "--keep"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = PathBuf::from(text(&o.stdout).trim());
    assert_eq!(out.parent(), Some(d.as_ref()), "beside the .part");
    let name = out.file_name().unwrap().to_str().unwrap();
    assert!(name.ends_with("_traj_x_78.mcap"), "{name}");
    assert!(read_run(&out).is_ok());
    assert!(part.exists(), "--keep");
}

#[test]
fn recover_refuses_the_file_of_a_living_process_and_what_is_not_a_run_file() {
    let d = temp_dir("log-recover-refuse");
    // This test process is alive: as a running rdb-log, it may still write.
    let me = std::process::id();
    let part = part_of_a_killed_logger(&d, 79, me, 1000);
    let bytes = std::fs::read(&part).unwrap();
    let o = rdb_log(&["recover", s(&part)]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains(s(&part)) && err.contains(&format!("process {me} is alive")),
        "{err}"
    );
    assert_eq!(std::fs::read(&part).unwrap(), bytes, "left alone");

    let junk = d.join("junk.mcap.part");
    std::fs::write(&junk, b"not mcap at all").unwrap();
    let o = rdb_log(&["recover", s(&junk)]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains(s(&junk)) && err.contains("not a readable MCAP file"),
        "{err}"
    );
    assert!(junk.exists());

    let missing = d.join("missing.mcap.part");
    let o = rdb_log(&["recover", s(&missing)]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains(s(&missing)));
}

#[test]
fn a_start_recovers_the_parts_of_dead_processes_and_leaves_the_living_alone() {
    let d = temp_dir("log-start-recover");
    let dead = part_of_a_killed_logger(&d, 80, dead_pid(), 1000);
    let living = part_of_a_killed_logger(&d, 81, std::process::id(), 1000);
    let living_bytes = std::fs::read(&living).unwrap();
    let prefix = ServicePrefix::unique("log_start_recover");
    let mut log = KillOnDrop(
        Command::new(env!("CARGO_BIN_EXE_rdb-log"))
            .args(["--out-dir", s(&d), "--prefix", prefix.as_str()])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    );
    wait::until(
        "the dead process's .part recovered",
        Duration::from_secs(30),
        || (!dead.exists()).then_some(()),
    );
    interrupt(&log);
    let status = wait_with_limit(&mut log, Duration::from_secs(30));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut log.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "{err}");
    let mut out = String::new();
    std::io::Read::read_to_string(&mut log.stdout.take().unwrap(), &mut out).unwrap();
    assert_eq!(out, "", "recovered files are logged, not printed as runs");
    assert_eq!(std::fs::read(&living).unwrap(), living_bytes, "left alone");
    let recovered: Vec<PathBuf> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    assert_eq!(recovered.len(), 1, "{recovered:?}\n{err}");
    let run = read_run(&recovered[0]).unwrap();
    assert_eq!(run.metadata["run_id"], "80");
    assert!(err.contains("recovered"), "{err}");
}
