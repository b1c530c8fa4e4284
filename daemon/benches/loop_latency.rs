//! `make bench`: the loop's wake-up latency against cyclictest's, measured in
//! the same run under the same conditions (idle, then under `stress-ng --cpu 2`),
//! because these VMs pause for 100+ ms a few times a minute and no absolute
//! figure means anything alone. Also reports the cycle's work, missed periods
//! and peak memory from rdbd's own run report.
//!
//! Needs cyclictest (rt-tests) and stress-ng; BENCH_SECONDS sets the total
//! length of each measurement (default 60), BENCH_ROUNDS how many alternating
//! segments it is split into (default 3).

use std::process::{Command, Stdio};

fn percentile(hist: &[(u64, u64)], q: f64) -> u64 {
    let total: u64 = hist.iter().map(|h| h.1).sum();
    let rank = ((q * total as f64).ceil() as u64).max(1);
    let mut seen = 0;
    for &(us, n) in hist {
        seen += n;
        if seen >= rank {
            return us;
        }
    }
    hist.last().map_or(0, |h| h.0)
}

struct Dist {
    p50: f64,
    p99: f64,
    max: f64,
}

fn cyclictest(seconds: u64, cpu: usize) -> Dist {
    let out = Command::new("cyclictest")
        .args(["-m", "-p80", "-i1000", "-h", "10000", "-q", "--policy=fifo"])
        .arg(format!("-a{cpu}"))
        .arg(format!("-D{seconds}s"))
        .output()
        .expect("cyclictest (apt-get install rt-tests)");
    let text = String::from_utf8_lossy(&out.stdout);
    let mut hist = Vec::new();
    let mut max = 0.0;
    for line in text.lines() {
        if let Some(m) = line.strip_prefix("# Max Latencies: ") {
            max = m.trim().parse().unwrap_or(0.0);
        }
        let mut it = line.split_whitespace();
        if let (Some(a), Some(b), None) = (it.next(), it.next(), it.next()) {
            if let (Ok(us), Ok(n)) = (a.parse::<u64>(), b.parse::<u64>()) {
                hist.push((us, n));
            }
        }
    }
    // cyclictest's buckets are [us, us+1); report the upper edge like rdbd does.
    Dist {
        p50: (percentile(&hist, 0.5) + 1) as f64,
        p99: (percentile(&hist, 0.99) + 1) as f64,
        max,
    }
}

fn rdbd(seconds: u64, cpu: usize, dir: &std::path::Path) -> serde_json::Value {
    let _ = std::fs::remove_dir_all(dir);
    let status = Command::new(env!("CARGO_BIN_EXE_rdbd"))
        .args(["--loopback", "--traj", "8mm_10dps", "--revolutions", "10"])
        .arg("--duration")
        .arg(seconds.to_string())
        .arg("--cpu")
        .arg(cpu.to_string())
        .arg("--out-dir")
        .arg(dir)
        .env("RDB_IPC_PREFIX", format!("rdbbench{}", std::process::id()))
        .stdout(Stdio::null())
        .status()
        .expect("run rdbd");
    assert!(
        status.success() || status.code() == Some(1),
        "rdbd failed: {status}"
    );
    let file = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .find(|e| e.path().extension().is_some_and(|x| x == "json"))
        .unwrap()
        .path();
    serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    // `cargo bench` passes --bench; criterion-style filters are not used here.
    let seconds: u64 = std::env::var("BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    let cpu = std::thread::available_parallelism().map_or(1, |n| n.get()) - 1;
    let dir = std::env::temp_dir().join(format!("rdbd-bench-{}", std::process::id()));
    println!("loop latency: cyclictest vs rdbd --loopback, {seconds} s each in alternating rounds, FIFO 80, CPU {cpu}, 1 ms period");
    println!(
        "{:<8} {:>22} {:>22} {:>13} {:>10} {:>10} {:>16} {:>8}",
        "load",
        "cyclictest p50/p99/max",
        "rdbd p50/p99/max",
        "ratio 50/99",
        "work p99",
        "update p50",
        "exec+missed/clock",
        "RSS MiB"
    );
    // The two are measured alternately in `rounds` segments under the same
    // load, so a slow stretch of the VM hits both; the table gives each round
    // and the median of the rounds.
    let rounds: u64 = std::env::var("BENCH_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3)
        .max(1);
    let segment = (seconds / rounds).max(5);
    for load in ["idle", "stress"] {
        let mut stress = (load == "stress").then(|| {
            Command::new("stress-ng")
                .args(["--cpu", "2", "--timeout"])
                .arg(format!("{}s", 2 * segment * rounds + 30))
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("stress-ng (apt-get install stress-ng)")
        });
        let mut ratios50 = Vec::new();
        let mut ratios99 = Vec::new();
        for round in 1..=rounds {
            let c = cyclictest(segment, cpu);
            let r = rdbd(segment, cpu, &dir);
            let t = &r["timing"];
            let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
            let (p50, p99, max) = (
                f(&t["wake_latency"]["p50_us"]),
                f(&t["wake_latency"]["p99_us"]),
                f(&t["wake_latency"]["max_us"]),
            );
            ratios50.push(p50 / c.p50);
            ratios99.push(p99 / c.p99);
            let cyc = &r["cycles"];
            println!(
                "{:<8} {:>8.0}/{:>5.0}/{:>7.0} {:>8.0}/{:>5.0}/{:>7.0} {:>6.2}/{:>5.2} {:>8.1}µs {:>8.1}µs {:>7}+{:<4}/{:<5.0} {:>8.1}",
                format!("{load} {round}"),
                c.p50,
                c.p99,
                c.max,
                p50,
                p99,
                max,
                p50 / c.p50,
                p99 / c.p99,
                f(&t["work"]["p99_us"]),
                f(&t["update"]["p50_us"]),
                cyc["executed"],
                cyc["missed"],
                f(&cyc["wall_periods"]),
                f(&r["peak_rss_mib"]),
            );
        }
        if let Some(s) = stress.as_mut() {
            let _ = s.kill();
            let _ = s.wait();
        }
        println!(
            "{load}: median ratio rdbd/cyclictest over {rounds} rounds: p50 {:.2}, p99 {:.2}",
            median(&mut ratios50),
            median(&mut ratios99)
        );
    }
    println!("(latencies in µs at 1 µs resolution; ratio = rdbd / cyclictest; elapsed = executed + missed periods)");
    let _ = std::fs::remove_dir_all(&dir);
}
