//! rdb-sim: the simulated robot and its I/O board on a pseudo-terminal, in
//! real time, so that rdbd (or any host) runs its real serial code path.
//!
//! `rdb-sim --pty` prints `PTY <slave path>` as the first line of stdout,
//! then runs the board on its own 1 kHz timer (`clock_nanosleep` with
//! absolute deadlines on CLOCK_MONOTONIC; a missed period is skipped, never
//! caught up in a burst). Status lines go to stderr. docs/simulator.md has
//! the model, the parameters and the fault flags.
//!
//! Exits 0 on SIGINT/SIGTERM, on `--duration-s`, after `--disconnect-after-s`
//! (unless `--reopen-after-ms`), and with `--exit-on-stdin-eof` when stdin
//! closes (tests use that so that a dead test never leaves a simulator behind).

use clap::Parser;
use drivers::protocol::{BoardConfig, BoardEndpoint};
use drivers::pty::Pty;
use drivers::sim_board::{SimHardware, TxFaults};
use drivers::{Calibration, SimParams, SimRobot};
use nix::sys::time::TimeSpec;
use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};
use std::io::{BufWriter, Read, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The simulated RDB and its I/O board on a pseudo-terminal.
#[derive(Debug, Parser)]
#[command(name = "rdb-sim", version)]
struct Args {
    /// Open a pseudo-terminal and serve the wire protocol on it (the only
    /// transport so far; required).
    #[arg(long)]
    pty: bool,
    /// Simulator parameters (TOML, the format of drivers/config/sim.toml);
    /// default: the shipped file.
    #[arg(long, value_name = "FILE")]
    sim_config: Option<PathBuf>,
    /// Seed of sensor noise and fault injection: the same seed gives the
    /// same noise sequence.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also make PATH a symlink to the current pty slave (updated on
    /// reopen), so a host can reconnect to a stable path.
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
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    stall_every_s: f64,
    /// Close the pty master after S seconds: the host sees EIO / hang-up.
    #[arg(long, value_name = "S")]
    disconnect_after_s: Option<f64>,
    /// After a disconnect, open a new pty after N ms (a board plugged in
    /// again: fresh reset), print its `PTY` line and update --link.
    #[arg(long, value_name = "N")]
    reopen_after_ms: Option<u64>,
    /// Reset the board after S seconds (as a brown-out would): PWM 0,
    /// magnets off, idle, an unsolicited HELLO; the robot keeps its state.
    #[arg(long, value_name = "S")]
    reset_after_s: Option<f64>,
    /// Stop after S seconds.
    #[arg(long, value_name = "S")]
    duration_s: Option<f64>,
    /// Exit when stdin reaches end of file.
    #[arg(long)]
    exit_on_stdin_eof: bool,
    /// Write the true state as CSV at 100 Hz (time, φ, φ̇, θ₁..θ₃, distance,
    /// energies).
    #[arg(long, value_name = "FILE")]
    truth_log: Option<PathBuf>,
}

fn main() -> ExitCode {
    match try_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rdb-sim: {e}");
            ExitCode::FAILURE
        }
    }
}

const PERIOD_NS: i64 = 1_000_000;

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

fn open_pty(link: Option<&PathBuf>) -> Result<Pty, String> {
    let pty = Pty::open().map_err(|e| format!("cannot open a pseudo-terminal: {e}"))?;
    if let Some(link) = link {
        // Atomic replace: a host never sees the link missing.
        let tmp = link.with_extension("rdb-sim-tmp");
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(pty.path(), &tmp)
            .and_then(|()| std::fs::rename(&tmp, link))
            .map_err(|e| format!("cannot make symlink {}: {e}", link.display()))?;
    }
    let mut out = std::io::stdout().lock();
    writeln!(out, "PTY {}", pty.path().display())
        .and_then(|()| out.flush())
        .map_err(|e| format!("stdout: {e}"))?;
    Ok(pty)
}

fn try_main() -> Result<(), String> {
    let args = Args::parse();
    if !args.pty {
        return Err("nothing to do: pass --pty (the only transport)".into());
    }
    for (name, p) in [
        ("--corrupt-rate", args.corrupt_rate),
        ("--drop-rate", args.drop_rate),
    ] {
        if !(0.0..=1.0).contains(&p) {
            return Err(format!("{name} must be a probability in [0, 1], got {p}"));
        }
    }
    let params = match &args.sim_config {
        None => SimParams::default(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            SimParams::from_toml_str(&text).map_err(|e| format!("{}: {e}", path.display()))?
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .map_err(|e| format!("cannot install the SIGINT/SIGTERM handler: {e}"))?;
    }
    if args.exit_on_stdin_eof {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut sink = [0u8; 256];
            let mut stdin = std::io::stdin();
            while matches!(stdin.read(&mut sink), Ok(n) if n > 0) {}
            stop.store(true, Ordering::SeqCst);
        });
    }
    let mut truth_log = match &args.truth_log {
        None => None,
        Some(path) => {
            let f = std::fs::File::create(path)
                .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
            let mut w = BufWriter::new(f);
            writeln!(
                w,
                "time_s,phi_rad,phi_dot_rad_s,theta1_rad,theta2_rad,theta3_rad,distance_mm,motor_energy_j,magnet_energy_j"
            )
            .map_err(|e| e.to_string())?;
            Some(w)
        }
    };

    let robot = model::Robot::default_rdb();
    let faults = TxFaults {
        corrupt_rate: args.corrupt_rate,
        drop_rate: args.drop_rate,
    };
    let new_board = |seed: u64| {
        let sim = SimRobot::new(params, &robot, Calibration::default(), seed);
        let config = BoardConfig {
            board_id: 0x5151_0000 | (seed as u32 & 0xFFFF),
            ..BoardConfig::DEFAULT
        };
        BoardEndpoint::new(SimHardware::new(sim, faults, seed), config)
    };
    let mut board = new_board(args.seed);
    let mut pty = Some(open_pty(args.link.as_ref())?);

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
    while !stop.load(Ordering::SeqCst) {
        sleep_until(deadline);
        let now = now_ns();
        if now - deadline >= PERIOD_NS {
            // Overrun (a hypervisor pause): skip the missed periods.
            let skip = (now - deadline) / PERIOD_NS;
            missed += skip as u64;
            deadline += skip * PERIOD_NS;
        }
        deadline += PERIOD_NS;
        let elapsed_s = (now - start) as f64 * 1e-9;
        if args.duration_s.is_some_and(|d| elapsed_s >= d) {
            break;
        }
        if let (Some(after), false) = (args.disconnect_after_s, reopened) {
            if disconnected_at.is_none() && elapsed_s >= after {
                pty = None; // closes master and our slave fd: the host sees hang-up
                disconnected_at = Some(now);
                eprintln!("rdb-sim: disconnected after {elapsed_s:.3} s");
                if args.reopen_after_ms.is_none() {
                    break;
                }
            }
        }
        if let (Some(t), Some(ms)) = (disconnected_at, args.reopen_after_ms) {
            if pty.is_none() && now - t >= ms as i64 * 1_000_000 {
                board = new_board(args.seed.wrapping_add(1));
                pty = Some(open_pty(args.link.as_ref())?);
                reopened = true;
                eprintln!("rdb-sim: reopened");
            }
        }
        if let (Some(after), false) = (args.reset_after_s, reset_done) {
            if elapsed_s >= after {
                // A fresh endpoint over the same robot: the MCU rebooted.
                let cfg = *board.config();
                let hw = board.into_hardware();
                board = BoardEndpoint::new(hw, cfg);
                reset_done = true;
                eprintln!("rdb-sim: board reset after {elapsed_s:.3} s");
            }
        }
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
        }
        loop {
            match port.read(&mut rx) {
                Ok(0) => break,
                Ok(n) => board.on_rx_bytes(&rx[..n]),
                Err(e) => return Err(format!("{}: {e}", port.path().display())),
            }
        }
        board.hardware_mut().robot_mut().step_tick();
        board.on_tick((ticks * 1000) as u32);
        let hw = board.hardware_mut();
        let pending = hw.tx_pending();
        if !pending.is_empty() {
            match port.write(pending) {
                Ok(n) => hw.tx_consume(n),
                Err(e) => return Err(format!("{}: {e}", port.path().display())),
            }
        }
        if let Some(w) = truth_log.as_mut() {
            if ticks % 10 == 0 {
                let t = board.hardware().robot().truth();
                writeln!(
                    w,
                    "{:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.3},{:.4},{:.4}",
                    t.time_s,
                    t.phi,
                    t.phi_dot,
                    t.theta[0],
                    t.theta[1],
                    t.theta[2],
                    t.distance_mm,
                    t.motor_energy_j,
                    t.magnet_energy_j
                )
                .map_err(|e| format!("truth log: {e}"))?;
            }
        }
    }
    if let Some(mut w) = truth_log {
        w.flush().map_err(|e| format!("truth log: {e}"))?;
    }
    let c = board.counters();
    eprintln!(
        "rdb-sim: {ticks} ticks, {missed} missed periods, {} frames in, {} CRC errors, {} frame errors, {} commands, {} watchdog trips, {} TX dropped",
        c.rx_frames, c.rx_crc_errors, c.rx_frame_errors, c.commands_applied, c.watchdog_trips, c.tx_dropped
    );
    Ok(())
}
