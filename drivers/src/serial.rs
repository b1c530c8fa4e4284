//! [`SerialBoard`]: the I/O board on a USB-serial port (or `rdb-sim --pty`).
//!
//! # Blocking and timing
//!
//! - [`SerialBoard::open`] blocks for the handshake: at most
//!   [`SerialConfig::handshake_timeout`] (1 s by default), resending
//!   HELLO_REQUEST every [`SerialConfig::hello_retry`] (100 ms). It does not
//!   send START: the first `read()` or `write()` does, so that the board's
//!   watchdog (armed by START) is fed by the loop's first COMMAND within the
//!   same cycle, however long the host takes between opening the board and
//!   starting its loop (docs/protocol.md section 6).
//! - [`Board::read`] and [`Board::write`] never block: the port is opened
//!   `O_NONBLOCK` and polled with a zero timeout. A `read()` drains every
//!   pending byte (`poll` with a zero timeout and `read`, 4 KiB at a time) and
//!   keeps the newest SAMPLE.
//! - While disconnected, a `read()` asks the board's reopen thread
//!   (`rdb-serial-reopen`, started by [`SerialBoard::open`] when
//!   [`SerialConfig::reconnect`]) for an attempt at most once per
//!   [`SerialConfig::reopen_interval`] (100 ms). That thread does the
//!   `open()`, termios and ASYNC_LOW_LATENCY set-up, and logs a failure; the
//!   calling thread only pushes the request and polls for the opened port
//!   through wait-free rings (`serial/reopen.rs`). Once it is there, a
//!   `read()` sends HELLO_REQUEST and the handshake proceeds over the
//!   following `read()` calls (no waiting inside any call); `read()` returns
//!   `Err(Disconnected)` until it is done, and the next `read()` or `write()`
//!   sends START.
//! - `read()` and `write()` allocate nothing on any path after `open()`, the
//!   errors included: each error they return is built at open (its OS error,
//!   if any, is a number rendered only when displayed). A dropped port's
//!   descriptor is closed by the reopen thread too.
//!
//! # Link rules (docs/protocol.md section 6)
//!
//! - No SAMPLE for [`SerialConfig::lost_link_timeout`] (20 ms): `read()`
//!   returns `Err(Timeout)` (the port stays open, the stream resumes if the
//!   board does).
//! - The port reports EIO/ENODEV/hang-up, or a read returns 0 bytes (a closed
//!   pty): `Err(Disconnected)`, the port is closed and, if
//!   [`SerialConfig::reconnect`], reopened and re-handshaken later.
//! - An unsolicited HELLO or a SAMPLE seq that goes backwards: the board
//!   reset (its outputs are off): `Err(Protocol)`; the driver redoes the
//!   handshake only if [`SerialConfig::rehandshake_on_reset`].
//! - A stale link after SAMPLEs came: the driver asks with HELLO_REQUEST
//!   (at once, then every [`SerialConfig::hello_retry`]) instead of waiting
//!   for a reset's HELLO that may have been lost. A board that answers
//!   twice (asked again at once after the first answer) and sends no SAMPLE
//!   for [`SerialConfig::lost_link_timeout`] after its first answer is idle:
//!   it reset, `Err(Protocol)` as above. One answer is not enough (a link
//!   can stall again right after delivering it), and answers count as such
//!   for [`SerialConfig::handshake_timeout`] after the last request (on a
//!   slow link they queue behind COMMANDs). A board that does not answer
//!   stays a lost link.
//!
//! Low latency: the host writes each COMMAND with one `write()` and never
//! waits for the output to drain. At open the driver sets ASYNC_LOW_LATENCY
//! (TIOCSSERIAL) where the tty driver has it: on FTDI bridges (ftdi_sio) that
//! also sets the USB latency timer to 1 ms instead of 16 ms. CDC-ACM boards
//! and ptys have no such setting and need none ([`SerialBoard::low_latency`]
//! says which case it was).

mod reopen;

use crate::board::{Board, BoardError, ErrorKind, LinkHealth, RawCommand, RawSample, RefusedHello};
use crate::host::RxEvents;
use crate::host::{hello_mismatch, ExpectedBoard, HostLink};
use nix::errno::Errno;
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use nix::time::{clock_gettime, ClockId};
use rdb_protocol::{Frame, Hello, MAX_WIRE_LEN};
use reopen::{open_port, Port, Reopener};
use serialport::TTYPort;
use std::os::fd::{AsFd, AsRawFd, BorrowedFd, OwnedFd};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How SerialBoard opens and watches the port.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SerialConfig {
    /// Device path (`/dev/ttyACM0`, a pty slave, or a symlink to one).
    pub path: String,
    /// Baud rate for a UART bridge (ignored by CDC-ACM and ptys).
    pub baud: u32,
    /// Give up the handshake after this long.
    pub handshake_timeout: Duration,
    /// Resend HELLO_REQUEST this often during the handshake.
    pub hello_retry: Duration,
    /// No SAMPLE for this long is a lost link.
    pub lost_link_timeout: Duration,
    /// Reopen and re-handshake after a disconnect.
    pub reconnect: bool,
    /// At most one reopen attempt per this interval.
    pub reopen_interval: Duration,
    /// Redo the handshake when the board resets (default: no, a reset is a
    /// fault of the run: its magnets dropped).
    pub rehandshake_on_reset: bool,
    /// Board parameters the host expects in HELLO.
    pub expected: ExpectedBoard,
}

impl SerialConfig {
    /// Defaults of docs/protocol.md for the port at `path`.
    pub fn new(path: impl Into<String>) -> Self {
        SerialConfig {
            path: path.into(),
            baud: 921_600,
            handshake_timeout: Duration::from_secs(1),
            hello_retry: Duration::from_millis(100),
            lost_link_timeout: Duration::from_millis(20),
            reconnect: true,
            reopen_interval: Duration::from_millis(100),
            rehandshake_on_reset: false,
            expected: ExpectedBoard::default(),
        }
    }
}

#[derive(Debug)]
enum State {
    /// No port open; `since` is the last open attempt.
    Closed { last_attempt: Option<Instant> },
    /// Port open, waiting for HELLO.
    Handshaking {
        started: Instant,
        last_request: Instant,
    },
    /// HELLO checked; START is sent by the next `read()` or `write()`.
    Ready,
    /// START sent: SAMPLEs flow.
    Streaming,
    /// The handshake failed for a reason that retrying cannot fix (version
    /// or parameter mismatch); every call returns this error.
    Failed(BoardError),
}

/// The I/O board on a serial port. See the module docs for timing.
#[derive(Debug)]
pub struct SerialBoard {
    config: SerialConfig,
    port: Option<OwnedFd>,
    /// The reopen thread (with [`SerialConfig::reconnect`]).
    reopen: Option<Reopener>,
    state: State,
    host: HostLink,
    hello: Option<Hello>,
    /// The HELLO of the last session, kept across a reconnect (`hello` is
    /// cleared with the port): a board that answers with another is kept in
    /// `LinkHealth::refused_hello`, for the reporting side to name.
    last_session_hello: Option<Hello>,
    last_sample: Option<Instant>,
    /// Time of the first read in the current streaming session without any
    /// sample yet (for the lost-link timeout right after START).
    streaming_since: Option<Instant>,
    /// A previous write was cut short: start the next with a 0x00.
    need_delimiter: bool,
    /// The HELLO_REQUESTs asking a stale link's board whether it reset.
    probe: Option<Probe>,
    sessions: u64,
    low_latency: bool,
    buf: Box<[u8; 4096]>,
    msg: Messages,
}

/// Asking a stale link's board for its HELLO (docs/protocol.md section 6).
#[derive(Debug, Clone, Copy)]
struct Probe {
    /// When the newest HELLO_REQUEST went out.
    last_request: Instant,
    /// When the board answered without a SAMPLE after it (idle, so far).
    /// Whether it answered twice with no SAMPLE between is the host link's
    /// count ([`HostLink::idle_answers`]): a reset board answers every
    /// request and streams nothing, a board whose link stalls again right
    /// after one answer does not answer twice.
    idle_since: Option<Instant>,
    /// Ask again at the next read, without waiting for `hello_retry`: the
    /// first idle answer came, the second decides.
    ask_again: bool,
}

/// Every error `read()`/`write()` return, built once at open so that those
/// calls do not allocate (an OS error rides along as a number).
#[derive(Debug)]
struct Messages {
    closed: Arc<str>,
    reopen_failed: Arc<str>,
    handshaking: Arc<str>,
    not_streaming: Arc<str>,
    lost_link: Arc<str>,
    no_hello: Arc<str>,
    refused_reconnect: Arc<str>,
    reset_hello: Arc<str>,
    reset_backwards: Arc<str>,
    reset_idle: Arc<str>,
    poll_failed: Arc<str>,
    hung_up: Arc<str>,
    closed_by_peer: Arc<str>,
    read_failed: Arc<str>,
    write_failed: Arc<str>,
    output_full: Arc<str>,
}

impl Messages {
    fn new(config: &SerialConfig) -> Messages {
        let on_port = |what: &str| Arc::from(format!("{}: {what}", config.path));
        Messages {
            closed: on_port("port closed, reconnect pending"),
            reopen_failed: on_port(&format!(
                "cannot open the port (the reopen thread logs why), trying again every {} ms",
                config.reopen_interval.as_millis()
            )),
            handshaking: on_port("port reopened, handshake in progress"),
            not_streaming: on_port("not streaming, COMMAND dropped"),
            lost_link: on_port(&format!(
                "no SAMPLE for {} ms or more: link lost",
                config.lost_link_timeout.as_millis()
            )),
            no_hello: on_port(&format!(
                "no HELLO within {} ms of HELLO_REQUEST: is a board (or rdb-sim) on this port?",
                config.handshake_timeout.as_millis()
            )),
            refused_reconnect: on_port(
                "the board answered the reconnect with a HELLO that does not fit the \
                 configuration: refused (LinkHealth::refused_hello holds both HELLOs)",
            ),
            reset_hello: on_port(
                "unsolicited HELLO: the board reset (outputs off, magnets released)",
            ),
            reset_backwards: on_port(
                "SAMPLE seq went backwards: the board reset (outputs off, magnets released)",
            ),
            reset_idle: on_port(&format!(
                "the board answered HELLO_REQUEST on the stale link and sent no SAMPLE for \
                 {} ms: it is idle, it reset and its HELLO was lost (outputs off, magnets \
                 released)",
                config.lost_link_timeout.as_millis()
            )),
            poll_failed: on_port("poll failed"),
            hung_up: on_port("port hung up"),
            closed_by_peer: on_port("read returned 0 bytes: the other end closed"),
            read_failed: on_port("read failed"),
            write_failed: on_port("write failed"),
            output_full: on_port("output buffer full, frame dropped"),
        }
    }
}

/// The port's descriptor, borrowed from the port (serialport 4 implements
/// `AsRawFd` for TTYPort but not `AsFd`).
fn fd_of(port: &TTYPort) -> BorrowedFd<'_> {
    // SAFETY: the TTYPort owns this descriptor and closes it only on drop; the
    // BorrowedFd borrows the port, so the port cannot be dropped or replaced,
    // and the descriptor stays open, while the borrow lives.
    unsafe { BorrowedFd::borrow_raw(port.as_raw_fd()) }
}

/// The open port's descriptor, if a port is open.
fn port_fd(port: &Option<OwnedFd>) -> Option<BorrowedFd<'_>> {
    port.as_ref().map(AsFd::as_fd)
}

/// A prebuilt error caused by the OS error `errno`.
fn os_error(kind: ErrorKind, message: &Arc<str>, errno: Errno) -> BoardError {
    BoardError::shared(kind, message).with_os_error(errno as i32)
}

impl SerialBoard {
    /// Opens the port and does the handshake (blocks up to
    /// `config.handshake_timeout`). Errors name the port and what failed:
    /// cannot open (Disconnected), no HELLO (Timeout), version or
    /// parameter mismatch (Protocol).
    pub fn open(config: SerialConfig) -> Result<SerialBoard, BoardError> {
        let mut board = SerialBoard {
            port: None,
            reopen: None,
            state: State::Closed { last_attempt: None },
            host: HostLink::new(),
            hello: None,
            last_session_hello: None,
            last_sample: None,
            streaming_since: None,
            need_delimiter: false,
            probe: None,
            sessions: 0,
            low_latency: false,
            buf: Box::new([0; 4096]),
            msg: Messages::new(&config),
            config,
        };
        let port = open_port(&board.config.path, board.config.baud)
            .map_err(|e| board.err(ErrorKind::Disconnected, format!("cannot open: {e}")))?;
        board.adopt(port)?;
        loop {
            board.poll_handshake()?;
            if matches!(board.state, State::Ready) {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        if board.config.reconnect {
            let reopen =
                Reopener::spawn(board.config.path.clone(), board.config.baud).map_err(|e| {
                    board.err(
                        ErrorKind::Io,
                        format!("cannot start its reopen thread: {e}"),
                    )
                })?;
            board.reopen = Some(reopen);
        }
        Ok(board)
    }

    /// Sends STOP (PWM to zero, magnets unchanged, board idle) if streaming,
    /// without waiting, and closes the port; later calls return
    /// `Disconnected`. Also done on drop, so a host that exits stops the
    /// board at once instead of after the watchdog timeout.
    pub fn stop(&mut self) -> Result<(), BoardError> {
        if matches!(self.state, State::Failed(_)) {
            return Ok(());
        }
        let sent = if matches!(self.state, State::Streaming) {
            let mut buf = [0u8; MAX_WIRE_LEN + 1];
            let n = HostLink::encode_simple(Frame::Stop, (&mut buf[1..]).try_into().expect("len"));
            // Leading 0x00: ends any partial COMMAND first.
            self.send(&buf[..=n])
        } else {
            Ok(()) // never started: the board is idle already
        };
        self.port = None;
        // Ends the reopen thread, with any port it opened meanwhile.
        self.reopen = None;
        self.host.health.connected = false;
        self.state = State::Failed(BoardError::from_static(
            ErrorKind::Disconnected,
            "stopped: SerialBoard::stop() was called",
        ));
        sent
    }

    /// Whether ASYNC_LOW_LATENCY is set on the port (false on ptys and
    /// CDC-ACM, which have no such setting).
    pub fn low_latency(&self) -> bool {
        self.low_latency
    }

    /// The configuration in use.
    pub fn config(&self) -> &SerialConfig {
        &self.config
    }

    fn err(&self, kind: ErrorKind, what: impl std::fmt::Display) -> BoardError {
        BoardError::new(kind, format!("{}: {what}", self.config.path))
    }

    /// Takes an opened port and sends 0x00 + HELLO_REQUEST: the handshake
    /// begins.
    fn adopt(&mut self, port: Port) -> Result<(), BoardError> {
        let now = Instant::now();
        self.low_latency = port.low_latency;
        self.port = Some(port.fd);
        self.host.reset_session();
        self.probe = None;
        self.hello = None;
        self.state = State::Handshaking {
            started: now,
            last_request: now,
        };
        self.send_hello_request()
    }

    /// Closes the port, on the reopen thread if there is one.
    fn close_port(&mut self) {
        if let Some(fd) = self.port.take() {
            match &mut self.reopen {
                Some(reopen) => reopen.close(fd),
                None => drop(fd),
            }
        }
    }

    /// While the port is closed: takes a port the reopen thread opened, or
    /// asks it for one if an attempt is due. Never waits; returns what
    /// `read()` returns meanwhile.
    fn poll_reopen(&mut self, last_attempt: Option<Instant>) -> BoardError {
        let Some(reopen) = self.reopen.as_mut() else {
            return BoardError::shared(ErrorKind::Disconnected, &self.msg.closed);
        };
        match reopen.poll() {
            Some(Some(port)) => {
                return match self.adopt(port) {
                    Ok(()) => BoardError::shared(ErrorKind::Disconnected, &self.msg.handshaking),
                    Err(e) => e,
                }
            }
            Some(None) => {
                return BoardError::shared(ErrorKind::Disconnected, &self.msg.reopen_failed)
            }
            None => {}
        }
        let due = last_attempt.is_none_or(|t| t.elapsed() >= self.config.reopen_interval);
        if due && reopen.request() {
            self.state = State::Closed {
                last_attempt: Some(Instant::now()),
            };
        }
        BoardError::shared(ErrorKind::Disconnected, &self.msg.closed)
    }

    fn send_hello_request(&mut self) -> Result<(), BoardError> {
        let mut out = [0u8; MAX_WIRE_LEN + 1];
        let n = HostLink::encode_hello_request(&mut out);
        self.send(&out[..n])
    }

    /// Sends one encoded frame, preceded by a 0x00 if the last write was cut
    /// short (it ends the board's partial frame, which would otherwise
    /// swallow this one).
    fn send_frame(&mut self, frame: &[u8]) -> Result<(), BoardError> {
        let mut buf = [0u8; MAX_WIRE_LEN + 1];
        buf[1..=frame.len()].copy_from_slice(frame);
        let start = usize::from(!self.need_delimiter);
        self.need_delimiter = false;
        self.send(&buf[start..=frame.len()])
    }

    /// Writes all of `bytes` or fails; a partial write sets `need_delimiter`.
    /// One non-blocking `write()` (plus retries on EINTR and short writes);
    /// never waits for the port to become writable.
    fn send(&mut self, bytes: &[u8]) -> Result<(), BoardError> {
        let Some(fd) = port_fd(&self.port) else {
            return Err(BoardError::shared(
                ErrorKind::Disconnected,
                &self.msg.closed,
            ));
        };
        let mut off = 0;
        let mut failure = None;
        while off < bytes.len() {
            match nix::unistd::write(fd, &bytes[off..]) {
                Ok(0) | Err(Errno::EAGAIN) => break,
                Ok(n) => off += n,
                Err(Errno::EINTR) => {}
                Err(e) => {
                    failure = Some(e);
                    break;
                }
            }
        }
        if let Some(e) = failure {
            self.drop_port();
            return Err(os_error(ErrorKind::Disconnected, &self.msg.write_failed, e));
        }
        if off < bytes.len() {
            self.need_delimiter = off > 0;
            return Err(BoardError::shared(
                ErrorKind::Timeout,
                &self.msg.output_full,
            ));
        }
        Ok(())
    }

    fn drop_port(&mut self) {
        self.close_port();
        self.host.health.connected = false;
        self.streaming_since = None;
        self.state = State::Closed {
            last_attempt: Some(Instant::now()),
        };
    }

    /// Reads every pending byte into the host decoder. Returns the events.
    ///
    /// `poll(0)` then `read()` on the non-blocking descriptor, repeated while
    /// a read fills the whole buffer. Allocation-free on every path, the
    /// failures included (serialport's own `Read` boxes an `io::Error` for
    /// every empty read, so it is not used here).
    fn drain(&mut self) -> Result<(bool, RxEvents), BoardError> {
        let mut got = false;
        let mut events = RxEvents::default();
        let failure = loop {
            let Some(fd) = port_fd(&self.port) else {
                return Err(BoardError::shared(
                    ErrorKind::Disconnected,
                    &self.msg.closed,
                ));
            };
            let mut pfd = [PollFd::new(fd, PollFlags::POLLIN)];
            match poll(&mut pfd, PollTimeout::ZERO) {
                Ok(0) => return Ok((got, events)),
                Ok(_) => {}
                Err(Errno::EINTR) => continue,
                Err(e) => break os_error(ErrorKind::Disconnected, &self.msg.poll_failed, e),
            }
            let revents = pfd[0].revents().unwrap_or(PollFlags::empty());
            if !revents.contains(PollFlags::POLLIN) {
                // POLLHUP, POLLERR or POLLNVAL without data.
                break BoardError::shared(ErrorKind::Disconnected, &self.msg.hung_up);
            }
            match nix::unistd::read(fd, &mut self.buf[..]) {
                Ok(0) => {
                    break BoardError::shared(ErrorKind::Disconnected, &self.msg.closed_by_peer)
                }
                Ok(n) => {
                    // The board-clock estimate's host time: CLOCK_MONOTONIC,
                    // the loop's clock (a vDSO call, no allocation).
                    if let Ok(t) = clock_gettime(ClockId::CLOCK_MONOTONIC) {
                        let us = t.tv_sec() as u64 * 1_000_000 + t.tv_nsec() as u64 / 1000;
                        self.host.set_rx_time_us(us);
                    }
                    let (g, ev) = self.host.on_bytes(&self.buf[..n]);
                    got |= g;
                    events.unsolicited_hello |= ev.unsolicited_hello;
                    events.backwards |= ev.backwards;
                    events.answered_hello |= ev.answered_hello;
                    if n < self.buf.len() {
                        return Ok((got, events));
                    }
                }
                Err(Errno::EAGAIN) => return Ok((got, events)),
                Err(Errno::EINTR) => {}
                // EIO (a pty whose master closed), ENODEV/ENXIO (USB unplugged).
                Err(e) => break os_error(ErrorKind::Disconnected, &self.msg.read_failed, e),
            }
        };
        self.drop_port();
        Err(failure)
    }

    /// After the handshake: sends START and begins the session. Called by
    /// the first `read()` or `write()`, so the board's watchdog, armed by
    /// START, is fed by the loop's COMMAND of the same cycle.
    fn start_streaming(&mut self) -> Result<(), BoardError> {
        let mut frame = [0u8; MAX_WIRE_LEN];
        let n = HostLink::encode_simple(Frame::Start, &mut frame);
        self.send_frame(&frame[..n])?;
        self.host.discard_samples();
        self.probe = None;
        self.state = State::Streaming;
        self.streaming_since = Some(Instant::now());
        self.last_sample = None;
        Ok(())
    }

    /// On a stale link of a session that streamed: sends HELLO_REQUEST if
    /// none went out for [`SerialConfig::hello_retry`], so that a board
    /// which reset answers even if its own HELLO was lost.
    fn ask_stale_board(&mut self, now: Instant) -> Result<(), BoardError> {
        if !self.host.has_streamed() {
            return Ok(()); // nothing to tell a reset from (or already told)
        }
        let due = self.probe.is_none_or(|p| {
            p.ask_again || now.duration_since(p.last_request) >= self.config.hello_retry
        });
        if !due {
            return Ok(());
        }
        self.host.expect_hello(true);
        // A request that does not go out (the output full, as on a slow
        // link) is tried again at the next read; the link's own error
        // stands either way.
        let sent = self.send_hello_request().is_ok();
        let before = self.probe;
        self.probe = Some(Probe {
            last_request: if sent {
                now
            } else {
                before.map_or(
                    now.checked_sub(self.config.hello_retry).unwrap_or(now),
                    |p| p.last_request,
                )
            },
            idle_since: before.and_then(|p| p.idle_since),
            ask_again: !sent && before.is_some_and(|p| p.ask_again),
        });
        Ok(())
    }

    /// After a drain while asking: whether the board is idle, i.e. it reset:
    /// it answered twice with no SAMPLE between or after, and has sent none
    /// for the lost-link timeout since the first answer. (One answer is not
    /// enough: a link that stalls again right after delivering it looks the
    /// same for a while.) Stops asking once SAMPLEs flow and a late answer
    /// can no longer come: a handshake timeout after the last request, since
    /// on a slow link (a full pty, an emulated UART) the answer queues
    /// behind COMMANDs.
    fn board_answered_idle(&mut self, got_sample: bool, answered: bool, now: Instant) -> bool {
        let Some(probe) = self.probe.as_mut() else {
            return false;
        };
        let answers = self.host.idle_answers();
        if answers == 0 {
            probe.idle_since = None;
            probe.ask_again = false;
            if got_sample && now.duration_since(probe.last_request) >= self.config.handshake_timeout
            {
                self.probe = None;
                self.host.expect_hello(false);
            }
            return false;
        }
        if got_sample {
            // This read's answers came after its SAMPLE: the wait starts now.
            probe.idle_since = None;
        }
        let since = *probe.idle_since.get_or_insert(now);
        if answered {
            probe.ask_again = answers == 1;
        }
        answers >= 2 && now.duration_since(since) >= self.config.lost_link_timeout
    }

    /// One step of the handshake: drain, check for HELLO, resend the
    /// request, time out. Never waits.
    fn poll_handshake(&mut self) -> Result<(), BoardError> {
        let State::Handshaking {
            started,
            last_request,
        } = self.state
        else {
            return Ok(());
        };
        self.drain()?;
        if let Some(h) = self.host.last_hello() {
            if let Some(mismatch) = hello_mismatch(&h, &self.config.expected) {
                let e = match self.last_session_hello {
                    Some(before) => {
                        // A reconnect, on the loop's thread: the prebuilt
                        // error; what differed is logged by whoever reports
                        // the run.
                        self.host.health.refused_hello = Some(RefusedHello { before, after: h });
                        BoardError::shared(ErrorKind::Protocol, &self.msg.refused_reconnect)
                    }
                    // At open: the message names the parameter and values.
                    None => self.err(ErrorKind::Protocol, mismatch),
                };
                self.state = State::Failed(e.clone());
                self.close_port();
                return Err(e);
            }
            self.hello = Some(h);
            self.last_session_hello = Some(h);
            self.state = State::Ready;
            self.host.health.connected = true;
            if self.sessions > 0 {
                self.host.health.reconnects += 1;
            }
            self.sessions += 1;
            return Ok(());
        }
        let now = Instant::now();
        if now.duration_since(started) >= self.config.handshake_timeout {
            self.drop_port();
            return Err(BoardError::shared(ErrorKind::Timeout, &self.msg.no_hello));
        }
        if now.duration_since(last_request) >= self.config.hello_retry {
            self.state = State::Handshaking {
                started,
                last_request: now,
            };
            self.send_hello_request()?;
        }
        Ok(())
    }
}

impl Drop for SerialBoard {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

impl Board for SerialBoard {
    /// Never blocks; see the module docs. While the link is down, returns
    /// `Err(Disconnected)` (and has the port reopened at most every 100 ms).
    fn read(&mut self) -> Result<Option<RawSample>, BoardError> {
        match &self.state {
            State::Failed(e) => return Err(e.clone()),
            &State::Closed { last_attempt } => return Err(self.poll_reopen(last_attempt)),
            State::Handshaking { .. } => {
                self.poll_handshake()?;
                return Err(BoardError::shared(
                    ErrorKind::Disconnected,
                    &self.msg.handshaking,
                ));
            }
            State::Ready => self.start_streaming()?,
            State::Streaming => {}
        }
        let (got, events) = self.drain()?;
        let now = Instant::now();
        if got {
            self.last_sample = Some(now);
            self.host.health.connected = true;
        }
        let idle = self.board_answered_idle(got, events.answered_hello, now);
        if events.unsolicited_hello || events.backwards || idle {
            if events.unsolicited_hello || idle {
                self.host.health.board_resets += 1;
            }
            self.probe = None;
            self.host.discard_samples();
            if self.config.rehandshake_on_reset {
                self.state = State::Handshaking {
                    started: now,
                    last_request: now,
                };
                self.send_hello_request()?;
            }
            let reset = if idle {
                &self.msg.reset_idle
            } else if events.unsolicited_hello {
                &self.msg.reset_hello
            } else {
                &self.msg.reset_backwards
            };
            return Err(BoardError::shared(ErrorKind::Protocol, reset));
        }
        if let Some(s) = self.host.take_sample() {
            return Ok(Some(s));
        }
        let since = self.last_sample.or(self.streaming_since).unwrap_or(now);
        let age = now.duration_since(since);
        if age >= self.config.lost_link_timeout {
            self.host.health.connected = false;
            self.ask_stale_board(now)?;
            return Err(BoardError::shared(ErrorKind::Timeout, &self.msg.lost_link));
        }
        Ok(None)
    }

    /// One `write()` of the encoded COMMAND, no waiting (preceded by START
    /// if this is the session's first call). Fails with Disconnected while
    /// the link is down, with Timeout if the output buffer is full (the
    /// COMMAND is dropped; the board's watchdog covers it).
    fn write(&mut self, cmd: &RawCommand) -> Result<(), BoardError> {
        match &self.state {
            State::Streaming => {}
            State::Ready => self.start_streaming()?,
            State::Failed(e) => return Err(e.clone()),
            _ => {
                return Err(BoardError::shared(
                    ErrorKind::Disconnected,
                    &self.msg.not_streaming,
                ))
            }
        }
        let mut frame = [0u8; MAX_WIRE_LEN];
        let n = self.host.encode_command(cmd, &mut frame);
        self.send_frame(&frame[..n])
    }

    fn health(&self) -> LinkHealth {
        let mut h = self.host.health;
        h.connected = h.connected && matches!(self.state, State::Ready | State::Streaming);
        h.last_sample_age = self.last_sample.map(|t| t.elapsed());
        h
    }

    fn hello(&self) -> Option<Hello> {
        self.hello
    }
}
