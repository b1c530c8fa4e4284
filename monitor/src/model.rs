//! What the monitor knows: the newest state, short histories for the plots,
//! its own loss count, and staleness. Pure: time is passed in.

use std::collections::VecDeque;

use ipc::{GapTracker, Observation, State};

/// A sample older than this (host monotonic clock) is STALE.
pub const STALE_NS: u64 = 100_000_000;

/// One decimated point of every plotted series.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// Run time, s.
    pub t: f64,
    /// θ_ref per joint, rad.
    pub theta_ref: [f64; 3],
    /// θ_meas per joint, rad.
    pub theta_meas: [f64; 3],
    /// Error per joint, rad.
    pub error: [f64; 3],
    /// φ_ref, rad.
    pub phi_ref: f64,
    /// ψ, rad.
    pub psi: f64,
    /// True φ, rad (NaN when not simulated).
    pub phi_true: f64,
    /// Motor power, W.
    pub motor_power_w: f64,
    /// Magnet power, W.
    pub magnet_power_w: f64,
    /// Wake-up latency, µs.
    pub wake_us: f64,
    /// read+update+write, µs.
    pub work_us: f64,
}

impl Point {
    fn of(s: &State) -> Point {
        let t = &s.timing;
        Point {
            t: s.t_run_ns as f64 * 1e-9,
            theta_ref: s.theta_ref,
            theta_meas: s.theta_meas,
            error: s.error,
            phi_ref: s.phi_ref,
            psi: s.psi,
            phi_true: if s.has_truth != 0 {
                s.phi_true
            } else {
                f64::NAN
            },
            motor_power_w: s.motor_power_w,
            magnet_power_w: s.magnet_power_w,
            wake_us: t.wake_latency_ns as f64 * 1e-3,
            work_us: (t.read_ns + t.update_ns + t.write_ns) as f64 * 1e-3,
        }
    }
}

/// The monitor's view of the stream.
#[derive(Debug, Clone)]
pub struct Model {
    /// Newest state.
    pub latest: Option<State>,
    /// Points of the last `window_s` seconds, one per `decimate_s`.
    pub history: VecDeque<Point>,
    /// Plot window, s.
    pub window_s: f64,
    /// Minimum spacing of history points, s.
    pub decimate_s: f64,
    /// The monitor's own losses (cycle gaps) in the current run.
    pub tracker: GapTracker,
    /// Worst wake latency seen in this run, µs.
    pub worst_wake_us: f64,
    /// Samples received in total.
    pub received: u64,
}

impl Model {
    /// A model plotting `window_s` seconds at up to 200 points per second.
    pub fn new(window_s: f64) -> Model {
        Model {
            latest: None,
            history: VecDeque::new(),
            window_s,
            decimate_s: 0.005,
            tracker: GapTracker::default(),
            worst_wake_us: 0.0,
            received: 0,
        }
    }

    /// Takes one state sample.
    pub fn push(&mut self, s: &State) {
        self.received += 1;
        match self.tracker.observe(s.run_id, s.cycle) {
            Observation::Duplicate => return,
            Observation::NewRun => {
                self.history.clear();
                self.worst_wake_us = 0.0;
            }
            _ => {}
        }
        let p = Point::of(s);
        self.worst_wake_us = self.worst_wake_us.max(p.wake_us);
        let keep = match self.history.back() {
            Some(last) => p.t - last.t >= self.decimate_s || p.t < last.t,
            None => true,
        };
        if keep {
            self.history.push_back(p);
        }
        while let Some(first) = self.history.front() {
            if p.t - first.t > self.window_s {
                self.history.pop_front();
            } else {
                break;
            }
        }
        self.latest = Some(*s);
    }

    /// Age of the newest sample at `now_ns` (host CLOCK_MONOTONIC); `None` without samples.
    pub fn age_ns(&self, now_ns: u64) -> Option<u64> {
        self.latest.map(|s| now_ns.saturating_sub(s.t_ns))
    }

    /// True when there is no sample younger than [`STALE_NS`].
    pub fn stale(&self, now_ns: u64) -> bool {
        self.age_ns(now_ns).is_none_or(|a| a > STALE_NS)
    }
}
