//! Issue 12, the handshake: `rdbd --port <pty> --dry-run` against a real
//! `rdb-sim --pty` that announces other parameters than the configuration
//! assumes. Each is refused by name (the parameter, the board's value and
//! the configuration's); an unknown magnet policy is a warning.

use ipc::ServicePrefix;
use kit::dir::temp_dir;
use kit::process::{bin, wait_with_limit};
use kit::rig::Sim;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

/// `rdbd --port <sim> --dry-run [--config FILE]`, its output.
fn dry_run(out: &Path, sim: &Sim, config: Option<&Path>) -> Output {
    let mut c = Command::new(bin("rdbd"));
    c.args(["--port", &sim.pty, "--dry-run", "--traj", "8mm_30dps"])
        .arg("--out-dir")
        .arg(out)
        .env("RDB_IPC_PREFIX", ServicePrefix::unique("chk").as_str())
        .env("RDBD_CACHE_DIR", out.join("cache"))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if let Some(f) = config {
        c.arg("--config").arg(f);
    }
    let mut child = c.spawn().expect("spawn rdbd");
    wait_with_limit(&mut child, Duration::from_secs(60));
    child.wait_with_output().expect("rdbd output")
}

/// The shipped configuration with its calibration for a 16-bit ADC.
fn sixteen_bit_config(out: &Path) -> PathBuf {
    let shipped = Command::new(bin("rdbd"))
        .arg("--print-config")
        .output()
        .expect("rdbd --print-config");
    let text = String::from_utf8(shipped.stdout).unwrap();
    assert!(text.contains("adc_bits = 12"), "{text}");
    let file = out.join("sixteen-bit.toml");
    std::fs::write(&file, text.replace("adc_bits = 12", "adc_bits = 16")).unwrap();
    file
}

/// Regression (issue 12): `calibration.adc_bits` was never compared with
/// the board's HELLO, nor was the watchdog timeout.
#[test]
fn a_board_announcing_other_parameters_than_the_configuration_is_refused_by_name() {
    let out = temp_dir("board-check");
    let sixteen = sixteen_bit_config(&out);
    let cases: [(&[&str], Option<&Path>, [&str; 2]); 4] = [
        (
            &[],
            Some(&sixteen),
            ["adc_bits = 12", "configuration expects 16"],
        ),
        (
            &["--adc-bits", "16"],
            None,
            ["adc_bits = 16", "configuration expects 12"],
        ),
        (
            &["--watchdog-ms", "0"],
            None,
            ["watchdog_timeout_ms = 0", "accepts 10..=500"],
        ),
        (
            &["--watchdog-ms", "65535"],
            None,
            ["watchdog_timeout_ms = 65535", "accepts 10..=500"],
        ),
    ];
    for (sim_args, config, expect) in cases {
        let sim = Sim::start(sim_args);
        let o = dry_run(&out, &sim, config);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success(),
            "{sim_args:?} {config:?} accepted: {err}"
        );
        for e in expect {
            assert!(
                err.contains(e),
                "{sim_args:?} {config:?}: {e:?} not in {err}"
            );
        }
    }
    // The board as the configuration expects it is fine, and so are the
    // ends of the watchdog's range.
    for sim_args in [&[][..], &["--watchdog-ms", "10"], &["--watchdog-ms", "500"]] {
        let sim = Sim::start(sim_args);
        let o = dry_run(&out, &sim, None);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{sim_args:?}: {err}");
    }
}

/// Issue 12: a magnet policy this host does not know means the magnets may
/// drop on a watchdog trip: the dry run says so, and still passes.
#[test]
fn an_unknown_magnet_policy_is_warned_about_in_the_dry_run() {
    let out = temp_dir("magnet-policy");
    let sim = Sim::start(&["--magnet-policy", "7"]);
    let o = dry_run(&out, &sim, None);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("magnet_policy 7") && err.contains("may drop"),
        "no warning: {err}"
    );
    let known = Sim::start(&[]);
    let o = dry_run(&out, &known, None);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("magnet_policy"), "{err}");
}
