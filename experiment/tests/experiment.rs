//! `rdbd experiment` end to end on a reduced grid (2 and 8 mm × 20 and
//! 30 °/s and the flipping gait, two runs each): the tables, plots, index
//! and experiment.json are written, and every number in them is the run
//! reports' (issue 10), in its own row and column: Table 2's still frames
//! recomputed from the frames each report keeps.

use std::path::{Path, PathBuf};
use std::process::Command;

/// rdb-traj, where `rdbd experiment` looks for its plotter.
fn plotter() -> PathBuf {
    kit::process::bin("rdb-traj")
}

/// A CSV file as rows of (column name → value), read by the csv crate
/// (every row with the header's number of fields).
fn csv(file: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let mut reader =
        ::csv::Reader::from_path(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let header = reader.headers().expect("a header").clone();
    reader
        .records()
        .map(|r| {
            let r = r.unwrap_or_else(|e| panic!("{}: {e}", file.display()));
            header
                .iter()
                .map(String::from)
                .zip(r.iter().map(String::from))
                .collect()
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

/// A rolling cell of the reduced grid and its runs' reports.
struct RollingCell<'a> {
    l: f64,
    r: f64,
    reports: Vec<&'a serde_json::Value>,
}

impl RollingCell<'_> {
    fn name(&self) -> String {
        format!("{}mm_{}dps", self.l, self.r)
    }
    fn values(&self, path: &[&str]) -> Vec<f64> {
        self.reports
            .iter()
            .map(|r| path.iter().fold(*r, |v, k| &v[*k]).as_f64().unwrap())
            .collect()
    }
    fn successes(&self) -> usize {
        self.reports.iter().filter(|r| r["success"] == true).count()
    }
    /// Table 2: the median of the successful runs' still-frame RMS (of all
    /// runs when none succeeded); of two values, their mean.
    fn still(&self) -> f64 {
        let ok: Vec<&serde_json::Value> = self
            .reports
            .iter()
            .copied()
            .filter(|r| r["success"] == true)
            .collect();
        let over = RollingCell {
            l: self.l,
            r: self.r,
            reports: if ok.is_empty() {
                self.reports.clone()
            } else {
                ok
            },
        };
        mean(&over.values(&["still_frames", "error_rms_deg"]))
    }
    fn per_cycle(&self) -> f64 {
        mean(&self.values(&["rolling_angle_error_rms_deg"]))
    }
    fn motors(&self) -> f64 {
        mean(&self.values(&["playback_energy", "motor_j_per_m"]))
    }
    fn total(&self) -> f64 {
        mean(&self.values(&["playback_energy", "total_j_per_m"]))
    }
    fn speed(&self) -> f64 {
        mean(&self.values(&["average_speed_m_s"]))
    }
}

/// Four rolling cells (2 and 8 mm × 20 and 30 °/s: every cell differs from
/// another in L_max, in rate, or in both, so a row or column swapped shows)
/// and the flipping gait, two runs each.
#[test]
fn a_reduced_grid_writes_tables_plots_and_an_index_that_agree_with_the_reports() {
    plotter();
    let dir = kit::dir::temp_dir("experiment");
    let out = Command::new(kit::process::bin("rdbd"))
        .args([
            "experiment",
            "--grid",
            "paper",
            "--lengths",
            "8,2",
            "--rates",
            "30,20",
        ])
        .args(["--gaits", "flip", "--runs", "2", "--seed", "3", "--out"])
        .arg(dir.path())
        .output()
        .expect("rdbd runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("rdbd experiment: 10 runs"), "{stdout}");
    assert!(stdout.contains("scorecard against the paper"), "{stdout}");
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
    for f in experiment::files::PLOTS {
        assert!(is_png(&dir.join(f)), "{f} is not a PNG");
    }

    // The index: one row per run, naming its cell, seed and report.
    let index = csv(&dir.join("index.csv"));
    let keys: Vec<&str> = index.iter().map(|r| r["key"].as_str()).collect();
    assert_eq!(
        keys,
        [
            "2mm_20dps-run1",
            "2mm_20dps-run2",
            "2mm_30dps-run1",
            "2mm_30dps-run2",
            "8mm_20dps-run1",
            "8mm_20dps-run2",
            "8mm_30dps-run1",
            "8mm_30dps-run2",
            "flip-run1",
            "flip-run2"
        ]
    );
    let mut reports = Vec::new();
    for row in &index {
        let file = dir.join(&row["report"]);
        let text =
            std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let r: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(r["trajectory"], row["cell"].as_str());
        assert_eq!(r["run_id"].as_u64().unwrap().to_string(), row["seed"]);
        assert_eq!(r["end"], row["end"].as_str());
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
            // φ_ref at 30°, 60°, … 360° (12 a revolution; the last at the
            // end of playback, one 1 ms step short), error true φ − φ_ref.
            let frames = r["still_frames"]["frames"].as_array().expect("frames");
            assert_eq!(frames.len(), 12, "{frames:?}");
            let mut sq = 0.0;
            for (k, fr) in frames.iter().enumerate() {
                assert_eq!(fr["frame"].as_u64(), Some(k as u64 + 1));
                let at = 30.0 * (k + 1) as f64;
                let phi_ref = fr["phi_ref_deg"].as_f64().unwrap();
                assert!(phi_ref >= at - 0.1 && phi_ref < at + 1.0, "{fr}");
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
    let cells: Vec<RollingCell> = [(2.0, 20.0), (2.0, 30.0), (8.0, 20.0), (8.0, 30.0)]
        .iter()
        .enumerate()
        .map(|(i, &(l, r))| RollingCell {
            l,
            r,
            reports: reports[2 * i..2 * i + 2].iter().collect(),
        })
        .collect();
    let flips: Vec<&serde_json::Value> = reports[8..].iter().collect();
    let f = |rs: &[&serde_json::Value], path: &[&str]| -> Vec<f64> {
        rs.iter()
            .map(|r| path.iter().fold(*r, |v, k| &v[*k]).as_f64().unwrap())
            .collect()
    };

    // Tables 2-4, cell by cell: a row per rate (30 first), a column per
    // L_max, each with the paper's value of that cell beside it.
    let (t2, t3, t4) = (
        csv(&dir.join("table2.csv")),
        csv(&dir.join("table3.csv")),
        csv(&dir.join("table4.csv")),
    );
    for t in [&t2, &t3, &t4] {
        let rates: Vec<&str> = t.iter().map(|row| row["rate_dps"].as_str()).collect();
        assert_eq!(rates, ["30", "20"]);
    }
    let md = std::fs::read_to_string(dir.join("tables.md")).unwrap();
    for c in &cells {
        let row = usize::from(c.r == 20.0);
        let l = format!("{}mm", c.l);
        let p = experiment::paper::rolling_values(c.l, c.r).expect("a paper cell");
        let name = c.name();
        assert!(close(num(&t2[row][&l]), c.still()), "{name}: {t2:?}");
        assert!(close(
            num(&t2[row][&format!("{l}_per_cycle")]),
            c.per_cycle()
        ));
        assert_eq!(num(&t2[row][&format!("{l}_paper")]), p.rms_deg, "{name}");
        assert_eq!(t3[row][&l], c.successes().to_string(), "{name}");
        assert_eq!(t3[row][&format!("{l}_runs")], "2");
        assert_eq!(t3[row][&format!("{l}_paper")], p.successes.to_string());
        assert!(close(num(&t4[row][&l]), c.motors()), "{name}: {t4:?}");
        assert_eq!(num(&t4[row][&format!("{l}_paper")]), p.motor_j_per_m);
    }
    // The markdown shows the same cells, the 2 mm column before the 8 mm.
    let md_row = |r: f64, cell: &dyn Fn(&RollingCell) -> String| {
        let mut line = format!("| {r} |");
        for c in cells.iter().filter(|c| c.r == r) {
            line.push_str(&format!(" {} |", cell(c)));
        }
        line
    };
    let p = |c: &RollingCell| experiment::paper::rolling_values(c.l, c.r).unwrap();
    for r in [30.0, 20.0] {
        let t2_row = md_row(r, &|c| {
            format!(
                "{:.0} ({:.0}) / {:.0}",
                c.still(),
                p(c).rms_deg,
                c.per_cycle()
            )
        });
        let t3_row = md_row(r, &|c| {
            format!("{}/2 ({}/5)", c.successes(), p(c).successes)
        });
        let t4_row = md_row(r, &|c| {
            format!("{:.0} ({:.0})", c.motors(), p(c).motor_j_per_m)
        });
        for line in [t2_row, t3_row, t4_row] {
            assert!(md.contains(&line), "{line} not in\n{md}");
        }
    }
    assert!(md.contains("12 still frames per revolution"), "{md}");
    assert!(md.contains("## Scorecard against the paper"), "{md}");
    assert!(md.contains("base seed 3"), "{md}");
    assert!(!md.contains("Left out"), "every run completed: {md}");

    // Table 5: flipping from the flip runs; the rolling columns picked as
    // the paper did, among the cells that rolled in both runs (all cells if
    // none did), each with that cell's numbers.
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
    let rolled: Vec<&RollingCell> = cells.iter().filter(|c| c.successes() == 2).collect();
    let pool = if rolled.is_empty() {
        cells.iter().collect()
    } else {
        rolled
    };
    let least = |key: &dyn Fn(&RollingCell) -> (f64, f64)| {
        pool.iter()
            .min_by(|a, b| {
                let (a, b) = (key(a), key(b));
                a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1))
            })
            .unwrap()
            .name()
    };
    let efficient = least(&|c| (c.total(), 0.0));
    let fast = least(&|c| (-(c.speed() * 1000.0).round(), c.total()));
    let tracking = least(&|c| (c.still(), 0.0));
    for (id, picked) in [
        ("efficient_rolling", efficient),
        ("fast_rolling", fast),
        ("best_tracking_rolling", tracking),
    ] {
        assert_eq!(row("cell")[id], picked, "{id}: {t5:?}");
        let c = cells.iter().find(|c| c.name() == picked).unwrap();
        assert!(close(num(&row("total_j_per_m")[id]), c.total()), "{id}");
        assert!(close(num(&row("motors_j_per_m")[id]), c.motors()), "{id}");
        assert!(close(num(&row("speed_m_s")[id]), c.speed()), "{id}");
    }

    // experiment.json: the grid, every run's outcome (as the index and the
    // reports say) and the scorecard the command printed.
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("experiment.json")).unwrap())
            .unwrap();
    assert_eq!(doc["grid"]["lengths_mm"], serde_json::json!([8.0, 2.0]));
    assert_eq!(doc["grid"]["rates_dps"], serde_json::json!([30.0, 20.0]));
    assert_eq!(doc["grid"]["gaits"], serde_json::json!(["flip"]));
    assert_eq!(doc["grid"]["seed"], 3);
    assert_eq!(doc["energy_window"], "playback");
    let runs = doc["runs"].as_array().unwrap();
    assert_eq!(runs.len(), index.len());
    for ((run, row), report) in runs.iter().zip(&index).zip(&reports) {
        assert_eq!(run["key"], row["key"].as_str());
        assert_eq!(run["report"], row["report"].as_str());
        assert_eq!(run["seed"], report["run_id"]);
        assert_eq!(run["success"], report["success"]);
        assert_eq!(run["end"], report["end"]);
        assert_eq!(
            run["total_j_per_m"],
            report["playback_energy"]["total_j_per_m"]
        );
    }
    let card = doc["scorecard"].as_array().unwrap();
    let met = card.iter().filter(|t| t["met"] == true).count();
    let judged = card.iter().filter(|t| !t["met"].is_null()).count();
    let mut tally = format!("  {met} of {} targets met", card.len());
    if judged < card.len() {
        tally.push_str(&format!(", {} not judged", card.len() - judged));
    }
    assert!(
        stdout.lines().any(|l| l.starts_with(&tally)),
        "{tally:?} not in\n{stdout}"
    );
    assert!(md.contains(&tally), "{tally:?} not in\n{md}");

    // Fig. 6's series: every rolling run, none of the gait.
    let angles = csv(&dir.join("rolling_angle.csv"));
    let series: std::collections::BTreeSet<(String, String, String)> = angles
        .iter()
        .map(|r| {
            (
                r["l_max_mm"].clone(),
                r["rate_dps"].clone(),
                r["run"].clone(),
            )
        })
        .collect();
    assert_eq!(series.len(), 8, "{series:?}");
    for c in &cells {
        let of_cell = |r: &&std::collections::HashMap<String, String>| {
            r["l_max_mm"] == c.l.to_string() && r["rate_dps"] == c.r.to_string()
        };
        let max = angles
            .iter()
            .filter(of_cell)
            .map(|r| num(&r["phi_deg"]))
            .fold(f64::MIN, f64::max);
        let report_max = c
            .values(&["max_rolling_angle_deg"])
            .into_iter()
            .fold(f64::MIN, f64::max);
        // rolling_angle.csv prints phi to 0.001 degree: rounding may lift
        // a sample by up to half of that above the report's unrounded max.
        assert!(
            max <= report_max + 0.0005 + 1e-9 && max > report_max - 30.0,
            "{}: {max} vs {report_max}",
            c.name()
        );
    }

    // Another grid into the same directory leaves nothing of the first.
    let out = Command::new(kit::process::bin("rdbd"))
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
        .arg(dir.path())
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
}

#[test]
fn a_bad_selection_is_refused_naming_the_flag() {
    let dir = kit::dir::temp_dir("experiment-bad");
    let run = |args: &[&str]| {
        let out = Command::new(kit::process::bin("rdbd"))
            .arg("experiment")
            .args(args)
            .arg("--out")
            .arg(dir.path())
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
    let (code, err) = run(&["--seed", "-1"]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("invalid value '-1' for '--seed <SEED>'"),
        "{err}"
    );
    for runs in ["0", "101", "-3"] {
        let (code, err) = run(&["--runs", runs]);
        assert_eq!(code, Some(2));
        assert!(
            err.contains(&format!(
                "'{runs}' for '--runs <N>': {runs} is not in 1..=100"
            )),
            "{err}"
        );
    }
    let (code, err) = run(&["--rates", "0.001", "--gaits", "none"]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("--rates 0.001: must be within [1, 90] °/s"),
        "{err}"
    );
    // --out is named as --out (not rdbd's --out-dir).
    let file = dir.join("not-a-directory");
    std::fs::write(&file, "").unwrap();
    let out = Command::new(kit::process::bin("rdbd"))
        .args(["experiment", "--out"])
        .arg(&file)
        .output()
        .expect("rdbd runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        err.contains(&format!("--out {}: is not a directory", file.display())),
        "{err}"
    );
    assert!(!err.contains("--out-dir"), "{err}");
    assert!(!dir.join("tables.md").exists(), "nothing written");
}

/// `rdbd experiment sim-sweep` (the simulator's calibration tool) is a
/// front end of the same module: for the same selection it prints the same
/// cells and scorecard as `rdbd experiment`, and its one-line summary is
/// rdbd's.
#[test]
fn sim_sweep_prints_what_rdbd_experiment_prints() {
    let rdbd = kit::process::bin("rdbd");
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
    let dir = kit::dir::temp_dir("experiment-sweep");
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
    let theirs = run(&rdbd, &["experiment", "sim-sweep"]);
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
    assert_eq!(block(&theirs), b, "sim-sweep:\n{theirs}\nrdbd:\n{ours}");
    let pinned = format!(
        "pinned (experiment/tests/paper_outcomes.rs, seed {}): ",
        experiment::sweep::PINNED_SEED
    );
    assert!(theirs.contains(&pinned), "{theirs}");

    let summary = run(&rdbd, &["experiment", "sim-sweep", "--summary"]);
    let line = b
        .lines()
        .find_map(|l| l.trim().strip_prefix("in one line: "))
        .unwrap()
        .to_string();
    assert!(
        summary.starts_with(&format!(" | {line} | ")),
        "{summary} vs {line}"
    );
    // The shipped parameters keep experiment/tests/paper_outcomes.rs's runs.
    assert!(summary.trim_end().ends_with("pinned ok"), "{summary}");
}

/// Regression: the paper objective's 4 mm paths bend joint 3 to its limit,
/// and the simulator's switch over the feet made energy with the joints
/// that far off nominal: at base seed 3 every 4 mm run at 20 and 30 °/s
/// "rolled" 9 000-10¹¹ degrees (the robot spun up revolution after
/// revolution). A path played once cannot roll the robot twice round.
#[test]
fn the_paper_objectives_paths_roll_no_robot_twice_round() {
    let out = Command::new(kit::process::bin("rdbd"))
        .args(["experiment", "sim-sweep", "--objective", "paper"])
        .args(["--lengths", "4", "--rates", "20,30", "--gaits", "none"])
        .args(["--runs", "5", "--seed", "3"])
        .output()
        .expect("rdbd runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut runs = 0;
    for cell in ["4mm_20dps", "4mm_30dps"] {
        let line = text
            .lines()
            .find_map(|l| l.trim().strip_prefix(&format!("{cell}: ")))
            .unwrap_or_else(|| panic!("no max φ − φ0 line for {cell}:\n{text}"));
        for max in line.split(' ').map(num) {
            assert!((-360.0..720.0).contains(&max), "{cell}: {max}° in\n{text}");
            runs += 1;
        }
    }
    assert_eq!(runs, 10, "{text}");
}

/// `rdbd experiment sim-sweep`'s flags are clap's: a bad one is refused
/// with the flag named (exit 2), before anything runs, and the mode stays
/// out of `rdbd experiment --help`; `--trace` prints one run's series at
/// the interval asked for.
#[test]
fn sim_sweep_refuses_bad_flags_by_name_and_traces_one_run() {
    let sweep = |args: &[&str]| {
        Command::new(kit::process::bin("rdbd"))
            .args(["experiment", "sim-sweep"])
            .args(args)
            .output()
            .expect("rdbd runs")
    };
    for (args, says) in [
        (&["--seeds", "0"][..], "invalid value '0' for '--seeds <N>'"),
        (
            &["--trace", "8mm_30dps", "--every", "0"],
            "invalid value '0' for '--every <MS>'",
        ),
        (&["--kp", "strong"], "invalid value 'strong' for '--kp"),
        // The gain is checked against the configuration's bounds, as rdbd's is.
        (&["--kp", "-1"], "--kp -1: must be within [0, 1]"),
        (&["--kp", "NaN"], "--kp NaN: must be within [0, 1]"),
        (
            &["--trace", "flip", "--every", "-5"],
            "invalid value '-5' for '--every <MS>'",
        ),
        (&["--run", "2"], "--trace <CELL>"),
        (&["--summary", "--trace", "flip"], "cannot be used with"),
        (&["--no-gaits", "--gaits", "flip"], "cannot be used with"),
        (&["--sets", "x"], "unexpected argument '--sets'"),
        (
            &["--summary", "--set", "rolling.no_such_key=1"],
            "no key no_such_key in [rolling]",
        ),
        (
            &["--only", "9mm_10dps", "--runs", "1"],
            "--only 9mm_10dps: not a cell of the selected grid",
        ),
        // A gain at which the servo cannot follow 6 mm at 30 °/s's path
        // refuses a selection that plays it, naming the cell.
        (
            &["--kp", "0.2", "--only", "6mm_30dps", "--runs", "1"],
            "cell 6mm_30dps of the grid: sample",
        ),
    ] {
        let out = sweep(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}: nothing ran");
    }
    // ... and only such a selection: before, --only 8mm_10dps was refused
    // for 6 mm at 30 °/s's path too, every cell of the grid being checked.
    let out = sweep(&[
        "--kp",
        "0.2",
        "--only",
        "8mm_10dps",
        "--runs",
        "1",
        "--summary",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("| T3 0/1 |") || text.contains("| T3 1/1 |"),
        "{text}"
    );
    assert!(
        text.contains("30:---- 20:---- 10:---"),
        "one cell run: {text}"
    );
    let help = Command::new(kit::process::bin("rdbd"))
        .args(["experiment", "--help"])
        .output()
        .unwrap();
    assert!(help.status.success());
    assert!(!String::from_utf8_lossy(&help.stdout).contains("sim-sweep"));

    let out = sweep(&["--trace", "8mm_30dps", "--every", "500"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    let mut lines = text.lines();
    let head = lines.next().unwrap();
    assert!(
        head.starts_with("# 8mm_30dps, seed ") && head.contains("(run 1 under base seed 1)"),
        "{head}"
    );
    assert!(lines.next().unwrap().starts_with("t_s mode phi_ref"));
    let times: Vec<f64> = lines.map(|l| num(l.split(' ').next().unwrap())).collect();
    assert!(times.len() > 10, "{text}");
    assert!(
        times.windows(2).all(|w| close(w[1] - w[0], 0.5)),
        "every 500 ms: {times:?}"
    );
}
