//! The bus thread's control path over real shared memory: a client's request
//! reaches the loop's half and the loop's answer comes back; a loop that does
//! not answer in time, or a full request ring, gets the client `Busy`, never a
//! hang; a late answer to a timed-out request is not taken for a newer one.

use daemon::bus::{spawn_bus_thread, RingControl, CONTROL_ANSWER_TIMEOUT, CONTROL_RING};
use ipc::{ControlKind, ControlRequest, ControlResponse, Mode, RejectReason, ServicePrefix};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The answer a client gets for `req` (its own node and client, on this
/// thread: ports are `!Send`).
fn ask(prefix: &ServicePrefix, req: ControlRequest) -> Option<ControlResponse> {
    let (node, _) = ipc::create_node("bus-test-client").unwrap();
    let mut client = ipc::control_client(&node, prefix).unwrap();
    client.request(req, Duration::from_secs(5)).unwrap()
}

/// Plays the loop's half: answers every request with `answer` until `stop`.
fn loop_half(
    mut control: RingControl,
    stop: Arc<AtomicBool>,
    answer: impl Fn(&ControlRequest) -> ControlResponse + Send + 'static,
) -> std::thread::JoinHandle<RingControl> {
    std::thread::spawn(move || {
        while !stop.load(Ordering::SeqCst) {
            control.poll(&mut |r| answer(r));
            std::thread::sleep(Duration::from_millis(1));
        }
        control
    })
}

#[test]
fn a_request_gets_the_loops_answer() {
    let prefix = ServicePrefix::unique("busok");
    let (_bus, control, thread) = spawn_bus_thread(prefix.clone(), None).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let half = loop_half(control, stop.clone(), |r| {
        ControlResponse::accepted(r.id, Mode::Holding, [r.value; 3])
    });
    let answer = ask(&prefix, ControlRequest::set_kp(5, ipc::JOINT_ALL, 0.25)).expect("answered");
    assert!(answer.is_accepted());
    assert_eq!((answer.id, answer.mode), (5, Mode::Holding as u8));
    assert_eq!(answer.kp, [0.25; 3]);
    stop.store(true, Ordering::SeqCst);
    half.join().unwrap();
    assert_eq!(thread.finish().panicked, None);
}

#[test]
fn a_loop_that_does_not_answer_gets_the_client_busy_in_bounded_time() {
    let prefix = ServicePrefix::unique("busslow");
    // The loop's half exists but never polls (a stalled or finished loop).
    let (_bus, mut control, thread) = spawn_bus_thread(prefix.clone(), None).unwrap();
    let t0 = Instant::now();
    let answer = ask(&prefix, ControlRequest::new(1, ControlKind::Pause)).expect("answered");
    let took = t0.elapsed();
    assert!(!answer.is_accepted());
    assert_eq!(answer.reason, RejectReason::Busy as u8);
    assert!(took >= CONTROL_ANSWER_TIMEOUT, "{took:?}");
    // Generous bound: the VM pauses for 100-280 ms now and then.
    assert!(
        took < CONTROL_ANSWER_TIMEOUT + Duration::from_secs(2),
        "{took:?}"
    );

    // The loop wakes up: the stale request is answered into the void, and a
    // new request gets its own answer, not the stale one's.
    let stop = Arc::new(AtomicBool::new(false));
    let mut handled = Vec::new();
    control.poll(&mut |r| {
        handled.push(r.id);
        ControlResponse::accepted(r.id, Mode::Running, [0.0; 3])
    });
    assert_eq!(handled, [1]);
    let half = loop_half(control, stop.clone(), |r| {
        ControlResponse::accepted(r.id, Mode::Done, [0.0; 3])
    });
    let answer = ask(&prefix, ControlRequest::new(2, ControlKind::Stop)).expect("answered");
    assert_eq!((answer.id, answer.mode), (2, Mode::Done as u8));
    stop.store(true, Ordering::SeqCst);
    half.join().unwrap();
    assert_eq!(thread.finish().panicked, None);
}

#[test]
fn a_full_request_ring_answers_busy_at_once() {
    let prefix = ServicePrefix::unique("busfull");
    let (_bus, _control, thread) = spawn_bus_thread(prefix.clone(), None).unwrap();
    // Each unanswered request stays in the ring; after CONTROL_RING of them
    // the next one finds it full.
    for id in 0..CONTROL_RING as u64 {
        let a = ask(&prefix, ControlRequest::new(id, ControlKind::Pause)).unwrap();
        assert_eq!(a.reason, RejectReason::Busy as u8);
    }
    // The fastest of three tries, so that one VM pause cannot fail the test.
    let fastest = (0..3)
        .map(|i| {
            let t0 = Instant::now();
            let a = ask(&prefix, ControlRequest::new(99 + i, ControlKind::Pause)).unwrap();
            assert_eq!((a.id, a.reason), (99 + i, RejectReason::Busy as u8));
            t0.elapsed()
        })
        .min()
        .unwrap();
    assert!(
        fastest < CONTROL_ANSWER_TIMEOUT,
        "a full ring is refused without waiting ({fastest:?})"
    );
    assert_eq!(thread.finish().panicked, None);
}
