//! In-process round trips over real iceoryx2 shared memory.

use std::time::Duration;

use ipc::*;

fn state(run_id: u64, cycle: u64) -> State {
    State {
        run_id,
        cycle,
        t_ns: monotonic_ns(),
        mode: Mode::Running as u8,
        ..State::default()
    }
}

#[test]
fn state_reaches_a_subscriber_and_overflow_drops_oldest() {
    let prefix = ServicePrefix::unique("pubsub");
    let (node, _) = create_node("rdbd-test").unwrap();
    let mut publisher = state_publisher(&node, &prefix).unwrap();
    let sub = state_subscriber(&node, &prefix, SubscribeOptions::STATE_LOGGER).unwrap();
    let a = attached(&node, &prefix).unwrap();
    assert_eq!(
        (a.state_publishers, a.state_subscribers, a.control_servers),
        (1, 1, 0)
    );
    // A monitor attaching with history gets what was sent before it joined.
    for c in 0..10 {
        assert!(publisher.publish(&state(7, c)));
    }
    let late = state_subscriber(&node, &prefix, SubscribeOptions::STATE_MONITOR).unwrap();
    // History is delivered when the publisher next updates its connections.
    assert!(publisher.update_connections());
    let mut seen = vec![];
    sub.drain(|s| seen.push(s.cycle)).unwrap();
    assert_eq!(seen, (0..10).collect::<Vec<_>>());
    let mut hist = vec![];
    late.drain(|s| hist.push(s.cycle)).unwrap();
    assert_eq!(
        hist,
        (0..10).collect::<Vec<_>>(),
        "history for late joiners"
    );

    // Overflow: publish more than a queue holds without reading; the
    // publisher never fails.
    for c in 10..10_010 {
        assert!(publisher.publish(&state(7, c)));
    }
    let mut g = GapTracker::default();
    g.observe(7, 9);
    let mut n = 0;
    let mut first = None;
    sub.drain(|s| {
        first.get_or_insert(s.cycle);
        g.observe(s.run_id, s.cycle);
        n += 1;
    })
    .unwrap();
    assert_eq!(n, state_qos::SUBSCRIBER_BUFFER);
    assert_eq!(first, Some(10_010 - state_qos::SUBSCRIBER_BUFFER as u64));
    assert_eq!(g.lost, 10_000 - state_qos::SUBSCRIBER_BUFFER as u64);
    let st = publisher.stats();
    assert_eq!(st.sent, 10_010);
    assert_eq!(st.loan_failed + st.send_failed, 0);
    assert_eq!(st.last_receivers, 2);
    assert!(sub.try_recv().unwrap().is_none());
}

#[test]
fn events_and_run_info_round_trip() {
    let prefix = ServicePrefix::unique("events");
    let (node, _) = create_node("rdbd-test-ev").unwrap();
    let mut publisher = event_publisher(&node, &prefix).unwrap();
    let doc = "x = 1\n".repeat(500);
    publisher
        .publish(&Event::new(EventKind::RunStart, 5, 0, monotonic_ns()).with_text("8mm_10dps"));
    for e in Event::run_info(5, 0, 0, RunInfoKey::Config, &doc) {
        publisher.publish(&e);
    }
    // Joins after the fact: history gives it the run's documents.
    let sub = event_subscriber(&node, &prefix, SubscribeOptions::EVENTS).unwrap();
    assert!(publisher.update_connections());
    let mut asm = RunInfoAssembler::default();
    let mut kinds = vec![];
    sub.drain(|e| {
        kinds.push(e.kind());
        asm.push(e);
    })
    .unwrap();
    assert_eq!(kinds[0], Some(EventKind::RunStart));
    assert_eq!(asm.documents(), vec![("config".to_owned(), doc)]);
}

#[test]
fn control_request_gets_its_response() {
    let prefix = ServicePrefix::unique("control");
    let (node, _) = create_node("rdbd-test-ctl").unwrap();
    let mut server = control_server(&node, &prefix).unwrap();
    let mut client = control_client(&node, &prefix).unwrap();
    let id = client.next_id();
    let pending = client
        .send(ControlRequest::set_kp(id, JOINT_ALL, 2.5))
        .unwrap();
    let mut got = None;
    for _ in 0..1000 {
        server.poll(|req| {
            assert_eq!(req.kind(), Some(ControlKind::SetKp));
            assert_eq!(req.joint, JOINT_ALL);
            ControlResponse::accepted(0, Mode::Running, [req.value; 3])
        });
        if let Some(r) = try_response(&pending) {
            got = Some(r);
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let r = got.expect("no response within 1 s");
    assert_eq!(r.id, id);
    assert!(r.is_accepted());
    assert_eq!(r.kp, [2.5; 3]);
    assert_eq!(server.handled, 1);

    // No server: a request times out instead of hanging.
    let other = ServicePrefix::unique("control_noserver");
    let mut lonely = control_client(&node, &other).unwrap();
    let r = lonely
        .request(
            ControlRequest::new(1, ControlKind::Pause),
            Duration::from_millis(50),
        )
        .unwrap();
    assert!(r.is_none());
}

#[test]
fn mismatched_prefix_names_the_service_in_errors() {
    let e = ServicePrefix::new("a//b")
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("a//b"), "{e}");
}
