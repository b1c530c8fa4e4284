//! The reopen thread of a [`SerialBoard`](super::SerialBoard): opening and
//! configuring the port after a lost link (open(2), termios, the
//! ASYNC_LOW_LATENCY ioctl, and the error message of a failed open) happen
//! here, off the loop's thread, which only asks and polls.
//!
//! Loop and thread talk through two wait-free SPSC rings (`rtrb`), allocated
//! when the thread is spawned: jobs go in (open the port, or close a dropped
//! descriptor, so that a tty's close never holds up the loop either), opened
//! descriptors come back. Asking is a push and an unpark (an atomic and a
//! futex wake); polling is a pop. Neither allocates or waits on a lock.
//!
//! A failed open is logged here (`tracing`, a warning each time the reason
//! changes) and comes back to the loop as `None`, for which it returns a
//! prebuilt error. The thread ends when the `Reopener` is dropped, closing
//! whatever it still holds.

use super::fd_of;
use serialport::{DataBits, FlowControl, Parity, SerialPort, StopBits};
use std::os::fd::{FromRawFd, IntoRawFd, OwnedFd};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::{JoinHandle, Thread};
use std::time::Duration;

/// An opened, configured port.
#[derive(Debug)]
pub(super) struct Port {
    /// The descriptor, non-blocking; closing it is one close(2).
    pub fd: OwnedFd,
    /// Whether ASYNC_LOW_LATENCY is set.
    pub low_latency: bool,
}

/// Opens `path` raw 8N1, no flow control, `O_NONBLOCK`; drops stale input
/// of an earlier session; sets ASYNC_LOW_LATENCY where the driver has it.
pub(super) fn open_port(path: &str, baud: u32) -> serialport::Result<Port> {
    let port = serialport::new(path, baud)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .timeout(Duration::ZERO)
        .open_native()?;
    // Stale bytes of an earlier session would only be dropped later.
    let _ = port.clear(serialport::ClearBuffer::Input);
    // Best effort: a failure only costs latency, never correctness.
    let low_latency = crate::low_latency::set_low_latency(fd_of(&port)).unwrap_or(false);
    // The descriptor taken out of the TTYPort, not a duplicate of it: the
    // TTYPort's drop clears TIOCEXCL on the tty (its close does TIOCNXCL), so
    // dropping it would let another process open the board's port mid-run.
    // `into_raw_fd` forgets the TTYPort (its name, a few bytes, stays
    // allocated: once per open, on this thread), and the loop's thread then
    // holds a plain descriptor that it can drop without the allocator.
    let raw = port.into_raw_fd();
    // SAFETY: `into_raw_fd` hands over the TTYPort's open descriptor and its
    // ownership (the TTYPort is forgotten, so nothing else closes it).
    let fd = unsafe { OwnedFd::from_raw_fd(raw) };
    // serialport clears O_NONBLOCK after its open: without it a write into a
    // full output buffer (a stalled USB bridge, a pty nobody reads) would
    // block the loop instead of returning EAGAIN ("output buffer full").
    nix::fcntl::fcntl(
        &fd,
        nix::fcntl::FcntlArg::F_SETFL(nix::fcntl::OFlag::O_NONBLOCK),
    )
    .map_err(|e| serialport::Error::from(std::io::Error::from(e)))?;
    Ok(Port { fd, low_latency })
}

#[derive(Debug)]
enum Job {
    Open,
    Close(OwnedFd),
}

/// Jobs in flight at most: one open, and the closes of the descriptors
/// dropped since (one per failed session). More are done by the loop itself.
const JOBS: usize = 8;

/// The loop's end of the reopen thread.
#[derive(Debug)]
pub(super) struct Reopener {
    jobs: rtrb::Producer<Job>,
    /// One per open job: the port, or `None` if the open failed.
    opened: rtrb::Consumer<Option<Port>>,
    in_flight: bool,
    thread: Thread,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl Reopener {
    /// Starts the thread that reopens `path` (rdb-serial-reopen).
    pub(super) fn spawn(path: String, baud: u32) -> std::io::Result<Reopener> {
        let (jobs, job_rx) = rtrb::RingBuffer::new(JOBS);
        // Never more than one open in flight: a slot of one never fills.
        let (opened_tx, opened) = rtrb::RingBuffer::new(1);
        let stop = Arc::new(AtomicBool::new(false));
        let stopping = Arc::clone(&stop);
        let handle = std::thread::Builder::new()
            .name("rdb-serial-reopen".into())
            .spawn(move || serve(&path, baud, job_rx, opened_tx, &stopping))?;
        Ok(Reopener {
            jobs,
            opened,
            in_flight: false,
            thread: handle.thread().clone(),
            stop,
            handle: Some(handle),
        })
    }

    /// Asks for one open attempt unless one is in flight; true if asked.
    pub(super) fn request(&mut self) -> bool {
        if self.in_flight || self.jobs.push(Job::Open).is_err() {
            return false;
        }
        self.in_flight = true;
        self.thread.unpark();
        true
    }

    /// The attempt that finished since the last call, if any: `Some(None)`
    /// if it failed (the thread logged why). Never waits.
    pub(super) fn poll(&mut self) -> Option<Option<Port>> {
        let done = self.opened.pop().ok()?;
        self.in_flight = false;
        Some(done)
    }

    /// Closes `fd` on the thread (here if its ring is full).
    pub(super) fn close(&mut self, fd: OwnedFd) {
        if self.jobs.push(Job::Close(fd)).is_ok() {
            self.thread.unpark();
        }
    }
}

impl Drop for Reopener {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        self.thread.unpark();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// The thread: does the jobs in order (a close before the next open, so an
/// exclusive tty is free again), parks when there are none.
fn serve(
    path: &str,
    baud: u32,
    mut jobs: rtrb::Consumer<Job>,
    mut opened: rtrb::Producer<Option<Port>>,
    stop: &AtomicBool,
) {
    let mut last_failure: Option<String> = None;
    while !stop.load(Ordering::Acquire) {
        match jobs.pop() {
            Ok(Job::Close(fd)) => drop(fd),
            Ok(Job::Open) => {
                let port = match open_port(path, baud) {
                    Ok(port) => {
                        if last_failure.take().is_some() {
                            tracing::info!(port = path, "the port can be opened again");
                        }
                        Some(port)
                    }
                    Err(e) => {
                        let why = e.to_string();
                        if last_failure.as_deref() == Some(why.as_str()) {
                            tracing::debug!(port = path, error = why, "cannot reopen the port");
                        } else {
                            tracing::warn!(
                                port = path,
                                error = why,
                                "cannot reopen the port; trying again while the link is down"
                            );
                            last_failure = Some(why);
                        }
                        None
                    }
                };
                // The loop asks once per result: the slot is free.
                let _ = opened.push(port);
            }
            Err(_) => std::thread::park(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nix::fcntl::{fcntl, FcntlArg, OFlag};

    /// The port the loop gets never blocks: O_NONBLOCK is set (serialport
    /// clears it), and the tty stays exclusive.
    #[test]
    fn an_opened_port_is_non_blocking() {
        let pair = nix::pty::openpty(None, None).unwrap();
        let path = nix::unistd::ttyname(&pair.slave).unwrap();
        let port = open_port(path.to_str().unwrap(), 115_200).unwrap();
        let flags = OFlag::from_bits_truncate(fcntl(&port.fd, FcntlArg::F_GETFL).unwrap());
        assert!(flags.contains(OFlag::O_NONBLOCK), "{flags:?}");
        // Writes into the full buffer of a pty nobody reads end in EAGAIN.
        let chunk = [0u8; 4096];
        let full = (0..1000).find_map(|_| match nix::unistd::write(&port.fd, &chunk) {
            Err(nix::errno::Errno::EAGAIN) => Some(()),
            _ => None,
        });
        assert_eq!(full, Some(()), "the writes never saw a full buffer");
    }
}
