//! The host's side of the protocol, shared by every byte-stream board: decode
//! what the board sent, keep the newest SAMPLE, count gaps and errors, number
//! and encode COMMANDs. No I/O here: the boards move the bytes.

use crate::board::{BoardError, ErrorKind, LinkHealth, RawCommand, RawSample};
use crate::latency::LatencyTracker;
use rdb_protocol::{
    Command, DecodeError, Decoder, Frame, Hello, HelloRequest, MagnetPolicy, ProtocolVersion,
    SeqEvent, SeqTracker, StatusFlags, MAX_WIRE_LEN,
};

/// Status bits that report events (cleared by the board once sent), and the
/// hardware faults the reference endpoint latches like them
/// (docs/protocol.md section 5): these are OR-ed over SAMPLEs superseded
/// before a read, so none is lost.
const EVENT_FLAGS: StatusFlags = StatusFlags::from_bits(
    StatusFlags::SUPPLY_FAULT.bits()
        | StatusFlags::MAGNET_FAULT.bits()
        | StatusFlags::ADC_OVERRUN.bits()
        | StatusFlags::RX_CRC_ERROR.bits()
        | StatusFlags::RX_FRAME_ERROR.bits()
        | StatusFlags::TX_OVERRUN.bits()
        | StatusFlags::DUTY_CLAMPED.bits(),
);

/// What `on_bytes` saw besides SAMPLEs.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct RxEvents {
    /// A HELLO arrived after a SAMPLE of the current session: the board
    /// reset. (HELLOs before the session's first SAMPLE answer our own
    /// HELLO_REQUESTs, e.g. a retry that crossed the first answer.)
    pub unsolicited_hello: bool,
    /// The board's seq went backwards: it reset.
    pub backwards: bool,
    /// A HELLO arrived after a SAMPLE of the session while the host was
    /// asking for one ([`HostLink::expect_hello`]): an answer, not a reset.
    pub answered_hello: bool,
}

/// The host's half of one link: decoder, sequence tracking, COMMAND numbering.
#[derive(Debug)]
pub struct HostLink {
    decoder: Decoder,
    seq: SeqTracker,
    /// Newest SAMPLE not yet returned by `take_sample`.
    pending: Option<RawSample>,
    /// Events OR-ed over superseded samples since the last take.
    pending_events: StatusFlags,
    received_since: u32,
    lost_since: u32,
    last_hello: Option<Hello>,
    newest_seq: u32,
    /// SAMPLEs decoded since the session (re)started.
    session_samples: u64,
    cmd_seq: u32,
    /// The host sent a HELLO_REQUEST mid-session (a stale link): HELLOs are
    /// answers, not resets.
    expecting_hello: bool,
    /// Answering HELLOs since the last SAMPLE: the board may be idle.
    idle_answers: u8,
    /// Control latency and the board clock, from every frame decoded.
    latency: LatencyTracker,
    /// Host time of the bytes `on_bytes` is given, µs ([`HostLink::set_rx_time_us`]).
    rx_host_us: Option<u64>,
    /// The link's counters, as [`Board::health`](crate::Board::health) reports them.
    pub health: LinkHealth,
}

impl Default for HostLink {
    fn default() -> Self {
        HostLink::new()
    }
}

impl HostLink {
    /// A link before any byte: no session, counters zero.
    pub fn new() -> Self {
        HostLink {
            decoder: Decoder::new(),
            seq: SeqTracker::new(),
            pending: None,
            pending_events: StatusFlags::empty(),
            received_since: 0,
            lost_since: 0,
            last_hello: None,
            newest_seq: 0,
            session_samples: 0,
            cmd_seq: 0,
            expecting_hello: false,
            idle_answers: 0,
            latency: LatencyTracker::new(),
            rx_host_us: None,
            health: LinkHealth::default(),
        }
    }

    /// Forget the stream position and any partial frame (new session or
    /// reconnect); counters are kept.
    pub fn reset_session(&mut self) {
        self.decoder.reset();
        self.seq.reset();
        self.pending = None;
        self.pending_events = StatusFlags::empty();
        self.received_since = 0;
        self.lost_since = 0;
        self.last_hello = None;
        self.session_samples = 0;
        self.latency.reset_session();
        self.health.latency = self.latency.figure();
        self.expect_hello(false);
    }

    /// The host time, µs on any steady clock, at which the bytes next given
    /// to [`on_bytes`](Self::on_bytes) were read: the board-clock estimate
    /// compares it with the SAMPLEs' board time. Without it, no estimate.
    pub fn set_rx_time_us(&mut self, host_us: u64) {
        self.rx_host_us = Some(host_us);
    }

    /// Whether HELLOs that come mid-session answer the host's own
    /// HELLO_REQUEST (sent because the link went stale) rather than
    /// announce a reset. Turning it off forgets an unmatched answer.
    pub fn expect_hello(&mut self, on: bool) {
        self.expecting_hello = on;
        if !on {
            self.idle_answers = 0;
        }
    }

    /// Whether the session has had a SAMPLE (it streamed since START).
    pub fn has_streamed(&self) -> bool {
        self.session_samples > 0
    }

    /// Answering HELLOs since the last SAMPLE, counted frame by frame (so a
    /// SAMPLE between two answers in one read is seen). A streaming board
    /// sends a SAMPLE between and after its answers (docs/protocol.md
    /// section 6); a reset board answers every request and streams nothing.
    pub fn idle_answers(&self) -> u8 {
        self.idle_answers
    }

    /// The newest HELLO received, if any (the board's parameters).
    pub fn last_hello(&self) -> Option<Hello> {
        self.last_hello
    }

    /// Decodes received bytes. Returns whether any SAMPLE arrived, and the
    /// other events.
    pub fn on_bytes(&mut self, bytes: &[u8]) -> (bool, RxEvents) {
        let mut got_sample = false;
        let mut ev = RxEvents::default();
        for &b in bytes {
            let Some(result) = self.decoder.push(b) else {
                continue;
            };
            match result {
                Ok(frame @ (Frame::Sample(_) | Frame::SampleTimed(_))) => {
                    let Some((s, applied_us)) = frame.sample() else {
                        continue;
                    };
                    // A count the announced converter cannot give (docs/
                    // protocol.md section 4: below 2^adc_bits) is no reading:
                    // counted as a frame error and dropped, so a board that
                    // sends only such is a silent link, not a driven one.
                    let bits = self
                        .last_hello
                        .map_or(rdb_protocol::ADC_BITS, |h| h.adc_bits);
                    let limit = 1u32 << bits.min(16);
                    let adc = &s.adc;
                    let mut counts = adc.pots.iter().chain([&adc.motor_shunt, &adc.magnet_shunt]);
                    if counts.any(|&c| u32::from(c) >= limit) {
                        self.health.frame_errors += 1;
                        continue;
                    }
                    self.health.samples_received += 1;
                    let order = self.seq.observe(s.seq);
                    if order == SeqEvent::Duplicate {
                        // The same SAMPLE again (a board or adapter that
                        // repeats itself): not news. Taken as fresh, a
                        // board stuck on one SAMPLE would be driven on
                        // frozen readings while the link looked alive.
                        self.health.duplicates += 1;
                        // Stuck, not idle: it streams, so its answers to a
                        // HELLO_REQUEST do not say it reset.
                        self.idle_answers = 0;
                        continue;
                    }
                    self.latency.on_sample(
                        s.seq,
                        s.board_time_us,
                        s.last_command_seq,
                        applied_us,
                        self.rx_host_us,
                    );
                    self.health.latency = self.latency.figure();
                    got_sample = true;
                    self.session_samples += 1;
                    self.idle_answers = 0;
                    match order {
                        SeqEvent::First | SeqEvent::InOrder | SeqEvent::Duplicate => {}
                        SeqEvent::Gap { lost } => {
                            self.health.samples_lost += u64::from(lost);
                            self.lost_since = self.lost_since.saturating_add(lost);
                        }
                        SeqEvent::Backwards => {
                            self.health.board_resets += 1;
                            ev.backwards = true;
                        }
                    }
                    if let Some(old) = self.pending {
                        self.pending_events |= old.status & EVENT_FLAGS;
                    }
                    self.received_since = self.received_since.saturating_add(1);
                    self.newest_seq = s.seq;
                    self.pending = Some(RawSample {
                        seq: s.seq,
                        board_time_us: s.board_time_us,
                        pots: s.adc.pots,
                        motor_shunt: s.adc.motor_shunt,
                        magnet_shunt: s.adc.magnet_shunt,
                        status: s.status,
                        last_command_seq: s.last_command_seq,
                        received: 0,
                        lost: 0,
                    });
                }
                Ok(Frame::Hello(h)) => {
                    self.last_hello = Some(h);
                    if self.session_samples > 0 && self.expecting_hello {
                        ev.answered_hello = true;
                        self.idle_answers = self.idle_answers.saturating_add(1);
                    } else if self.session_samples > 0 {
                        ev.unsolicited_hello = true;
                    }
                }
                Ok(_) => self.health.frame_errors += 1, // a host→board frame: echo?
                Err(DecodeError::Crc { .. }) => self.health.crc_errors += 1,
                Err(_) => self.health.frame_errors += 1,
            }
        }
        (got_sample, ev)
    }

    /// The newest SAMPLE since the previous take, with the counts.
    pub fn take_sample(&mut self) -> Option<RawSample> {
        let mut s = self.pending.take()?;
        s.status |= self.pending_events;
        s.received = self.received_since;
        s.lost = self.lost_since;
        self.pending_events = StatusFlags::empty();
        self.received_since = 0;
        self.lost_since = 0;
        Some(s)
    }

    /// Drops any SAMPLE waiting (e.g. from an earlier session) and starts a
    /// new session (after START).
    pub fn discard_samples(&mut self) {
        self.session_samples = 0;
        self.expect_hello(false);
        self.pending = None;
        self.pending_events = StatusFlags::empty();
        self.received_since = 0;
        self.lost_since = 0;
        self.seq.reset();
        self.latency.reset_session();
        self.health.latency = self.latency.figure();
    }

    /// Encodes the next COMMAND; returns the wire length.
    pub fn encode_command(&mut self, cmd: &RawCommand, out: &mut [u8; MAX_WIRE_LEN]) -> usize {
        self.cmd_seq = self.cmd_seq.wrapping_add(1);
        if self.cmd_seq == 0 {
            self.cmd_seq = 1; // 0 means "none" in last_command_seq
        }
        self.latency.on_command(self.cmd_seq);
        let frame = Frame::Command(Command {
            seq: self.cmd_seq,
            duty: cmd.duty,
            magnets: cmd.magnets.known(),
            last_sample_seq: self.newest_seq,
        });
        self.health.commands_sent += 1;
        frame.encode(out).expect("MAX_WIRE_LEN holds every frame")
    }

    /// A leading 0x00 and a HELLO_REQUEST, ready to send; returns the length.
    pub fn encode_hello_request(out: &mut [u8; MAX_WIRE_LEN + 1]) -> usize {
        out[0] = 0;
        let frame = Frame::HelloRequest(HelloRequest {
            version: ProtocolVersion::CURRENT,
        });
        let mut buf = [0u8; MAX_WIRE_LEN];
        let n = frame.encode(&mut buf).expect("fits");
        out[1..=n].copy_from_slice(&buf[..n]);
        n + 1
    }

    /// Encodes a frame without payload state (START, STOP, …) into `out`;
    /// returns its length.
    pub fn encode_simple(frame: Frame, out: &mut [u8; MAX_WIRE_LEN]) -> usize {
        frame.encode(out).expect("fits")
    }
}

/// Checks a HELLO against what the host expects: same major version, and the
/// parameters the host's configuration assumes. A mismatch is a Protocol
/// error naming the parameter, the board's value and the expected one.
pub fn check_hello(hello: &Hello, expected: &ExpectedBoard) -> Result<(), BoardError> {
    match hello_mismatch(hello, expected) {
        Some(m) => Err(BoardError::new(ErrorKind::Protocol, m.to_string())),
        None => Ok(()),
    }
}

/// Why a HELLO does not fit the host's configuration ([`hello_mismatch`]);
/// its `Display` is [`check_hello`]'s message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HelloMismatch {
    /// The board's major protocol version is not the host's.
    Version {
        /// The board's major version.
        major: u8,
        /// The board's minor version.
        minor: u8,
    },
    /// A parameter the configuration assumes has another value.
    Parameter {
        /// The HELLO field.
        name: &'static str,
        /// The board's value.
        got: u32,
        /// The configuration's value.
        want: u32,
        /// What the parameter is for, ` (…)`.
        what: &'static str,
    },
    /// The board's watchdog is outside the accepted range.
    Watchdog {
        /// The board's `watchdog_timeout_ms`.
        got: u16,
        /// Shortest accepted.
        min: u16,
        /// Longest accepted.
        max: u16,
    },
}

/// [`check_hello`]'s check without building its message: allocation-free,
/// for a HELLO answered on the loop's thread (a reconnect).
pub fn hello_mismatch(hello: &Hello, expected: &ExpectedBoard) -> Option<HelloMismatch> {
    if !hello.version.is_compatible_with(ProtocolVersion::CURRENT) {
        return Some(HelloMismatch::Version {
            major: hello.version.major,
            minor: hello.version.minor,
        });
    }
    let checks = [
        (
            "adc_bits",
            u32::from(hello.adc_bits),
            u32::from(expected.adc_bits),
            " (calibration.adc_bits: the counts would be scaled for another converter)",
        ),
        (
            "pwm_full_scale",
            u32::from(hello.pwm_full_scale),
            u32::from(expected.pwm_full_scale),
            " (the duty that means 100 %)",
        ),
        (
            "sample_period_us",
            u32::from(hello.sample_period_us),
            u32::from(expected.sample_period_us),
            " (the host's loop period)",
        ),
    ];
    for (name, got, want, what) in checks {
        if got != want {
            return Some(HelloMismatch::Parameter {
                name,
                got,
                want,
                what,
            });
        }
    }
    let (min, max) = (expected.watchdog_min_ms, expected.watchdog_max_ms);
    let got = hello.watchdog_timeout_ms;
    (!(min..=max).contains(&got)).then_some(HelloMismatch::Watchdog { got, min, max })
}

impl std::fmt::Display for HelloMismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            HelloMismatch::Version { major, minor } => write!(
                f,
                "board speaks protocol {major}.{minor}, host speaks {}.{}: major versions differ",
                ProtocolVersion::CURRENT.major,
                ProtocolVersion::CURRENT.minor
            ),
            HelloMismatch::Parameter {
                name,
                got,
                want,
                what,
            } => write!(
                f,
                "board announces {name} = {got}, the host's configuration expects {want}{what}"
            ),
            HelloMismatch::Watchdog { got, min, max } => write!(
                f,
                "board announces watchdog_timeout_ms = {got}, the host's configuration accepts \
                 {min}..={max}: a shorter watchdog trips whenever the host's loop wakes a few ms \
                 late, a longer one drives the motors on after the host has given the link up"
            ),
        }
    }
}

/// What differs between the HELLO of an earlier session and the one a
/// board answered a reconnect with, field by field (`adc_bits 12 -> 16,
/// board_id 0x1 -> 0x2`); empty when they are equal.
pub fn hello_differences(before: &Hello, after: &Hello) -> String {
    let field = |name: &str, show: fn(&Hello) -> String| {
        let (b, a) = (show(before), show(after));
        (b != a).then(|| format!("{name} {b} -> {a}"))
    };
    [
        field("version", |h| {
            format!("{}.{}", h.version.major, h.version.minor)
        }),
        field("adc_bits", |h| h.adc_bits.to_string()),
        field("magnet_policy", |h| format!("{:?}", h.magnet_policy)),
        field("pwm_full_scale", |h| h.pwm_full_scale.to_string()),
        field("sample_period_us", |h| h.sample_period_us.to_string()),
        field("watchdog_timeout_ms", |h| h.watchdog_timeout_ms.to_string()),
        field("board_id", |h| format!("{:#x}", h.board_id)),
    ]
    .into_iter()
    .flatten()
    .collect::<Vec<_>>()
    .join(", ")
}

/// What the host must tell the operator about a HELLO it accepted, if
/// anything: a magnet policy it does not know (a newer minor version) means
/// the magnets may drop when the board's watchdog trips (docs/protocol.md
/// sections 4 and 10).
pub fn hello_warning(hello: &Hello) -> Option<String> {
    match hello.magnet_policy {
        MagnetPolicy::KeepLast | MagnetPolicy::Release => None,
        MagnetPolicy::Unknown(v) => Some(format!(
            "board announces magnet_policy {v}, which this host does not know (0 keep, 1 \
             release): assume the magnets may drop when the board's watchdog trips"
        )),
    }
}

/// Shortest board watchdog timeout a host accepts by default, ms: ten periods
/// of the 1 kHz loop, so that a host wake-up a few ms late (common in a VM)
/// does not trip the board.
pub const WATCHDOG_MIN_MS: u16 = 10;

/// Longest board watchdog timeout a host accepts by default, ms: rdbd's
/// shipped `safety.link_fault_ms`, so the board has stopped its motors by
/// the time the host gives up a silent link.
pub const WATCHDOG_MAX_MS: u16 = 500;

/// The board parameters the host is configured for (checked against HELLO).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExpectedBoard {
    /// ADC resolution (the calibration's).
    pub adc_bits: u8,
    /// PWM full scale.
    pub pwm_full_scale: u16,
    /// Sample period, µs.
    pub sample_period_us: u16,
    /// Shortest acceptable `watchdog_timeout_ms`.
    pub watchdog_min_ms: u16,
    /// Longest acceptable `watchdog_timeout_ms`.
    pub watchdog_max_ms: u16,
}

impl Default for ExpectedBoard {
    /// The protocol's defaults (12-bit ADC, full scale 10000, 1000 µs) and
    /// a watchdog of [`WATCHDOG_MIN_MS`]..=[`WATCHDOG_MAX_MS`].
    fn default() -> Self {
        ExpectedBoard {
            adc_bits: rdb_protocol::ADC_BITS,
            pwm_full_scale: rdb_protocol::PWM_FULL_SCALE as u16,
            sample_period_us: rdb_protocol::SAMPLE_PERIOD_US,
            watchdog_min_ms: WATCHDOG_MIN_MS,
            watchdog_max_ms: WATCHDOG_MAX_MS,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rdb_protocol::{BoardConfig, Sample};

    fn wire(f: Frame) -> Vec<u8> {
        let mut out = [0u8; MAX_WIRE_LEN];
        let n = f.encode(&mut out).unwrap();
        out[..n].to_vec()
    }

    fn sample(seq: u32) -> Vec<u8> {
        wire(Frame::Sample(Sample {
            seq,
            ..Sample::default()
        }))
    }

    /// Regression: a HELLO_REQUEST retry that crossed the first HELLO gets a
    /// second HELLO after START; that is not a board reset.
    #[test]
    fn hello_before_first_sample_is_not_a_reset() {
        let hello = wire(Frame::Hello(BoardConfig::DEFAULT.hello()));
        let mut h = HostLink::new();
        assert!(!h.on_bytes(&hello).1.unsolicited_hello);
        h.discard_samples(); // START sent
        assert!(!h.on_bytes(&hello).1.unsolicited_hello);
        assert!(h.on_bytes(&sample(5)).0);
        assert!(h.on_bytes(&hello).1.unsolicited_hello);
    }

    /// Issue 22: a HELLO the host asked for on a stale link is an answer;
    /// whether a SAMPLE follows it tells a streaming board from an idle one.
    #[test]
    fn an_asked_for_hello_is_an_answer_and_a_sample_after_it_ends_the_doubt() {
        let hello = wire(Frame::Hello(BoardConfig::DEFAULT.hello()));
        let mut h = HostLink::new();
        h.on_bytes(&sample(1));
        h.expect_hello(true);
        let ev = h.on_bytes(&hello).1;
        assert!(ev.answered_hello && !ev.unsolicited_hello, "{ev:?}");
        assert_eq!(h.idle_answers(), 1, "no SAMPLE after the answer yet");
        // A streaming board's answer comes with the tick's SAMPLE, before
        // it (the stream's start) or after it.
        let both = [hello.clone(), sample(2)].concat();
        h.on_bytes(&both);
        assert_eq!(h.idle_answers(), 0);
        // In one read, the SAMPLE between two answers is seen: one answer
        // since the last SAMPLE, not two.
        h.on_bytes(&hello);
        let after = [sample(3), hello.clone()].concat();
        h.on_bytes(&after);
        assert_eq!(h.idle_answers(), 1, "a SAMPLE came between the answers");
        // Two answers with no SAMPLE between: what an idle board sends.
        h.on_bytes(&hello);
        assert_eq!(h.idle_answers(), 2);
        // Not asking any more: the next HELLO is a reset again.
        h.expect_hello(false);
        assert!(h.on_bytes(&hello).1.unsolicited_hello);
        // A new session forgets that the host was asking.
        h.expect_hello(true);
        h.on_bytes(&hello);
        h.discard_samples();
        assert_eq!(h.idle_answers(), 0);
        h.on_bytes(&sample(0));
        assert!(h.on_bytes(&hello).1.unsolicited_hello);
    }

    /// Regression (issue 12): only three of the four parameters were
    /// compared; a board with watchdog 0 or 65535 ms was accepted.
    #[test]
    fn every_announced_parameter_is_checked_and_a_mismatch_is_named() {
        let expected = ExpectedBoard::default();
        let ok = BoardConfig::DEFAULT.hello();
        assert_eq!(check_hello(&ok, &expected), Ok(()));
        let cases = [
            (Hello { adc_bits: 16, ..ok }, "adc_bits = 16", "expects 12"),
            (
                Hello {
                    pwm_full_scale: 1000,
                    ..ok
                },
                "pwm_full_scale = 1000",
                "expects 10000",
            ),
            (
                Hello {
                    sample_period_us: 500,
                    ..ok
                },
                "sample_period_us = 500",
                "expects 1000",
            ),
            (
                Hello {
                    watchdog_timeout_ms: 0,
                    ..ok
                },
                "watchdog_timeout_ms = 0",
                "accepts 10..=500",
            ),
            (
                Hello {
                    watchdog_timeout_ms: 65535,
                    ..ok
                },
                "watchdog_timeout_ms = 65535",
                "accepts 10..=500",
            ),
        ];
        for (hello, board, host) in cases {
            let e = check_hello(&hello, &expected).expect_err(board);
            assert_eq!(e.kind(), ErrorKind::Protocol);
            assert!(e.message().contains(board), "{e}");
            assert!(e.message().contains(host), "{e}");
        }
        for ms in [10, 500] {
            let edge = Hello {
                watchdog_timeout_ms: ms,
                ..ok
            };
            assert_eq!(check_hello(&edge, &expected), Ok(()), "{ms} ms");
        }
    }

    #[test]
    fn an_unknown_magnet_policy_is_warned_about_not_refused() {
        let ok = BoardConfig::DEFAULT.hello();
        assert_eq!(hello_warning(&ok), None);
        let release = Hello {
            magnet_policy: MagnetPolicy::Release,
            ..ok
        };
        assert_eq!(hello_warning(&release), None);
        let newer = Hello {
            magnet_policy: MagnetPolicy::Unknown(7),
            ..ok
        };
        assert_eq!(check_hello(&newer, &ExpectedBoard::default()), Ok(()));
        let w = hello_warning(&newer).expect("a warning");
        assert!(
            w.contains("magnet_policy 7") && w.contains("may drop"),
            "{w}"
        );
    }

    #[test]
    fn newest_sample_carries_counts_and_events() {
        let mut h = HostLink::new();
        let mut bytes = sample(1);
        bytes.extend(wire(Frame::Sample(Sample {
            seq: 2,
            status: StatusFlags::RX_CRC_ERROR,
            ..Sample::default()
        })));
        bytes.extend(sample(5));
        h.on_bytes(&bytes);
        let s = h.take_sample().unwrap();
        assert_eq!((s.seq, s.received, s.lost), (5, 3, 2));
        assert!(s.status.contains(StatusFlags::RX_CRC_ERROR));
        assert_eq!(h.take_sample(), None);
        assert_eq!(h.health.samples_lost, 2);
    }

    /// Regression (review, 2026-12-25): a board repeating one SAMPLE every
    /// millisecond was taken as fresh each time, and rdbd drove on the
    /// frozen readings with the link counted as healthy.
    #[test]
    fn a_repeated_sample_is_counted_and_is_not_news() {
        let mut h = HostLink::new();
        let (got, _) = h.on_bytes(&sample(7));
        assert!(got);
        assert_eq!(h.take_sample().map(|s| s.seq), Some(7));
        for n in 1..=3 {
            let (got, _) = h.on_bytes(&sample(7));
            assert!(!got, "repeat {n} taken as a new sample");
            assert_eq!(h.take_sample(), None);
            assert_eq!(h.health.duplicates, n);
        }
        // The next number is in order: nothing lost, nothing reset.
        assert!(h.on_bytes(&sample(8)).0);
        let s = h.take_sample().unwrap();
        assert_eq!((s.seq, s.received, s.lost), (8, 1, 0));
        assert_eq!((h.health.samples_received, h.health.board_resets), (5, 0));
    }

    /// Review (2026-12-25): counts of 0xFFFF from a 12-bit board were taken
    /// as readings (a motor current far beyond the shunt's range drove on
    /// for 200 ms until the over-current timer).
    #[test]
    fn a_count_beyond_the_announced_converter_is_not_a_reading() {
        let mut h = HostLink::new();
        let bad = |seq, pots: [u16; 3], motor_shunt| {
            wire(Frame::Sample(Sample {
                seq,
                adc: rdb_protocol::AdcReadings {
                    pots,
                    motor_shunt,
                    magnet_shunt: 0,
                },
                ..Sample::default()
            }))
        };
        assert!(
            h.on_bytes(&bad(1, [4095, 0, 0], 4095)).0,
            "4095 is a 12-bit count"
        );
        h.take_sample();
        assert!(!h.on_bytes(&bad(2, [0, 4096, 0], 0)).0);
        assert!(!h.on_bytes(&bad(3, [0, 0, 0], 0xFFFF)).0);
        assert_eq!(h.take_sample(), None);
        assert_eq!(h.health.frame_errors, 2);
        // The next good one counts the two as lost.
        assert!(h.on_bytes(&sample(4)).0);
        assert_eq!(h.take_sample().unwrap().lost, 2);
    }

    /// docs/protocol.md section 5: the hardware faults are latched like
    /// events, so one in a SAMPLE superseded before the read still shows.
    #[test]
    fn a_supply_or_magnet_fault_in_a_superseded_sample_is_kept() {
        for fault in [StatusFlags::SUPPLY_FAULT, StatusFlags::MAGNET_FAULT] {
            let mut h = HostLink::new();
            let mut bytes = wire(Frame::Sample(Sample {
                seq: 1,
                status: fault,
                ..Sample::default()
            }));
            bytes.extend(sample(2));
            h.on_bytes(&bytes);
            let s = h.take_sample().unwrap();
            assert_eq!(s.seq, 2);
            assert!(s.status.contains(fault), "{fault:?} lost: {:?}", s.status);
            // Taken once: the next read has it only if the board says so again.
            h.on_bytes(&sample(3));
            assert!(!h.take_sample().unwrap().status.contains(fault));
        }
    }

    #[test]
    fn a_reconnects_hello_is_told_field_by_field() {
        let first = BoardConfig::DEFAULT.hello();
        assert_eq!(hello_differences(&first, &first), "");
        let other = Hello {
            adc_bits: 16,
            board_id: first.board_id + 1,
            ..first
        };
        assert_eq!(
            hello_differences(&first, &other),
            format!(
                "adc_bits {} -> 16, board_id {:#x} -> {:#x}",
                first.adc_bits,
                first.board_id,
                first.board_id + 1
            )
        );
    }
}
