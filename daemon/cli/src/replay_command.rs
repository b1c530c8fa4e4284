//! `rdbd --replay RUN.mcap`: the command line of a replay, a what-if and
//! `--into-sim`, and how each reports.

use super::{
    install_stop_handler, new_run_id, objective, say_report_file, write_json, write_new_json, Cli,
    CliError, REPORT_NOT_WRITTEN,
};
use daemon::report::{ReportContext, RunReport};
use replay::compare::{comparison_csv, SignalDiff};
use replay::recording::Recording;
use replay::{ReplayOptions, ReplayOutcome, WhatIf};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Exit status of a `--verify` replay stopped by Ctrl-C or SIGTERM before
/// its end, or of a file that ends early (damaged, cut, a gap), without a
/// divergence before: verified up to there only.
const VERIFY_INTERRUPTED: u8 = 3;

/// Runs the replay the flags ask for; exit code 0, 1 when `--verify` found a
/// divergence, [`VERIFY_INTERRUPTED`] when it was stopped before the end,
/// [`REPORT_NOT_WRITTEN`] when the report could not be written.
pub fn run(cli: &Cli, file: &Path) -> Result<ExitCode, CliError> {
    if cli.into_sim {
        return into_sim(cli, file);
    }
    let what_if = WhatIf {
        kp: cli.kp,
        trajectory: cli.traj.clone(),
        config: cli.config.clone(),
        objective: objective(cli),
    };
    let options = ReplayOptions {
        file: file.to_owned(),
        speed: cli.speed,
        verify: cli.verify,
        what_if,
        ipc: if cli.no_ipc {
            None
        } else {
            Some(ipc::ServicePrefix::from_env().map_err(daemon::live::LiveError::from)?)
        },
        run_id: new_run_id(),
    };
    let stop = install_stop_handler()?;
    let outcome = replay::replay(&options, &stop)?;
    let summary = outcome.summary(&options);
    let mut report = RunReport::new(
        &outcome.stats,
        ReportContext {
            trajectory: &outcome.recording.plan.trajectory,
            board: format!(
                "replay of run {} ({})",
                outcome.recording.run_id,
                outcome.recording.path.display()
            ),
            run_id: options.run_id,
            end: end_text(&outcome),
            full_distance_m: outcome.distance_m,
            full_duration_s: outcome.trajectory_duration_s,
            health: drivers::LinkHealth::default(),
            realtime: daemon::rt::RtStatus::default(),
        },
    );
    report.replay = Some(summary);
    report.bus = outcome.bus.clone();
    say!("{}", replay_lines(&outcome, &options));
    say!("{report}");
    if options.what_if.any() {
        what_if_files(cli, &outcome, options.run_id)?;
    }
    let written = say_report_file(write_json(
        &cli.out_dir,
        &format!("rdbd-{}-replay.json", options.run_id),
        &report.to_json(),
    ));
    // The replay's own outcome first (as a run's): DIVERGED is 1 whether or
    // not the report could be written.
    let bus_panicked = outcome.bus.as_ref().is_some_and(|b| b.panicked.is_some());
    Ok(match (&outcome.verification, outcome.interrupted_at) {
        (Some(Some(_)), _) => ExitCode::from(1),
        _ if bus_panicked => ExitCode::from(daemon::live::BUS_PANICKED),
        _ if !written => ExitCode::from(REPORT_NOT_WRITTEN),
        (Some(None), Some(_)) => ExitCode::from(VERIFY_INTERRUPTED),
        (Some(None), None) if outcome.recording.cut.is_some() => ExitCode::from(VERIFY_INTERRUPTED),
        _ => ExitCode::SUCCESS,
    })
}

fn end_text(outcome: &ReplayOutcome) -> String {
    daemon::report::end_text(outcome.fault, outcome.stopped)
}

/// The replay's own lines, before the run report.
fn replay_lines(outcome: &ReplayOutcome, options: &ReplayOptions) -> String {
    let rec = &outcome.recording;
    let mut out = format!(
        "rdbd replay of run {} ({})\n  cycles              {} of {} in the file replayed, speed {}: {:.1} s of run in {:.3} s, {:.0}x real time",
        rec.run_id,
        rec.path.display(),
        outcome.replayed.len(),
        rec.cycles_in_file,
        options.speed,
        // A replay stopped early played only what it replayed.
        if outcome.interrupted_at.is_some() {
            outcome.replayed.len() as f64 * rec.plan.period_ns as f64 * 1e-9
        } else {
            rec.duration_s()
        },
        outcome.wall_s,
        outcome.realtime_factor
    );
    if let Some(cut) = &rec.cut {
        out.push_str(&format!("\n  stopped early       {cut}"));
    }
    match (&outcome.verification, outcome.interrupted_at) {
        (Some(None), None) if rec.cut.is_some() => out.push_str(&format!(
            "\n  verify              OK UP TO cycle {}, where the file ends early (above): equal to the recording that far, bit for bit; the rest of the run is not in the file",
            outcome.replayed.len()
        )),
        (Some(None), None) => out.push_str(
            "\n  verify              OK: every command, mode change, request and state equal to the recording, bit for bit",
        ),
        (Some(None), Some(at)) => out.push_str(&format!(
            "\n  verify              INTERRUPTED at cycle {at} (Ctrl-C or SIGTERM): verified up to cycle {at}, bit for bit; the cycles from there on not verified",
        )),
        (Some(Some(d)), _) => out.push_str(&format!("\n  verify              DIVERGED at {d}")),
        (None, _) => {}
    }
    if let Some((first, signals)) = &outcome.what_if {
        out.push_str(&format!(
            "\n  what-if             {}: {}",
            options.what_if.describe(),
            match first {
                Some(d) => format!("first divergence at {d}"),
                None => "no divergence".into(),
            }
        ));
        for s in signals {
            out.push_str(&format!("\n    {}", signal_line(s)));
        }
    }
    out
}

fn signal_line(s: &SignalDiff) -> String {
    match (s.first_cycle, s.unit) {
        (None, _) => format!("{:<14} same throughout", s.signal),
        (Some(c), "cycles") => format!(
            "{:<14} differs in {} cycles, first at cycle {c}",
            s.signal, s.max_abs
        ),
        (Some(c), unit) => format!(
            "{:<14} first at cycle {c}, max {:.3} {unit}, RMS {:.3} {unit}",
            s.signal, s.max_abs, s.rms
        ),
    }
}

/// The recorded-vs-replayed series as CSV, and the plot of them drawn by
/// `rdb-traj plot-replay` (rdbd itself links no plotting) when it is found
/// beside this executable.
fn what_if_files(cli: &Cli, outcome: &ReplayOutcome, run_id: u64) -> Result<(), CliError> {
    let stem = format!("rdbd-{run_id}-what-if");
    let csv = write_json(
        &cli.out_dir,
        &format!("{stem}.csv"),
        &comparison_csv(&outcome.recording.states, &outcome.replayed),
    )?;
    say!("  what-if series      {}", csv.display());
    let png = cli.out_dir.join(format!("{stem}.png"));
    let plotter = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.join("rdb-traj")))
        .filter(|p| p.exists())
        .unwrap_or_else(|| PathBuf::from("rdb-traj"));
    let plotted = std::process::Command::new(&plotter)
        .arg("plot-replay")
        .arg(&csv)
        .arg("--out")
        .arg(&png)
        .stdout(std::process::Stdio::null())
        .status();
    match plotted {
        Ok(s) if s.success() => say!("  what-if plot        {}", png.display()),
        _ => tracing::warn!(
            "no plot of the what-if: `rdb-traj plot-replay {} --out {}` did not run (build rdb-traj-cli)",
            csv.display(),
            png.display()
        ),
    }
    Ok(())
}

/// `--into-sim`: the recorded commands into the simulator.
fn into_sim(cli: &Cli, file: &Path) -> Result<ExitCode, CliError> {
    let recording =
        Recording::load(file).map_err(|e| CliError::Replay(replay::ReplayError::from(e)))?;
    let comparison =
        replay::play_recording_into_sim(&recording, cli.sim_config.as_deref(), cli.seed)?;
    let c = &comparison;
    let deg = |a: [f64; 3]| format!("{:.3}°, {:.3}°, {:.3}°", a[0], a[1], a[2]);
    let timing = match c.commands_timed_by_guess {
        0 => "every command on the board tick the recording gives".to_string(),
        n => format!(
            "{n} command{} guessed (the loop took several samples at once); before the first, {} of {} samples identical",
            if n == 1 { "" } else { "s" },
            c.identical_before_first_guess,
            c.compared_before_first_guess
        ),
    };
    say!(
        "rdbd replay into the simulator of run {} ({})\n  cycles              {} played, {} samples compared, {} identical{}\n  command timing      {}\n  joint error         RMS {}  max {}\n  current error RMS   motor {:.4} A, magnets {:.4} A\n  rolling angle error {}",
        recording.run_id,
        recording.path.display(),
        c.cycles,
        c.compared,
        c.identical_samples,
        if c.exact() { ": the simulator reproduces the run exactly" } else { "" },
        timing,
        deg(c.joint_error_rms_deg),
        deg(c.joint_error_max_deg),
        c.motor_current_error_rms_a,
        c.magnet_current_error_rms_a,
        match (c.rolling_angle_error_rms_deg, c.rolling_angle_error_max_deg) {
            (Some(r), Some(m)) => format!("RMS {r:.3}°, max {m:.3}°"),
            _ => "n/a (the recording has no true φ: it is not from the simulator)".into(),
        }
    );
    if let Some(cut) = &recording.cut {
        say!("  stopped early       {cut}");
    }
    let json = serde_json::to_string_pretty(&comparison).expect("serialises");
    // Named after the recorded run, so each replay of it takes a new name
    // (`-1`, `-2`…) instead of replacing the last one's report.
    let written = say_report_file(write_new_json(
        &cli.out_dir,
        &format!("rdbd-{}-into-sim", recording.run_id),
        &json,
    ));
    Ok(if written {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(REPORT_NOT_WRITTEN)
    })
}
