//! `make bench`: does a reader that comes and goes cost rdbd's loop cycles?
//! The claim that rdbd's missed-cycle count is no worse than a run without them,
//! measured as a distribution, because on these VMs the count moves by
//! hundreds of periods from one run to the next whatever the readers do.
//!
//! Three conditions, run in turn (the order rotated every round so a slow
//! stretch of the VM falls on each alike), each `rdbd --loopback --traj
//! 8mm_30dps` (about 14 s):
//! - `none`: no reader at all;
//! - `attached`: rdb-log and rdb-mon --print attached throughout;
//! - `churned`: both killed with -9 and started again every 1.5 s.
//!
//! For each run: missed periods, the hypervisor's stolen time on the loop's
//! CPU, and their difference (an estimate of the loop's own misses). Then per condition
//! the median and the sum, and the ratio of each condition's sum to `none`'s.
//! BENCH_CHURN_ROUNDS sets the rounds (default 5). Needs the release binaries
//! (`cargo build --release --bins`, which `make bench` runs).

use ipc::ServicePrefix;
use kit::dir::temp_dir;
use kit::process::{interrupt, kill9, wait_with_limit, KillOnDrop};
use kit::rig::{
    logger_command, missed_beyond_machine, monitor_command, rdbd_loopback_command, read_report,
};
use kit::wait;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

#[derive(Clone, Copy, PartialEq)]
enum Condition {
    None,
    Attached,
    Churned,
}

impl Condition {
    fn name(self) -> &'static str {
        match self {
            Condition::None => "none",
            Condition::Attached => "attached",
            Condition::Churned => "churned",
        }
    }
}

struct Readers {
    log: KillOnDrop,
    mon: KillOnDrop,
}

/// rdb-log and rdb-mon --print, quiet: the table is the output.
fn start_readers(logs: &Path, prefix: &ServicePrefix) -> Readers {
    let log = logger_command(logs, prefix)
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn rdb-log");
    let mon = monitor_command(prefix)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn rdb-mon");
    Readers {
        log: KillOnDrop(log),
        mon: KillOnDrop(mon),
    }
}

struct Outcome {
    missed: u64,
    stolen_ms: f64,
    beyond: i64,
    churns: u32,
}

fn run(condition: Condition, tag: &str) -> Outcome {
    let prefix = ServicePrefix::unique(tag);
    let out = temp_dir(tag);
    let logs = out.join("logs");
    let mut readers = (condition != Condition::None).then(|| start_readers(&logs, &prefix));
    if readers.is_some() {
        wait::attached(
            &prefix,
            "rdb-log (state, events) and rdb-mon --print (state) attached",
            Duration::from_secs(30),
            |a| a.state_subscribers >= 2 && a.event_subscribers >= 1,
        );
    }
    let mut daemon = KillOnDrop(
        rdbd_loopback_command("8mm_30dps", &out, &prefix)
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn rdbd"),
    );
    let mut churns = 0;
    if condition == Condition::Churned {
        // The churn is on a clock, not on readiness: both readers killed
        // with -9 and started again every 1.5 s (down 300 ms, up 1.2 s),
        // from the approach into playback, until rdbd is done.
        std::thread::sleep(Duration::from_millis(1500));
        let give_up = Instant::now() + Duration::from_secs(120);
        while daemon.try_wait().expect("try_wait").is_none() && Instant::now() < give_up {
            if let Some(mut r) = readers.take() {
                kill9(&mut r.mon);
                kill9(&mut r.log);
            }
            std::thread::sleep(Duration::from_millis(300));
            readers = Some(start_readers(&logs, &prefix));
            churns += 1;
            let t = Instant::now();
            while t.elapsed() < Duration::from_millis(1200)
                && daemon.try_wait().expect("try_wait").is_none()
            {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
    let status = wait_with_limit(&mut daemon, Duration::from_secs(120));
    assert!(
        status.success(),
        "rdbd ({}) failed: {status}",
        condition.name()
    );
    if let Some(r) = readers.as_ref() {
        interrupt(&r.log);
        interrupt(&r.mon);
    }
    drop(readers);
    let report = read_report(&out);
    let c = &report["cycles"];
    Outcome {
        missed: c["missed"].as_u64().unwrap(),
        stolen_ms: c["stolen_ms"].as_f64().unwrap_or(f64::NAN),
        beyond: missed_beyond_machine(&report),
        churns,
    }
}

fn median<T: Ord + Copy>(mut v: Vec<T>) -> T {
    v.sort_unstable();
    v[v.len() / 2]
}

fn main() {
    let rounds: usize = std::env::var("BENCH_CHURN_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5)
        .max(1);
    let conditions = [Condition::None, Condition::Attached, Condition::Churned];
    println!("reader churn: rdbd --loopback --traj 8mm_30dps, {rounds} rounds of 3 conditions");
    println!(
        "{:<6} {:<9} {:>7} {:>10} {:>13} {:>7}",
        "round", "readers", "missed", "stolen ms", "missed-stolen", "churns"
    );
    let mut results: Vec<(Condition, Outcome)> = Vec::new();
    for round in 0..rounds {
        for k in 0..conditions.len() {
            let condition = conditions[(round + k) % conditions.len()];
            let o = run(condition, &format!("churn{round}{k}"));
            println!(
                "{:<6} {:<9} {:>7} {:>10.0} {:>13} {:>7}",
                round + 1,
                condition.name(),
                o.missed,
                o.stolen_ms,
                o.beyond,
                o.churns
            );
            results.push((condition, o));
        }
    }
    let of = |c: Condition| results.iter().filter(move |r| r.0 == c).map(|r| &r.1);
    let base: i64 = of(Condition::None).map(|o| o.beyond).sum();
    for c in conditions {
        let beyond: Vec<i64> = of(c).map(|o| o.beyond).collect();
        let missed: Vec<u64> = of(c).map(|o| o.missed).collect();
        let sum: i64 = beyond.iter().sum();
        let versus = if c == Condition::None {
            String::new()
        } else if base <= 0 {
            format!(" (none's: {base})")
        } else {
            format!(" ({:.2}× none's)", sum as f64 / base as f64)
        };
        println!(
            "{:<9} missed median {:>4}; missed - stolen: median {:>4}, max {:>4}, sum {:>5}{versus}",
            c.name(),
            median(missed),
            median(beyond.clone()),
            beyond.iter().max().unwrap(),
            sum,
        );
    }
    println!("(missed = 1 ms periods the loop did not run; missed - stolen = less the hypervisor's stolen time on the loop's CPU, in ms, read at 10 ms resolution: an estimate of the loop's own misses)");
}
