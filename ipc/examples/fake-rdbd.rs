//! A stand-in for rdbd: publishes synthetic `State` at a fixed rate (absolute
//! deadlines) with RunStart, RunInfo and RunEnd events, and serves control
//! requests. Used by the logger and monitor tests and for trying rdb-log and
//! rdb-mon without hardware:
//!
//! ```text
//! cargo run -p rdb-ipc --example fake-rdbd -- --seconds 10
//! ```
//!
//! On exit it prints one line: `fake-rdbd sent=N loan_failed=N send_failed=N
//! max_receivers=N missed=N last_cycle=N run_id=N`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use clap::Parser;
use ipc::*;
use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};

#[derive(Parser, Debug)]
#[command(about = "Publish synthetic rdbd State/Event samples")]
struct Args {
    /// Service prefix (default: $RDB_IPC_PREFIX or "rdb").
    #[arg(long)]
    prefix: Option<String>,
    /// Seconds per run.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Number of runs, back to back (each with its own run id).
    #[arg(long, default_value_t = 1)]
    runs: u32,
    /// Idle seconds between runs (no state published).
    #[arg(long, default_value_t = 0.0)]
    pause: f64,
    /// Cycle rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Trajectory name carried by RunStart.
    #[arg(long, default_value = "fake_8mm_10dps")]
    trajectory: String,
    /// Do not send RunEnd (as if the daemon died).
    #[arg(long)]
    no_run_end: bool,
    /// Set has_truth and a true φ.
    #[arg(long)]
    sim: bool,
}

const CONFIG_TOML: &str = "# fake-rdbd config\n[control]\nkp = [4.0, 4.0, 4.0]\nperiod_ms = 1\n";
const ROBOT_TOML: &str = "# fake robot\n[disk]\nradius_mm = 100.0\n";

fn main() {
    if let Err(e) = run() {
        eprintln!("fake-rdbd: {e}");
        std::process::exit(1);
    }
}

fn now(clock: ClockId) -> Duration {
    let t = clock_gettime(clock).expect("clock_gettime");
    Duration::new(t.tv_sec() as u64, t.tv_nsec() as u32)
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let prefix = match &args.prefix {
        Some(p) => ServicePrefix::new(p)?,
        None => ServicePrefix::from_env()?,
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))?;
    }
    let (node, _) = create_node("fake-rdbd")?;
    let mut state_pub = state_publisher(&node, &prefix)?;
    let mut event_pub = event_publisher(&node, &prefix)?;
    let mut server = control_server(&node, &prefix)?;
    let period = Duration::from_secs_f64(1.0 / args.rate);
    let clock = ClockId::CLOCK_MONOTONIC;
    let mut missed = 0u64;
    let mut last_cycle = 0u64;
    let mut run_id = 0u64;
    let mut ev_seq = 0u32;
    let mut kp = [4.0f32; 3];

    for run in 0..args.runs {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        run_id = monotonic_ns();
        let mut send_event = |mut e: Event, p: &mut EventPublisher| {
            e.seq = ev_seq;
            ev_seq += 1;
            p.publish(&e);
        };
        let t0 = monotonic_ns();
        let mut start = Event::new(EventKind::RunStart, run_id, 0, t0).with_text(&args.trajectory);
        start.aux = IPC_VERSION as u64;
        start.values[0] = period.as_secs_f64();
        send_event(start, &mut event_pub);
        for (key, doc) in [
            (RunInfoKey::Trajectory, args.trajectory.as_str()),
            (RunInfoKey::Config, CONFIG_TOML),
            (RunInfoKey::Robot, ROBOT_TOML),
            (
                RunInfoKey::Version,
                concat!("fake-rdbd ", env!("CARGO_PKG_VERSION")),
            ),
        ] {
            for e in Event::run_info(run_id, 0, t0, key, doc) {
                send_event(e, &mut event_pub);
            }
        }
        let mut me = Event::new(EventKind::ModeChange, run_id, 0, t0);
        me.key = Mode::Running as u8;
        me.code = Mode::Idle as u32;
        send_event(me, &mut event_pub);

        let cycles = (args.seconds * args.rate).round() as u64;
        let mut deadline = now(clock) + period;
        let mut s = State {
            run_id,
            mode: Mode::Running as u8,
            kp,
            has_truth: args.sim as u8,
            ..State::default()
        };
        let mut mode = Mode::Running;
        let mut cycle = 0u64;
        while cycle < cycles && !stop.load(Ordering::SeqCst) {
            let ts = nix::sys::time::TimeSpec::from_duration(deadline);
            let _ = clock_nanosleep(clock, ClockNanosleepFlags::TIMER_ABSTIME, &ts);
            let woke = now(clock);
            // Overrun policy: skip to the next deadline, count what was missed.
            let late = woke.saturating_sub(deadline);
            if late > period {
                let skip = (late.as_nanos() / period.as_nanos()) as u64;
                missed += skip;
                deadline += period * skip as u32;
            }
            deadline += period;

            server.poll(|req| match req.kind() {
                Some(ControlKind::Pause) => {
                    mode = Mode::Holding;
                    ControlResponse::accepted(req.id, mode, kp)
                }
                Some(ControlKind::Resume) => {
                    mode = Mode::Running;
                    ControlResponse::accepted(req.id, mode, kp)
                }
                Some(ControlKind::Stop) => {
                    mode = Mode::Done;
                    ControlResponse::accepted(req.id, mode, kp)
                }
                Some(ControlKind::EStop) => {
                    mode = Mode::Fault;
                    ControlResponse::accepted(req.id, mode, kp)
                }
                Some(ControlKind::SetKp) if req.value.is_finite() && req.value >= 0.0 => {
                    match req.joint {
                        JOINT_ALL => kp = [req.value; 3],
                        j @ 0..=2 => kp[j as usize] = req.value,
                        _ => {
                            return ControlResponse::rejected(
                                req.id,
                                RejectReason::BadJoint,
                                mode,
                                kp,
                            )
                        }
                    }
                    ControlResponse::accepted(req.id, mode, kp)
                }
                Some(ControlKind::SetKp) => {
                    ControlResponse::rejected(req.id, RejectReason::OutOfRange, mode, kp)
                }
                None => ControlResponse::rejected(req.id, RejectReason::UnknownKind, mode, kp),
            });

            let t = cycle as f64 / args.rate;
            s.cycle = cycle;
            s.t_ns = monotonic_ns();
            s.t_run_ns = (t * 1e9) as u64;
            s.mode = mode as u8;
            s.kp = kp;
            #[allow(clippy::needless_range_loop)] // parallel arrays, one index
            for j in 0..3 {
                let w = 1.0 + j as f64;
                s.theta_ref[j] = 0.5 * (w * t).sin();
                s.theta_meas[j] = 0.5 * (w * (t - 0.01)).sin();
                s.error[j] = s.theta_ref[j] - s.theta_meas[j];
                s.duty[j] = (kp[j] as f64 * s.error[j]).clamp(-1.0, 1.0) as f32;
                s.raw_pots[j] = (2048.0 + 1000.0 * s.theta_meas[j]) as u16;
                s.cmd_duty[j] = (s.duty[j] * 1000.0) as i16;
            }
            s.phi_ref = 0.2 * t;
            s.psi = s.phi_ref - 0.001;
            s.phi_true = s.phi_ref + 0.0005;
            s.travel_mm = 100.0 * s.phi_ref;
            s.motor_current_a = 0.3 + 0.1 * (3.0 * t).sin();
            s.magnet_current_a = 0.2;
            s.motor_power_w = 24.0 * s.motor_current_a;
            s.magnet_power_w = 24.0 * s.magnet_current_a;
            s.motor_energy_j += s.motor_power_w / args.rate;
            s.magnet_energy_j += s.magnet_power_w / args.rate;
            s.magnets = if (cycle / 1000) % 2 == 0 {
                magnet::M0
            } else {
                magnet::M1
            };
            s.board_seq = cycle as u32;
            s.board_time_us = (cycle * 1000) as u32;
            s.timing.wake_latency_ns = late.as_nanos() as u64;
            s.missed_cycles = missed;
            let p0 = monotonic_ns();
            state_pub.publish(&s);
            s.timing.publish_ns = monotonic_ns() - p0;
            if cycle % 100 == 0 {
                event_pub.update_connections();
            }
            last_cycle = cycle;
            cycle += 1;
        }
        if !args.no_run_end {
            let mut end = Event::new(EventKind::RunEnd, run_id, last_cycle, monotonic_ns());
            end.code = if stop.load(Ordering::SeqCst) {
                RunEndReason::Shutdown as u32
            } else {
                RunEndReason::Completed as u32
            };
            end.values = [
                s.travel_mm,
                s.motor_energy_j,
                s.magnet_energy_j,
                cycles as f64 / args.rate,
            ];
            send_event(end, &mut event_pub);
        }
        if run + 1 < args.runs && args.pause > 0.0 {
            std::thread::sleep(Duration::from_secs_f64(args.pause));
        }
    }
    let st = state_pub.stats();
    println!(
        "fake-rdbd sent={} loan_failed={} send_failed={} max_receivers={} missed={} last_cycle={} run_id={}",
        st.sent, st.loan_failed, st.send_failed, st.max_receivers, missed, last_cycle, run_id
    );
    // Let late readers drain the final events before the publisher disappears.
    std::thread::sleep(Duration::from_millis(200));
    Ok(())
}
