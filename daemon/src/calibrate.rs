//! `rdbd calibrate`: a guided two-point calibration of the joint
//! potentiometers, written into a configuration file.
//!
//! The operator holds each joint at two known angles: the closed ring (every
//! joint at 120°, the robot description's θ_nom) for all three at once, then
//! one more angle per joint, reached by jogging the joint with its motor (or by
//! hand) against a jig. rdbd averages the pot counts at each point and fits
//! `angle = (counts − zero_counts) · gain_deg_per_count` through the two
//! points, so a pot that turns against its joint gets a negative gain.
//!
//! Input is line-based (one answer per line on stdin), so a script or a test
//! can drive a session. Output is one line per message, prompts included.
//!
//! While the session runs, a board thread keeps the link alive at 1 kHz: it
//! reads every SAMPLE and writes a COMMAND every cycle (PWM zero, magnets off,
//! except during a jog pulse), so the board's watchdog stays fed and the
//! board's transmit buffer never fills while the operator types.
//!
//! The pure parts (statistics, checks, the fit, parsing the operator's input,
//! editing the TOML) are functions of their own, unit-tested below; the
//! session runs over any [`Board`].

use crate::config::{Config, DEFAULT_CONFIG_TOML};
use crate::timing::{Clock, MonotonicClock, Pacer};
use drivers::calibration::Pots;
use drivers::protocol::Magnets;
use drivers::{Board, Calibration, RawCommand, RawSample};
use std::fmt;
use std::io::{BufRead, Write};
use std::path::Path;
use std::sync::{mpsc, Mutex};
use std::time::Duration;

/// The closed ring: every joint at this angle (the robot description's
/// θ_nom), the first calibration point.
pub const RING_DEG: f64 = 120.0;

/// The second angle of a joint must be at least this far from [`RING_DEG`]:
/// two close points give a poor gain.
pub const MIN_SEPARATION_DEG: f64 = 10.0;

/// The two points of a joint must differ by at least this many counts (else
/// the pot does not follow the joint: wrong wiring, slipping coupling).
pub const MIN_SPAN_COUNTS: f64 = 10.0;

/// A reading whose standard deviation exceeds this (counts) is refused: the
/// joint moved while sampling, or the wiring picks up noise. A 12-bit ADC on a
/// pot reads within a count or two.
pub const MAX_NOISE_COUNTS: f64 = 8.0;

/// Samples averaged per reading by default (0.5 s at 1 kHz).
pub const DEFAULT_SAMPLES: usize = 500;

/// Jog duty by default, fraction of full scale.
pub const DEFAULT_JOG_DUTY: f64 = 0.20;

/// `+` / `-`: a short jog pulse, in board periods (1 ms).
pub const SHORT_JOG_PERIODS: u64 = 100;

/// `++` / `--`: a long jog pulse, in board periods.
pub const LONG_JOG_PERIODS: u64 = 1000;

/// After a jog pulse, PWM stays zero this many periods before the reading
/// after the jog is taken (the joint stops within ~20 ms).
const SETTLE_PERIODS: u64 = 100;

/// No SAMPLE for this long ends a reading or a jog with an error.
const LINK_LOST_PERIODS: u64 = 1000;

/// Why the calibration failed; each message says what was wrong.
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrateError {
    /// Stdin ended before the session finished.
    InputClosed {
        /// What the session was waiting for.
        waiting_for: String,
    },
    /// The operator typed `q`.
    Aborted,
    /// Reading stdin or writing stdout failed.
    Terminal(String),
    /// The board stopped sending SAMPLEs.
    LinkLost(String),
    /// The existing configuration file is not valid.
    Config(String),
    /// A fit was impossible (the two points are the same).
    Fit(String),
}

impl fmt::Display for CalibrateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CalibrateError::InputClosed { waiting_for } => write!(
                f,
                "stdin closed while waiting for {waiting_for}: calibration not finished, nothing written"
            ),
            CalibrateError::Aborted => write!(f, "aborted (q): nothing written"),
            CalibrateError::Terminal(e) => write!(f, "terminal: {e}"),
            CalibrateError::LinkLost(e) => write!(f, "board link lost: {e}"),
            CalibrateError::Config(e) => f.write_str(e),
            CalibrateError::Fit(e) => f.write_str(e),
        }
    }
}

impl std::error::Error for CalibrateError {}

/// Mean, spread and extremes of one reading, per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Samples averaged.
    pub n: usize,
    /// Mean counts.
    pub mean: [f64; 3],
    /// Standard deviation, counts.
    pub std_dev: [f64; 3],
    /// Smallest sample, counts.
    pub min: [u16; 3],
    /// Largest sample, counts.
    pub max: [u16; 3],
}

/// Statistics of a batch of pot samples. `samples` must not be empty.
pub fn reading(samples: &[[u16; 3]]) -> Reading {
    assert!(!samples.is_empty(), "a reading needs samples");
    let n = samples.len();
    let mut mean = [0.0; 3];
    let mut min = [u16::MAX; 3];
    let mut max = [0u16; 3];
    for s in samples {
        for j in 0..3 {
            mean[j] += f64::from(s[j]);
            min[j] = min[j].min(s[j]);
            max[j] = max[j].max(s[j]);
        }
    }
    mean = mean.map(|m| m / n as f64);
    let mut var = [0.0; 3];
    for s in samples {
        for j in 0..3 {
            var[j] += (f64::from(s[j]) - mean[j]).powi(2);
        }
    }
    let std_dev = var.map(|v| (v / n as f64).sqrt());
    Reading {
        n,
        mean,
        std_dev,
        min,
        max,
    }
}

/// Checks joint `j` of a reading: refused at an ADC rail (0 or `adc_max`:
/// pot disconnected, shorted, or beyond its electrical travel) or with more
/// noise than `max_noise` counts (the joint moved, or bad wiring).
pub fn check_reading(r: &Reading, j: usize, adc_max: u16, max_noise: f64) -> Result<(), String> {
    let name = j + 1;
    if r.min[j] == 0 || r.max[j] == adc_max {
        return Err(format!(
            "joint {name}: the pot reads {} at the ADC rail (range 0..={adc_max}): \
             pot disconnected or shorted, or the joint is beyond the pot's travel",
            if r.min[j] == 0 { 0 } else { adc_max }
        ));
    }
    if r.std_dev[j].is_nan() || r.std_dev[j] > max_noise {
        return Err(format!(
            "joint {name}: noise {:.1} counts (std dev) is implausible for a pot \
             (at most {max_noise}): the joint moved while sampling, or the wiring is noisy",
            r.std_dev[j]
        ));
    }
    Ok(())
}

/// One joint's two-point fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointFit {
    /// Counts at θ = 0.
    pub zero_counts: f64,
    /// Degrees per count (negative: the pot turns against the joint).
    pub gain_deg_per_count: f64,
}

/// The line through (`counts_a`, `deg_a`) and (`counts_b`, `deg_b`):
/// `deg = (counts − zero) · gain`. Refused if the counts are less than
/// [`MIN_SPAN_COUNTS`] apart or the angles equal.
pub fn fit_two_points(
    counts_a: f64,
    deg_a: f64,
    counts_b: f64,
    deg_b: f64,
) -> Result<JointFit, String> {
    let span = counts_b - counts_a;
    if span.is_nan() || span.abs() < MIN_SPAN_COUNTS {
        return Err(format!(
            "the pot moved only {:.1} counts between {deg_a}° and {deg_b}° (at least \
             {MIN_SPAN_COUNTS} needed): is it coupled to this joint?",
            span.abs()
        ));
    }
    if deg_a == deg_b || !(deg_a.is_finite() && deg_b.is_finite()) {
        return Err(format!("the two angles {deg_a}° and {deg_b}° must differ"));
    }
    let gain = (deg_b - deg_a) / span;
    Ok(JointFit {
        zero_counts: counts_a - deg_a / gain,
        gain_deg_per_count: gain,
    })
}

/// A fit rounded for the file: zero to 0.01 count, gain to 7 significant
/// digits (both far below the ADC's resolution).
pub fn rounded(f: JointFit) -> JointFit {
    let sig7 = |x: f64| {
        if x == 0.0 {
            return 0.0;
        }
        let scale = 10f64.powi(6 - x.abs().log10().floor() as i32);
        (x * scale).round() / scale
    };
    JointFit {
        zero_counts: (f.zero_counts * 100.0).round() / 100.0,
        gain_deg_per_count: sig7(f.gain_deg_per_count),
    }
}

/// What the operator typed at a joint's prompt.
#[derive(Debug, Clone, PartialEq)]
pub enum JointInput {
    /// Jog: direction (+1 / −1) and pulse length in board periods.
    Jog { sign: i8, periods: u64 },
    /// The joint's angle, degrees (checked).
    Angle(f64),
    /// `q`: abort.
    Quit,
}

/// Parses one line at a joint's prompt: `+`, `-`, `++`, `--`, `q`, or an
/// angle in degrees (optionally followed by `°` or `deg`) at least
/// [`MIN_SEPARATION_DEG`] from [`RING_DEG`]. The error names the input.
pub fn parse_joint_input(line: &str) -> Result<JointInput, String> {
    let t = line.trim();
    match t {
        "+" => {
            return Ok(JointInput::Jog {
                sign: 1,
                periods: SHORT_JOG_PERIODS,
            })
        }
        "-" => {
            return Ok(JointInput::Jog {
                sign: -1,
                periods: SHORT_JOG_PERIODS,
            })
        }
        "++" => {
            return Ok(JointInput::Jog {
                sign: 1,
                periods: LONG_JOG_PERIODS,
            })
        }
        "--" => {
            return Ok(JointInput::Jog {
                sign: -1,
                periods: LONG_JOG_PERIODS,
            })
        }
        "q" | "quit" => return Ok(JointInput::Quit),
        "" => {
            return Err(
                "empty line: type + or - (++ or --) to jog, or the joint's angle in degrees"
                    .to_string(),
            )
        }
        _ => {}
    }
    let number = t
        .strip_suffix("deg")
        .or_else(|| t.strip_suffix('°'))
        .unwrap_or(t)
        .trim();
    let deg: f64 = number.parse().map_err(|_| {
        format!(
            "{t:?} is not a number: type + or - (++ or --) to jog, or the joint's angle in degrees"
        )
    })?;
    if !deg.is_finite() || deg.abs() > 360.0 {
        return Err(format!(
            "{t:?}: not a joint angle (degrees within ±360 expected)"
        ));
    }
    let apart = (deg - RING_DEG).abs();
    if apart < MIN_SEPARATION_DEG {
        return Err(format!(
            "{t:?}: {deg}° is only {apart:.1}° from the closed ring's {RING_DEG}° (at least \
             {MIN_SEPARATION_DEG}° needed for a good gain): move the joint further and type its angle"
        ));
    }
    Ok(JointInput::Angle(deg))
}

/// The text of a configuration file to calibrate: `existing` (the file's
/// contents, if it exists) checked and completed with the shipped
/// `[calibration]` section if it has none; the shipped configuration
/// otherwise. `name` names the file in errors.
pub fn base_config_text(existing: Option<&str>, name: &str) -> Result<String, CalibrateError> {
    let text = match existing {
        None => format!(
            "{DEFAULT_CONFIG_TOML}\n{}",
            drivers::DEFAULT_CALIBRATION_TOML
        ),
        Some(t) => {
            Config::from_toml_str(t)
                .map_err(|e| CalibrateError::Config(format!("--config {name}: {e}")))?;
            let doc: toml_edit::DocumentMut = t
                .parse()
                .map_err(|e| CalibrateError::Config(format!("--config {name}: {e}")))?;
            if doc.contains_key("calibration") {
                t.to_string()
            } else {
                let sep = if t.ends_with('\n') { "\n" } else { "\n\n" };
                format!("{t}{sep}{}", drivers::DEFAULT_CALIBRATION_TOML)
            }
        }
    };
    Calibration::from_toml_str(&text)
        .map_err(|e| CalibrateError::Config(format!("--config {name}: {e}")))?;
    Ok(text)
}

/// `text` with `[calibration.pots]` `zero_counts` and `gain_deg_per_count`
/// replaced by `pots`; everything else (other keys, comments, layout) kept.
/// The result is checked to load as rdbd's configuration.
pub fn with_pots(text: &str, pots: &Pots) -> Result<String, String> {
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e| format!("{e}"))?;
    let table = doc
        .get_mut("calibration")
        .and_then(|c| c.get_mut("pots"))
        .and_then(|p| p.as_table_like_mut())
        .ok_or("no [calibration.pots] table")?;
    for (key, values) in [
        ("zero_counts", pots.zero_counts),
        ("gain_deg_per_count", pots.gain_deg_per_count),
    ] {
        let mut array: toml_edit::Array = values.iter().copied().collect();
        let item = table
            .get_mut(key)
            .ok_or_else(|| format!("no calibration.pots.{key}"))?;
        if let Some(old) = item.as_value() {
            // Keep a trailing comment on the line.
            *array.decor_mut() = old.decor().clone();
        }
        *item = toml_edit::Item::Value(toml_edit::Value::Array(array));
    }
    let out = doc.to_string();
    Config::from_toml_str(&out).map_err(|e| e.to_string())?;
    let back = Calibration::from_toml_str(&out).map_err(|e| e.to_string())?;
    if back.pots() != pots {
        return Err(format!(
            "the written pots read back as {:?}, not {pots:?}",
            back.pots()
        ));
    }
    Ok(out)
}

/// Writes `text` to `path` through a temporary file in the same directory and
/// a rename, so that a crash never leaves half a file.
pub fn write_atomically(path: &Path, text: &str) -> Result<(), String> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".rdbd-calibrate-tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            format!("writing {}: {e}", path.display())
        })
}

/// Settings of a session.
#[derive(Debug, Clone)]
pub struct Options {
    /// Samples averaged per reading.
    pub samples: usize,
    /// Jog duty, fraction of full scale (0, 1].
    pub jog_duty: f64,
    /// Board period (1 ms for a real board and rdb-sim).
    pub period: Duration,
    /// Motor supply current that ends a jog pulse early, A (a joint against
    /// its stop or the jig).
    pub jog_current_limit_a: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            samples: DEFAULT_SAMPLES,
            jog_duty: DEFAULT_JOG_DUTY,
            period: Duration::from_millis(1),
            jog_current_limit_a: 4.0,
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
}

enum Request {
    /// Collect the next `n` samples.
    Collect(usize, mpsc::Sender<Result<Vec<[u16; 3]>, String>>),
    /// A jog pulse on `joint`, then settle; the reply says why it ended early.
    Jog {
        joint: usize,
        duty: i16,
        periods: u64,
        reply: mpsc::Sender<Result<Option<String>, String>>,
    },
}

enum Active {
    Idle,
    Collect {
        want: usize,
        got: Vec<[u16; 3]>,
        reply: mpsc::Sender<Result<Vec<[u16; 3]>, String>>,
    },
    Jog {
        joint: usize,
        duty: i16,
        pulse_left: u64,
        settle_left: u64,
        early: Option<String>,
        reply: mpsc::Sender<Result<Option<String>, String>>,
    },
}

/// The board thread: 1 kHz, a COMMAND every cycle, serves one request at a
/// time; ends when the session drops its sender.
fn board_thread<B: Board>(
    board: &mut B,
    calibration: &Calibration,
    period: Duration,
    current_limit_a: f64,
    requests: mpsc::Receiver<Request>,
    truth: &Mutex<Option<[f64; 3]>>,
) {
    let adc_max = calibration.adc_max();
    let mut clock = MonotonicClock;
    let period_ns = period.as_nanos().max(1) as u64;
    let mut pacer = Pacer::new(period_ns, clock.now_ns());
    let mut active = Active::Idle;
    let mut since_sample: u64 = 0;
    let mut last_error = String::from("no SAMPLE yet");
    loop {
        let wake = pacer.wait(&mut clock);
        if wake.missed > 0 {
            board.skip_periods(wake.missed);
        }
        let elapsed = 1 + wake.missed;
        let sample: Option<RawSample> = match board.read() {
            Ok(s) => s,
            Err(e) => {
                last_error = e.to_string();
                None
            }
        };
        if sample.is_some() {
            since_sample = 0;
            if let Some(t) = board.sim_truth() {
                *truth.lock().unwrap_or_else(|e| e.into_inner()) = Some(t.theta);
            }
        } else {
            since_sample += elapsed;
        }
        if matches!(active, Active::Idle) {
            match requests.try_recv() {
                Ok(Request::Collect(n, reply)) => {
                    active = Active::Collect {
                        want: n,
                        got: Vec::with_capacity(n),
                        reply,
                    }
                }
                Ok(Request::Jog {
                    joint,
                    duty,
                    periods,
                    reply,
                }) => {
                    active = Active::Jog {
                        joint,
                        duty,
                        pulse_left: periods,
                        settle_left: SETTLE_PERIODS,
                        early: None,
                        reply,
                    }
                }
                Err(mpsc::TryRecvError::Empty) => {}
                Err(mpsc::TryRecvError::Disconnected) => break,
            }
        }
        let lost = since_sample >= LINK_LOST_PERIODS;
        let lost_msg = || format!("no SAMPLE for {since_sample} ms ({last_error})");
        let mut duty = [0i16; 3];
        active = match active {
            Active::Idle => Active::Idle,
            Active::Collect {
                want,
                mut got,
                reply,
            } => {
                if let Some(s) = sample {
                    got.push(s.pots);
                }
                if got.len() >= want {
                    let _ = reply.send(Ok(got));
                    Active::Idle
                } else if lost {
                    let _ = reply.send(Err(lost_msg()));
                    Active::Idle
                } else {
                    Active::Collect { want, got, reply }
                }
            }
            Active::Jog {
                joint,
                duty: d,
                mut pulse_left,
                mut settle_left,
                mut early,
                reply,
            } => {
                if let (Some(s), true) = (sample, pulse_left > 0) {
                    let c = s.pots[joint];
                    let (motor_a, _) = calibration.currents(s.motor_shunt, s.magnet_shunt);
                    if c == 0 || c >= adc_max {
                        early = Some(format!("the pot reached the ADC rail ({c} counts)"));
                        pulse_left = 0;
                    } else if motor_a > current_limit_a {
                        early = Some(format!(
                            "motor current {motor_a:.2} A above {current_limit_a} A (a stop or the jig?)"
                        ));
                        pulse_left = 0;
                    }
                }
                if lost {
                    let _ = reply.send(Err(lost_msg()));
                    Active::Idle
                } else if pulse_left > 0 {
                    duty[joint] = d;
                    pulse_left = pulse_left.saturating_sub(elapsed);
                    Active::Jog {
                        joint,
                        duty: d,
                        pulse_left,
                        settle_left,
                        early,
                        reply,
                    }
                } else if settle_left > elapsed {
                    settle_left -= elapsed;
                    Active::Jog {
                        joint,
                        duty: d,
                        pulse_left,
                        settle_left,
                        early,
                        reply,
                    }
                } else {
                    let _ = reply.send(Ok(early));
                    Active::Idle
                }
            }
        };
        let _ = board.write(&RawCommand {
            duty,
            magnets: Magnets::NONE,
        });
    }
    let _ = board.write(&RawCommand {
        duty: [0; 3],
        magnets: Magnets::NONE,
    });
}

/// The operator's side: prompts on `out`, answers from `input`, readings and
/// jogs through the board thread.
struct Operator<'a, R, W> {
    input: R,
    out: W,
    requests: mpsc::Sender<Request>,
    calibration: &'a Calibration,
    /// The simulator's true joint angles (rad), if the board is simulated.
    truth: &'a Mutex<Option<[f64; 3]>>,
}

impl<R: BufRead, W: Write> Operator<'_, R, W> {
    fn say(&mut self, text: impl fmt::Display) -> Result<(), CalibrateError> {
        writeln!(self.out, "{text}")
            .and_then(|()| self.out.flush())
            .map_err(|e| CalibrateError::Terminal(format!("stdout: {e}")))
    }

    fn line(&mut self, waiting_for: &str) -> Result<String, CalibrateError> {
        let mut s = String::new();
        match self.input.read_line(&mut s) {
            Ok(0) => Err(CalibrateError::InputClosed {
                waiting_for: waiting_for.to_string(),
            }),
            Ok(_) => Ok(s),
            Err(e) => Err(CalibrateError::Terminal(format!("stdin: {e}"))),
        }
    }

    fn collect(&mut self, n: usize) -> Result<Reading, CalibrateError> {
        let (tx, rx) = mpsc::channel();
        self.requests
            .send(Request::Collect(n, tx))
            .map_err(|_| CalibrateError::LinkLost("the board thread ended".into()))?;
        let samples = rx
            .recv()
            .map_err(|_| CalibrateError::LinkLost("the board thread ended".into()))?
            .map_err(CalibrateError::LinkLost)?;
        Ok(reading(&samples))
    }

    fn jog(
        &mut self,
        joint: usize,
        duty: i16,
        periods: u64,
    ) -> Result<Option<String>, CalibrateError> {
        let (tx, rx) = mpsc::channel();
        self.requests
            .send(Request::Jog {
                joint,
                duty,
                periods,
                reply: tx,
            })
            .map_err(|_| CalibrateError::LinkLost("the board thread ended".into()))?;
        rx.recv()
            .map_err(|_| CalibrateError::LinkLost("the board thread ended".into()))?
            .map_err(CalibrateError::LinkLost)
    }

    /// "now 121.3° with the current calibration" (+ the simulator's truth).
    fn describe(&self, j: usize, counts: f64) -> String {
        let p = self.calibration.pots();
        let deg = (counts - p.zero_counts[j]) * p.gain_deg_per_count[j];
        let mut s = format!("{deg:.1}° with the current calibration");
        if let Some(t) = *self.truth.lock().unwrap_or_else(|e| e.into_inner()) {
            s.push_str(&format!(", simulator truth {:.2}°", t[j].to_degrees()));
        }
        s
    }
}

/// Runs a calibration session over `board`: prompts on `out`, reads the
/// operator's answers from `input`, and returns the fit (nothing is written
/// here: see [`with_pots`]). `calibration` is the current one (its pots are
/// shown as "old", its shunts give the motor current during jogs).
pub fn run_session<B: Board + Send>(
    board: B,
    calibration: &Calibration,
    input: impl BufRead,
    out: impl Write,
    opts: &Options,
) -> Result<Outcome, CalibrateError> {
    let mut board = board;
    let adc_max = board.hello().map_or(calibration.adc_max(), |h| {
        ((1u32 << h.adc_bits.min(16)) - 1) as u16
    });
    let full_scale = board
        .hello()
        .map_or(drivers::protocol::PWM_FULL_SCALE, |h| {
            h.pwm_full_scale as i16
        });
    let jog_duty = (opts.jog_duty.clamp(0.0, 1.0) * f64::from(full_scale)).round() as i16;
    let truth = Mutex::new(None);
    let (tx, rx) = mpsc::channel();
    std::thread::scope(|scope| {
        let period = opts.period;
        let limit = opts.jog_current_limit_a;
        let truth = &truth;
        scope.spawn(move || board_thread(&mut board, calibration, period, limit, rx, truth));
        let mut op = Operator {
            input,
            out,
            requests: tx,
            calibration,
            truth,
        };
        session(&mut op, adc_max, jog_duty, opts)
        // Dropping `op` (its sender) ends the board thread.
    })
}

fn session<R: BufRead, W: Write>(
    op: &mut Operator<'_, R, W>,
    adc_max: u16,
    jog_duty: i16,
    opts: &Options,
) -> Result<Outcome, CalibrateError> {
    let old = *op.calibration.pots();
    let n = opts.samples;
    op.say(format!(
        "Step 1 of 4: put the robot in the closed ring (all joints at {RING_DEG}°), hold it still, and press Enter."
    ))?;
    let ring = loop {
        op.line("Enter (closed ring)")?;
        op.say(format!("reading {n} samples ..."))?;
        let r = op.collect(n)?;
        for j in 0..3 {
            op.say(format!(
                "  joint {}: {:.2} counts, noise {:.2} counts (std dev); reads {}",
                j + 1,
                r.mean[j],
                r.std_dev[j],
                op.describe(j, r.mean[j])
            ))?;
        }
        let problems: Vec<String> = (0..3)
            .filter_map(|j| check_reading(&r, j, adc_max, MAX_NOISE_COUNTS).err())
            .collect();
        if problems.is_empty() {
            break r;
        }
        for p in problems {
            op.say(format!("refused: {p}"))?;
        }
        op.say("Fix it, put the robot in the closed ring and press Enter to read again.")?;
    };
    let mut second = [(0.0, 0.0); 3];
    let mut fits = [JointFit {
        zero_counts: 0.0,
        gain_deg_per_count: 0.0,
    }; 3];
    let mut warnings = Vec::new();
    let pct = opts.jog_duty * 100.0;
    for j in 0..3 {
        let name = j + 1;
        op.say(format!(
            "Step {} of 4: move joint {name} to a second known angle, at least {MIN_SEPARATION_DEG}° from {RING_DEG}° (e.g. against a jig).",
            j + 2
        ))?;
        op.say(format!(
            "  Type + or - to jog it with its motor ({pct:.0} % duty for {SHORT_JOG_PERIODS} ms; ++ or -- for {LONG_JOG_PERIODS} ms), or move it by hand; then type its angle in degrees (q aborts)."
        ))?;
        // Counts moved by jogs, signed by the duty: (Σ sign·Δcounts) per sign.
        let mut jog_moves: Vec<(i8, f64)> = Vec::new();
        let mut last = ring.mean[j];
        let (counts, deg) = loop {
            op.say(format!("joint {name}>"))?;
            let line = op.line(&format!("joint {name}'s jog or angle"))?;
            match parse_joint_input(&line) {
                Err(e) => op.say(format!("  error: {e}"))?,
                Ok(JointInput::Quit) => return Err(CalibrateError::Aborted),
                Ok(JointInput::Jog { sign, periods }) => {
                    let early = op.jog(j, i16::from(sign) * jog_duty, periods)?;
                    let r = op.collect(50.min(n))?;
                    let c = r.mean[j];
                    jog_moves.push((sign, c - last));
                    op.say(format!(
                        "  jogged joint {name} {} for {periods} ms: {last:.1} -> {c:.1} counts, now {}{}",
                        if sign > 0 { "+" } else { "-" },
                        op.describe(j, c),
                        early.map_or(String::new(), |e| format!(" (pulse ended early: {e})"))
                    ))?;
                    last = c;
                }
                Ok(JointInput::Angle(deg)) => {
                    op.say(format!("reading {n} samples ..."))?;
                    let r = op.collect(n)?;
                    op.say(format!(
                        "  joint {name} at {deg}°: {:.2} counts, noise {:.2} counts (std dev)",
                        r.mean[j], r.std_dev[j]
                    ))?;
                    if let Err(e) = check_reading(&r, j, adc_max, MAX_NOISE_COUNTS) {
                        op.say(format!("  refused: {e}; move it and type the angle again"))?;
                        continue;
                    }
                    match fit_two_points(ring.mean[j], RING_DEG, r.mean[j], deg) {
                        Ok(f) => {
                            fits[j] = rounded(f);
                            break (r.mean[j], deg);
                        }
                        Err(e) => op.say(format!("  refused: joint {name}: {e}"))?,
                    }
                }
            }
        };
        second[j] = (counts, deg);
        let g = fits[j].gain_deg_per_count;
        // Motor sign: a jog with positive duty must increase θ.
        let moved: Vec<f64> = jog_moves
            .iter()
            .filter(|(_, dc)| dc.abs() >= 3.0)
            .map(|(s, dc)| f64::from(*s) * dc * g)
            .collect();
        if !moved.is_empty() && moved.iter().all(|&m| m < 0.0) {
            let w = format!(
                "joint {name}: positive duty DECREASED the angle: the motor is wired against the \
                 convention (positive duty must increase θ); swap its leads before running rdbd, \
                 or the P control runs away"
            );
            op.say(format!("  WARNING: {w}"))?;
            warnings.push(w);
        }
        op.say(format!(
            "  joint {name}: zero_counts {:.2}, gain_deg_per_count {:.7}",
            fits[j].zero_counts, g
        ))?;
    }
    let new = Pots {
        zero_counts: fits.map(|f| f.zero_counts),
        gain_deg_per_count: fits.map(|f| f.gain_deg_per_count),
    };
    op.say("Result ([calibration.pots]):")?;
    op.say(
        "  joint   zero_counts old -> new      gain_deg_per_count old -> new   pot range at new",
    )?;
    for j in 0..3 {
        let lo = (0.0 - new.zero_counts[j]) * new.gain_deg_per_count[j];
        let hi = (f64::from(adc_max) - new.zero_counts[j]) * new.gain_deg_per_count[j];
        op.say(format!(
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
    Ok(Outcome {
        old,
        new,
        ring_counts: ring.mean,
        second,
        warnings,
    })
}

/// Guided two-point calibration of the joint pots, written into a config file.
///
/// Holds the robot at the closed ring (all joints at 120°), then each joint
/// at one more known angle (jogged with its motor or moved by hand), fits
/// each pot's zero_counts and gain_deg_per_count and writes them into the
/// [calibration.pots] section of --config FILE, keeping everything else in
/// the file (the shipped configuration if FILE does not exist). One answer
/// per line on stdin, so a script can drive it.
#[derive(clap::Args, Debug, Clone)]
#[command(verbatim_doc_comment)]
pub struct CalibrateArgs {
    /// Serial port of the I/O board (or the pty printed by `rdb-sim --pty`).
    #[arg(
        long,
        value_name = "PATH",
        conflicts_with = "loopback",
        required_unless_present = "loopback"
    )]
    pub port: Option<String>,
    /// Calibrate the simulated robot inside rdbd (a rehearsal: it shows the simulator's true angles).
    #[arg(long)]
    pub loopback: bool,
    /// Configuration file to write the calibration into (created from the shipped one if missing).
    #[arg(long, value_name = "FILE")]
    pub config: std::path::PathBuf,
    /// Samples averaged per reading (1 kHz: 500 is 0.5 s).
    #[arg(long, value_name = "N", default_value_t = DEFAULT_SAMPLES as u32, value_parser = clap::value_parser!(u32).range(10..=60_000))]
    pub samples: u32,
    /// Jog duty, percent of full scale.
    #[arg(long, default_value_t = 20.0, value_name = "PERCENT")]
    pub jog_duty: f64,
}

/// Runs `rdbd calibrate` on the process's stdin/stdout.
pub fn run_cli(args: &CalibrateArgs) -> Result<(), String> {
    if !(args.jog_duty > 0.0 && args.jog_duty <= 60.0) {
        return Err(format!(
            "--jog-duty {}: must be within (0, 60] percent",
            args.jog_duty
        ));
    }
    let name = args.config.display().to_string();
    let existing = match std::fs::read_to_string(&args.config) {
        Ok(t) => Some(t),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(format!("--config {name}: {e}")),
    };
    let base = base_config_text(existing.as_deref(), &name).map_err(|e| e.to_string())?;
    let calibration =
        Calibration::from_toml_str(&base).map_err(|e| format!("--config {name}: {e}"))?;
    let config = Config::from_toml_str(&base).map_err(|e| format!("--config {name}: {e}"))?;
    let opts = Options {
        samples: args.samples as usize,
        jog_duty: args.jog_duty / 100.0,
        period: Duration::from_millis(1),
        jog_current_limit_a: config.safety.motor_current_limit_a,
    };
    let stdin = std::io::stdin().lock();
    let stdout = std::io::stdout().lock();
    let (outcome, board_name) = match &args.port {
        Some(port) => {
            let board = drivers::SerialBoard::open(drivers::SerialConfig::new(port.clone()))
                .map_err(|e| format!("--port {port}: {e}"))?;
            println!(
                "rdbd calibrate: board on {port}, {}; writing {name} ({})",
                board.hello().map_or("no HELLO".to_string(), |h| format!(
                    "board id {:#010x}, {}-bit ADC",
                    h.board_id, h.adc_bits
                )),
                if existing.is_some() {
                    "exists: its other settings are kept"
                } else {
                    "new: from the shipped configuration"
                }
            );
            (
                run_session(board, &calibration, stdin, stdout, &opts),
                format!("--port {port}"),
            )
        }
        None => {
            // The simulated hardware has the shipped calibration (as rdb-sim):
            // the file's values are what is measured.
            let sim = drivers::SimRobot::new(
                drivers::SimParams::default(),
                &model::Robot::default_rdb(),
                Calibration::default(),
                1,
            );
            let board = drivers::SimBoard::new(sim).map_err(|e| format!("simulated board: {e}"))?;
            println!(
                "rdbd calibrate: simulated robot (--loopback); writing {name} ({})",
                if existing.is_some() {
                    "exists: its other settings are kept"
                } else {
                    "new: from the shipped configuration"
                }
            );
            (
                run_session(board, &calibration, stdin, stdout, &opts),
                "--loopback".to_string(),
            )
        }
    };
    let outcome = outcome.map_err(|e| e.to_string())?;
    let text = with_pots(&base, &outcome.new).map_err(|e| format!("--config {name}: {e}"))?;
    write_atomically(&args.config, &text)?;
    println!("wrote [calibration.pots] into {name}; check it with: rdbd --config {name} {board_name} --dry-run");
    for w in &outcome.warnings {
        eprintln!("rdbd calibrate: warning: {w}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivers::{BoardError, LinkHealth, SimTruth};
    use std::io::{BufReader, Read};
    use std::sync::Arc;

    #[test]
    fn fit_recovers_a_line_and_its_sign() {
        for (zero, gain) in [(1700.0, 0.1), (3000.0, -0.08), (-50.0, 0.9)] {
            let counts = |deg: f64| zero + deg / gain;
            let f = fit_two_points(counts(120.0), 120.0, counts(37.5), 37.5).unwrap();
            assert!((f.zero_counts - zero).abs() < 1e-9, "{f:?}");
            assert!((f.gain_deg_per_count - gain).abs() < 1e-12, "{f:?}");
        }
    }

    #[test]
    fn fit_refuses_a_pot_that_did_not_move() {
        let e = fit_two_points(2900.0, 120.0, 2903.0, 140.0).unwrap_err();
        assert!(e.contains("only 3.0 counts"), "{e}");
        assert!(fit_two_points(2900.0, 120.0, 3100.0, 120.0).is_err());
    }

    #[test]
    fn rounding_keeps_seven_digits() {
        let r = rounded(JointFit {
            zero_counts: 1699.98765,
            gain_deg_per_count: -0.100_012_345_6,
        });
        assert_eq!(r.zero_counts, 1699.99);
        assert_eq!(r.gain_deg_per_count, -0.100_012_3);
    }

    #[test]
    fn reading_statistics_and_checks() {
        let r = reading(&[[10, 4095, 500], [12, 4000, 500], [14, 4001, 500]]);
        assert_eq!(r.n, 3);
        assert!((r.mean[0] - 12.0).abs() < 1e-12);
        assert!((r.std_dev[0] - (8.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!((r.min[1], r.max[1]), (4000, 4095));
        assert!(check_reading(&r, 0, 4095, 8.0).is_ok());
        let rail = check_reading(&r, 1, 4095, 100.0).unwrap_err();
        assert!(rail.contains("joint 2") && rail.contains("rail"), "{rail}");
        let noisy = check_reading(&r, 1, 4096 * 2, 8.0).unwrap_err();
        assert!(noisy.contains("noise"), "{noisy}");
        assert_eq!(r.std_dev[2], 0.0);
        let zero = check_reading(&reading(&[[0, 1, 1]]), 0, 4095, 8.0).unwrap_err();
        assert!(zero.contains("reads 0"), "{zero}");
    }

    #[test]
    fn joint_input_parses_jogs_and_angles_and_names_bad_input() {
        let jog = |sign, periods| Ok(JointInput::Jog { sign, periods });
        assert_eq!(parse_joint_input("+\n"), jog(1, SHORT_JOG_PERIODS));
        assert_eq!(parse_joint_input(" - "), jog(-1, SHORT_JOG_PERIODS));
        assert_eq!(parse_joint_input("++"), jog(1, LONG_JOG_PERIODS));
        assert_eq!(parse_joint_input("--"), jog(-1, LONG_JOG_PERIODS));
        assert_eq!(parse_joint_input("q"), Ok(JointInput::Quit));
        assert_eq!(parse_joint_input("135.5"), Ok(JointInput::Angle(135.5)));
        assert_eq!(parse_joint_input("90°"), Ok(JointInput::Angle(90.0)));
        assert_eq!(parse_joint_input("-30 deg"), Ok(JointInput::Angle(-30.0)));
        let e = parse_joint_input("abc").unwrap_err();
        assert!(e.contains("\"abc\" is not a number"), "{e}");
        let e = parse_joint_input("121").unwrap_err();
        assert!(e.contains("\"121\"") && e.contains("only 1.0°"), "{e}");
        let e = parse_joint_input("+++").unwrap_err();
        assert!(e.contains("\"+++\""), "{e}");
        assert!(parse_joint_input("1e9").unwrap_err().contains("±360"));
        assert!(parse_joint_input("NaN").is_err());
        assert!(parse_joint_input("").unwrap_err().contains("empty line"));
    }

    const EDITED: &str = "# my rig\n\n[calibration.pots]\n# zero per joint\nzero_counts = [1.0, 2.0, 3.0] # keep me\ngain_deg_per_count = [0.1, 0.1, 0.1]\n";

    fn pots(z: [f64; 3], g: [f64; 3]) -> Pots {
        Pots {
            zero_counts: z,
            gain_deg_per_count: g,
        }
    }

    #[test]
    fn writing_the_pots_keeps_the_rest_of_the_file() {
        let base = base_config_text(None, "new.toml").unwrap();
        let text = base
            .replace(
                "# Proportional gain per joint",
                "# Proportional gain per joint (mine)",
            )
            .replace(
                "kp_per_deg = [0.1, 0.1, 0.1]",
                "kp_per_deg = [0.2, 0.1, 0.1]",
            )
            .replace(
                "zero_counts = [1700.0, 1700.0, 1700.0]",
                "zero_counts = [1700.0, 1700.0, 1700.0] # old",
            );
        let p = pots([1699.5, 2010.25, 3000.0], [0.1000123, -0.08, 0.0995]);
        let out = with_pots(&text, &p).unwrap();
        assert!(
            out.contains("zero_counts = [1699.5, 2010.25, 3000.0] # old"),
            "{out}"
        );
        assert!(
            out.contains("gain_deg_per_count = [0.1000123, -0.08, 0.0995]"),
            "{out}"
        );
        // Everything but the two lines is unchanged.
        let changed: Vec<_> = text
            .lines()
            .zip(out.lines())
            .filter(|(a, b)| a != b)
            .collect();
        assert_eq!(changed.len(), 2, "{changed:?}");
        assert_eq!(text.lines().count(), out.lines().count());
        assert_eq!(Calibration::from_toml_str(&out).unwrap().pots(), &p);
        assert_eq!(
            Config::from_toml_str(&out).unwrap().control.kp_per_deg[0],
            0.2
        );
    }

    #[test]
    fn base_config_completes_or_refuses_existing_files() {
        let shipped = base_config_text(None, "x").unwrap();
        assert!(Config::from_toml_str(&shipped).is_ok());
        let daemon_only = DEFAULT_CONFIG_TOML;
        let t = base_config_text(Some(daemon_only), "mine.toml").unwrap();
        assert!(t.starts_with(daemon_only));
        assert_eq!(
            Calibration::from_toml_str(&t).unwrap(),
            Calibration::default()
        );
        let e = base_config_text(Some("[control]\nkp = 1\n"), "bad.toml").unwrap_err();
        assert!(e.to_string().contains("--config bad.toml"), "{e}");
        let e = base_config_text(
            Some(&format!("{DEFAULT_CONFIG_TOML}\n{EDITED}")),
            "half.toml",
        )
        .unwrap_err();
        assert!(e.to_string().contains("half.toml"), "{e}");
    }

    /// A joint per axis: θ moves at `rate` deg per period (0.03: a 1 s jog is 30°) while its duty is
    /// non-zero (in the motor's direction), pots = zero + θ/gain + noise.
    struct FakeBoard {
        theta: Arc<Mutex<[f64; 3]>>,
        zero: [f64; 3],
        gain: [f64; 3],
        motor_sign: [f64; 3],
        rate: f64,
        duty: [i16; 3],
        seq: u32,
        silent: bool,
    }

    impl FakeBoard {
        fn new(theta: &Arc<Mutex<[f64; 3]>>, zero: [f64; 3], gain: [f64; 3]) -> FakeBoard {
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
                th[j] += f64::from(self.duty[j].signum())
                    * self.motor_sign[j]
                    * self.rate
                    * periods as f64;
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
        fn sim_truth(&self) -> Option<SimTruth> {
            Some(SimTruth {
                theta: self.theta.lock().unwrap().map(f64::to_radians),
                ..SimTruth::default()
            })
        }
        fn skip_periods(&mut self, periods: u64) {
            self.advance(periods);
        }
    }

    /// One line per `read()`; `None` lines are the true angle of a joint,
    /// taken when the session asks for the line.
    struct Script {
        lines: std::collections::VecDeque<(Option<String>, usize)>,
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

    fn script(theta: &Arc<Mutex<[f64; 3]>>, lines: &[&str]) -> BufReader<Script> {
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

    fn fast() -> Options {
        Options {
            samples: 200,
            period: Duration::from_micros(100),
            ..Options::default()
        }
    }

    fn run(
        board: FakeBoard,
        input: BufReader<Script>,
    ) -> (Result<Outcome, CalibrateError>, String) {
        let mut out = Vec::new();
        let r = run_session(board, &Calibration::default(), input, &mut out, &fast());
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
        assert_eq!(r, Err(CalibrateError::Aborted));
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
