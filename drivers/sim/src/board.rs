//! [`SimBoard`]: the simulated robot and its I/O board, in process.
//!
//! The board side is the real [`BoardEndpoint`] over [`SimHardware`] (a
//! [`BoardHardware`] backed by [`SimRobot`]); the host side is the same decoder
//! and bookkeeping SerialBoard uses. Every frame in both directions is encoded
//! to bytes and decoded again, so the codec path is exercised.
//!
//! # Time
//!
//! Simulated time advances only when the caller asks, in lockstep with a
//! 1 kHz host loop: **each [`Board::read`] first advances one board tick
//! (1 ms)**: physics over the past millisecond, then the endpoint's tick
//! (ADC sample, watchdog, SAMPLE), then the host decodes the bytes. So the
//! pattern `read(); write();` once per cycle is one simulated millisecond per
//! cycle, and a COMMAND written after a read acts on the next millisecond.
//! [`SimBoard::step_ms`] advances ticks without reading (e.g. a host that
//! stops sending COMMANDs: the watchdog trips in simulated time); the
//! samples of those ticks are counted and the newest is returned by the next
//! `read()`, which also advances one more tick. Nothing ever sleeps: a batch
//! run is as fast as the CPU (see `cargo bench -p rdb-sim`).

use crate::rng::Rng;
use crate::robot::SimRobot;
use drivers::host::{check_hello, ExpectedBoard, HostLink};
use drivers::{
    Board, BoardError, ErrorKind, LinkHealth, RawCommand, RawSample, SimHooks, SimTruth,
};
use rdb_protocol::{
    AdcReadings, BoardConfig, BoardEndpoint, BoardHardware, Frame, Hello, Magnets, StatusFlags,
    MAX_WIRE_LEN,
};
use std::time::Duration;

/// Size of the board's transmit buffer in bytes: 64 full SAMPLE frames
/// (64 × 29 = 1856), rounded up to 2 KiB, about what a USB CDC stack holds.
pub const TX_BUFFER_LEN: usize = 2048;

/// No SAMPLE for this many board periods means the link is lost
/// (docs/protocol.md section 6: 20 ms).
pub const LOST_LINK_PERIODS: u64 = 20;

/// Faults injected into the board's transmitted bytes (rdb-sim's flags).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TxFaults {
    /// Probability per byte of flipping one random bit.
    pub corrupt_rate: f64,
    /// Probability per frame of dropping it whole (the board believes it
    /// sent it: no TX_OVERRUN, only a seq gap).
    pub drop_rate: f64,
}

/// [`BoardHardware`] over the simulated robot: ADC from the robot's true
/// state, PWM and magnets into the robot, frames into a bounded TX buffer.
#[derive(Debug)]
pub struct SimHardware {
    robot: SimRobot,
    tx: Vec<u8>,
    faults: TxFaults,
    rng: Rng,
    /// Frames still to lose on purpose ([`SimHardware::lose_next_frames`]).
    lose_next: u32,
    /// The hardware fault lines ([`SimHardware::set_fault_lines`]).
    fault_lines: StatusFlags,
    /// Repeating one frame ([`SimHardware::repeat_frames`]), and that frame
    /// (empty until the first one after the switch is written).
    repeating: bool,
    stuck: Vec<u8>,
}

impl SimHardware {
    /// Hardware over `robot`; `seed` drives the fault injection only.
    pub fn new(robot: SimRobot, faults: TxFaults, seed: u64) -> Self {
        SimHardware {
            robot,
            tx: Vec::with_capacity(TX_BUFFER_LEN),
            faults,
            rng: Rng::new(seed ^ 0xFA17_FA17),
            lose_next: 0,
            fault_lines: StatusFlags::empty(),
            repeating: false,
            stuck: Vec::new(),
        }
    }

    /// Holds the hardware's fault lines (supply, magnet driver) as `lines`
    /// says from now on (rdb-sim's `--supply-fault-after-s`,
    /// `--magnet-fault-after-s`); the endpoint
    /// reads them every streamed tick ([`BoardHardware::faults`]).
    pub fn set_fault_lines(&mut self, lines: StatusFlags) {
        self.fault_lines = lines & StatusFlags::HARDWARE;
    }

    /// From now on every frame sent is the next one, over and over: a
    /// board (or USB stack) stuck re-sending one SAMPLE (rdb-sim's
    /// `--repeat-sample-after-s`). Allocates once, at the first frame.
    pub fn repeat_frames(&mut self) {
        self.repeating = true;
    }

    /// The robot.
    pub fn robot(&self) -> &SimRobot {
        &self.robot
    }

    /// The robot, mutably (tests set shapes; rdb-sim steps physics).
    pub fn robot_mut(&mut self) -> &mut SimRobot {
        &mut self.robot
    }

    /// Loses the next `n` frames on the way to the host (the board believes
    /// it sent them), e.g. the HELLO of a reset (`rdb-sim --lose-reset-hello`).
    pub fn lose_next_frames(&mut self, n: u32) {
        self.lose_next = n;
    }

    /// Changes the injected faults from now on (a test's fault windows).
    pub fn set_faults(&mut self, faults: TxFaults) {
        self.faults = faults;
    }

    /// Bytes queued for the host and not yet taken.
    pub fn tx_pending(&self) -> &[u8] {
        &self.tx
    }

    /// Removes the first `n` queued bytes (they were sent).
    pub fn tx_consume(&mut self, n: usize) {
        self.tx.drain(..n.min(self.tx.len()));
    }

    /// Takes all queued bytes into `out` (cleared first).
    pub fn tx_take(&mut self, out: &mut Vec<u8>) {
        out.clear();
        std::mem::swap(out, &mut self.tx);
    }
}

impl BoardHardware for SimHardware {
    fn read_adc(&mut self) -> AdcReadings {
        self.robot.read_adc()
    }

    fn set_pwm(&mut self, duty: [i16; 3]) {
        self.robot.set_duty(duty);
    }

    fn set_magnets(&mut self, magnets: Magnets) {
        self.robot.set_magnets(magnets);
    }

    fn faults(&mut self) -> StatusFlags {
        self.fault_lines
    }

    fn uart_write(&mut self, frame: &[u8]) -> bool {
        if self.repeating && self.stuck.is_empty() {
            self.stuck.extend_from_slice(frame);
        }
        let frame = if self.repeating {
            &self.stuck[..]
        } else {
            frame
        };
        if self.tx.len() + frame.len() > TX_BUFFER_LEN {
            return false;
        }
        if self.lose_next > 0 {
            self.lose_next -= 1;
            return true;
        }
        if self.rng.chance(self.faults.drop_rate) {
            return true;
        }
        let start = self.tx.len();
        self.tx.extend_from_slice(frame);
        if self.faults.corrupt_rate > 0.0 {
            for b in &mut self.tx[start..] {
                if self.rng.chance(self.faults.corrupt_rate) {
                    *b ^= 1 << self.rng.below(8);
                }
            }
        }
        true
    }
}

/// The simulated board, in process; see the module docs for how time advances.
#[derive(Debug)]
pub struct SimBoard {
    endpoint: BoardEndpoint<SimHardware>,
    host: HostLink,
    ticks: u64,
    last_sample_tick: Option<u64>,
    hello: Option<Hello>,
    rx: Vec<u8>,
    lost: bool,
}

impl SimBoard {
    /// A board over `robot` with the default board configuration, handshake
    /// done (HELLO_REQUEST, HELLO checked, START): the first `read()` returns
    /// the first SAMPLE.
    pub fn new(robot: SimRobot) -> Result<SimBoard, BoardError> {
        SimBoard::with_config(robot, BoardConfig::DEFAULT, TxFaults::default(), 0)
    }

    /// The default RDB with shipped parameters; `seed` fixes the noise.
    pub fn default_rdb(seed: u64) -> SimBoard {
        SimBoard::new(SimRobot::default_rdb(seed)).expect("the default simulated board handshakes")
    }

    /// A board with an explicit configuration and injected faults, checked
    /// against the protocol's default expectations.
    pub fn with_config(
        robot: SimRobot,
        config: BoardConfig,
        faults: TxFaults,
        seed: u64,
    ) -> Result<SimBoard, BoardError> {
        SimBoard::with_expected(robot, config, faults, seed, &ExpectedBoard::default())
    }

    /// A board with an explicit configuration and injected faults, whose
    /// HELLO the host checks against `expected` (the host's configuration):
    /// a mismatch is refused as SerialBoard refuses it.
    pub fn with_expected(
        robot: SimRobot,
        config: BoardConfig,
        faults: TxFaults,
        seed: u64,
        expected: &ExpectedBoard,
    ) -> Result<SimBoard, BoardError> {
        let mut board = SimBoard {
            endpoint: BoardEndpoint::new(SimHardware::new(robot, faults, seed), config),
            host: HostLink::new(),
            ticks: 0,
            last_sample_tick: None,
            hello: None,
            rx: Vec::with_capacity(TX_BUFFER_LEN),
            lost: false,
        };
        board.handshake(expected)?;
        Ok(board)
    }

    fn handshake(&mut self, expected: &ExpectedBoard) -> Result<(), BoardError> {
        let mut out = [0u8; MAX_WIRE_LEN + 1];
        let n = HostLink::encode_hello_request(&mut out);
        self.endpoint.on_rx_bytes(&out[..n]);
        for _ in 0..100 {
            self.tick();
            if let Some(h) = self.host.last_hello() {
                check_hello(&h, expected)?;
                self.hello = Some(h);
                let mut buf = [0u8; MAX_WIRE_LEN];
                let n = HostLink::encode_simple(Frame::Start, &mut buf);
                self.endpoint.on_rx_bytes(&buf[..n]);
                self.host.discard_samples();
                self.host.health.connected = true;
                return Ok(());
            }
        }
        Err(BoardError::new(
            ErrorKind::Timeout,
            "simulated board sent no HELLO within 100 ticks of HELLO_REQUEST",
        ))
    }

    /// Advances one board tick (1 ms of simulated time) and delivers the
    /// board's bytes to the host side; returns whether a SAMPLE arrived.
    pub fn tick(&mut self) -> bool {
        self.ticks += 1;
        let now_us = (self.ticks * 1000) as u32; // wraps like the board's clock
        self.endpoint.hardware_mut().robot_mut().step_tick();
        self.endpoint.on_tick(now_us);
        self.endpoint.hardware_mut().tx_take(&mut self.rx);
        let (got, ev) = self.host.on_bytes(&self.rx);
        if ev.unsolicited_hello {
            // Unsolicited HELLO: the board reset (never happens in the
            // simulator unless a test provokes it).
            self.host.health.board_resets += 1;
        }
        if got {
            self.last_sample_tick = Some(self.ticks);
        }
        got
    }

    /// Advances `n` ticks without reading.
    pub fn step_ms(&mut self, n: u32) {
        for _ in 0..n {
            self.tick();
        }
    }

    /// The simulated robot.
    pub fn robot(&self) -> &SimRobot {
        self.endpoint.hardware().robot()
    }

    /// The simulated robot, mutably (tests put it in a start state).
    pub fn robot_mut(&mut self) -> &mut SimRobot {
        self.endpoint.hardware_mut().robot_mut()
    }

    /// The board-side state machine (watchdog state, duties applied, counters).
    pub fn endpoint(&self) -> &BoardEndpoint<SimHardware> {
        &self.endpoint
    }

    /// Changes the faults injected into the board's transmitted bytes from
    /// the next tick on (a test's fault windows).
    pub fn set_tx_faults(&mut self, faults: TxFaults) {
        self.endpoint.hardware_mut().set_faults(faults);
    }

    /// Resets the board as a brown-out would (rdb-sim's `--reset-after-s`):
    /// a fresh endpoint over the same robot, PWM zero, idle, an unsolicited
    /// HELLO on the next tick. The host does not re-handshake: no SAMPLE
    /// comes after it.
    pub fn reset_board(&mut self) {
        let config = *self.endpoint.config();
        // A stand-in while the old endpoint gives its hardware back.
        let stand_in = SimHardware::new(self.robot().clone(), TxFaults::default(), 0);
        let old = std::mem::replace(&mut self.endpoint, BoardEndpoint::new(stand_in, config));
        self.endpoint = BoardEndpoint::new(old.into_hardware(), config);
    }

    /// Board ticks since creation (handshake included).
    pub fn ticks(&self) -> u64 {
        self.ticks
    }
}

impl Board for SimBoard {
    /// Advances one tick (1 ms), then returns the newest SAMPLE. Never
    /// blocks. `Ok(None)` only if the tick's SAMPLE was lost (injected drop
    /// or corruption); after [`LOST_LINK_PERIODS`] ticks without one,
    /// `Err(Timeout)`.
    fn read(&mut self) -> Result<Option<RawSample>, BoardError> {
        self.tick();
        if let Some(s) = self.host.take_sample() {
            self.lost = false;
            self.host.health.connected = true;
            return Ok(Some(s));
        }
        let since = self.ticks - self.last_sample_tick.unwrap_or(0);
        if since >= LOST_LINK_PERIODS {
            self.host.health.connected = false;
            self.lost = true;
            return Err(BoardError::from_static(
                ErrorKind::Timeout,
                "simulated board: no SAMPLE for 20 ms or more: link lost",
            ));
        }
        Ok(None)
    }

    /// Encodes the COMMAND and feeds the bytes to the board, which applies
    /// it at once (before the next tick). Never fails.
    fn write(&mut self, cmd: &RawCommand) -> Result<(), BoardError> {
        let mut buf = [0u8; MAX_WIRE_LEN];
        let n = self.host.encode_command(cmd, &mut buf);
        self.endpoint.on_rx_bytes(&buf[..n]);
        Ok(())
    }

    fn health(&self) -> LinkHealth {
        let mut h = self.host.health;
        h.connected = h.connected && !self.lost;
        h.last_sample_age = self
            .last_sample_tick
            .map(|t| Duration::from_millis(self.ticks - t));
        h
    }

    fn hello(&self) -> Option<Hello> {
        self.hello
    }
}

impl SimHooks for SimBoard {
    fn truth(&self) -> SimTruth {
        self.robot().truth()
    }

    /// Advances the simulation by the skipped periods (their samples are
    /// counted and the newest is returned by the next `read()`).
    fn skip_periods(&mut self, periods: u64) {
        self.step_ms(periods.min(u64::from(u32::MAX)) as u32);
    }
}
