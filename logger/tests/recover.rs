//! Files that survive a crash: flushed at chunk boundaries while written,
//! and `rdb-log recover` (by hand, and at every start) turning a `.part`
//! left by a killed rdb-log into a finished MCAP file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use contract::{write_json, Source, StateMessage, TimingMessage};
use ipc::{Event, EventKind, RunInfoKey, ServicePrefix, State};
use kit::dir::temp_dir;
use kit::process::{interrupt, wait_with_limit, KillOnDrop};
use kit::wait;
use rdb_log::read::{read_run, read_run_until_damage};
use rdb_log::recorder::{Recorder, RecorderConfig};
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

/// The real rdb-log recording into `dir` on `prefix`, its output piped.
fn start_logger(dir: &Path, prefix: &ServicePrefix) -> KillOnDrop {
    KillOnDrop(
        Command::new(env!("CARGO_BIN_EXE_rdb-log"))
            .args(["--out-dir", s(dir), "--prefix", prefix.as_str()])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    )
}

/// Starts the real rdb-log on `dir` (its start-up recovery runs), stops it
/// with SIGINT once attached, and returns what it logged; it must succeed.
fn start_and_stop_logger(dir: &Path, tag: &str) -> String {
    let prefix = ServicePrefix::unique(tag);
    let mut log = start_logger(dir, &prefix);
    wait::attached(&prefix, "rdb-log attached", Duration::from_secs(30), |a| {
        a.state_subscribers >= 1 && a.event_subscribers >= 1
    });
    interrupt(&log);
    let status = wait_with_limit(&mut log, Duration::from_secs(30));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut log.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "{err}");
    err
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
    assert!(part.exists(), "with --out the .part is kept");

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

/// Before: `rdb-log recover RUN.mcap` took a finished run file, wrote it
/// again under another name and removed the original, `--out` too; and a
/// `.part` that gave nothing was removed. Now a file not named `.part` is
/// refused (exit 2) and left as it was, `--out` keeps its input, and the
/// input goes only once a finished file replaces it.
#[test]
fn recover_refuses_a_finished_run_and_removes_only_what_it_replaced() {
    let d = temp_dir("log-recover-finished");
    let mut f = RunFile::create(&d, "run").unwrap();
    for c in 0..100 {
        f.write_state(&state(96, c)).unwrap();
    }
    let finished = f.finish(Default::default(), "run").unwrap();
    let bytes = std::fs::read(&finished).unwrap();
    let out = d.join("again.mcap");
    for args in [vec![s(&finished)], vec![s(&finished), "--out", s(&out)]] {
        let o = rdb_log(&[&["recover"], &args[..]].concat());
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(&format!("{}: not an unfinished run file", s(&finished))),
            "{err}"
        );
        assert_eq!(std::fs::read(&finished).unwrap(), bytes, "{args:?}");
        assert!(!out.exists());
    }
    assert_eq!(named(&d, ".mcap").len(), 1, "nothing written beside it");

    // A .part with nothing in it but the magic: nothing written, so kept.
    let empty = d.join(format!(".run_97_{}.mcap.part", dead_pid()));
    std::fs::write(&empty, mcap::MAGIC).unwrap();
    let o = rdb_log(&["recover", s(&empty)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("nothing to recover"));
    assert!(empty.exists(), "kept: nothing replaced it");

    // --out keeps the .part; without it the .part goes once recovered.
    let part = part_of_a_killed_logger(&d, 98, dead_pid(), 1000);
    let o = rdb_log(&["recover", s(&part), "--out", s(&out)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(read_run(&out).is_ok());
    assert!(part.exists(), "--out keeps the input");
    let o = rdb_log(&["recover", s(&part)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(read_run(Path::new(text(&o.stdout).trim())).is_ok());
    assert!(!part.exists(), "removed once a finished file replaced it");
}

#[test]
fn a_start_recovers_the_parts_of_dead_processes_and_leaves_the_living_alone() {
    let d = temp_dir("log-start-recover");
    let dead = part_of_a_killed_logger(&d, 80, dead_pid(), 1000);
    let living = part_of_a_killed_logger(&d, 81, std::process::id(), 1000);
    let living_bytes = std::fs::read(&living).unwrap();
    let prefix = ServicePrefix::unique("log_start_recover");
    let mut log = start_logger(&d, &prefix);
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

/// The files in `d` whose names contain `part`.
fn named(d: &Path, part: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_str().unwrap().contains(part))
        .collect();
    v.sort();
    v
}

/// States that are the original's (indexed by cycle) bit for bit: a
/// recovery may lose cycles, never alter one. A cycle's timing message may
/// be lost with the chunk after its state's.
fn assert_unaltered(states: &[State], original: &[State], what: &str) {
    for s in states {
        let mut o = original[s.cycle as usize];
        if s.timing == Default::default() {
            o.timing = Default::default();
        }
        assert_eq!(*s, o, "{what}: cycle {}", s.cycle);
    }
}

/// In a new directory, the `.part` of a killed rdb-log (a dead pid) with
/// `cycles` of run `run_id`, and its bytes.
fn killed_part(tag: &str, run_id: u64, cycles: u64) -> (kit::dir::TestDir, u32, PathBuf, Vec<u8>) {
    let d = temp_dir(tag);
    let pid = dead_pid();
    let part = part_of_a_killed_logger(&d, run_id, pid, cycles);
    let bytes = std::fs::read(&part).unwrap();
    (d, pid, part, bytes)
}

/// 60 bit flips anywhere in a file of `len` bytes after its magic, the same
/// every run (a linear congruential sequence).
fn seeded_flips(len: usize) -> Vec<(usize, u32)> {
    let mut x: u64 = 18;
    let mut next = || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        x >> 33
    };
    (0..60)
        .map(|_| (8 + next() as usize % (len - 8), next() as u32 % 8))
        .collect()
}

#[test]
fn a_bit_flipped_in_a_part_is_recovered_around_and_never_aborts() {
    // Five chunks of states after the schemas' (a chunk holds ~65 cycles).
    let (d, pid, part, bytes) = killed_part("log-recover-flips", 90, 400);
    let (original, _) = read_run_until_damage(&part).unwrap();
    let fields = kit::mcap_bytes::length_fields(&bytes);
    assert!(fields.len() > 20, "{} length fields", fields.len());
    // Every length field: low bits misalign what follows, high bits claim
    // more than the file. Then flips anywhere, chunk data most of them (a
    // record length inside a chunk made rdb-log abort allocating 3e18 bytes).
    let mut flips: Vec<(usize, u32)> = fields
        .iter()
        .flat_map(|&(offset, width)| {
            [0, 13, 30, 40, 62]
                .into_iter()
                .filter(move |&bit| bit < 8 * width as u32)
                .map(move |bit| (offset + bit as usize / 8, bit % 8))
        })
        .collect();
    flips.extend(seeded_flips(bytes.len()));
    let records = kit::mcap_bytes::records(&bytes);
    let mut set_aside = 0;
    for (offset, bit) in flips {
        let what = format!("bit {bit} of byte {offset}");
        // What lies wholly before the damaged record must survive.
        let before = records
            .iter()
            .rev()
            .find(|r| r.offset <= offset)
            .map_or(8, |r| r.offset);
        let whole_before = {
            let cut = d.join("cut.mcap.part");
            std::fs::write(&cut, &bytes[..before]).unwrap();
            let (run, _) = read_run_until_damage(&cut).unwrap();
            run.states.len()
        };
        let flipped = d.join(format!(".run_90_{pid}.mcap.part"));
        std::fs::write(&flipped, kit::mcap_bytes::flipped(&bytes, offset, bit)).unwrap();
        let out = d.join("out.mcap");
        let opts = rdb_log::recover::RecoverOptions {
            out: Some(out.clone()),
            keep_part: false,
        };
        match rdb_log::recover::recover(&flipped, &opts) {
            Ok(r) => {
                let states = match &r.out {
                    Some(out) => read_run(out).unwrap().states,
                    None => Vec::new(),
                };
                assert_unaltered(&states, &original.states, &what);
                assert!(
                    states.len() >= whole_before,
                    "{what}: {} of {whole_before}",
                    states.len()
                );
                if let Some(aside) = &r.set_aside {
                    assert_eq!(
                        std::fs::read(aside).unwrap().len(),
                        bytes.len(),
                        "{what}: kept whole"
                    );
                    std::fs::remove_file(aside).unwrap();
                    set_aside += 1;
                }
            }
            Err(e) => {
                assert!(e.to_string().contains(s(&flipped)), "{what}: {e}");
                assert_eq!(whole_before, 0, "{what}: {e}");
            }
        }
        let _ = std::fs::remove_file(&out);
        let _ = std::fs::remove_file(&flipped);
        assert_eq!(named(&d, "recovering"), Vec::<PathBuf>::new(), "{what}");
    }
    assert!(set_aside > 0, "some flips are damage beyond a cut end");
}

#[test]
fn a_start_sets_aside_the_parts_it_cannot_read_once_and_records_on() {
    let (d, pid, good, bytes) = killed_part("log-start-damaged", 91, 3000);
    let records = kit::mcap_bytes::records(&bytes);
    // The header record's length claims most of the file system: unreadable.
    let header = d.join(format!(".run_92_{pid}.mcap.part"));
    std::fs::write(
        &header,
        kit::mcap_bytes::flipped(&bytes, records[0].offset + 8, 6),
    )
    .unwrap();
    // A chunk in the middle claims 2^40 bytes more: what is before it is whole.
    let chunks: Vec<_> = records.iter().filter(|r| r.opcode == 0x06).collect();
    assert!(chunks.len() >= 4, "{chunks:?}");
    let middle = d.join(format!(".run_93_{pid}.mcap.part"));
    std::fs::write(
        &middle,
        kit::mcap_bytes::flipped(&bytes, chunks[chunks.len() / 2].offset + 6, 0),
    )
    .unwrap();
    let junk = d.join(format!(".run_94_{pid}.mcap.part"));
    std::fs::write(&junk, b"not mcap").unwrap();
    std::fs::remove_file(&good).unwrap();

    let start = |tag: &str| start_and_stop_logger(&d, tag);
    let err = start("log_start_damaged");
    for (id, what) in [(92, "cannot read"), (93, "damaged"), (94, "cannot read")] {
        let aside = d.join(format!("run_{id}_{pid}.mcap.part.damaged"));
        assert!(aside.exists(), "{id} set aside\n{err}");
        assert_eq!(
            err.lines()
                .filter(|l| l.contains("ERROR") && l.contains(&format!("run_{id}_")))
                .count(),
            1,
            "one error for {id} ({what})\n{err}"
        );
    }
    assert_eq!(
        std::fs::read(d.join(format!("run_93_{pid}.mcap.part.damaged")))
            .unwrap()
            .len(),
        bytes.len()
    );
    let recovered: Vec<PathBuf> = named(&d, "_93.mcap");
    assert_eq!(recovered.len(), 1, "{:?}\n{err}", named(&d, ""));
    let run = read_run(&recovered[0]).unwrap();
    let (original, _) =
        read_run_until_damage(&d.join(format!("run_93_{pid}.mcap.part.damaged"))).unwrap();
    assert!(!run.states.is_empty());
    assert_eq!(run.states, original.states, "the chunks before the damage");
    assert_eq!(
        named(&d, ".part").len(),
        3,
        "only the damaged files: {:?}",
        named(&d, "")
    );
    assert_eq!(named(&d, "recovering"), Vec::<PathBuf>::new());
    assert_eq!(named(&d, ".reserve"), Vec::<PathBuf>::new());

    // Set aside once: the next start neither tries them again nor says a word.
    let again = start("log_start_damaged2");
    assert!(
        !again.contains("ERROR") && !again.contains("WARN"),
        "{again}"
    );
    assert_eq!(named(&d, ".damaged").len(), 3);
}

#[test]
fn a_bit_flipped_in_a_chunks_data_is_damage_not_altered_cycles() {
    let d = temp_dir("log-crc");
    let mut f = RunFile::create(&d, "run").unwrap();
    for c in 0..1000 {
        f.write_state(&state(95, c)).unwrap();
    }
    let file = f.finish(Default::default(), "run").unwrap();
    let bytes = std::fs::read(&file).unwrap();
    let original = read_run(&file).unwrap().states;
    // Chunk 0 holds the schemas; 1 and 2, states.
    let (offset, bit) = kit::mcap_bytes::silently_altering_flip(&bytes, 2)
        .expect("a flip in chunk 2 that reads without error when no CRC is checked");
    let damaged = d.join("damaged.mcap");
    std::fs::write(&damaged, kit::mcap_bytes::flipped(&bytes, offset, bit)).unwrap();

    let e = read_run(&damaged).unwrap_err().to_string();
    assert!(
        e.contains(s(&damaged)) && e.contains("Chunk CRC failed"),
        "{e}"
    );
    let (run, damage) = read_run_until_damage(&damaged).unwrap();
    let damage = damage.expect("damage");
    assert!(damage.to_string().contains("altered"), "{damage}");
    assert!(!run.states.is_empty());
    assert_unaltered(&run.states, &original, "before the damage");

    let csv = d.join("out.csv");
    let o = rdb_log(&["export", s(&damaged), "--csv", s(&csv)]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains(s(&damaged)) && err.contains("damaged after cycle"),
        "{err}"
    );

    // Recovery skips the damaged chunk and keeps every other.
    let part = d.join(format!(".run_95_{}.mcap.part", dead_pid()));
    std::fs::copy(&damaged, &part).unwrap();
    let o = rdb_log(&["recover", s(&part)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = PathBuf::from(text(&o.stdout).trim());
    let recovered = read_run(&out).unwrap().states;
    assert_unaltered(&recovered, &original, "recovered");
    assert!(
        recovered.len() > run.states.len(),
        "chunks after the damaged one"
    );
    assert!(recovered.len() < original.len(), "not the damaged chunk");
    assert!(text(&o.stderr).contains("damaged"), "{}", text(&o.stderr));
    assert!(!part.exists());
    assert_eq!(named(&d, ".part.damaged").len(), 1, "kept whole, aside");
}

#[test]
fn only_damage_sets_a_part_aside_not_an_error_reading_it() {
    use rdb_log::read::ReadError;
    let path = PathBuf::from("d/.run_1_2.mcap.part");
    let io = |source| ReadError::Io {
        path: path.clone(),
        source,
    };
    for e in [
        io(std::io::Error::from(std::io::ErrorKind::PermissionDenied)),
        io(std::io::Error::from_raw_os_error(5)), // EIO
        io(std::io::Error::from(std::io::ErrorKind::FileTooLarge)),
    ] {
        assert!(!e.is_damage(), "{e}");
    }
    for e in [
        ReadError::NotMcap { path: path.clone() },
        ReadError::Mcap {
            path: path.clone(),
            source: mcap::McapError::UnexpectedEof,
        },
    ] {
        assert!(e.is_damage(), "{e}");
    }
}

#[test]
fn a_start_leaves_a_part_it_cannot_read_now_where_it_is_and_records_on() {
    let d = temp_dir("log-start-unreadable");
    let pid = dead_pid();
    // Longer than the bound a recording is read within (a long run), and
    // sparse: 2 GiB that take no room. Root reads it as anyone would.
    let big = d.join(format!(".run_95_{pid}.mcap.part"));
    let f = std::fs::File::create(&big).unwrap();
    f.set_len(files::RECORDING.max_bytes + 1).unwrap();
    drop(f);
    // Not a file: an I/O error (EISDIR) for root too.
    let dir = d.join(format!(".run_96_{pid}.mcap.part"));
    std::fs::create_dir(&dir).unwrap();

    let start = |tag: &str| start_and_stop_logger(&d, tag);
    // Each start tries again, and says why it could not, once per file.
    for tag in ["log_start_unreadable", "log_start_unreadable2"] {
        let err = start(tag);
        assert!(!err.contains("ERROR"), "{err}");
        for (id, why) in [(95, "more than"), (96, "directory")] {
            let warned: Vec<&str> = err
                .lines()
                .filter(|l| l.contains("WARN") && l.contains(&format!(".run_{id}_{pid}.mcap.part")))
                .collect();
            assert_eq!(warned.len(), 1, "one warning for {id}\n{err}");
            assert!(warned[0].contains(why), "{id}: {}", warned[0]);
        }
        assert_eq!(
            std::fs::metadata(&big).unwrap().len(),
            files::RECORDING.max_bytes + 1,
            "{err}"
        );
        assert!(dir.is_dir(), "{err}");
        assert_eq!(named(&d, ".damaged"), Vec::<PathBuf>::new(), "{err}");
        assert_eq!(named(&d, "claimed"), Vec::<PathBuf>::new(), "{err}");
    }
}
