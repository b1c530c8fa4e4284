//! Issue 12, the time from START to the host's first COMMAND: rdbd opens the
//! board (handshake) long before its loop's first cycle (real-time set-up,
//! the bus thread: 19-62 ms were measured), and START arms the board's
//! 50 ms watchdog. The board here is the reference endpoint over the
//! simulated robot, on a real pseudo-terminal, ticking on the wall clock.

use daemon::setup::{open_board, BoardSource};
use drivers::protocol::StatusFlags;
use drivers::{Calibration, ErrorKind, RawCommand};
use model::Robot;
use sim::pty::{serve_on_thread, Pty};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Regression (issue 12): SerialBoard sent START at the end of the
/// handshake, so a host that took longer than the watchdog to start its
/// loop found the board tripped before its first COMMAND.
#[test]
fn a_loop_that_starts_long_after_the_handshake_finds_the_watchdog_untripped() {
    let pty = Pty::open().unwrap();
    let port = pty.path().to_str().unwrap().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let server = serve_on_thread(pty, 1, stop.clone());
    let mut board = open_board(
        &BoardSource::Serial { port },
        &Robot::default_rdb(),
        &Calibration::default(),
    )
    .unwrap();
    // Three times the watchdog timeout between the handshake and the loop.
    std::thread::sleep(Duration::from_millis(150));
    let mut plant = board.plant();
    let b = plant.board();
    let mut samples = Vec::new();
    for _ in 0..200 {
        match b.read() {
            Ok(Some(s)) => samples.push(s),
            Ok(None) => {}
            // A loaded machine may pause this thread for 20 ms or more.
            Err(e) if e.kind() == ErrorKind::Timeout => {}
            Err(e) => panic!("{e}"),
        }
        b.write(&RawCommand::default()).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    stop.store(true, Ordering::Relaxed);
    let counters = server.join().unwrap();
    assert!(samples.len() > 20, "{} samples", samples.len());
    let tripped: Vec<u32> = samples
        .iter()
        .filter(|s| s.status.contains(StatusFlags::WATCHDOG_TRIPPED))
        .map(|s| s.seq)
        .collect();
    assert!(
        tripped.is_empty(),
        "watchdog tripped in samples {tripped:?}"
    );
    assert_eq!(counters.watchdog_trips, 0, "{counters:?}");
    // The first SAMPLE of the stream already acknowledges a COMMAND: START
    // and the first COMMAND came in the same cycle.
    assert!(samples[0].last_command_seq >= 1, "{:?}", samples[0]);
}
