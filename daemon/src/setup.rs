//! A run's inputs, loaded and checked before anything moves: the robot
//! description, the configuration (with the board's calibration), the
//! trajectory, and the board. `rdbd`, `rdbd calibrate` and the tests open
//! boards through the one [`open_board`].

use crate::config::{Config, ConfigError, DEFAULT_CONFIG_TOML};
use drivers::{Board, BoardError, Calibration, CalibrationError, Plant, SerialBoard, SerialConfig};
use drivers::{LinkHealth, SimulatedBoard};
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
    /// The simulator's parameters are not valid.
    #[error("--sim-config {}: {source}", path.display())]
    SimParams {
        path: PathBuf,
        source: sim::SimError,
    },
    /// The board could not be opened or did not handshake.
    #[error("{what}: {source}")]
    Board { what: String, source: BoardError },
}

fn read(flag: &'static str, path: &Path) -> Result<String, SetupError> {
    std::fs::read_to_string(path).map_err(|source| SetupError::Read {
        flag,
        path: path.to_owned(),
        source,
    })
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
    let calibration = if text.contains("[calibration]") {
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
/// first use), rolling paths played `revolutions` times.
pub fn load_trajectory(
    name: &str,
    robot: &Robot,
    objective: Objective,
    revolutions: u32,
) -> Result<Trajectory, SetupError> {
    let cache = traj::PathCache::new(traj::default_cache_dir());
    let loaded =
        traj::load(name, robot, &cache, objective).map_err(|source| SetupError::Trajectory {
            name: name.to_string(),
            source,
        })?;
    Ok(match loaded.trajectory {
        Trajectory::Rolling(r) => Trajectory::Rolling(r.with_revolutions(revolutions)),
        gait => gait,
    })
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
}

/// Opens the board at `source` and does the handshake. A simulated board
/// measures with `hardware_calibration` (what its ADC counts mean).
pub fn open_board(
    source: &BoardSource,
    robot: &Robot,
    hardware_calibration: &Calibration,
) -> Result<OpenBoard, SetupError> {
    match source {
        BoardSource::Serial { port } => {
            let board = SerialBoard::open(SerialConfig::new(port.clone())).map_err(|source| {
                SetupError::Board {
                    what: format!("--port {port}"),
                    source,
                }
            })?;
            Ok(OpenBoard::Hardware(Box::new(board)))
        }
        BoardSource::Loopback { sim_config, seed } => {
            let params =
                match sim_config {
                    Some(p) => sim::SimParams::from_toml_str(&read("--sim-config", p)?).map_err(
                        |source| SetupError::SimParams {
                            path: p.clone(),
                            source,
                        },
                    )?,
                    None => sim::SimParams::default(),
                };
            let robot = sim::SimRobot::new(params, robot, hardware_calibration.clone(), *seed);
            let board = sim::SimBoard::new(robot).map_err(|source| SetupError::Board {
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
}
