//! The `rdb-mon --print` line: one per 100 ms, for scripts. The format is
//! stable (docs/ipc.md): `key=value` pairs separated by one space, always in
//! this order, arrays as `[a,b,c]` without spaces, `-` for "not available".
//!
//! ```text
//! t=12.345 cycle=12345 mode=Running phi_ref=0.123456 psi=0.123400 phi_true=- \
//!   err=[0.000100,-0.000020,0.000003] theta_ref=[..] theta_meas=[..] duty=[..] \
//!   kp=[4.000,4.000,4.000] p_motor=7.200 p_magnet=4.800 e_motor=1.234 \
//!   e_magnet=0.567 L=12.300 missed=0 lost=0 rx_lost=0 faults=- age_ms=1 stale=0 \
//!   run=42 lat=2 lat_us=1234.5 drift_ppm=-12.34
//! ```
//! (one line; wrapped here). `t` run time s; angles rad (6 decimals); power W,
//! energy J, `L` distance travelled mm (`travel_mm`, 3 decimals; `-` unless
//! simulated: a real board does not measure it); `missed`
//! the daemon's missed ticks; `lost` board samples lost on the link;
//! `rx_lost` cycles this monitor missed;
//! `faults` names joined by `|`; `age_ms` age of the newest sample; `stale`
//! 1 when it is older than 100 ms (or none was ever received); `lat` and
//! `lat_us` the control latency of the newest command measured, board
//! periods and µs on the board's clock (`-` before the first, `lat_us` `-`
//! from a protocol 1.0 board); `drift_ppm` the board clock's drift against
//! the host's (`-` until estimated). Keys added later go at the end.

use std::fmt::Write;

use ipc::{fault, Mode};

use crate::model::Model;

/// Every key of the line, in order.
pub const KEYS: [&str; 26] = [
    "t",
    "cycle",
    "mode",
    "phi_ref",
    "psi",
    "phi_true",
    "err",
    "theta_ref",
    "theta_meas",
    "duty",
    "kp",
    "p_motor",
    "p_magnet",
    "e_motor",
    "e_magnet",
    "L",
    "missed",
    "lost",
    "rx_lost",
    "faults",
    "age_ms",
    "stale",
    "run",
    "lat",
    "lat_us",
    "drift_ppm",
];

fn arr<T: Copy + Into<f64>>(out: &mut String, v: &[T], decimals: usize) {
    out.push('[');
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "{:.*}", decimals, (*x).into());
    }
    out.push(']');
}

/// The line for `model` at `now_ns`.
pub fn line(model: &Model, now_ns: u64) -> String {
    let stale = model.stale(now_ns) as u8;
    let Some(s) = model.latest else {
        return "t=- cycle=- mode=- phi_ref=- psi=- phi_true=- err=- theta_ref=- theta_meas=- duty=- kp=- \
                p_motor=- p_magnet=- e_motor=- e_magnet=- L=- missed=- lost=- rx_lost=0 faults=- age_ms=- stale=1 run=- lat=- lat_us=- drift_ppm=-"
            .to_owned();
    };
    let mut o = String::with_capacity(400);
    let mode = Mode::from_u8(s.mode).map(Mode::name).unwrap_or("Unknown");
    let _ = write!(
        o,
        "t={:.3} cycle={} mode={} phi_ref={:.6} psi={:.6} phi_true=",
        s.t_run_ns as f64 * 1e-9,
        s.cycle,
        mode,
        s.phi_ref,
        s.psi
    );
    match s.truth() {
        Some(p) => {
            let _ = write!(o, "{p:.6}");
        }
        None => o.push('-'),
    }
    o.push_str(" err=");
    arr(&mut o, &s.error, 6);
    o.push_str(" theta_ref=");
    arr(&mut o, &s.theta_ref, 6);
    o.push_str(" theta_meas=");
    arr(&mut o, &s.theta_meas, 6);
    o.push_str(" duty=");
    arr(&mut o, &s.duty, 3);
    o.push_str(" kp=");
    arr(&mut o, &s.kp, 3);
    let faults: Vec<_> = fault::names(s.fault_flags).collect();
    let _ = write!(
        o,
        " p_motor={:.3} p_magnet={:.3} e_motor={:.3} e_magnet={:.3} L={} missed={} lost={} rx_lost={} faults={} age_ms={} stale={} run={}",
        s.motor_power_w,
        s.magnet_power_w,
        s.motor_energy_j,
        s.magnet_energy_j,
        // The distance is the simulator's truth: a real board has none.
        match s.truth() {
            Some(_) => format!("{:.3}", s.travel_mm),
            None => "-".to_string(),
        },
        s.missed_ticks,
        s.samples_lost,
        model.tracker.lost,
        if faults.is_empty() { "-".to_owned() } else { faults.join("|") },
        model.age_ns(now_ns).unwrap_or(0) / 1_000_000,
        stale,
        s.run_id
    );
    // 0 periods: no command measured yet (the figure is 1 at the least).
    if s.latency_periods == 0 {
        o.push_str(" lat=-");
    } else {
        let _ = write!(o, " lat={}", s.latency_periods);
    }
    for (key, value, decimals) in [
        ("lat_us", s.latency_us, 1),
        ("drift_ppm", s.board_clock_drift_ppm, 2),
    ] {
        if value.is_finite() {
            let _ = write!(o, " {key}={value:.decimals$}");
        } else {
            let _ = write!(o, " {key}=-");
        }
    }
    o
}

/// Parses a line back into (key, value) pairs (tests, scripts in Rust).
pub fn parse(line: &str) -> Vec<(&str, &str)> {
    line.split(' ')
        .filter_map(|kv| kv.split_once('='))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc::State;

    fn line_of(s: State) -> String {
        let mut m = Model::new(10.0);
        m.push(&s);
        line(&m, s.t_ns)
    }

    fn value<'a>(line: &'a str, key: &str) -> &'a str {
        parse(line).into_iter().find(|(k, _)| *k == key).unwrap().1
    }

    #[test]
    fn the_distance_is_shown_only_where_it_is_known() {
        let hardware = State {
            run_id: 1,
            t_ns: 5,
            travel_mm: 0.0,
            has_truth: 0,
            ..State::default()
        };
        assert_eq!(
            value(&line_of(hardware), "L"),
            "-",
            "a real board measures none"
        );
        let simulated = State {
            travel_mm: 12.3456,
            phi_true: 0.5,
            has_truth: 1,
            ..hardware
        };
        assert_eq!(value(&line_of(simulated), "L"), "12.346");
    }

    #[test]
    fn a_paused_run_prints_its_mode() {
        let s = State {
            run_id: 1,
            mode: ipc::Mode::Paused as u8,
            ..State::default()
        };
        assert_eq!(value(&line_of(s), "mode"), "Paused");
    }

    #[test]
    fn the_control_latency_is_shown_once_measured() {
        let before = State {
            run_id: 1,
            latency_periods: 0,
            latency_us: f64::NAN,
            board_clock_drift_ppm: f64::NAN,
            ..State::default()
        };
        let l = line_of(before);
        assert_eq!(
            (
                value(&l, "lat"),
                value(&l, "lat_us"),
                value(&l, "drift_ppm")
            ),
            ("-", "-", "-")
        );
        let measured = State {
            latency_periods: 2,
            latency_us: 1234.56,
            board_clock_drift_ppm: -12.345,
            ..before
        };
        let l = line_of(measured);
        assert_eq!(
            (
                value(&l, "lat"),
                value(&l, "lat_us"),
                value(&l, "drift_ppm")
            ),
            ("2", "1234.6", "-12.35")
        );
        let a_1_0_board = State {
            latency_us: f64::NAN,
            ..measured
        };
        assert_eq!(value(&line_of(a_1_0_board), "lat_us"), "-", "periods only");
        assert_eq!(parse(&l).len(), KEYS.len(), "every key: {l}");
    }
}
