//! The conformance suite: generic tests that every `Board` must pass.
//!
//! Each function takes the board and a `pace` closure that the loop calls once
//! per cycle: nothing for SimBoard (each `read()` is one simulated ms), a 1 ms
//! sleep for boards on a real link. Assertions are on counts, order and
//! directions with generous margins, never on tight wall-clock times (the CI
//! VM pauses for 100-280 ms now and then).
#![allow(dead_code)]

use drivers::protocol::{Magnets, StatusFlags};
use drivers::{Board, Calibration, ErrorKind, RawCommand, RawSample};

/// One `read()`: a lost-link Timeout is tolerated (a VM pause of 100 ms or
/// more trips the 20 ms rule; the stream resumes), any other error fails.
pub fn read<B: Board>(b: &mut B) -> Option<RawSample> {
    match b.read() {
        Ok(s) => s,
        Err(e) if e.kind() == ErrorKind::Timeout => None,
        Err(e) => panic!("read failed: {e}"),
    }
}

/// Reads until a sample arrives or `max_cycles` pass; writes `cmd` every
/// cycle if given.
pub fn next_sample<B: Board>(
    b: &mut B,
    pace: &mut dyn FnMut(),
    cmd: Option<&RawCommand>,
    max_cycles: u32,
) -> Option<RawSample> {
    for _ in 0..max_cycles {
        let s = read(b);
        if let Some(c) = cmd {
            b.write(c).expect("write failed");
        }
        if s.is_some() {
            return s;
        }
        pace();
    }
    None
}

/// Runs `cycles` read/write cycles with `cmd`; returns every sample read.
pub fn run<B: Board>(
    b: &mut B,
    pace: &mut dyn FnMut(),
    cmd: &RawCommand,
    cycles: u32,
) -> Vec<RawSample> {
    let mut out = Vec::new();
    for _ in 0..cycles {
        if let Some(s) = read(b) {
            out.push(s);
        }
        b.write(cmd).expect("write failed");
        pace();
    }
    out
}

/// Mean joint angles over the samples, rad.
pub fn mean_theta(cal: &Calibration, samples: &[RawSample]) -> [f64; 3] {
    assert!(!samples.is_empty(), "no samples to average");
    let mut sum = [0.0; 3];
    for s in samples {
        let t = cal.joint_angles(s.pots);
        for j in 0..3 {
            sum[j] += t[j];
        }
    }
    sum.map(|x| x / samples.len() as f64)
}

/// The handshake is done and its HELLO is the protocol's defaults.
pub fn hello_is_announced<B: Board>(b: &mut B) {
    let h = b.hello().expect("no HELLO after open");
    assert_eq!(h.version.major, 1);
    assert_eq!(h.adc_bits, 12);
    assert_eq!(h.pwm_full_scale, 10_000);
    assert_eq!(h.sample_period_us, 1000);
    assert!(b.health().connected, "{:?}", b.health());
}

/// Samples come in strictly increasing seq order; the per-read counts add
/// up to the health counters.
pub fn samples_arrive_in_order<B: Board>(b: &mut B, pace: &mut dyn FnMut(), cycles: u32) {
    let before = b.health();
    let samples = run(b, pace, &RawCommand::default(), cycles);
    let after = b.health();
    assert!(
        samples.len() as u32 >= cycles / 4,
        "only {} samples in {cycles} cycles",
        samples.len()
    );
    for w in samples.windows(2) {
        let d = w[1].seq.wrapping_sub(w[0].seq);
        assert!(
            (1..1 << 31).contains(&d),
            "seq {} after {}",
            w[1].seq,
            w[0].seq
        );
        // received counts this one plus those superseded: seq advanced at
        // least that much.
        assert!(
            d >= w[1].received,
            "seq +{d} but received {}",
            w[1].received
        );
        assert_eq!(
            d,
            w[1].received + w[1].lost,
            "seq advance = received + lost"
        );
    }
    let received: u64 = samples.iter().map(|s| u64::from(s.received)).sum();
    let lost: u64 = samples.iter().map(|s| u64::from(s.lost)).sum();
    assert!(received <= after.samples_received - before.samples_received);
    assert!(received + 5 >= after.samples_received - before.samples_received);
    assert!(lost <= after.samples_lost - before.samples_lost);
    assert_eq!(
        after.commands_sent - before.commands_sent,
        u64::from(cycles)
    );
    // Commands come back as last_command_seq.
    let last = samples.last().expect("samples");
    assert!(last.last_command_seq > 0, "board applied no COMMAND");
}

/// Positive duty on joint j increases θ_j (calibrated pots), negative
/// decreases it, the other joints stay.
pub fn positive_duty_increases_theta<B: Board>(
    b: &mut B,
    pace: &mut dyn FnMut(),
    cal: &Calibration,
    drive_cycles: u32,
) {
    let idle = RawCommand::default();
    for j in 0..3 {
        for sign in [1i16, -1] {
            let before = mean_theta(cal, &run(b, pace, &idle, 30));
            let mut cmd = RawCommand {
                duty: [0; 3],
                magnets: Magnets::NONE,
            };
            cmd.duty[j] = 5000 * sign;
            run(b, pace, &cmd, drive_cycles);
            let after = mean_theta(cal, &run(b, pace, &idle, 30));
            let moved = (after[j] - before[j]).to_degrees() * f64::from(sign);
            assert!(
                moved > 3.0,
                "joint {j}, duty {}: moved {moved:.2} deg (before {before:?}, after {after:?})",
                cmd.duty[j]
            );
            for k in (0..3).filter(|&k| k != j) {
                let other = (after[k] - before[k]).to_degrees().abs();
                assert!(
                    other < 1.0,
                    "joint {k} moved {other:.2} deg while driving {j}"
                );
            }
        }
    }
}

/// Stop sending COMMANDs: the board's watchdog zeroes PWM (flag set, joints
/// stop), and the next COMMAND clears the flag.
pub fn watchdog_zeroes_pwm<B: Board>(
    b: &mut B,
    pace: &mut dyn FnMut(),
    cal: &Calibration,
    silent_cycles: u32,
    min_trip_cycles: u32,
) {
    let drive = RawCommand {
        duty: [5000, 0, 0],
        magnets: Magnets::NONE,
    };
    let moving = run(b, pace, &drive, 100);
    assert!(
        moving
            .iter()
            .all(|s| !s.status.contains(StatusFlags::WATCHDOG_TRIPPED)),
        "watchdog tripped while COMMANDs flowed"
    );
    // Silence: read only.
    let mut tripped_at = None;
    let mut after_trip = Vec::new();
    for i in 0..silent_cycles {
        if let Some(s) = read(b) {
            if s.status.contains(StatusFlags::WATCHDOG_TRIPPED) {
                tripped_at.get_or_insert(i);
                after_trip.push(s);
            }
        }
        pace();
    }
    let tripped_at = tripped_at.expect("watchdog never tripped");
    assert!(
        tripped_at >= min_trip_cycles,
        "tripped after only {tripped_at} cycles (timeout 50 ms)"
    );
    assert!(
        after_trip.len() >= 40,
        "{} samples after the trip",
        after_trip.len()
    );
    // Joints stand still once tripped (allow for the samples in flight).
    let settle = &after_trip[after_trip.len() / 2..];
    let first = cal.joint_angles(settle[0].pots)[0];
    for s in settle {
        let t = cal.joint_angles(s.pots)[0];
        assert!(
            (t - first).to_degrees().abs() < 0.5,
            "joint 0 moved {:.2} deg after the watchdog tripped",
            (t - first).to_degrees()
        );
    }
    // The next COMMAND re-arms.
    let again = run(b, pace, &RawCommand::default(), 30);
    assert!(
        !again
            .last()
            .expect("samples")
            .status
            .contains(StatusFlags::WATCHDOG_TRIPPED),
        "WATCHDOG_TRIPPED not cleared by a COMMAND"
    );
}
