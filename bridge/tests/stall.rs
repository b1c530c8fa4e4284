//! A Foxglove client that subscribes and then stops reading changes nothing
//! in rdbd's loop: two runs of real rdbd in loopback with rdb-bridge
//! attached, with no client before and after one with a stalled client,
//! their missed ticks compared. The bridge drops what the client cannot take, says so,
//! and its own subscription loses nothing.

mod common;

use std::time::Duration;

use common::{rdbd, Bridge, Client, LIMIT};
use ipc::ServicePrefix;
use kit::dir::temp_dir;
use kit::process::wait_with_limit;
use kit::rig::{missed_beyond_machine, read_report};
use kit::wait;

const TRAJ: &str = "8mm_30dps";

fn bridge_on(prefix: &ServicePrefix) -> Bridge {
    let bridge = Bridge::start(prefix, &[]);
    wait::attached(prefix, "rdb-bridge attached", LIMIT, |a| {
        a.state_subscribers >= 1 && a.event_subscribers >= 1
    });
    bridge
}

/// A run with the bridge attached and no client: its report and the
/// bridge's totals.
fn run_without_client(
    name: &str,
    cache: &std::path::Path,
) -> (
    serde_json::Value,
    std::collections::BTreeMap<String, String>,
) {
    let prefix = ServicePrefix::unique(name);
    let out = temp_dir(&format!("bridge-stall-{name}"));
    let bridge = bridge_on(&prefix);
    let mut daemon = rdbd(TRAJ, &out, cache, &prefix);
    assert!(wait_with_limit(&mut daemon, Duration::from_secs(120)).success());
    let (totals, _) = bridge.stop();
    (read_report(&out), totals)
}

#[test]
fn a_client_that_stops_reading_does_not_change_rdbd_s_missed_ticks() {
    let cache = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("rdbd-cache");

    // Runs A1 and A2 (before and after B): the bridge attached, no client.
    // Two of them, so that a busy stretch of the machine during one run
    // does not pass for the client's doing.
    let (report_a1, totals_a1) = run_without_client("brsa", &cache);

    // Run B: a client subscribes to every channel, reads for a second of the
    // run, then holds its connection open without reading until the run ends.
    let prefix_b = ServicePrefix::unique("brsb");
    let out_b = temp_dir("bridge-stall-b");
    let bridge_b = bridge_on(&prefix_b);
    let topics = ["/rdb/state", "/rdb/timing", "/rdb/events", "/rdb/scene"];
    let mut client = Client::connect(&bridge_b.url, &topics);
    client.subscribe(&topics);
    let mut daemon_b = rdbd(TRAJ, &out_b, &cache, &prefix_b);
    let mut read = 0;
    let until = std::time::Instant::now() + Duration::from_secs(60);
    while read < 1000 {
        assert!(
            std::time::Instant::now() < until,
            "the client got {read} states in 60 s"
        );
        read += client
            .read_for(Duration::from_millis(100))
            .iter()
            .filter(|m| m.topic == "/rdb/state")
            .count();
    }
    // Stalled from here: the socket's buffers fill, then the server's queue.
    assert!(wait_with_limit(&mut daemon_b, Duration::from_secs(120)).success());
    // Stopping does not wait on the stalled client's close for long.
    let stopping = std::time::Instant::now();
    let (totals_b, log_b) = bridge_b.stop();
    let stopped_in = stopping.elapsed();
    drop(client);
    assert!(
        stopped_in < Duration::from_secs(10),
        "rdb-bridge took {stopped_in:?} to stop"
    );
    let report_b = read_report(&out_b);
    let (report_a2, totals_a2) = run_without_client("brsc", &cache);

    for report in [&report_a1, &report_b, &report_a2] {
        assert_eq!(report["end"], "Completed");
    }
    // The bridge kept draining rdbd's stream whatever the client did...
    for totals in [&totals_a1, &totals_b, &totals_a2] {
        assert_eq!(
            totals["lost"], "0",
            "the bridge's subscription overflowed: {totals:?}"
        );
        assert_eq!(
            totals["dropped"], "0",
            "the bridge's publishing thread fell behind: {totals:?}"
        );
    }
    let executed_b = report_b["cycles"]["executed"].as_u64().unwrap();
    let states_b: u64 = totals_b["states"].parse().unwrap();
    assert!(
        states_b >= executed_b,
        "the bridge received {states_b} of {executed_b} states"
    );
    // ... and dropped what the stalled client could not take, saying so.
    assert!(
        log_b
            .iter()
            .any(|l| l.contains("outbox for client") && l.contains("full")),
        "no word of the stalled client's dropped messages:\n{}",
        log_b.join("\n")
    );
    // The loop's own misses (missed less the hypervisor's stolen time, as in
    // tests/tests/ipc.rs): no worse with the stalled client than the worse of
    // the runs without, beyond this VM's noise (up to ~110 periods seen in
    // one 14 s run with no reader at all, docs/ipc.md). A client that stalled
    // the loop would cost a period per stalled millisecond, thousands a run.
    let own_a = missed_beyond_machine(&report_a1).max(missed_beyond_machine(&report_a2));
    let own_b = missed_beyond_machine(&report_b);
    assert!(
        own_b <= own_a + 150,
        "missed periods beyond the machine's: {own_b} with a stalled client vs {own_a} without (the worse of two runs)\n{:#}",
        report_b["cycles"]
    );
}
