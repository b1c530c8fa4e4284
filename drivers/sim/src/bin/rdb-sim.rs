//! rdb-sim: the simulated robot and its I/O board on a pseudo-terminal, in
//! real time, so that rdbd (or any host) runs its real serial code path.
//!
//! `rdb-sim --pty` prints `PTY <slave path>` as the first line of stdout,
//! then runs the board on its own 1 kHz timer (`clock_nanosleep` with
//! absolute deadlines on CLOCK_MONOTONIC; a missed period is skipped, never
//! caught up in a burst). docs/simulator.md has the model, the parameters and
//! the fault flags.
//!
//! Diagnostics are `tracing` events on stderr (`RUST_LOG`, default `info`;
//! `--log-format json` for journald and scripts): what the host does on the
//! link (first frame, START/STOP, watchdog, TX overflow), injected faults,
//! disconnects, resets, and the exit reason with the board's counters. The
//! loop logs transitions only, never one line per tick.
//!
//! Exits 0 on SIGINT/SIGTERM, on `--duration-s`, after `--disconnect-after-s`
//! (unless `--reopen-after-ms`), and with `--exit-on-stdin-eof` when stdin
//! closes (tests use that so that a dead test never leaves a simulator behind).

use clap::Parser;
use drivers::protocol::{BoardConfig, BoardCounters, BoardEndpoint, MagnetPolicy, StatusFlags};
use drivers::{Calibration, SimTruth};
use logging::LogFormat;
use nix::sys::time::TimeSpec;
use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};
use sim::link::{BoardClock, DelayLine, LatencyTruth};
use sim::pty::Pty;
use sim::{SimHardware, SimParams, SimRobot, TxFaults};
use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use tracing::{debug, error, info, warn};

/// The simulated RDB and its I/O board on a pseudo-terminal.
#[derive(Debug, Parser)]
#[command(name = "rdb-sim", version)]
struct Args {
    /// Open a pseudo-terminal and serve the wire protocol on it (the only
    /// transport so far; required).
    #[arg(long)]
    pty: bool,
    /// Simulator parameters (TOML, the format of drivers/sim/config/sim.toml);
    /// default: the shipped file.
    #[arg(long, value_name = "FILE")]
    sim_config: Option<PathBuf>,
    /// Seed of sensor noise, fault injection and the run's perturbations
    /// (start pose, carpet; docs/simulator.md, "Perturbations"): the same
    /// seed gives the same robot and the same noise sequence.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also make PATH a symlink to the current pty slave (updated on
    /// reopen), so a host can reconnect to a stable path. An old symlink
    /// there is replaced; anything else there is refused.
    #[arg(long, value_name = "PATH")]
    link: Option<PathBuf>,
    /// Flip one random bit of each transmitted byte with probability P.
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    corrupt_rate: f64,
    /// Drop each transmitted frame whole with probability P.
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    drop_rate: f64,
    /// Freeze the board (no ticks: no SAMPLEs, no COMMANDs handled, physics
    /// paused) for N ms ...
    #[arg(long, value_name = "N", default_value_t = 0)]
    stall_ms: u64,
    /// ... every S seconds.
    #[arg(long, value_name = "S", default_value_t = 1.0, value_parser = cmdline::positive)]
    stall_every_s: f64,
    /// Close the pty master after S seconds: the host sees EIO / hang-up.
    #[arg(long, value_name = "S", value_parser = cmdline::non_negative)]
    disconnect_after_s: Option<f64>,
    /// After a disconnect, open a new pty after N ms (a board plugged in
    /// again: fresh reset), print its `PTY` line and update --link.
    #[arg(long, value_name = "N")]
    reopen_after_ms: Option<u64>,
    /// Reset the board after S seconds (as a brown-out would): PWM 0,
    /// magnets off, idle, an unsolicited HELLO; the robot keeps its state.
    #[arg(long, value_name = "S", value_parser = cmdline::non_negative)]
    reset_after_s: Option<f64>,
    /// Lose the HELLO the reset sends (as a dropped frame would): the host
    /// must ask (HELLO_REQUEST) to learn of the reset.
    #[arg(long, requires = "reset_after_s")]
    lose_reset_hello: bool,
    /// Hold the motor supply's fault line after S seconds (a brown-out the
    /// supervisor sees): SUPPLY_FAULT in every SAMPLE from then on.
    #[arg(long, value_name = "S", value_parser = cmdline::non_negative)]
    supply_fault_after_s: Option<f64>,
    /// Hold the magnet driver's fault line after S seconds (an open coil):
    /// MAGNET_FAULT in every SAMPLE from then on.
    #[arg(long, value_name = "S", value_parser = cmdline::non_negative)]
    magnet_fault_after_s: Option<f64>,
    /// The board goes deaf after S seconds (its receive line dies): it
    /// streams on, gets no COMMAND, its watchdog trips and
    /// last_command_seq stands still.
    #[arg(long, value_name = "S", value_parser = cmdline::non_negative)]
    deaf_after_s: Option<f64>,
    /// After S seconds the board sends its next SAMPLE over and over (a
    /// firmware or USB stack stuck on one frame): the same seq and readings
    /// every tick.
    #[arg(long, value_name = "S", value_parser = cmdline::non_negative)]
    repeat_sample_after_s: Option<f64>,
    /// Stop after S seconds.
    #[arg(long, value_name = "S", value_parser = cmdline::non_negative)]
    duration_s: Option<f64>,
    /// Announce an N-bit ADC in HELLO (default 12). Only the announcement:
    /// the counts stay those of the shipped 12-bit calibration. For testing
    /// a host's handshake check.
    #[arg(long, value_name = "N", default_value_t = drivers::protocol::ADC_BITS)]
    adc_bits: u8,
    /// The board's watchdog timeout, ms, announced in HELLO (default 50).
    #[arg(long, value_name = "N", default_value_t = drivers::protocol::DEFAULT_WATCHDOG_TIMEOUT_MS)]
    watchdog_ms: u16,
    /// The magnet policy announced in HELLO: 0 keep (default), 1 release;
    /// other values are what a newer board might send (they behave as 0).
    #[arg(long, value_name = "N", default_value_t = 0)]
    magnet_policy: u8,
    /// Delay every burst of board → host bytes by N µs (a USB-serial
    /// adapter's latency timer, a slow USB stack): the link latency rdbd's
    /// control-latency figure must show (docs/simulator.md).
    #[arg(long, value_name = "N", default_value_t = 0)]
    link_latency_us: u32,
    /// ... plus a uniform random 0..=N µs per burst (order kept).
    #[arg(long, value_name = "N", default_value_t = 0)]
    link_jitter_us: u32,
    /// The board clock's reading at the start, µs (it wraps at 2^32: e.g.
    /// 4294000000 wraps 967 ms in), the offset rdbd estimates.
    #[arg(long, value_name = "N", default_value_t = 0)]
    clock_offset_us: u32,
    /// The board clock runs this many ppm fast (negative: slow) against the
    /// host's, as a board's crystal does (±100 ppm at most; an RC oscillator
    /// up to ±1 %): the drift rdbd estimates.
    #[arg(long, value_name = "PPM", default_value_t = 0.0)]
    clock_drift_ppm: f64,
    /// The protocol version the board speaks and announces: 1.1 (default:
    /// SAMPLE_TIMED to a 1.1 host) or 1.0 (an older board: plain SAMPLEs).
    #[arg(long, value_name = "VERSION", default_value = "1.1", value_parser = ["1.0", "1.1"])]
    protocol: String,
    /// At exit, write the control latency the board saw (every COMMAND
    /// applied: periods and µs from the SAMPLE it names to the first SAMPLE
    /// after it, and to its application) as JSON: p50, p99, max.
    #[arg(long, value_name = "FILE")]
    latency_truth: Option<PathBuf>,
    /// Exit when stdin reaches end of file.
    #[arg(long)]
    exit_on_stdin_eof: bool,
    /// Write the true state as CSV at 100 Hz (time, φ, φ̇, θ₁..θ₃, distance,
    /// energies).
    #[arg(long, value_name = "FILE")]
    truth_log: Option<PathBuf>,
    /// Log on stderr as `text` (coloured on a terminal) or `json` (one object
    /// per line). RUST_LOG filters (default info; debug adds stalls, timer
    /// overruns and rejected host frames).
    #[arg(long, value_name = "FORMAT", default_value_t = LogFormat::Text)]
    log_format: LogFormat,
}

fn main() -> ExitCode {
    let args: Args = cmdline::parse();
    logging::init(args.log_format);
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            error!("{e}");
            ExitCode::FAILURE
        }
    }
}

const PERIOD_NS: i64 = 1_000_000;

/// Board ticks without a TX drop that end a drop episode (1 s).
const TX_QUIET_TICKS: u64 = 1000;

/// Why the board loop ended: the `reason` of rdb-sim's last log line.
#[derive(Debug, Clone, Copy)]
enum Exit {
    /// SIGINT or SIGTERM.
    Signal,
    /// `--exit-on-stdin-eof` and stdin closed.
    StdinClosed,
    /// `--duration-s` elapsed.
    Duration,
    /// `--disconnect-after-s` without `--reopen-after-ms`.
    Disconnected,
}

fn now_ns() -> i64 {
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC exists");
    t.tv_sec() * 1_000_000_000 + t.tv_nsec()
}

fn sleep_until(deadline_ns: i64) {
    let ts = TimeSpec::new(deadline_ns / 1_000_000_000, deadline_ns % 1_000_000_000);
    // EINTR (a signal) just ends this sleep early; the loop re-checks.
    let _ = clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &ts,
    );
}

fn open_pty(link: Option<&PathBuf>, board: &BoardConfig) -> Result<Pty, String> {
    let pty = Pty::open().map_err(|e| format!("cannot open a pseudo-terminal: {e}"))?;
    if let Some(link) = link {
        // Only an old symlink is replaced: anything else there is someone's.
        refuse_unless_symlink("--link", link)?;
        // Atomic replace: a host never sees the link missing.
        let mut tmp = link.as_os_str().to_owned();
        tmp.push(".rdb-sim-tmp");
        let tmp = PathBuf::from(tmp);
        refuse_unless_symlink("--link's temporary link", &tmp)?;
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(pty.path(), &tmp)
            .and_then(|()| std::fs::rename(&tmp, link))
            .map_err(|e| format!("cannot make symlink {}: {e}", link.display()))?;
    }
    let mut out = std::io::stdout().lock();
    writeln!(out, "PTY {}", pty.path().display())
        .and_then(|()| out.flush())
        .map_err(|e| format!("stdout: {e}"))?;
    info!(
        pty = %pty.path().display(),
        link = link.map(|l| tracing::field::display(l.display())),
        board_id = format_args!("{:#010x}", board.board_id),
        adc_bits = board.adc_bits,
        watchdog_ms = board.watchdog_timeout_ms,
        magnet_policy = board.magnet_policy.as_u8(),
        "serving the board"
    );
    Ok(pty)
}

/// Refuses a `path` that exists and is not a symlink (a regular file, a
/// directory, a device): replacing it by a link would lose it.
fn refuse_unless_symlink(what: &str, path: &Path) -> Result<(), String> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_symlink() => Err(format!(
            "{what} {}: exists and is not a symlink ({}); it is not replaced by a link to the \
             pty: give another path, or remove it",
            path.display(),
            if m.is_dir() {
                "a directory"
            } else if m.is_file() {
                "a regular file"
            } else {
                "not a regular file"
            }
        )),
        _ => Ok(()),
    }
}

fn check_rates(args: &Args) -> Result<(), String> {
    for (name, p) in [
        ("--corrupt-rate", args.corrupt_rate),
        ("--drop-rate", args.drop_rate),
    ] {
        if !(0.0..=1.0).contains(&p) {
            return Err(format!("{name} must be a probability in [0, 1], got {p}"));
        }
    }
    let max = BoardClock::MAX_DRIFT_PPM;
    if !(-max..=max).contains(&args.clock_drift_ppm) {
        return Err(format!(
            "--clock-drift-ppm must be within ±{max} ppm, got {}",
            args.clock_drift_ppm
        ));
    }
    Ok(())
}

fn sim_params(path: Option<&Path>) -> Result<SimParams, String> {
    let Some(path) = path else {
        return Ok(SimParams::default());
    };
    let text = files::read_to_string(path, files::CONFIG)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    SimParams::from_toml_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// A flag the SIGINT/SIGTERM handler sets.
fn flag_on_signal() -> Result<Arc<AtomicBool>, String> {
    let flag = Arc::new(AtomicBool::new(false));
    let set = flag.clone();
    ctrlc::set_handler(move || set.store(true, Ordering::SeqCst))
        .map_err(|e| format!("cannot install the SIGINT/SIGTERM handler: {e}"))?;
    Ok(flag)
}

/// A flag set when stdin reaches end of file (read on its own thread).
fn flag_on_stdin_eof() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let set = flag.clone();
    std::thread::spawn(move || {
        let mut sink = [0u8; 256];
        let mut stdin = std::io::stdin();
        while matches!(stdin.read(&mut sink), Ok(n) if n > 0) {}
        set.store(true, Ordering::SeqCst);
    });
    flag
}

fn create_truth_log(path: &Path) -> Result<csv::Writer<File>, String> {
    let mut w = csv::Writer::from_path(path)
        .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    w.write_record([
        "time_s",
        "phi_rad",
        "phi_dot_rad_s",
        "theta1_rad",
        "theta2_rad",
        "theta3_rad",
        "distance_mm",
        "motor_energy_j",
        "magnet_energy_j",
    ])
    .map_err(|e| format!("truth log: {e}"))?;
    Ok(w)
}

fn write_truth_row(w: &mut csv::Writer<impl Write>, t: &SimTruth) -> Result<(), String> {
    w.write_record([
        format!("{:.3}", t.time_s),
        format!("{:.6}", t.phi),
        format!("{:.6}", t.phi_dot),
        format!("{:.6}", t.theta[0]),
        format!("{:.6}", t.theta[1]),
        format!("{:.6}", t.theta[2]),
        format!("{:.3}", t.distance_mm),
        format!("{:.4}", t.motor_energy_j),
        format!("{:.4}", t.magnet_energy_j),
    ])
    .map_err(|e| format!("truth log: {e}"))
}

/// Logs the fault injection asked for on the command line, once at start.
fn log_fault_plan(args: &Args) {
    let any = args.corrupt_rate > 0.0
        || args.drop_rate > 0.0
        || args.stall_ms > 0
        || args.disconnect_after_s.is_some()
        || args.reset_after_s.is_some()
        || args.supply_fault_after_s.is_some()
        || args.magnet_fault_after_s.is_some()
        || args.deaf_after_s.is_some()
        || args.repeat_sample_after_s.is_some();
    if any {
        info!(
            corrupt_rate = args.corrupt_rate,
            drop_rate = args.drop_rate,
            stall_ms = args.stall_ms,
            stall_every_s = (args.stall_ms > 0).then_some(args.stall_every_s),
            disconnect_after_s = args.disconnect_after_s,
            reopen_after_ms = args.reopen_after_ms,
            reset_after_s = args.reset_after_s,
            lose_reset_hello = args.lose_reset_hello,
            supply_fault_after_s = args.supply_fault_after_s,
            magnet_fault_after_s = args.magnet_fault_after_s,
            deaf_after_s = args.deaf_after_s,
            repeat_sample_after_s = args.repeat_sample_after_s,
            "fault injection on"
        );
    }
}

/// The board's side of the link between its ticks: the host's bytes are
/// applied as they arrive (a COMMAND at once, stamped with the board time),
/// the delayed board bytes go out when due.
struct Link {
    line: DelayLine,
    truth: LatencyTruth,
    clock: BoardClock,
    /// The board's receive line is dead (`--deaf-after-s`): the host's
    /// bytes are read from the pty and dropped.
    deaf: bool,
}

impl Link {
    /// The host's bytes, applied now.
    fn serve_rx(
        &mut self,
        port: &Pty,
        board: &mut BoardEndpoint<SimHardware>,
        rx: &mut [u8],
        now: i64,
    ) -> Result<(), String> {
        loop {
            match port.read(rx) {
                Ok(0) => return Ok(()),
                Ok(_) if self.deaf => {}
                Ok(n) => {
                    let at = self.clock.at(now);
                    let streaming = board.is_streaming();
                    self.truth.on_host_bytes(&rx[..n], at, streaming);
                    board.on_rx_bytes_at(&rx[..n], at);
                }
                Err(e) => return Err(format!("{}: {e}", port.path().display())),
            }
        }
    }

    /// The board's bytes out: directly from its TX buffer (as much as the
    /// pty takes; the rest waits there, and a host that does not read
    /// fills it), or through the delay line, which takes them from the
    /// buffer only while it holds less than the buffer's size.
    fn serve_tx(
        &mut self,
        port: &Pty,
        board: &mut BoardEndpoint<SimHardware>,
        now: i64,
    ) -> Result<(), String> {
        let hw = board.hardware_mut();
        let fail = |e: std::io::Error| format!("{}: {e}", port.path().display());
        if self.line.is_direct() {
            let pending = hw.tx_pending();
            if !pending.is_empty() {
                let n = port.write(pending).map_err(fail)?;
                hw.tx_consume(n);
            }
            return Ok(());
        }
        if self.line.held() < sim::board::TX_BUFFER_LEN {
            self.line.push(now, hw.tx_pending());
            let n = hw.tx_pending().len();
            hw.tx_consume(n);
        }
        let mut due = Vec::new();
        self.line.take_due(now, &mut due);
        if !due.is_empty() {
            let n = port.write(&due).map_err(fail)?;
            self.line.push_front_now(now, &due[n..]);
        }
        Ok(())
    }

    /// Serves the link until wall time `until`: waits for host bytes or the
    /// next delayed burst, whichever comes first.
    fn serve_until(
        &mut self,
        port: &Pty,
        board: &mut BoardEndpoint<SimHardware>,
        rx: &mut [u8],
        until: i64,
    ) -> Result<(), String> {
        loop {
            let now = now_ns();
            self.serve_rx(port, board, rx, now)?;
            self.serve_tx(port, board, now)?;
            if now >= until {
                return Ok(());
            }
            let wake = self
                .line
                .next_due()
                .map_or(until, |d| d.min(until))
                .max(now);
            port.wait_readable(wake - now);
        }
    }
}

/// The board's injected misbehaviour (`--supply-fault-after-s`,
/// `--magnet-fault-after-s`, `--deaf-after-s`, `--repeat-sample-after-s`),
/// each switched on once at its time and kept (over a reset too).
#[derive(Debug, Default)]
struct Misbehaviour {
    fault_lines: StatusFlags,
    deaf: bool,
    repeating: bool,
}

impl Misbehaviour {
    fn at(
        &mut self,
        args: &Args,
        elapsed_s: f64,
        board: &mut BoardEndpoint<SimHardware>,
        link: &mut Link,
    ) {
        let due = |after: Option<f64>| after.is_some_and(|a| elapsed_s >= a);
        let mut lines = self.fault_lines;
        if due(args.supply_fault_after_s) {
            lines |= StatusFlags::SUPPLY_FAULT;
        }
        if due(args.magnet_fault_after_s) {
            lines |= StatusFlags::MAGNET_FAULT;
        }
        if lines != self.fault_lines {
            self.fault_lines = lines;
            warn!(faults = ?lines, "fault line held: the board reports it in every SAMPLE");
        }
        board.hardware_mut().set_fault_lines(self.fault_lines);
        if !self.deaf && due(args.deaf_after_s) {
            self.deaf = true;
            warn!("receive line dead: the host's bytes are dropped");
        }
        link.deaf = self.deaf;
        if !self.repeating && due(args.repeat_sample_after_s) {
            self.repeating = true;
            board.hardware_mut().repeat_frames();
            warn!("stuck: the next frame is sent over and over");
        }
    }
}

/// One board tick: the host's bytes that came meanwhile, a tick of physics
/// and of the board, the board's bytes out.
fn serve_tick(
    port: &Pty,
    board: &mut BoardEndpoint<SimHardware>,
    link: &mut Link,
    rx: &mut [u8],
    now: i64,
) -> Result<(), String> {
    link.serve_rx(port, board, rx, now)?;
    board.hardware_mut().robot_mut().step_tick();
    let board_us = link.clock.at(now);
    let seq = board.next_sample_seq();
    board.on_tick(board_us);
    if board.next_sample_seq() != seq {
        link.truth.on_sample(seq, board_us);
    }
    link.serve_tx(port, board, now)
}

/// Turns changes of one board's link state into log events, so that the
/// 1 kHz loop logs transitions, not states. A reset board gets a new one.
#[derive(Debug, Default)]
struct LinkWatch {
    last: BoardCounters,
    streaming: bool,
    watchdog_tripped: bool,
    /// While frames are being dropped: (drops before the episode, tick of
    /// the newest drop).
    dropping: Option<(u32, u64)>,
}

impl LinkWatch {
    fn observe(&mut self, board: &BoardEndpoint<SimHardware>, tick: u64) {
        let c = board.counters();
        if self.last.rx_frames == 0 && c.rx_frames > 0 {
            info!("host connected: first frame since the board's reset");
        }
        if board.is_streaming() != self.streaming {
            self.streaming = board.is_streaming();
            if self.streaming {
                info!("streaming started (host sent START)");
            } else {
                info!("streaming stopped (STOP, or an incompatible HELLO_REQUEST)");
            }
        }
        if board.watchdog_tripped() != self.watchdog_tripped {
            self.watchdog_tripped = board.watchdog_tripped();
            if self.watchdog_tripped {
                warn!(
                    timeout_ms = board.config().watchdog_timeout_ms,
                    "watchdog tripped: no COMMAND from the host in time (host gone?), PWM zeroed"
                );
            } else {
                info!("watchdog cleared");
            }
        }
        if c.rx_crc_errors != self.last.rx_crc_errors {
            debug!(total = c.rx_crc_errors, "host frame rejected: bad CRC");
        }
        if c.rx_frame_errors != self.last.rx_frame_errors {
            debug!(
                total = c.rx_frame_errors,
                "bad frame from the host (framing, length or type)"
            );
        }
        if c.tx_dropped != self.last.tx_dropped {
            match &mut self.dropping {
                Some((_, newest)) => *newest = tick,
                None => {
                    warn!(
                        total = c.tx_dropped,
                        "TX buffer full: the host is not reading, frames dropped"
                    );
                    self.dropping = Some((self.last.tx_dropped, tick));
                }
            }
        } else if let Some((before, newest)) = self.dropping {
            if tick - newest >= TX_QUIET_TICKS {
                info!(
                    dropped = c.tx_dropped.wrapping_sub(before),
                    "TX buffer draining again"
                );
                self.dropping = None;
            }
        }
        self.last = c;
    }
}

fn run(args: &Args) -> Result<(), String> {
    if !args.pty {
        return Err("nothing to do: pass --pty (the only transport)".into());
    }
    check_rates(args)?;
    let params = sim_params(args.sim_config.as_deref())?;
    let signalled = flag_on_signal()?;
    let stdin_closed = args.exit_on_stdin_eof.then(flag_on_stdin_eof);
    let mut truth_log = args
        .truth_log
        .as_deref()
        .map(create_truth_log)
        .transpose()?;

    let robot = model::Robot::default_rdb();
    let faults = TxFaults {
        corrupt_rate: args.corrupt_rate,
        drop_rate: args.drop_rate,
    };
    let new_board = |seed: u64| {
        let sim = SimRobot::new(params, &robot, Calibration::default(), seed);
        let config = BoardConfig {
            board_id: 0x5151_0000 | (seed as u32 & 0xFFFF),
            adc_bits: args.adc_bits,
            watchdog_timeout_ms: args.watchdog_ms,
            magnet_policy: MagnetPolicy::from_u8(args.magnet_policy),
            protocol_minor: u8::from(args.protocol == "1.1"),
            ..BoardConfig::DEFAULT
        };
        BoardEndpoint::new(SimHardware::new(sim, faults, seed), config)
    };
    let mut board = new_board(args.seed);
    let mut pty = Some(open_pty(args.link.as_ref(), board.config())?);
    log_fault_plan(args);

    let mut watch = LinkWatch::default();
    let mut link = Link {
        line: DelayLine::new(args.link_latency_us, args.link_jitter_us, args.seed),
        truth: LatencyTruth::new(),
        clock: BoardClock::new(now_ns(), args.clock_offset_us, args.clock_drift_ppm),
        deaf: false,
    };
    let mut misbehaving = Misbehaviour::default();
    if args.clock_offset_us != 0 || args.clock_drift_ppm != 0.0 {
        info!(
            offset_us = args.clock_offset_us,
            drift_ppm = args.clock_drift_ppm,
            "board clock: set offset and drift"
        );
    }
    if !link.line.is_direct() {
        info!(
            latency_us = args.link_latency_us,
            jitter_us = args.link_jitter_us,
            "link latency on: board -> host bytes delayed"
        );
    }
    let mut rx = [0u8; 4096];
    let mut ticks: u64 = 0;
    let mut missed: u64 = 0;
    let mut stall_until: Option<i64> = None;
    let stall_every_ticks = (args.stall_every_s * 1000.0).round().max(1.0) as u64;
    let start = now_ns();
    let mut deadline = start + PERIOD_NS;
    let mut disconnected_at: Option<i64> = None;
    let mut reopened = false;
    let mut reset_done = false;
    let exit = loop {
        if signalled.load(Ordering::SeqCst) {
            break Exit::Signal;
        }
        if stdin_closed
            .as_ref()
            .is_some_and(|f| f.load(Ordering::SeqCst))
        {
            break Exit::StdinClosed;
        }
        // A stalled board handles nothing between ticks either.
        match pty.as_ref() {
            Some(port) if stall_until.is_none() => {
                link.serve_until(port, &mut board, &mut rx, deadline)?
            }
            _ => sleep_until(deadline),
        }
        let now = now_ns();
        if now - deadline >= PERIOD_NS {
            // Overrun (a hypervisor pause): skip the missed periods.
            let skip = (now - deadline) / PERIOD_NS;
            missed += skip as u64;
            deadline += skip * PERIOD_NS;
            debug!(skipped = skip, "timer overrun: periods skipped");
        }
        deadline += PERIOD_NS;
        let elapsed_s = (now - start) as f64 * 1e-9;
        let elapsed_ms = (now - start) / 1_000_000;
        if args.duration_s.is_some_and(|d| elapsed_s >= d) {
            break Exit::Duration;
        }
        if let (Some(after), false) = (args.disconnect_after_s, reopened) {
            if disconnected_at.is_none() && elapsed_s >= after {
                pty = None; // closes master and our slave fd: the host sees hang-up
                disconnected_at = Some(now);
                info!(elapsed_ms, "disconnected: pty closed");
                if args.reopen_after_ms.is_none() {
                    break Exit::Disconnected;
                }
            }
        }
        if let (Some(t), Some(ms)) = (disconnected_at, args.reopen_after_ms) {
            if pty.is_none() && now - t >= ms as i64 * 1_000_000 {
                board = new_board(args.seed.wrapping_add(1));
                watch = LinkWatch::default();
                info!(elapsed_ms, "reopening: a fresh board on a new pty");
                pty = Some(open_pty(args.link.as_ref(), board.config())?);
                reopened = true;
            }
        }
        if let (Some(after), false) = (args.reset_after_s, reset_done) {
            if elapsed_s >= after {
                // A fresh endpoint over the same robot: the MCU rebooted.
                let cfg = *board.config();
                let mut hw = board.into_hardware();
                if args.lose_reset_hello {
                    hw.lose_next_frames(1); // the reset's HELLO is the first
                }
                board = BoardEndpoint::new(hw, cfg);
                watch = LinkWatch::default();
                reset_done = true;
                info!(
                    elapsed_ms,
                    hello_lost = args.lose_reset_hello,
                    "board reset (brown-out): PWM 0, magnets off, idle, unsolicited HELLO"
                );
            }
        }
        misbehaving.at(args, elapsed_s, &mut board, &mut link);
        let Some(port) = pty.as_ref() else {
            continue;
        };
        if let Some(until) = stall_until {
            if now < until {
                continue;
            }
            stall_until = None;
        }
        ticks += 1;
        if args.stall_ms > 0 && ticks % stall_every_ticks == 0 {
            stall_until = Some(now + args.stall_ms as i64 * 1_000_000);
            debug!(stall_ms = args.stall_ms, "stall injected: board frozen");
        }
        serve_tick(port, &mut board, &mut link, &mut rx, now)?;
        watch.observe(&board, ticks);
        if let Some(w) = truth_log.as_mut() {
            if ticks % 10 == 0 {
                write_truth_row(w, &board.hardware().robot().truth())?;
            }
        }
    };
    if let Some(mut w) = truth_log {
        w.flush().map_err(|e| format!("truth log: {e}"))?;
    }
    if let Some(path) = &args.latency_truth {
        std::fs::write(path, link.truth.summary_json(ticks, missed))
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    let c = board.counters();
    info!(
        reason = ?exit,
        ticks,
        missed_periods = missed,
        rx_frames = c.rx_frames,
        rx_crc_errors = c.rx_crc_errors,
        rx_frame_errors = c.rx_frame_errors,
        commands = c.commands_applied,
        watchdog_trips = c.watchdog_trips,
        tx_dropped = c.tx_dropped,
        "stopped"
    );
    Ok(())
}
