//! The decide phase's strategy: what turns a cycle's measurement into its
//! output. A live run, a batch run and a replay decide with the trajectory's
//! [`Controller`]; `rdbd calibrate` with its jogs and readings
//! (`crate::calibrate::Calibrator`). The loop around it is the same: pacing,
//! the overrun check, the operator's requests, the State it publishes.
//!
//! Called on the loop's thread once per cycle: an implementation must not
//! allocate, lock, log or wait.

use super::requests::answer;
use crate::controller::{Controller, Fault, Measurement, Output, Request};
use drivers::{RawSample, SimTruth};
use ipc::{ControlRequest, ControlResponse, State};

/// What decides each cycle (see the module doc).
pub trait Strategy {
    /// Applies an operator's request (rdb/control, the stop signal) at
    /// `tick`; the answer says what happened.
    fn answer(&mut self, request: &ControlRequest, tick: u64) -> ControlResponse;
    /// Ends the run with `fault` (the loop's overrun check).
    fn fail(&mut self, fault: Fault, tick: u64);
    /// Stops in order: the run's cycle budget is spent.
    fn stop(&mut self, tick: u64);
    /// This cycle's output. `m` is the newest measurement, calibrated;
    /// `raw` the sample it came from (older than this cycle unless
    /// `m.fresh`); `tick` the deadline index.
    fn update(&mut self, m: &Measurement, raw: &RawSample, tick: u64) -> Output;
    /// Kp per joint in use, duty per degree (the State's `kp`).
    fn kp(&self) -> [f64; 3];
    /// The latched fault (`Fault::None` if none).
    fn fault(&self) -> Fault;
    /// Whether the run ended by an operator's stop rather than completing.
    fn stopped(&self) -> bool;
    /// Called in the report phase with the cycle's published `state` and
    /// the simulator's truth, if there is one.
    fn reported(&mut self, _state: &State, _truth: Option<&SimTruth>) {}
}

impl Strategy for Controller<'_> {
    fn answer(&mut self, request: &ControlRequest, tick: u64) -> ControlResponse {
        answer(self, request, tick)
    }

    fn fail(&mut self, fault: Fault, tick: u64) {
        Controller::fail(self, fault, tick);
    }

    fn stop(&mut self, tick: u64) {
        let _ = self.request(Request::Stop, tick);
    }

    fn update(&mut self, m: &Measurement, _raw: &RawSample, tick: u64) -> Output {
        Controller::update(self, m, tick)
    }

    fn kp(&self) -> [f64; 3] {
        Controller::kp(self)
    }

    fn fault(&self) -> Fault {
        Controller::fault(self)
    }

    fn stopped(&self) -> bool {
        Controller::stopped(self)
    }
}
