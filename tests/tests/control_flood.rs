//! Issue 19: answers to rdb/control requests that never reach their client
//! are counted in rdbd's report, not dropped silently. A real client floods
//! a real rdbd with requests over shared memory and gives up on each after
//! 0.1 to 1.6 ms, as a script with a short timeout, or one that exits, does:
//! the answers rdbd had for the ones it had already taken are the report's
//! `bus.acks_dropped` (`client_gone`), and no answer is both counted lost
//! and received.

use std::process::Stdio;
use std::time::{Duration, Instant};

use ipc::{ControlRequest, ServicePrefix};
use kit::dir::temp_dir;
use kit::process::{wait_with_limit, Lines};
use kit::rig::{rdbd_loopback_command, read_report};

const REQUESTS: u64 = 400;

#[test]
fn answers_whose_client_gave_up_are_counted_as_dropped_acknowledgements() {
    let dir = temp_dir("rdbd-control-flood");
    let prefix = ServicePrefix::unique("flood");
    let mut rdbd = rdbd_loopback_command("8mm_30dps", dir.path(), &prefix)
        .args(["--duration", "4"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn rdbd");
    let stdout = Lines::read(rdbd.stdout.take().expect("stdout"));
    kit::wait::attached(
        &prefix,
        "rdbd's control server",
        Duration::from_secs(60),
        |a| a.control_servers >= 1,
    );

    let (node, _) = ipc::create_node("flood-client").unwrap();
    let mut client = ipc::control_client(&node, &prefix).unwrap();
    let (mut sent, mut answered) = (0u64, 0u64);
    for i in 0..REQUESTS {
        // Kp as shipped: the run goes on unchanged.
        let request = ControlRequest::set_kp(client.next_id(), ipc::JOINT_ALL, 0.1);
        let Ok(pending) = client.send(request) else {
            continue;
        };
        sent += 1;
        let give_up = Duration::from_micros(100 + (i * 37) % 1500);
        let asked = Instant::now();
        loop {
            if ipc::try_response(&pending).is_some() {
                answered += 1;
                break;
            }
            if asked.elapsed() >= give_up {
                break; // the pending request is dropped: the client gave up
            }
            std::thread::sleep(Duration::from_micros(20));
        }
    }
    drop(client);

    let status = wait_with_limit(&mut rdbd, Duration::from_secs(120));
    let text = stdout.all(Duration::from_secs(10)).join("\n");
    assert!(status.success(), "{status:?}\n{text}");
    let report = read_report(dir.path());
    let bus = &report["bus"];
    let count = |v: &serde_json::Value| v.as_u64().unwrap_or_else(|| panic!("{bus}"));
    let dropped = count(&bus["acks_dropped"]);
    let gone = count(&bus["acks_dropped_by"]["client_gone"]);
    let requests = count(&bus["requests"]);
    assert!(gone > 0, "no answer counted lost of {sent} sent: {bus}");
    assert_eq!(
        dropped,
        gone + count(&bus["acks_dropped_by"]["late"]) + count(&bus["acks_dropped_by"]["ring_full"])
    );
    assert!(requests <= sent, "{bus}");
    assert!(
        answered + gone <= requests,
        "{answered} answered + {gone} lost > {requests} served: {bus}"
    );
    assert!(
        text.contains(&format!("acknowledgements dropped {dropped} (")),
        "{text}"
    );
}
