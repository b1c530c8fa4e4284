//! The JSON messages, their schemas and the State read-back agree exactly.

use ipc::{CycleTiming, State};
use rdb_log::schema::*;
use serde_json::Value;

fn lcg(x: &mut u64) -> u64 {
    *x = x
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    *x >> 11
}

fn random_state(seed: &mut u64) -> State {
    let mut f = || {
        f64::from_bits(lcg(seed) | 0x3000_0000_0000_0000)
            * if lcg(seed) % 2 == 0 { 1.0 } else { -1.0 }
    };
    let a = [f(), f(), f()];
    let b = [f(), f(), f()];
    let c = [f(), f(), f()];
    let mut g = || f32::from_bits((lcg(seed) as u32 & 0x3fff_ffff) | 0x2000_0000);
    let duty = [g(), g(), g()];
    let kp = [g(), g(), g()];
    State {
        run_id: lcg(seed),
        cycle: lcg(seed),
        t_ns: lcg(seed),
        t_run_ns: lcg(seed),
        theta_ref: a,
        theta_meas: b,
        error: c,
        motor_current_a: a[0] * 3.0,
        magnet_current_a: b[1] / 7.0,
        motor_power_w: 1e-300,
        magnet_power_w: -0.0,
        motor_energy_j: 123456789.123_456_7,
        magnet_energy_j: f64::MIN_POSITIVE,
        phi_ref: c[2],
        psi: 0.1 + 0.2,
        travel_mm: 1e22,
        phi_true: std::f64::consts::PI,
        timing: CycleTiming::default(),
        missed_cycles: lcg(seed),
        samples_lost: 7,
        duty,
        kp,
        fault_flags: lcg(seed) as u32,
        board_seq: u32::MAX,
        board_time_us: 5,
        board_last_command_seq: 6,
        raw_pots: [0, 1, u16::MAX],
        raw_motor_shunt: 4095,
        raw_magnet_shunt: 2,
        board_status: 0x8001,
        cmd_duty: [i16::MIN, 0, i16::MAX],
        mode: 5,
        magnets: 3,
        has_truth: 1,
        reserved: [0; 3],
    }
}

#[test]
fn state_round_trips_exactly_through_json() {
    let mut seed = 42;
    let mut buf = Vec::new();
    for _ in 0..20_000 {
        let s = random_state(&mut seed);
        state_json(&s, &mut buf);
        let v: Value = serde_json::from_slice(&buf).expect("valid JSON");
        let back = state_from_json(&v).unwrap();
        assert_eq!(back, s, "{}", String::from_utf8_lossy(&buf));
    }
}

#[test]
fn non_finite_numbers_are_null_and_read_back_as_nan() {
    let s = State {
        psi: f64::NAN,
        phi_true: f64::INFINITY,
        ..State::default()
    };
    let mut buf = Vec::new();
    state_json(&s, &mut buf);
    let v: Value = serde_json::from_slice(&buf).unwrap();
    assert!(v["psi"].is_null() && v["phi_true"].is_null());
    assert!(state_from_json(&v).unwrap().psi.is_nan());
}

#[test]
fn schemas_list_exactly_the_message_keys() {
    let mut buf = Vec::new();
    for (schema, msg) in [
        (state_schema(), {
            state_json(&State::default(), &mut buf);
            buf.clone()
        }),
        (timing_schema(), {
            timing_json(&State::default(), &mut buf);
            buf.clone()
        }),
        (event_schema(), {
            event_json(&ipc::Event::default(), "rdbd", &mut buf);
            buf.clone()
        }),
    ] {
        let schema: Value = serde_json::from_str(&schema).unwrap();
        let msg: Value = serde_json::from_slice(&msg).unwrap();
        let mut props: Vec<&String> = schema["properties"].as_object().unwrap().keys().collect();
        let mut keys: Vec<&String> = msg.as_object().unwrap().keys().collect();
        props.sort();
        keys.sort();
        assert_eq!(props, keys, "{}", schema["title"]);
        assert_eq!(schema["required"].as_array().unwrap().len(), keys.len());
    }
}

#[test]
fn event_text_is_escaped() {
    let e = ipc::Event::default().with_text("a \"quoted\"\nline\\ \u{1}");
    let mut buf = Vec::new();
    event_json(&e, "rdbd", &mut buf);
    let v: Value = serde_json::from_slice(&buf).unwrap();
    assert_eq!(v["text"], "a \"quoted\"\nline\\ \u{1}");
}
