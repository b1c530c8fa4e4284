//! `make bench`: the loop's wake-up latency against cyclictest's, measured in
//! the same run under the same conditions (idle, then under `stress-ng --cpu 2`),
//! because these VMs pause for 100+ ms a few times a minute and no absolute
//! figure means anything alone. Also reports the cycle's work, missed periods
//! and peak memory from rdbd's own run report.
//!
//! A third load, `attached`: rdbd's readers beside it as in the lab, a Python
//! subscriber (python/rdb_live, draining every state) and rdb-bridge with
//! two Foxglove WebSocket clients subscribed to every channel, attached
//! through the cyclictest and the rdbd segments alike. Its ratio, beside the
//! idle one, is what they cost the loop. Skipped, saying why, where Python's
//! iceoryx2 (pip install -r python/requirements.txt) or rdb-bridge is missing.
//!
//! Needs cyclictest (rt-tests) and stress-ng; BENCH_SECONDS sets the total
//! length of each tool's measurement per load (default 60), BENCH_ROUNDS how
//! many alternating segments it is split into (default: 5 s segments). The
//! verdict is the pooled ratio; `BENCH_SECONDS=300` gives a settled one.

use kit::process::{wait_with_limit, KillOnDrop, Lines};
use std::collections::BTreeMap;
use std::net::TcpStream;
use std::path::Path;
use std::process::{ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// A latency histogram: count per 1 µs bucket (lower edge, µs); bucket
/// 10 000 holds everything from 10 ms up, in both tools.
type Hist = BTreeMap<u64, u64>;

const OVERFLOW_US: u64 = 10_000;

/// Upper edge (µs) of the bucket holding quantile `q`.
fn percentile(hist: &Hist, q: f64) -> f64 {
    let total: u64 = hist.values().sum();
    let rank = ((q * total as f64).ceil() as u64).max(1);
    let mut seen = 0;
    for (&us, &n) in hist {
        seen += n;
        if seen >= rank {
            return (us + 1) as f64;
        }
    }
    hist.keys().last().map_or(0.0, |&us| (us + 1) as f64)
}

fn pool(into: &mut Hist, from: &Hist) {
    for (&us, &n) in from {
        *into.entry(us).or_default() += n;
    }
}

struct Dist {
    hist: Hist,
    max: f64,
}

impl Dist {
    fn p(&self, q: f64) -> f64 {
        percentile(&self.hist, q)
    }
}

fn cyclictest(seconds: u64, cpu: usize) -> Dist {
    let out = Command::new("cyclictest")
        .args(["-m", "-p80", "-i1000", "-h", "10000", "-q", "--policy=fifo"])
        .arg(format!("-a{cpu}"))
        .arg(format!("-D{seconds}s"))
        .output()
        .expect("cyclictest (apt-get install rt-tests)");
    assert!(
        out.status.success(),
        "cyclictest failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let mut hist = Hist::new();
    let mut max = 0.0;
    for line in text.lines() {
        if let Some(m) = line.strip_prefix("# Max Latencies: ") {
            max = m.trim().parse().unwrap_or(0.0);
        }
        // Samples beyond the histogram's 10 ms: rdbd's report puts them in
        // its last bucket, so do the same here.
        if let Some(n) = line.strip_prefix("# Histogram Overflows: ") {
            let n: u64 = n.trim().parse().unwrap_or(0);
            if n > 0 {
                *hist.entry(OVERFLOW_US).or_default() += n;
            }
        }
        let mut it = line.split_whitespace();
        if let (Some(a), Some(b), None) = (it.next(), it.next(), it.next()) {
            if let (Ok(us), Ok(n)) = (a.parse::<u64>(), b.parse::<u64>()) {
                if n > 0 {
                    *hist.entry(us).or_default() += n;
                }
            }
        }
    }
    assert!(!hist.is_empty(), "cyclictest printed no histogram");
    Dist { hist, max }
}

/// rdbd's wake-latency distribution from its run report.
fn rdbd_dist(report: &serde_json::Value) -> Dist {
    let t = &report["timing"];
    let hist = t["wake_latency_histogram_us"]
        .as_array()
        .expect("report has timing.wake_latency_histogram_us")
        .iter()
        .map(|b| (b[0].as_u64().unwrap(), b[1].as_u64().unwrap()))
        .collect();
    Dist {
        hist,
        max: t["wake_latency"]["max_us"].as_f64().unwrap_or(f64::NAN),
    }
}

fn rdbd(seconds: u64, cpu: usize, dir: &std::path::Path) -> serde_json::Value {
    let _ = std::fs::remove_dir_all(dir);
    let child = Command::new(kit::process::bin("rdbd"))
        .args(["--loopback", "--traj", "8mm_10dps", "--revolutions", "10"])
        .arg("--duration")
        .arg(seconds.to_string())
        .arg("--cpu")
        .arg(cpu.to_string())
        .arg("--out-dir")
        .arg(dir)
        .env("RDB_IPC_PREFIX", prefix())
        // The table is the output: rdbd says only what went wrong.
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .expect("run rdbd");
    let mut child = KillOnDrop(child);
    let status = wait_with_limit(&mut child, std::time::Duration::from_secs(seconds + 60));
    assert!(
        status.success() || status.code() == Some(1),
        "rdbd failed: {status}"
    );
    let file = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .find(|e| e.path().to_string_lossy().ends_with("-report.json"))
        .unwrap()
        .path();
    serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap()
}

/// The services rdbd publishes on in this bench, and its readers read.
fn prefix() -> String {
    format!("rdbbench{}", std::process::id())
}

/// Drains every state of `prefix()` with python/rdb_live until its stdin
/// ends, then prints `states=N`.
const PY_SUBSCRIBER: &str = r#"
import select, sys, rdb_live
states = rdb_live.Live(prefix=sys.argv[1]).states()
print("ready", flush=True)
n = 0
while True:
    n += len(states.drain())
    r, _, _ = select.select([sys.stdin], [], [], 0.01)
    if r and not sys.stdin.readline():
        break
print(f"states={n}", flush=True)
"#;

/// A Foxglove WebSocket client of rdb-bridge subscribed to every channel,
/// reading until `stop`; counts the messages.
fn ws_client(url: &str, stop: Arc<AtomicBool>, got: Arc<AtomicU64>) -> JoinHandle<()> {
    use tungstenite::client::IntoClientRequest;
    use tungstenite::Message;
    let addr = url.strip_prefix("ws://").expect("ws:// url").to_owned();
    let mut req = url.into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    std::thread::spawn(move || {
        let tcp = TcpStream::connect(&addr).expect("connect to rdb-bridge");
        tcp.set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let (mut ws, _) = tungstenite::client(req, tcp).expect("WebSocket handshake");
        let mut subscribed = false;
        while !stop.load(Ordering::SeqCst) {
            match ws.read() {
                Ok(Message::Text(t)) if !subscribed => {
                    let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
                    if v["op"] == "advertise" {
                        let subs: Vec<_> = v["channels"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|c| serde_json::json!({"id": c["id"], "channelId": c["id"]}))
                            .collect();
                        let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                        ws.send(Message::Text(msg.to_string().into())).unwrap();
                        subscribed = true;
                    }
                }
                Ok(Message::Binary(_)) => {
                    got.fetch_add(1, Ordering::Relaxed);
                }
                Ok(_) => {}
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                // The bridge stops first (Attached::stop) and closes.
                Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => {
                    break
                }
                Err(e) => panic!("reading from rdb-bridge: {e}"),
            }
        }
    })
}

/// The `attached` load's readers: the Python subscriber, rdb-bridge and
/// its two clients.
struct Attached {
    python: KillOnDrop,
    python_out: Lines,
    python_in: ChildStdin,
    bridge: KillOnDrop,
    stop: Arc<AtomicBool>,
    clients: Vec<JoinHandle<()>>,
    got: Arc<AtomicU64>,
}

impl Attached {
    /// Starts them, or says why it cannot.
    fn start() -> Result<Attached, String> {
        let python_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../python");
        let check = Command::new("python3")
            .args(["-c", "import rdb_live"])
            .env("PYTHONPATH", &python_dir)
            .output()
            .map_err(|e| format!("python3: {e}"))?;
        if !check.status.success() {
            let err = String::from_utf8_lossy(&check.stderr);
            return Err(format!(
                "python's iceoryx2 is not installed (pip install -r python/requirements.txt): {}",
                err.trim().lines().last().unwrap_or("")
            ));
        }
        let bridge_bin = kit::process::bin("rdb-bridge");
        if !bridge_bin.exists() {
            return Err(format!(
                "{} is not built (make build)",
                bridge_bin.display()
            ));
        }
        let mut python = KillOnDrop(
            Command::new("python3")
                .args(["-c", PY_SUBSCRIBER, &prefix()])
                .env("PYTHONPATH", &python_dir)
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .spawn()
                .map_err(|e| format!("python3: {e}"))?,
        );
        let python_in = python.stdin.take().unwrap();
        let mut python_out = Lines::read(python.stdout.take().unwrap());
        python_out.wait_for("the Python subscriber", Duration::from_secs(30), |l| {
            l == "ready"
        });
        let mut bridge = KillOnDrop(
            Command::new(bridge_bin)
                .args(["--listen", "127.0.0.1:0", "--prefix", &prefix()])
                .env("RUST_LOG", "warn")
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .spawn()
                .map_err(|e| format!("rdb-bridge: {e}"))?,
        );
        let mut out = Lines::read(bridge.stdout.take().unwrap());
        let url = out.wait_for("rdb-bridge's address", Duration::from_secs(30), |l| {
            l.starts_with("ws://")
        });
        let stop = Arc::new(AtomicBool::new(false));
        let got = Arc::new(AtomicU64::new(0));
        let clients = (0..2)
            .map(|_| ws_client(&url, stop.clone(), got.clone()))
            .collect();
        Ok(Attached {
            python,
            python_out,
            python_in,
            bridge,
            stop,
            clients,
            got,
        })
    }

    /// Stops them: the states Python read, the messages the clients read.
    fn stop(self) -> (String, u64) {
        // The bridge first: it closes the connections, which the clients take.
        kit::process::interrupt(&self.bridge);
        let mut bridge = self.bridge;
        wait_with_limit(&mut bridge, Duration::from_secs(30));
        self.stop.store(true, Ordering::SeqCst);
        for c in self.clients {
            let _ = c.join();
        }
        drop(self.python_in);
        let mut python = self.python;
        wait_with_limit(&mut python, Duration::from_secs(30));
        let py = self
            .python_out
            .all(Duration::from_secs(10))
            .into_iter()
            .find(|l| l.starts_with("states="))
            .unwrap_or_else(|| "states=?".into());
        (py, self.got.load(Ordering::Relaxed))
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

fn main() {
    // `cargo bench` passes --bench; criterion-style filters are not used here.
    let seconds = env_u64("BENCH_SECONDS", 60);
    // Short segments: this VM's noise comes in episodes of seconds to
    // minutes, and with 30 s segments whichever tool caught one decided the
    // round (seen: pooled p99 ratios of 1.35 and 0.92 from the same binaries
    // with 30 s and 5 s segments).
    let rounds = env_u64("BENCH_ROUNDS", (seconds / 5).max(1)).max(1);
    let segment = (seconds / rounds).max(5);
    let cpu = std::thread::available_parallelism().map_or(1, |n| n.get()) - 1;
    // Each rdbd run writes its report into a fresh out/ under it.
    let dir = kit::dir::temp_dir("bench");
    let out = dir.join("out");
    println!("loop latency: cyclictest vs rdbd --loopback, {seconds} s each in {rounds} alternating rounds, FIFO 80, CPU {cpu}, 1 ms period");
    println!(
        "{:<9} {:>22} {:>22} {:>13} {:>10} {:>10} {:>16} {:>8}",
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
    // load, the order swapped every round (ABBA), so a slow stretch of the VM
    // hits both alike. Each round's row, then the rounds pooled: the
    // histograms summed, which weighs every wake-up once (a median of
    // per-round ratios lets one noisy round of either tool decide).
    let mut summary = Vec::new();
    for load in ["idle", "attached", "stress"] {
        let attached = match load {
            "attached" => match Attached::start() {
                Ok(a) => Some(a),
                Err(why) => {
                    let line = format!("attached skipped: {why}");
                    println!("{line}");
                    summary.push(line);
                    continue;
                }
            },
            _ => None,
        };
        let stress = (load == "stress").then(|| {
            KillOnDrop(
                Command::new("stress-ng")
                    .args(["--cpu", "2", "--timeout"])
                    .arg(format!("{}s", 2 * (segment + 5) * rounds + 30))
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .expect("stress-ng (apt-get install stress-ng)"),
            )
        });
        let (mut ratios50, mut ratios99) = (Vec::new(), Vec::new());
        let (mut pooled_c, mut pooled_r) = (Hist::new(), Hist::new());
        let (mut max_c, mut max_r) = (0.0f64, 0.0f64);
        for round in 1..=rounds {
            let (c, r) = if round % 2 == 1 {
                let c = cyclictest(segment, cpu);
                (c, rdbd(segment, cpu, &out))
            } else {
                let r = rdbd(segment, cpu, &out);
                (cyclictest(segment, cpu), r)
            };
            let d = rdbd_dist(&r);
            pool(&mut pooled_c, &c.hist);
            pool(&mut pooled_r, &d.hist);
            max_c = max_c.max(c.max);
            max_r = max_r.max(d.max);
            ratios50.push(d.p(0.5) / c.p(0.5));
            ratios99.push(d.p(0.99) / c.p(0.99));
            let t = &r["timing"];
            let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
            let cyc = &r["cycles"];
            println!(
                "{:<9} {:>8.0}/{:>5.0}/{:>7.0} {:>8.0}/{:>5.0}/{:>7.0} {:>6.2}/{:>5.2} {:>8.1}µs {:>8.1}µs {:>7}+{:<4}/{:<5.0} {:>8.1}",
                format!("{load} {round}"),
                c.p(0.5),
                c.p(0.99),
                c.max,
                d.p(0.5),
                d.p(0.99),
                d.max,
                d.p(0.5) / c.p(0.5),
                d.p(0.99) / c.p(0.99),
                f(&t["work"]["p99_us"]),
                f(&t["update"]["p50_us"]),
                cyc["executed"],
                cyc["missed"],
                f(&cyc["wall_periods"]),
                f(&r["peak_rss_mib"]),
            );
        }
        drop(stress);
        if let Some(a) = attached {
            let (py, ws) = a.stop();
            println!(
                "attached: the Python subscriber read {py}, the two bridge clients {ws} messages"
            );
        }
        let q = |h: &Hist, q: f64| percentile(h, q);
        summary.push(format!(
            "{load:<7} pooled over {rounds} rounds: cyclictest p50/p99/p99.9/max {:.0}/{:.0}/{:.0}/{:.0}, rdbd {:.0}/{:.0}/{:.0}/{:.0}; ratio p50 {:.2}, p99 {:.2}, p99.9 {:.2} (median of the rounds' ratios: p50 {:.2}, p99 {:.2})",
            q(&pooled_c, 0.5),
            q(&pooled_c, 0.99),
            q(&pooled_c, 0.999),
            max_c,
            q(&pooled_r, 0.5),
            q(&pooled_r, 0.99),
            q(&pooled_r, 0.999),
            max_r,
            q(&pooled_r, 0.5) / q(&pooled_c, 0.5),
            q(&pooled_r, 0.99) / q(&pooled_c, 0.99),
            q(&pooled_r, 0.999) / q(&pooled_c, 0.999),
            median(&mut ratios50),
            median(&mut ratios99)
        ));
        println!("{}", summary.last().unwrap());
    }
    println!("(latencies in µs at 1 µs resolution; ratio = rdbd / cyclictest; elapsed = executed + missed periods; targets: ratio p50 and p99 <= 1.2, attached no worse than idle)");
    for line in summary {
        println!("{line}");
    }
}
