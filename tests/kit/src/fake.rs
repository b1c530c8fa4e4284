//! A synthetic rdbd for tests and demos: publishes `State` at a fixed rate on
//! absolute deadlines, with RunStart, RunInfo, ModeChange and RunEnd events,
//! and answers control requests like rdbd would. The monitor and logger
//! tests run it in a child process; `examples/fake-rdbd.rs` is its CLI.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};

use ipc::{
    control_server, create_node, event_publisher, magnet, monotonic_ns, state_publisher,
    ControlKind, ControlResponse, Event, EventKind, EventPublisher, IpcError, Mode, PublishStats,
    RejectReason, RunEndReason, RunInfoKey, ServicePrefix, State, IPC_VERSION, JOINT_ALL,
};

/// What the fake publishes.
#[derive(Debug, Clone)]
pub struct FakeOptions {
    /// Service namespace.
    pub prefix: ServicePrefix,
    /// Seconds per run.
    pub seconds: f64,
    /// Runs back to back, each with its own run id.
    pub runs: u32,
    /// Idle seconds between runs (nothing published).
    pub pause: f64,
    /// Cycle rate, Hz.
    pub rate: f64,
    /// Trajectory name of RunStart.
    pub trajectory: String,
    /// Skip RunEnd (as if the daemon died).
    pub no_run_end: bool,
    /// Publish a true φ (`has_truth = 1`).
    pub sim: bool,
}

impl FakeOptions {
    /// 1 run of `seconds` at 1 kHz on `prefix`.
    pub fn new(prefix: ServicePrefix, seconds: f64) -> Self {
        FakeOptions {
            prefix,
            seconds,
            runs: 1,
            pause: 0.0,
            rate: 1000.0,
            trajectory: "fake_8mm_10dps".into(),
            no_run_end: false,
            sim: false,
        }
    }
}

/// What the fake did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FakeReport {
    /// The state publisher's counters.
    pub stats: PublishStats,
    /// Deadlines skipped (overruns).
    pub missed: u64,
    /// Last cycle index published.
    pub last_cycle: u64,
    /// Last run id.
    pub run_id: u64,
    /// Control requests answered.
    pub control_handled: u64,
}

impl core::fmt::Display for FakeReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "fake-rdbd sent={} loan_failed={} send_failed={} max_receivers={} missed={} last_cycle={} run_id={} control={}",
            self.stats.sent,
            self.stats.loan_failed,
            self.stats.send_failed,
            self.stats.max_receivers,
            self.missed,
            self.last_cycle,
            self.run_id,
            self.control_handled
        )
    }
}

/// Default configuration document sent as RunInfo.
pub const FAKE_CONFIG_TOML: &str =
    "# fake-rdbd config\n[control]\nkp = [4.0, 4.0, 4.0]\nperiod_ms = 1\n";
/// Default robot document sent as RunInfo.
pub const FAKE_ROBOT_TOML: &str = "# fake robot\n[disk]\nradius_mm = 100.0\n";

fn now(clock: ClockId) -> Duration {
    let t = clock_gettime(clock).expect("clock_gettime(CLOCK_MONOTONIC)");
    Duration::new(t.tv_sec() as u64, t.tv_nsec() as u32)
}

/// Publishes until the runs are done or `stop` is set; blocks the calling
/// thread (the ports live on it).
pub fn run_fake(o: &FakeOptions, stop: &AtomicBool) -> Result<FakeReport, IpcError> {
    let (node, _) = create_node("fake-rdbd")?;
    let mut state_pub = state_publisher(&node, &o.prefix)?;
    let mut event_pub = event_publisher(&node, &o.prefix)?;
    let mut server = control_server(&node, &o.prefix)?;
    let period = Duration::from_secs_f64(1.0 / o.rate);
    let clock = ClockId::CLOCK_MONOTONIC;
    let mut missed = 0u64;
    let mut last_cycle = 0u64;
    let mut run_id = 0u64;
    let mut ev_seq = 0u32;
    let mut kp = [4.0f32; 3];

    for run in 0..o.runs {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        run_id = monotonic_ns();
        let mut send_event = |mut e: Event, p: &mut EventPublisher| {
            e.seq = ev_seq;
            ev_seq += 1;
            p.publish(&e);
        };
        let t0 = monotonic_ns();
        let mut start = Event::new(EventKind::RunStart, run_id, 0, t0).with_text(&o.trajectory);
        start.aux = IPC_VERSION as u64;
        start.values[0] = period.as_secs_f64();
        send_event(start, &mut event_pub);
        for (key, doc) in [
            (RunInfoKey::Trajectory, o.trajectory.as_str()),
            (RunInfoKey::Config, FAKE_CONFIG_TOML),
            (RunInfoKey::Robot, FAKE_ROBOT_TOML),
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

        let cycles = (o.seconds * o.rate).round() as u64;
        let mut deadline = now(clock) + period;
        let mut s = State {
            run_id,
            mode: Mode::Running as u8,
            kp,
            has_truth: o.sim as u8,
            ..State::default()
        };
        let mut mode = Mode::Running;
        let mut cycle = 0u64;
        while cycle < cycles && !stop.load(Ordering::Relaxed) {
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
                // As in rdbd, pausing freezes playback without a mode change.
                Some(ControlKind::Pause | ControlKind::Resume) => {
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

            let t = cycle as f64 / o.rate;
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
            s.motor_energy_j += s.motor_power_w / o.rate;
            s.magnet_energy_j += s.magnet_power_w / o.rate;
            s.magnets = if (cycle / 1000) % 2 == 0 {
                magnet::M0
            } else {
                magnet::M1
            };
            s.board_seq = cycle as u32;
            s.board_time_us = (cycle * 1000) as u32;
            s.timing.wake_latency_ns = late.as_nanos() as u64;
            s.missed_ticks = missed;
            let p0 = monotonic_ns();
            state_pub.publish(&s);
            s.timing.publish_ns = monotonic_ns() - p0;
            if cycle % 100 == 0 {
                event_pub.update_connections();
            }
            last_cycle = cycle;
            cycle += 1;
        }
        if !o.no_run_end {
            let mut end = Event::new(EventKind::RunEnd, run_id, last_cycle, monotonic_ns());
            end.code = if stop.load(Ordering::Relaxed) {
                RunEndReason::Shutdown as u32
            } else {
                RunEndReason::Completed as u32
            };
            end.values = [
                s.travel_mm,
                s.motor_energy_j,
                s.magnet_energy_j,
                cycles as f64 / o.rate,
            ];
            send_event(end, &mut event_pub);
        }
        if run + 1 < o.runs && o.pause > 0.0 {
            std::thread::sleep(Duration::from_secs_f64(o.pause));
        }
    }
    Ok(FakeReport {
        stats: state_pub.stats(),
        missed,
        last_cycle,
        run_id,
        control_handled: server.handled,
    })
}

/// Environment variable through which [`spawn_child`] passes the options.
pub const CHILD_ENV: &str = "RDB_FAKE_CHILD";

/// Starts the *current executable* as a fake rdbd child process (stdout
/// piped: one [`FakeReport`] line at the end). The executable's `main` must
/// call [`run_child_if_requested`] first — test binaries with
/// `harness = false` do. A real process: it can be killed, and its
/// publisher is separate from the test's subscribers.
pub fn spawn_child(o: &FakeOptions) -> std::io::Result<std::process::Child> {
    let spec = format!(
        "{}|{}|{}|{}|{}|{}|{}|{}",
        o.prefix, o.seconds, o.runs, o.pause, o.rate, o.trajectory, o.no_run_end as u8, o.sim as u8
    );
    std::process::Command::new(std::env::current_exe()?)
        .env(CHILD_ENV, spec)
        .stdout(std::process::Stdio::piped())
        .spawn()
}

/// If this process was started by [`spawn_child`], runs the fake, prints
/// its report and exits; otherwise returns at once.
pub fn run_child_if_requested() {
    let Ok(spec) = std::env::var(CHILD_ENV) else {
        return;
    };
    let f: Vec<&str> = spec.split('|').collect();
    let parse = || -> Option<FakeOptions> {
        Some(FakeOptions {
            prefix: ServicePrefix::new(f.first()?).ok()?,
            seconds: f.get(1)?.parse().ok()?,
            runs: f.get(2)?.parse().ok()?,
            pause: f.get(3)?.parse().ok()?,
            rate: f.get(4)?.parse().ok()?,
            trajectory: f.get(5)?.to_string(),
            no_run_end: *f.get(6)? == "1",
            sim: *f.get(7)? == "1",
        })
    };
    let Some(o) = parse() else {
        eprintln!("fake-rdbd child: bad {CHILD_ENV}={spec:?}");
        std::process::exit(2);
    };
    let stop = AtomicBool::new(false);
    match run_fake(&o, &stop) {
        Ok(r) => {
            println!("{r}");
            // Let readers drain the final events before the publisher
            // disappears (the tests then wait for this process to exit).
            std::thread::sleep(Duration::from_millis(200));
            std::process::exit(0)
        }
        Err(e) => {
            eprintln!("fake-rdbd child: {e}");
            std::process::exit(1)
        }
    }
}

/// `main` of a `harness = false` test binary whose tests start the fake with
/// [`spawn_child`] (the binary re-executes itself, so it must check
/// [`run_child_if_requested`] before anything else, which libtest cannot).
/// Runs the named cases in parallel, or those whose names contain a
/// command-line argument, prints libtest-style lines and exits 1 on failure.
pub fn run_test_cases(cases: &[(&str, fn())]) {
    run_child_if_requested();
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let results: Vec<(&str, bool)> = std::thread::scope(|s| {
        let handles: Vec<_> = cases
            .iter()
            .filter(|(n, _)| filter.is_empty() || filter.iter().any(|f| n.contains(f.as_str())))
            .map(|&(n, f)| (n, s.spawn(f)))
            .collect();
        handles
            .into_iter()
            .map(|(n, h)| (n, h.join().is_ok()))
            .collect()
    });
    let passed = results.iter().filter(|r| r.1).count();
    for (n, ok) in &results {
        println!("test {n} ... {}", if *ok { "ok" } else { "FAILED" });
    }
    println!("{passed} passed, {} failed", results.len() - passed);
    if passed != results.len() {
        std::process::exit(1);
    }
}

/// Parses a [`FakeReport`] line (`fake-rdbd sent=… control=…`).
pub fn parse_report(line: &str) -> Option<FakeReport> {
    let rest = line.trim().strip_prefix("fake-rdbd ")?;
    let get = |k: &str| -> Option<u64> {
        rest.split(' ')
            .find_map(|kv| kv.strip_prefix(k)?.strip_prefix('=')?.parse().ok())
    };
    Some(FakeReport {
        stats: PublishStats {
            sent: get("sent")?,
            loan_failed: get("loan_failed")?,
            send_failed: get("send_failed")?,
            last_receivers: 0,
            max_receivers: get("max_receivers")? as usize,
        },
        missed: get("missed")?,
        last_cycle: get("last_cycle")?,
        run_id: get("run_id")?,
        control_handled: get("control")?,
    })
}
