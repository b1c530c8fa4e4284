//! rdb's shared memory belongs to its user (issue 12, defect 5): another
//! user can neither pre-empt nor open the directory iceoryx2 works in, nor
//! read, write or stop a run through its services; a directory that is not
//! private makes rdbd and the readers refuse at once, saying what to do.
//!
//! The other user is `nobody` (65534), which needs root to become: the tests
//! run as root here and in CI, and say they skipped otherwise.

use std::fs;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use ipc::{IpcDir, Mode, ServicePrefix};
use kit::dir::temp_dir;
use kit::process::{bin, wait_with_limit, Lines};
use kit::rig::{
    logger_command, monitor_command, rdbd_loopback, rdbd_loopback_command, read_report,
};
use kit::wait;

const TRAJ: &str = "8mm_30dps";
const NOBODY: u32 = 65534;

fn root() -> bool {
    let root = nix::unistd::geteuid().is_root();
    if !root {
        eprintln!("skipped: running a process as another user needs root");
    }
    root
}

/// `cmd` to run as nobody, without root's supplementary groups (std drops
/// them when it changes the uid of a root process).
fn as_nobody(cmd: &mut Command) -> &mut Command {
    cmd.uid(NOBODY).gid(NOBODY)
}

fn output(cmd: &mut Command) -> Output {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let out = Lines::read(child.stdout.take().expect("stdout"));
    let err = Lines::read(child.stderr.take().expect("stderr"));
    let status = wait_with_limit(&mut child, Duration::from_secs(30));
    let join = |l: Lines| (l.all(Duration::from_secs(5)).join("\n") + "\n").into_bytes();
    Output {
        status,
        stdout: join(out),
        stderr: join(err),
    }
}

#[test]
fn rdbd_and_a_reader_refuse_a_directory_another_user_made_or_left_open_at_once() {
    if !root() {
        return;
    }
    let base = temp_dir("ipc-unsafe");
    let theirs = base.join("theirs");
    fs::create_dir(&theirs).unwrap();
    fs::set_permissions(&theirs, fs::Permissions::from_mode(0o700)).unwrap();
    std::os::unix::fs::chown(&theirs, Some(NOBODY), Some(NOBODY)).unwrap();
    let open = base.join("open");
    fs::create_dir(&open).unwrap();
    fs::set_permissions(&open, fs::Permissions::from_mode(0o777)).unwrap();
    let cache = base.join("cache");

    let cases = [
        (
            &theirs,
            format!("belongs to uid {NOBODY}, not to this user (uid 0)"),
            "RDB_IPC_DIR",
        ),
        (
            &open,
            "is open to other users (mode 777)".to_owned(),
            "chmod 700",
        ),
    ];
    for (dir, problem, fix) in cases {
        let out = temp_dir("ipc-unsafe-run");
        let prefix = ServicePrefix::unique("unsafe");
        let mut cmd = rdbd_loopback_command(TRAJ, &out, &prefix);
        cmd.env("RDB_IPC_DIR", dir).env("RDBD_CACHE_DIR", &cache);
        let started = Instant::now();
        let o = output(&mut cmd);
        let took = started.elapsed();
        let log = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success(),
            "rdbd ran in {}: {}\n{log}",
            dir.display(),
            o.status
        );
        assert!(
            took < Duration::from_secs(20),
            "refused only after {took:?}\n{log}"
        );
        assert!(
            log.contains(&format!("IPC directory {}", dir.display())),
            "{log}"
        );
        assert!(log.contains(&problem), "{log}");
        assert!(log.contains(fix), "{log}");
        assert!(
            read_dir_names(&out).iter().all(|n| !n.ends_with(".json")),
            "a report"
        );

        let o = output(logger_command(&out.join("logs"), &prefix).env("RDB_IPC_DIR", dir));
        let log = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success(),
            "rdb-log ran in {}\n{log}",
            dir.display()
        );
        assert!(log.contains(&problem), "{log}");
    }
    // Refused, not taken over or repaired.
    let m = fs::metadata(&theirs).unwrap();
    assert_eq!((m.uid(), m.mode() & 0o777), (NOBODY, 0o700));
    assert!(read_dir_names(&theirs).is_empty());
    assert_eq!(fs::metadata(&open).unwrap().mode() & 0o777, 0o777);
    assert!(read_dir_names(&open).is_empty());
}

fn read_dir_names(dir: &Path) -> Vec<String> {
    fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// This user's files in /dev/shm (the domain's prefix).
fn our_shm_files(dir: &IpcDir) -> Vec<PathBuf> {
    fs::read_dir(ipc::domain::SHM_DIR)
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(dir.file_prefix())
        })
        .map(|e| e.path())
        .collect()
}

/// Prints what nobody could open: the directory listed, a file read or
/// opened for writing (dd neither creates nor truncates here).
const PROBE: &str = r#"
dir=$1; shift
ls "$dir" >/dev/null 2>&1 && echo "listed $dir"
for f; do
  dd if="$f" of=/dev/null count=0 2>/dev/null && echo "read $f"
  dd if=/dev/null of="$f" count=0 conv=nocreat,notrunc 2>/dev/null && echo "wrote $f"
done
echo probed
"#;

#[test]
fn another_user_can_neither_open_our_shared_memory_nor_stop_our_run() {
    if !root() {
        return;
    }
    let prefix = ServicePrefix::unique("private");
    let out = temp_dir("ipc-private");
    let mut rdbd = rdbd_loopback(TRAJ, &out, &prefix);
    wait::state(&prefix, "rdbd running", Duration::from_secs(90), |s| {
        s.mode == Mode::Running as u8
    });

    // Its files: the directory, and every shared-memory file of the run
    // (the services' segments, the ports', global_mgmt).
    let ours = IpcDir::from_env().unwrap();
    let files = our_shm_files(&ours);
    assert!(files.len() >= 5, "{files:?}");
    let o = output(
        as_nobody(&mut Command::new("sh"))
            .args(["-c", PROBE, "probe"])
            .arg(ours.path())
            .args(&files),
    );
    assert_eq!(
        String::from_utf8_lossy(&o.stdout),
        "probed\n",
        "nobody opened these"
    );

    // Its services: rdb-mon as nobody, on our prefix, is in its own domain:
    // it sees no state, and its e-stop reaches no one.
    let o = output(as_nobody(
        monitor_command(&prefix).args(["--duration", "1"]),
    ));
    let shown = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{shown}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(shown.lines().count() >= 5, "{shown}");
    assert!(shown.lines().all(|l| l.contains(" stale=1 ")), "{shown}");
    let estop = || {
        let mut c = Command::new(bin("rdb-mon"));
        c.args(["--send", "estop", "--prefix", prefix.as_str()]);
        c
    };
    // Nor does its fallback, the SIGUSR1 e-stop: it looks for the rdbd of
    // the prefix in its own domain and finds none (and the kernel would
    // refuse nobody's signal to our rdbd anyway).
    let o = output(as_nobody(&mut estop()));
    let log = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "an answer: {log}");
    assert!(log.contains("no rdbd holds prefix"), "{log}");
    // Pointed at our directory, it is refused before iceoryx2 is asked.
    let o = output(as_nobody(&mut estop()).env("RDB_IPC_DIR", ours.path()));
    let log = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{log}");
    assert!(
        log.contains(&format!(
            "belongs to uid 0, not to this user (uid {NOBODY})"
        )),
        "{log}"
    );

    // The run went on as if alone.
    let status = wait_with_limit(&mut rdbd, Duration::from_secs(90));
    assert!(status.success(), "{status}");
    let r = read_report(&out);
    assert_eq!(r["end"], "Completed", "{r:#}");
}
