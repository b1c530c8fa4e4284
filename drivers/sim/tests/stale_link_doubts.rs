//! SerialBoard asking a stale link for the board's HELLO (issue 22): the
//! cases in which the answer must not be taken for a reset. A board on a
//! real pseudo-terminal, scripted here: rdb-protocol's own `BoardEndpoint`
//! ticks every millisecond, and the script decides which of its frames
//! reach the host and when, which no simulator flag can (a link that
//! stalls again right after delivering an answer; an answer queued for
//! 300 ms behind COMMANDs, as on qemu's emulated UART).
//!
//! Margins are wide (the VM pauses for 100 ms and more): each case's
//! timings are far from the host's 20 ms stale limit and 100 ms retry.

use drivers::{Board, ErrorKind, SerialBoard, SerialConfig};
use rdb_protocol::{
    AdcReadings, BoardConfig, BoardEndpoint, BoardHardware, Decoder, Frame, Magnets,
};
use sim::pty::Pty;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Collects whole frames as the endpoint queues them.
#[derive(Default)]
struct Frames(Vec<Vec<u8>>);

impl BoardHardware for Frames {
    fn read_adc(&mut self) -> AdcReadings {
        AdcReadings {
            pots: [2900; 3],
            motor_shunt: 10,
            magnet_shunt: 0,
        }
    }
    fn set_pwm(&mut self, _: [i16; 3]) {}
    fn set_magnets(&mut self, _: Magnets) {}
    fn uart_write(&mut self, frame: &[u8]) -> bool {
        self.0.push(frame.to_vec());
        true
    }
}

fn is_hello(frame: &[u8]) -> bool {
    let mut d = Decoder::new();
    frame
        .iter()
        .filter_map(|&b| d.push(b))
        .any(|f| matches!(f, Ok(Frame::Hello(_))))
}

/// What happens to a frame the board sends, by the time since the script's
/// fault began (None before it).
enum Fate {
    Pass,
    Drop,
    /// Held back, then sent at this time after the fault began.
    HoldUntil(Duration),
}

/// The board on its own thread until `stop`: after `fault_after` of
/// streaming, `script(since_fault, is_hello, hellos_so_far)` decides each
/// frame's fate.
fn scripted_board(
    fault_after: Duration,
    script: impl Fn(Duration, bool, usize) -> Fate + Send + 'static,
    stop: Arc<AtomicBool>,
) -> (String, std::thread::JoinHandle<()>) {
    let pty = Pty::open().expect("pty");
    let path = pty.path().to_str().unwrap().to_string();
    let thread = std::thread::spawn(move || {
        let mut board = BoardEndpoint::new(Frames::default(), BoardConfig::default());
        let t0 = Instant::now();
        let mut streaming_since = None;
        let mut held: Vec<(Duration, Vec<u8>)> = Vec::new();
        let mut hellos = 0;
        let mut buf = [0u8; 512];
        while !stop.load(Ordering::Relaxed) {
            while let Ok(n) = pty.read(&mut buf) {
                if n == 0 {
                    break;
                }
                board.on_rx_bytes(&buf[..n]);
            }
            board.on_tick(t0.elapsed().as_micros() as u32);
            if board.is_streaming() {
                streaming_since.get_or_insert_with(Instant::now);
            }
            let fault = streaming_since
                .map(|s| s.elapsed())
                .and_then(|e| e.checked_sub(fault_after));
            for frame in std::mem::take(&mut board.hardware_mut().0) {
                let hello = is_hello(&frame);
                let fate = match fault {
                    None => Fate::Pass,
                    Some(since) => script(since, hello, hellos),
                };
                if hello && fault.is_some() {
                    hellos += 1;
                }
                match fate {
                    Fate::Pass => {
                        let _ = pty.write(&frame);
                    }
                    Fate::Drop => {}
                    Fate::HoldUntil(at) => held.push((at, frame)),
                }
            }
            if let Some(since) = fault {
                held.retain(|(at, frame)| {
                    let due = since >= *at;
                    if due {
                        let _ = pty.write(frame);
                    }
                    !due
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    (path, thread)
}

/// The scripted board (fault after 300 ms of streaming) against a host
/// that runs as rdbd's loop does (read, write, 1 ms) for 1.2 s: the resets
/// the host counted and the samples it got.
fn run_script(script: impl Fn(Duration, bool, usize) -> Fate + Send + 'static) -> (u64, usize) {
    let stop = Arc::new(AtomicBool::new(false));
    let (path, board) = scripted_board(Duration::from_millis(300), script, stop.clone());
    let got = host_run(&path, 1.2);
    stop.store(true, Ordering::Relaxed);
    board.join().unwrap();
    got
}

fn host_run(path: &str, seconds: f64) -> (u64, usize) {
    let mut b = SerialBoard::open(SerialConfig::new(path)).expect("open");
    let t0 = Instant::now();
    let mut samples = 0;
    while t0.elapsed() < Duration::from_secs_f64(seconds) {
        match b.read() {
            Ok(Some(_)) => samples += 1,
            Ok(None) => {}
            Err(e) if e.kind() == ErrorKind::Timeout => {}
            Err(e) => panic!("{e} (board_resets {})", b.health().board_resets),
        }
        let _ = b.write(&Default::default());
        std::thread::sleep(Duration::from_millis(1));
    }
    (b.health().board_resets, samples)
}

/// The link stalls (nothing from the board for 150 ms) but delivers the
/// board's first answer (to the request at 20 ms) alone: one HELLO, then
/// silence again, then SAMPLEs. One answer and 20 ms without a SAMPLE looked like
/// an idle board, counted as a reset; a stalled link does not answer twice.
#[test]
fn an_answer_followed_by_more_stall_is_not_a_reset() {
    let (resets, samples) = run_script(|since, hello, hellos| {
        // After 150 ms everything; before, the first answer alone.
        if since >= Duration::from_millis(150) || (hello && hellos == 0) {
            Fate::Pass
        } else {
            Fate::Drop
        }
    });
    assert_eq!(resets, 0, "a stall taken for a reset");
    assert!(samples > 300, "only {samples} samples");
}

/// The host asks during a 40 ms stall, SAMPLEs then flow again, and the
/// answer arrives 300 ms later (queued behind COMMANDs on a slow link).
/// Asking ended 100 ms after the last request once SAMPLEs flowed, so the
/// late answer read as an unsolicited HELLO: a reset.
#[test]
fn a_late_answer_is_not_a_reset() {
    let (resets, samples) = run_script(|since, hello, _| {
        if hello && since < Duration::from_millis(300) {
            Fate::HoldUntil(Duration::from_millis(340))
        } else if since < Duration::from_millis(40) {
            Fate::Drop
        } else {
            Fate::Pass
        }
    });
    assert_eq!(resets, 0, "a late answer taken for a reset");
    assert!(samples > 300, "only {samples} samples");
}

/// The board answers the host's first question alone (its tick's SAMPLE
/// lost with the stall), the host asks again at once, and the second answer
/// arrives 80 ms later right behind that tick's SAMPLE, in one read: what a
/// starved board process did (seen on a loaded machine: board_resets 1 with
/// no reset). Two answers, but with a SAMPLE between them: a stall.
#[test]
fn a_second_answer_behind_its_sample_in_one_read_is_not_a_reset() {
    let release = Duration::from_millis(100);
    let (resets, samples) = run_script(move |since, hello, hellos| match hellos {
        // The first answer alone; the SAMPLEs of the stall lost.
        0 => {
            if hello {
                Fate::Pass
            } else {
                Fate::Drop
            }
        }
        // Everything up to the second answer, held and sent together.
        1 => Fate::HoldUntil(release),
        // After it: nothing until the held frames are out, then the stream.
        _ if since < release + Duration::from_millis(5) => Fate::Drop,
        _ => Fate::Pass,
    });
    assert_eq!(resets, 0, "a SAMPLE between two answers taken for a reset");
    assert!(samples > 300, "only {samples} samples");
}
