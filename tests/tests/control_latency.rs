//! Issue 22, control latency measured on every cycle: rdbd over a real pty
//! to a real `rdb-sim --pty` whose link delays the board's bytes by a set
//! latency (and jitter). rdbd's figure (run report, State) is compared with
//! the set latency, and with the truth the simulated board measured itself
//! (`--latency-truth`: every COMMAND applied, from the SAMPLE it names).

use ipc::{ServicePrefix, SubscribeOptions};
use kit::dir::temp_dir;
use kit::process::wait_with_limit;
use kit::rig::{rdbd_port_command, read_report, Sim};
use kit::wait;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

/// One run at a time: the figures are timings, and five rdbd and rdb-sim
/// pairs on two cores made the board's and the host's samplings differ
/// (seen: a test failing one run in five with the others beside it).
fn one_at_a_time() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Generous: the CI VM pauses for seconds at times.
const LIMIT: Duration = Duration::from_secs(90);

const PERIOD_US: f64 = 1000.0;

/// The kit's `rdbd --port` for a 3 s run (unless `extra` says otherwise),
/// its output captured.
fn rdbd_command(out: &Path, pty: &str, prefix: &ServicePrefix, extra: &[&str]) -> Command {
    let mut c = rdbd_port_command(Path::new(pty), "8mm_30dps", out, &out.join("cache"), prefix);
    if !extra.contains(&"--duration") {
        c.args(["--duration", "3"]);
    }
    c.args(extra).stdout(Stdio::piped()).stderr(Stdio::piped());
    c
}

/// Ends the simulator with SIGTERM (so it writes its truth) and reads it.
fn stop_and_read_truth(mut sim: Sim, truth: &Path) -> Value {
    kill(Pid::from_raw(sim.child.id() as i32), Signal::SIGTERM).expect("SIGTERM rdb-sim");
    let _ = sim.child.wait();
    let text = std::fs::read_to_string(truth).expect("rdb-sim wrote --latency-truth");
    serde_json::from_str(&text).expect("the truth is JSON")
}

/// A 3 s run against `rdb-sim --pty <sim_args> --latency-truth`: rdbd's
/// output, its report and the board's truth.
fn run(name: &str, sim_args: &[&str]) -> (Output, Value, Value) {
    let out = temp_dir(name);
    let truth = out.join("truth.json");
    let sim = Sim::start(&[sim_args, &["--latency-truth", truth.to_str().unwrap()]].concat());
    let prefix = ServicePrefix::unique("lat");
    let mut child = rdbd_command(&out, &sim.pty, &prefix, &["--no-ipc"])
        .spawn()
        .expect("spawn rdbd");
    wait_with_limit(&mut child, LIMIT);
    let o = child.wait_with_output().expect("rdbd output");
    let truth = stop_and_read_truth(sim, &truth);
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o, read_report(&out), truth)
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The report's figure against the set latency `set_us` (+ `jitter_us`,
/// uniform) and against the board's truth; its clock drift against the set
/// one, within `drift_within_ppm`.
fn check(set_us: f64, jitter_us: f64, report: &Value, truth: &Value) {
    // Two or three 1 s minima: one window whose best SAMPLE was late moves
    // a 3 s estimate by hundreds of ppm (-409 seen with a jittery link on
    // a loaded machine); this bound catches a wrong sign or unit (ppb).
    check_with_clock(set_us, jitter_us, report, truth, 0.0, 1000.0);
}

fn check_with_clock(
    set_us: f64,
    jitter_us: f64,
    report: &Value,
    truth: &Value,
    drift_ppm: f64,
    drift_within_ppm: f64,
) {
    let c = &report["control_latency"];
    let ctx = format!("set {set_us} µs + jitter {jitter_us} µs\nreport {c:#}\ntruth {truth}");
    // Of the run's 3000 cycles: a command the board replaced within its
    // period is named by no SAMPLE, so a loaded machine's late cycles
    // measure fewer (1730 seen with the whole suite running beside it).
    assert!(f(&c["commands_measured"]) > 1000.0, "{ctx}");
    // Periods: the figure is 1 with no link latency (2 when the host's cycle
    // falls late in the board's period); a link adds its latency's periods.
    let expect = 1.0 + (set_us + jitter_us / 2.0) / PERIOD_US;
    let p50 = f(&c["periods_p50"]);
    assert!(
        (p50 - expect).abs() <= 1.0,
        "periods p50 {p50}, expected {expect} ± 1\n{ctx}"
    );
    assert!(
        (p50 - f(&truth["periods"]["p50"])).abs() <= 1.0,
        "periods p50 against the board's truth\n{ctx}"
    );
    // µs on the board's clock: the set latency plus the host's own part (up
    // to a period of waiting for its cycle, and its work) ...
    let us = &c["us"];
    let us_p50 = f(&us["p50_us"]);
    assert!(
        us_p50 >= set_us && us_p50 <= set_us + jitter_us + PERIOD_US + 300.0,
        "µs p50 {us_p50}\n{ctx}"
    );
    // ... and its median within 100 µs of what the board measured. The
    // tails are two samplings (the report takes the newest command of each
    // cycle, the board every command), so a late cycle moves them apart:
    // p99 within a period (151 µs apart seen once in three idle runs).
    for (q, within) in [("p50", 100.0), ("p99", PERIOD_US)] {
        let (got, want) = (f(&us[format!("{q}_us")]), f(&truth["us"][q]));
        assert!(
            (got - want).abs() <= within,
            "µs {q}: {got} against {want} (within {within})\n{ctx}"
        );
    }
    let hist: f64 = c["periods_histogram"]
        .as_array()
        .expect("a histogram")
        .iter()
        .map(|b| f(&b[1]))
        .sum();
    assert_eq!(hist, f(&c["commands_measured"]), "{ctx}");
    assert!(c["board_clock_offset_us"].is_number(), "{ctx}");
    // rdb-sim's board clock is this machine's CLOCK_MONOTONIC at the set
    // rate (it counts on through the periods a busy machine skips), so the
    // estimate is the set drift but for the 1 s minima's spread.
    let drift = f(&c["board_clock_drift_ppm"]);
    assert!(
        (drift - drift_ppm).abs() <= drift_within_ppm,
        "drift {drift} ppm, set {drift_ppm} ± {drift_within_ppm}\n{ctx}"
    );
}

#[test]
fn no_link_latency_is_one_or_two_periods() {
    let _one = one_at_a_time();
    let (o, r, truth) = run("latency-0", &[]);
    check(0.0, 0.0, &r, &truth);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("control latency"), "{text}");
    assert!(text.contains("on the board's clock"), "{text}");
}

#[test]
fn a_link_latency_of_one_period_is_seen() {
    let _one = one_at_a_time();
    let (_, r, truth) = run("latency-1", &["--link-latency-us", "1000"]);
    check(1000.0, 0.0, &r, &truth);
}

#[test]
fn a_link_latency_of_three_periods_is_seen() {
    let _one = one_at_a_time();
    let (_, r, truth) = run("latency-3", &["--link-latency-us", "3000"]);
    check(3000.0, 0.0, &r, &truth);
}

/// With jitter, also the State: every cycle's figure as readers see it.
#[test]
fn a_jittery_link_is_seen_in_the_report_and_the_state() {
    let _one = one_at_a_time();
    let out = temp_dir("latency-jitter");
    let truth_path = out.join("truth.json");
    let sim = Sim::start(&[
        "--link-latency-us",
        "1500",
        "--link-jitter-us",
        "1000",
        "--latency-truth",
        truth_path.to_str().unwrap(),
    ]);
    let prefix = ServicePrefix::unique("lat");
    let mut child = rdbd_command(&out, &sim.pty, &prefix, &[])
        .spawn()
        .expect("spawn rdbd");
    let (node, _) = ipc::create_node("latency-test").expect("iceoryx2 node");
    let states = ipc::state_subscriber(&node, &prefix, SubscribeOptions::STATE_MONITOR)
        .expect("state subscriber");
    let (mut periods, mut us, mut counts) = (Vec::new(), Vec::new(), Vec::new());
    wait::until("rdbd's end", LIMIT, || {
        states
            .drain(|s| {
                if s.latency_periods > 0 {
                    periods.push(s.latency_periods);
                    us.push(s.latency_us);
                    counts.push(s.latency_count);
                }
            })
            .expect("receive state");
        child.try_wait().expect("rdbd status")
    });
    let o = child.wait_with_output().expect("rdbd output");
    let truth = stop_and_read_truth(sim, &truth_path);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    check(1500.0, 1000.0, &read_report(&out), &truth);
    assert!(
        periods.len() > 1000,
        "{} states with a figure",
        periods.len()
    );
    assert!(
        us.iter().all(|u| u.is_finite()),
        "a 1.1 board: µs in every figure"
    );
    let spread = periods.iter().max().unwrap() - periods.iter().min().unwrap();
    assert!(
        spread >= 1,
        "the jitter spreads the figure: {spread} periods"
    );
    assert!(
        counts.windows(2).all(|w| w[1] >= w[0]),
        "latency_count only grows"
    );
}

/// A protocol 1.0 board still runs; the figure is in periods only.
#[test]
fn a_protocol_1_0_board_reports_periods_only() {
    let _one = one_at_a_time();
    let (o, r, truth) = run(
        "latency-1-0",
        &["--protocol", "1.0", "--link-latency-us", "1000"],
    );
    let c = &r["control_latency"];
    assert!(f(&c["commands_measured"]) > 1000.0, "{c:#}");
    let p50 = f(&c["periods_p50"]);
    assert!((p50 - 2.0).abs() <= 1.0, "{c:#}");
    assert!(
        (p50 - f(&truth["periods"]["p50"])).abs() <= 1.0,
        "{c:#}\n{truth}"
    );
    assert!(c["us"].is_null(), "no µs from a 1.0 board: {c:#}");
    assert_eq!(c["us_histogram_us"], serde_json::json!([]), "{c:#}");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("µs not reported (a protocol 1.0 board)"),
        "{text}"
    );
}

/// A board whose clock runs 500 ppm fast (a ceramic resonator's) and wraps
/// its 32 bits 5 s after the board starts, inside rdbd's 8 s of streaming
/// (the States show it): the drift is estimated within 150 ppm (one late
/// second of seven moves it by ~40), the offset the State shows moves by
/// the drift and never jumps at the wrap, and the latency is measured
/// across it.
#[test]
fn a_drifting_board_clock_that_wraps_is_estimated() {
    let _one = one_at_a_time();
    let out = temp_dir("latency-clock");
    let truth_path = out.join("truth.json");
    let wraps_in_5_s = (u32::MAX - 5_000_000 + 1).to_string();
    let sim = Sim::start(&[
        "--clock-drift-ppm",
        "500",
        "--clock-offset-us",
        &wraps_in_5_s,
        "--latency-truth",
        truth_path.to_str().unwrap(),
    ]);
    let prefix = ServicePrefix::unique("lat");
    let mut child = rdbd_command(&out, &sim.pty, &prefix, &["--duration", "8"])
        .spawn()
        .expect("spawn rdbd");
    let (node, _) = ipc::create_node("latency-clock-test").expect("iceoryx2 node");
    let states = ipc::state_subscriber(&node, &prefix, SubscribeOptions::STATE_MONITOR)
        .expect("state subscriber");
    // (cycle, offset µs) of every state with an estimate; board times.
    let mut offsets: Vec<(u64, f64)> = Vec::new();
    let mut board_times: Vec<u32> = Vec::new();
    wait::until("rdbd's end", LIMIT, || {
        states
            .drain(|s| {
                if s.board_clock_offset_us.is_finite() {
                    offsets.push((s.cycle, s.board_clock_offset_us));
                }
                if s.board_seq != 0 {
                    board_times.push(s.board_time_us);
                }
            })
            .expect("receive state");
        child.try_wait().expect("rdbd status")
    });
    let o = child.wait_with_output().expect("rdbd output");
    let truth = stop_and_read_truth(sim, &truth_path);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    check_with_clock(0.0, 0.0, &read_report(&out), &truth, 500.0, 150.0);
    let wraps = board_times.windows(2).filter(|w| w[1] < w[0]).count();
    assert_eq!(wraps, 1, "the board clock wrapped once while rdbd streamed");
    assert!(
        offsets.len() > 5000,
        "{} states with an offset",
        offsets.len()
    );
    // The offset (host − board) shrinks 500 µs a second; a wrap taken as
    // 2^32 µs, or a lost one, would jump by 71 minutes.
    let worst = offsets
        .windows(2)
        .max_by(|a, b| (a[1].1 - a[0].1).abs().total_cmp(&(b[1].1 - b[0].1).abs()))
        .expect("two offsets");
    assert!(
        (worst[1].1 - worst[0].1).abs() < 2_000.0,
        "the offset jumped from {:?} to {:?} (cycle, µs); first {:?}",
        worst[0],
        worst[1],
        offsets[0]
    );
    let (first, last) = (offsets[0], offsets[offsets.len() - 1]);
    let per_s = (last.1 - first.1) / ((last.0 - first.0) as f64 / 1000.0);
    assert!(
        (-700.0..=-300.0).contains(&per_s),
        "the offset moved {per_s} µs/s, the drift says -500"
    );
}
