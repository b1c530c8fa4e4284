//! Child processes in tests: found next to the test executable, waited for
//! with a deadline (a hang fails the test instead of wedging CI), killed
//! when the test ends, their output read line by line with deadlines.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::wait::POLL;

/// `target/<profile>/<name>`, next to the test executable's `deps/`: the
/// workspace's binaries, built by `cargo build --workspace --bins` (which
/// `make test` runs first). Within its own package a test uses
/// `env!("CARGO_BIN_EXE_<name>")` instead.
#[track_caller]
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is not built: run `cargo build --workspace --bins` first (make test does)",
        path.display()
    );
    path
}

/// Waits for `child` up to `limit`, killing it after; returns its status.
#[track_caller]
pub fn wait_with_limit(child: &mut Child, limit: Duration) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("process {} did not finish within {limit:?}", child.id());
        }
        std::thread::sleep(POLL);
    }
}

/// Sends SIGINT (as Ctrl-C does).
pub fn interrupt(child: &Child) {
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .expect("SIGINT");
}

/// Stops the process for `stall` (SIGSTOP, then SIGCONT): a real stall of
/// everything it does, as a hypervisor pause would be.
pub fn stall(child: &Child, stall: Duration) {
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGSTOP).expect("SIGSTOP");
    std::thread::sleep(stall);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGCONT).expect("SIGCONT");
}

/// Sends SIGKILL (kill -9) and reaps the process.
pub fn kill9(child: &mut Child) {
    let _ = child.kill();
    let _ = child.wait();
}

/// A child process that is killed when the test ends, passing or not, so a
/// failed assertion never leaves a logger holding the test's output pipe.
pub struct KillOnDrop(pub Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        kill9(&mut self.0);
    }
}

impl std::ops::Deref for KillOnDrop {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for KillOnDrop {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

/// A process's output, read line by line on a thread so that a test can
/// wait for a line with a deadline; every line read is kept.
pub struct Lines {
    rx: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Lines {
    /// Starts reading `from` (a child's stdout or stderr).
    pub fn read(from: impl Read + Send + 'static) -> Lines {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(from).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Lines {
            rx,
            seen: Vec::new(),
        }
    }

    /// Waits up to `limit` for a line that `ok` accepts and returns it.
    /// Panics with `what` and the lines read so far if the deadline passes
    /// or the output ends first.
    #[track_caller]
    pub fn wait_for(&mut self, what: &str, limit: Duration, ok: impl Fn(&str) -> bool) -> String {
        let until = Instant::now() + limit;
        loop {
            let left = until.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if ok(&line) {
                        return line;
                    }
                }
                Err(e) => panic!(
                    "no line with {what} within {limit:?} ({e}); {} lines read:\n{}",
                    self.seen.len(),
                    self.seen.join("\n")
                ),
            }
        }
    }

    /// Every line, up to the end of the output (the process closed it, e.g.
    /// by exiting). Panics if it has not ended within `limit`.
    #[track_caller]
    pub fn all(mut self, limit: Duration) -> Vec<String> {
        let until = Instant::now() + limit;
        loop {
            let left = until.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(line) => self.seen.push(line),
                Err(mpsc::RecvTimeoutError::Disconnected) => return self.seen,
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    panic!("output still open after {limit:?}")
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_waits_for_a_matching_line_and_keeps_every_line() {
        let mut lines = Lines::read(&b"mode=Approach\nmode=Running t=1\nmode=Done\n"[..]);
        let got = lines.wait_for("Running", Duration::from_secs(5), |l| l.contains("Running"));
        assert_eq!(got, "mode=Running t=1");
        assert_eq!(
            lines.all(Duration::from_secs(5)),
            ["mode=Approach", "mode=Running t=1", "mode=Done"]
        );

        let e = std::panic::catch_unwind(|| {
            Lines::read(&b"a\nb\n"[..]).wait_for("c", Duration::from_secs(5), |l| l == "c")
        })
        .unwrap_err();
        let msg = e.downcast::<String>().unwrap();
        assert!(msg.starts_with("no line with c within 5s"), "{msg}");
        assert!(msg.ends_with("2 lines read:\na\nb"), "{msg}");
    }
}
