//! `rdbd experiment` end to end on a reduced grid (two cells, two runs
//! each: 8 mm at 30 °/s and the flipping gait): the tables, plots and index
//! are written, and every number in them is the run reports' (issue 10):
//! Table 2's still frames recomputed from the frames each report keeps.

use std::path::{Path, PathBuf};
use std::process::Command;

/// `target/<profile>/rdb-traj`, beside the rdbd under test, where `rdbd
/// experiment` looks for its plotter: built (same profile) so that it is
/// there and up to date (cargo does nothing when it is).
fn plotter() -> PathBuf {
    let rdbd = PathBuf::from(env!("CARGO_BIN_EXE_rdbd"));
    let dir = rdbd.parent().expect("target/<profile>");
    let mut build = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    build.args(["build", "-p", "rdb-traj-cli", "--bin", "rdb-traj"]);
    if dir.file_name().is_some_and(|n| n == "release") {
        build.arg("--release");
    }
    let status = build.status().expect("cargo runs");
    assert!(status.success(), "building rdb-traj failed");
    let exe = dir.join("rdb-traj");
    assert!(exe.exists(), "{} not built", exe.display());
    exe
}

/// Splits a CSV line, honouring double quotes.
fn fields(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted && chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            '"' => quoted = !quoted,
            ',' if !quoted => out.push(std::mem::take(&mut cur)),
            c => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// A CSV file as rows of (column name → value).
fn csv(file: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let mut lines = text.lines();
    let header = fields(lines.next().expect("a header"));
    lines
        .map(|l| {
            let f = fields(l);
            assert_eq!(f.len(), header.len(), "{}: {l}", file.display());
            header.iter().cloned().zip(f).collect()
        })
        .collect()
}

fn num(s: &str) -> f64 {
    s.parse().unwrap_or_else(|_| panic!("not a number: {s:?}"))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn is_png(file: &Path) -> bool {
    std::fs::read(file).is_ok_and(|b| b.starts_with(b"\x89PNG\r\n\x1a\n"))
}

#[test]
fn a_reduced_grid_writes_tables_plots_and_an_index_that_agree_with_the_reports() {
    plotter();
    let dir = std::env::temp_dir().join(format!("rdbd-experiment-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_rdbd"))
        .args([
            "experiment",
            "--grid",
            "paper",
            "--lengths",
            "8",
            "--rates",
            "30",
        ])
        .args(["--gaits", "flip", "--runs", "2", "--seed", "3", "--out"])
        .arg(&dir)
        .output()
        .expect("rdbd runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("rdbd experiment: 4 runs"), "{stdout}");
    assert!(stdout.contains("scorecard against the paper"), "{stdout}");
    assert!(stdout.contains("targets met"), "{stdout}");
    assert!(!stdout.contains("not drawn"), "{stdout}");

    for f in [
        "tables.md",
        "table2.csv",
        "table3.csv",
        "table4.csv",
        "table5.csv",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    for f in daemon::experiment::files::PLOTS {
        assert!(is_png(&dir.join(f)), "{f} is not a PNG");
    }

    // The index: one row per run, naming its cell, seed and report.
    let index = csv(&dir.join("index.csv"));
    let keys: Vec<&str> = index.iter().map(|r| r["key"].as_str()).collect();
    assert_eq!(
        keys,
        ["8mm_30dps-run1", "8mm_30dps-run2", "flip-run1", "flip-run2"]
    );
    let mut reports = Vec::new();
    for row in &index {
        let file = dir.join(&row["report"]);
        let text =
            std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let r: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(r["trajectory"], row["cell"].as_str());
        assert_eq!(r["run_id"].as_u64().unwrap().to_string(), row["seed"]);
        let playback = &r["playback_energy"];
        assert_eq!(row["energy_window"], "playback");
        for (col, key) in [
            ("motor_j_per_m", "motor_j_per_m"),
            ("magnet_j_per_m", "magnet_j_per_m"),
            ("total_j_per_m", "total_j_per_m"),
        ] {
            assert!(
                close(num(&row[col]), playback[key].as_f64().unwrap()),
                "{} {col}",
                row["key"]
            );
        }
        assert!(close(
            num(&row["speed_m_s"]),
            r["average_speed_m_s"].as_f64().unwrap()
        ));
        if row["kind"] == "rolling" {
            assert_eq!(row["success"], r["success"].as_bool().unwrap().to_string());
            let rms = r["rolling_angle_error_rms_deg"].as_f64().unwrap();
            assert!(close(num(&row["rolling_angle_error_rms_deg"]), rms));
            // The paper's still frames, recomputed from the report's frames:
            // φ_ref at 30°, 60°, … (12 a revolution), error true φ − φ_ref.
            let frames = r["still_frames"]["frames"].as_array().expect("frames");
            assert!((11..=12).contains(&frames.len()), "{} frames", frames.len());
            let mut sq = 0.0;
            for (k, fr) in frames.iter().enumerate() {
                assert_eq!(fr["frame"].as_u64(), Some(k as u64 + 1));
                let at = 30.0 * (k + 1) as f64;
                let phi_ref = fr["phi_ref_deg"].as_f64().unwrap();
                assert!(phi_ref >= at - 1e-6 && phi_ref < at + 1.0, "{fr}");
                sq += (fr["phi_deg"].as_f64().unwrap() - phi_ref).powi(2);
            }
            let still = (sq / frames.len() as f64).sqrt();
            assert!(close(
                r["still_frames"]["error_rms_deg"].as_f64().unwrap(),
                still
            ));
            assert!(close(num(&row["still_frame_error_rms_deg"]), still));
        } else {
            // A gait reports its steps, not Table 3's rolling success.
            assert!(r["success"].is_null(), "{text}");
            assert_eq!(row["success"], "");
            let steps = r["walking"]["steps_completed"].as_u64().unwrap();
            assert_eq!(row["steps_completed"], steps.to_string());
        }
        reports.push(r);
    }
    let rolling: Vec<&serde_json::Value> = reports[..2].iter().collect();
    let flips: Vec<&serde_json::Value> = reports[2..].iter().collect();
    let f = |rs: &[&serde_json::Value], path: &[&str]| -> Vec<f64> {
        rs.iter()
            .map(|r| path.iter().fold(*r, |v, k| &v[*k]).as_f64().unwrap())
            .collect()
    };

    // Table 2: the median of the successful runs' still-frame RMS (of all
    // runs when none succeeded), rdbd's per-cycle RMS (the mean) beside it.
    let t2 = csv(&dir.join("table2.csv"));
    assert_eq!(t2.len(), 1);
    assert_eq!(t2[0]["rate_dps"], "30");
    let ok: Vec<&serde_json::Value> = rolling
        .iter()
        .copied()
        .filter(|r| r["success"] == true)
        .collect();
    let over = if ok.is_empty() { rolling.clone() } else { ok };
    // The median of one or two values is their mean.
    let still = mean(&f(&over, &["still_frames", "error_rms_deg"]));
    assert!(close(num(&t2[0]["8mm"]), still), "{t2:?} vs {still}");
    assert_eq!(t2[0]["8mm_paper"], "36");
    let per_cycle = mean(&f(&rolling, &["rolling_angle_error_rms_deg"]));
    assert!(close(num(&t2[0]["8mm_per_cycle"]), per_cycle));

    // Tables 3-4: Table 3 a count, Table 4 the mean of the runs' reports.
    let t3 = csv(&dir.join("table3.csv"));
    let successes = rolling.iter().filter(|r| r["success"] == true).count();
    assert_eq!(t3[0]["8mm"], successes.to_string());
    assert_eq!(t3[0]["8mm_runs"], "2");
    assert_eq!(t3[0]["8mm_paper"], "5");
    let t4 = csv(&dir.join("table4.csv"));
    let motors = mean(&f(&rolling, &["playback_energy", "motor_j_per_m"]));
    assert!(close(num(&t4[0]["8mm"]), motors));
    assert_eq!(t4[0]["8mm_paper"], "63");

    // Table 5: flipping from the flip runs; every rolling pick is the only cell.
    let t5 = csv(&dir.join("table5.csv"));
    let row = |q: &str| t5.iter().find(|r| r["quantity"] == q).unwrap();
    assert_eq!(row("cell")["flipping"], "flip");
    assert_eq!(row("cell")["efficient_rolling_paper"], "2mm_30dps");
    let flip_total = mean(&f(&flips, &["playback_energy", "total_j_per_m"]));
    assert!(close(num(&row("total_j_per_m")["flipping"]), flip_total));
    assert_eq!(row("total_j_per_m")["flipping_paper"], "149");
    let flip_speed = mean(&f(&flips, &["average_speed_m_s"]));
    assert!(close(num(&row("speed_m_s")["flipping"]), flip_speed));
    assert_eq!(row("cell")["inchworm"], "", "not run");
    let picked = row("cell")["best_tracking_rolling"].clone();
    if successes == 2 {
        assert_eq!(picked, "8mm_30dps");
    }

    // The markdown shows the same cells beside the paper's.
    let md = std::fs::read_to_string(dir.join("tables.md")).unwrap();
    assert!(
        md.contains(&format!("| 30 | {successes}/2 (5/5) |")),
        "{md}"
    );
    assert!(md.contains(&format!("| 30 | {:.0} (63) |", motors)), "{md}");
    assert!(
        md.contains(&format!("| 30 | {still:.0} (36) / {per_cycle:.0} |")),
        "{md}"
    );
    assert!(md.contains("12 still frames per revolution"), "{md}");
    assert!(md.contains("## Scorecard against the paper"), "{md}");
    assert!(md.contains("base seed 3"), "{md}");

    // Fig. 6's series: both rolling runs, none of the gait.
    let angles = csv(&dir.join("rolling_angle.csv"));
    let runs: std::collections::BTreeSet<&str> = angles.iter().map(|r| r["run"].as_str()).collect();
    assert_eq!(runs.into_iter().collect::<Vec<_>>(), ["1", "2"]);
    assert!(angles
        .iter()
        .all(|r| r["l_max_mm"] == "8" && r["rate_dps"] == "30"));
    let max = angles
        .iter()
        .map(|r| num(&r["phi_deg"]))
        .fold(f64::MIN, f64::max);
    let report_max = f(&rolling, &["max_rolling_angle_deg"])
        .into_iter()
        .fold(f64::MIN, f64::max);
    assert!(
        max <= report_max + 1e-6 && max > report_max - 30.0,
        "{max} vs {report_max}"
    );

    // Another grid into the same directory leaves nothing of the first.
    let out = Command::new(env!("CARGO_BIN_EXE_rdbd"))
        .args([
            "experiment",
            "--lengths",
            "none",
            "--gaits",
            "flip",
            "--runs",
            "1",
            "--out",
        ])
        .arg(&dir)
        .output()
        .expect("rdbd runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(csv(&dir.join("index.csv")).len(), 1);
    let reports: Vec<_> = std::fs::read_dir(dir.join("runs"))
        .unwrap()
        .flatten()
        .collect();
    assert_eq!(reports.len(), 1, "{reports:?}");
    assert!(!dir.join("paths/path_8mm.csv").exists());
    assert!(
        !dir.join("fig6_rolling_angle.png").exists(),
        "no rolling run, no Fig. 6"
    );
    assert!(!dir.join("fig4_paths.png").exists());
    assert!(is_png(&dir.join("table5_energy.png")));

    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bad_selection_is_refused_naming_the_flag() {
    let dir = std::env::temp_dir().join(format!("rdbd-experiment-bad-{}", std::process::id()));
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_rdbd"))
            .arg("experiment")
            .args(args)
            .arg("--out")
            .arg(&dir)
            .output()
            .expect("rdbd runs");
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, err) = run(&["--lengths", "8,x"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--lengths \"x\": not a number"), "{err}");
    let (code, err) = run(&["--gaits", "walk"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--gaits \"walk\": not a gait"), "{err}");
    let (code, err) = run(&["--lengths", "none", "--gaits", "none"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("nothing to run"), "{err}");
    let (code, err) = run(&["--lengths", "8", "--rates", "90", "--gaits", "none"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("cell 8mm_90dps of the grid: "), "{err}");
    assert!(
        err.contains("leave it out of --lengths, --rates or --gaits"),
        "{err}"
    );
    let (code, err) = run(&["--grid", "mine"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("mine"), "{err}");
    assert!(!dir.join("tables.md").exists(), "nothing written");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `examples/paper_grid.rs` (the simulator's calibration tool) is a front
/// end of the same module: for the same selection it prints the same cells
/// and scorecard as `rdbd experiment`, and its one-line summary is rdbd's.
#[test]
fn paper_grid_prints_what_rdbd_experiment_prints() {
    let rdbd = PathBuf::from(env!("CARGO_BIN_EXE_rdbd"));
    let target = rdbd.parent().expect("target/<profile>");
    let mut build = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    build.args(["build", "-p", "rdbd", "--example", "paper_grid"]);
    if target.file_name().is_some_and(|n| n == "release") {
        build.arg("--release");
    }
    assert!(build.status().expect("cargo runs").success());
    let paper_grid = target.join("examples").join("paper_grid");
    let selection = [
        "--lengths",
        "2,8",
        "--rates",
        "10",
        "--gaits",
        "none",
        "--runs",
        "2",
        "--seed",
        "4",
    ];
    let dir = std::env::temp_dir().join(format!("rdbd-experiment-pg-{}", std::process::id()));
    let run = |exe: &Path, extra: &[&str]| {
        let out = Command::new(exe)
            .args(extra)
            .args(selection)
            .output()
            .expect("runs");
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            out.status.success(),
            "{text}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        text
    };
    let ours = run(
        &rdbd,
        &["experiment", "--no-plots", "--out", dir.to_str().unwrap()],
    );
    let theirs = run(&paper_grid, &[]);
    // From the cells to the one-line scorecard (the file lines are rdbd's own).
    let block = |text: &str| -> String {
        text.lines()
            .skip_while(|l| !l.starts_with("rdbd experiment: "))
            .skip(1)
            .take_while(|l| !l.starts_with("  tables ") && !l.starts_with("pinned "))
            .collect::<Vec<_>>()
            .join("\n")
    };
    let b = block(&ours);
    assert!(b.contains("2mm_10dps    rolled"), "{ours}");
    assert!(b.contains("in one line: T3 "), "{ours}");
    assert_eq!(block(&theirs), b, "paper_grid:\n{theirs}\nrdbd:\n{ours}");
    assert!(theirs.contains("pinned (daemon/tests/paper_outcomes.rs, seed 1): "));

    let summary = run(&paper_grid, &["--summary"]);
    let line = b
        .lines()
        .find_map(|l| l.trim().strip_prefix("in one line: "))
        .unwrap()
        .to_string();
    assert!(
        summary.starts_with(&format!(" | {line} | ")),
        "{summary} vs {line}"
    );
    assert!(
        summary.trim_end().ends_with("pinned ok") || summary.trim_end().ends_with("pinned FAIL"),
        "{summary}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
