//! One rdbd per prefix (issue 12, defect 1): a second rdbd on a prefix that
//! one already publishes on refuses to start, naming the prefix and the
//! first one's pid, and leaves the first alone; so does a replay; a killed
//! rdbd (-9) leaves nothing behind that blocks the next.

use std::process::Stdio;
use std::time::{Duration, Instant};

use ipc::ServicePrefix;
use kit::dir::temp_dir;
use kit::process::{bin, interrupt, kill9, wait_with_limit, KillOnDrop, Lines};
use kit::rig::{logger_command, rdbd_loopback, rdbd_loopback_command, read_report};
use kit::wait;

const TRAJ: &str = "8mm_30dps";

#[test]
fn a_second_rdbd_on_a_prefix_is_refused_naming_the_first_which_completes() {
    let prefix = ServicePrefix::unique("one");
    let first_out = temp_dir("one-first");
    let mut first = rdbd_loopback(TRAJ, &first_out, &prefix);
    let run = wait::state(
        &prefix,
        "the first rdbd publishing",
        Duration::from_secs(90),
        |s| s.run_id != 0,
    )
    .run_id;

    // The first one's path cache, so that the second gets to its IPC set-up
    // at once.
    let second_out = temp_dir("one-second");
    let mut cmd = rdbd_loopback_command(TRAJ, &second_out, &prefix);
    cmd.env("RDBD_CACHE_DIR", first_out.join("cache"))
        .stderr(Stdio::piped());
    // Watching the prefix for the whole life of the second one: a state it
    // published would be seen here (a dead publisher's history is gone).
    let (node, _) = ipc::create_node("single-publisher-test").unwrap();
    let states =
        ipc::state_subscriber(&node, &prefix, ipc::SubscribeOptions::STATE_MONITOR).unwrap();
    let mut runs = std::collections::BTreeSet::new();
    let watch = |runs: &mut std::collections::BTreeSet<u64>| {
        states
            .drain(|s| {
                runs.insert(s.run_id);
            })
            .unwrap()
    };
    let started = Instant::now();
    let mut second = KillOnDrop(cmd.spawn().expect("spawn the second rdbd"));
    let log = Lines::read(second.stderr.take().expect("stderr"));
    let status = loop {
        watch(&mut runs);
        if let Some(status) = second.try_wait().expect("the second rdbd's status") {
            break status;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "the second rdbd still runs after 30 s"
        );
        std::thread::sleep(wait::POLL);
    };
    watch(&mut runs);
    let took = started.elapsed();
    let log = log.all(Duration::from_secs(5)).join("\n");
    assert!(!status.success(), "the second rdbd ran: {status}\n{log}");
    assert!(
        took < Duration::from_secs(15),
        "refused only after {took:?}\n{log}"
    );
    assert!(
        log.contains(&format!("prefix {:?} is in use", prefix.as_str())),
        "{log}"
    );
    assert!(
        log.contains(&format!("another rdbd (pid {})", first.id())),
        "{log}"
    );
    assert!(
        std::fs::read_dir(&second_out)
            .unwrap()
            .flatten()
            .all(|e| e.path().extension().is_none_or(|x| x != "json")),
        "the refused rdbd wrote a report"
    );

    // Only the first one's run was on the prefix, and it ends as it would alone.
    assert_eq!(runs, [run].into(), "runs on the prefix");
    let status = wait_with_limit(&mut first, Duration::from_secs(90));
    assert!(status.success(), "the first rdbd: {status}");
    let r = read_report(&first_out);
    assert_eq!(r["end"], "Completed", "{r:#}");
    assert_eq!(r["success"], true, "{r:#}");
}

#[test]
fn an_rdbd_killed_with_9_does_not_block_the_next_on_its_prefix() {
    let prefix = ServicePrefix::unique("kill9");
    let killed_out = temp_dir("kill9-killed");
    let mut killed = rdbd_loopback(TRAJ, &killed_out, &prefix);
    let run = wait::state(
        &prefix,
        "the first rdbd publishing",
        Duration::from_secs(90),
        |s| s.run_id != 0,
    )
    .run_id;
    kill9(&mut killed);

    let next_out = temp_dir("kill9-next");
    let mut cmd = rdbd_loopback_command(TRAJ, &next_out, &prefix);
    cmd.env("RDBD_CACHE_DIR", killed_out.join("cache"))
        .stderr(Stdio::piped());
    let mut next = KillOnDrop(cmd.spawn().expect("spawn the next rdbd"));
    let log = Lines::read(next.stderr.take().expect("stderr"));
    wait::state(
        &prefix,
        "the next rdbd publishing its own run",
        Duration::from_secs(30),
        |s| s.run_id != 0 && s.run_id != run,
    );
    interrupt(&next);
    wait_with_limit(&mut next, Duration::from_secs(30));
    let log = log.all(Duration::from_secs(5)).join("\n");
    assert!(!log.contains("in use"), "{log}");
    assert_eq!(read_report(&next_out)["end"], "Stopped");
}

#[test]
fn a_replay_on_a_prefix_in_use_is_refused_before_it_plays() {
    // A short recording to replay: one second of a run, taken by rdb-log.
    let rec_dir = temp_dir("one-rec");
    let rec_prefix = ServicePrefix::unique("onerec");
    let mut log = KillOnDrop(
        logger_command(&rec_dir.join("logs"), &rec_prefix)
            .arg("--once")
            .stdout(Stdio::piped())
            .spawn()
            .expect("spawn rdb-log"),
    );
    let written = Lines::read(log.stdout.take().expect("stdout"));
    wait::attached(
        &rec_prefix,
        "rdb-log attached",
        Duration::from_secs(30),
        |a| a.state_subscribers >= 1 && a.event_subscribers >= 1,
    );
    let mut recorded = rdbd_loopback_command(TRAJ, &rec_dir, &rec_prefix);
    recorded.args(["--duration", "1"]);
    let mut recorded = KillOnDrop(recorded.spawn().expect("spawn rdbd"));
    wait_with_limit(&mut recorded, Duration::from_secs(90));
    wait_with_limit(&mut log, Duration::from_secs(30));
    let file = written
        .all(Duration::from_secs(5))
        .pop()
        .expect("rdb-log's file");

    let prefix = ServicePrefix::unique("onereplay");
    let live_out = temp_dir("one-live");
    let mut cmd = rdbd_loopback_command(TRAJ, &live_out, &prefix);
    cmd.env("RDBD_CACHE_DIR", rec_dir.join("cache"));
    let mut live = KillOnDrop(cmd.spawn().expect("spawn rdbd"));
    wait::state(
        &prefix,
        "the live rdbd publishing",
        Duration::from_secs(60),
        |s| s.run_id != 0,
    );

    let replay_out = temp_dir("one-replay");
    let o = std::process::Command::new(bin("rdbd"))
        .arg("--replay")
        .arg(&file)
        .arg("--out-dir")
        .arg(&*replay_out)
        .env("RDB_IPC_PREFIX", prefix.as_str())
        .env("RDBD_CACHE_DIR", rec_dir.join("cache"))
        .stdin(Stdio::null())
        .output()
        .expect("rdbd --replay");
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the replay ran: {}\n{log}", o.status);
    assert!(
        log.contains(&format!("prefix {:?} is in use", prefix.as_str())),
        "{log}"
    );
    assert!(
        log.contains(&format!("another rdbd (pid {})", live.id())),
        "{log}"
    );
    // Ended in order, so that it takes its lock file with it.
    interrupt(&live);
    wait_with_limit(&mut live, Duration::from_secs(30));
}
