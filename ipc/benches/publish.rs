//! Cost of `StatePublisher::publish` (loan_uninit + write_payload + send),
//! with 0 and 2 attached subscribers, back to back and paced at 1 kHz on
//! absolute deadlines (cache-cold, as in rdbd). Reports p50/p99/p99.9/max.
//!
//! `cargo bench -p rdb-ipc --bench publish` (BENCH_SECONDS, default 5, sets
//! the paced run's length).

use std::time::Duration;

use ipc::*;
use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};

fn now_ns() -> u64 {
    monotonic_ns()
}

fn pct(v: &mut [u64]) -> String {
    v.sort_unstable();
    let p = |q: f64| v[((v.len() as f64 - 1.0) * q) as usize];
    format!(
        "n={} p50={} ns p99={} ns p99.9={} ns max={} ns",
        v.len(),
        p(0.5),
        p(0.99),
        p(0.999),
        v[v.len() - 1]
    )
}

fn main() {
    let secs: f64 = std::env::var("BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5.0);
    let prefix = ServicePrefix::unique("bench_pub");
    let (node, _) = create_node("bench-publish").unwrap();
    let mut publisher = state_publisher(&node, &prefix).unwrap();
    let mut s = State::default();

    let mut tight = |publisher: &mut StatePublisher, label: &str| {
        let mut d = Vec::with_capacity(100_000);
        for c in 0..100_000u64 {
            s.cycle = c;
            let t0 = now_ns();
            publisher.publish(&s);
            d.push(now_ns() - t0);
        }
        println!("publish back-to-back, {label}: {}", pct(&mut d));
    };
    tight(&mut publisher, "0 subscribers");
    // Two subscribers that never read: their queues overflow (safe overflow).
    let a = state_subscriber(&node, &prefix, SubscribeOptions::STATE_LOGGER).unwrap();
    let b = state_subscriber(&node, &prefix, SubscribeOptions::STATE_MONITOR).unwrap();
    tight(&mut publisher, "2 subscribers, full queues");

    // Paced 1 kHz with the subscribers drained every 10 cycles (as rdb-log does).
    let clock = ClockId::CLOCK_MONOTONIC;
    let t = clock_gettime(clock).unwrap();
    let mut deadline = Duration::new(t.tv_sec() as u64, t.tv_nsec() as u32);
    let period = Duration::from_millis(1);
    let n = (secs * 1000.0) as u64;
    let mut d = Vec::with_capacity(n as usize);
    let mut wake = Vec::with_capacity(n as usize);
    for c in 0..n {
        deadline += period;
        let ts = nix::sys::time::TimeSpec::from_duration(deadline);
        let _ = clock_nanosleep(clock, ClockNanosleepFlags::TIMER_ABSTIME, &ts);
        let woke = now_ns();
        wake.push(woke.saturating_sub(deadline.as_nanos() as u64));
        s.cycle = c;
        s.t_ns = woke;
        let t0 = now_ns();
        publisher.publish(&s);
        d.push(now_ns() - t0);
        if c % 10 == 0 {
            a.drain(|_| {}).unwrap();
            b.drain(|_| {}).unwrap();
        }
    }
    println!("publish paced 1 kHz, 2 subscribers: {}", pct(&mut d));
    println!(
        "  (wake latency of that loop, SCHED_OTHER: {})",
        pct(&mut wake)
    );
    let st = publisher.stats();
    println!(
        "publisher stats: sent={} loan_failed={} send_failed={}",
        st.sent, st.loan_failed, st.send_failed
    );
}
