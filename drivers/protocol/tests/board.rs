//! The board's side: handshake, streaming, commands, watchdog, status flags.

use proptest::prelude::*;
use rdb_protocol::{
    AdcReadings, BoardConfig, BoardEndpoint, BoardHardware, Command, Decoder, Frame, Hello,
    HelloRequest, MagnetPolicy, Magnets, ProtocolVersion, Sample, StatusFlags,
    HELLO_MAX_WAIT_TICKS, MAX_WIRE_LEN,
};

/// Hardware that records what the endpoint did.
#[derive(Debug, Default)]
struct MockHardware {
    adc: AdcReadings,
    faults: StatusFlags,
    pwm: [i16; 3],
    pwm_calls: usize,
    magnets: Magnets,
    tx: Vec<u8>,
    /// When set, `uart_write` refuses everything.
    tx_full: bool,
    /// When set, the UART holds at most this many bytes until drained (a
    /// link too slow for a SAMPLE and a HELLO in one period).
    tx_room: Option<usize>,
}

impl BoardHardware for MockHardware {
    fn read_adc(&mut self) -> AdcReadings {
        self.adc
    }
    fn set_pwm(&mut self, duty: [i16; 3]) {
        self.pwm = duty;
        self.pwm_calls += 1;
    }
    fn set_magnets(&mut self, magnets: Magnets) {
        self.magnets = magnets;
    }
    fn uart_write(&mut self, frame: &[u8]) -> bool {
        if self.tx_full
            || self
                .tx_room
                .is_some_and(|room| self.tx.len() + frame.len() > room)
        {
            return false;
        }
        self.tx.extend_from_slice(frame);
        true
    }
    fn faults(&mut self) -> StatusFlags {
        self.faults
    }
}

/// The test's side of the link: a host with its own decoder and a clock.
struct Rig {
    board: BoardEndpoint<MockHardware>,
    host_decoder: Decoder,
    now_us: u32,
    cmd_seq: u32,
}

const MS: u32 = 1_000;

/// The tests of protocol 1.0's rules shake hands as a 1.0 host: the board
/// then sends plain SAMPLEs (1.1's SAMPLE_TIMED has its own tests below).
const HOST_1_0: ProtocolVersion = ProtocolVersion { major: 1, minor: 0 };

impl Rig {
    fn new(config: BoardConfig) -> Self {
        Rig {
            board: BoardEndpoint::new(MockHardware::default(), config),
            host_decoder: Decoder::new(),
            now_us: 0,
            cmd_seq: 0,
        }
    }

    /// A board that has shaken hands and streams, with its output drained.
    fn streaming(config: BoardConfig) -> Self {
        let mut rig = Rig::new(config);
        rig.send(&Frame::HelloRequest(HelloRequest { version: HOST_1_0 }));
        rig.send(&Frame::Start);
        let out = rig.tick();
        assert!(
            matches!(out[..], [Frame::Hello(_), Frame::Sample(_)]),
            "{out:?}"
        );
        rig
    }

    fn send(&mut self, frame: &Frame) {
        let mut buf = [0u8; MAX_WIRE_LEN];
        let n = frame.encode(&mut buf).unwrap();
        self.board.on_rx_bytes(&buf[..n]);
    }

    fn command(&mut self, duty: [i16; 3], magnets: Magnets) -> u32 {
        self.cmd_seq += 1;
        let c = Command {
            seq: self.cmd_seq,
            duty,
            magnets,
            last_sample_seq: 0,
        };
        self.send(&Frame::Command(c));
        self.cmd_seq
    }

    /// Advances the clock by one period, ticks, and returns what the board
    /// sent during the tick.
    fn tick(&mut self) -> Vec<Frame> {
        self.board.on_tick(self.now_us);
        self.now_us = self.now_us.wrapping_add(MS);
        self.drain()
    }

    fn drain(&mut self) -> Vec<Frame> {
        let tx = std::mem::take(&mut self.board.hardware_mut().tx);
        self.host_decoder
            .feed(&tx)
            .map(|r| r.expect("board sent a bad frame"))
            .collect()
    }

    fn tick_sample(&mut self) -> Sample {
        match self.tick()[..] {
            [Frame::Sample(s)] => s,
            ref other => panic!("expected one SAMPLE, got {other:?}"),
        }
    }

    fn hw(&self) -> &MockHardware {
        self.board.hardware()
    }
}

fn hello_of(config: &BoardConfig) -> Frame {
    Frame::Hello(Hello {
        version: config.version(),
        adc_bits: config.adc_bits,
        magnet_policy: config.magnet_policy,
        pwm_full_scale: config.pwm_full_scale,
        sample_period_us: config.sample_period_us,
        watchdog_timeout_ms: config.watchdog_timeout_ms,
        board_id: config.board_id,
    })
}

#[test]
fn reset_state_and_hello_on_first_tick() {
    let config = BoardConfig {
        board_id: 0xCAFE,
        ..BoardConfig::DEFAULT
    };
    let mut rig = Rig::new(config);
    assert_eq!(rig.hw().pwm, [0; 3]);
    assert_eq!(rig.hw().pwm_calls, 1, "new() drives PWM to zero");
    assert_eq!(rig.hw().magnets, Magnets::NONE);
    assert!(
        rig.hw().tx.is_empty(),
        "nothing is sent before the first tick"
    );
    assert_eq!(rig.tick(), vec![hello_of(&config)]);
    // Idle: nothing more.
    for _ in 0..10 {
        assert_eq!(rig.tick(), vec![]);
    }
    assert!(!rig.board.is_streaming());
}

#[test]
fn hello_on_request_idle_and_streaming() {
    let mut rig = Rig::new(BoardConfig::DEFAULT);
    rig.tick();
    rig.send(&Frame::HelloRequest(HelloRequest { version: HOST_1_0 }));
    assert_eq!(rig.tick(), vec![hello_of(&BoardConfig::DEFAULT)]);

    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    rig.send(&Frame::HelloRequest(HelloRequest {
        version: ProtocolVersion { major: 1, minor: 7 },
    }));
    let out = rig.tick();
    assert!(
        matches!(out[..], [Frame::SampleTimed(_), Frame::Hello(_)]),
        "{out:?}"
    );
    assert!(
        rig.board.is_streaming(),
        "a compatible request does not stop the stream"
    );
}

/// What a host asking a stale link relies on (docs/protocol.md section 6):
/// a streaming board answers HELLO_REQUEST with the tick's SAMPLE, its seq
/// going on, and then the HELLO; a board that reset (its own HELLO lost)
/// answers with the HELLO alone and then stays silent.
#[test]
fn a_stale_links_question_tells_a_reset_from_a_stall() {
    let ask = Frame::HelloRequest(HelloRequest { version: HOST_1_0 });
    let mut stalled = Rig::streaming(BoardConfig::DEFAULT);
    let before = stalled.tick_sample().seq;
    stalled.send(&ask);
    match stalled.tick()[..] {
        [Frame::Sample(s), Frame::Hello(_)] => assert_eq!(s.seq, before + 1),
        ref other => panic!("expected SAMPLE then HELLO, got {other:?}"),
    }
    assert_eq!(stalled.tick_sample().seq, before + 2);

    let mut reset = Rig::streaming(BoardConfig::DEFAULT);
    reset.tick_sample();
    reset.board = BoardEndpoint::new(MockHardware::default(), BoardConfig::DEFAULT);
    reset.tick(); // the reset's HELLO, lost on the way
    reset.send(&ask);
    assert_eq!(reset.tick(), vec![hello_of(&BoardConfig::DEFAULT)]);
    for _ in 0..20 {
        assert_eq!(reset.tick(), vec![], "an idle board streams nothing");
    }
}

/// On a link with room for one frame a period, a streaming board asked
/// whether it reset keeps its SAMPLEs flowing and answers when there is
/// room, or first once the answer has waited `HELLO_MAX_WAIT_TICKS`; and it
/// never sends two answers with no SAMPLE between them: that is what a
/// reset board looks like, a false reset on a saturated link.
#[test]
fn a_saturated_link_keeps_the_samples_and_answers_later() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    let mut seq = rig.tick_sample().seq;
    let mut buf = [0u8; MAX_WIRE_LEN];
    let sample_len = Frame::Sample(Sample::default()).encode(&mut buf).unwrap();
    let hello_len = hello_of(&BoardConfig::DEFAULT).encode(&mut buf).unwrap();
    assert!(
        hello_len < sample_len,
        "HELLO {hello_len} B, SAMPLE {sample_len} B"
    );
    let ask = Frame::HelloRequest(HelloRequest { version: HOST_1_0 });
    let hello = hello_of(&BoardConfig::DEFAULT);
    let room = |rig: &mut Rig, bytes: Option<usize>| rig.board.hardware_mut().tx_room = bytes;

    // Room for a SAMPLE only: the SAMPLEs go, the answer waits ...
    room(&mut rig, Some(sample_len));
    rig.send(&ask);
    for k in 1..=HELLO_MAX_WAIT_TICKS {
        seq += 1;
        assert_eq!(rig.tick_sample().seq, seq, "tick {k} of the full link");
    }
    // ... and then goes first, that tick's SAMPLE lost (a TX overrun).
    assert_eq!(rig.tick(), vec![hello], "the overdue answer");
    seq += 1;
    assert_eq!(rig.tick_sample().seq, seq + 1);
    seq += 1;

    // Room for both: the SAMPLE, then the answer.
    room(&mut rig, None);
    rig.send(&ask);
    seq += 1;
    match rig.tick()[..] {
        [Frame::Sample(s), Frame::Hello(_)] => assert_eq!(s.seq, seq),
        ref other => panic!("expected SAMPLE then HELLO, got {other:?}"),
    }
    seq += 1;
    assert_eq!(rig.tick_sample().seq, seq);

    // Room for a HELLO only: a SAMPLE went since the last answer, so the
    // answer goes, alone ...
    room(&mut rig, Some(hello_len));
    rig.send(&ask);
    seq += 1;
    assert_eq!(rig.tick(), vec![hello]);
    // ... but not a second one before a SAMPLE has gone, overdue or not.
    rig.send(&ask);
    for _ in 0..=HELLO_MAX_WAIT_TICKS {
        seq += 1;
        assert_eq!(rig.tick(), vec![], "two answers with no SAMPLE between");
    }
    room(&mut rig, None);
    seq += 1;
    match rig.tick()[..] {
        [Frame::Sample(s), Frame::Hello(_)] => assert_eq!(s.seq, seq),
        ref other => panic!("expected SAMPLE then the held HELLO, got {other:?}"),
    }
    seq += 1;
    assert_eq!(rig.tick_sample().seq, seq, "one answer per request");
}

/// A stream whose first SAMPLE could not be sent has not streamed: a
/// pending HELLO still goes first (the host ignores HELLOs before its
/// session's first SAMPLE), not after a SAMPLE, where it would be read as
/// unsolicited.
#[test]
fn a_first_sample_that_was_not_sent_keeps_the_hello_first() {
    let mut rig = Rig::new(BoardConfig::DEFAULT);
    rig.tick(); // the boot HELLO
    rig.send(&Frame::HelloRequest(HelloRequest { version: HOST_1_0 }));
    rig.send(&Frame::Start);
    rig.board.hardware_mut().tx_full = true;
    assert_eq!(rig.tick(), vec![], "nothing fits");
    rig.board.hardware_mut().tx_full = false;
    let out = rig.tick();
    assert!(
        matches!(
            out[..],
            [Frame::Hello(_), Frame::Sample(Sample { seq: 1, .. })]
        ),
        "{out:?}"
    );
}

#[test]
fn start_without_handshake_is_answered_with_hello() {
    let mut rig = Rig::new(BoardConfig::DEFAULT);
    rig.tick();
    rig.send(&Frame::Start);
    assert_eq!(rig.tick(), vec![hello_of(&BoardConfig::DEFAULT)]);
    assert!(!rig.board.is_streaming());
    assert_eq!(rig.tick(), vec![]);
}

#[test]
fn version_mismatch_refuses_to_stream() {
    let mut rig = Rig::new(BoardConfig::DEFAULT);
    rig.tick();
    rig.send(&Frame::HelloRequest(HelloRequest {
        version: ProtocolVersion { major: 2, minor: 0 },
    }));
    rig.send(&Frame::Start);
    // One HELLO answers both the request and the refused START.
    assert_eq!(rig.tick(), vec![hello_of(&BoardConfig::DEFAULT)]);
    assert!(!rig.board.is_streaming());

    // A compatible request fixes it.
    rig.send(&Frame::HelloRequest(HelloRequest {
        version: ProtocolVersion { major: 1, minor: 3 },
    }));
    rig.send(&Frame::Start);
    assert!(rig.board.is_streaming());
}

#[test]
fn version_mismatch_while_streaming_stops_and_zeroes_pwm() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    rig.command([1000, 2000, 3000], Magnets::BOTH);
    assert_eq!(rig.hw().pwm, [1000, 2000, 3000]);
    rig.send(&Frame::HelloRequest(HelloRequest {
        version: ProtocolVersion { major: 0, minor: 9 },
    }));
    assert!(!rig.board.is_streaming());
    assert_eq!(rig.hw().pwm, [0; 3]);
    assert_eq!(
        rig.hw().magnets,
        Magnets::BOTH,
        "magnets are never dropped by a stop"
    );
    assert_eq!(rig.tick(), vec![hello_of(&BoardConfig::DEFAULT)]);
}

#[test]
fn streams_one_sample_per_tick_with_consecutive_seq() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    rig.board.hardware_mut().adc = AdcReadings {
        pots: [1, 2, 3],
        motor_shunt: 4,
        magnet_shunt: 5,
    };
    let first = rig.board.next_sample_seq();
    for i in 0..100u32 {
        let t = rig.now_us;
        let s = rig.tick_sample();
        assert_eq!(s.seq, first + i);
        assert_eq!(s.board_time_us, t);
        assert_eq!(s.adc.pots, [1, 2, 3]);
        assert_eq!(s.adc.motor_shunt, 4);
        assert_eq!(s.adc.magnet_shunt, 5);
        if i < 49 {
            // The watchdog has been fed by START only: not tripped yet.
            assert_eq!(s.status, StatusFlags::empty(), "tick {i}");
        }
    }
}

#[test]
fn commands_are_applied_at_once_and_acknowledged() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    let seq = rig.command([2500, -2500, 0], Magnets::MAGNET_0);
    assert_eq!(rig.hw().pwm, [2500, -2500, 0]);
    assert_eq!(rig.hw().magnets, Magnets::MAGNET_0);
    assert_eq!(rig.board.duty(), [2500, -2500, 0]);
    let s = rig.tick_sample();
    assert_eq!(s.last_command_seq, seq);
    assert_eq!(s.status, StatusFlags::MAGNET_0_ON);

    let seq = rig.command([0, 0, 10_000], Magnets::MAGNET_1);
    let s = rig.tick_sample();
    assert_eq!(s.last_command_seq, seq);
    assert_eq!(s.status, StatusFlags::MAGNET_1_ON);
    assert_eq!(rig.board.counters().commands_applied, 2);
}

#[test]
fn duty_beyond_full_scale_is_clamped_and_flagged_once() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    rig.command([i16::MAX, i16::MIN, -10_001], Magnets::NONE);
    assert_eq!(rig.hw().pwm, [10_000, -10_000, -10_000]);
    let s = rig.tick_sample();
    assert!(s.status.contains(StatusFlags::DUTY_CLAMPED));
    rig.command([10_000, -10_000, 0], Magnets::NONE);
    let s = rig.tick_sample();
    assert!(
        !s.status.contains(StatusFlags::DUTY_CLAMPED),
        "event flags clear once reported"
    );
}

#[test]
fn reserved_magnet_bits_are_not_passed_to_hardware() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    rig.command([0; 3], Magnets::from_bits(0xFD));
    assert_eq!(rig.hw().magnets, Magnets::MAGNET_0);
}

#[test]
fn commands_are_ignored_when_not_streaming() {
    let mut rig = Rig::new(BoardConfig::DEFAULT);
    rig.tick();
    rig.command([5000, 5000, 5000], Magnets::BOTH);
    assert_eq!(rig.hw().pwm, [0; 3]);
    assert_eq!(rig.hw().magnets, Magnets::NONE);
    assert_eq!(rig.board.last_command_seq(), 0);
    assert_eq!(rig.board.counters().commands_ignored, 1);
}

#[test]
fn command_split_across_reads_is_applied_when_complete() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    let frame = Frame::Command(Command {
        seq: 42,
        duty: [1, 2, 3],
        magnets: Magnets::NONE,
        last_sample_seq: 0,
    });
    let mut buf = [0u8; MAX_WIRE_LEN];
    let n = frame.encode(&mut buf).unwrap();
    for &b in &buf[..n - 1] {
        rig.board.on_rx_bytes(&[b]);
        assert_eq!(rig.hw().pwm, [0; 3]);
    }
    rig.board.on_rx_bytes(&buf[n - 1..n]);
    assert_eq!(rig.hw().pwm, [1, 2, 3]);
    assert_eq!(rig.board.last_command_seq(), 42);
}

/// Commands stop after tick 0; the watchdog must trip at the first tick
/// 50 ms later, not before, and zero PWM while the magnets stay on.
#[test]
fn watchdog_trips_after_timeout_and_zeroes_pwm() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    rig.command([3000, -3000, 3000], Magnets::BOTH);
    let fed_at = rig.now_us;
    rig.tick_sample(); // the command counts at this tick
    loop {
        let t = rig.now_us;
        let s = rig.tick_sample();
        let elapsed = t - fed_at;
        if elapsed < 50 * MS {
            assert!(
                !s.status.contains(StatusFlags::WATCHDOG_TRIPPED),
                "at {elapsed} µs"
            );
            assert_eq!(rig.hw().pwm, [3000, -3000, 3000]);
        } else {
            assert_eq!(elapsed, 50 * MS, "tripped late");
            assert!(s.status.contains(StatusFlags::WATCHDOG_TRIPPED));
            break;
        }
    }
    assert!(rig.board.watchdog_tripped());
    assert_eq!(rig.hw().pwm, [0; 3]);
    assert_eq!(
        rig.hw().magnets,
        Magnets::BOTH,
        "default policy keeps magnets"
    );
    let s = rig.tick_sample();
    assert!(
        s.status.contains(StatusFlags::WATCHDOG_TRIPPED),
        "level flag stays"
    );
    assert!(s
        .status
        .contains(StatusFlags::MAGNET_0_ON | StatusFlags::MAGNET_1_ON));
    assert_eq!(rig.board.counters().watchdog_trips, 1);

    // The next valid command clears it and is applied.
    rig.command([100, 200, 300], Magnets::BOTH);
    assert!(!rig.board.watchdog_tripped());
    assert_eq!(rig.hw().pwm, [100, 200, 300]);
    let s = rig.tick_sample();
    assert!(!s.status.contains(StatusFlags::WATCHDOG_TRIPPED));
}

#[test]
fn watchdog_armed_by_start_without_any_command() {
    let mut rig = Rig::streaming(BoardConfig {
        watchdog_timeout_ms: 5,
        ..BoardConfig::DEFAULT
    });
    // START counted at the tick in `streaming()` (t = 0); ticks 1..=4 ms fine.
    for _ in 1..5 {
        assert!(rig.tick_sample().status.is_empty());
    }
    assert!(rig
        .tick_sample()
        .status
        .contains(StatusFlags::WATCHDOG_TRIPPED));
}

#[test]
fn steady_commands_keep_the_watchdog_quiet() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    for _ in 0..1000 {
        rig.command([10, 20, 30], Magnets::NONE);
        assert!(rig.tick_sample().status.is_empty());
    }
    // Commands every 40 ms are still enough.
    for i in 0..400 {
        if i % 40 == 0 {
            rig.command([10, 20, 30], Magnets::NONE);
        }
        assert!(rig.tick_sample().status.is_empty(), "tick {i}");
    }
}

#[test]
fn watchdog_release_policy_drops_magnets() {
    let mut rig = Rig::streaming(BoardConfig {
        magnet_policy: MagnetPolicy::Release,
        ..BoardConfig::DEFAULT
    });
    rig.command([3000, 0, 0], Magnets::BOTH);
    for _ in 0..51 {
        rig.tick();
    }
    assert!(rig.board.watchdog_tripped());
    assert_eq!(rig.hw().pwm, [0; 3]);
    assert_eq!(rig.hw().magnets, Magnets::NONE);
}

#[test]
fn watchdog_across_board_clock_wraparound() {
    let mut rig = Rig::new(BoardConfig::DEFAULT);
    rig.now_us = u32::MAX - 20 * MS;
    rig.send(&Frame::HelloRequest(HelloRequest { version: HOST_1_0 }));
    rig.send(&Frame::Start);
    rig.command([1, 1, 1], Magnets::NONE);
    rig.tick();
    let mut ticks = 1;
    while !rig.board.watchdog_tripped() {
        rig.tick();
        ticks += 1;
        assert!(ticks <= 51, "did not trip");
    }
    assert_eq!(ticks, 51, "tripped early across the wrap");
}

#[test]
fn stop_zeroes_pwm_keeps_magnets_and_ends_stream() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    rig.command([4000, 4000, 4000], Magnets::MAGNET_1);
    rig.send(&Frame::Stop);
    assert_eq!(rig.hw().pwm, [0; 3]);
    assert_eq!(rig.hw().magnets, Magnets::MAGNET_1);
    assert_eq!(rig.tick(), vec![]);
    // No watchdog while stopped.
    for _ in 0..100 {
        rig.tick();
    }
    assert!(!rig.board.watchdog_tripped());
    // START again resumes; seq continues.
    let next = rig.board.next_sample_seq();
    rig.send(&Frame::Start);
    assert_eq!(rig.tick_sample().seq, next);
}

/// docs/protocol.md section 9: the first SAMPLE after reset has seq 0.
#[test]
fn the_first_sample_after_reset_has_seq_0() {
    let mut rig = Rig::new(BoardConfig::DEFAULT);
    // Idle ticks do not advance seq.
    for _ in 0..5 {
        rig.tick();
    }
    rig.send(&Frame::HelloRequest(HelloRequest { version: HOST_1_0 }));
    rig.send(&Frame::Start);
    let out = rig.tick();
    assert!(
        matches!(
            out[..],
            [Frame::Hello(_), Frame::Sample(Sample { seq: 0, .. })]
        ),
        "{out:?}"
    );
    assert_eq!(rig.tick_sample().seq, 1);
}

/// docs/protocol.md section 6: STOP clears WATCHDOG_TRIPPED (an idle board
/// has no watchdog), and START after it arms the watchdog afresh.
#[test]
fn stop_clears_watchdog_tripped_and_start_rearms_it() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    rig.command([3000, 0, 0], Magnets::MAGNET_0);
    for _ in 0..51 {
        rig.tick();
    }
    assert!(rig.board.watchdog_tripped());
    rig.send(&Frame::Stop);
    assert!(!rig.board.watchdog_tripped(), "STOP clears the flag");
    rig.tick();
    rig.send(&Frame::Start);
    let s = rig.tick_sample();
    assert!(!s.status.contains(StatusFlags::WATCHDOG_TRIPPED), "{s:?}");
    // Armed by START: trips 50 ms after it without a COMMAND.
    for _ in 1..50 {
        assert!(!rig
            .tick_sample()
            .status
            .contains(StatusFlags::WATCHDOG_TRIPPED));
    }
    assert!(rig
        .tick_sample()
        .status
        .contains(StatusFlags::WATCHDOG_TRIPPED));
}

/// docs/protocol.md sections 6 and 7: START while streaming does nothing;
/// in particular it does not feed the watchdog (only COMMANDs do).
#[test]
fn start_while_streaming_does_not_feed_the_watchdog() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    rig.command([3000, 0, 0], Magnets::NONE);
    let fed_at = rig.now_us;
    let seq = rig.board.next_sample_seq();
    let tripped_at = loop {
        rig.send(&Frame::Start);
        let t = rig.now_us;
        if rig
            .tick_sample()
            .status
            .contains(StatusFlags::WATCHDOG_TRIPPED)
        {
            break t;
        }
        assert!(t - fed_at <= 50 * MS, "not tripped 50 ms after the COMMAND");
    };
    assert_eq!(tripped_at - fed_at, 50 * MS);
    assert_eq!(rig.hw().pwm, [0; 3]);
    assert_eq!(rig.board.next_sample_seq(), seq + 51, "seq went on");
}

#[test]
fn rx_errors_are_flagged_in_the_next_sample_only() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    // A command with a corrupted CRC byte.
    let mut buf = [0u8; MAX_WIRE_LEN];
    let n = Frame::Command(Command::default()).encode(&mut buf).unwrap();
    buf[n - 2] ^= 0x01;
    rig.board.on_rx_bytes(&buf[..n]);
    let s = rig.tick_sample();
    assert!(s.status.contains(StatusFlags::RX_CRC_ERROR));
    assert!(!s.status.contains(StatusFlags::RX_FRAME_ERROR));
    assert!(rig.tick_sample().status.is_empty());

    // Garbage, then a board-to-host frame (an echo).
    rig.board.on_rx_bytes(&[0x13, 0x37, 0x00]);
    rig.send(&Frame::Sample(Sample::default()));
    let s = rig.tick_sample();
    assert!(s.status.contains(StatusFlags::RX_FRAME_ERROR));
    assert_eq!(rig.board.counters().rx_frame_errors, 2);
    assert_eq!(rig.board.counters().rx_crc_errors, 1);
}

#[test]
fn full_uart_drops_samples_and_reports_overrun() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    let before = rig.tick_sample().seq;
    rig.board.hardware_mut().tx_full = true;
    for _ in 0..3 {
        assert_eq!(rig.tick(), vec![]);
    }
    rig.board.hardware_mut().tx_full = false;
    let s = rig.tick_sample();
    assert_eq!(s.seq, before + 4, "the gap shows the 3 lost samples");
    assert!(s.status.contains(StatusFlags::TX_OVERRUN));
    assert_eq!(rig.board.counters().tx_dropped, 3);
    assert!(!rig.tick_sample().status.contains(StatusFlags::TX_OVERRUN));
}

#[test]
fn hello_retried_when_uart_full() {
    let mut rig = Rig::new(BoardConfig::DEFAULT);
    rig.board.hardware_mut().tx_full = true;
    rig.tick();
    rig.board.hardware_mut().tx_full = false;
    assert_eq!(rig.tick(), vec![hello_of(&BoardConfig::DEFAULT)]);
}

#[test]
fn hardware_faults_pass_through_and_other_bits_do_not() {
    let mut rig = Rig::streaming(BoardConfig::DEFAULT);
    rig.command([0; 3], Magnets::NONE);
    rig.board.hardware_mut().faults =
        StatusFlags::SUPPLY_FAULT | StatusFlags::ADC_OVERRUN | StatusFlags::WATCHDOG_TRIPPED;
    let s = rig.tick_sample();
    assert_eq!(
        s.status,
        StatusFlags::SUPPLY_FAULT | StatusFlags::ADC_OVERRUN
    );
    rig.board.hardware_mut().faults = StatusFlags::empty();
    assert!(rig.tick_sample().status.is_empty());
}

proptest! {
    /// Whatever the host sends, the board never panics and never drives a
    /// duty beyond full scale.
    #[test]
    fn random_host_bytes_are_harmless(
        chunks in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..64), 0..64),
    ) {
        let mut rig = Rig::new(BoardConfig::DEFAULT);
        for chunk in &chunks {
            rig.board.on_rx_bytes(chunk);
            rig.board.on_tick(rig.now_us);
            rig.now_us = rig.now_us.wrapping_add(MS);
            rig.board.hardware_mut().tx.clear();
            prop_assert!(rig.hw().pwm.iter().all(|d| d.unsigned_abs() <= 10_000));
        }
    }

    /// Valid commands between random junk are all applied, in order.
    #[test]
    fn commands_survive_junk(
        items in prop::collection::vec(
            (prop::collection::vec(any::<u8>(), 0..40), any::<[i16; 3]>()),
            1..20,
        ),
    ) {
        let mut rig = Rig::streaming(BoardConfig::DEFAULT);
        for (i, (junk, duty)) in items.iter().enumerate() {
            rig.board.on_rx_bytes(junk);
            rig.board.on_rx_bytes(&[0x00]);
            let seq = 1000 + i as u32;
            let duty = duty.map(|d| d.clamp(-10_000, 10_000));
            rig.send(&Frame::Command(Command { seq, duty, magnets: Magnets::NONE, last_sample_seq: 0 }));
            prop_assert_eq!(rig.board.last_command_seq(), seq);
            prop_assert_eq!(rig.hw().pwm, duty);
        }
    }
}

/// Protocol 1.1: a host that says 1.1 gets SAMPLE_TIMED, whose application
/// time is the board clock at which `last_command_seq` was applied: the
/// given arrival time with `on_rx_bytes_at`, the next tick's without.
#[test]
fn a_1_1_host_gets_the_time_each_command_was_applied() {
    let mut rig = Rig::new(BoardConfig::DEFAULT);
    rig.send(&Frame::HelloRequest(HelloRequest {
        version: ProtocolVersion { major: 1, minor: 1 },
    }));
    rig.send(&Frame::Start);
    let timed = |out: &[Frame]| match out {
        [.., Frame::SampleTimed(t)] => *t,
        other => panic!("expected a SAMPLE_TIMED last, got {other:?}"),
    };
    let first = timed(&rig.tick());
    assert_eq!(
        (first.sample.last_command_seq, first.last_command_time_us),
        (0, 0)
    );
    assert!(rig.board.sends_timed_samples());
    // Applied between ticks without a time: stamped with the next tick.
    rig.now_us = 7_000;
    let k = rig.command([10, 0, 0], Magnets::NONE);
    let t = timed(&rig.tick());
    assert_eq!(
        (t.sample.last_command_seq, t.last_command_time_us),
        (k, 7_000)
    );
    assert_eq!(t.sample.board_time_us, 7_000);
    // With its arrival time: stamped with it.
    rig.cmd_seq += 1;
    let c = Frame::Command(Command {
        seq: rig.cmd_seq,
        duty: [0; 3],
        magnets: Magnets::NONE,
        last_sample_seq: t.sample.seq,
    });
    let mut buf = [0u8; MAX_WIRE_LEN];
    let n = c.encode(&mut buf).unwrap();
    rig.board.on_rx_bytes_at(&buf[..n], 7_640);
    let t = timed(&rig.tick());
    assert_eq!(
        (t.sample.last_command_seq, t.last_command_time_us),
        (rig.cmd_seq, 7_640)
    );
    // No new command: the time stays that of the last one applied.
    assert_eq!(timed(&rig.tick()).last_command_time_us, 7_640);
}

/// A protocol 1.0 board (`protocol_minor` 0) announces 1.0 and sends plain
/// SAMPLEs to a 1.1 host; a 1.1 board sends plain SAMPLEs to a 1.0 host.
#[test]
fn sample_timed_only_when_both_sides_speak_1_1() {
    let board_1_0 = BoardConfig {
        protocol_minor: 0,
        ..BoardConfig::DEFAULT
    };
    for (config, host_minor, timed) in [
        (board_1_0, 1, false),
        (BoardConfig::DEFAULT, 0, false),
        (BoardConfig::DEFAULT, 1, true),
    ] {
        let mut rig = Rig::new(config);
        rig.send(&Frame::HelloRequest(HelloRequest {
            version: ProtocolVersion {
                major: 1,
                minor: host_minor,
            },
        }));
        rig.send(&Frame::Start);
        let out = rig.tick();
        let Frame::Hello(h) = out[0] else {
            panic!("{out:?}")
        };
        assert_eq!(h.version, config.version());
        assert_eq!(matches!(out[1], Frame::SampleTimed(_)), timed, "{out:?}");
        assert_eq!(matches!(out[1], Frame::Sample(_)), !timed, "{out:?}");
    }
    assert_eq!(board_1_0.version(), ProtocolVersion { major: 1, minor: 0 });
}
