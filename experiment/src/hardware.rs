//! A grid on the robot (`--port`): one run at a time, the operator resetting
//! the robot before each, with skip, redo and quit; every finished run is
//! saved in the directory's state file at once, so a grid that was quit or
//! interrupted resumes where it stopped.
//!
//! Line-based, like `rdbd calibrate`: prompts go to `out` one line each,
//! answers come from `input` one per line, so a script or a test can play
//! the operator. The real robot has no true φ: after a rolling run the
//! operator may type the maximum rolling angle measured from the video (the
//! paper's method), which then decides the run's success.

use super::batch::Prepared;
use super::files::{report_file, write, EXPERIMENT_FILE, RUNS_DIR, STATE_FILE};
use super::grid::{GridSpec, RunSpec};
use super::outcome::RunOutcome;
use super::paper::SUCCESS_DEG;
use super::ExperimentError;
use daemon::live::{run_live, LiveOptions, LivePlan};
use daemon::plan::PlanDoc;
use daemon::report::paper_distance_m;
use daemon::report::{ReportContext, RunReport, COMPLETED};
use daemon::run::requests::StopSignal;
use daemon::setup::{BoardSource, LoadedConfig};
use model::{Objective, Robot};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

/// The state file's format version.
const STATE_VERSION: u32 = 1;

/// What `state.json` holds: what the grid was started with, and the
/// finished runs in the order they finished.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct HardwareState {
    pub version: u32,
    /// Absent in the state files of rdbd before it was kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub setup: Option<GridSetup>,
    pub runs: Vec<RunOutcome>,
}

/// What a grid on the robot runs with. A session that resumes it must give
/// the same, or the tables would mix runs of two set-ups.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridSetup {
    /// The configuration's name ("shipped defaults" or the file) and its
    /// text, calibration included.
    pub config: String,
    pub config_text: String,
    /// The robot description, as TOML.
    pub robot: String,
    /// The path objective, as `--objective` spells it.
    pub objective: String,
    /// The path generator (`model::Generator::name`). `None`: a state file
    /// of an rdbd before it was kept, whose paths cannot be told (warm-start
    /// before 2026-12-24, two-starts-lead after); such a grid resumes with a
    /// warning and stays `None`, since its runs are not all known to be this
    /// rdbd's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_generator: Option<String>,
}

impl GridSetup {
    pub fn new(config: &LoadedConfig, robot: &Robot, objective: Objective) -> GridSetup {
        GridSetup {
            config: config.name.clone(),
            config_text: config.text.clone(),
            robot: robot.to_toml_string(),
            objective: match objective {
                Objective::MinArticulation => "min-articulation",
                Objective::MaxLength => "paper",
            }
            .to_string(),
            path_generator: Some(model::Generator::CURRENT.name().to_string()),
        }
    }

    /// What differs in `now` from the set-up the grid was started with, by
    /// flag; empty when nothing does.
    pub fn differences(&self, now: &GridSetup) -> Vec<String> {
        let mut d = Vec::new();
        if self.config != now.config {
            d.push(format!(
                "--config: started with {}, now {}",
                self.config, now.config
            ));
        } else if self.config_text != now.config_text {
            d.push(format!("--config: {} has changed since", self.config));
        }
        if self.robot != now.robot {
            d.push("--robot: another robot description".into());
        }
        if self.objective != now.objective {
            d.push(format!(
                "--objective: started with {}, now {}",
                self.objective, now.objective
            ));
        }
        if let (Some(started), Some(now)) = (&self.path_generator, &now.path_generator) {
            if started != now {
                // No flag picks the generator: the runs so far were played
                // on paths another rdbd made, and this one cannot make them.
                d.push(format!(
                    "paths: started on {started} paths, this rdbd makes {now} paths (finish the grid with the rdbd that started it)"
                ));
            }
        }
        d
    }
}

impl HardwareState {
    /// The state in `dir`, or an empty one if there is none yet.
    pub fn load(dir: &Path) -> Result<HardwareState, ExperimentError> {
        let path = dir.join(STATE_FILE);
        // Bounded and a regular file: a FIFO or /dev/zero here must not hang.
        let text = match files::read_to_string(&path, files::DATA_FILE) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Ok(HardwareState {
                    version: STATE_VERSION,
                    setup: None,
                    runs: Vec::new(),
                })
            }
            Err(source) => return Err(ExperimentError::Io { path, source }),
        };
        let state: HardwareState =
            serde_json::from_str(&text).map_err(|e| ExperimentError::State {
                path: path.clone(),
                problem: format!("not a state file of rdbd experiment: {e}"),
            })?;
        if state.version != STATE_VERSION {
            return Err(ExperimentError::State {
                path,
                problem: format!(
                    "version {} (this rdbd reads version {STATE_VERSION})",
                    state.version
                ),
            });
        }
        Ok(state)
    }

    /// The state in `dir` for a session that runs with `setup`: refused,
    /// naming what differs, if the grid was started with another.
    pub fn load_for(dir: &Path, setup: &GridSetup) -> Result<HardwareState, ExperimentError> {
        let mut state = HardwareState::load(dir)?;
        let mut setup = setup.clone();
        if let Some(started) = &state.setup {
            if started.path_generator.is_none() && !state.runs.is_empty() {
                tracing::warn!(
                    state = %dir.join(STATE_FILE).display(),
                    now = setup.path_generator.as_deref().unwrap_or("?"),
                    "this grid's state does not say which path generator its runs were played on \
                     (an rdbd before 2026-12-24 made warm-start paths); its next runs use this rdbd's"
                );
                setup.path_generator = None;
            }
            let differs = started.differences(&setup);
            if !differs.is_empty() {
                return Err(ExperimentError::State {
                    path: dir.join(STATE_FILE),
                    problem: format!(
                        "this grid was started with another set-up ({}): resume it with the flags it was started with, or give this one another --out",
                        differs.join("; ")
                    ),
                });
            }
        }
        state.setup = Some(setup);
        Ok(state)
    }

    fn save(&self, dir: &Path) -> Result<(), ExperimentError> {
        let json = serde_json::to_string_pretty(self).expect("the state serialises");
        write(dir, STATE_FILE, &json).map(|_| ())
    }

    /// A run is done when it completed: a state file of an older rdbd may
    /// hold stopped or faulted runs, offered again.
    fn is_done(&self, key: &str) -> bool {
        self.runs.iter().any(|r| r.key == key && r.end == COMPLETED)
    }

    /// Records `outcome`, replacing an earlier outcome of the same run.
    fn record(&mut self, outcome: RunOutcome) {
        self.runs.retain(|r| r.key != outcome.key);
        self.runs.push(outcome);
    }
}

/// What the operator typed before a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Choice {
    Run,
    Skip,
    Redo,
    Quit,
}

/// Parses the answer to the prompt before a run: Enter, `s`, `r`, `q`.
pub fn parse_choice(line: &str) -> Result<Choice, String> {
    match line.trim() {
        "" => Ok(Choice::Run),
        "s" | "skip" => Ok(Choice::Skip),
        "r" | "redo" => Ok(Choice::Redo),
        "q" | "quit" => Ok(Choice::Quit),
        other => Err(format!(
            "{other:?}: press Enter to run, or type s (skip), r (redo the previous run) or q (quit)"
        )),
    }
}

/// Parses the maximum rolling angle the operator measured: degrees (`350`,
/// `350°`, `350 deg`), or nothing (not measured).
pub fn parse_angle(line: &str) -> Result<Option<f64>, String> {
    let t = line.trim();
    if t.is_empty() {
        return Ok(None);
    }
    let number = t
        .strip_suffix("deg")
        .or_else(|| t.strip_suffix('°'))
        .unwrap_or(t)
        .trim();
    match number.parse::<f64>() {
        Ok(a) if a.is_finite() && (-3600.0..=3600.0).contains(&a) => Ok(Some(a)),
        _ => Err(format!(
            "{t:?}: type the maximum rolling angle in degrees (e.g. 345), or press Enter if it was not measured"
        )),
    }
}

/// How a session ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SessionEnd {
    /// Every run of the grid is done.
    Finished,
    /// The operator quit (or input ended) with this many runs not done.
    Quit { left: usize },
}

/// The dialogue's terminal.
struct Terminal<R, W> {
    input: R,
    out: W,
}

impl<R: BufRead, W: Write> Terminal<R, W> {
    fn say(&mut self, line: &str) -> Result<(), ExperimentError> {
        writeln!(self.out, "{line}")
            .and_then(|_| self.out.flush())
            .map_err(ExperimentError::Terminal)
    }

    /// The next line, `None` at the end of input.
    fn ask(&mut self, prompt: &str) -> Result<Option<String>, ExperimentError> {
        self.say(prompt)?;
        let mut line = String::new();
        match self.input.read_line(&mut line) {
            Ok(0) => Ok(None),
            Ok(_) => Ok(Some(line)),
            Err(e) => Err(ExperimentError::Terminal(e)),
        }
    }
}

/// Runs the hardware grid `grid` in `dir` with `setup`: the runs not done
/// yet, in grid order (refused if the grid in `dir` was started with another
/// set-up). `run` makes one run on the robot and returns its report (an
/// error is shown and the run offered again); `saved` is called with every
/// finished run after each one (to rewrite the tables).
pub fn run_session<R: BufRead, W: Write>(
    grid: &GridSpec,
    setup: &GridSetup,
    dir: &Path,
    input: R,
    out: W,
    mut run: impl FnMut(&RunSpec) -> Result<RunReport, ExperimentError>,
    mut saved: impl FnMut(&[RunOutcome]) -> Result<(), ExperimentError>,
) -> Result<SessionEnd, ExperimentError> {
    let mut term = Terminal { input, out };
    let mut state = HardwareState::load_for(dir, setup)?;
    let all = grid.runs();
    let total = all.len();
    let done_here = all.iter().filter(|s| state.is_done(&s.key())).count();
    if done_here > 0 {
        term.say(&format!(
            "resuming the grid in {}: {done_here} of {total} runs done ({STATE_FILE})",
            dir.display()
        ))?;
    }
    let mut skipped = 0;
    for (i, spec) in all.iter().enumerate() {
        if state.is_done(&spec.key()) {
            continue;
        }
        loop {
            let previous = state.runs.last().map(|r| r.key.clone());
            term.say(&format!(
                "[{}/{total}] {}: run {} of {} of {}. Put the robot at its start (closed ring, on the start mark).",
                i + 1,
                spec.key(),
                spec.run,
                grid.runs_of(&spec.cell),
                spec.cell
            ))?;
            let redo = previous
                .as_deref()
                .map_or(String::new(), |p| format!(", r redoes {p}"));
            let Some(line) = term.ask(&format!(
                "Enter runs it, s skips it{redo}, q quits (the grid resumes here). {}>",
                spec.key()
            ))?
            else {
                return quit(&mut term, dir, &all, &state);
            };
            match parse_choice(&line) {
                Err(e) => term.say(&format!("error: {e}"))?,
                Ok(Choice::Quit) => return quit(&mut term, dir, &all, &state),
                Ok(Choice::Skip) => {
                    skipped += 1;
                    term.say(&format!(
                        "skipped {} (not done: the next session offers it again)",
                        spec.key()
                    ))?;
                    break;
                }
                Ok(Choice::Redo) => {
                    let Some(key) = previous else {
                        term.say("error: no run is finished yet: nothing to redo")?;
                        continue;
                    };
                    let Some(again) = all.iter().find(|s| s.key() == key) else {
                        term.say(&format!("error: {key} is not in this grid's selection"))?;
                        continue;
                    };
                    one_run(
                        &mut term, dir, again, &mut state, &mut run, &mut saved, &all,
                    )?;
                }
                Ok(Choice::Run) => {
                    if one_run(&mut term, dir, spec, &mut state, &mut run, &mut saved, &all)? {
                        break;
                    }
                }
            }
        }
    }
    let left = all.iter().filter(|s| !state.is_done(&s.key())).count();
    if left == 0 {
        term.say(&format!("the grid is done: all {total} runs"))?;
        Ok(SessionEnd::Finished)
    } else {
        term.say(&format!(
            "end of the grid with {left} of {total} runs not done ({skipped} skipped): the same command offers them again"
        ))?;
        Ok(SessionEnd::Quit { left })
    }
}

fn quit<R: BufRead, W: Write>(
    term: &mut Terminal<R, W>,
    dir: &Path,
    all: &[RunSpec],
    state: &HardwareState,
) -> Result<SessionEnd, ExperimentError> {
    let left = all.iter().filter(|s| !state.is_done(&s.key())).count();
    let resume = match state_file(dir) {
        Some(file) => format!("the same command resumes the grid ({})", file.display()),
        None => "no run is finished, so nothing was saved".to_string(),
    };
    term.say(&format!(
        "stopped with {left} of {} runs not done; {resume}",
        all.len()
    ))?;
    Ok(SessionEnd::Quit { left })
}

/// Makes `spec`'s run, records and saves it, then asks for its angle (so
/// that a Ctrl-C at that prompt loses nothing: the run stays "not
/// measured"). `false` if the run could not be made or did not complete
/// (the error or the end is shown; the run is not done).
fn one_run<R: BufRead, W: Write>(
    term: &mut Terminal<R, W>,
    dir: &Path,
    spec: &RunSpec,
    state: &mut HardwareState,
    run: &mut impl FnMut(&RunSpec) -> Result<RunReport, ExperimentError>,
    saved: &mut impl FnMut(&[RunOutcome]) -> Result<(), ExperimentError>,
    all: &[RunSpec],
) -> Result<bool, ExperimentError> {
    term.say(&format!("running {} on the robot", spec.key()))?;
    let report = match run(spec) {
        Ok(r) => r,
        // The run did not start (the port, the handshake): offered again.
        Err(e) => {
            term.say(&format!("error: {}: {e}", spec.key()))?;
            return Ok(false);
        }
    };
    // Stopped by the operator or ended by a fault: the cell's path was not
    // played to its end, so the run is not one of the cell's; its report is
    // kept apart for a look.
    if report.end != COMPLETED {
        let kept = format!("{RUNS_DIR}/{}-not-completed.json", spec.key());
        write(dir, &kept, &report.to_json())?;
        term.say(&format!(
            "{}: {}: not done (not in the tables; its report is {kept}); the run is offered again",
            spec.key(),
            report.end
        ))?;
        return Ok(false);
    }
    let file = report_file(&spec.key());
    write(dir, &file, &report.to_json())?;
    let mut record = |state: &mut HardwareState, measured| {
        let outcome = RunOutcome::new(spec, None, &report, &file, measured);
        let line = summary(&outcome);
        state.record(outcome);
        state.save(dir)?;
        saved(&state.runs)?;
        Ok::<_, ExperimentError>(line)
    };
    let line = record(state, None)?;
    let done = all.iter().filter(|s| state.is_done(&s.key())).count();
    term.say(&format!("{line}; saved, {done} of {} runs done", all.len()))?;
    if !spec.cell.is_rolling() || report.max_rolling_angle_deg.is_some() {
        return Ok(true);
    }
    loop {
        let prompt = format!(
            "{}: the maximum rolling angle, in degrees from the video (Enter: not measured)>",
            spec.key()
        );
        let Some(line) = term.ask(&prompt)? else {
            return Ok(true);
        };
        match parse_angle(&line) {
            Ok(None) => return Ok(true),
            Ok(Some(a)) => {
                let line = record(state, Some(a))?;
                term.say(&format!("{line}; saved"))?;
                return Ok(true);
            }
            Err(e) => term.say(&format!("error: {e}"))?,
        }
    }
}

/// One line on a finished run.
fn summary(o: &RunOutcome) -> String {
    let mut s = format!(
        "{}: {}; motors {}, magnets {}, speed {}",
        o.key,
        o.end,
        o.motor_j_per_m
            .map_or("n/a".into(), |v| format!("{v:.1} J/m")),
        o.magnet_j_per_m
            .map_or("n/a".into(), |v| format!("{v:.1} J/m")),
        o.speed_m_s.map_or("n/a".into(), |v| format!("{v:.3} m/s"))
    );
    if let (Some(a), Some(ok)) = (o.max_rolling_angle_deg, o.success) {
        s.push_str(&format!(
            "; max rolling angle {a:.0}° ({})",
            if ok {
                format!("> {SUCCESS_DEG}°: success")
            } else {
                "no success".into()
            }
        ));
    }
    if let (Some(n), Some(k)) = (o.steps, o.steps_completed) {
        s.push_str(&format!("; steps completed {k} of {n}"));
    }
    s
}

/// What a run on the robot needs besides its spec.
pub struct LiveInputs<'a> {
    pub port: String,
    pub robot: &'a Robot,
    pub config: &'a LoadedConfig,
    pub objective: Objective,
    pub options: LiveOptions,
    pub cells: &'a [Prepared],
}

/// One run on the robot at `inputs.port`, as `rdbd --port PATH --traj …`
/// makes it: the board opened and checked, the live loop on its real-time
/// thread, the report. `stop` is this run's stop signal (Ctrl-C).
pub fn live_run(
    spec: &RunSpec,
    inputs: &LiveInputs<'_>,
    stop: std::sync::Arc<StopSignal>,
) -> Result<RunReport, ExperimentError> {
    let prepared = inputs
        .cells
        .iter()
        .find(|p| p.cell == spec.cell)
        .expect("every run's cell was prepared");
    let name = spec.cell.name();
    let source = BoardSource::Serial {
        port: inputs.port.clone(),
    };
    let cfg = inputs.config;
    let expected = daemon::setup::expected_board(&cfg.config, &cfg.calibration);
    let board =
        daemon::setup::open_board_expecting(&source, inputs.robot, &cfg.calibration, &expected)?;
    let run_id = daemon::live::new_run_id();
    let plan = PlanDoc {
        trajectory: name.clone(),
        objective: inputs.objective.name().to_string(),
        path_generator: Some(model::Generator::CURRENT.name().to_string()),
        revolutions: 1,
        kp_per_deg: cfg.config.control.kp_per_deg,
        max_cycles: None,
        period_ns: daemon::run::PERIOD_NS,
        drain_cycles: daemon::run::DRAIN_CYCLES,
        stall_seen_at_wake: true,
        board: source.kind().to_string(),
        seed: None,
        replay_of_run: None,
        replay_of_file: None,
    };
    let live = LivePlan {
        trajectory: prepared.trajectory.clone(),
        trajectory_name: name.clone(),
        robot: inputs.robot.clone(),
        config: cfg.config.clone(),
        config_text: cfg.text.clone(),
        calibration: cfg.calibration.clone(),
        run_id,
        max_cycles: None,
        board_name: source.describe(),
        plan,
        simulator: None,
    };
    let outcome = run_live(live, board, inputs.options.clone(), stop)?;
    Ok(RunReport::new(
        &outcome.stats,
        ReportContext {
            trajectory: &name,
            board: source.describe(),
            run_id,
            end: daemon::report::end_text(outcome.fault, outcome.stopped),
            full_distance_m: paper_distance_m(&prepared.trajectory, inputs.robot),
            full_duration_s: prepared.trajectory.duration(),
            health: outcome.health,
            realtime: outcome.realtime.clone(),
        },
    )
    .with_bus(outcome.bus.clone()))
}

/// Refuses `dir` for a grid on the robot with `setup` when a simulated grid
/// is there (its experiment.json without a state file: its reports, paths
/// and plots would stand beside the robot's runs), or a robot's grid started
/// with another set-up, or any file no grid wrote there. Before anything is
/// written.
pub fn check_dir(dir: &Path, setup: &GridSetup) -> Result<(), ExperimentError> {
    if dir.join(EXPERIMENT_FILE).exists() && state_file(dir).is_none() {
        return Err(ExperimentError::SimulatedDir {
            dir: dir.to_owned(),
        });
    }
    HardwareState::load_for(dir, setup)?;
    super::files::check_only_grid_files(dir)
}

/// The state file of `dir`, if a hardware grid was started there.
pub fn state_file(dir: &Path) -> Option<PathBuf> {
    let p = dir.join(STATE_FILE);
    p.exists().then_some(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Selection;
    use daemon::stats::RunStats;

    #[test]
    fn answers_parse_and_bad_ones_are_named() {
        assert_eq!(parse_choice("\n"), Ok(Choice::Run));
        assert_eq!(parse_choice(" s "), Ok(Choice::Skip));
        assert_eq!(parse_choice("r"), Ok(Choice::Redo));
        assert_eq!(parse_choice("quit"), Ok(Choice::Quit));
        let e = parse_choice("x").unwrap_err();
        assert!(e.starts_with("\"x\": press Enter"), "{e}");
        assert_eq!(parse_angle(""), Ok(None));
        assert_eq!(parse_angle("345\n"), Ok(Some(345.0)));
        assert_eq!(parse_angle("345°"), Ok(Some(345.0)));
        assert_eq!(parse_angle("12.5 deg"), Ok(Some(12.5)));
        let e = parse_angle("lots").unwrap_err();
        assert!(
            e.starts_with("\"lots\": type the maximum rolling angle"),
            "{e}"
        );
        assert!(parse_angle("NaN").is_err());
    }

    /// A report as a hardware run makes it: no true φ.
    fn report_of(spec: &RunSpec) -> RunReport {
        report_ending(spec, "Completed")
    }

    fn report_ending(spec: &RunSpec, end: &str) -> RunReport {
        RunReport::new(
            &RunStats::new(1_000_000),
            ReportContext {
                trajectory: &spec.cell.name(),
                board: "serial test".into(),
                run_id: u64::from(spec.run),
                end: end.into(),
                full_distance_m: 0.6,
                full_duration_s: 12.0,
                health: drivers::LinkHealth::default(),
                realtime: Default::default(),
            },
        )
    }

    fn setup() -> GridSetup {
        let config = daemon::setup::load_config(None).unwrap();
        GridSetup::new(&config, &Robot::default_rdb(), Objective::MinArticulation)
    }

    fn session(dir: &Path, grid: &GridSpec, input: &str) -> (SessionEnd, String, Vec<String>) {
        session_with(dir, grid, &setup(), input).unwrap()
    }

    fn session_with(
        dir: &Path,
        grid: &GridSpec,
        setup: &GridSetup,
        input: &str,
    ) -> Result<(SessionEnd, String, Vec<String>), ExperimentError> {
        let mut out = Vec::new();
        let mut ran = Vec::new();
        let end = run_session(
            grid,
            setup,
            dir,
            input.as_bytes(),
            &mut out,
            |s| {
                ran.push(s.key());
                Ok(report_of(s))
            },
            |_| Ok(()),
        )?;
        Ok((end, String::from_utf8(out).unwrap(), ran))
    }

    fn grid(runs: u32) -> GridSpec {
        Selection {
            lengths: Some(vec!["8".into()]),
            rates: Some(vec!["30".into()]),
            gaits: Some(vec!["none".into()]),
            runs: Some(runs),
            seed: None,
        }
        .apply(GridSpec::paper())
        .unwrap()
    }

    /// A grid of `runs` runs in a fresh directory, its first run done and
    /// the session quit.
    fn first_run_done(tag: &str, runs: u32) -> (kit::dir::TestDir, GridSpec) {
        let dir = kit::dir::temp_dir(tag);
        let g = grid(runs);
        let (_, _, ran) = session(&dir, &g, "\n\nq\n");
        assert_eq!(ran, ["8mm_30dps-run1"]);
        (dir, g)
    }

    #[test]
    fn a_grid_resumes_only_with_the_set_up_it_was_started_with() {
        let (dir, g) = first_run_done("exp-hw-setup", 2);
        let state_before = std::fs::read_to_string(dir.join(STATE_FILE)).unwrap();
        let mut other = setup();
        other.objective = "paper".into();
        other.config_text.push_str("\n# edited\n");
        let e = session_with(&dir, &g, &other, "\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains(STATE_FILE), "{e}");
        assert!(
            e.contains("--config: shipped defaults has changed since")
                && e.contains("--objective: started with min-articulation, now paper"),
            "{e}"
        );
        assert!(!e.contains("--robot"), "{e}");
        assert_eq!(
            std::fs::read_to_string(dir.join(STATE_FILE)).unwrap(),
            state_before,
            "a refused session changes nothing"
        );
        let mut lab = setup();
        lab.config = "lab.toml".into();
        lab.robot.push_str("\n# another robot\n");
        let e = session_with(&dir, &g, &lab, "\n").unwrap_err().to_string();
        assert!(
            e.contains("--config: started with shipped defaults, now lab.toml")
                && e.contains("--robot: another robot description"),
            "{e}"
        );
        // A grid started by an rdbd of another path generator.
        let mut older = setup();
        older.path_generator = Some("warm-start".into());
        let e = session_with(&dir, &g, &older, "\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("paths: started on two-starts-lead paths, this rdbd makes warm-start paths"),
            "{e}"
        );
        // The same set-up resumes.
        let (end, _, ran) = session(&dir, &g, "\n\n");
        assert_eq!(
            (end, ran),
            (SessionEnd::Finished, vec!["8mm_30dps-run2".to_string()])
        );
    }

    /// A grid that an rdbd before the path generator was recorded started:
    /// its runs' paths cannot be told, so it resumes (with a warning), its
    /// state goes on naming none, and so no later rdbd is refused on it.
    #[test]
    fn a_grid_whose_state_names_no_path_generator_resumes_and_keeps_naming_none() {
        let (dir, g) = first_run_done("exp-hw-generator", 3);
        let path = dir.join(STATE_FILE);
        let mut state: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let removed = state["setup"]
            .as_object_mut()
            .unwrap()
            .remove("path_generator");
        assert_eq!(removed, Some("two-starts-lead".into()));
        std::fs::write(&path, serde_json::to_string_pretty(&state).unwrap()).unwrap();
        let (_, _, ran) = session(&dir, &g, "\n\nq\n");
        assert_eq!(ran, ["8mm_30dps-run2"]);
        let after = HardwareState::load(&dir).unwrap();
        assert_eq!(after.runs.len(), 2);
        assert_eq!(after.setup.unwrap().path_generator, None);
        // Even against an rdbd of another generator: nothing to compare.
        let mut other = setup();
        other.path_generator = Some("warm-start".into());
        let (_, _, ran) = session_with(&dir, &g, &other, "\n\n").unwrap();
        assert_eq!(ran, ["8mm_30dps-run3"]);
    }

    #[test]
    fn a_quit_grid_resumes_and_skip_and_redo_do_what_they_say() {
        let dir = kit::dir::temp_dir("exp-hw");
        let g = grid(3);

        // Session 1: a bad key, run 1 (measured 350°), then quit.
        let (end, out, ran) = session(&dir, &g, "x\n\n350\nq\n");
        assert_eq!(end, SessionEnd::Quit { left: 2 });
        assert_eq!(ran, ["8mm_30dps-run1"]);
        assert!(out.contains("error: \"x\": press Enter"), "{out}");
        assert!(
            out.contains("max rolling angle 350° (> 330°: success)"),
            "{out}"
        );
        assert!(out.contains("stopped with 2 of 3 runs not done"), "{out}");
        let state = HardwareState::load(&dir).unwrap();
        assert_eq!(state.runs.len(), 1);
        assert_eq!(state.runs[0].success, Some(true));
        assert!(dir.join("runs/8mm_30dps-run1.json").is_file());

        // Session 2 resumes at run 2: skips it, runs 3 (not measured).
        let (end, out, ran) = session(&dir, &g, "s\n\n\n");
        assert!(out.contains("resuming the grid in"), "{out}");
        assert!(out.contains("1 of 3 runs done"), "{out}");
        assert!(out.contains("skipped 8mm_30dps-run2"), "{out}");
        assert_eq!(ran, ["8mm_30dps-run3"]);
        assert_eq!(end, SessionEnd::Quit { left: 1 });
        assert!(out.contains("1 of 3 runs not done (1 skipped)"), "{out}");
        let state = HardwareState::load(&dir).unwrap();
        let keys: Vec<&str> = state.runs.iter().map(|r| r.key.as_str()).collect();
        assert_eq!(keys, ["8mm_30dps-run1", "8mm_30dps-run3"]);
        assert_eq!(state.runs[1].success, None, "not measured");

        // Session 3: run 2 is offered again; r redoes run 3 (200°: no
        // success), then run 2 runs and the grid is done.
        let (end, out, ran) = session(&dir, &g, "r\n200\n\n\n");
        assert_eq!(ran, ["8mm_30dps-run3", "8mm_30dps-run2"]);
        assert_eq!(end, SessionEnd::Finished);
        assert!(out.contains("the grid is done: all 3 runs"), "{out}");
        let state = HardwareState::load(&dir).unwrap();
        let r3 = state
            .runs
            .iter()
            .find(|r| r.key == "8mm_30dps-run3")
            .unwrap();
        assert_eq!(r3.success, Some(false));
        assert_eq!(r3.max_rolling_angle_deg, Some(200.0));
        assert_eq!(state.runs.len(), 3);

        // A grid already done asks nothing.
        let (end, _, ran) = session(&dir, &g, "");
        assert_eq!((end, ran.len()), (SessionEnd::Finished, 0));
    }

    #[test]
    fn a_run_that_cannot_start_is_offered_again_and_a_bad_state_file_is_refused() {
        let dir = kit::dir::temp_dir("exp-hw2");
        let mut out = Vec::new();
        let mut tries = 0;
        let end = run_session(
            &grid(1),
            &setup(),
            &dir,
            "\n\n\n".as_bytes(),
            &mut out,
            |s| {
                tries += 1;
                if tries == 1 {
                    Err(ExperimentError::State {
                        path: "port".into(),
                        problem: "no board".into(),
                    })
                } else {
                    Ok(report_of(s))
                }
            },
            |_| Ok(()),
        )
        .unwrap();
        let out = String::from_utf8(out).unwrap();
        assert_eq!(tries, 2);
        assert_eq!(end, SessionEnd::Finished);
        assert!(
            out.contains("error: 8mm_30dps-run1: port: no board"),
            "{out}"
        );
        std::fs::write(dir.join(STATE_FILE), "{\"version\": 7, \"runs\": []}").unwrap();
        let e = HardwareState::load(&dir).unwrap_err().to_string();
        assert!(e.contains("version 7"), "{e}");
        std::fs::write(dir.join(STATE_FILE), "[1, 2]").unwrap();
        let e = HardwareState::load(&dir).unwrap_err().to_string();
        assert!(e.contains("not a state file"), "{e}");
    }

    /// The operator's answers, one line per read, noting before each how
    /// many runs the state file holds (what a Ctrl-C at that prompt keeps).
    struct Operator {
        dir: PathBuf,
        lines: std::collections::VecDeque<&'static str>,
        saved_at_read: std::rc::Rc<std::cell::RefCell<Vec<usize>>>,
    }

    impl std::io::Read for Operator {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let saved = HardwareState::load(&self.dir).map_or(0, |s| s.runs.len());
            self.saved_at_read.borrow_mut().push(saved);
            let Some(line) = self.lines.pop_front() else {
                return Ok(0);
            };
            buf[..line.len()].copy_from_slice(line.as_bytes());
            Ok(line.len())
        }
    }

    #[test]
    fn a_run_is_saved_before_its_angle_is_asked_and_an_unfinished_one_is_not_done() {
        let dir = kit::dir::temp_dir("exp-hw3");
        let saved_at_read = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
        let operator = Operator {
            dir: dir.to_path_buf(),
            // Run 1 (stopped by the operator), run 1 again (completes),
            // then the angle prompt, where input ends as at a Ctrl-C.
            lines: ["\n", "\n"].into(),
            saved_at_read: saved_at_read.clone(),
        };
        let mut out = Vec::new();
        let mut tries = 0;
        let end = run_session(
            &grid(2),
            &setup(),
            &dir,
            std::io::BufReader::new(operator),
            &mut out,
            |s| {
                tries += 1;
                Ok(report_ending(
                    s,
                    if tries == 1 { "Stopped" } else { "Completed" },
                ))
            },
            |_| Ok(()),
        )
        .unwrap();
        let out = String::from_utf8(out).unwrap();
        assert_eq!(end, SessionEnd::Quit { left: 1 });
        assert!(
            out.contains("8mm_30dps-run1: Stopped: not done (not in the tables; its report is runs/8mm_30dps-run1-not-completed.json); the run is offered again"),
            "{out}"
        );
        assert!(dir.join("runs/8mm_30dps-run1-not-completed.json").is_file());
        // Reads: the first run's prompt (nothing saved), its retry's (the
        // stopped run not saved), the angle prompt (the run saved already),
        // run 2's prompt.
        assert_eq!(*saved_at_read.borrow(), [0, 0, 1, 1], "{out}");
        let state = HardwareState::load(&dir).unwrap();
        assert_eq!(state.runs.len(), 1);
        assert_eq!(state.runs[0].end, "Completed");
        assert_eq!(state.runs[0].success, None, "not measured");
        assert!(dir.join("runs/8mm_30dps-run1.json").is_file());
    }

    #[test]
    fn a_stopped_run_in_an_older_state_file_is_offered_again() {
        let dir = kit::dir::temp_dir("exp-hw5");
        let g = grid(2);
        let specs = g.runs();
        let mut state = HardwareState::load(&dir).unwrap();
        let mut stopped =
            RunOutcome::new(&specs[0], None, &report_of(&specs[0]), "runs/x.json", None);
        stopped.end = "Stopped".into();
        state.record(stopped);
        state.record(RunOutcome::new(
            &specs[1],
            None,
            &report_of(&specs[1]),
            "runs/y.json",
            None,
        ));
        state.save(&dir).unwrap();
        let (end, out, ran) = session(&dir, &g, "\n\n");
        assert!(out.contains("1 of 2 runs done"), "{out}");
        assert_eq!(ran, ["8mm_30dps-run1"]);
        assert_eq!(end, SessionEnd::Finished);
        let state = HardwareState::load(&dir).unwrap();
        assert!(state.runs.iter().all(|r| r.end == "Completed"), "{state:?}");
    }

    #[test]
    fn quitting_before_any_run_says_nothing_was_saved_and_a_simulated_dir_is_refused() {
        let dir = kit::dir::temp_dir("exp-hw4");
        let (end, out, _) = session(&dir, &grid(1), "q\n");
        assert_eq!(end, SessionEnd::Quit { left: 1 });
        assert!(
            out.contains(
                "stopped with 1 of 1 runs not done; no run is finished, so nothing was saved"
            ),
            "{out}"
        );
        assert!(!out.contains("resumes the grid ("), "{out}");
        assert!(state_file(&dir).is_none());
        check_dir(&dir, &setup()).unwrap();
        write(&dir, EXPERIMENT_FILE, "{}").unwrap();
        let e = check_dir(&dir, &setup()).unwrap_err().to_string();
        assert!(
            e.contains("holds a simulated grid (experiment.json, no state.json)"),
            "{e}"
        );
        assert!(e.contains("give it another --out"), "{e}");
        // With a state file it is a robot's grid, if the file is one.
        std::fs::write(dir.join(STATE_FILE), "{}").unwrap();
        let e = check_dir(&dir, &setup()).unwrap_err().to_string();
        assert!(
            e.contains("state.json: not a state file of rdbd experiment"),
            "{e}"
        );
        HardwareState::load(&dir.join("none"))
            .unwrap()
            .save(&dir)
            .unwrap();
        check_dir(&dir, &setup()).unwrap();
        // A file no grid wrote is refused by name, and left alone.
        std::fs::write(dir.join("notes.txt"), "mine").unwrap();
        let e = check_dir(&dir, &setup()).unwrap_err().to_string();
        assert!(e.contains("notes.txt, which no grid"), "{e}");
        assert_eq!(
            std::fs::read_to_string(dir.join("notes.txt")).unwrap(),
            "mine"
        );
    }
}
