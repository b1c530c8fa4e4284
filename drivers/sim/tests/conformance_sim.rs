//! The conformance suite against SimBoard (in process), and the simulator
//! behaviour that only SimBoard can show (truth).

use kit::conformance as common;

use drivers::protocol::Magnets;
use drivers::{Board, Calibration, RawCommand, SimHooks};
use model::kinematics::wrap_pi;
use sim::SimBoard;

fn nothing() {}

#[test]
fn sim_hello_is_announced() {
    common::hello_is_announced(&mut SimBoard::default_rdb(1));
}

#[test]
fn sim_samples_arrive_in_order() {
    let mut b = SimBoard::default_rdb(1);
    common::samples_arrive_in_order(&mut b, &mut nothing, 2000);
    // In process nothing is lost: one sample per read.
    let h = b.health();
    assert_eq!(h.samples_lost, 0);
    assert_eq!(h.crc_errors + h.frame_errors, 0);
}

#[test]
fn sim_positive_duty_increases_theta() {
    common::positive_duty_increases_theta(
        &mut SimBoard::default_rdb(2),
        &mut nothing,
        &Calibration::default(),
        300,
    );
}

#[test]
fn sim_watchdog_zeroes_pwm() {
    let mut b = SimBoard::default_rdb(3);
    common::watchdog_zeroes_pwm(&mut b, &mut nothing, &Calibration::default(), 1000);
    assert_eq!(b.endpoint().counters().watchdog_trips, 1);
}

#[test]
fn sim_is_deterministic_for_a_seed() {
    let run = |seed| {
        let mut b = SimBoard::default_rdb(seed);
        let cmd = RawCommand {
            duty: [3000, -3000, 2000],
            magnets: Magnets::NONE,
        };
        common::run(&mut b, &mut nothing, &cmd, 500)
    };
    assert_eq!(run(9), run(9));
    assert_ne!(run(9), run(10));
}

/// Hold the joints at a constant non-nominal shape with a P loop
/// through the Board (calibrated pots in, duty out): the robot rolls and
/// comes to rest where ψ says, within the lag that static rolling resistance
/// allows.
#[test]
fn sim_constant_cg_offset_rolls_to_psi() {
    let mut b = SimBoard::default_rdb(4);
    let cal = Calibration::default();
    b.robot_mut().set_phi(10f64.to_radians());
    // L = 10 mm, ψ = 57° on links 0 and 1.
    let target = [120f64, 130.0, 110.0].map(f64::to_radians);
    let kp = 600.0 / 1f64.to_radians(); // duty per rad: 6 % per degree
    let mut theta = [0.0; 3];
    // The calibrated carpet damps lightly (ζ ≈ 0.02 at L = 10 mm): the robot
    // swings about ψ for about a minute before it comes to rest.
    for _ in 0..90_000 {
        if let Some(s) = b.read().unwrap() {
            theta = cal.joint_angles(s.pots);
        }
        let duty = [0, 1, 2].map(|j| (kp * (target[j] - theta[j])).clamp(-6000.0, 6000.0) as i16);
        b.write(&RawCommand {
            duty,
            magnets: Magnets::NONE,
        })
        .unwrap();
    }
    let t = b.truth();
    for (j, want) in target.iter().enumerate() {
        assert!(
            (t.theta[j] - want).to_degrees().abs() < 3.0,
            "joint {j} at {:.1} deg",
            t.theta[j].to_degrees()
        );
    }
    assert!(t.cg_length_mm > 8.0, "{t:?}");
    // At rest: the swing has died out. The P loop keeps nudging the joints
    // (ADC noise), and through the multibody those nudges can unstick the
    // body for a moment: a creep of thousandths of a degree per second.
    assert!(t.phi_dot.abs() < 1e-3, "still rolling: {t:?}");
    let err = wrap_pi(t.phi - t.cg_angle).to_degrees();
    assert!(
        err.abs() < 5.0,
        "rest at φ = {:.1}°, ψ = {:.1}°",
        t.phi.to_degrees(),
        t.cg_angle.to_degrees()
    );
    assert!(t.phi.to_degrees() > 45.0, "did not roll: {t:?}");
    assert!(t.motor_energy_j > 0.0);
}

/// One magnet on: the robot walks, φ does not change, distance follows the
/// feet.
#[test]
fn sim_one_magnet_walks_without_rolling() {
    let mut b = SimBoard::default_rdb(5);
    let cmd = RawCommand {
        duty: [4000, -4000, 4000],
        magnets: Magnets::MAGNET_0,
    };
    let phi0 = b.truth().phi;
    common::run(&mut b, &mut nothing, &cmd, 500);
    let t = b.truth();
    assert!(t.walking);
    assert_eq!(t.phi, phi0);
    assert!(t.distance_mm.abs() > 1.0, "{t:?}");
    assert!(t.magnet_energy_j > 0.0);
    let (_, magnet_a) = Calibration::default().currents(0, 0);
    assert_eq!(magnet_a, 0.0);
}

/// Injected frame drops: reads return None for a lost tick, the next sample
/// carries the gap, and the totals agree.
#[test]
fn sim_dropped_frames_are_counted() {
    use drivers::protocol::BoardConfig;
    use sim::SimRobot;
    use sim::TxFaults;
    let faults = TxFaults {
        corrupt_rate: 0.0,
        drop_rate: 0.1,
    };
    let mut b = SimBoard::with_config(SimRobot::default_rdb(1), BoardConfig::DEFAULT, faults, 7)
        .expect("handshake survives 10 % drops");
    let samples = common::run(&mut b, &mut nothing, &RawCommand::default(), 2000);
    let lost: u64 = samples.iter().map(|s| u64::from(s.lost)).sum();
    let h = b.health();
    assert!(lost > 100, "{lost}");
    assert!(lost <= h.samples_lost);
    for w in samples.windows(2) {
        assert_eq!(w[1].seq.wrapping_sub(w[0].seq), w[1].received + w[1].lost);
    }
}

/// step_ms advances without reading: the next read returns the newest sample
/// with the others counted.
#[test]
fn sim_step_ms_then_read_counts_the_samples() {
    let mut b = SimBoard::default_rdb(1);
    let first = b.read().unwrap().unwrap();
    b.step_ms(9);
    let s = b.read().unwrap().unwrap();
    assert_eq!(s.received, 10);
    assert_eq!(s.seq, first.seq + 10);
    assert_eq!(b.health().last_sample_age, Some(std::time::Duration::ZERO));
}

/// A board announcing parameters the host is not configured for is refused
/// at the handshake, and the error names the parameter and both values.
#[test]
fn sim_handshake_refuses_other_parameters() {
    use drivers::protocol::BoardConfig;
    use drivers::ErrorKind;
    use sim::SimRobot;
    use sim::TxFaults;
    let config = BoardConfig {
        sample_period_us: 500,
        ..BoardConfig::DEFAULT
    };
    let e = SimBoard::with_config(SimRobot::default_rdb(1), config, TxFaults::default(), 1)
        .expect_err("a 500 µs board must be refused");
    assert_eq!(e.kind(), ErrorKind::Protocol);
    let msg = e.to_string();
    assert!(
        msg.contains("sample_period_us") && msg.contains("500") && msg.contains("1000"),
        "{msg}"
    );
}
