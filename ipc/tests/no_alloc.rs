//! What `StatePublisher::publish` allocates in steady state, pinned.
//!
//! iceoryx2 0.10's `loan_uninit` wraps every sample's bookkeeping in an `Rc`
//! (`ChunkMutSharedState::new`, 48 bytes), freed again by `send`: one
//! allocation and one free per publish, net zero bytes, nothing grows. There is
//! no public non-allocating send in 0.10. This test pins exactly that, so a
//! change (an iceoryx2 fix: 0; a regression: more) is noticed.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use ipc::*;

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
static LIVE: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        LIVE.fetch_add(l.size() as u64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as u64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        LIVE.fetch_add(n as u64, Ordering::Relaxed);
        LIVE.fetch_sub(l.size() as u64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
    let before = ALLOCS.load(Ordering::Relaxed);
    let live_before = LIVE.load(Ordering::Relaxed);
    for c in 10..5010 {
        s.cycle = c;
        assert!(publisher.publish(&s));
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    let live_after = LIVE.load(Ordering::Relaxed);
    assert!(
        after - before <= 5000,
        "publish allocated {} times in 5000 sends (iceoryx2 0.10 does 1 per send)",
        after - before
    );
    assert_eq!(
        live_after, live_before,
        "live heap bytes grew while publishing"
    );
    assert_eq!(publisher.stats().sent, 5010);
    drop(sub);
}
