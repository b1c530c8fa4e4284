//! The board's side of the protocol, as a `no_std` state machine.
//!
//! [`BoardEndpoint`] is the whole protocol logic of the I/O board: handshake,
//! streaming, command application, watchdog and status flags. It owns the
//! hardware behind [`BoardHardware`], so the same code runs in real firmware
//! (over registers) and in the simulator (over a simulated robot).

use crate::decoder::Decoder;
use crate::error::DecodeError;
use crate::frame::{
    AdcReadings, Direction, Frame, Hello, MagnetPolicy, Magnets, ProtocolVersion, Sample,
    SampleTimed, StatusFlags, ADC_BITS, DEFAULT_WATCHDOG_TIMEOUT_MS, MAX_WIRE_LEN,
    PROTOCOL_VERSION_MAJOR, PROTOCOL_VERSION_MINOR, PWM_FULL_SCALE, SAMPLE_PERIOD_US,
};

/// Ticks a streaming board's HELLO waits behind the SAMPLEs, on a link with
/// no room for both in a tick, before it goes first (and that tick's SAMPLE
/// may be lost): 10 ms at 1 kHz, well inside the host's 1 s handshake
/// timeout and 100 ms retry.
pub const HELLO_MAX_WAIT_TICKS: u8 = 10;

/// The board's hardware, as the protocol needs it.
///
/// Every method is called from [`BoardEndpoint::on_tick`] or
/// [`BoardEndpoint::on_rx_bytes`], never concurrently, and must not block.
pub trait BoardHardware {
    /// Reads the five ADC channels. Called at the start of every tick while
    /// streaming, so the reading belongs to the tick's `now_us`.
    fn read_adc(&mut self) -> AdcReadings;

    /// Drives the three H-bridges. Each duty is already within
    /// ±`pwm_full_scale` of the [`BoardConfig`]; sign is the bridge's
    /// direction (the robot description maps it to joint direction).
    fn set_pwm(&mut self, duty: [i16; 3]);

    /// Switches the two magnets; reserved bits are always clear.
    fn set_magnets(&mut self, magnets: Magnets);

    /// Queues one whole encoded frame for the UART. All or nothing: return
    /// `true` if every byte was queued, or `false` and queue nothing if they do
    /// not all fit (the endpoint then counts a TX overrun; a half-sent frame
    /// would also be survivable, the host's decoder resynchronises).
    fn uart_write(&mut self, frame: &[u8]) -> bool;

    /// Hardware conditions for the status flags, read once per streamed
    /// tick. Only [`StatusFlags::HARDWARE`] bits are used (supply fault,
    /// magnet fault, ADC overrun); others are ignored. Default: none.
    fn faults(&mut self) -> StatusFlags {
        StatusFlags::empty()
    }
}

/// What the board announces in HELLO and how it behaves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BoardConfig {
    /// Board identity sent in HELLO.
    pub board_id: u32,
    /// PWM goes to zero after this many milliseconds without a valid COMMAND.
    pub watchdog_timeout_ms: u16,
    /// What the magnets do when the watchdog trips. `Unknown(_)` behaves as
    /// `KeepLast`, the safe choice on a wall.
    pub magnet_policy: MagnetPolicy,
    /// ADC resolution, announced in HELLO.
    pub adc_bits: u8,
    /// Duty that means 100 %; commanded duties are clamped to ± this.
    pub pwm_full_scale: u16,
    /// Period of [`BoardEndpoint::on_tick`] calls, announced in HELLO.
    pub sample_period_us: u16,
    /// The minor protocol version the board announces and speaks: 1 (this
    /// crate's) sends SAMPLE_TIMED to a 1.1 host; 0 is a protocol 1.0 board
    /// (plain SAMPLEs whatever the host asks), for hosts' compatibility tests.
    pub protocol_minor: u8,
}

impl BoardConfig {
    /// Board id 0, watchdog 50 ms, magnets keep their state on a trip, 12-bit
    /// ADC, PWM full scale 10000, 1000 µs sample period.
    pub const DEFAULT: BoardConfig = BoardConfig {
        board_id: 0,
        watchdog_timeout_ms: DEFAULT_WATCHDOG_TIMEOUT_MS,
        magnet_policy: MagnetPolicy::KeepLast,
        adc_bits: ADC_BITS,
        pwm_full_scale: PWM_FULL_SCALE as u16,
        sample_period_us: SAMPLE_PERIOD_US,
        protocol_minor: PROTOCOL_VERSION_MINOR,
    };

    /// The protocol version the board announces.
    #[must_use]
    pub const fn version(&self) -> ProtocolVersion {
        ProtocolVersion {
            major: PROTOCOL_VERSION_MAJOR,
            minor: self.protocol_minor,
        }
    }

    /// The HELLO frame this configuration announces.
    #[must_use]
    pub const fn hello(&self) -> Hello {
        Hello {
            version: self.version(),
            adc_bits: self.adc_bits,
            magnet_policy: self.magnet_policy,
            pwm_full_scale: self.pwm_full_scale,
            sample_period_us: self.sample_period_us,
            watchdog_timeout_ms: self.watchdog_timeout_ms,
            board_id: self.board_id,
        }
    }
}

impl Default for BoardConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Running totals kept by the endpoint (wrapping), for tests and diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct BoardCounters {
    /// Host frames decoded and acted upon (or deliberately ignored).
    pub rx_frames: u32,
    /// Host frames rejected for their CRC.
    pub rx_crc_errors: u32,
    /// Other receive errors, board-to-host frame types included.
    pub rx_frame_errors: u32,
    /// COMMANDs applied.
    pub commands_applied: u32,
    /// COMMANDs ignored because the board was not streaming.
    pub commands_ignored: u32,
    /// Frames the UART could not take.
    pub tx_dropped: u32,
    /// Watchdog trips.
    pub watchdog_trips: u32,
}

/// The board's side of the link: feed it received bytes and timer ticks.
///
/// # Lifecycle
///
/// - After [`new`](Self::new) (the board's reset) PWM is zero, magnets off,
///   the board is *idle* and a HELLO is queued.
/// - A HELLO_REQUEST queues a HELLO. If its major version equals the board's
///   the handshake is done; if not, the board goes (or stays) idle and
///   refuses START until a compatible HELLO_REQUEST arrives.
/// - START (after a good handshake) begins *streaming*: one SAMPLE per tick,
///   COMMANDs applied, watchdog armed (fed once by START). The first SAMPLE
///   after reset has `seq` 0; STOP and START do not reset it. A START
///   without a handshake is answered with a HELLO and otherwise ignored; a
///   START while streaming does nothing (it does not feed the watchdog).
/// - STOP ends streaming: PWM to zero, magnets unchanged, COMMANDs ignored,
///   WATCHDOG_TRIPPED cleared (an idle board has no watchdog, so the first
///   SAMPLE after the next START has the flag clear).
///
/// # Timing
///
/// [`on_tick`](Self::on_tick) is the 1 kHz timer; all transmission happens
/// there, so the UART is written from one place, at most one HELLO and one
/// SAMPLE per tick. [`on_rx_bytes`](Self::on_rx_bytes) applies a COMMAND at
/// once. Both take `&mut self`: firmware calls them from one context (e.g.
/// the UART interrupt queues bytes, the tick drains them first).
///
/// # Watchdog
///
/// While streaming, the watchdog is fed by the START that began the stream
/// and by every valid COMMAND; one that arrives between ticks counts at the
/// next tick. At the first
/// tick at which `watchdog_timeout_ms` or more have passed since the last
/// feed, it trips: PWM to zero, magnets per [`MagnetPolicy`], flag
/// `WATCHDOG_TRIPPED` set in every SAMPLE until the next valid COMMAND, which
/// clears it and is applied as usual.
#[derive(Debug)]
pub struct BoardEndpoint<H: BoardHardware> {
    hw: H,
    config: BoardConfig,
    decoder: Decoder,
    streaming: bool,
    /// This stream (since its START) has sent a SAMPLE: a HELLO then goes
    /// after the tick's SAMPLE, not before it (see [`Self::on_tick`]).
    streamed: bool,
    /// A SAMPLE went out since the last HELLO: a streaming board never
    /// sends two HELLOs with no SAMPLE between them (what a reset board's
    /// answers look like).
    sample_since_hello: bool,
    /// Ticks a HELLO has waited while the stream's SAMPLEs went first.
    hello_waited: u8,
    handshake_ok: bool,
    hello_pending: bool,
    /// `seq` of the next SAMPLE.
    seq: u32,
    last_command_seq: u32,
    /// Board clock when `last_command_seq` was applied.
    last_command_time_us: u32,
    /// A COMMAND was applied by [`BoardEndpoint::on_rx_bytes`] (no time
    /// given): it is stamped with the next tick's time.
    stamp_at_tick: bool,
    /// The last good HELLO_REQUEST said 1.1 or later, and so does the board:
    /// SAMPLE_TIMED instead of SAMPLE.
    timed: bool,
    duty: [i16; 3],
    magnets: Magnets,
    watchdog_tripped: bool,
    /// START or a valid COMMAND arrived since the last tick.
    watchdog_fed: bool,
    last_feed_us: u32,
    /// Event flags (and hardware faults) not yet reported in a sent SAMPLE.
    pending_events: StatusFlags,
    counters: BoardCounters,
}

impl<H: BoardHardware> BoardEndpoint<H> {
    /// The board after reset: drives PWM to zero and magnets off at once,
    /// queues a HELLO for the first tick, and waits for the handshake.
    pub fn new(mut hw: H, config: BoardConfig) -> Self {
        hw.set_pwm([0; 3]);
        hw.set_magnets(Magnets::NONE);
        BoardEndpoint {
            hw,
            config,
            decoder: Decoder::new(),
            streaming: false,
            streamed: false,
            sample_since_hello: false,
            hello_waited: 0,
            handshake_ok: false,
            hello_pending: true,
            seq: 0,
            last_command_seq: 0,
            last_command_time_us: 0,
            stamp_at_tick: false,
            timed: false,
            duty: [0; 3],
            magnets: Magnets::NONE,
            watchdog_tripped: false,
            watchdog_fed: false,
            last_feed_us: 0,
            pending_events: StatusFlags::empty(),
            counters: BoardCounters::default(),
        }
    }

    /// Feeds bytes received from the host, in any chunking. Valid frames act
    /// at once (a COMMAND sets PWM and magnets before this returns); errors
    /// set the RX flags of the next SAMPLE. Never panics, never allocates.
    ///
    /// A COMMAND applied here is stamped (SAMPLE_TIMED) with the next tick's
    /// time: right for firmware that drains its receive buffer at the tick,
    /// late by up to a period for one that calls this on arrival (which
    /// should call [`on_rx_bytes_at`](Self::on_rx_bytes_at)).
    pub fn on_rx_bytes(&mut self, bytes: &[u8]) {
        self.rx(bytes, None);
    }

    /// [`on_rx_bytes`](Self::on_rx_bytes) for bytes that arrived at board
    /// time `now_us` (the same clock as [`on_tick`](Self::on_tick)'s): a
    /// COMMAND among them is stamped with `now_us`.
    pub fn on_rx_bytes_at(&mut self, bytes: &[u8], now_us: u32) {
        self.rx(bytes, Some(now_us));
    }

    fn rx(&mut self, bytes: &[u8], now_us: Option<u32>) {
        for &byte in bytes {
            if let Some(result) = self.decoder.push(byte) {
                let before = self.counters.commands_applied;
                self.on_frame(result);
                if self.counters.commands_applied != before {
                    match now_us {
                        Some(t) => {
                            self.last_command_time_us = t;
                            self.stamp_at_tick = false;
                        }
                        None => self.stamp_at_tick = true,
                    }
                }
            }
        }
    }

    /// The sample timer, once per `sample_period_us`, with the board clock in
    /// microseconds (wrapping). In order: read the ADC (if streaming), run
    /// the watchdog, send a queued HELLO and this tick's SAMPLE: the HELLO
    /// first until the stream (since START) has sent a SAMPLE; from then on
    /// only once a SAMPLE went since the previous HELLO, and after the
    /// tick's SAMPLE (before it once it has waited
    /// [`HELLO_MAX_WAIT_TICKS`]).
    pub fn on_tick(&mut self, now_us: u32) {
        if self.stamp_at_tick {
            self.last_command_time_us = now_us;
            self.stamp_at_tick = false;
        }
        let adc = if self.streaming {
            Some(self.hw.read_adc())
        } else {
            None
        };
        self.run_watchdog(now_us);
        // Once streaming, a HELLO answers the host's stale-link question;
        // answers with no SAMPLE between them are what a reset board sends
        // (docs/protocol.md, "Stale link").
        let answer_after_sample = self.streamed;
        let overdue = self.hello_waited >= HELLO_MAX_WAIT_TICKS;
        if !answer_after_sample || (overdue && self.sample_since_hello) {
            self.send_pending_hello();
        }
        if let Some(adc) = adc {
            self.pending_events |= self.hw.faults() & StatusFlags::HARDWARE;
            let sample = Sample {
                seq: self.seq,
                board_time_us: now_us,
                adc,
                status: self.status_now(),
                last_command_seq: self.last_command_seq,
            };
            let frame = if self.timed {
                Frame::SampleTimed(SampleTimed {
                    sample,
                    last_command_time_us: self.last_command_time_us,
                })
            } else {
                Frame::Sample(sample)
            };
            if self.transmit(&frame) {
                self.pending_events = StatusFlags::empty();
                self.sample_since_hello = true;
                // Sent, not tried: the host's session begins at a SAMPLE
                // it received, and HELLOs before that are ignored.
                self.streamed = true;
            }
            self.seq = self.seq.wrapping_add(1);
        }
        if answer_after_sample && self.sample_since_hello {
            self.send_pending_hello();
        }
        self.hello_waited = if self.hello_pending && self.streamed {
            self.hello_waited.saturating_add(1)
        } else {
            0
        };
    }

    fn send_pending_hello(&mut self) {
        if self.hello_pending {
            let frame = Frame::Hello(self.config.hello());
            if self.transmit(&frame) {
                self.hello_pending = false;
                self.sample_since_hello = false;
            }
        }
    }

    /// The hardware, e.g. for a simulator to step its physics.
    pub fn hardware(&self) -> &H {
        &self.hw
    }

    /// The hardware, mutably.
    pub fn hardware_mut(&mut self) -> &mut H {
        &mut self.hw
    }

    /// Gives the hardware back.
    pub fn into_hardware(self) -> H {
        self.hw
    }

    /// The configuration announced in HELLO.
    pub fn config(&self) -> &BoardConfig {
        &self.config
    }

    /// Whether the board streams SAMPLEs and accepts COMMANDs.
    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    /// Whether the watchdog has tripped and no valid COMMAND came since.
    pub fn watchdog_tripped(&self) -> bool {
        self.watchdog_tripped
    }

    /// The duties last given to [`BoardHardware::set_pwm`].
    pub fn duty(&self) -> [i16; 3] {
        self.duty
    }

    /// The magnets last given to [`BoardHardware::set_magnets`].
    pub fn magnets(&self) -> Magnets {
        self.magnets
    }

    /// `seq` of the last applied COMMAND (0 before the first).
    pub fn last_command_seq(&self) -> u32 {
        self.last_command_seq
    }

    /// `seq` the next SAMPLE will carry.
    pub fn next_sample_seq(&self) -> u32 {
        self.seq
    }

    /// Board time at which COMMAND [`last_command_seq`](Self::last_command_seq)
    /// was applied (what SAMPLE_TIMED reports).
    pub fn last_command_time_us(&self) -> u32 {
        self.last_command_time_us
    }

    /// Whether the board sends SAMPLE_TIMED (its last handshake was 1.1 on
    /// both sides).
    pub fn sends_timed_samples(&self) -> bool {
        self.timed
    }

    /// Running totals.
    pub fn counters(&self) -> BoardCounters {
        self.counters
    }

    fn on_frame(&mut self, result: Result<Frame, DecodeError>) {
        let frame = match result {
            Ok(frame) => frame,
            Err(DecodeError::Crc { .. }) => {
                self.pending_events.insert(StatusFlags::RX_CRC_ERROR);
                self.counters.rx_crc_errors = self.counters.rx_crc_errors.wrapping_add(1);
                return;
            }
            Err(_) => {
                self.rx_frame_error();
                return;
            }
        };
        if frame.frame_type().direction() != Direction::HostToBoard {
            // Our own frames echoed back (a loopback adapter) or a second board.
            self.rx_frame_error();
            return;
        }
        self.counters.rx_frames = self.counters.rx_frames.wrapping_add(1);
        match frame {
            Frame::HelloRequest(request) => {
                self.hello_pending = true;
                let ours = self.config.version();
                self.handshake_ok = request.version.is_compatible_with(ours);
                self.timed = request.version.both_timed(ours);
                if !self.handshake_ok {
                    self.stop();
                }
            }
            Frame::Start => {
                if !self.handshake_ok {
                    self.hello_pending = true;
                } else if !self.streaming {
                    self.streaming = true;
                    self.watchdog_tripped = false;
                    self.watchdog_fed = true;
                }
            }
            Frame::Stop => self.stop(),
            Frame::Command(command) => {
                if !self.streaming {
                    self.counters.commands_ignored = self.counters.commands_ignored.wrapping_add(1);
                    return;
                }
                let full = i16::try_from(self.config.pwm_full_scale).unwrap_or(i16::MAX);
                let duty = command.duty.map(|d| d.clamp(-full, full));
                if duty != command.duty {
                    self.pending_events.insert(StatusFlags::DUTY_CLAMPED);
                }
                self.set_outputs(duty, command.magnets.known());
                self.last_command_seq = command.seq;
                self.watchdog_tripped = false;
                self.watchdog_fed = true;
                self.counters.commands_applied = self.counters.commands_applied.wrapping_add(1);
            }
            // Board-to-host types were filtered out above.
            Frame::Hello(_) | Frame::Sample(_) | Frame::SampleTimed(_) => {}
        }
    }

    fn rx_frame_error(&mut self) {
        self.pending_events.insert(StatusFlags::RX_FRAME_ERROR);
        self.counters.rx_frame_errors = self.counters.rx_frame_errors.wrapping_add(1);
    }

    fn stop(&mut self) {
        self.streaming = false;
        self.streamed = false;
        self.watchdog_tripped = false;
        self.watchdog_fed = false;
        self.set_outputs([0; 3], self.magnets);
    }

    fn set_outputs(&mut self, duty: [i16; 3], magnets: Magnets) {
        self.duty = duty;
        self.hw.set_pwm(duty);
        self.magnets = magnets;
        self.hw.set_magnets(magnets);
    }

    fn run_watchdog(&mut self, now_us: u32) {
        if !self.streaming {
            return;
        }
        if self.watchdog_fed {
            self.watchdog_fed = false;
            self.last_feed_us = now_us;
            return;
        }
        if self.watchdog_tripped {
            return;
        }
        let timeout_us = u32::from(self.config.watchdog_timeout_ms) * 1000;
        if now_us.wrapping_sub(self.last_feed_us) >= timeout_us {
            self.watchdog_tripped = true;
            self.counters.watchdog_trips = self.counters.watchdog_trips.wrapping_add(1);
            let magnets = match self.config.magnet_policy {
                MagnetPolicy::Release => Magnets::NONE,
                MagnetPolicy::KeepLast | MagnetPolicy::Unknown(_) => self.magnets,
            };
            self.set_outputs([0; 3], magnets);
        }
    }

    fn status_now(&self) -> StatusFlags {
        let mut status = self.pending_events;
        status.set(StatusFlags::WATCHDOG_TRIPPED, self.watchdog_tripped);
        status.set(StatusFlags::MAGNET_0_ON, self.magnets.is_on(0));
        status.set(StatusFlags::MAGNET_1_ON, self.magnets.is_on(1));
        status
    }

    /// Encodes and queues one frame; counts a drop and flags TX_OVERRUN for
    /// the next SAMPLE if the UART cannot take it.
    fn transmit(&mut self, frame: &Frame) -> bool {
        let mut buf = [0u8; MAX_WIRE_LEN];
        // Cannot fail: MAX_WIRE_LEN fits every frame.
        let Ok(n) = frame.encode(&mut buf) else {
            return false;
        };
        if self.hw.uart_write(&buf[..n]) {
            true
        } else {
            self.pending_events.insert(StatusFlags::TX_OVERRUN);
            self.counters.tx_dropped = self.counters.tx_dropped.wrapping_add(1);
            false
        }
    }
}
