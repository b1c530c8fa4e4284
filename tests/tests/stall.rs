//! Issue 18 items 2 and 6: rdbd stopped (SIGSTOP) for 2 s mid-run over a
//! real pty to rdb-sim, with rdb-log --once attached, then continued
//! (SIGCONT). The board's watchdog zeroed PWM meanwhile and the robot sagged
//! off the path: rdbd approaches the path again from the measured pose (no
//! duty above `control.approach_max_duty`) instead of jumping back on, the
//! report counts the watchdog's trip, rdb-log keeps the whole run in one
//! file (the stall a `Gap` event) and ends with the run, and the recording
//! replays bit-exact.

use ipc::{Mode, ServicePrefix};
use kit::dir::temp_dir;
use kit::process::{bin, stall, wait_with_limit, KillOnDrop};
use kit::rig::{logger_command, rdbd_port_command, read_report, Sim};
use kit::wait;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const LIMIT: Duration = Duration::from_secs(60);
/// `control.approach_max_duty` of the shipped configuration.
const APPROACH_MAX_DUTY: f32 = 0.5;

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.retain(|p| p.extension().is_some_and(|x| x == "mcap"));
    v
}

#[test]
fn a_stalled_host_reapproaches_and_the_run_stays_one_recording() {
    let dir = temp_dir("stall");
    let (logs, cache) = (dir.join("logs"), dir.join("cache"));
    let prefix = ServicePrefix::unique("stall");
    let sim = Sim::start(&[]);
    let port = Path::new(&sim.pty);
    // The path cache warm, so the run plays the path a replay reads.
    let dry = rdbd_port_command(port, "8mm_30dps", &dir, &cache, &prefix)
        .arg("--dry-run")
        .status()
        .expect("rdbd --dry-run");
    assert!(dry.success(), "{dry}");

    let mut log = KillOnDrop(
        logger_command(&logs, &prefix)
            .arg("--once")
            .spawn()
            .expect("spawn rdb-log"),
    );
    wait::attached(&prefix, "rdb-log attached", LIMIT, |a| {
        a.state_subscribers >= 1 && a.event_subscribers >= 1
    });
    let mut daemon = KillOnDrop(
        rdbd_port_command(port, "8mm_30dps", &dir, &cache, &prefix)
            .spawn()
            .expect("spawn rdbd"),
    );
    wait::state(&prefix, "rdbd 3 s into the run", LIMIT, |s| {
        s.mode == Mode::Running as u8 && s.t_run_ns >= 3_000_000_000
    });
    stall(&daemon, Duration::from_secs(2));
    let status = wait_with_limit(&mut daemon, Duration::from_secs(90));
    assert!(status.success(), "rdbd: {status}");
    // --once: rdb-log ends by itself, with the run.
    let logged = wait_with_limit(&mut log, LIMIT);
    assert!(logged.success(), "rdb-log: {logged}");
    drop(sim);

    let r = read_report(&dir);
    assert_eq!(r["end"], "Completed", "{r:#}");
    assert!(r["link"]["watchdog_trips"].as_u64().unwrap() >= 1, "{r:#}");
    assert!(r["link"]["reapproaches"].as_u64().unwrap() >= 1, "{r:#}");
    let executed = r["cycles"]["executed"].as_u64().unwrap();

    let files = mcap_files(&logs);
    assert_eq!(files.len(), 1, "one recording of the run: {files:?}");
    let run = rdb_log::read::read_run(&files[0]).expect("read the recording");
    assert_eq!(run.metadata["trajectory"], "8mm_30dps");
    assert_eq!(run.metadata["end_reason"], "RunEnd");
    assert_ne!(run.metadata["silences"], "0", "{:?}", run.metadata);
    let (first, last) = (run.states[0].cycle, run.states.last().unwrap().cycle);
    assert_eq!((first, last), (0, executed - 1), "the whole run recorded");

    // The stall: the deadline index jumps by the 2 s the loop did not run.
    let after = run
        .states
        .windows(2)
        .position(|w| w[1].t_run_ns - w[0].t_run_ns > 1_000_000_000)
        .expect("the stall in the recording")
        + 1;
    assert_eq!(run.states[after].mode(), Some(Mode::Approach));
    // Review (2026-12-25): the wake-up that ended the stall itself (its
    // deadline the old one, 2 s late) still played the path, Running at the
    // old P output; it is the approach's first cycle now.
    let woke = run
        .states
        .iter()
        .position(|s| s.timing.wake_latency_ns > 1_000_000_000)
        .expect("the late wake-up in the recording");
    assert_eq!(
        woke + 1,
        after,
        "the late wake-up is the cycle before the jump"
    );
    assert_eq!(
        run.states[woke].mode(),
        Some(Mode::Approach),
        "the late wake-up's command, duty {:?}",
        run.states[woke].duty
    );
    let back = run.states[after..]
        .iter()
        .position(|s| s.mode() == Some(Mode::Running))
        .expect("playback resumes after the approach");
    let max_duty = run.states[woke..after + back]
        .iter()
        .flat_map(|s| s.duty.map(f32::abs))
        .fold(0.0, f32::max);
    assert!(
        max_duty <= APPROACH_MAX_DUTY,
        "duty {max_duty} after the stall, above the approach's {APPROACH_MAX_DUTY}"
    );

    let verify = Command::new(bin("rdbd"))
        .arg("--replay")
        .arg(&files[0])
        .args(["--verify", "--speed", "max", "--no-ipc", "--out-dir"])
        .arg(dir.join("replay"))
        .env("RDBD_CACHE_DIR", &cache)
        .stdin(Stdio::null())
        .output()
        .expect("rdbd --replay --verify");
    let text = String::from_utf8_lossy(&verify.stdout);
    assert!(
        verify.status.success() && text.contains("verify              OK"),
        "{text}{}",
        String::from_utf8_lossy(&verify.stderr)
    );
}
