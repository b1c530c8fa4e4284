//! What `StatePublisher::publish` allocates in steady state, pinned.
//!
//! iceoryx2 0.10's `loan_uninit` wraps every sample's bookkeeping in an `Rc`
//! (`ChunkMutSharedState::new`, 48 bytes), freed again by `send`: one
//! allocation and one free per publish, net zero bytes, nothing grows. There is
//! no public non-allocating send in 0.10. This test pins exactly that, so a
//! change (an iceoryx2 fix: 0; a regression: more) is noticed.

use ipc::*;

#[test]
fn publish_allocates_one_transient_rc_per_sample_and_nothing_grows() {
    let prefix = ServicePrefix::unique("noalloc");
    let (node, _) = create_node("rdbd-noalloc").unwrap();
    let mut publisher = state_publisher(&node, &prefix).unwrap();
    let sub = state_subscriber(&node, &prefix, SubscribeOptions::STATE_LOGGER).unwrap();
    let mut s = State::default();
    // Warm-up: the first sends set up the subscriber's connection.
    for c in 0..10 {
        s.cycle = c;
        publisher.publish(&s);
    }
    // allocation-counter counts this thread only: publish runs here.
    let mut sent_all = true;
    let info = allocation_counter::measure(|| {
        for c in 10..5010 {
            s.cycle = c;
            sent_all &= publisher.publish(&s);
        }
    });
    assert!(sent_all, "a publish failed");
    assert_eq!(
        info.count_total, 5000,
        "publish allocated {} times ({} bytes) in 5000 sends (iceoryx2 0.10 does 1 per send)",
        info.count_total, info.bytes_total
    );
    assert_eq!(
        info.count_max, 1,
        "more than one allocation alive at once while publishing"
    );
    assert_eq!(
        (info.count_current, info.bytes_current),
        (0, 0),
        "live heap allocations or bytes grew while publishing"
    );
    assert_eq!(publisher.stats().sent, 5010);
    drop(sub);
}
