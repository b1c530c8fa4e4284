//! rdbd end to end, publishing over real shared memory to a real rdb-log
//! and rdb-mon; readers killed with -9 and restarted mid-run; the MCAP
//! file of an undisturbed run read back cycle by cycle.

use ipc::ServicePrefix;
use kit::dir::temp_dir;
use kit::process::{interrupt, kill9, wait_with_limit, KillOnDrop};
use kit::rig::{logger, missed_beyond_machine, monitor, print_value, rdbd_loopback, read_report};
use kit::wait;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Generous: a noisy 2-vCPU VM may stall for seconds.
const LIMIT: Duration = Duration::from_secs(30);

fn rdbd(out: &Path, prefix: &ServicePrefix) -> KillOnDrop {
    rdbd_loopback("8mm_30dps", out, prefix)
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

/// Waits until rdb-log has finished the run's file (renamed from `.part`
/// when it read RunEnd).
fn finished_file(logs: &Path) -> PathBuf {
    wait::until("rdb-log's finished run file", LIMIT, || {
        mcap_files(logs).pop()
    })
}

/// MCAP `sequence` of every `/rdb/state` message, read with the mcap crate.
fn state_sequences(file: &Path) -> Vec<u32> {
    let bytes = std::fs::read(file).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/rdb/state")
        .map(|m| m.sequence)
        .collect()
}

#[test]
fn readers_come_and_go_without_disturbing_rdbd_and_the_log_holds_every_cycle() {
    // Run A: the logger attached throughout, nothing disturbed.
    let prefix_a = ServicePrefix::unique("ipca");
    let out_a = temp_dir("ipc-a");
    let logs_a = out_a.join("logs");
    let mut log_a = logger(&logs_a, &prefix_a);
    wait::attached(&prefix_a, "rdb-log attached", LIMIT, |a| {
        a.state_subscribers >= 1 && a.event_subscribers >= 1
    });
    let mut daemon_a = rdbd(&out_a, &prefix_a);
    assert!(wait_with_limit(&mut daemon_a, Duration::from_secs(90)).success());
    finished_file(&logs_a);
    interrupt(&log_a);
    wait_with_limit(&mut log_a, Duration::from_secs(20));
    let report_a = read_report(&out_a);
    let executed = report_a["cycles"]["executed"].as_u64().unwrap();
    let files = mcap_files(&logs_a);
    assert_eq!(files.len(), 1, "{files:?}");
    let seq = state_sequences(&files[0]);
    assert_eq!(
        seq.len() as u64,
        executed,
        "the file holds every cycle rdbd ran"
    );
    assert!(
        seq.iter().enumerate().all(|(i, &s)| s as usize == i),
        "cycles in order, no gap"
    );

    // Run B: logger and monitor attached, both killed with -9 and restarted mid-run.
    let prefix_b = ServicePrefix::unique("ipcb");
    let out_b = temp_dir("ipc-b");
    let logs_b = out_b.join("logs");
    let mut log_b = logger(&logs_b, &prefix_b);
    let (mut mon_b, mut shown_b) = monitor(&prefix_b);
    wait::attached(
        &prefix_b,
        "rdb-log (state, events) and rdb-mon --print (state) attached",
        LIMIT,
        |a| a.state_subscribers >= 2 && a.event_subscribers >= 1,
    );
    let mut daemon_b = rdbd(&out_b, &prefix_b);
    // Mid-run: rdbd approaches the path's start for ~1 s, then plays 12 s;
    // the readers are killed 4 s in, while they read.
    shown_b.wait_for("mode=Running at t >= 4 s", Duration::from_secs(60), |l| {
        print_value(l, "mode") == Some("Running")
            && print_value(l, "t")
                .and_then(|t| t.parse::<f64>().ok())
                .is_some_and(|t| t >= 4.0)
    });
    kill9(&mut mon_b);
    kill9(&mut log_b);
    let mut log_b2 = logger(&logs_b, &prefix_b);
    let (mut mon_b2, mut shown_b2) = monitor(&prefix_b);
    assert!(wait_with_limit(&mut daemon_b, Duration::from_secs(90)).success());
    // The restarted logger recovers the killed one's `.part` into a finished
    // file, and finishes its own.
    wait::until(
        "the recovered file and the restarted logger's own",
        LIMIT,
        || (mcap_files(&logs_b).len() == 2).then_some(()),
    );
    interrupt(&log_b2);
    wait_with_limit(&mut log_b2, Duration::from_secs(20));
    // The restarted monitor saw the run.
    shown_b2.wait_for("mode=Running", LIMIT, |l| {
        print_value(l, "mode") == Some("Running")
    });
    interrupt(&mon_b2);
    wait_with_limit(&mut mon_b2, Duration::from_secs(20));

    let report_b = read_report(&out_b);
    assert_eq!(report_b["end"], "Completed");
    // "No worse than a run without them", judged on what the machine does not
    // account for: this VM's hypervisor takes 100-400 ms from the loop's CPU
    // in a typical 14 s run, a different amount each time, and the report says
    // how much (stolen_ms). Missed less stolen estimates the loop's own. The
    // reader_churn bench (make bench) compares the distributions over many
    // rotated runs (readers churned: no worse than none); this test catches a
    // reader that stalls the loop. Without readers at all, up to ~110 periods
    // beyond the stolen time were seen in one 14 s run (a stretch of ms-late
    // wake-ups that the kernel does not report as stolen), so the bound is
    // above that.
    let (own_a, own_b) = (
        missed_beyond_machine(&report_a),
        missed_beyond_machine(&report_b),
    );
    assert!(
        own_b <= own_a + 150,
        "missed periods beyond the machine's: {own_b} with readers killed vs {own_a} undisturbed\n{report_b:#}"
    );
    // The restarted logger recovered the killed logger's `.part` (metadata
    // `recovered_from`) and recorded the rest of the run, from where it
    // joined, without a gap in a file of its own.
    let files = mcap_files(&logs_b);
    let (recovered, own): (Vec<_>, Vec<_>) = files.iter().partition(|f| {
        rdb_log::read::read_run(f)
            .unwrap()
            .metadata
            .contains_key("recovered_from")
    });
    assert_eq!((recovered.len(), own.len()), (1, 1), "{files:?}");
    let seq = state_sequences(own[0]);
    let executed_b = report_b["cycles"]["executed"].as_u64().unwrap();
    assert!(seq[0] > 0, "the second logger joined mid-run");
    assert_eq!(u64::from(*seq.last().unwrap()), executed_b - 1);
    assert!(
        seq.windows(2).all(|w| w[1] == w[0] + 1),
        "no gap after joining"
    );
}
