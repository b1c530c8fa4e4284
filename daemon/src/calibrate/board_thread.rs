//! The board thread of a session. It keeps the link alive at 1 kHz: it reads
//! every SAMPLE and writes a COMMAND every period (PWM zero, magnets off,
//! except during a jog pulse), so the board's watchdog stays fed and its
//! transmit buffer never fills while the operator types. Between periods it
//! serves the session's requests, one at a time, through a [`BoardLink`]:
//! collect N samples, or jog a joint and let it settle.

use crate::setup::OpenBoard;
use crate::timing::{Clock, MonotonicClock, Pacer};
use drivers::protocol::Magnets;
use drivers::{Board, BoardError, Calibration, Plant, RawCommand, RawSample};
use std::fmt;
use std::sync::{mpsc, Mutex};
use std::time::Duration;

/// After a jog pulse, PWM stays zero this many periods before the reading
/// after the jog is taken (the joint stops within ~20 ms).
const SETTLE_PERIODS: u64 = 100;

/// No SAMPLE for this long ends a reading or a jog with an error.
const LINK_LOST_PERIODS: u64 = 1000;

/// Why the board thread could not serve a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkLost {
    /// No SAMPLE for `LINK_LOST_PERIODS` or more: check the cable, the
    /// port and the board's power. `last_error` is the board's newest error.
    #[error("no SAMPLE for {silent_periods} ms ({})", or_no_sample(last_error))]
    Silent {
        silent_periods: u64,
        last_error: Option<BoardError>,
    },
    /// The board thread is gone.
    #[error("the board thread ended")]
    ThreadEnded,
}

fn or_no_sample(e: &Option<BoardError>) -> &dyn fmt::Display {
    match e {
        Some(e) => e,
        None => &"no SAMPLE yet",
    }
}

/// Why a jog pulse ended before its time (the settling still follows).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EarlyStop {
    /// The joint's pot reached an ADC rail.
    Rail { counts: u16 },
    /// The motor current exceeded the limit: a stop or the jig.
    Current { motor_a: f64, limit_a: f64 },
}

impl fmt::Display for EarlyStop {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EarlyStop::Rail { counts } => {
                write!(f, "the pot reached the ADC rail ({counts} counts)")
            }
            EarlyStop::Current { motor_a, limit_a } => write!(
                f,
                "motor current {motor_a:.2} A above {limit_a} A (a stop or the jig?)"
            ),
        }
    }
}

type Samples = Vec<[u16; 3]>;

/// A request to the board thread; it replies on the sender.
pub enum Request {
    /// Collect the next `n` samples.
    Collect(usize, mpsc::Sender<Result<Samples, LinkLost>>),
    /// A jog pulse on `joint`, then settle; the reply says why it ended early.
    Jog {
        joint: usize,
        duty: i16,
        periods: u64,
        reply: mpsc::Sender<Result<Option<EarlyStop>, LinkLost>>,
    },
}

/// The session's end of the board thread. Each call waits for the thread's
/// reply; dropping the link ends the thread.
pub struct BoardLink {
    requests: mpsc::Sender<Request>,
}

/// A link and the receiver to hand to [`run`].
pub fn link() -> (BoardLink, mpsc::Receiver<Request>) {
    let (requests, rx) = mpsc::channel();
    (BoardLink { requests }, rx)
}

impl BoardLink {
    /// The next `n` pot samples.
    pub fn collect(&self, n: usize) -> Result<Samples, LinkLost> {
        let (reply, rx) = mpsc::channel();
        self.ask(Request::Collect(n, reply), rx)
    }

    /// A jog pulse of `periods` at `duty` on `joint`, then the settling.
    pub fn jog(
        &self,
        joint: usize,
        duty: i16,
        periods: u64,
    ) -> Result<Option<EarlyStop>, LinkLost> {
        let (reply, rx) = mpsc::channel();
        let request = Request::Jog {
            joint,
            duty,
            periods,
            reply,
        };
        self.ask(request, rx)
    }

    fn ask<T>(
        &self,
        request: Request,
        rx: mpsc::Receiver<Result<T, LinkLost>>,
    ) -> Result<T, LinkLost> {
        self.requests
            .send(request)
            .map_err(|_| LinkLost::ThreadEnded)?;
        rx.recv().map_err(|_| LinkLost::ThreadEnded)?
    }
}

/// The board thread: one board period per turn (paced on absolute
/// deadlines), serving one request at a time; ends when the session drops
/// its [`BoardLink`], leaving the motors off. `truth` receives the
/// simulator's true joint angles (rad) after every SAMPLE, if simulated.
pub fn run(
    board: &mut OpenBoard,
    calibration: &Calibration,
    period: Duration,
    current_limit_a: f64,
    requests: mpsc::Receiver<Request>,
    truth: &Mutex<Option<[f64; 3]>>,
) {
    let limits = JogLimits {
        calibration,
        adc_max: calibration.adc_max(),
        current_limit_a,
    };
    let mut clock = MonotonicClock;
    let mut pacer = Pacer::new(period.as_nanos().max(1) as u64, clock.now_ns());
    let mut plant = board.plant();
    let mut watch = LinkWatch::default();
    let mut active = Active::Idle;
    loop {
        let elapsed = next_period(&mut pacer, &mut clock, &mut plant);
        let sample = watch.read(plant.board(), elapsed);
        if sample.is_some() {
            publish_truth(&plant, truth);
        }
        if matches!(active, Active::Idle) {
            match requests.try_recv() {
                Ok(request) => active = Active::start(request),
                Err(mpsc::TryRecvError::Empty) => {}
                Err(mpsc::TryRecvError::Disconnected) => break,
            }
        }
        let (next, duty) = active.step(sample, &watch, elapsed, &limits);
        active = next;
        send_duty(plant.board(), duty);
    }
    send_duty(plant.board(), [0; 3]);
}

/// Waits for the next period; returns the periods elapsed since the last
/// (1, more after a late wake, which a simulator skips too).
fn next_period(pacer: &mut Pacer, clock: &mut MonotonicClock, plant: &mut Plant<'_>) -> u64 {
    let wake = pacer.wait(clock);
    if wake.missed > 0 {
        if let Some(sim) = plant.sim() {
            sim.skip_periods(wake.missed);
        }
    }
    1 + wake.missed
}

fn publish_truth(plant: &Plant<'_>, truth: &Mutex<Option<[f64; 3]>>) {
    if let Some(t) = plant.truth() {
        *truth.lock().unwrap_or_else(|e| e.into_inner()) = Some(t.theta);
    }
}

fn send_duty(board: &mut dyn Board, duty: [i16; 3]) {
    // Not checked: the link is judged by its SAMPLEs (`LinkWatch`).
    let _ = board.write(&RawCommand {
        duty,
        magnets: Magnets::NONE,
    });
}

/// How long the board has been silent, and its newest error.
#[derive(Default)]
struct LinkWatch {
    silent_periods: u64,
    last_error: Option<BoardError>,
}

impl LinkWatch {
    /// This period's SAMPLE, if any, with the silence counted.
    fn read(&mut self, board: &mut dyn Board, elapsed: u64) -> Option<RawSample> {
        let sample = board.read().unwrap_or_else(|e| {
            self.last_error = Some(e);
            None
        });
        if sample.is_some() {
            self.silent_periods = 0;
        } else {
            self.silent_periods += elapsed;
        }
        sample
    }

    /// `Some` once the board has been silent too long.
    fn lost(&self) -> Option<LinkLost> {
        (self.silent_periods >= LINK_LOST_PERIODS).then(|| LinkLost::Silent {
            silent_periods: self.silent_periods,
            last_error: self.last_error.clone(),
        })
    }
}

/// What ends a jog pulse early.
struct JogLimits<'a> {
    /// Converts the shunt counts to amperes.
    calibration: &'a Calibration,
    adc_max: u16,
    current_limit_a: f64,
}

impl JogLimits<'_> {
    fn early_stop(&self, s: &RawSample, joint: usize) -> Option<EarlyStop> {
        let counts = s.pots[joint];
        let (motor_a, _) = self.calibration.currents(s.motor_shunt, s.magnet_shunt);
        if counts == 0 || counts >= self.adc_max {
            Some(EarlyStop::Rail { counts })
        } else if motor_a > self.current_limit_a {
            Some(EarlyStop::Current {
                motor_a,
                limit_a: self.current_limit_a,
            })
        } else {
            None
        }
    }
}

/// The request being served.
enum Active {
    Idle,
    Collect(Collect),
    Jog(Jog),
}

struct Collect {
    want: usize,
    got: Samples,
    reply: mpsc::Sender<Result<Samples, LinkLost>>,
}

struct Jog {
    joint: usize,
    duty: i16,
    /// Periods of the pulse still to drive.
    pulse_left: u64,
    /// Periods of zero PWM still to wait after the pulse.
    settle_left: u64,
    early: Option<EarlyStop>,
    reply: mpsc::Sender<Result<Option<EarlyStop>, LinkLost>>,
}

impl Active {
    fn start(request: Request) -> Active {
        match request {
            Request::Collect(want, reply) => Active::Collect(Collect {
                want,
                got: Vec::with_capacity(want),
                reply,
            }),
            Request::Jog {
                joint,
                duty,
                periods,
                reply,
            } => Active::Jog(Jog {
                joint,
                duty,
                pulse_left: periods,
                settle_left: SETTLE_PERIODS,
                early: None,
                reply,
            }),
        }
    }

    /// One period of the request: what it is next, and this period's duty.
    fn step(
        self,
        sample: Option<RawSample>,
        watch: &LinkWatch,
        elapsed: u64,
        limits: &JogLimits<'_>,
    ) -> (Active, [i16; 3]) {
        match self {
            Active::Idle => (Active::Idle, [0; 3]),
            Active::Collect(c) => (c.step(sample, watch), [0; 3]),
            Active::Jog(j) => j.step(sample, watch, elapsed, limits),
        }
    }
}

impl Collect {
    fn step(mut self, sample: Option<RawSample>, watch: &LinkWatch) -> Active {
        if let Some(s) = sample {
            self.got.push(s.pots);
        }
        if self.got.len() >= self.want {
            let _ = self.reply.send(Ok(self.got));
            Active::Idle
        } else if let Some(lost) = watch.lost() {
            let _ = self.reply.send(Err(lost));
            Active::Idle
        } else {
            Active::Collect(self)
        }
    }
}

impl Jog {
    fn step(
        mut self,
        sample: Option<RawSample>,
        watch: &LinkWatch,
        elapsed: u64,
        limits: &JogLimits<'_>,
    ) -> (Active, [i16; 3]) {
        let mut duty = [0; 3];
        if self.pulse_left > 0 {
            if let Some(stop) = sample.and_then(|s| limits.early_stop(&s, self.joint)) {
                self.early = Some(stop);
                self.pulse_left = 0;
            }
        }
        if let Some(lost) = watch.lost() {
            let _ = self.reply.send(Err(lost));
            return (Active::Idle, duty);
        }
        if self.pulse_left > 0 {
            duty[self.joint] = self.duty;
            self.pulse_left = self.pulse_left.saturating_sub(elapsed);
        } else if self.settle_left > elapsed {
            self.settle_left -= elapsed;
        } else {
            let _ = self.reply.send(Ok(self.early));
            return (Active::Idle, duty);
        }
        (Active::Jog(self), duty)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::fakes::FakeBoard;
    use crate::calibrate::LONG_JOG_PERIODS;
    use std::sync::Arc;

    /// Runs `f` against a board thread over `board` (0.1 ms periods).
    fn with_thread<T>(board: FakeBoard, f: impl FnOnce(&BoardLink) -> T) -> T {
        let mut board = OpenBoard::Simulated(Box::new(board));
        let calibration = Calibration::default();
        let truth = Mutex::new(None);
        let (link, requests) = link();
        let period = Duration::from_micros(100);
        std::thread::scope(|s| {
            let (board, calibration, truth) = (&mut board, &calibration, &truth);
            s.spawn(move || run(board, calibration, period, 4.0, requests, truth));
            let r = f(&link);
            drop(link);
            r
        })
    }

    #[test]
    fn a_jog_into_the_adc_rail_ends_early_and_says_so() {
        let theta = Arc::new(Mutex::new([120.0; 3]));
        // Joint 1 reads 3900 counts at 120° and gains 0.3 counts per period
        // of the jog: the rail (4095) comes at about 139.5°, long before the
        // 1000 periods' 150°.
        let board = FakeBoard::new(&theta, [2700.0, 1700.0, 1700.0], [0.1; 3]);
        let early = with_thread(board, |link| link.jog(0, 2000, LONG_JOG_PERIODS));
        assert_eq!(early, Ok(Some(EarlyStop::Rail { counts: 4095 })));
        let th = theta.lock().unwrap()[0];
        assert!((139.0..140.0).contains(&th), "{th}");
        assert_eq!(
            EarlyStop::Rail { counts: 4095 }.to_string(),
            "the pot reached the ADC rail (4095 counts)"
        );
    }

    #[test]
    fn a_silent_board_or_a_gone_thread_is_a_lost_link() {
        let theta = Arc::new(Mutex::new([120.0; 3]));
        let mut silent = FakeBoard::new(&theta, [1700.0; 3], [0.1; 3]);
        silent.silent = true;
        let lost = with_thread(silent, |link| link.collect(10)).unwrap_err();
        assert!(
            matches!(lost, LinkLost::Silent { silent_periods, last_error: None } if silent_periods >= LINK_LOST_PERIODS),
            "{lost:?}"
        );
        assert!(lost.to_string().ends_with(" ms (no SAMPLE yet)"), "{lost}");
        let (link, requests) = link();
        drop(requests);
        assert_eq!(link.collect(1), Err(LinkLost::ThreadEnded));
    }
}
