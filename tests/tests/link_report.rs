//! Issue 12, the run report: rdbd over a real pty to a real `rdb-sim --pty`
//! that resets, corrupts bytes and stalls. The printed report (and its JSON)
//! names each kind of link trouble instead of one "link lost" and a count of
//! "board errors".

use ipc::{ServicePrefix, SubscribeOptions};
use kit::dir::temp_dir;
use kit::process::{bin, wait_with_limit};
use kit::rig::{read_report, Sim};
use kit::wait;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

/// Generous: the CI VM pauses for seconds at times.
const LIMIT: Duration = Duration::from_secs(90);

/// `rdbd --port <sim> --traj 8mm_30dps <extra>`, publishing under `prefix`.
fn rdbd_command(out: &Path, sim: &Sim, prefix: &ServicePrefix, extra: &[&str]) -> Command {
    rdbd_traj_command("8mm_30dps", out, sim, prefix, extra)
}

/// `rdbd --port <sim> --traj <traj> <extra>`, publishing under `prefix`.
fn rdbd_traj_command(
    traj: &str,
    out: &Path,
    sim: &Sim,
    prefix: &ServicePrefix,
    extra: &[&str],
) -> Command {
    let mut c = Command::new(bin("rdbd"));
    c.args(["--port", &sim.pty, "--traj", traj])
        .args(extra)
        .arg("--out-dir")
        .arg(out)
        .env("RDB_IPC_PREFIX", prefix.as_str())
        .env("RDBD_CACHE_DIR", out.join("cache"))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

/// `rdbd --port <sim> --traj 8mm_30dps --no-ipc <extra>`, run to its end.
fn rdbd(out: &Path, sim: &Sim, extra: &[&str]) -> Output {
    let prefix = ServicePrefix::unique("lnk");
    let mut child = rdbd_command(out, sim, &prefix, &[&["--no-ipc"], extra].concat())
        .spawn()
        .expect("spawn rdbd");
    wait_with_limit(&mut child, LIMIT);
    child.wait_with_output().expect("rdbd output")
}

/// The number after `label` in the text report.
fn count_after(text: &str, label: &str) -> u64 {
    let at = text
        .find(label)
        .unwrap_or_else(|| panic!("{label:?} not in the report:\n{text}"));
    text[at + label.len()..]
        .trim_start()
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no number after {label:?}:\n{text}"))
}

/// Regression (issue 12): a board that reset mid-run was reported as
/// "link lost", the reset only a "board error".
#[test]
fn a_board_reset_mid_run_is_named_in_the_report() {
    let out = temp_dir("reset-report");
    let sim = Sim::start(&["--reset-after-s", "2"]);
    let o = rdbd(&out, &sim, &[]);
    drop(sim);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(1),
        "a reset board ends the run in a fault\n{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.contains("board resets 1"), "{text}");
    let r = read_report(&out);
    let end = r["end"].as_str().unwrap();
    assert!(
        end.contains("link lost") && end.contains("board reset"),
        "{end}"
    );
    assert_eq!(r["link"]["board_resets"], 1, "{:#}", r["link"]);
    assert!(r["link"]["read_failures"]["protocol"].as_u64().unwrap() >= 1);
    assert!(r["link"]["longest_stall_ms"].as_f64().unwrap() >= 500.0);
}

/// Regression (issue 22): a reset whose one HELLO was lost (1 reset in 20 on
/// a link dropping 2.5 % of frames) ended as "link lost" with board_resets
/// 0. rdbd asks the silent board (HELLO_REQUEST); it answers and streams
/// nothing: the reset is named in the report, the state stream and the log.
#[test]
fn a_board_reset_whose_hello_is_lost_is_still_named() {
    let out = temp_dir("reset-hello-lost");
    let sim = Sim::start(&[
        "--reset-after-s",
        "2",
        "--lose-reset-hello",
        "--drop-rate",
        "0.025",
        "--seed",
        "9",
    ]);
    let prefix = ServicePrefix::unique("lnk");
    let mut child = rdbd_command(&out, &sim, &prefix, &[])
        .spawn()
        .expect("spawn rdbd");
    // The resets the published states count, read until rdbd exits.
    let (node, _) = ipc::create_node("link-report").expect("iceoryx2 node");
    let states = ipc::state_subscriber(&node, &prefix, SubscribeOptions::STATE_MONITOR)
        .expect("state subscriber");
    let mut resets = 0;
    wait::until("rdbd's end", LIMIT, || {
        states
            .drain(|s| resets = resets.max(s.link_board_resets))
            .expect("receive state");
        child.try_wait().expect("rdbd status")
    });
    assert_eq!(resets, 1, "the states' link_board_resets");
    let o = child.wait_with_output().expect("rdbd output");
    drop(sim);
    let (text, log) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert_eq!(o.status.code(), Some(1), "{text}\n{log}");
    assert!(text.contains("board resets 1"), "{text}");
    assert!(
        log.contains("board reset (its outputs are off; 1 in the run)"),
        "{log}"
    );
    let r = read_report(&out);
    let end = r["end"].as_str().unwrap();
    assert!(
        end.contains("link lost") && end.contains("after a board reset"),
        "{end}"
    );
    assert_eq!(r["link"]["board_resets"], 1, "{:#}", r["link"]);
    assert!(r["link"]["read_failures"]["protocol"].as_u64().unwrap() >= 1);
}

/// Regression (issue 12): the text report gave CRC errors but not frame
/// errors, and stalls not at all.
#[test]
fn crc_and_frame_errors_and_stalls_are_counted_by_kind_in_the_text_report() {
    let out = temp_dir("errors-report");
    let sim = Sim::start(&[
        "--corrupt-rate",
        "0.002",
        "--stall-ms",
        "100",
        "--stall-every-s",
        "1",
        "--seed",
        "5",
    ]);
    let o = rdbd(&out, &sim, &["--duration", "3.5"]);
    drop(sim);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let crc = count_after(&text, "CRC errors");
    let frame = count_after(&text, "frame errors");
    assert!(crc > 0 && frame > 0, "{text}");
    let r = read_report(&out);
    assert_eq!(r["link"]["crc_errors"], crc);
    assert_eq!(r["link"]["frame_errors"], frame);
    // A frozen board (100 ms each second) is a stall the loop waits out.
    let stalls = count_after(&text, "stalls");
    assert!(stalls >= 2, "{text}");
    let longest = r["link"]["longest_stall_ms"].as_f64().unwrap();
    assert!((90.0..400.0).contains(&longest), "{longest} ms\n{text}");
}

/// Review (2026-12-25): what a board says of itself, or a board that has
/// stopped listening, went unnoticed: a held SUPPLY_FAULT, a deaf board
/// (streams on, its watchdog trips, `last_command_seq` stands still) and
/// a board repeating one SAMPLE ran to the end of the path at full duty.
/// Each now ends the run in a fault that names it, within about a second.
#[test]
fn a_board_that_reports_a_fault_goes_deaf_or_repeats_itself_stops_the_run_by_name() {
    for (flag, traj, end) in [
        (
            "--supply-fault-after-s",
            "8mm_30dps",
            "motor supply out of range (SUPPLY_FAULT)",
        ),
        (
            "--magnet-fault-after-s",
            "flip",
            "magnet driver's fault (MAGNET_FAULT)",
        ),
        (
            "--deaf-after-s",
            "8mm_30dps",
            "the board applies no COMMAND",
        ),
        ("--repeat-sample-after-s", "8mm_30dps", "link lost"),
    ] {
        let out = temp_dir("board-says");
        let sim = Sim::start(&[flag, "1"]);
        let prefix = ServicePrefix::unique("lnk");
        let mut child =
            rdbd_traj_command(traj, &out, &sim, &prefix, &["--no-ipc", "--duration", "6"])
                .spawn()
                .expect("spawn rdbd");
        wait_with_limit(&mut child, LIMIT);
        let o = child.wait_with_output().expect("rdbd output");
        drop(sim);
        let text = String::from_utf8_lossy(&o.stdout);
        let why = format!(
            "{flag} on {traj}:\n{text}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert_eq!(o.status.code(), Some(1), "{why}");
        let r = read_report(&out);
        let reported = r["end"].as_str().unwrap();
        assert!(reported.contains(end), "{reported}: {why}");
        // Within a second or so of the fault, not at the end of the path.
        let ran = r["duration_s"].as_f64().unwrap_or(f64::NAN);
        assert!(ran < 4.0, "{ran} s: {why}");
        assert_eq!(r["final_mode"], "Fault", "{why}");
        if flag == "--repeat-sample-after-s" {
            assert!(
                r["link"]["samples_repeated"].as_u64().unwrap() > 100,
                "{why}"
            );
        }
    }
}
