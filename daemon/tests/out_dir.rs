//! `rdbd --out-dir`: checked before the board is opened, so a run whose
//! report cannot be written is refused instead of lost at its end.

use std::path::Path;
use std::process::Command;

use daemon::setup::check_out_dir;
use kit::dir::temp_dir;

#[track_caller]
fn refused(path: &Path, why: &str) {
    let e = check_out_dir(path).expect_err("refused").to_string();
    assert!(
        e.starts_with(&format!("--out-dir {}: ", path.display())) && e.contains(why),
        "{e}"
    );
}

#[test]
fn a_missing_out_dir_is_created_and_nothing_is_left_in_it() {
    let d = temp_dir("rdbd-outdir-ok");
    let out = d.join("a/b/runs");
    check_out_dir(&out).unwrap();
    assert!(out.is_dir());
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 0, "no probe left");
    check_out_dir(&out).unwrap();
}

#[test]
fn a_file_or_a_path_under_a_file_is_refused() {
    let d = temp_dir("rdbd-outdir-file");
    let file = d.join("report.json");
    std::fs::write(&file, "{}").unwrap();
    refused(&file, "is not a directory");
    refused(&file.join("runs"), "cannot be created");
}

#[test]
fn a_directory_that_cannot_be_written_is_refused() {
    let d = temp_dir("rdbd-outdir-ro");
    let ro = d.join("ro");
    std::fs::create_dir(&ro).unwrap();
    // Root writes through permission bits: a read-only mount stops it.
    let is_root = nix::unistd::geteuid().is_root();
    if is_root {
        let mounted = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "ro", "tmpfs"])
            .arg(&ro)
            .status()
            .is_ok_and(|s| s.success());
        if !mounted {
            eprintln!("SKIPPED: cannot mount a read-only tmpfs here");
            return;
        }
    } else {
        std::fs::set_permissions(&ro, std::os::unix::fs::PermissionsExt::from_mode(0o555)).unwrap();
    }
    let r = std::panic::catch_unwind(|| {
        refused(&ro, "cannot be written");
        refused(&ro.join("runs"), "cannot be created");
    });
    if is_root {
        let _ = Command::new("umount").arg(&ro).status();
    }
    if let Err(e) = r {
        std::panic::resume_unwind(e);
    }
}
