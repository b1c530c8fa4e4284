//! The hot path does not allocate: `read()` + `write()` per cycle on SimBoard
//! and on SerialBoard (streaming over a pty to rdb-sim), counted by a global
//! allocator that counts on the calling thread only. Also the repeated errors
//! of a lost link (Timeout) and of a closed port (Disconnected).

use drivers::{Board, ErrorKind, RawCommand, SerialBoard, SerialConfig, SimBoard};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counters are thread-local
// `Cell`s with const initialisers, which never allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn allocations(f: impl FnOnce()) -> u64 {
    COUNT.with(|c| c.set(0));
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    COUNT.with(Cell::get)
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
            let _ = b.sim_truth();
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
