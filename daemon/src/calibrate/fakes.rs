//! Test fakes shared by the calibrate tests: a board whose joints move while
//! a duty is applied, and a script that plays the operator.

use drivers::{Board, BoardError, LinkHealth, RawCommand, RawSample, SimHooks, SimTruth};
use std::collections::VecDeque;
use std::io::{BufReader, Read};
use std::sync::{Arc, Mutex};

/// A joint per axis: θ moves at `rate` deg per period (0.03: a 1 s jog is 30°) while its duty is
/// non-zero (in the motor's direction), pots = zero + θ/gain + noise.
pub struct FakeBoard {
    theta: Arc<Mutex<[f64; 3]>>,
    zero: [f64; 3],
    gain: [f64; 3],
    /// −1: positive duty turns the joint toward decreasing θ.
    pub motor_sign: [f64; 3],
    rate: f64,
    duty: [i16; 3],
    seq: u32,
    /// Sends no SAMPLE.
    pub silent: bool,
}

impl FakeBoard {
    pub fn new(theta: &Arc<Mutex<[f64; 3]>>, zero: [f64; 3], gain: [f64; 3]) -> FakeBoard {
        FakeBoard {
            theta: theta.clone(),
            zero,
            gain,
            motor_sign: [1.0; 3],
            rate: 0.03,
            duty: [0; 3],
            seq: 0,
            silent: false,
        }
    }

    fn advance(&mut self, periods: u64) {
        let mut th = self.theta.lock().unwrap();
        for j in 0..3 {
            th[j] +=
                f64::from(self.duty[j].signum()) * self.motor_sign[j] * self.rate * periods as f64;
        }
    }
}

impl Board for FakeBoard {
    fn read(&mut self) -> Result<Option<RawSample>, BoardError> {
        self.advance(1);
        if self.silent {
            return Ok(None);
        }
        self.seq += 1;
        let th = *self.theta.lock().unwrap();
        // One count of uniform, low-discrepancy dither: the mean of the
        // rounded counts converges on the exact value.
        let noise = (f64::from(self.seq) * 0.618_033_988_7).fract() - 0.5;
        let pots = [0, 1, 2].map(|j| {
            (self.zero[j] + th[j] / self.gain[j] + noise)
                .round()
                .clamp(0.0, 4095.0) as u16
        });
        Ok(Some(RawSample {
            seq: self.seq,
            pots,
            received: 1,
            ..RawSample::default()
        }))
    }
    fn write(&mut self, cmd: &RawCommand) -> Result<(), BoardError> {
        self.duty = cmd.duty;
        Ok(())
    }
    fn health(&self) -> LinkHealth {
        LinkHealth::default()
    }
    fn hello(&self) -> Option<drivers::protocol::Hello> {
        None
    }
}

impl SimHooks for FakeBoard {
    fn truth(&self) -> SimTruth {
        SimTruth {
            theta: self.theta.lock().unwrap().map(f64::to_radians),
            ..SimTruth::default()
        }
    }
    fn skip_periods(&mut self, periods: u64) {
        self.advance(periods);
    }
}

/// One line per `read()`; `None` lines are the true angle of a joint,
/// taken when the session asks for the line.
pub struct Script {
    lines: VecDeque<(Option<String>, usize)>,
    theta: Arc<Mutex<[f64; 3]>>,
}

impl Read for Script {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let Some((line, j)) = self.lines.pop_front() else {
            return Ok(0);
        };
        let text = line.unwrap_or_else(|| format!("{:.6}", self.theta.lock().unwrap()[j]));
        let bytes = format!("{text}\n").into_bytes();
        assert!(bytes.len() <= buf.len());
        buf[..bytes.len()].copy_from_slice(&bytes);
        Ok(bytes.len())
    }
}

/// The operator's lines; `TRUEj` types joint j's true angle (0-based).
pub fn script(theta: &Arc<Mutex<[f64; 3]>>, lines: &[&str]) -> BufReader<Script> {
    let lines = lines
        .iter()
        .map(|l| match l.strip_prefix("TRUE") {
            Some(j) => (None, j.parse::<usize>().unwrap()),
            None => (Some(l.to_string()), 0),
        })
        .collect();
    BufReader::new(Script {
        lines,
        theta: theta.clone(),
    })
}
