//! `rdb-traj plot-replay` end to end: the binary, a CSV in, a PNG or an error out.

use std::process::{Command, Output};

const HEADER: &str = "cycle,t_s,duty_rec_0,duty_rec_1,duty_rec_2,duty_rep_0,duty_rep_1,duty_rep_2,theta_ref_rec_0,theta_ref_rec_1,theta_ref_rec_2,theta_ref_rep_0,theta_ref_rep_1,theta_ref_rep_2";

fn plot_replay(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rdb-traj"))
        .arg("plot-replay")
        .args(args)
        .output()
        .expect("rdb-traj runs")
}

/// Width and height from a PNG's IHDR chunk (bytes 16..24).
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    let be = |b: &[u8]| u32::from_be_bytes(b.try_into().unwrap());
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

/// 2 s at 1 kHz of the same sinusoids, the replay's joint 2 duty scaled
/// from cycle `diverge_at` on.
fn what_if_csv(diverge_at: u64) -> String {
    let mut text = format!("{HEADER}\n");
    for c in 0..2000u64 {
        let t = (c + 1) as f64 * 1e-3;
        let duty = [0.4 * (3.0 * t).sin(), 0.3 * (2.0 * t).cos(), -0.2];
        let theta = [30.0 * t, 10.0 * (t * 4.0).sin(), -15.0];
        let mut rep_duty = duty;
        if c >= diverge_at {
            rep_duty[1] *= 0.6;
        }
        let f = |v: [f64; 3]| format!("{},{},{}", v[0], v[1], v[2]);
        text.push_str(&format!(
            "{c},{t},{},{},{},{}\n",
            f(duty),
            f(rep_duty),
            f(theta),
            f(theta)
        ));
    }
    text
}

#[test]
fn a_divergent_replay_becomes_a_png_with_the_first_difference_named() {
    let dir = kit::dir::temp_dir("plot-replay");
    let csv = dir.join("divergent.csv");
    let png = dir.join("divergent.png");
    std::fs::write(&csv, what_if_csv(700)).unwrap();
    let out = plot_replay(&[
        csv.as_os_str(),
        "--out".as_ref(),
        png.as_os_str(),
        "--title".as_ref(),
        "kp 0.2 what-if".as_ref(),
    ]);
    let bytes = std::fs::read(&png);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("2000 cycles, first difference at cycle 700, t = 0.701 s"),
        "{stdout}"
    );
    assert_eq!(png_size(&bytes.unwrap()), (1500, 1100));
}

#[test]
fn without_out_the_png_goes_beside_the_csv() {
    let dir = kit::dir::temp_dir("plot-replay");
    let csv = dir.join("beside.csv");
    let png = csv.with_extension("png");
    std::fs::write(&csv, what_if_csv(u64::MAX)).unwrap();
    let out = plot_replay(&[csv.as_os_str()]);
    let bytes = std::fs::read(&png);
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stdout).contains("no difference"));
    assert_eq!(png_size(&bytes.unwrap()), (1500, 1100));
}

/// Runs plot-replay on `text` and returns its stderr, asserting exit code 2,
/// that the CSV is named, and that no PNG was written.
fn refused(name: &str, text: &str) -> String {
    let dir = kit::dir::temp_dir("plot-replay");
    let csv = dir.join(name);
    let png = csv.with_extension("png");
    std::fs::write(&csv, text).unwrap();
    let out = plot_replay(&[csv.as_os_str(), "--out".as_ref(), png.as_os_str()]);
    let wrote = png.exists();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(&*csv.to_string_lossy()), "{stderr}");
    assert!(!wrote, "a PNG was written for a bad CSV");
    stderr
}

#[test]
fn a_missing_column_is_refused_and_named() {
    let text = what_if_csv(5).replace(",theta_ref_rep_2", "");
    let stderr = refused("missing.csv", &text);
    assert!(
        stderr.contains("missing column `theta_ref_rep_2`"),
        "{stderr}"
    );
}

#[test]
fn an_empty_csv_is_refused_as_empty() {
    let stderr = refused("empty.csv", "");
    assert!(stderr.contains("empty file"), "{stderr}");
}

#[test]
fn a_field_that_is_not_a_number_is_refused_with_its_line() {
    let text = what_if_csv(5).replacen("\n3,", "\nthree,", 1);
    let stderr = refused("nan.csv", &text);
    assert!(
        stderr.contains("not a number at line 5, column `cycle`: \"three\""),
        "{stderr}"
    );
}

#[test]
fn a_csv_that_does_not_exist_is_refused_and_named() {
    let dir = kit::dir::temp_dir("plot-replay");
    let csv = dir.join("absent.csv");
    let out = plot_replay(&[csv.as_os_str()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(&*csv.to_string_lossy()), "{stderr}");
}
