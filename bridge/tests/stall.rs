//! A Foxglove client that subscribes and then stops reading changes nothing
//! in rdbd's loop: two runs of real rdbd in loopback with rdb-bridge
//! attached, one with no client and one with a stalled client, their missed
//! cycles compared. The bridge drops what the client cannot take, says so,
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

#[test]
fn a_client_that_stops_reading_does_not_change_rdbd_s_missed_cycles() {
    let cache = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("rdbd-cache");

    // Run A: the bridge attached, no client.
    let prefix_a = ServicePrefix::unique("brsa");
    let out_a = temp_dir("bridge-stall-a");
    let bridge_a = bridge_on(&prefix_a);
    let mut daemon_a = rdbd(TRAJ, &out_a, &cache, &prefix_a);
    assert!(wait_with_limit(&mut daemon_a, Duration::from_secs(120)).success());
    let (totals_a, _) = bridge_a.stop();
    let report_a = read_report(&out_a);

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

    assert_eq!(report_a["end"], "Completed");
    assert_eq!(report_b["end"], "Completed");
    // The bridge kept draining rdbd's stream whatever the client did...
    for totals in [&totals_a, &totals_b] {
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
    // tests/tests/ipc.rs): no worse with the stalled client than without,
    // beyond this VM's noise (up to ~110 periods seen in one 14 s run with
    // no reader at all, docs/ipc.md).
    let (own_a, own_b) = (
        missed_beyond_machine(&report_a),
        missed_beyond_machine(&report_b),
    );
    assert!(
        own_b <= own_a + 150,
        "missed periods beyond the machine's: {own_b} with a stalled client vs {own_a} without\n{:#}",
        report_b["cycles"]
    );
}
