//! A run's inputs, loaded and checked before anything moves: the robot
//! description, the configuration (with the board's calibration), the
//! trajectory, and the board. `rdbd`, `rdbd calibrate` and the tests open
//! boards through the one [`open_board_expecting`] (or [`open_board`], its
//! form for the shipped configuration).

use crate::config::{Config, ConfigError, DEFAULT_CONFIG_TOML};
use drivers::{Board, BoardError, Calibration, CalibrationError, Plant, SerialBoard, SerialConfig};
use drivers::{ExpectedBoard, LinkHealth, SimulatedBoard};
use model::{Objective, Robot, RobotError, Trajectory};
use std::path::{Path, PathBuf};

/// Why a run's inputs could not be loaded. Each names the flag and file.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// A file could not be read.
    #[error("{flag} {}: {source}", path.display())]
    Read {
        flag: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    /// The robot description is not valid.
    #[error("--robot {}: {source}", path.display())]
    Robot { path: PathBuf, source: RobotError },
    /// The configuration is not valid.
    #[error("--config {name}: {source}")]
    Config { name: String, source: ConfigError },
    /// The configuration's `[calibration]` section is not valid.
    #[error("--config {name}: {source}")]
    Calibration {
        name: String,
        source: CalibrationError,
    },
    /// The trajectory cannot be loaded or generated.
    #[error("--traj {name}: {source}")]
    Trajectory {
        name: String,
        source: traj::CatalogueError,
    },
    /// The trajectory does not fit the robot (limits, Δθ_allow, joint speed).
    #[error("--traj {name}: {problem}")]
    Path {
        name: String,
        problem: model::PathProblem,
    },
    /// The simulator's parameters are not valid.
    #[error("--sim-config {}: {source}", path.display())]
    SimParams {
        path: PathBuf,
        source: sim::SimError,
    },
    /// The board could not be opened or did not handshake.
    #[error("{what}: {source}")]
    Board { what: String, source: BoardError },
    /// `--out-dir` (or `rdbd experiment --out`: `flag`) cannot take the run's files.
    #[error("{flag} {}: {problem}", path.display())]
    OutDir {
        flag: &'static str,
        path: PathBuf,
        problem: String,
    },
}

/// A configuration, robot description or simulator file: a regular file
/// within [`files::CONFIG`] (not a FIFO, not /dev/zero).
fn read(flag: &'static str, path: &Path) -> Result<String, SetupError> {
    files::read_to_string(path, files::CONFIG).map_err(|source| SetupError::Read {
        flag,
        path: path.to_owned(),
        source,
    })
}

/// The simulator's parameters from a `--sim-config` file (TOML, the format
/// of drivers/sim/config/sim.toml), or the shipped ones without one.
pub fn load_sim_params(file: Option<&Path>) -> Result<sim::SimParams, SetupError> {
    let Some(file) = file else {
        return Ok(sim::SimParams::default());
    };
    sim::SimParams::from_toml_str(&read("--sim-config", file)?).map_err(|source| {
        SetupError::SimParams {
            path: file.to_owned(),
            source,
        }
    })
}

/// Checks `--out-dir` before a run: created if missing, then written once
/// (an empty probe file, removed again), so a directory the report cannot go
/// into is refused before the board is opened, not after the run.
pub fn check_out_dir(dir: &Path) -> Result<(), SetupError> {
    check_dir_of("--out-dir", dir)
}

/// [`check_out_dir`] for the directory of another flag (`--out`), named in
/// the error.
pub fn check_dir_of(flag: &'static str, dir: &Path) -> Result<(), SetupError> {
    let bad = |problem: String| SetupError::OutDir {
        flag,
        path: dir.to_owned(),
        problem,
    };
    if dir.exists() && !dir.is_dir() {
        return Err(bad("is not a directory".into()));
    }
    std::fs::create_dir_all(dir).map_err(|e| bad(format!("cannot be created: {e}")))?;
    let probe = dir.join(format!(".rdbd-write-check-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(|e| bad(format!("cannot be written: {e}")))?;
    std::fs::remove_file(&probe).map_err(|e| bad(format!("cannot be written: {e}")))
}

/// The robot description of `--robot FILE`, or the shipped one.
pub fn load_robot(path: Option<&Path>) -> Result<Robot, SetupError> {
    match path {
        None => Ok(Robot::default_rdb()),
        Some(p) => Robot::from_toml_str(&read("--robot", p)?).map_err(|source| SetupError::Robot {
            path: p.to_owned(),
            source,
        }),
    }
}

/// A configuration as loaded: the parsed daemon sections, the board's
/// calibration, and the text itself (recorded with the run).
#[derive(Debug, Clone)]
pub struct LoadedConfig {
    pub config: Config,
    pub calibration: Calibration,
    /// The file's text (the shipped defaults when no file was given).
    pub text: String,
    /// The file name, or "shipped defaults".
    pub name: String,
}

/// The shipped configuration with the shipped calibration: what
/// `--print-config` prints and what runs when no `--config` is given.
pub fn shipped_config_text() -> String {
    format!(
        "{DEFAULT_CONFIG_TOML}\n{}",
        drivers::DEFAULT_CALIBRATION_TOML
    )
}

/// The configuration of `--config FILE`, or the shipped one. A file without
/// a `[calibration]` section uses the shipped calibration (the simulator's).
pub fn load_config(path: Option<&Path>) -> Result<LoadedConfig, SetupError> {
    let (text, name) = match path {
        Some(p) => (read("--config", p)?, p.display().to_string()),
        None => (shipped_config_text(), "shipped defaults".to_string()),
    };
    config_from_text(text, name)
}

/// Parses a configuration text (a file's, or one recorded with a run).
pub fn config_from_text(text: String, name: String) -> Result<LoadedConfig, SetupError> {
    let config = Config::from_toml_str(&text).map_err(|source| SetupError::Config {
        name: name.clone(),
        source,
    })?;
    // The table, not the text "[calibration]": a comment may name it, and
    // `[calibration.pots]` or `calibration.adc_bits = …` define it too.
    let has_calibration =
        toml::from_str::<toml::Table>(&text).is_ok_and(|doc| doc.contains_key("calibration"));
    let calibration = if has_calibration {
        Calibration::from_toml_str(&text).map_err(|source| SetupError::Calibration {
            name: name.clone(),
            source,
        })?
    } else {
        Calibration::default()
    };
    Ok(LoadedConfig {
        config,
        calibration,
        text,
        name,
    })
}

/// The trajectory `name` for `robot`, from the path cache (generated on
/// first use), rolling paths played `revolutions` times. A run checks it
/// with [`check_trajectory`] before anything moves.
pub fn load_trajectory(
    name: &str,
    robot: &Robot,
    objective: Objective,
    revolutions: u32,
) -> Result<Trajectory, SetupError> {
    load_generated_trajectory(
        name,
        robot,
        objective,
        model::Generator::CURRENT,
        revolutions,
    )
}

/// [`load_trajectory`] with the path made by `generator` (a replay's, as
/// its recording's plan names it).
pub fn load_generated_trajectory(
    name: &str,
    robot: &Robot,
    objective: Objective,
    generator: model::Generator,
    revolutions: u32,
) -> Result<Trajectory, SetupError> {
    let cache = traj::PathCache::new(traj::default_cache_dir());
    let loaded =
        traj::load_generated(name, robot, &cache, objective, generator).map_err(|source| {
            SetupError::Trajectory {
                name: name.to_string(),
                source,
            }
        })?;
    Ok(match loaded.trajectory {
        Trajectory::Rolling(r) => Trajectory::Rolling(r.with_revolutions(revolutions)),
        gait => gait,
    })
}

/// Checks a trajectory against the robot before a run ([`model::check`]):
/// joint limits, Δθ_allow, and a path the actuators can follow at its rate
/// with the servo `config` sets. A cached or edited path file is not trusted.
pub fn check_trajectory(
    trajectory: &Trajectory,
    name: &str,
    robot: &Robot,
    config: &Config,
) -> Result<(), SetupError> {
    model::check::check(trajectory, robot, saturation_error(config)).map_err(|problem| {
        SetupError::Path {
            name: name.to_string(),
            problem,
        }
    })
}

/// The joint error at which the weakest joint's servo reaches full duty, rad
/// (duty = Kp × error in degrees, clamped at 1).
pub fn saturation_error(config: &Config) -> f64 {
    let kp = config
        .control
        .kp_per_deg
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    if kp > 0.0 {
        (1.0 / kp).to_radians()
    } else {
        f64::INFINITY
    }
}

/// Where the board is.
#[derive(Debug, Clone, PartialEq)]
pub enum BoardSource {
    /// A serial port: the I/O board, or the pty of `rdb-sim --pty`.
    Serial { port: String },
    /// The simulator inside this process; `sim_config` replaces the shipped
    /// parameters, `seed` fixes the sensor noise.
    Loopback {
        sim_config: Option<PathBuf>,
        seed: u64,
    },
}

/// An open board, handshake done.
pub enum OpenBoard {
    /// A real link (or a pty to rdb-sim): I/O only.
    Hardware(Box<dyn Board + Send>),
    /// The simulator in process: I/O plus its hooks.
    Simulated(Box<dyn SimulatedBoard + Send>),
}

impl OpenBoard {
    /// The loop's view of it.
    pub fn plant(&mut self) -> Plant<'_> {
        match self {
            OpenBoard::Hardware(b) => Plant::Board(b.as_mut()),
            OpenBoard::Simulated(s) => Plant::Simulated(s.as_mut()),
        }
    }

    /// The link's counters.
    pub fn health(&self) -> LinkHealth {
        match self {
            OpenBoard::Hardware(b) => b.health(),
            OpenBoard::Simulated(s) => s.health(),
        }
    }

    /// The HELLO of the session (the board's parameters).
    pub fn hello(&self) -> Option<drivers::protocol::Hello> {
        match self {
            OpenBoard::Hardware(b) => b.hello(),
            OpenBoard::Simulated(s) => s.hello(),
        }
    }

    /// What the operator must be told about the accepted HELLO (an unknown
    /// magnet policy: the magnets may drop on a watchdog trip), if anything.
    pub fn hello_warning(&self) -> Option<String> {
        self.hello().and_then(|h| drivers::host::hello_warning(&h))
    }
}

/// What the board must announce in HELLO for this configuration:
///
/// - `adc_bits`: the calibration's (`calibration.adc_bits`); its counts mean
///   nothing on another converter (16 bits read against a 12-bit board puts
///   currents 16x low and the over-current limit at 16x its value);
/// - `pwm_full_scale` and `sample_period_us`: the loop's, 10000 and 1000 µs;
/// - `watchdog_timeout_ms`: at least [`drivers::host::WATCHDOG_MIN_MS`]
///   (10 ms, and more than `safety.link_stale_ticks` periods: the board must
///   not give up on the host sooner than the host gives up on a sample), at
///   most `safety.link_fault_ms` (the board must have stopped its motors by
///   itself by the time the host declares the link lost and ends the run).
pub fn expected_board(config: &Config, calibration: &Calibration) -> ExpectedBoard {
    let period_ms = crate::run::PERIOD_NS as f64 / 1e6;
    let stale_ms = (f64::from(config.safety.link_stale_ticks) * period_ms).ceil() as u64;
    let clamp = |ms: u64| ms.min(u64::from(u16::MAX)) as u16;
    ExpectedBoard {
        adc_bits: calibration.adc_bits(),
        pwm_full_scale: drivers::protocol::PWM_FULL_SCALE as u16,
        sample_period_us: (crate::run::PERIOD_NS / 1000) as u16,
        watchdog_min_ms: clamp(stale_ms + 1).max(drivers::host::WATCHDOG_MIN_MS),
        watchdog_max_ms: clamp(u64::from(config.safety.link_fault_ms)),
    }
}

/// Opens the board at `source` and does the handshake, against what the
/// shipped configuration's safety settings and `hardware_calibration` imply
/// ([`expected_board`]). A simulated board measures with
/// `hardware_calibration` (what its ADC counts mean). A run with its own
/// configuration opens through [`open_board_expecting`].
pub fn open_board(
    source: &BoardSource,
    robot: &Robot,
    hardware_calibration: &Calibration,
) -> Result<OpenBoard, SetupError> {
    let expected = expected_board(&Config::default_config(), hardware_calibration);
    open_board_expecting(source, robot, hardware_calibration, &expected)
}

/// Opens the board at `source` and does the handshake; a HELLO that differs
/// from `expected` is refused (the error names the parameter, the board's
/// value and the expected one). A simulated board measures with
/// `hardware_calibration` and announces its ADC resolution. A board that
/// announces a magnet policy this build does not know is a warning (logged,
/// and in [`OpenBoard::hello_warning`]).
pub fn open_board_expecting(
    source: &BoardSource,
    robot: &Robot,
    hardware_calibration: &Calibration,
    expected: &ExpectedBoard,
) -> Result<OpenBoard, SetupError> {
    let board = open_checked(source, robot, hardware_calibration, expected)?;
    if let Some(warning) = board.hello_warning() {
        tracing::warn!(board = %source.describe(), "{warning}");
    }
    Ok(board)
}

fn open_checked(
    source: &BoardSource,
    robot: &Robot,
    hardware_calibration: &Calibration,
    expected: &ExpectedBoard,
) -> Result<OpenBoard, SetupError> {
    match source {
        BoardSource::Serial { port } => {
            let config = SerialConfig {
                expected: *expected,
                ..SerialConfig::new(port.clone())
            };
            let board = SerialBoard::open(config).map_err(|source| SetupError::Board {
                what: format!("--port {port}"),
                source,
            })?;
            Ok(OpenBoard::Hardware(Box::new(board)))
        }
        BoardSource::Loopback { sim_config, seed } => {
            let params = load_sim_params(sim_config.as_deref())?;
            let robot = sim::SimRobot::new(params, robot, hardware_calibration.clone(), *seed);
            // The simulated ADC quantises to the calibration's resolution.
            let announces = drivers::protocol::BoardConfig {
                adc_bits: hardware_calibration.adc_bits(),
                ..drivers::protocol::BoardConfig::DEFAULT
            };
            let board = sim::SimBoard::with_expected(
                robot,
                announces,
                sim::TxFaults::default(),
                0,
                expected,
            )
            .map_err(|source| SetupError::Board {
                what: "the simulated board".into(),
                source,
            })?;
            Ok(OpenBoard::Simulated(Box::new(board)))
        }
    }
}

impl BoardSource {
    /// The simulator's parameters as text (the run records them), for a
    /// loopback board; `None` for a serial one.
    pub fn simulator_text(&self) -> Result<Option<String>, SetupError> {
        match self {
            BoardSource::Serial { .. } => Ok(None),
            BoardSource::Loopback {
                sim_config: Some(p),
                ..
            } => Ok(Some(read("--sim-config", p)?)),
            BoardSource::Loopback { .. } => Ok(Some(sim::DEFAULT_SIM_TOML.to_string())),
        }
    }

    /// The plan's name of the board kind.
    pub fn kind(&self) -> &'static str {
        match self {
            BoardSource::Serial { .. } => "serial",
            BoardSource::Loopback { .. } => "loopback",
        }
    }

    /// The simulator's seed, for a loopback board.
    pub fn seed(&self) -> Option<u64> {
        match self {
            BoardSource::Serial { .. } => None,
            BoardSource::Loopback { seed, .. } => Some(*seed),
        }
    }

    /// How the report names it: "serial /dev/ttyACM0", "loopback simulator".
    pub fn describe(&self) -> String {
        match self {
            BoardSource::Serial { port } => format!("serial {port}"),
            BoardSource::Loopback { .. } => "loopback simulator".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped files must fit together: the configuration
    /// (daemon/config/rdbd.toml), the calibration (drivers/config/default.toml),
    /// the robot description (robots/rdb.toml) and the simulator's parameters.
    #[test]
    fn the_shipped_configuration_calibration_robot_and_simulator_agree() {
        let loaded = load_config(None).unwrap();
        assert_eq!(loaded.calibration, Calibration::default());
        let (config, cal, robot) = (&loaded.config, &loaded.calibration, Robot::default_rdb());
        // Every pot reads beyond its joint's limit fault, so a joint that
        // leaves its range faults before its pot rails.
        let margin = config.safety.joint_limit_margin_deg.to_radians();
        let (rail_0, rail_1) = (
            cal.joint_angles([0; 3]),
            cal.joint_angles([cal.adc_max(); 3]),
        );
        for j in 0..3 {
            let (lo, hi) = (rail_0[j].min(rail_1[j]), rail_0[j].max(rail_1[j]));
            let (min, max) = (robot.joint_min[j] - margin, robot.joint_max[j] + margin);
            assert!(
                lo < min && hi > max,
                "joint {}: the pot reads {:.1}..{:.1}°, the fault is outside {:.1}..{:.1}°",
                j + 1,
                lo.to_degrees(),
                hi.to_degrees(),
                min.to_degrees(),
                max.to_degrees()
            );
        }
        // The motor shunt measures beyond the over-current limit.
        let (motor_full_scale, _) = cal.currents(cal.adc_max(), 0);
        assert!(
            motor_full_scale > config.safety.motor_current_limit_a,
            "{motor_full_scale} A full scale"
        );
        // Energy is the configuration's voltage times the shunt currents; the
        // simulator drives its motors from its own supply: the same one.
        assert_eq!(
            config.supply.voltage_v,
            sim::SimParams::default().supply.voltage_v
        );
    }

    /// Regression: whether a file had a calibration was decided by the text
    /// "[calibration]", so the shipped daemon/config/rdbd.toml (whose
    /// comments name the section) failed to load as `--config`, and a
    /// calibration written as dotted keys was silently replaced by the
    /// shipped one.
    #[test]
    fn a_calibration_is_found_by_its_table_not_by_its_name_in_a_comment() {
        let alone = config_from_text(DEFAULT_CONFIG_TOML.to_string(), "rdbd.toml".into())
            .expect("the shipped rdbd.toml loads as --config");
        assert_eq!(alone.calibration, Calibration::default());
        let dotted = format!(
            "calibration.adc_bits = 16\ncalibration.adc_ref_v = 3.3\n{DEFAULT_CONFIG_TOML}\n{}",
            drivers::DEFAULT_CALIBRATION_TOML
                .replace("[calibration]\n", "")
                .replace("adc_bits = 12\n", "")
                .replace("adc_ref_v = 3.3\n", "")
        );
        let loaded = config_from_text(dotted, "dotted.toml".into()).unwrap();
        assert_eq!(loaded.calibration.adc_bits(), 16);
    }

    /// Issue 12: what the board must announce follows the configuration:
    /// the calibration's ADC resolution, and a watchdog between more than
    /// the stale limit (at least 10 ms) and the link-fault time.
    #[test]
    fn the_board_is_expected_to_announce_what_the_configuration_assumes() {
        let shipped = load_config(None).unwrap();
        let e = expected_board(&shipped.config, &shipped.calibration);
        assert_eq!(
            (e.adc_bits, e.pwm_full_scale, e.sample_period_us),
            (12, 10_000, 1000)
        );
        assert_eq!((e.watchdog_min_ms, e.watchdog_max_ms), (10, 500));
        let text = shipped
            .text
            .replace("adc_bits = 12", "adc_bits = 16")
            .replace("link_stale_ticks = 2", "link_stale_ticks = 20")
            .replace("link_fault_ms = 500", "link_fault_ms = 300");
        let other = config_from_text(text, "test".into()).unwrap();
        let e = expected_board(&other.config, &other.calibration);
        assert_eq!(e.adc_bits, 16);
        assert_eq!((e.watchdog_min_ms, e.watchdog_max_ms), (21, 300));
    }
}
