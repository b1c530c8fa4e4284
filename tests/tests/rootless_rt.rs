//! rdbd gets its real-time set-up without root (issue 12): as `nobody`
//! (65534), a copy of the binary with `cap_sys_nice,cap_ipc_lock+ep` runs its
//! loop as SCHED_FIFO 80 with memory locked; the same copy without them runs
//! as SCHED_OTHER and says SCHED_FIFO failed; and without capabilities, an
//! rtprio limit of 90 and an unlimited memlock limit (what limits.d and the
//! systemd unit in deploy/ grant) are enough. docs/operating.md, "Real time".
//!
//! Becoming nobody and setting capabilities need root: the tests run as root
//! here and in CI (.ci/run installs setcap), and skip, saying why, otherwise.

use std::fs;
use std::os::unix::fs::{chown, MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use kit::dir::{temp_dir, TestDir};
use kit::process::{bin, wait_with_limit};
use kit::rig::read_report;

const NOBODY: u32 = 65534;
const CAPS: &str = "cap_sys_nice,cap_ipc_lock+ep";

/// A copy of rdbd that user `nobody` may run, in a directory `nobody` may
/// enter, with a path cache `nobody` may write.
struct Rig {
    dir: TestDir,
    rdbd: PathBuf,
}

/// The rig, or why the test cannot run here (printed; the test passes).
fn rig(tag: &str) -> Result<Rig, String> {
    if !nix::unistd::geteuid().is_root() {
        return Err("running rdbd as another user needs root".into());
    }
    let dir = temp_dir(tag);
    fs::set_permissions(&dir, fs::Permissions::from_mode(0o755)).unwrap();
    let flags = nix::sys::statvfs::statvfs(dir.path()).unwrap().flags();
    if flags.contains(nix::sys::statvfs::FsFlags::ST_NOSUID) {
        return Err(format!(
            "{} is on a nosuid mount, where file capabilities are ignored",
            dir.display()
        ));
    }
    let rdbd = dir.join("rdbd");
    fs::copy(bin("rdbd"), &rdbd).unwrap();
    fs::set_permissions(&rdbd, fs::Permissions::from_mode(0o755)).unwrap();
    let cache = dir.join("cache");
    fs::create_dir(&cache).unwrap();
    chown(&cache, Some(NOBODY), Some(NOBODY)).unwrap();
    Ok(Rig { dir, rdbd })
}

/// `setcap ARGS FILE`, or why it cannot be run here: setcap missing, or the
/// file system refusing the capability attribute.
fn setcap(args: &[&str], file: &Path) -> Result<(), String> {
    let out = match Command::new("setcap").args(args).arg(file).output() {
        Ok(out) => out,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err("setcap is not installed (apt-get install libcap2-bin)".into())
        }
        Err(e) => panic!("setcap: {e}"),
    };
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "setcap {args:?} {}: {} (the file system refuses file capabilities)",
            file.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

fn skipped(why: &str) {
    eprintln!("skipped: {why}");
}

impl Rig {
    /// `cmd` runs rdbd (the copy) for half a second on the simulator; its
    /// report goes into a new directory named `run`, which is returned.
    fn args(&self, cmd: &mut Command, run: &str) -> PathBuf {
        let out = self.dir.join(run);
        fs::create_dir(&out).unwrap();
        chown(&out, Some(NOBODY), Some(NOBODY)).unwrap();
        cmd.args(["--loopback", "--traj", "8mm_30dps", "--duration", "0.5"])
            .args(["--no-ipc", "--out-dir"])
            .arg(&out)
            .env("RDBD_CACHE_DIR", self.dir.join("cache"))
            .current_dir(&self.dir)
            .stdin(Stdio::null())
            .stdout(Stdio::null());
        out
    }

    /// Runs `cmd` (set up by [`args`](Self::args)) and returns the report's
    /// `realtime` object.
    fn realtime(cmd: &mut Command, out: &Path) -> serde_json::Value {
        let mut child = spawn(cmd);
        let status = wait_with_limit(&mut child, Duration::from_secs(90));
        assert!(status.success(), "rdbd as nobody: {status}");
        let report = read_report(out);
        assert_eq!(report["end"], "Stopped", "{report:#}");
        report["realtime"].clone()
    }

    /// The copy run as nobody (std drops root's supplementary groups).
    fn as_nobody(&self, run: &str) -> serde_json::Value {
        let mut cmd = Command::new(&self.rdbd);
        cmd.uid(NOBODY).gid(NOBODY);
        let out = self.args(&mut cmd, run);
        Self::realtime(&mut cmd, &out)
    }
}

/// Spawns `cmd`, again while exec says "text file busy": a fork by the
/// other test, made while this one was writing its copy of rdbd, holds the
/// copy open until that child execs.
fn spawn(cmd: &mut Command) -> std::process::Child {
    for _ in 0..100 {
        match cmd.spawn() {
            Err(e) if e.raw_os_error() == Some(nix::errno::Errno::ETXTBSY as i32) => {
                std::thread::sleep(Duration::from_millis(20));
            }
            r => return r.expect("spawn rdbd"),
        }
    }
    panic!("rdbd's copy stayed busy for 2 s");
}

fn problems(rt: &serde_json::Value) -> Vec<&str> {
    rt["problems"]
        .as_array()
        .expect("realtime.problems")
        .iter()
        .map(|p| p.as_str().expect("a problem is a string"))
        .collect()
}

/// A step that failed is named in the problems, one that worked is not.
fn assert_problems_agree(rt: &serde_json::Value) {
    let named = |what: &str| problems(rt).iter().any(|p| p.contains(what));
    assert_eq!(rt["fifo_priority"].is_null(), named("SCHED_FIFO"), "{rt:#}");
    assert_eq!(rt["memory_locked"] == false, named("mlockall"), "{rt:#}");
    assert_eq!(
        rt["dma_latency_held"] == false,
        named("/dev/cpu_dma_latency"),
        "{rt:#}"
    );
    // Only root may write it unless a udev rule (docs/operating.md) lets
    // nobody's group or everyone do so.
    let dma = fs::metadata("/dev/cpu_dma_latency").unwrap();
    let nobody_may_write = dma.mode() & 0o002 != 0
        || (dma.uid() == NOBODY && dma.mode() & 0o200 != 0)
        || (dma.gid() == NOBODY && dma.mode() & 0o020 != 0);
    assert_eq!(rt["dma_latency_held"], nobody_may_write, "{rt:#}");
}

#[test]
fn file_capabilities_give_nobody_sched_fifo_and_locked_memory_and_without_them_it_says_so() {
    let rig = match rig("rootless-caps") {
        Ok(rig) => rig,
        Err(why) => return skipped(&why),
    };
    if let Err(why) = setcap(&[CAPS], &rig.rdbd) {
        return skipped(&why);
    }
    let rt = rig.as_nobody("with-caps");
    assert_eq!(rt["fifo_priority"], 80, "{rt:#}");
    assert_eq!(rt["memory_locked"], true, "{rt:#}");
    assert_problems_agree(&rt);

    setcap(&["-r"], &rig.rdbd).expect("setcap -r");
    let rt = rig.as_nobody("without-caps");
    assert!(rt["fifo_priority"].is_null(), "{rt:#}");
    assert!(
        problems(&rt).iter().any(|p| p.contains("SCHED_FIFO 80")),
        "{rt:#}"
    );
    assert_problems_agree(&rt);
}

#[test]
fn rtprio_and_memlock_limits_give_nobody_sched_fifo_and_locked_memory_without_capabilities() {
    if !nix::unistd::geteuid().is_root() {
        return skipped("raising limits and running rdbd as another user need root");
    }
    if let Err(e) = Command::new("setpriv").arg("--version").output() {
        return skipped(&format!("setpriv (util-linux): {e}"));
    }
    // Raising a hard limit needs CAP_SYS_RESOURCE, which some containers
    // take even from root.
    match Command::new("prlimit")
        .args(["--rtprio=90", "--memlock=unlimited", "true"])
        .output()
    {
        Ok(o) if o.status.success() => {}
        Ok(o) => {
            return skipped(&format!(
                "root cannot raise the limits here (no CAP_SYS_RESOURCE?): {}",
                String::from_utf8_lossy(&o.stderr).trim()
            ))
        }
        Err(e) => return skipped(&format!("prlimit (util-linux): {e}")),
    }
    let rig = match rig("rootless-limits") {
        Ok(rig) => rig,
        Err(why) => return skipped(&why),
    };
    // Root raises the limits (the hard ones too), then setpriv becomes nobody
    // keeping them: what pam_limits or systemd's LimitRTPRIO= and
    // LimitMEMLOCK= do before a user's rdbd starts.
    let mut cmd = Command::new("prlimit");
    cmd.args(["--rtprio=90", "--memlock=unlimited", "--"])
        .args([
            "setpriv",
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
        ])
        .arg(&rig.rdbd);
    let out = rig.args(&mut cmd, "limits");
    let rt = Rig::realtime(&mut cmd, &out);
    assert_eq!(rt["fifo_priority"], 80, "{rt:#}");
    assert_eq!(rt["memory_locked"], true, "{rt:#}");
    assert_problems_agree(&rt);
}
