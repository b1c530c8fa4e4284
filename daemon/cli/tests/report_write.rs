//! A run whose report cannot be written into `--out-dir` (a full disk): the
//! report is printed all the same, the JSON is written whole or not at all,
//! and rdbd says why and exits with status 4.
//!
//! The write fails for real: rdbd runs under a file size limit
//! (RLIMIT_FSIZE, set between fork and exec) smaller than its report, so its
//! write(2) fails with EFBIG as it would with ENOSPC on a full disk, through
//! the same path. It needs no root and no mount, unlike a tiny tmpfs, and
//! unlike /dev/full it fails the report's own file in its own directory.

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Output};

use kit::dir::temp_dir;

/// A report is several KiB; the limit lets the start-up probe (empty) through.
const FILE_SIZE_LIMIT: u64 = 1024;

fn under_file_size_limit(cmd: &mut Command) -> &mut Command {
    // SAFETY: the closure runs in the child between fork and exec and makes
    // only async-signal-safe system calls (setrlimit, sigaction); SIG_IGN
    // installs no handler (ignored, SIGXFSZ no longer kills the process and
    // the write returns EFBIG instead).
    unsafe {
        cmd.pre_exec(|| {
            use nix::sys::resource::{setrlimit, Resource};
            use nix::sys::signal::{signal, SigHandler, Signal};
            setrlimit(Resource::RLIMIT_FSIZE, FILE_SIZE_LIMIT, FILE_SIZE_LIMIT)?;
            signal(Signal::SIGXFSZ, SigHandler::SigIgn)?;
            Ok(())
        })
    }
}

/// A 0.3 s loopback run of flip_1, its report into `out`.
fn short_run(out: &Path, cache: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_rdbd"));
    cmd.args(["--loopback", "--traj", "flip_1", "--duration", "0.3"])
        .arg("--no-ipc")
        .arg("--out-dir")
        .arg(out)
        .env("RDBD_CACHE_DIR", cache);
    cmd
}

fn files_in(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn a_report_that_cannot_be_written_is_printed_and_no_partial_file_is_left() {
    let dir = temp_dir("rdbd-report-efbig");
    let out = dir.join("runs");
    let o = under_file_size_limit(&mut short_run(&out, &dir.join("cache")))
        .output()
        .expect("rdbd runs");
    let text = format!("{}\n{}", stdout(&o), String::from_utf8_lossy(&o.stderr));
    assert_eq!(o.status.code(), Some(4), "{text}");
    assert!(
        stdout(&o).contains("rdbd run report — flip_1 on loopback"),
        "the report is printed: {text}"
    );
    assert!(stdout(&o).contains("  energy"), "{text}");
    let line = stdout(&o)
        .lines()
        .find(|l| l.starts_with("  report              "))
        .map(String::from)
        .unwrap_or_default();
    assert!(
        line.contains("NOT WRITTEN") && line.contains("File too large"),
        "says why: {text}"
    );
    assert!(line.contains(&out.display().to_string()), "{line}");
    assert_eq!(files_in(&out), Vec::<String>::new(), "no partial file left");

    // The same run without the limit writes its report whole.
    let o = short_run(&out, &dir.join("cache"))
        .output()
        .expect("rdbd runs");
    assert_ne!(o.status.code(), Some(4), "{}", stdout(&o));
    let json = files_in(&out);
    assert_eq!(json.len(), 1, "{json:?}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(&json[0])).unwrap()).unwrap();
    assert!(report["run_id"].as_u64().is_some());
}
