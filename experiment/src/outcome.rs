//! What the tables take from one run: a few numbers of its report, the run's
//! place in the grid, and where its report is kept.

use super::grid::{Cell, RunSpec};
use super::paper::SUCCESS_DEG;
use daemon::report::RunReport;
use serde::{Deserialize, Serialize};

/// Where a run's maximum rolling angle came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AngleSource {
    /// The simulator's true φ.
    Simulator,
    /// Typed by the operator (measured from video, as the paper did).
    Operator,
}

impl AngleSource {
    /// Its name in the index, as serde spells it.
    pub fn name(self) -> &'static str {
        match self {
            AngleSource::Simulator => "simulator",
            AngleSource::Operator => "operator",
        }
    }
}

/// Over which part of a run its energy was counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EnergyWindow {
    /// While the trajectory played (the report's `playback_energy`): the
    /// paper's measure, and what the simulator's calibration compares.
    Playback,
    /// The whole run, approach and final hold included (the report's
    /// `energy`), where playback energy was not measured (hardware).
    WholeRun,
}

impl EnergyWindow {
    pub fn name(self) -> &'static str {
        match self {
            EnergyWindow::Playback => "playback",
            EnergyWindow::WholeRun => "whole_run",
        }
    }
}

/// One run as the tables and the index see it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunOutcome {
    /// `8mm_30dps-run2`.
    pub key: String,
    pub cell: Cell,
    pub run: u32,
    /// The simulator's seed (batch runs only).
    pub seed: Option<u64>,
    /// The run's report, relative to the experiment's directory.
    pub report: String,
    /// "Completed", "Stopped", "Fault: …".
    pub end: String,
    /// Over every cycle of playback (the report's).
    pub rolling_angle_error_rms_deg: Option<f64>,
    /// At the paper's 12 still frames per revolution (the report's
    /// `still_frames`): Table 2's measure. `None` where the true rolling
    /// angle is not known (hardware) and for gaits.
    #[serde(default)]
    pub still_frame_error_rms_deg: Option<f64>,
    pub max_rolling_angle_deg: Option<f64>,
    pub angle_source: Option<AngleSource>,
    /// Max rolling angle > 330° (Table 3); `None` for gaits and for rolling
    /// runs whose angle nobody measured.
    pub success: Option<bool>,
    pub energy_window: EnergyWindow,
    pub motor_j_per_m: Option<f64>,
    pub magnet_j_per_m: Option<f64>,
    pub total_j_per_m: Option<f64>,
    pub speed_m_s: Option<f64>,
    /// A gait's steps and how many were completed.
    pub steps: Option<u32>,
    pub steps_completed: Option<u32>,
    /// By the paper's convention (one revolution = 2πR; a gait's steps), m.
    pub distance_m: f64,
    /// What the simulated robot really travelled, m.
    pub distance_true_m: Option<f64>,
}

impl RunOutcome {
    /// The outcome of `spec`'s run from its report (kept at `report_file`):
    /// its playback energy where the report has it, its whole run's else.
    /// `measured_deg`, the operator's measurement of the maximum rolling
    /// angle, stands in where the report has no true φ (hardware).
    pub fn new(
        spec: &RunSpec,
        seed: Option<u64>,
        report: &RunReport,
        report_file: &str,
        measured_deg: Option<f64>,
    ) -> RunOutcome {
        let rolling = spec.cell.is_rolling();
        let (max_angle, source) = match (report.max_rolling_angle_deg, measured_deg) {
            (Some(a), _) if rolling => (Some(a), Some(AngleSource::Simulator)),
            (None, Some(m)) if rolling => (Some(m), Some(AngleSource::Operator)),
            _ => (None, None),
        };
        let (window, motor, magnet, total) = match &report.playback_energy {
            Some(p) => (
                EnergyWindow::Playback,
                p.motor_j_per_m,
                p.magnet_j_per_m,
                p.total_j_per_m,
            ),
            None => (
                EnergyWindow::WholeRun,
                report.energy.motor_j_per_m,
                report.energy.magnet_j_per_m,
                report.energy.total_j_per_m,
            ),
        };
        RunOutcome {
            key: spec.key(),
            cell: spec.cell,
            run: spec.run,
            seed,
            report: report_file.to_string(),
            end: report.end.clone(),
            rolling_angle_error_rms_deg: report.rolling_angle_error_rms_deg,
            still_frame_error_rms_deg: report
                .still_frames
                .as_ref()
                .filter(|_| rolling)
                .and_then(|s| s.error_rms_deg),
            max_rolling_angle_deg: max_angle,
            angle_source: source,
            success: max_angle.map(|a| a > SUCCESS_DEG),
            energy_window: window,
            motor_j_per_m: motor,
            magnet_j_per_m: magnet,
            total_j_per_m: total,
            speed_m_s: report.average_speed_m_s,
            steps: report.walking.map(|w| w.steps),
            steps_completed: report.walking.map(|w| w.steps_completed),
            distance_m: report.distance_m,
            distance_true_m: report.distance_true_m,
        }
    }
}
