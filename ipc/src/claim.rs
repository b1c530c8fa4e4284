//! One publisher per prefix. Two rdbd on one prefix would both publish (and
//! one e-stop would stop both); the second must refuse to start instead.
//!
//! The claim is an exclusive `flock` on `<IPC dir>/<prefix>.publisher.lock`
//! holding the owner's pid: the kernel releases it when its process ends,
//! however it ends, so an rdbd killed with -9 leaves nothing that blocks the
//! next one, and taking it is atomic (two rdbd started at once cannot both
//! win). It lives in the private IPC directory, so only this user's
//! processes can take or read it. An orderly owner removes the file while
//! still holding the lock, so a taker checks that the file it locked is
//! still the one at the path (else it lost a race with that removal and
//! tries again).

use std::fs::{File, OpenOptions};
use std::os::unix::fs::{FileExt, MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use nix::errno::Errno;
use nix::fcntl::{Flock, FlockArg};

use crate::domain::IpcDir;
use crate::service::{IpcError, ServicePrefix};

/// How long to wait for the pid of an owner that has just taken the lock
/// and not yet written it.
const PID_WAIT: Duration = Duration::from_millis(200);

/// The right to publish on a prefix, held until dropped (or the process
/// ends). See [`claim_prefix`].
#[derive(Debug)]
pub struct PrefixClaim {
    _lock: Flock<File>,
    path: PathBuf,
}

impl PrefixClaim {
    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for PrefixClaim {
    fn drop(&mut self) {
        // Still locked here: the lock is released after this body.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The lock file's name: the prefix with anything but `[A-Za-z0-9._-]`
/// (a `/` above all) written as `%XX`.
fn lock_name(prefix: &ServicePrefix) -> String {
    let mut name = String::new();
    for b in prefix.as_str().bytes() {
        if b.is_ascii_alphanumeric() || b"._-".contains(&b) {
            name.push(char::from(b));
        } else {
            name.push_str(&format!("%{b:02X}"));
        }
    }
    name.push_str(".publisher.lock");
    name
}

/// [`claim_prefix_in`] the directory of [`IpcDir::from_env`].
pub fn claim_prefix(prefix: &ServicePrefix) -> Result<PrefixClaim, IpcError> {
    claim_prefix_in(&IpcDir::from_env()?, prefix)
}

/// Takes `prefix` for this process's publishers, or fails with
/// [`IpcError::PrefixInUse`] naming the prefix and the owner's pid while
/// another process holds it. Never waits for the owner.
pub fn claim_prefix_in(dir: &IpcDir, prefix: &ServicePrefix) -> Result<PrefixClaim, IpcError> {
    let path = dir.path().join(lock_name(prefix));
    let io = |what: &'static str| {
        let path = path.clone();
        move |source| IpcError::Io { what, path, source }
    };
    loop {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .open(&path)
            .map_err(io("opening the publisher lock"))?;
        let lock = match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
            Ok(lock) => lock,
            Err((file, Errno::EWOULDBLOCK)) => {
                return Err(IpcError::PrefixInUse {
                    prefix: prefix.to_string(),
                    pid: owner_pid(&file),
                    lock: path,
                })
            }
            Err((_, e)) => return Err(io("locking the publisher lock")(std::io::Error::from(e))),
        };
        let locked = lock.metadata().map_err(io("reading the publisher lock"))?;
        match std::fs::metadata(&path) {
            Ok(now) if now.dev() == locked.dev() && now.ino() == locked.ino() => {}
            // The previous owner removed it after we opened it: try again.
            _ => continue,
        }
        lock.set_len(0).map_err(io("writing the publisher lock"))?;
        lock.write_all_at(format!("{}\n", std::process::id()).as_bytes(), 0)
            .map_err(io("writing the publisher lock"))?;
        return Ok(PrefixClaim { _lock: lock, path });
    }
}

/// The signal rdbd takes as an e-stop (`kill -USR1 <pid>`): the path no
/// number of attached clients can block, for when `<prefix>/control` is full
/// or does not answer. rdb-mon sends it to [`prefix_owner`].
pub const ESTOP_SIGNAL: nix::sys::signal::Signal = nix::sys::signal::Signal::SIGUSR1;

/// The pid of the living rdbd that holds `prefix` ([`claim_prefix`]), if
/// any: the pid in its lock file, when that process is alive and is an
/// rdbd (a lock file left by a killed rdbd names a dead pid, perhaps one
/// reused since, which must not get rdbd's signals).
pub fn prefix_owner(prefix: &ServicePrefix) -> Result<Option<u32>, IpcError> {
    let path = IpcDir::from_env()?.path().join(lock_name(prefix));
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(IpcError::Io {
                what: "reading the publisher lock",
                path,
                source,
            })
        }
    };
    let Ok(pid) = text.trim().parse::<u32>() else {
        return Ok(None);
    };
    // /proc/<pid>/comm is the main thread's name: the executable's, as rdbd
    // never renames its main thread. A stopped process is still alive.
    let comm = std::fs::read_to_string(format!("/proc/{pid}/comm")).unwrap_or_default();
    Ok((comm.trim_end() == "rdbd").then_some(pid))
}

/// The pid the owner wrote, waiting briefly for an owner that has just
/// taken the lock; `None` if it never shows.
fn owner_pid(file: &File) -> Option<u32> {
    let start = Instant::now();
    loop {
        let mut buf = [0u8; 16];
        let n = file.read_at(&mut buf, 0).unwrap_or(0);
        let text = std::str::from_utf8(&buf[..n]).unwrap_or("");
        if text.ends_with('\n') {
            if let Ok(pid) = text.trim().parse() {
                return Some(pid);
            }
        }
        if start.elapsed() >= PID_WAIT {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lock_name_keeps_plain_characters_and_escapes_the_rest() {
        let p = ServicePrefix::new("lab/rdb-2.x_y").unwrap();
        assert_eq!(lock_name(&p), "lab%2Frdb-2.x_y.publisher.lock");
    }
}
