//! `rdbd fit` as a user runs it, on a real recording: rdbd --loopback on a
//! simulator whose drive and carpet differ from the shipped ones (two
//! parameters moved 30 %), recorded by the real rdb-log, fitted from the
//! shipped parameters (the fit is not told the moved values) and written as
//! a sim.toml that `--sim-config` takes.

mod support;

use kit::dir::temp_dir;
use sim::SimParams;
use std::ffi::OsStr;
use std::process::{Command, Stdio};
use std::time::Duration;
use support::{fit, text};

const LIMIT: Duration = Duration::from_secs(60);

/// The two moved parameters and the factor each was moved by.
const MOVED: [(&str, &str, f64); 2] = [
    ("motor", "gear_coulomb_nm", 1.3),
    ("rolling", "viscous_nm_s", 0.7),
];

/// The shipped sim.toml with [`MOVED`]'s values moved, its layout kept.
fn moved_sim_toml() -> (String, [f64; 2]) {
    let mut text = String::new();
    let mut table = "";
    let mut values = [0.0; 2];
    for line in sim::DEFAULT_SIM_TOML.lines() {
        if let Some(t) = line.strip_prefix('[') {
            table = t.trim_end_matches(']');
        }
        let moved = MOVED
            .iter()
            .enumerate()
            .find(|(_, (t, k, _))| *t == table && line.starts_with(&format!("{k} =")));
        match moved {
            Some((i, (_, key, factor))) => {
                let shipped: f64 = line.split('=').nth(1).unwrap().trim().parse().unwrap();
                values[i] = shipped * factor;
                text += &format!("{key} = {:e}\n", values[i]);
            }
            None => text += &format!("{line}\n"),
        }
    }
    (text, values)
}

/// `seconds` of 8mm_30dps on the simulator with [`MOVED`]'s values, recorded
/// by rdb-log into `dir`: the file, the moved sim.toml's text and the moved
/// values.
fn record_moved(dir: &kit::dir::TestDir, seconds: &str) -> (std::path::PathBuf, String, [f64; 2]) {
    let (moved, truth) = moved_sim_toml();
    let moved_file = dir.join("moved-sim.toml");
    std::fs::write(&moved_file, &moved).unwrap();
    let file = support::record(
        dir.path(),
        "8mm_30dps",
        &[
            "--sim-config".as_ref(),
            moved_file.as_os_str(),
            "--duration".as_ref(),
            seconds.as_ref(),
        ],
        LIMIT,
    );
    (file, moved, truth)
}

#[test]
fn two_moved_parameters_are_recovered_from_a_recording_and_called_identifiable() {
    let dir = temp_dir("fit-recovery");
    // Eight seconds of a run on the moved simulator, recorded by rdb-log. In
    // three (the first 90° of ψ) the robot has rolled too little to tell
    // the drive's friction from the carpet's: their correlation sat at the
    // 0.95 limit, and as the recordings differ a little from run to run the
    // test failed in about one run of four. In six (to ψ = 180°, the rim
    // up to joint 2) the joint crossings' decrement of
    // docs/simulator.md's step 19 leaves the fit's first start in a local
    // minimum (the next test); eight take it over the crossing and back to
    // the truth.
    let (file, moved, truth) = record_moved(&dir, "8");
    let shipped = SimParams::default();
    assert_eq!(
        SimParams::from_toml_str(&moved)
            .unwrap()
            .motor
            .gear_coulomb_nm,
        truth[0]
    );
    assert_ne!(truth[0], shipped.motor.gear_coulomb_nm);

    // Fitted from the shipped parameters: the recording's own simulator
    // document is not what the fit starts from.
    let out = dir.join("fitted-sim.toml");
    let keys = "motor.gear_coulomb_nm,rolling.viscous_nm_s";
    let o = fit(
        &[
            file.as_os_str(),
            "--params".as_ref(),
            keys.as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
        ],
        &dir.join("cache"),
    );
    let shown = text(&o);
    assert!(o.status.success(), "{shown}");
    let fitted = SimParams::from_toml_str(&std::fs::read_to_string(&out).unwrap())
        .unwrap_or_else(|e| panic!("{e}: {shown}"));
    let got = [fitted.motor.gear_coulomb_nm, fitted.rolling.viscous_nm_s];
    for (i, key) in keys.split(',').enumerate() {
        let error = got[i] / truth[i] - 1.0;
        assert!(
            error.abs() <= 0.10,
            "{key}: fitted {} against {} ({:+.1} %): {shown}",
            got[i],
            truth[i],
            100.0 * error
        );
        // The parameter table's line (a list of further starts, indented
        // deeper, may name the key too).
        let line = shown
            .lines()
            .find(|l| l.starts_with(&format!("  {key} ")))
            .unwrap_or_else(|| panic!("no line for {key}: {shown}"));
        assert!(
            line.trim_end().ends_with("yes"),
            "{key} not identifiable: {shown}"
        );
    }
    // It followed the recording: no note of a fit far above the noise.
    assert!(!shown.contains("NOTE the fit ends at"), "{shown}");
    // Everything else is the shipped file's.
    let mut back = fitted;
    back.motor.gear_coulomb_nm = shipped.motor.gear_coulomb_nm;
    back.rolling.viscous_nm_s = shipped.rolling.viscous_nm_s;
    assert_eq!(back, shipped);
    let header = std::fs::read_to_string(&out).unwrap();
    assert!(header.starts_with("# Fitted by `rdbd fit`"), "{header}");
    assert!(
        header.contains(&format!("fit {}", file.display())),
        "{header}"
    );
}

#[test]
fn a_fit_that_lands_in_a_local_minimum_starts_again_and_recovers_the_truth() {
    // Six seconds of the recovery test's run: from the shipped parameters
    // Levenberg-Marquardt stops in a local minimum (docs/simulator.md's step
    // 19, the friction about +9.5 %, the carpet +14 %, thousands of times
    // the noise), measured on five recordings of it; a further start gets
    // out of it.
    let dir = temp_dir("fit-restart");
    let (file, _, truth) = record_moved(&dir, "6");
    let keys = "motor.gear_coulomb_nm,rolling.viscous_nm_s";
    let run = |extra: &[&str]| {
        let out = dir.join(format!("fitted-{}.toml", extra.len()));
        let mut args = vec![
            file.as_os_str(),
            "--params".as_ref(),
            keys.as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
        ];
        args.extend(extra.iter().map(OsStr::new));
        let o = fit(&args, &dir.join("cache"));
        let shown = text(&o);
        assert!(o.status.success(), "{shown}");
        let fitted = SimParams::from_toml_str(&std::fs::read_to_string(&out).unwrap())
            .unwrap_or_else(|e| panic!("{e}: {shown}"));
        let got = [fitted.motor.gear_coulomb_nm, fitted.rolling.viscous_nm_s];
        (shown, got)
    };
    let within = |got: [f64; 2]| (0..2).all(|i| (got[i] / truth[i] - 1.0).abs() <= 0.10);

    // One start only: the local minimum, and the report says so.
    let (one, got) = run(&["--restarts", "0"]);
    assert!(
        one.contains("NOTE the fit ends at") && one.contains("after 1 start(s)"),
        "{one}"
    );
    assert!(!within(got), "{got:?} {truth:?}: {one}");
    // By default it starts again and ends at the truth, below the noise
    // bound, and says which start it took.
    let (again, got) = run(&[]);
    assert!(within(got), "{got:?} against {truth:?}: {again}");
    assert!(!again.contains("NOTE the fit ends at"), "{again}");
    let starts = again
        .lines()
        .find(|l| l.contains(" starts (the first ended above 9 times"))
        .unwrap_or_else(|| panic!("no line of starts: {again}"));
    assert!(starts.contains("the result is motor."), "{again}");
    assert!(again.contains("    the start "), "{again}");
}

#[test]
fn a_fit_that_cannot_follow_its_recording_says_so() {
    // The recording's drive has another gear ratio, which the fit is not
    // asked to move: no carpet makes the simulator follow it.
    let dir = temp_dir("fit-mismatch");
    let other = sim::DEFAULT_SIM_TOML.replace("\ngear_ratio = 500.0\n", "\ngear_ratio = 350.0\n");
    assert_ne!(other, sim::DEFAULT_SIM_TOML);
    let other_file = dir.join("other-sim.toml");
    std::fs::write(&other_file, &other).unwrap();
    let file = support::record(
        dir.path(),
        "8mm_30dps",
        &[
            "--sim-config".as_ref(),
            other_file.as_os_str(),
            "--duration".as_ref(),
            "3".as_ref(),
        ],
        LIMIT,
    );
    let o = fit(
        &[
            file.as_os_str(),
            "--params".as_ref(),
            "rolling.viscous_nm_s".as_ref(),
        ],
        &dir.join("cache"),
    );
    let shown = text(&o);
    assert!(o.status.success(), "{shown}");
    assert!(
        shown.contains("NOTE the fit ends at") && shown.contains("times the sensors' noise"),
        "{shown}"
    );
    // It tried its further starts (two for one parameter) before saying so.
    assert!(shown.contains("after 3 start(s)"), "{shown}");
    assert!(shown.contains("3 starts (the first ended above"), "{shown}");

    // A disk that fills while --out is written (RLIMIT_FSIZE: writes past
    // 1 KiB fail with EFBIG, SIGXFSZ ignored) left the old file cut short;
    // through a temporary file and a rename it stays whole.
    let out = dir.join("sim.toml");
    std::fs::write(&out, "# the old fit\n").unwrap();
    let o = Command::new("sh")
        .arg("-c")
        .arg("trap '' XFSZ; ulimit -f 2 && exec \"$0\" \"$@\"")
        .arg(kit::process::bin("rdbd"))
        .arg("fit")
        .arg(&file)
        .args(["--params", "rolling.viscous_nm_s", "--restarts", "0"])
        .args(["--patience", "1", "--out"])
        .arg(&out)
        .env("RDBD_CACHE_DIR", dir.join("cache"))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let shown = text(&o);
    assert_eq!(o.status.code(), Some(2), "{shown}");
    assert!(
        shown.contains(&format!("--out {}: ", out.display())),
        "{shown}"
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "# the old fit\n");
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.unwrap().file_name().into_string().ok())
        .filter(|n| n.contains("sim.toml."))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}

#[test]
fn bad_input_is_refused_by_name() {
    let dir = temp_dir("fit-bad");
    let cache = dir.join("cache");
    let not_mcap = dir.join("notes.mcap");
    std::fs::write(&not_mcap, "not a recording").unwrap();

    let o = fit(
        &[
            not_mcap.as_os_str(),
            "--params".as_ref(),
            "motor.gear_colomb_nm".as_ref(),
        ],
        &cache,
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("\"motor.gear_colomb_nm\""),
        "{}",
        text(&o)
    );
    assert!(text(&o).contains("motor.gear_coulomb_nm"), "{}", text(&o));

    let o = fit(&[not_mcap.as_os_str()], &cache);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("notes.mcap"), "{}", text(&o));

    let missing = dir.join("missing.mcap");
    let o = fit(&[missing.as_os_str()], &cache);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("missing.mcap"), "{}", text(&o));

    let o = fit(
        &[not_mcap.as_os_str(), "--hold-out".as_ref(), "1".as_ref()],
        &cache,
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--hold-out 1"), "{}", text(&o));

    // An --out that is one of the recordings (by another name: `./`, a
    // symlink) was written over it: refused before the fit, the file kept.
    let link = dir.join("link.toml");
    std::os::unix::fs::symlink(&not_mcap, &link).unwrap();
    let dotted = dir.join(".").join("notes.mcap");
    for out in [&not_mcap, &dotted, &link] {
        let o = fit(
            &[
                missing.as_os_str(),
                not_mcap.as_os_str(),
                "--out".as_ref(),
                out.as_os_str(),
            ],
            &cache,
        );
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let says = format!(
            "--out {}: is the recording {} given to fit",
            out.display(),
            not_mcap.display()
        );
        assert!(text(&o).contains(&says), "{}", text(&o));
        assert_eq!(
            std::fs::read_to_string(&not_mcap).unwrap(),
            "not a recording"
        );
    }
}
