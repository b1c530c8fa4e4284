//! The hot path does not allocate: `read()` + `write()` per cycle on SimBoard
//! and on SerialBoard (streaming over a pty to rdb-sim), counted by
//! allocation-counter's global allocator, which counts on the calling thread
//! only. Also the repeated errors of a lost link (Timeout) and of a closed
//! port (Disconnected).

use drivers::{Board, ErrorKind, RawCommand, SerialBoard, SerialConfig, SimHooks};
use sim::SimBoard;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

/// Allocations (a realloc counts as one) made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    allocation_counter::measure(f).count_total
}

#[test]
fn simboard_cycles_do_not_allocate() {
    let mut b = SimBoard::default_rdb(1);
    let cmd = RawCommand {
        duty: [3000, -3000, 1000],
        ..Default::default()
    };
    for _ in 0..10 {
        b.read().unwrap();
        b.write(&cmd).unwrap();
    }
    let n = allocations(|| {
        for _ in 0..2000 {
            let _ = b.read().unwrap();
            b.write(&cmd).unwrap();
            let _ = b.health();
            let _ = b.truth();
        }
    });
    assert_eq!(n, 0, "{n} allocations in 2000 cycles");
}

#[test]
fn serialboard_cycles_do_not_allocate() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rdb-sim"))
        .args(["--pty", "--exit-on-stdin-eof", "--disconnect-after-s", "4"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("start rdb-sim");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let path = line
        .trim()
        .strip_prefix("PTY ")
        .expect("PTY line")
        .to_string();
    let mut cfg = SerialConfig::new(&path);
    cfg.reconnect = false; // a failing open() formats its error: once per 100 ms
    let mut b = SerialBoard::open(cfg).expect("open");
    let cmd = RawCommand::default();
    for _ in 0..50 {
        let _ = b.read();
        let _ = b.write(&cmd);
        std::thread::sleep(Duration::from_millis(1));
    }
    let n = allocations(|| {
        for _ in 0..500 {
            let _ = b.read(); // Ok, or a Timeout when the VM pauses
            let _ = b.write(&cmd);
            let _ = b.health();
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    assert_eq!(n, 0, "{n} allocations in 500 streaming cycles");
    // After the simulator closes the pty: the first Disconnected carries
    // the OS error (allocates once); the repeated ones do not.
    let mut disconnected = false;
    for _ in 0..20_000 {
        if matches!(b.read(), Err(e) if e.kind() == ErrorKind::Disconnected) {
            disconnected = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(disconnected, "rdb-sim never disconnected");
    let n = allocations(|| {
        for _ in 0..200 {
            assert_eq!(b.read().unwrap_err().kind(), ErrorKind::Disconnected);
            assert_eq!(b.write(&cmd).unwrap_err().kind(), ErrorKind::Disconnected);
        }
    });
    assert_eq!(n, 0, "{n} allocations in 200 disconnected cycles");
    let _ = child.kill();
    let _ = child.wait();
}
