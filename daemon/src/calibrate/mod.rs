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
//! One concern per file:
//! - this file: the CLI entry [`run_cli`], its arguments and its error;
//! - `fit`: reading statistics, their checks and the two-point fit (pure);
//! - `input`: parsing what the operator types at a joint's prompt (pure);
//! - `config_file`: the file's text, the `[calibration.pots]` edit, the write;
//! - `calibrator`: the decide phase of the 1 kHz loop (`run::run_loop`, the
//!   same loop as a run, with its pacing, safety and published State) that
//!   keeps the link alive and serves the session's readings and jogs;
//! - `session`: the dialogue, over any open board ([`run_session`]).
//!
//! While it runs, the loop publishes its State like a run (mode
//! Calibrating), so rdb-mon, rdb-log and rdb-bridge show a calibration live.

mod calibrator;
mod config_file;
#[cfg(test)]
mod fakes;
mod fit;
mod input;
mod session;

pub use calibrator::{link, Calibrator, EarlyStop, Limits, LinkLost, LoopLink};
pub use config_file::{
    base_config_text, with_pots, write_atomically, ConfigFile, ConfigFileError, ConfigTextError,
};
pub use fit::{
    check_reading, fit_two_points, reading, rounded, FitError, JointFit, Reading, ReadingError,
    Sums, MAX_NOISE_COUNTS, MIN_SPAN_COUNTS,
};
pub use input::{
    parse_joint_input, InputError, JointInput, LONG_JOG_PERIODS, MIN_SEPARATION_DEG,
    SHORT_JOG_PERIODS,
};
pub use session::{run_session, LoopEnd, Options, Outcome, DEFAULT_JOG_DUTY, DEFAULT_SAMPLES};

use crate::bus::NullBus;
use crate::live::{LiveError, LiveOptions};
use crate::run::requests::{NoOperator, StopSignal};
use crate::run::{run_loop, LoopParams, Strategy};
use crate::setup::{BoardSource, OpenBoard, SetupError};
use crate::stats::RunStats;
use crate::timing::MonotonicClock;
use drivers::Calibration;
use ipc::RunInfoKey;
use std::sync::Arc;
use std::time::Duration;

/// A calibration's name in its RunStart (rdb-log's file name, rdb-mon).
pub const RUN_NAME: &str = "calibrate";

/// SCHED_FIFO priority of a calibration's loop (rdbd's default).
const LIVE_PRIORITY: u8 = 80;

/// The closed ring: every joint at this angle (the robot description's
/// θ_nom), the first calibration point.
pub const RING_DEG: f64 = 120.0;

/// Why the calibration failed; each message says what was wrong. Nothing is
/// written unless the calibration succeeds.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// `--jog-duty` is outside (0, 60] percent.
    #[error("--jog-duty {0}: must be within (0, 60] percent")]
    JogDuty(f64),
    /// The configuration file cannot be read, is not valid, or cannot be
    /// written.
    #[error(transparent)]
    ConfigFile(#[from] ConfigFileError),
    /// The board could not be opened or did not handshake.
    #[error(transparent)]
    Board(#[from] SetupError),
    /// Stdin ended before the session finished.
    #[error(
        "stdin closed while waiting for {waiting_for}: calibration not finished, nothing written"
    )]
    InputClosed {
        /// What the session was waiting for.
        waiting_for: String,
    },
    /// The operator typed `q`.
    #[error("aborted (q): nothing written")]
    Aborted,
    /// Reading stdin or writing stdout failed.
    #[error("terminal: {stream}: {source}")]
    Terminal {
        /// "stdin" or "stdout".
        stream: &'static str,
        source: std::io::Error,
    },
    /// The board stopped sending SAMPLEs during the session.
    #[error("board link lost: {0}")]
    LinkLost(#[from] LinkLost),
    /// Ctrl-C, SIGTERM or rdb-mon's stop ended the loop.
    #[error("stopped by the operator (Ctrl-C, SIGTERM or rdb-mon): calibration not finished, nothing written")]
    Stopped,
    /// The loop faulted (an e-stop, overruns, a stall, the link).
    #[error("the loop faulted: {0}: calibration not finished, nothing written")]
    Fault(&'static str),
    /// The loop could not start (shared memory, its thread).
    #[error(transparent)]
    Live(#[from] LiveError),
    /// The loop's thread panicked.
    #[error("the calibration's loop panicked: nothing written")]
    LoopPanicked,
    /// The bus thread panicked: the calibration finished and was written
    /// (the loop ran on), but rdb-mon and rdb-log saw nothing after the
    /// panic. rdbd exits 5, as after a run.
    #[error("the bus thread panicked: {0} (the calibration was written; readers saw nothing after the panic)")]
    BusPanicked(String),
}

impl CalibrateError {
    /// rdbd's exit status for this error: 5 for a panicked bus thread (as
    /// a run's), 2 for everything else.
    pub fn exit_status(&self) -> u8 {
        match self {
            CalibrateError::BusPanicked(_) => 5,
            _ => 2,
        }
    }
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

/// Runs the loop over `board` on the calling thread with an ordinary
/// policy, no shared memory and no operator (tests, and a session's
/// rehearsal without readers).
pub fn run_plain(
    mut board: OpenBoard,
    mut calibrator: Calibrator,
    params: LoopParams,
) -> Result<LoopEnd, CalibrateError> {
    let mut stats = RunStats::new(params.period_ns);
    run_loop(
        &mut board.plant(),
        &mut MonotonicClock,
        &mut NullBus,
        &mut NoOperator,
        &mut calibrator,
        &params,
        &mut stats,
    );
    Ok(LoopEnd {
        fault: calibrator.fault(),
        stopped: calibrator.stopped(),
        bus_panicked: None,
    })
}

/// Runs `rdbd calibrate` on the process's stdin/stdout. The loop runs as a
/// live run does (real-time thread, shared memory under the prefix of
/// `RDB_IPC_PREFIX`, `stop` from Ctrl-C and SIGTERM).
pub fn run_cli(args: &CalibrateArgs, stop: Arc<StopSignal>) -> Result<(), CalibrateError> {
    if !(args.jog_duty > 0.0 && args.jog_duty <= 60.0) {
        return Err(CalibrateError::JogDuty(args.jog_duty));
    }
    // The file is checked before the board is opened: a bad file touches nothing.
    let file = ConfigFile::load(&args.config)?;
    let run_id = crate::live::new_run_id();
    let opts = Options {
        samples: args.samples as usize,
        jog_duty: args.jog_duty / 100.0,
        period: Duration::from_millis(1),
        config: file.config.clone(),
        run_id,
    };
    let cpus = crate::rt::cpu_count();
    let live = LiveOptions {
        priority: LIVE_PRIORITY,
        cpu: cpus - 1,
        require_rt: false,
        ipc: Some(ipc::ServicePrefix::from_env().map_err(LiveError::from)?),
    };
    let (source, board_flag) = match &args.port {
        Some(port) => (
            BoardSource::Serial { port: port.clone() },
            format!("--port {port}"),
        ),
        None => (
            BoardSource::Loopback {
                sim_config: None,
                seed: 1,
            },
            "--loopback".to_string(),
        ),
    };
    // The simulated hardware has the shipped calibration (as rdb-sim): the
    // file's values are what is measured.
    // The board must announce what the file's configuration expects.
    let expected = crate::setup::expected_board(&file.config, &file.calibration);
    let board = crate::setup::open_board_expecting(
        &source,
        &model::Robot::default_rdb(),
        &Calibration::default(),
        &expected,
    )?;
    println!("{}", banner(&source, &board, &file));
    let mut documents = vec![
        (RunInfoKey::Config, file.text.clone()),
        (
            RunInfoKey::Robot,
            model::Robot::default_rdb().to_toml_string(),
        ),
        (RunInfoKey::Version, crate::live::VERSION.to_string()),
        (RunInfoKey::Board, source.describe()),
    ];
    if let Some(sim) = source.simulator_text()? {
        documents.push((RunInfoKey::Simulator, sim));
    }
    let run = move |board, calibrator, params| {
        let outcome = crate::live::run_live_strategy(
            RUN_NAME, documents, params, calibrator, board, live, stop,
        )?;
        Ok(LoopEnd {
            fault: outcome.fault,
            stopped: outcome.stopped,
            bus_panicked: outcome.bus.and_then(|b| b.panicked),
        })
    };
    let stdin = std::io::BufReader::new(std::io::stdin());
    let stdout = std::io::stdout().lock();
    let outcome = run_session(board, &file.calibration, stdin, stdout, &opts, run)?;
    file.write_pots(&outcome.new)?;
    let name = &file.name;
    println!("wrote [calibration.pots] into {name}; check it with: rdbd --config {name} {board_flag} --dry-run");
    for w in &outcome.warnings {
        eprintln!("rdbd calibrate: warning: {w}");
    }
    // A panicked bus thread is not the calibration's failure (the loop ran
    // on, the file is written), but it is never silent.
    match outcome.bus_panicked {
        Some(message) => Err(CalibrateError::BusPanicked(message)),
        None => Ok(()),
    }
}

/// The first line: which board, which file, and whether the file is new.
fn banner(source: &BoardSource, board: &OpenBoard, file: &ConfigFile) -> String {
    let name = &file.name;
    let keeping = if file.existed {
        "exists: its other settings are kept"
    } else {
        "new: from the shipped configuration"
    };
    match source {
        BoardSource::Serial { port } => format!(
            "rdbd calibrate: board on {port}, {}; writing {name} ({keeping})",
            board.hello().map_or("no HELLO".to_string(), |h| format!(
                "board id {:#010x}, {}-bit ADC",
                h.board_id, h.adc_bits
            )),
        ),
        BoardSource::Loopback { .. } => {
            format!("rdbd calibrate: simulated robot (--loopback); writing {name} ({keeping})")
        }
    }
}
