//! `rdbd fit --paper` as a user runs it, on a tiny grid (one cell, one run
//! per seed, two parameters, three evaluations): the report's loss, its
//! held-out seeds and the sim.toml it writes follow what the fit did; bad
//! flags are refused by name before anything runs.

mod support;

use kit::dir::temp_dir;
use sim::SimParams;
use support::{fit, text};

/// The two numbers after `before` and `after` in the loss line.
fn losses(report: &str) -> (f64, f64) {
    let line = report
        .lines()
        .find(|l| l.contains("surrogate loss on the training seeds"))
        .unwrap_or_else(|| panic!("no loss line: {report}"));
    let rest = line.split(": ").nth(1).unwrap();
    let before: f64 = rest.split_whitespace().next().unwrap().parse().unwrap();
    let after_part = rest.split("before, ").nth(1).unwrap();
    let after: f64 = after_part
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    (before, after)
}

const KEYS: &str = "motor.gear_coulomb_nm,rolling.viscous_nm_s";

#[test]
fn a_tiny_paper_fit_reports_held_out_seeds_and_writes_what_it_found() {
    let dir = temp_dir("fit-paper");
    let out = dir.join("fitted-sim.toml");
    let args = [
        "--paper",
        "--lengths",
        "8",
        "--rates",
        "30",
        "--gaits",
        "none",
        "--runs",
        "1",
        "--params",
        KEYS,
        "--evaluations",
        "3",
        "--train-seeds",
        "1",
        "--test-seeds",
        "3,4",
        "--out",
        out.to_str().unwrap(),
    ];
    let o = fit(&args, &dir.join("cache"));
    let shown = text(&o);
    assert!(o.status.success(), "{shown}");
    let report = String::from_utf8_lossy(&o.stdout).to_string();

    // The best evaluated point is kept: never worse than the start.
    let (before, after) = losses(&report);
    assert!(before.is_finite() && after <= before, "{report}");
    assert!(report.contains("3 evaluations"), "{report}");

    // The scorecard on exactly the held-out seeds, before and after, never
    // on the training one.
    let seeds: Vec<&str> = report
        .lines()
        .filter_map(|l| l.strip_prefix("held-out base seed "))
        .map(|l| l.trim_end_matches(':'))
        .collect();
    assert_eq!(seeds, ["3", "4"], "{report}");
    for when in ["  before  ", "  after   "] {
        let lines: Vec<&str> = report.lines().filter(|l| l.starts_with(when)).collect();
        assert_eq!(lines.len(), 2, "{when}: {report}");
        for l in lines {
            assert!(l.contains("of 6 targets met"), "{l}");
            assert!(l.contains("in one line: T3 "), "{l}");
        }
    }
    assert!(
        report.contains("summary over the 2 held-out base seeds"),
        "{report}"
    );
    for target in ["Table 3 majority success", "Table 5 walking gaits"] {
        assert!(report.contains(target), "{target}: {report}");
    }

    // The sim.toml: the command in its header, the printed values in it,
    // every other parameter the shipped one.
    let written = std::fs::read_to_string(&out).unwrap();
    let header: String = written.lines().take(2).collect::<Vec<_>>().join("\n");
    assert!(header.starts_with("# Fitted to the paper's Tables 2-4 by `rdbd fit --paper`"));
    assert!(
        header.contains(&format!("fit {}", args.join(" "))),
        "{header}"
    );
    let fitted = SimParams::from_toml_str(&written).unwrap_or_else(|e| panic!("{e}: {written}"));
    let shipped = SimParams::default();
    let printed = |key: &str| -> f64 {
        let line = report
            .lines()
            .find(|l| l.trim_start().starts_with(key))
            .unwrap_or_else(|| panic!("no line for {key}: {report}"));
        line.split_whitespace().nth(2).unwrap().parse().unwrap()
    };
    assert_eq!(
        fitted.motor.gear_coulomb_nm,
        printed("motor.gear_coulomb_nm")
    );
    assert_eq!(fitted.rolling.viscous_nm_s, printed("rolling.viscous_nm_s"));
    let mut back = fitted;
    back.motor.gear_coulomb_nm = shipped.motor.gear_coulomb_nm;
    back.rolling.viscous_nm_s = shipped.rolling.viscous_nm_s;
    assert_eq!(back, shipped);
}

#[test]
fn bad_paper_flags_are_refused_by_name_before_any_run() {
    let dir = temp_dir("fit-paper-bad");
    let cache = dir.join("cache");
    let refused = |args: &[&str], says: &[&str]| {
        let o = fit(args, &cache);
        let shown = text(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {shown}");
        for s in says {
            assert!(shown.contains(s), "{args:?} should say {s:?}: {shown}");
        }
        assert!(!shown.contains("evaluation 1/"), "{args:?} ran: {shown}");
    };
    refused(
        &["--paper", "--train-seeds", "1,2", "--test-seeds", "2-6"],
        &["--test-seeds and --train-seeds share base seed(s) 2"],
    );
    refused(
        &["--paper", "run.mcap", "other.mcap"],
        &["--paper", "run.mcap, other.mcap"],
    );
    refused(
        &["--paper", "--test-seeds", "5-3"],
        &["--test-seeds", "\"5-3\""],
    );
    // A parameter at 0 cannot move in log space.
    let zero = dir.join("zero-sim.toml");
    let text0 = sim::DEFAULT_SIM_TOML
        .lines()
        .map(|l| {
            if l.starts_with("gear_viscous_nm_s =") {
                "gear_viscous_nm_s = 0.0".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(&zero, text0).unwrap();
    refused(
        &["--paper", "--sim-config", zero.to_str().unwrap()],
        &["motor.gear_viscous_nm_s is 0"],
    );
    // Recording-only flags and --paper-only flags do not mix.
    refused(&["--paper", "--hold-out", "1"], &["--hold-out"]);
    refused(&["--paper", "--restarts", "1"], &["--restarts"]);
    refused(&["run.mcap", "--train-seeds", "1"], &["--paper"]);
    refused(&[], &["no recording given"]);
}
