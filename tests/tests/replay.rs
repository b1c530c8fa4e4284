//! `rdbd --replay` as a user runs it, on a run recorded by the real rdb-log
//! from the real rdbd: a loopback 8mm_30dps run with a pause, a resume and a
//! Kp change sent over rdb/control, and a 200 ms stall of the whole process
//! (SIGSTOP/SIGCONT) in the middle.
//!
//! - `--verify` finds no divergence; a what-if `--kp` diverges exactly at the
//!   first cycle where the gain changes a command, not before;
//! - a file cut at half its size replays its first part and says where it
//!   stopped; files that are not rdbd recordings are refused by name;
//! - `--into-sim` on the loopback recording (same seed) matches exactly;
//! - rdb-mon attached during a replay sees the replayed states.

use ipc::{ServicePrefix, State};
use kit::dir::{temp_dir, TestDir};
use kit::process::{bin, stall, wait_with_limit, KillOnDrop};
use kit::rig::{logger, monitor, print_value, rdbd_loopback};
use kit::wait;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::Duration;

const LIMIT: Duration = Duration::from_secs(60);

/// The recorded run every test here replays, made once.
struct Recorded {
    _dir: TestDir,
    file: PathBuf,
    /// rdbd's own report of the recorded run.
    report: serde_json::Value,
    /// The gain the run was switched to mid-run, over rdb/control.
    kp_changed_to: f64,
}

/// The tests of this file run one at a time: the pty run is a live run
/// whose timing (and so how exactly it replays) suffers when the other
/// tests' replays share its two CPUs.
fn one_at_a_time() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn recorded() -> &'static Recorded {
    static RUN: OnceLock<Recorded> = OnceLock::new();
    RUN.get_or_init(record)
}

fn send(prefix: &ServicePrefix, what: &str) -> String {
    let o = Command::new(bin("rdb-mon"))
        .args(["--prefix", prefix.as_str(), "--send", what])
        .output()
        .expect("rdb-mon --send");
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{what}: {text} {}",
        String::from_utf8_lossy(&o.stderr)
    );
    text
}

fn record() -> Recorded {
    let dir = temp_dir("replay-rec");
    let logs = dir.join("logs");
    let prefix = ServicePrefix::unique("replayrec");
    let mut log = logger(&logs, &prefix);
    let (_mon, mut shown) = monitor(&prefix);
    wait::attached(&prefix, "rdb-log and rdb-mon attached", LIMIT, |a| {
        a.state_subscribers >= 2 && a.event_subscribers >= 1
    });
    let mut daemon = rdbd_loopback("8mm_30dps", &dir, &prefix);
    let running_at = |t0: f64| {
        move |l: &str| {
            print_value(l, "mode") == Some("Running")
                && print_value(l, "t")
                    .and_then(|t| t.parse::<f64>().ok())
                    .is_some_and(|t| t >= t0)
        }
    };
    shown.wait_for("Running at t >= 2 s", LIMIT, running_at(2.0));
    send(&prefix, "pause");
    // Paused on purpose for a while, so the pause shows in the run.
    std::thread::sleep(Duration::from_millis(300));
    send(&prefix, "resume");
    shown.wait_for("Running at t >= 4 s", LIMIT, running_at(4.0));
    let kp = 0.12;
    send(&prefix, &format!("kp={kp}"));
    shown.wait_for("Running at t >= 6 s", LIMIT, running_at(6.0));
    stall(&daemon, Duration::from_millis(200));
    assert!(wait_with_limit(&mut daemon, Duration::from_secs(90)).success());
    let file = wait::until("rdb-log's finished file", LIMIT, || mcap_files(&logs).pop());
    kit::process::interrupt(&log);
    wait_with_limit(&mut log, Duration::from_secs(20));
    let report = kit::rig::read_report(dir.path());
    Recorded {
        _dir: dir,
        file,
        report,
        kp_changed_to: kp,
    }
}

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    v.sort();
    v
}

/// `rdbd --replay FILE ARGS… --out-dir OUT` and its JSON report, if it wrote one.
fn replay(file: &Path, args: &[&str], out: &Path) -> (Output, Option<serde_json::Value>) {
    let o = Command::new(bin("rdbd"))
        .arg("--replay")
        .arg(file)
        .args(args)
        .arg("--out-dir")
        .arg(out)
        .env("RDBD_CACHE_DIR", out.join("cache"))
        .stdin(Stdio::null())
        .output()
        .expect("rdbd --replay");
    let json = std::fs::read_dir(out).ok().and_then(|d| {
        d.filter_map(|e| e.ok().map(|e| e.path()))
            .find(|p| p.to_string_lossy().ends_with(".json"))
            .map(|p| serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap())
    });
    (o, json)
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// The recorded states, read as the replay reads them.
fn states(file: &Path) -> Vec<State> {
    rdb_log::read::read_run(file).unwrap().states
}

#[test]
fn the_recorded_run_replays_bit_for_bit() {
    let _one = one_at_a_time();
    let rec = recorded();
    // The run has what steers a replay: the stall, and the three requests.
    let missed = rec.report["cycles"]["missed"].as_u64().unwrap();
    assert!(
        missed >= 150,
        "the 200 ms stall shows as missed periods: {missed}"
    );
    let run = rdb_log::read::read_run(&rec.file).unwrap();
    let acks: Vec<(u32, String)> = run
        .rdbd_events
        .iter()
        .filter(|e| e.kind() == Some(ipc::EventKind::ControlAck))
        .map(|e| (e.code, e.text().to_string()))
        .collect();
    let kinds: Vec<u32> = acks.iter().map(|a| a.0).collect();
    use ipc::ControlKind as K;
    assert_eq!(
        kinds,
        [K::Pause as u32, K::Resume as u32, K::SetKp as u32],
        "{acks:?}"
    );

    let out = temp_dir("replay-verify");
    let (o, json) = replay(
        &rec.file,
        &["--verify", "--speed", "max", "--no-ipc"],
        out.path(),
    );
    assert!(o.status.success(), "{}\n{}", stdout(&o), stderr(&o));
    assert!(
        stdout(&o).contains("verify              OK"),
        "{}",
        stdout(&o)
    );
    let r = json.expect("replay report");
    assert_eq!(r["replay"]["verified"], true, "{r:#}");
    assert_eq!(r["replay"]["of_run"], rec.report["run_id"]);
    assert_eq!(
        r["replay"]["cycles_replayed"].as_u64(),
        rec.report["cycles"]["executed"].as_u64()
    );
    assert_eq!(r["cycles"]["missed"], rec.report["cycles"]["missed"]);
    assert_eq!(r["energy"]["motor_j"], rec.report["energy"]["motor_j"]);
}

#[test]
fn a_gain_what_if_diverges_at_the_first_cycle_where_the_gain_matters_and_not_before() {
    let _one = one_at_a_time();
    let rec = recorded();
    let new_kp = 0.2f64;
    // Independently of rdbd: the first recorded cycle with the servo on
    // whose duty the new gain changes, before the run's own Kp change.
    let expected = states(&rec.file)
        .iter()
        .take_while(|s| f64::from(s.kp[0]) != rec.kp_changed_to)
        .find(|s| {
            let servo = matches!(s.mode, 1..=3) && s.fault_flags & ipc::fault::LINK_LOST == 0;
            servo
                && (0..3).any(|j| {
                    let duty = (new_kp * s.error[j].to_degrees()).clamp(-1.0, 1.0) as f32;
                    duty != s.duty[j]
                })
        })
        .map(|s| s.cycle)
        .expect("the gain matters somewhere before the run's own change");
    let out = temp_dir("replay-kp");
    let (o, json) = replay(
        &rec.file,
        &["--kp", "0.2", "--speed", "max", "--no-ipc"],
        out.path(),
    );
    assert!(o.status.success(), "{}\n{}", stdout(&o), stderr(&o));
    let r = json.expect("replay report");
    let d = &r["replay"]["divergence"];
    assert_eq!(d["cycle"].as_u64(), Some(expected), "{r:#}");
    assert!(d["field"].as_str().unwrap().starts_with("duty["), "{d}");
    assert_eq!(r["replay"]["what_if"], "--kp 0.2");
    // Open loop over the recorded sensors: the references do not move.
    let signals = r["replay"]["signals"].as_array().unwrap();
    let theta = signals
        .iter()
        .find(|s| s["signal"] == "theta_ref[0]")
        .unwrap();
    assert!(theta["first_cycle"].is_null(), "{theta}");
    assert!(stdout(&o).contains("what-if series"), "{}", stdout(&o));
}

#[test]
fn a_file_cut_at_half_its_size_replays_its_first_part_and_says_where_it_stopped() {
    let _one = one_at_a_time();
    let rec = recorded();
    let dir = temp_dir("replay-cut");
    let cut = dir.join("cut.mcap");
    let bytes = std::fs::read(&rec.file).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out = dir.join("out");
    let (o, json) = replay(&cut, &["--verify", "--speed", "max", "--no-ipc"], &out);
    // Verified only as far as the file goes (review, 2026-12-25: it exited
    // 0 and said "every command ... equal" for half a run): status 3.
    assert_eq!(o.status.code(), Some(3), "{}\n{}", stdout(&o), stderr(&o));
    let text = stdout(&o);
    assert!(
        text.contains("stopped early") && text.contains("damaged after cycle"),
        "{text}"
    );
    assert!(
        text.contains("verify              OK UP TO cycle") && !text.contains("every command"),
        "{text}"
    );
    let r = json.expect("replay report");
    let replayed = r["replay"]["cycles_replayed"].as_u64().unwrap();
    let executed = rec.report["cycles"]["executed"].as_u64().unwrap();
    assert!(
        replayed > 1000 && replayed < executed,
        "{replayed} of {executed} cycles"
    );
    // What is there replays exactly, which is not the run verified.
    assert_eq!(r["replay"]["verified"], false, "{r:#}");
    assert!(r["replay"]["divergence"].is_null(), "{r:#}");
    assert!(r["replay"]["cut"].is_string(), "{r:#}");
}

#[test]
fn files_that_are_not_rdbd_recordings_are_refused_by_name() {
    let _one = one_at_a_time();
    let dir = temp_dir("replay-bad");
    // An MCAP file of someone else's.
    let foreign = dir.join("foreign.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&foreign).unwrap(),
        ))
        .unwrap();
        let ch = w
            .add_channel(0, "/camera/image", "raw", &Default::default())
            .unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: 0,
                publish_time: 0,
            },
            b"pixels",
        )
        .unwrap();
        w.finish().unwrap();
    }
    let text = dir.join("notes.mcap");
    std::fs::write(&text, "not an mcap file at all\n").unwrap();
    for (file, expect) in [
        (&foreign, "not an rdbd recording"),
        (&text, "not a readable MCAP file"),
        (&dir.join("missing.mcap"), "missing.mcap"),
    ] {
        let (o, _) = replay(file, &["--no-ipc"], &dir.join("out"));
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        let err = stderr(&o);
        assert!(
            err.contains(expect) && err.contains(&*file.to_string_lossy()),
            "{err}"
        );
    }
}

#[test]
fn into_sim_on_a_loopback_recording_reproduces_it_exactly() {
    let _one = one_at_a_time();
    let rec = recorded();
    let out = temp_dir("replay-sim");
    let (o, json) = replay(&rec.file, &["--into-sim"], out.path());
    assert!(o.status.success(), "{}\n{}", stdout(&o), stderr(&o));
    assert!(
        stdout(&o).contains("reproduces the run exactly"),
        "{}",
        stdout(&o)
    );
    let r = json.expect("into-sim report");
    assert_eq!(r["identical_samples"], r["compared"], "{r:#}");
    assert!(r["compared"].as_u64().unwrap() > 10_000);
    assert_eq!(r["rolling_angle_error_max_deg"], 0.0);

    // The report is named after the recorded run: a second replay into
    // the same folder replaced the first's. It takes a new name, says it,
    // and the first is left as it was.
    let first = out.join(format!("rdbd-{}-into-sim.json", rec.report["run_id"]));
    let before = std::fs::read(&first).expect("the first report under the run's name");
    std::fs::write(&first, b"{\"mine\": 1}").unwrap();
    let (o, _) = replay(&rec.file, &["--into-sim"], out.path());
    assert!(o.status.success(), "{}\n{}", stdout(&o), stderr(&o));
    let second = out.join(format!("rdbd-{}-into-sim-1.json", rec.report["run_id"]));
    assert!(
        stdout(&o).contains(&format!("report              {}", second.display())),
        "{}",
        stdout(&o)
    );
    assert_eq!(std::fs::read(&first).unwrap(), b"{\"mine\": 1}");
    assert_eq!(
        std::fs::read(&second).unwrap(),
        before,
        "the same comparison"
    );
}

#[test]
fn a_monitor_attached_during_a_replay_sees_the_replayed_states() {
    let _one = one_at_a_time();
    let rec = recorded();
    let out = temp_dir("replay-mon");
    let prefix = ServicePrefix::unique("replaymon");
    let (mut mon, mut shown) = monitor(&prefix);
    wait::attached(&prefix, "rdb-mon attached", LIMIT, |a| {
        a.state_subscribers >= 1
    });
    let mut child = KillOnDrop(
        Command::new(bin("rdbd"))
            .arg("--replay")
            .arg(&rec.file)
            .args(["--speed", "4", "--out-dir"])
            .arg(out.path())
            .env("RDB_IPC_PREFIX", prefix.as_str())
            .env("RDBD_CACHE_DIR", out.join("cache"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let line = shown.wait_for("a replayed Running state", LIMIT, |l| {
        print_value(l, "mode") == Some("Running") && print_value(l, "stale") == Some("0")
    });
    assert!(wait_with_limit(&mut child, LIMIT).success());
    kit::process::interrupt(&mon);
    wait_with_limit(&mut mon, Duration::from_secs(20));
    let r = kit::rig::read_report(out.path());
    let run = print_value(&line, "run").unwrap();
    assert_eq!(
        run,
        r["run_id"].to_string(),
        "the monitor showed the replay's run"
    );
    assert_ne!(run, rec.report["run_id"].to_string());
}

/// Records a 5 s run of rdbd through rdb-sim on a pty into `dir` and
/// replays it `--into-sim`: the replay's JSON report.
fn record_and_replay_into_sim(dir: &Path) -> serde_json::Value {
    std::fs::create_dir_all(dir).unwrap();
    let logs = dir.join("logs");
    let prefix = ServicePrefix::unique("replaypty");
    let sim = kit::rig::Sim::start(&[]);
    let mut log = logger(&logs, &prefix);
    wait::attached(&prefix, "rdb-log attached", LIMIT, |a| {
        a.state_subscribers >= 1 && a.event_subscribers >= 1
    });
    let mut daemon = KillOnDrop(
        Command::new(bin("rdbd"))
            .args([
                "--port",
                &sim.pty,
                "--traj",
                "8mm_30dps",
                "--duration",
                "5",
                "--out-dir",
            ])
            .arg(dir)
            .env("RDB_IPC_PREFIX", prefix.as_str())
            .env("RDBD_CACHE_DIR", dir.join("cache"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    assert!(wait_with_limit(&mut daemon, LIMIT).success());
    let file = wait::until("rdb-log's finished file", LIMIT, || mcap_files(&logs).pop());
    kit::process::interrupt(&log);
    wait_with_limit(&mut log, Duration::from_secs(20));
    drop(sim);
    let out = dir.join("out");
    let (o, json) = replay(&file, &["--into-sim"], &out);
    assert!(o.status.success(), "{}\n{}", stdout(&o), stderr(&o));
    json.expect("into-sim report")
}

#[test]
fn into_sim_on_a_run_through_rdb_sim_on_a_pty_is_exact_until_the_first_guessed_command() {
    let _one = one_at_a_time();
    let dir = temp_dir("replay-pty");
    // A loaded machine (CI beside other builds) may make the loop take
    // several samples at once from its first cycle: then no command is
    // pinned to its tick and there is nothing to check exactness on. Such
    // a recording is made again, at most three times.
    let mut r = serde_json::Value::Null;
    for attempt in 1..=3 {
        r = record_and_replay_into_sim(&dir.join(format!("attempt{attempt}")));
        if r["compared_before_first_guess"].as_u64().unwrap_or(0) > 0 {
            break;
        }
        eprintln!(
            "attempt {attempt}: the first command was already timed by guess; recording again"
        );
    }
    // The same simulator on the board's clock. While the loop took every
    // sample, the recording pins each command to its board tick and the run
    // is reproduced exactly. Where the loop took several samples at once, a
    // command may be played a tick off; from there the pots differ by a
    // count (0.1°) now and then: one at most on an idle machine, two seen
    // with both CPUs saturated. The share of identical samples is not
    // asserted: it depends on the machine's load while recording (82-85 %
    // idle, 62-77 % with both CPUs saturated).
    let compared = r["compared"].as_f64().unwrap();
    assert!(compared > 4000.0, "{r:#}");
    assert!(
        r["commands_timed_by_guess"].as_f64().unwrap() < compared,
        "{r:#}"
    );
    assert!(
        r["compared_before_first_guess"].as_u64().unwrap() > 0,
        "{r:#}"
    );
    assert_eq!(
        r["identical_before_first_guess"], r["compared_before_first_guess"],
        "{r:#}"
    );
    for j in 0..3 {
        let max = r["joint_error_max_deg"][j].as_f64().unwrap();
        assert!(max <= 0.2 + 1e-9, "joint {j}: {max}° {r:#}");
    }
    assert!(
        r["rolling_angle_error_rms_deg"].is_null(),
        "no true φ over a pty"
    );
}

#[test]
fn a_bit_flipped_in_a_chunks_data_is_reported_as_damage_not_as_a_divergence() {
    let _one = one_at_a_time();
    let rec = recorded();
    let bytes = std::fs::read(&rec.file).unwrap();
    // Chunk 0 holds the schemas; chunk 5, cycles a few tenths of a second in.
    let (offset, bit) = kit::mcap_bytes::silently_altering_flip(&bytes, 5)
        .expect("a flip that reads without error when no CRC is checked");
    let dir = temp_dir("replay-crc");
    let damaged = dir.join("damaged.mcap");
    std::fs::write(&damaged, kit::mcap_bytes::flipped(&bytes, offset, bit)).unwrap();
    let (o, json) = replay(
        &damaged,
        &["--verify", "--speed", "max", "--no-ipc"],
        &dir.join("out"),
    );
    assert_eq!(o.status.code(), Some(3), "{}\n{}", stdout(&o), stderr(&o));
    let text = stdout(&o);
    assert!(
        text.contains("stopped early")
            && text.contains("Chunk CRC failed")
            && !text.contains("DIVERGED"),
        "{text}"
    );
    assert!(
        stderr(&o).contains(&*damaged.to_string_lossy()),
        "{}",
        stderr(&o)
    );
    let r = json.expect("replay report");
    // What is before the damage is equal; the run is not verified.
    assert_eq!(r["replay"]["verified"], false, "{r:#}");
    assert!(r["replay"]["divergence"].is_null(), "{r:#}");
    let replayed = r["replay"]["cycles_replayed"].as_u64().unwrap();
    assert!(
        replayed > 0 && replayed < 2000,
        "{replayed} cycles before chunk 5"
    );
}
