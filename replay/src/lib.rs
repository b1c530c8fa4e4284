//! Replaying a recorded run (`rdbd --replay RUN.mcap`): the recorded board
//! samples, missed periods and operator requests fed through the unchanged
//! loop and controller, publishing as live, so rdb-mon and rdb-log attach to
//! a replay as to a run.
//!
//! - replay: the run again, at `--speed`; with `--verify`, every recomputed
//!   command, mode change and state must equal the recorded ones bit for bit
//!   ([`compare::first_state_divergence`]).
//! - what-if: with another gain, trajectory, configuration or objective, the
//!   loop runs open loop over the recorded sensors; the report says where and
//!   how much the commands diverge ([`compare::signal_diffs`]).
//! - into-sim ([`into_sim`]): the recorded commands played into the
//!   simulator, its sensors set against the recorded ones.
//!
//! Depends on rdb-daemon's loop, controller and report (unchanged, so a
//! replay is the run again) and on rdb-runfile's checked reader of the
//! recordings (not on rdb-log, the recorder); nothing depends on it but the
//! `rdbd` binary and rdb-fit. It never writes recordings (rdb-log does) and has no
//! real-time thread of its own: it paces the daemon's loop with its own
//! clock.

pub mod board;
pub mod clock;
pub mod compare;
pub mod into_sim;
pub mod load;
pub mod operator;
pub mod recording;

use board::ReplayBoard;
use clock::{ReplayClock, Speed};
use compare::{Divergence, SignalDiff};
use daemon::bus::{Bus, RingBus};
use daemon::controller::Controller;
use daemon::plan::PlanDoc;
pub use daemon::report::ReplaySummary;
use daemon::run::requests::StopSignal;
use daemon::run::{run_loop, LoopParams};
use daemon::setup::{self, LoadedConfig, SetupError};
use daemon::stats::RunStats;
use drivers::Plant;
use ipc::{Event, EventKind, MessageLevel, RunInfoKey, ServicePrefix, State};
use model::{Generator, Objective, Robot, Trajectory};
use operator::ReplayOperator;
use recording::{Recording, RecordingError};
use std::path::PathBuf;
use std::time::Instant;

/// The most revolutions a plan may ask for, as `rdbd --revolutions`.
pub const MAX_REVOLUTIONS: u32 = 100;

/// What to change in a what-if replay (all `None`: a plain replay).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WhatIf {
    pub kp: Option<f64>,
    pub trajectory: Option<String>,
    pub config: Option<PathBuf>,
    pub objective: Option<Objective>,
}

impl WhatIf {
    /// Whether anything is changed.
    pub fn any(&self) -> bool {
        *self != WhatIf::default()
    }

    /// What is changed, for people: `--kp 0.2, --traj 8mm_10dps`.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if let Some(k) = self.kp {
            parts.push(format!("--kp {k}"));
        }
        if let Some(t) = &self.trajectory {
            parts.push(format!("--traj {t}"));
        }
        if let Some(c) = &self.config {
            parts.push(format!("--config {}", c.display()));
        }
        if let Some(o) = self.objective {
            parts.push(format!("--objective {}", o.name()));
        }
        parts.join(", ")
    }
}

/// How to replay.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub file: PathBuf,
    pub speed: Speed,
    /// Check that the replay equals the recording bit for bit.
    pub verify: bool,
    pub what_if: WhatIf,
    /// Publish for readers (rdb-mon, rdb-log), or not (`--no-ipc`).
    pub ipc: Option<ServicePrefix>,
    /// The new run's id.
    pub run_id: u64,
}

/// Why a replay could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error(transparent)]
    Load(#[from] load::LoadError),
    #[error(transparent)]
    Setup(#[from] SetupError),
    #[error("{}: {what}", path.display())]
    Document { path: PathBuf, what: String },
    #[error("shared memory: {0}")]
    Ipc(#[from] ipc::IpcError),
}

impl ReplayOutcome {
    /// The report section.
    pub fn summary(&self, options: &ReplayOptions) -> ReplaySummary {
        let divergence = match (&self.verification, &self.what_if) {
            (Some(d), _) => d.clone(),
            (None, Some((d, _))) => d.clone(),
            (None, None) => None,
        };
        ReplaySummary {
            of_run: self.recording.run_id,
            file: self.recording.path.display().to_string(),
            cycles_replayed: self.replayed.len(),
            cycles_in_file: self.recording.cycles_in_file,
            cut: self.recording.cut.clone(),
            speed: options.speed.to_string(),
            wall_s: self.wall_s,
            realtime_factor: self.realtime_factor,
            verified: self
                .verification
                .as_ref()
                // A cut file verifies only what it holds: not the run.
                .map(|d| {
                    d.is_none() && self.interrupted_at.is_none() && self.recording.cut.is_none()
                }),
            divergence,
            interrupted_at_cycle: self.interrupted_at,
            what_if: options.what_if.any().then(|| options.what_if.describe()),
            signals: self.what_if.as_ref().map_or_else(Vec::new, |w| w.1.clone()),
        }
    }
}

/// What a replay did and found.
pub struct ReplayOutcome {
    pub recording: Recording,
    /// The replayed run's states, one per cycle.
    pub replayed: Vec<State>,
    pub stats: RunStats,
    /// Real time the replay took, s.
    pub wall_s: f64,
    /// Recorded run time over replay wall time.
    pub realtime_factor: f64,
    /// `--verify`: the first difference (`None`: verified; up to
    /// `interrupted_at` when that is set).
    pub verification: Option<Option<Divergence>>,
    /// The cycle at which the replay's own stop signal reached the loop:
    /// only the cycles before it are compared.
    pub interrupted_at: Option<u64>,
    /// What-if: the first command that differs, and the per-signal figures.
    pub what_if: Option<(Option<Divergence>, Vec<SignalDiff>)>,
    /// The replayed run's trajectory duration and distance (for its report).
    pub trajectory_duration_s: f64,
    pub distance_m: f64,
    /// How the replayed run ended.
    pub fault: daemon::controller::Fault,
    pub stopped: bool,
    /// What the bus did (`None` with `--no-ipc`), its thread's panic included.
    pub bus: Option<daemon::bus::BusSummary>,
}

/// The inputs of the replayed run: the recording's, or the what-if's.
struct Inputs {
    robot: Robot,
    config: LoadedConfig,
    trajectory: Trajectory,
    plan: PlanDoc,
}

fn document<'a>(
    recording: &'a Recording,
    doc: &'a Option<String>,
    name: &str,
) -> Result<&'a str, ReplayError> {
    doc.as_deref().ok_or_else(|| ReplayError::Document {
        path: recording.path.clone(),
        what: format!("the recording has no {name} document (RunInfo)"),
    })
}

/// The recorded plan's gains, by `config`'s rules.
fn check_plan_gains(
    recording: &Recording,
    config: &daemon::config::Config,
) -> Result<(), ReplayError> {
    config
        .check_plan_gains(recording.plan.kp_per_deg)
        .map_err(|e| ReplayError::Document {
            path: recording.path.clone(),
            what: format!("its plan: {e}"),
        })
}

/// Keys an rdbd before the stall handling (issue 18) did not record, each
/// with a placeholder that passes validation and the value that rdbd ran
/// with, so its recordings replay as they ran: no duty cap on the approach
/// and no re-approach after a stall, however long.
const KEYS_BEFORE_STALL_HANDLING: [(&str, &str); 3] = [
    ("control", "approach_max_duty"),
    ("safety", "stall_periods"),
    ("safety", "after_stall"),
];

fn placeholder(key: &str) -> toml::Value {
    match key {
        "approach_max_duty" => toml::Value::Float(1.0),
        "stall_periods" => toml::Value::Integer(1),
        _ => toml::Value::String("reapproach".into()),
    }
}

/// A recorded configuration. One an earlier rdbd wrote, without the stall
/// keys, gets the behaviour of that rdbd; the text stays as recorded.
fn recorded_config(text: &str, name: String) -> Result<LoadedConfig, SetupError> {
    let mut table: toml::Table = match toml::from_str(text) {
        Ok(t) => t,
        // Not TOML: the usual error names what is wrong.
        Err(_) => return setup::config_from_text(text.to_string(), name),
    };
    let mut added = Vec::new();
    for (section, key) in KEYS_BEFORE_STALL_HANDLING {
        if let Some(toml::Value::Table(t)) = table.get_mut(section) {
            if !t.contains_key(key) {
                t.insert(key.to_string(), placeholder(key));
                added.push(key);
            }
        }
    }
    if added.is_empty() {
        return setup::config_from_text(text.to_string(), name);
    }
    let mut c = setup::config_from_text(table.to_string(), name)?;
    if added.contains(&"stall_periods") {
        // Beyond the range a file may give: that rdbd never re-approached.
        c.config.safety.stall_periods = u32::MAX;
    }
    c.text = text.to_string();
    Ok(c)
}

fn inputs(recording: &Recording, what_if: &WhatIf) -> Result<Inputs, ReplayError> {
    let docs = &recording.documents;
    let robot = Robot::from_toml_str(document(recording, &docs.robot, "robot")?).map_err(|e| {
        ReplayError::Document {
            path: recording.path.clone(),
            what: format!("its robot document: {e}"),
        }
    })?;
    let mut config = match &what_if.config {
        Some(file) => {
            let c = setup::load_config(Some(file))?;
            check_plan_gains(recording, &c.config)?;
            c
        }
        None => {
            let mut c = recorded_config(
                document(recording, &docs.config, "config")?,
                format!("the config recorded in {}", recording.path.display()),
            )?;
            // The gains the run used (a `--kp` is not in the config text),
            // by the rules a run's gains follow: a NaN would play NaN duty.
            check_plan_gains(recording, &c.config)?;
            c.config.control.kp_per_deg = recording.plan.kp_per_deg;
            c
        }
    };
    if let Some(kp) = what_if.kp {
        let c = &config.config.control;
        if !(c.kp_min..=c.kp_max).contains(&kp) {
            return Err(ReplayError::Document {
                path: recording.path.clone(),
                what: format!(
                    "--kp {kp}: must be within [{}, {}] duty per degree (control.kp_min/kp_max)",
                    c.kp_min, c.kp_max
                ),
            });
        }
        config.config.control.kp_per_deg = [kp; 3];
    }
    let plan = &recording.plan;
    daemon::timing::check_period_ns(plan.period_ns).map_err(|why| ReplayError::Document {
        path: recording.path.clone(),
        what: format!("its plan: {why}"),
    })?;
    let name = what_if.trajectory.as_deref().unwrap_or(&plan.trajectory);
    let objective = match what_if.objective {
        Some(o) => o,
        None => Objective::from_name(&plan.objective).ok_or_else(|| ReplayError::Document {
            path: recording.path.clone(),
            what: format!("its plan names an unknown objective {:?}", plan.objective),
        })?,
    };
    // The generator the recorded run's path was made with: a recording from
    // before the plan named it was made by the warm-start solver.
    let generator = match &plan.path_generator {
        None => Generator::WarmStart,
        Some(g) => Generator::from_name(g).ok_or_else(|| ReplayError::Document {
            path: recording.path.clone(),
            what: format!(
                "its plan names an unknown path generator {g:?} (this rdbd knows {:?})",
                Generator::ALL.map(Generator::name)
            ),
        })?,
    };
    if !(1..=MAX_REVOLUTIONS).contains(&plan.revolutions) {
        return Err(ReplayError::Document {
            path: recording.path.clone(),
            what: format!(
                "its plan: revolutions = {}: must be within [1, {MAX_REVOLUTIONS}] (as --revolutions)",
                plan.revolutions
            ),
        });
    }
    // Not checked against the robot: the recorded run happened, and a replay
    // moves nothing.
    let trajectory =
        setup::load_generated_trajectory(name, &robot, objective, generator, plan.revolutions)
            .map_err(|e| {
                match (&what_if.trajectory, e) {
                    // The recording's own trajectory: the file is what is wrong.
                    (None, SetupError::Trajectory { name, source }) => ReplayError::Document {
                        path: recording.path.clone(),
                        what: format!("its plan's trajectory {name:?}: {source}"),
                    },
                    (_, e) => e.into(),
                }
            })?;
    let replay_plan = PlanDoc {
        trajectory: name.to_string(),
        objective: objective.name().to_string(),
        path_generator: Some(generator.name().to_string()),
        kp_per_deg: config.config.control.kp_per_deg,
        board: "replay".into(),
        replay_of_run: Some(recording.run_id),
        replay_of_file: Some(recording.path.display().to_string()),
        ..plan.clone()
    };
    Ok(Inputs {
        robot,
        config,
        trajectory,
        plan: replay_plan,
    })
}

/// The replay's bus: keeps every state and event for the comparison, and
/// publishes them for readers stamped with this host's clock now (readers
/// judge staleness by it). It waits for room rather than drop a state: a
/// replay may run faster than the bus thread publishes.
struct CaptureBus {
    inner: Option<RingBus>,
    states: Vec<State>,
    events: Vec<Event>,
}

impl Bus for CaptureBus {
    fn publish_state(&mut self, state: &State) {
        self.states.push(*state);
        if let Some(bus) = &mut self.inner {
            while bus.state_room() < daemon::bus::STATE_RING - MAX_IN_FLIGHT && !bus.abandoned() {
                std::thread::yield_now();
            }
            bus.publish_state(&State {
                t_ns: ipc::monotonic_ns(),
                ..*state
            });
        }
    }

    fn publish_event(&mut self, event: &Event) {
        self.events.push(*event);
        if let Some(bus) = &mut self.inner {
            bus.publish_event(&Event {
                t_ns: ipc::monotonic_ns(),
                ..*event
            });
        }
    }
}

/// With readers attached, "as fast as the machine goes" is capped here, and
/// at most this many states wait in the ring for the bus thread: iceoryx2
/// gives a publisher no word of a slow reader (a full queue drops its
/// oldest), so a replay must stay well inside what a reader drains. A
/// reader's queue holds 4096 states and rdb-log drains again at once when
/// busy; 250 per millisecond, published in bursts of at most 256, leaves it
/// 16 ms of slack on a loaded two-core machine (500x with a 1024 queue lost
/// cycles there, with rdb-log's writer saturated).
const MAX_SPEED_WITH_READERS: f64 = 250.0;
const MAX_IN_FLIGHT: usize = 256;

/// Replays `options.file`. Ctrl-C (`stop`) ends it early.
pub fn replay(options: &ReplayOptions, stop: &StopSignal) -> Result<ReplayOutcome, ReplayError> {
    let recording = load::load_unless_stopped(&options.file, stop)?;
    if let Some(cut) = &recording.cut {
        tracing::warn!(file = %recording.path.display(), "{cut}");
    }
    let inputs = inputs(&recording, &options.what_if)?;
    let documents =
        document_events(options, &recording, &inputs).map_err(|e| ReplayError::Document {
            path: recording.path.clone(),
            what: format!("the replay cannot start: {e}"),
        })?;
    let speed = match (options.speed, &options.ipc) {
        (Speed::Max, Some(_)) => Speed::Times(MAX_SPEED_WITH_READERS),
        (s, _) => s,
    };
    let (ring, control, bus_thread) = match &options.ipc {
        None => (None, None, None),
        Some(prefix) => {
            let (ring, control, thread) = daemon::bus::spawn_bus_thread(prefix.clone(), None)?;
            (Some(ring), Some(control), Some(thread))
        }
    };
    let mut bus = CaptureBus {
        inner: ring,
        states: Vec::with_capacity(recording.states.len()),
        events: Vec::with_capacity(recording.events.len() + 64),
    };
    publish_start(&mut bus, options, &recording, &inputs, &documents);

    let params = LoopParams {
        max_cycles: inputs.plan.max_cycles,
        cycle_limit: Some(recording.states.len() as u64),
        period_ns: inputs.plan.period_ns,
        drain_cycles: inputs.plan.drain_cycles,
        stall_seen_at_wake: inputs.plan.stall_seen_at_wake,
        ..LoopParams::new(
            inputs.config.calibration.clone(),
            &inputs.robot,
            &inputs.config.config,
            options.run_id,
        )
    };
    let mut controller = Controller::new(
        &inputs.trajectory,
        &inputs.config.config,
        &inputs.robot,
        params.period_ns,
    );
    let mut board = ReplayBoard::new(&recording.states);
    let mut clock = ReplayClock::new(
        recording
            .states
            .iter()
            .map(|s| (s.t_run_ns, s.timing.wake_latency_ns)),
        speed,
    )
    .stopped_by(stop);
    let mut operator = ReplayOperator::new(&recording.requests, control, stop);
    let mut stats = RunStats::new(params.period_ns);
    let started = Instant::now();
    run_loop(
        &mut Plant::Board(&mut board),
        &mut clock,
        &mut bus,
        &mut operator,
        &mut controller,
        &params,
        &mut stats,
    );
    let wall_s = started.elapsed().as_secs_f64();
    publish_end(&mut bus, options.run_id, &stats, &controller);
    let CaptureBus {
        inner,
        states: replayed,
        events,
    } = bus;
    drop(inner);
    let bus = bus_thread.map(daemon::bus::BusThread::finish);

    let interrupted_at = operator.interrupted_at();
    let verification = options.verify.then(|| match interrupted_at {
        None => compare::first_state_divergence(&recording.states, &replayed)
            .or_else(|| compare::first_event_divergence(&recording.events, &events)),
        // Stopped here by the user, not by the recording: what follows the
        // stop differs by design, what came before must still be equal.
        Some(at) => {
            let states_before = |s: &[State]| s.iter().take_while(|s| s.cycle < at).count();
            let events_before = |e: &[Event]| -> Vec<Event> {
                e.iter().filter(|e| e.cycle < at).copied().collect()
            };
            compare::first_state_divergence(
                &recording.states[..states_before(&recording.states)],
                &replayed[..states_before(&replayed)],
            )
            .or_else(|| {
                compare::first_event_divergence(
                    &events_before(&recording.events),
                    &events_before(&events),
                )
            })
        }
    });
    let what_if = options.what_if.any().then(|| {
        let signals = compare::signal_diffs(&recording.states, &replayed);
        (
            compare::first_command_divergence(&recording.states, &replayed, &signals),
            signals,
        )
    });
    let (fault, stopped) = (controller.fault(), controller.stopped());
    let distance_m = daemon::report::paper_distance_m(&inputs.trajectory, &inputs.robot);
    let replayed_s = replayed.len() as f64 * params.period_ns as f64 * 1e-9;
    Ok(ReplayOutcome {
        // An interrupted replay played only what it replayed.
        realtime_factor: if interrupted_at.is_some() {
            replayed_s
        } else {
            replayed_s.max(recording.duration_s())
        } / wall_s.max(1e-9),
        recording,
        replayed,
        stats,
        wall_s,
        verification,
        interrupted_at,
        what_if,
        trajectory_duration_s: inputs.trajectory.duration(),
        distance_m,
        fault,
        stopped,
        bus,
    })
}

/// `--into-sim`: the recording's commands into a simulator built from its
/// simulator document (or `sim_config`), robot, calibration and seed (or
/// `seed`).
pub fn play_recording_into_sim(
    recording: &Recording,
    sim_config: Option<&std::path::Path>,
    seed: Option<u64>,
) -> Result<into_sim::SimComparison, ReplayError> {
    let inputs = inputs(recording, &WhatIf::default())?;
    let params = match (sim_config, &recording.documents.simulator) {
        (Some(file), _) => daemon::setup::load_sim_params(Some(file))?,
        (None, Some(text)) => {
            sim::SimParams::from_toml_str(text).map_err(|e| ReplayError::Document {
                path: recording.path.clone(),
                what: format!("its simulator document: {e}"),
            })?
        }
        (None, None) => sim::SimParams::default(),
    };
    let seed = seed.or(recording.plan.seed).unwrap_or(1);
    into_sim::play_into_sim(
        &recording.states,
        params,
        &inputs.robot,
        &inputs.config.calibration,
        seed,
    )
    .map_err(|e| ReplayError::Document {
        path: recording.path.clone(),
        what: format!("the simulator did not start: {e}"),
    })
}

/// How the replay's board is named: "replay of run N (FILE)".
fn replay_board(rec: &Recording) -> String {
    format!("replay of run {} ({})", rec.run_id, rec.path.display())
}

/// The replay's documents as RunInfo events: the replayed run's, with this
/// replay's plan and board.
fn document_events(
    options: &ReplayOptions,
    rec: &Recording,
    inputs: &Inputs,
) -> Result<Vec<Event>, ipc::DocumentTooLarge> {
    let docs = [
        (RunInfoKey::Trajectory, inputs.plan.trajectory.clone()),
        (RunInfoKey::Config, inputs.config.text.clone()),
        (RunInfoKey::Robot, inputs.robot.to_toml_string()),
        (
            RunInfoKey::Version,
            concat!("rdbd ", env!("CARGO_PKG_VERSION")).to_string(),
        ),
        (RunInfoKey::Board, replay_board(rec)),
        (RunInfoKey::Plan, inputs.plan.to_toml()),
    ];
    let simulator = rec
        .documents
        .simulator
        .iter()
        .map(|s| (RunInfoKey::Simulator, s.clone()));
    let mut events = Vec::new();
    for (key, doc) in docs.into_iter().chain(simulator) {
        events.extend(Event::try_run_info(options.run_id, 0, 0, key, &doc)?);
    }
    Ok(events)
}

/// RunStart, the replayed run's `documents`, and a Message that says what
/// is replayed, so readers and recordings know.
fn publish_start(
    bus: &mut CaptureBus,
    options: &ReplayOptions,
    rec: &Recording,
    inputs: &Inputs,
    documents: &[Event],
) {
    let run_id = options.run_id;
    bus.publish_event(&daemon::live::run_start_event(
        run_id,
        &inputs.plan.trajectory,
        inputs.plan.period_ns,
        0,
    ));
    for e in documents {
        bus.publish_event(e);
    }
    let board = replay_board(rec);
    let what = if options.what_if.any() {
        format!("what-if {board} with {}", options.what_if.describe())
    } else {
        board
    };
    let mut m = Event::new(EventKind::Message, run_id, 0, 0).with_text(&what);
    m.key = MessageLevel::Info as u8;
    bus.publish_event(&m);
}

fn publish_end(bus: &mut CaptureBus, run_id: u64, stats: &RunStats, controller: &Controller) {
    let reason = daemon::live::end_reason(controller.fault(), controller.stopped());
    // No truth in a replay (a ReplayBoard is hardware to the loop): 0 mm.
    bus.publish_event(&daemon::live::run_end_event(run_id, stats, reason, 0));
}

#[cfg(test)]
mod tests {
    use super::*;
    use recording::Documents;

    /// A recording of no cycles with the shipped documents and `plan`.
    fn recording(plan: PlanDoc) -> Recording {
        Recording {
            path: "runs/bad-plan.mcap".into(),
            run_id: 5,
            states: Vec::new(),
            events: Vec::new(),
            requests: Vec::new(),
            documents: Documents {
                config: Some(setup::shipped_config_text()),
                robot: Some(Robot::default_rdb().to_toml_string()),
                plan: Some(plan.to_toml()),
                ..Documents::default()
            },
            plan,
            cycles_in_file: 0,
            cut: None,
        }
    }

    fn plan() -> PlanDoc {
        PlanDoc {
            trajectory: "flip_1".into(),
            objective: "min-articulation".into(),
            path_generator: None,
            revolutions: 1,
            kp_per_deg: [0.1; 3],
            max_cycles: None,
            period_ns: daemon::run::PERIOD_NS,
            drain_cycles: daemon::run::DRAIN_CYCLES,
            stall_seen_at_wake: true,
            board: "loopback".into(),
            seed: Some(1),
            replay_of_run: None,
            replay_of_file: None,
        }
    }

    fn refused(plan: PlanDoc) -> String {
        match inputs(&recording(plan), &WhatIf::default()) {
            Ok(_) => panic!("the plan is refused"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn a_plan_with_gains_a_config_would_refuse_is_refused_naming_the_file() {
        assert!(inputs(&recording(plan()), &WhatIf::default()).is_ok());
        for kp in [f64::NAN, f64::INFINITY, -0.1] {
            let e = refused(PlanDoc {
                kp_per_deg: [0.1, kp, 0.1],
                ..plan()
            });
            assert!(
                e.starts_with("runs/bad-plan.mcap: its plan: plan.kp_per_deg = [0.1, ")
                    && e.contains("must be within [0, 10] duty per degree"),
                "{kp}: {e}"
            );
        }
        // A damaged plan is refused whatever a what-if would replace.
        let what_if = WhatIf {
            kp: Some(0.2),
            ..WhatIf::default()
        };
        let nan = recording(PlanDoc {
            kp_per_deg: [f64::NAN; 3],
            ..plan()
        });
        assert!(inputs(&nan, &what_if).is_err());
        let e = refused(PlanDoc {
            revolutions: 0,
            ..plan()
        });
        assert!(
            e.contains("its plan: revolutions = 0: must be within [1, 100]"),
            "{e}"
        );
    }

    #[test]
    fn a_plan_names_the_generator_its_replay_rebuilds_the_path_with() {
        // None: a recording from before the key, made by the warm-start solver.
        for (recorded, replayed) in [
            (None, "warm-start"),
            (Some("warm-start"), "warm-start"),
            (Some("two-starts-lead"), "two-starts-lead"),
        ] {
            let i = inputs(
                &recording(PlanDoc {
                    path_generator: recorded.map(String::from),
                    ..plan()
                }),
                &WhatIf::default(),
            )
            .expect("replays");
            assert_eq!(
                i.plan.path_generator.as_deref(),
                Some(replayed),
                "{recorded:?}"
            );
        }
        let e = refused(PlanDoc {
            path_generator: Some("simplex".into()),
            ..plan()
        });
        assert!(
            e.starts_with(
                "runs/bad-plan.mcap: its plan names an unknown path generator \"simplex\""
            ),
            "{e}"
        );
    }

    #[test]
    fn a_config_recorded_before_the_stall_keys_replays_as_that_rdbd_ran() {
        let shipped = setup::shipped_config_text();
        let without: String = shipped
            .lines()
            .filter(|l| {
                !["approach_max_duty", "stall_periods", "after_stall"]
                    .iter()
                    .any(|k| l.starts_with(k))
            })
            .collect::<Vec<_>>()
            .join("\n");
        assert!(
            setup::config_from_text(without.clone(), "old".into()).is_err(),
            "a config file without the keys is refused"
        );
        let old = recorded_config(&without, "old".into()).unwrap();
        assert_eq!(old.config.control.approach_max_duty, 1.0);
        assert_eq!(old.config.safety.stall_periods, u32::MAX);
        assert_eq!(old.text, without, "the text stays as recorded");
        // Everything else is the file's.
        let new = recorded_config(&shipped, "new".into()).unwrap();
        assert_eq!(
            new.config,
            setup::config_from_text(shipped, "f".into()).unwrap().config
        );
        assert_eq!(old.config.control.kp_per_deg, new.config.control.kp_per_deg);
        assert_eq!(old.calibration, new.calibration);
    }

    #[test]
    fn a_plans_unknown_trajectory_is_reported_against_the_file() {
        let e = refused(PlanDoc {
            trajectory: "9mm_fast".into(),
            ..plan()
        });
        assert!(
            e.starts_with("runs/bad-plan.mcap: its plan's trajectory \"9mm_fast\": "),
            "{e}"
        );
        assert!(!e.contains("--traj"), "{e}");
        // A what-if's trajectory is the flag's.
        let what_if = WhatIf {
            trajectory: Some("9mm_fast".into()),
            ..WhatIf::default()
        };
        let e = inputs(&recording(plan()), &what_if)
            .err()
            .unwrap()
            .to_string();
        assert!(e.starts_with("--traj 9mm_fast: "), "{e}");
    }
}
