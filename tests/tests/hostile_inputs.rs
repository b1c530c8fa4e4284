//! Issue 18, items 8 and 9, with the real binaries: input files that are not
//! regular files (/dev/zero, /dev/urandom, a FIFO) or are too large are
//! refused at once, naming the file and what it is, by every program that
//! reads one, under a memory limit that turns a blow-up into a failure; a
//! replay of a FIFO answers SIGTERM; a path cache entry symlinked to
//! /dev/zero is generated again; output into a closed pipe (`| head`,
//! `| true`) ends quietly instead of panicking; and a numeric option given
//! a negative number, NaN or a value out of its range is refused at once by
//! every program, naming the option (or taken, where it is meaningful).

use kit::dir::temp_dir;
use kit::process::{bin, wait_with_limit};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

/// Far more than any of these programs needs to refuse a file, far less
/// than reading /dev/zero takes before the fix (it grew by gigabytes).
const ADDRESS_SPACE_KIB: u64 = 1 << 20;

const LIMIT: Duration = Duration::from_secs(20);

/// `program args…` under `ulimit -v` (RLIMIT_AS): memory that grows without
/// bound fails the allocation instead of swapping the machine.
fn limited(program: &str, args: &[&str], cache: &Path) -> Command {
    let mut c = Command::new("sh");
    c.arg("-c")
        .arg(format!(
            "ulimit -v {ADDRESS_SPACE_KIB} && exec \"$0\" \"$@\""
        ))
        .arg(bin(program))
        .args(args)
        .env("RDBD_CACHE_DIR", cache)
        .env(
            "RDB_IPC_PREFIX",
            ipc::ServicePrefix::unique("hostile").as_str(),
        )
        .stdin(Stdio::null());
    c
}

/// Runs `command` to its end within [`LIMIT`].
fn output(mut command: Command) -> Output {
    let mut child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    wait_with_limit(&mut child, LIMIT);
    child.wait_with_output().expect("output")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn fifo(dir: &Path, name: &str) -> PathBuf {
    let path = dir.join(name);
    nix::unistd::mkfifo(&path, nix::sys::stat::Mode::S_IRWXU).expect("mkfifo");
    path
}

#[test]
fn devices_and_fifos_are_refused_at_once_by_every_reader_naming_the_file() {
    let dir = temp_dir("hostile-devices");
    let d = dir.path();
    let fifo = fifo(d, "run.mcap");
    let fifo = fifo.to_str().unwrap();
    let csv = d.join("out.csv");
    let csv = csv.to_str().unwrap();
    let out_dir = d.join("runs");
    let out_dir = out_dir.to_str().unwrap();
    let (zero, random) = ("/dev/zero", "/dev/urandom");
    let device = "is a character device, not a regular file";
    let pipe = "is a FIFO (named pipe), not a regular file";
    let cases: &[(&str, &[&str], &str, &str)] = &[
        ("rdbd", &["--config", zero, "--dry-run"], zero, device),
        ("rdbd", &["--robot", random, "--dry-run"], random, device),
        ("rdbd", &["--sim-config", fifo, "--dry-run"], fifo, pipe),
        (
            "rdbd",
            &["--replay", zero, "--no-ipc", "--out-dir", out_dir],
            zero,
            device,
        ),
        (
            "rdbd",
            &["--replay", fifo, "--no-ipc", "--out-dir", out_dir],
            fifo,
            pipe,
        ),
        ("rdb-log", &["export", random, "--csv", csv], random, device),
        ("rdb-log", &["recover", fifo], fifo, pipe),
        ("rdb-sim", &["--pty", "--sim-config", zero], zero, device),
        ("rdb-traj", &["--robot", zero, "list"], zero, device),
    ];
    for (program, args, file, what) in cases {
        let started = Instant::now();
        let o = output(limited(program, args, d));
        let err = stderr(&o);
        let run = format!("{program} {}", args.join(" "));
        assert!(
            !o.status.success() && o.status.signal().is_none(),
            "{run}: {}\n{err}",
            o.status
        );
        assert!(err.contains(&format!("{file}: {what}")), "{run}:\n{err}");
        assert!(!err.contains("panicked"), "{run}:\n{err}");
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{run} took {:?}",
            started.elapsed()
        );
    }
    assert!(!Path::new(csv).exists(), "no CSV from /dev/urandom");
}

/// Waits up to `limit` for `child` to end; `None` if it is still running.
fn exited_within(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return Some(status);
        }
        if started.elapsed() > limit {
            return None;
        }
        std::thread::sleep(kit::wait::POLL);
    }
}

/// Before: rdbd opened the FIFO and waited for a writer for ever, its
/// handler catching SIGTERM and SIGINT as a stop that nothing looked at.
#[test]
fn a_fifo_as_replay_is_refused_and_rdbd_answers_sigterm_within_a_second() {
    let dir = temp_dir("hostile-fifo");
    let fifo = fifo(dir.path(), "run.mcap");
    let out_dir = dir.path().join("runs");
    let mut child = limited(
        "rdbd",
        &[
            "--replay",
            fifo.to_str().unwrap(),
            "--no-ipc",
            "--out-dir",
            out_dir.to_str().unwrap(),
        ],
        dir.path(),
    )
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    // By now rdbd has its handler: SIGTERM is its to answer, not the
    // default action's.
    let status = match exited_within(&mut child, Duration::from_secs(1)) {
        Some(status) => status,
        None => {
            nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(child.id() as i32),
                nix::sys::signal::Signal::SIGTERM,
            )
            .unwrap();
            exited_within(&mut child, Duration::from_secs(1)).unwrap_or_else(|| {
                let _ = child.kill();
                panic!("rdbd --replay FIFO did not answer SIGTERM within a second")
            })
        }
    };
    let o = child.wait_with_output().unwrap();
    assert_eq!(status.code(), Some(2), "{status}: {}", stderr(&o));
    assert!(
        stderr(&o).contains("is a FIFO (named pipe)"),
        "{}",
        stderr(&o)
    );
}

/// Before: a 100 MB configuration loaded and panicked the loop thread ("run
/// document larger than 64 MiB", "loop thread panicked"); now a file over
/// 1 MiB is refused before it is read, with both sizes.
#[test]
fn a_config_larger_than_its_bound_is_refused_before_it_is_read_with_both_sizes() {
    let dir = temp_dir("hostile-big");
    let shipped = Command::new(bin("rdbd"))
        .arg("--print-config")
        .output()
        .unwrap();
    assert!(shipped.status.success());
    let mut text = String::from_utf8(shipped.stdout).unwrap();
    while text.len() <= 2 << 20 {
        text.push_str("# a comment line that makes the file larger than a configuration may be\n");
    }
    let big = dir.path().join("big.toml");
    std::fs::write(&big, &text).unwrap();
    let o = output(limited(
        "rdbd",
        &["--config", big.to_str().unwrap(), "--dry-run"],
        dir.path(),
    ));
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{}: {err}", o.status);
    assert!(
        err.contains(&format!(
            "--config {}: is 2.0 MiB ({} bytes), more than the 1.0 MiB a configuration file may have",
            big.display(),
            text.len()
        )),
        "{err}"
    );
}

/// Before: the cache entry was read whole, so a symlink to /dev/zero grew
/// rdbd by gigabytes (to the memory limit here, then silently regenerated);
/// now it is refused unread, said, and generated again, and the generated
/// path replaces the link.
#[test]
fn a_cache_entry_symlinked_to_dev_zero_is_generated_again() {
    let dir = temp_dir("hostile-cache");
    let cache = dir.path();
    let args = ["--traj", "8mm_30dps", "--dry-run"];
    let first = output(limited("rdbd", &args, cache));
    assert!(first.status.success(), "{}", stderr(&first));
    let entry = std::fs::read_dir(cache)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "csv"))
        .expect("the cached path");
    std::fs::remove_file(&entry).unwrap();
    std::os::unix::fs::symlink("/dev/zero", &entry).unwrap();
    let again = output(limited("rdbd", &args, cache));
    let err = stderr(&again);
    assert!(again.status.success(), "{err}");
    assert!(
        err.contains("cannot read the cache entry; regenerating")
            && err.contains(&*entry.to_string_lossy())
            && err.contains("is a character device, not a regular file"),
        "{err}"
    );
    let meta = std::fs::symlink_metadata(&entry).unwrap();
    assert!(meta.is_file(), "the link is replaced by the generated path");
}

/// `program args…` with stdout a pipe whose reader is already gone (as
/// `| true`, or `| head` once it has its lines): every write fails with
/// EPIPE, deterministically.
fn into_closed_pipe(program: &str, args: &[&str], cache: &Path) -> Output {
    let (reader, writer) = nix::unistd::pipe().expect("pipe");
    drop(reader);
    let mut child = Command::new(bin(program))
        .args(args)
        .env("RDBD_CACHE_DIR", cache)
        .stdin(Stdio::null())
        .stdout(Stdio::from(writer))
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    wait_with_limit(&mut child, LIMIT);
    child.wait_with_output().unwrap()
}

/// Before: `rdbd --print-config | true`, `rdb-traj list | head -1` and
/// `rdb-mon --send … | true` panicked ("failed printing to stdout: Broken
/// pipe", exit 101).
#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    let dir = temp_dir("hostile-pipe");
    let out_dir = dir.path().join("paths");
    let cases: &[(&str, &[&str])] = &[
        ("rdbd", &["--print-config"]),
        ("rdb-traj", &["list"]),
        ("rdb-traj", &["show", "8mm_30dps"]),
        ("rdb-traj", &["show", "flip"]),
        (
            "rdb-traj",
            &["gen", "8", "--out-dir", out_dir.to_str().unwrap()],
        ),
    ];
    for (program, args) in cases {
        let o = into_closed_pipe(program, args, dir.path());
        let run = format!("{program} {}", args.join(" "));
        assert!(o.status.success(), "{run}: {}\n{}", o.status, stderr(&o));
        let err = stderr(&o);
        assert!(
            !err.contains("panicked") && !err.contains("ERROR"),
            "{run}:\n{err}"
        );
    }
    // The reader going away ends the listing, not the work.
    assert!(out_dir.join("path_8mm.csv").is_file());
    // `--send`'s answer: the exit status still says it (2: no rdbd answered).
    let prefix = ipc::ServicePrefix::unique("hostile-pipe");
    let o = into_closed_pipe(
        "rdb-mon",
        &["--prefix", prefix.as_str(), "--send", "pause"],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2), "{}: {}", o.status, stderr(&o));
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
}

/// Before: with stderr a closed pipe (`rdbd 2>&1 | head` once head has its
/// lines, or a terminal gone away) the first log line after it closed
/// panicked the thread that logged it: tracing-subscriber reports a failed
/// write by printing to stderr. On the bus thread that was exit 5, on the
/// main thread the run lost its report. Now the log line is dropped and the
/// run ends as it would have, its report on stdout.
#[test]
fn a_run_with_stderr_a_closed_pipe_still_ends_and_reports() {
    let dir = temp_dir("hostile-stderr");
    let (reader, writer) = nix::unistd::pipe().expect("pipe");
    drop(reader);
    let mut child = Command::new(bin("rdbd"))
        .args([
            "--loopback",
            "--traj",
            "8mm_30dps",
            "--duration",
            "1",
            "--out-dir",
            dir.path().to_str().unwrap(),
        ])
        .env("RDBD_CACHE_DIR", dir.path())
        .env(
            "RDB_IPC_PREFIX",
            ipc::ServicePrefix::unique("hostile-stderr").as_str(),
        )
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::from(writer))
        .spawn()
        .expect("spawn");
    wait_with_limit(&mut child, LIMIT);
    let o = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}\n{stdout}", o.status);
    assert!(stdout.contains("mode"), "the report on stdout:\n{stdout}");
    let report = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "json"))
        .expect("the JSON report written");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).expect("report JSON");
    assert!(json["bus"]["panicked"].is_null(), "{}", json["bus"]);
}

/// Negative numbers, NaN and out-of-range numbers on every program's
/// command line. Before: clap read a negative value as an unknown flag
/// (`rdb-traj scene closed --phi -10` refused a meaningful angle as
/// `unexpected argument '-1' found`), `--duration nan` (rdb-mon),
/// `--duration-s nan` (rdb-sim) and `--reset-after-s nan` were taken and
/// never came, rdb-mon took a window or Kp step of 0 or less, rdb-sim a
/// stall every 0 s, and rdb-log clamped `--poll-ms 100` to 50 without a
/// word. Now each is refused at once (an exit status, not a signal from
/// the test's time limit),
/// the message naming the option and the value, and a negative value
/// that means something is taken.
#[test]
fn bad_numbers_are_refused_naming_the_option_and_negative_ones_are_values() {
    let dir = temp_dir("hostile-numbers");
    let png = dir.path().join("scene.png");
    let png = png.to_str().unwrap();
    // Refused by the option's value parser: clap's message names both.
    let by_clap: &[(&str, &[&str], &str, &str)] = &[
        ("rdb-mon", &["--print"], "--duration", "nan"),
        ("rdb-mon", &["--print"], "--duration", "-1"),
        ("rdb-mon", &["--print"], "--window", "0"),
        ("rdb-mon", &["--print"], "--window", "1e9"),
        ("rdb-mon", &[], "--kp-step", "-0.1"),
        ("rdb-mon", &[], "--kp-step", "inf"),
        ("rdb-log", &["--once"], "--poll-ms", "100"),
        ("rdb-log", &["--once"], "--poll-ms", "-1"),
        ("rdb-bridge", &[], "--poll-ms", "-1"),
        ("rdb-sim", &["--pty"], "--duration-s", "nan"),
        ("rdb-sim", &["--pty"], "--duration-s", "-1"),
        ("rdb-sim", &["--pty"], "--reset-after-s", "nan"),
        (
            "rdb-sim",
            &["--pty", "--stall-ms", "5"],
            "--stall-every-s",
            "0",
        ),
    ];
    let by_clap = by_clap.iter().map(|&(program, before, option, value)| {
        let args = [before, &[option, value]].concat();
        (program, args, format!("'{value}' for '{option}"))
    });
    // Refused by the program's own check of the value.
    let own: &[(&str, &[&str], &str)] = &[
        (
            "rdb-sim",
            &["--pty", "--clock-drift-ppm", "-20000"],
            "--clock-drift-ppm must be within",
        ),
        ("rdb-traj", &["gen", "-2"], "L_max -2 mm is outside"),
        (
            "rdb-traj",
            &["gen", "--step", "-1"],
            "--step -1: must be in",
        ),
        // Billions of samples: an allocation failure, SIGABRT, before.
        (
            "rdb-traj",
            &["--no-cache", "gen", "2", "--step", "1e-9"],
            "--step 0.000000001: finer than the smallest step allowed, 0.002°",
        ),
        (
            "rdb-traj",
            &["--no-cache", "gen", "2", "--step", "1e-7"],
            "give --step 0.002 or more",
        ),
        (
            "rdb-traj",
            &["scene", "closed", "--phi", "nan", "--out", png],
            "--phi NaN",
        ),
        (
            "rdbd",
            &["--loopback", "--traj", "8mm_10dps", "--kp", "-0.1"],
            "--kp -0.1: must be within",
        ),
    ];
    let own = own
        .iter()
        .map(|&(program, args, says)| (program, args.to_vec(), says.to_string()));
    let refused: Vec<_> = by_clap.chain(own).collect();
    for (program, args, says) in &refused {
        let o = output(limited(program, args, dir.path()));
        let err = stderr(&o);
        let refused_at_once = !o.status.success() && o.status.code().is_some();
        assert!(refused_at_once, "{program} {args:?}: {}\n{err}", o.status);
        assert!(
            err.contains(says),
            "{program} {args:?}: expected {says:?} in:\n{err}"
        );
        assert!(
            !err.contains("unexpected argument"),
            "{program} {args:?}:\n{err}"
        );
    }
    // Negative values that mean something are taken.
    let o = output(limited(
        "rdb-traj",
        &["scene", "closed", "--phi", "-10", "--out", png],
        dir.path(),
    ));
    assert!(o.status.success(), "{}\n{}", o.status, stderr(&o));
    assert!(
        std::fs::metadata(png).unwrap().len() > 1000,
        "the PNG written"
    );
    let o = output(limited(
        "rdb-sim",
        &["--pty", "--clock-drift-ppm", "-50", "--duration-s", "0.2"],
        dir.path(),
    ));
    assert!(o.status.success(), "{}\n{}", o.status, stderr(&o));
    assert!(stderr(&o).contains("drift_ppm=-50"), "{}", stderr(&o));
}

/// Before: `rdb-sim --link notes.txt` renamed its link over the file, which
/// was lost. A --link path that exists and is not a symlink is refused at
/// start, naming it, and left as it was; an old symlink (rdb-sim's last
/// one, or a dangling one) is still replaced, its target untouched.
#[test]
fn a_link_path_that_is_not_a_symlink_is_refused_and_an_old_symlink_replaced() {
    let dir = temp_dir("hostile-link");
    let d = dir.path();
    let notes = d.join("notes.txt");
    std::fs::write(&notes, "mine\n").unwrap();
    let sub = d.join("sub");
    std::fs::create_dir(&sub).unwrap();
    for (path, what) in [(&notes, "a regular file"), (&sub, "a directory")] {
        let link = path.to_str().unwrap();
        let o = output(limited(
            "rdb-sim",
            &["--pty", "--link", link, "--duration-s", "0.2"],
            d,
        ));
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{link}: {err}");
        assert!(
            err.contains(&format!(
                "--link {link}: exists and is not a symlink ({what})"
            )),
            "{err}"
        );
    }
    assert_eq!(std::fs::read_to_string(&notes).unwrap(), "mine\n");
    assert!(sub.is_dir());

    let target = d.join("old-target");
    std::fs::write(&target, "kept\n").unwrap();
    let link = d.join("board");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let o = output(limited(
        "rdb-sim",
        &[
            "--pty",
            "--link",
            link.to_str().unwrap(),
            "--duration-s",
            "0.2",
        ],
        d,
    ));
    assert!(o.status.success(), "{}\n{}", o.status, stderr(&o));
    let now = std::fs::read_link(&link).unwrap();
    assert!(now.starts_with("/dev/pts"), "{}", now.display());
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "kept\n");
}
