//! The dialogue of a session, over any open board: step 1 reads the closed
//! ring, steps 2-4 take each joint's second point (jogs, then its angle) and
//! fit its pot, and the result is shown as a table. Prompts go to `out`, one
//! line per message; answers come from `input`, one per line, so a script or
//! a test can play the operator. The loop (`run::run_loop`, with the
//! [`Calibrator`] deciding) does the readings and jogs, on a thread of its
//! own; a line is read from `input` only when the session asks for it.

use super::calibrator::{self, Calibrator, Limits, LinkLost, LoopLink};
use super::fit::{check_reading, fit_two_points, rounded, JointFit, Reading};
use super::fit::{ReadingError, MAX_NOISE_COUNTS};
use super::input::{parse_joint_input, JointInput, MIN_SEPARATION_DEG};
use super::input::{LONG_JOG_PERIODS, SHORT_JOG_PERIODS};
use super::{CalibrateError, RING_DEG};
use crate::config::Config;
use crate::controller::Fault;
use crate::run::LoopParams;
use crate::setup::OpenBoard;
use drivers::calibration::Pots;
use drivers::Calibration;
use std::fmt;
use std::io::{BufRead, Write};
use std::sync::mpsc;
use std::time::Duration;

/// Samples averaged per reading by default (0.5 s at 1 kHz).
pub const DEFAULT_SAMPLES: usize = 500;

/// Jog duty by default, fraction of full scale.
pub const DEFAULT_JOG_DUTY: f64 = 0.20;

/// Samples read after a jog to show where the joint went (at most
/// [`Options::samples`]).
const AFTER_JOG_SAMPLES: usize = 50;

/// A jog that moved the pot fewer counts than this says nothing about the
/// motor's direction (noise, or the joint was at a stop).
const MIN_JOG_MOVE_COUNTS: f64 = 3.0;

/// Settings of a session.
#[derive(Debug, Clone)]
pub struct Options {
    /// Samples averaged per reading.
    pub samples: usize,
    /// Jog duty, fraction of full scale (0, 1].
    pub jog_duty: f64,
    /// Board period (1 ms for a real board and rdb-sim).
    pub period: Duration,
    /// The configuration the loop runs with: its safety limits (the motor
    /// current limit also ends a jog pulse early: a joint against its stop
    /// or the jig), the supply, the overrun limit.
    pub config: Config,
    /// The run id the loop publishes under.
    pub run_id: u64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            samples: DEFAULT_SAMPLES,
            jog_duty: DEFAULT_JOG_DUTY,
            period: Duration::from_millis(1),
            config: Config::default_config(),
            run_id: 1,
        }
    }
}

/// What a session measured and fitted.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// The calibration before.
    pub old: Pots,
    /// The fitted calibration (rounded as written).
    pub new: Pots,
    /// Mean counts in the closed ring.
    pub ring_counts: [f64; 3],
    /// The second point of each joint: (mean counts, degrees).
    pub second: [(f64, f64); 3],
    /// Warnings (e.g. a motor that turns against the convention).
    pub warnings: Vec<String>,
    /// The bus thread's panic, if it panicked: the loop ran on, but readers
    /// saw nothing after it.
    pub bus_panicked: Option<String>,
}

/// How a calibration's loop ended, as its strategy says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoopEnd {
    pub fault: Fault,
    /// Ended by an operator's stop (Ctrl-C, SIGTERM, rdb-mon).
    pub stopped: bool,
    /// The bus thread's panic message, if it panicked (a live loop's).
    pub bus_panicked: Option<String>,
}

/// Runs a calibration session over `board`: prompts on `out`, reads the
/// operator's answers from `input`, and returns the fit (nothing is written
/// here: see [`super::with_pots`]). `calibration` is the current one (its
/// pots are shown as "old", its shunts give the motor current during jogs).
/// `run` runs the loop over the board with the given strategy and
/// parameters until it ends ([`super::run_plain`], or a live run's
/// real-time thread and shared memory); it runs on a thread of its own
/// while the session talks to the operator.
pub fn run_session(
    board: OpenBoard,
    calibration: &Calibration,
    input: impl BufRead + Send + 'static,
    out: impl Write,
    opts: &Options,
    run: impl FnOnce(OpenBoard, Calibrator, LoopParams) -> Result<LoopEnd, CalibrateError> + Send,
) -> Result<Outcome, CalibrateError> {
    let (adc_max, full_scale, jog_duty) = board_scale(&board, calibration, opts.jog_duty);
    let params = LoopParams {
        period_ns: opts.period.as_nanos().max(1) as u64,
        pwm_full_scale: full_scale,
        ..LoopParams::new(
            calibration.clone(),
            &model::Robot::default_rdb(),
            &opts.config,
            opts.run_id,
        )
    };
    let (link, calibrator) = calibrator::link(Limits {
        calibration: calibration.clone(),
        jog_current_limit_a: opts.config.safety.motor_current_limit_a,
        pwm_full_scale: full_scale,
        safety: opts.config.safety.clone(),
        period_ns: params.period_ns,
    });
    let (lines, ended) = line_reader(input);
    std::thread::scope(|scope| {
        let runner = scope.spawn(move || {
            let end = run(board, calibrator, params);
            let _ = ended.send(Line::LoopEnded);
            end
        });
        let mut op = Operator {
            lines,
            out,
            link,
            calibration,
            truth: None,
            adc_max,
            jog_duty,
            opts,
        };
        let result = op.session();
        // Dropping `op` (its link) ends the loop as Done.
        drop(op);
        let end = runner.join().map_err(|_| CalibrateError::LoopPanicked)?;
        match (result, end) {
            (Ok(outcome), Ok(end)) => Ok(Outcome {
                bus_panicked: end.bus_panicked,
                ..outcome
            }),
            (Ok(_), Err(e)) => Err(e),
            // The loop ended first: its own reason says why.
            (Err(CalibrateError::LinkLost(LinkLost::LoopEnded)), end) => Err(match end? {
                LoopEnd { stopped: true, .. } => CalibrateError::Stopped,
                LoopEnd { fault, .. } if fault != Fault::None => {
                    CalibrateError::Fault(fault.describe())
                }
                _ => CalibrateError::LinkLost(LinkLost::LoopEnded),
            }),
            (Err(e), _) => Err(e),
        }
    })
}

/// One answer of the operator, or the loop's end (which ends the wait for one).
enum Line {
    Text(String),
    Closed,
    Failed(std::io::Error),
    LoopEnded,
}

/// The session's lines: a thread reads one line of `input` each time the
/// session asks (so a line typed after a jog sees the joint where the jog
/// left it), and the loop's end arrives on the same channel; the sender is
/// the runner's, to say the loop ended. The thread is left behind if the
/// session ends while it waits for a line (a terminal's stdin).
fn line_reader(input: impl BufRead + Send + 'static) -> (Lines, mpsc::Sender<Line>) {
    let (want_tx, want_rx) = mpsc::channel::<()>();
    let (line_tx, line_rx) = mpsc::channel();
    let ended = line_tx.clone();
    std::thread::spawn(move || {
        let mut input = input;
        while want_rx.recv().is_ok() {
            let mut s = String::new();
            let line = match input.read_line(&mut s) {
                Ok(0) => Line::Closed,
                Ok(_) => Line::Text(s),
                Err(e) => Line::Failed(e),
            };
            if line_tx.send(line).is_err() {
                break;
            }
        }
    });
    (
        Lines {
            want: want_tx,
            lines: line_rx,
        },
        ended,
    )
}

/// The session's end of [`line_reader`].
struct Lines {
    want: mpsc::Sender<()>,
    lines: mpsc::Receiver<Line>,
}

/// The board's ADC maximum, its PWM full scale and the jog duty in PWM
/// counts, from its HELLO (without one: the calibration's ADC and the
/// protocol's full scale).
fn board_scale(board: &OpenBoard, calibration: &Calibration, jog_duty: f64) -> (u16, i16, i16) {
    let hello = board.hello();
    let adc_max = hello.map_or(calibration.adc_max(), |h| {
        ((1u32 << h.adc_bits.min(16)) - 1) as u16
    });
    let full_scale = hello.map_or(drivers::protocol::PWM_FULL_SCALE, |h| {
        h.pwm_full_scale as i16
    });
    let duty = (jog_duty.clamp(0.0, 1.0) * f64::from(full_scale)).round() as i16;
    (adc_max, full_scale, duty)
}

/// The operator's side: prompts on `out`, answers from `lines`, readings
/// and jogs through the loop.
struct Operator<'a, W> {
    lines: Lines,
    out: W,
    link: LoopLink,
    calibration: &'a Calibration,
    /// The simulator's true joint angles (rad) at the newest reading, if
    /// the board is simulated.
    truth: Option<[f64; 3]>,
    /// For the reading checks: the board's ADC maximum.
    adc_max: u16,
    /// The jog duty, PWM counts.
    jog_duty: i16,
    opts: &'a Options,
}

/// A joint's second point and its fit.
struct SecondPoint {
    counts: f64,
    deg: f64,
    /// Rounded as written.
    fit: JointFit,
    warning: Option<String>,
}

impl<W: Write> Operator<'_, W> {
    /// The whole dialogue: step 1, steps 2-4, the result.
    fn session(&mut self) -> Result<Outcome, CalibrateError> {
        let old = *self.calibration.pots();
        let ring = self.closed_ring()?;
        let mut points = Vec::with_capacity(3);
        for j in 0..3 {
            points.push(self.second_point(j, ring.mean[j])?);
        }
        let fits = [0, 1, 2].map(|j| points[j].fit);
        let new = Pots {
            zero_counts: fits.map(|f| f.zero_counts),
            gain_deg_per_count: fits.map(|f| f.gain_deg_per_count),
        };
        self.show_result(&old, &new)?;
        Ok(Outcome {
            old,
            new,
            ring_counts: ring.mean,
            second: [0, 1, 2].map(|j| (points[j].counts, points[j].deg)),
            warnings: points.into_iter().filter_map(|p| p.warning).collect(),
            bus_panicked: None,
        })
    }

    /// Step 1: the closed ring, read until every joint passes its checks.
    fn closed_ring(&mut self) -> Result<Reading, CalibrateError> {
        self.say(format!(
            "Step 1 of 4: put the robot in the closed ring (all joints at {RING_DEG}°), hold it still, and press Enter."
        ))?;
        loop {
            self.line("Enter (closed ring)")?;
            let n = self.opts.samples;
            self.say(format!("reading {n} samples ..."))?;
            let r = self.collect(n)?;
            for j in 0..3 {
                self.say(format!(
                    "  joint {}: {:.2} counts, noise {:.2} counts (std dev); reads {}",
                    j + 1,
                    r.mean[j],
                    r.std_dev[j],
                    self.describe(j, r.mean[j])
                ))?;
            }
            let problems: Vec<ReadingError> = (0..3)
                .filter_map(|j| check_reading(&r, j, self.adc_max, MAX_NOISE_COUNTS).err())
                .collect();
            if problems.is_empty() {
                return Ok(r);
            }
            for p in problems {
                self.say(format!("refused: {p}"))?;
            }
            self.say("Fix it, put the robot in the closed ring and press Enter to read again.")?;
        }
    }

    /// Steps 2-4: joint `j` jogged (or moved by hand) to a second angle the
    /// operator types, then fitted through the ring's `ring_counts`.
    fn second_point(&mut self, j: usize, ring_counts: f64) -> Result<SecondPoint, CalibrateError> {
        let name = j + 1;
        let pct = self.opts.jog_duty * 100.0;
        self.say(format!(
            "Step {} of 4: move joint {name} to a second known angle, at least {MIN_SEPARATION_DEG}° from {RING_DEG}° (e.g. against a jig).",
            j + 2
        ))?;
        self.say(format!(
            "  Type + or - to jog it with its motor ({pct:.0} % duty for {SHORT_JOG_PERIODS} ms; ++ or -- for {LONG_JOG_PERIODS} ms), or move it by hand; then type its angle in degrees (q aborts)."
        ))?;
        // Counts moved by each jog, with the jog's sign.
        let mut jog_moves: Vec<(i8, f64)> = Vec::new();
        let mut last = ring_counts;
        let (counts, deg, fit) = loop {
            self.say(format!("joint {name}>"))?;
            let line = self.line(&format!("joint {name}'s jog or angle"))?;
            match parse_joint_input(&line) {
                Err(e) => self.say(format!("  error: {e}"))?,
                Ok(JointInput::Quit) => return Err(CalibrateError::Aborted),
                Ok(JointInput::Jog { sign, periods }) => {
                    let c = self.jog_and_show(j, sign, periods, last)?;
                    jog_moves.push((sign, c - last));
                    last = c;
                }
                Ok(JointInput::Angle(deg)) => {
                    if let Some(point) = self.read_second_point(j, ring_counts, deg)? {
                        break point;
                    }
                }
            }
        };
        let warning = motor_sign_warning(name, &jog_moves, fit.gain_deg_per_count);
        if let Some(w) = &warning {
            self.say(format!("  WARNING: {w}"))?;
        }
        self.say(format!(
            "  joint {name}: zero_counts {:.2}, gain_deg_per_count {:.7}",
            fit.zero_counts, fit.gain_deg_per_count
        ))?;
        Ok(SecondPoint {
            counts,
            deg,
            fit,
            warning,
        })
    }

    /// One jog pulse of joint `j` from `from` counts; returns the counts after it.
    fn jog_and_show(
        &mut self,
        j: usize,
        sign: i8,
        periods: u64,
        from: f64,
    ) -> Result<f64, CalibrateError> {
        let early = self.link.jog(j, i16::from(sign) * self.jog_duty, periods)?;
        let c = self.collect(AFTER_JOG_SAMPLES.min(self.opts.samples))?.mean[j];
        self.say(format!(
            "  jogged joint {} {} for {periods} ms: {from:.1} -> {c:.1} counts, now {}{}",
            j + 1,
            if sign > 0 { "+" } else { "-" },
            self.describe(j, c),
            early.map_or(String::new(), |e| format!(" (pulse ended early: {e})"))
        ))?;
        Ok(c)
    }

    /// Reads joint `j` at the typed `deg` and fits it; `None` (said why) if
    /// the reading or the fit is refused and the operator must try again.
    fn read_second_point(
        &mut self,
        j: usize,
        ring_counts: f64,
        deg: f64,
    ) -> Result<Option<(f64, f64, JointFit)>, CalibrateError> {
        let name = j + 1;
        let n = self.opts.samples;
        self.say(format!("reading {n} samples ..."))?;
        let r = self.collect(n)?;
        self.say(format!(
            "  joint {name} at {deg}°: {:.2} counts, noise {:.2} counts (std dev)",
            r.mean[j], r.std_dev[j]
        ))?;
        if let Err(e) = check_reading(&r, j, self.adc_max, MAX_NOISE_COUNTS) {
            self.say(format!("  refused: {e}; move it and type the angle again"))?;
            return Ok(None);
        }
        match fit_two_points(ring_counts, RING_DEG, r.mean[j], deg) {
            Ok(f) => Ok(Some((r.mean[j], deg, rounded(f)))),
            Err(e) => {
                self.say(format!("  refused: joint {name}: {e}"))?;
                Ok(None)
            }
        }
    }

    /// The result table: old and new pots, and the angles the pot can read.
    fn show_result(&mut self, old: &Pots, new: &Pots) -> Result<(), CalibrateError> {
        self.say("Result ([calibration.pots]):")?;
        self.say(
            "  joint   zero_counts old -> new      gain_deg_per_count old -> new   pot range at new",
        )?;
        for j in 0..3 {
            let lo = (0.0 - new.zero_counts[j]) * new.gain_deg_per_count[j];
            let hi = (f64::from(self.adc_max) - new.zero_counts[j]) * new.gain_deg_per_count[j];
            self.say(format!(
                "  {}       {:>9.2} -> {:<9.2}       {:>10.7} -> {:<10.7}        {:.1} .. {:.1}°",
                j + 1,
                old.zero_counts[j],
                new.zero_counts[j],
                old.gain_deg_per_count[j],
                new.gain_deg_per_count[j],
                lo.min(hi),
                lo.max(hi)
            ))?;
        }
        Ok(())
    }

    fn say(&mut self, text: impl fmt::Display) -> Result<(), CalibrateError> {
        writeln!(self.out, "{text}")
            .and_then(|()| self.out.flush())
            .map_err(|source| CalibrateError::Terminal {
                stream: "stdout",
                source,
            })
    }

    fn line(&mut self, waiting_for: &str) -> Result<String, CalibrateError> {
        let closed = || CalibrateError::InputClosed {
            waiting_for: waiting_for.to_string(),
        };
        self.lines.want.send(()).map_err(|_| closed())?;
        match self.lines.lines.recv() {
            Ok(Line::Text(s)) => Ok(s),
            Ok(Line::Closed) | Err(_) => Err(closed()),
            Ok(Line::Failed(source)) => Err(CalibrateError::Terminal {
                stream: "stdin",
                source,
            }),
            Ok(Line::LoopEnded) => Err(LinkLost::LoopEnded.into()),
        }
    }

    fn collect(&mut self, n: usize) -> Result<Reading, CalibrateError> {
        let (reading, truth) = self.link.collect(n)?;
        self.truth = truth;
        Ok(reading)
    }

    /// "121.3° with the current calibration" (+ the simulator's truth).
    fn describe(&self, j: usize, counts: f64) -> String {
        let p = self.calibration.pots();
        let deg = (counts - p.zero_counts[j]) * p.gain_deg_per_count[j];
        let mut s = format!("{deg:.1}° with the current calibration");
        if let Some(t) = self.truth {
            s.push_str(&format!(", simulator truth {:.2}°", t[j].to_degrees()));
        }
        s
    }
}

/// The warning for joint `name` if every jog that moved its pot (by
/// `(sign, Δcounts)`) turned the joint against its duty: with the fitted
/// `gain`, positive duty must increase θ.
fn motor_sign_warning(name: usize, jog_moves: &[(i8, f64)], gain: f64) -> Option<String> {
    let moved: Vec<f64> = jog_moves
        .iter()
        .filter(|(_, dc)| dc.abs() >= MIN_JOG_MOVE_COUNTS)
        .map(|(s, dc)| f64::from(*s) * dc * gain)
        .collect();
    (!moved.is_empty() && moved.iter().all(|&m| m < 0.0)).then(|| {
        format!(
            "joint {name}: positive duty DECREASED the angle: the motor is wired against the \
             convention (positive duty must increase θ); swap its leads before running rdbd, \
             or the P control runs away"
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::fakes::{script, FakeBoard, Script};
    use std::io::BufReader;
    use std::sync::{Arc, Mutex};

    /// The calibration found each joint's (zero counts, gain °/count) to
    /// within 1 count and 0.5 %.
    fn assert_recovered(found: &Pots, truth: [(f64, f64); 3], transcript: &str) {
        for (j, (z, g)) in truth.into_iter().enumerate() {
            assert!(
                (found.zero_counts[j] - z).abs() < 1.0,
                "{j}: {found:?}\n{transcript}"
            );
            assert!(
                (found.gain_deg_per_count[j] / g - 1.0).abs() < 0.005,
                "{j}: {found:?}"
            );
        }
    }

    /// 0.1 ms periods, so a session takes a fraction of a second; at that
    /// pace a busy test machine makes runs of late wake-ups that are no
    /// overrun of the real loop, so the overrun limit is out of reach.
    fn fast() -> Options {
        let mut config = Config::default_config();
        config.safety.max_consecutive_overruns = u32::MAX;
        Options {
            samples: 200,
            period: Duration::from_micros(100),
            config,
            ..Options::default()
        }
    }

    fn run(
        board: FakeBoard,
        input: BufReader<Script>,
    ) -> (Result<Outcome, CalibrateError>, String) {
        let mut out = Vec::new();
        let board = OpenBoard::Simulated(Box::new(board));
        let r = run_session(
            board,
            &Calibration::default(),
            input,
            &mut out,
            &fast(),
            crate::calibrate::run_plain,
        );
        (r, String::from_utf8(out).unwrap())
    }

    #[test]
    fn session_fits_the_pots_and_reprompts_on_bad_input() {
        let theta = Arc::new(Mutex::new([120.0; 3]));
        let board = FakeBoard::new(&theta, [1700.0, 1650.0, 1800.0], [0.1, 0.11, 0.09]);
        let input = script(
            &theta,
            &[
                "", "++", "++", "abc", "121", "TRUE0", "--", "-", "TRUE1", "++", "+", "TRUE2",
            ],
        );
        let (r, out) = run(board, input);
        let o = r.unwrap_or_else(|e| panic!("{e}\n{out}"));
        assert!(out.contains("error: \"abc\" is not a number"), "{out}");
        assert!(out.contains("error: \"121\": 121° is only 1.0°"), "{out}");
        assert!(out.contains("jogged joint 2 - for 100 ms"), "{out}");
        assert_recovered(
            &o.new,
            [(1700.0, 0.1), (1650.0, 0.11), (1800.0, 0.09)],
            &out,
        );
        assert!(o.warnings.is_empty(), "{:?}", o.warnings);
        assert_eq!(o.old, *Calibration::default().pots());
        assert!(o.second[1].1 < 120.0 && o.second[0].1 > 120.0);
    }

    #[test]
    fn negative_gain_pot_and_a_reversed_motor() {
        let theta = Arc::new(Mutex::new([120.0; 3]));
        let mut board = FakeBoard::new(&theta, [3000.0, 3000.0, 2500.0], [-0.1, -0.1, 0.1]);
        board.motor_sign = [1.0, -1.0, 1.0];
        let input = script(
            &theta,
            &["", "++", "++", "TRUE0", "++", "++", "TRUE1", "--", "TRUE2"],
        );
        let (r, out) = run(board, input);
        let o = r.unwrap_or_else(|e| panic!("{e}\n{out}"));
        assert_recovered(
            &o.new,
            [(3000.0, -0.1), (3000.0, -0.1), (2500.0, 0.1)],
            &out,
        );
        assert_eq!(o.warnings.len(), 1, "{:?}", o.warnings);
        assert!(
            o.warnings[0].starts_with("joint 2: positive duty DECREASED"),
            "{:?}",
            o.warnings
        );
        assert!(out.contains("WARNING: joint 2"), "{out}");
    }

    #[test]
    fn session_ends_without_a_result_on_eof_quit_and_link_loss() {
        let theta = Arc::new(Mutex::new([120.0; 3]));
        let (r, _) = run(
            FakeBoard::new(&theta, [1700.0; 3], [0.1; 3]),
            script(&theta, &["", "+"]),
        );
        assert!(
            matches!(r, Err(CalibrateError::InputClosed { .. })),
            "{r:?}"
        );
        assert!(r
            .unwrap_err()
            .to_string()
            .contains("joint 1's jog or angle"));
        let (r, _) = run(
            FakeBoard::new(&theta, [1700.0; 3], [0.1; 3]),
            script(&theta, &["", "q"]),
        );
        assert!(matches!(r, Err(CalibrateError::Aborted)), "{r:?}");
        let mut silent = FakeBoard::new(&theta, [1700.0; 3], [0.1; 3]);
        silent.silent = true;
        let (r, _) = run(silent, script(&theta, &[""]));
        let e = r.unwrap_err().to_string();
        assert!(e.contains("board link lost: no SAMPLE for"), "{e}");
    }

    #[test]
    fn a_pot_at_the_rail_is_refused_and_read_again() {
        let theta = Arc::new(Mutex::new([120.0; 3]));
        // Joint 3's pot reads beyond 4095 at 120°.
        let board = FakeBoard::new(&theta, [1700.0, 1700.0, 3000.0], [0.1; 3]);
        let (r, out) = run(board, script(&theta, &["", ""]));
        assert!(
            out.contains("refused: joint 3: the pot reads 4095 at the ADC rail"),
            "{out}"
        );
        assert_eq!(out.matches("reading 200 samples").count(), 2, "{out}");
        assert!(
            matches!(r, Err(CalibrateError::InputClosed { .. })),
            "{r:?}"
        );
    }
}
