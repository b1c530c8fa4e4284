//! Waiting for a condition instead of sleeping: each helper polls until the
//! condition holds and fails the test, naming what it waited for, once the
//! deadline passes. The deadlines are generous (a 2-vCPU VM stalls for
//! seconds at times); a test that passes does not wait for them.

use std::time::{Duration, Instant};

use ipc::{Attached, ServicePrefix, State, SubscribeOptions};

/// How often the helpers poll: often enough to add no noticeable latency,
/// rarely enough not to take a CPU from the processes under test.
pub const POLL: Duration = Duration::from_millis(20);

/// Calls `check` every [`POLL`] until it returns `Some`, and returns that.
/// Panics with `what` if `limit` passes first.
#[track_caller]
pub fn until<T>(what: &str, limit: Duration, mut check: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = check() {
            return v;
        }
        if start.elapsed() > limit {
            panic!("timed out after {limit:?} waiting for {what}");
        }
        std::thread::sleep(POLL);
    }
}

/// Waits until the ports attached to the services under `prefix` satisfy
/// `ok` (e.g. `|a| a.state_subscribers >= 1` once a reader listens);
/// returns the count. Each call first cleans up the ports of dead
/// processes (`ipc::create_node`), so after a kill -9 it counts the living.
#[track_caller]
pub fn attached(
    prefix: &ServicePrefix,
    what: &str,
    limit: Duration,
    ok: impl Fn(&Attached) -> bool,
) -> Attached {
    let (node, _) = ipc::create_node("rdb-test-kit").expect("iceoryx2 node");
    let (a, held) = ipc::wait_attached(&node, prefix, limit, ok).expect("count attached ports");
    assert!(
        held,
        "timed out after {limit:?} waiting for {what}; attached: {a:?}"
    );
    a
}

/// Reads `<prefix>/state` as a monitor does until a state satisfies `ok`
/// (e.g. `|s| s.mode == Mode::Running as u8`); returns it. The reader
/// detaches on return.
#[track_caller]
pub fn state(
    prefix: &ServicePrefix,
    what: &str,
    limit: Duration,
    ok: impl Fn(&State) -> bool,
) -> State {
    let (node, _) = ipc::create_node("rdb-test-kit").expect("iceoryx2 node");
    let states = ipc::state_subscriber(&node, prefix, SubscribeOptions::STATE_MONITOR)
        .expect("state subscriber");
    until(what, limit, || {
        let mut found = None;
        states
            .drain(|s| {
                if found.is_none() && ok(s) {
                    found = Some(*s);
                }
            })
            .expect("receive state");
        found
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn until_returns_the_first_value_and_a_timeout_names_what_it_waited_for() {
        let mut polls = 0;
        let v = until("the third poll", Duration::from_secs(5), || {
            polls += 1;
            (polls == 3).then_some(polls * 10)
        });
        assert_eq!(v, 30);

        let start = Instant::now();
        let e = std::panic::catch_unwind(|| {
            until("nothing", Duration::from_millis(50), || None::<()>);
        })
        .unwrap_err();
        assert!(start.elapsed() >= Duration::from_millis(50));
        let msg = e.downcast::<String>().unwrap();
        assert_eq!(*msg, "timed out after 50ms waiting for nothing");
    }
}
