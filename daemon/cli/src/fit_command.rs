//! `rdbd fit`: the simulator's parameters fitted to recorded runs (the
//! `rdb-fit` crate), printed with their intervals and written as a sim.toml
//! (docs/operating.md, "Fitting the simulator to your robot"); `rdbd fit
//! --paper`: fitted to the paper's Tables 2-4 on the simulated grid
//! (`fit::paper`), the scorecard reported on held-out base seeds.

use daemon::setup;
use fit::{keys, FitOptions, FitReport, CHANNELS};
use std::path::PathBuf;
use std::process::ExitCode;

/// Fits the simulator's parameters to recorded runs: replays each
/// recording's commands into the simulator and moves the selected
/// parameters (Levenberg-Marquardt, in log space) until the simulated joint
/// angles, motor current and, on a simulator's recording, rolling angle
/// follow the recorded ones. Prints each fitted value with its 95 %
/// interval, which parameters the data cannot identify, and the error
/// before and after, on the fitted recordings and on those held out.
///
/// With --paper instead of recordings: fits to the paper's Tables 2, 3 and 4
/// on the simulated grid (rdbd experiment's runs) at the training base
/// seeds (Nelder-Mead on a continuous surrogate of the scorecard), and
/// prints the scorecard, all six targets, before and after on held-out
/// base seeds the fit never saw.
#[derive(clap::Args, Debug, Clone)]
#[command(verbatim_doc_comment)]
pub struct FitArgs {
    /// Recordings (MCAP files of rdb-log's); none with --paper.
    #[arg(value_name = "RUN.mcap")]
    files: Vec<PathBuf>,
    #[command(flatten)]
    paper: PaperArgs,
    /// The parameters to fit: dotted sim.toml keys, comma-separated, `*` and `?` as wildcards
    /// [default: the drive's friction and the carpet; with --paper also the worm's backlash,
    /// compliance and pitch radius (its running friction), the carpet pile's stiffness and the
    /// joint crossings' decrement, where the start file has them above 0].
    #[arg(long, value_name = "KEYS")]
    params: Option<String>,
    /// Write the fitted parameters as a sim.toml (the start file with the fitted values).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// The parameters to start from and keep for the others [default: the shipped ones].
    #[arg(long, value_name = "START.toml")]
    sim_config: Option<PathBuf>,
    /// Hold the last N recordings out of the fit and report the error on them.
    #[arg(long, default_value_t = 0, value_name = "N", conflicts_with = "paper")]
    hold_out: usize,
    /// The optimiser's patience: at most this many times (parameters + 1) simulations per recording and start.
    #[arg(long, default_value_t = 10, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1000), conflicts_with = "paper")]
    patience: u64,
    /// Further starts when the fit ends far above the sensors' noise (a mean square above 9):
    /// each parameter in turn divided, then multiplied, by 1.5 from the start; the first that
    /// ends below 9 stops them, the least mean square of all is the result; 0: none
    /// [default: 2 per fitted parameter].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(0..=100), conflicts_with = "paper")]
    restarts: Option<u64>,
}

/// `rdbd fit --paper`'s flags.
#[derive(clap::Args, Debug, Clone)]
struct PaperArgs {
    /// Fit to the paper's Tables 2-4 on the simulated grid instead of to recordings.
    #[arg(long)]
    paper: bool,
    /// Base seeds the fit trains on: numbers and ranges A-B, comma-separated.
    #[arg(long, value_name = "LIST", default_value = fit::paper::DEFAULT_TRAIN_SEEDS, requires = "paper")]
    train_seeds: String,
    /// Base seeds held out of the fit, on which the scorecard is reported (none of the training ones).
    #[arg(long, value_name = "LIST", default_value = fit::paper::DEFAULT_TEST_SEEDS, requires = "paper")]
    test_seeds: String,
    /// At most this many evaluations, each a whole grid per training seed (at least parameters + 1).
    #[arg(long, value_name = "N", default_value_t = fit::paper::DEFAULT_EVALUATIONS as u64, value_parser = clap::value_parser!(u64).range(1..=100_000), requires = "paper")]
    evaluations: u64,
    /// How much each table's term counts in the loss: T2=W,T3=W,T4=W, any subset (a table not
    /// named keeps 1), the loss their weighted mean [default: equal, T2=1,T3=1,T4=1].
    #[arg(long, value_name = "T2=W,T3=W,T4=W", requires = "paper")]
    weights: Option<String>,
    /// Runs per rolling cell [default: the paper's 5]; the gaits keep the paper's 10.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=i64::from(experiment::grid::MAX_RUNS)), requires = "paper")]
    runs: Option<u32>,
    /// Max. CG Offset Lengths, mm, comma-separated [default: 2,4,6,8].
    #[arg(long, value_name = "MM,...", value_delimiter = ',', requires = "paper")]
    lengths: Option<Vec<String>>,
    /// CG Offset Angle rates, °/s, comma-separated [default: 10,20,30].
    #[arg(
        long,
        value_name = "DPS,...",
        value_delimiter = ',',
        requires = "paper"
    )]
    rates: Option<Vec<String>>,
    /// Gaits of the held-out scorecard (Table 5; never fitted): flip, inchworm, or none [default: both].
    #[arg(
        long,
        value_name = "GAIT,...",
        value_delimiter = ',',
        requires = "paper"
    )]
    gaits: Option<Vec<String>>,
}

/// Why `rdbd fit` could not run; each names the file or flag.
#[derive(Debug, thiserror::Error)]
enum FitCommandError {
    #[error(transparent)]
    Setup(#[from] setup::SetupError),
    #[error(transparent)]
    Fit(#[from] fit::FitError),
    #[error("--params {0}")]
    Params(keys::KeyError),
    #[error("--sim-config {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("--out {}: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "--out {}: is the recording {} given to fit; writing the sim.toml over it would destroy \
         it: give another --out",
        out.display(),
        input.display()
    )]
    OutIsInput { out: PathBuf, input: PathBuf },
    #[error(
        "--paper fits to the paper's tables, not to recordings, but recording(s) were given ({}): give either --paper or RUN.mcap files",
        files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    PaperWithFiles { files: Vec<PathBuf> },
    #[error("no recording given: rdbd fit RUN.mcap [RUN.mcap...], or rdbd fit --paper")]
    NoFiles,
    #[error(transparent)]
    Grid(#[from] experiment::GridError),
    #[error(transparent)]
    Experiment(#[from] experiment::ExperimentError),
}

/// Runs `rdbd fit`; errors are logged and exit 2, as rdbd's own.
pub fn run(args: &FitArgs) -> ExitCode {
    match try_run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(2)
        }
    }
}

fn try_run(args: &FitArgs) -> Result<(), FitCommandError> {
    if args.paper.paper && !args.files.is_empty() {
        return Err(FitCommandError::PaperWithFiles {
            files: args.files.clone(),
        });
    }
    if !args.paper.paper && args.files.is_empty() {
        return Err(FitCommandError::NoFiles);
    }
    let start = setup::load_sim_params(args.sim_config.as_deref())?;
    let keys = match &args.params {
        Some(p) => keys::select(p).map_err(FitCommandError::Params)?,
        None if args.paper.paper => {
            let (chosen, off) = fit::paper::default_keys(&start);
            if !off.is_empty() {
                tracing::info!(
                    "fit --paper: {} left out of the default parameters: 0 in the start file \
                     (that law is off; log space cannot move it from 0: give it a positive start \
                     with --sim-config and name it in --params to fit it)",
                    off.join(", ")
                );
            }
            chosen
        }
        None => keys::select(keys::DEFAULT_SELECTION).map_err(FitCommandError::Params)?,
    };
    let start_text = match &args.sim_config {
        Some(path) => {
            files::read_to_string(path, files::CONFIG).map_err(|source| FitCommandError::Read {
                path: path.clone(),
                source,
            })?
        }
        None => sim::DEFAULT_SIM_TOML.to_string(),
    };
    if let Some(out) = &args.out {
        // Same device and inode: `./run.mcap` and a symlink to it count.
        if let Some(input) = args.files.iter().find(|f| files::same_file(f, out)) {
            return Err(FitCommandError::OutIsInput {
                out: out.clone(),
                input: input.clone(),
            });
        }
        let dir = out.parent().filter(|d| !d.as_os_str().is_empty());
        setup::check_dir_of("--out", dir.unwrap_or(std::path::Path::new(".")))?;
    }
    if args.paper.paper {
        return paper(args, keys, start_text);
    }
    tracing::info!(
        "fit: {} of {} recordings, parameters {}",
        args.files.len() - args.hold_out.min(args.files.len()),
        args.files.len(),
        keys.join(", ")
    );
    let restarts = args.restarts.map_or(2 * keys.len(), |n| n as usize);
    let options = FitOptions {
        keys,
        start,
        hold_out: args.hold_out,
        patience: args.patience as usize,
        restarts,
    };
    let report = fit::fit(&args.files, &options)?;
    say(&describe(&report));
    if let Some(out) = &args.out {
        write_out(
            out,
            fit::write_sim_toml(&start_text, &report, &command_line())?,
        )?;
    }
    Ok(())
}

/// Through a temporary file and a rename: a full disk leaves an existing
/// `out` as it was, not cut short.
fn write_out(out: &std::path::Path, text: String) -> Result<(), FitCommandError> {
    use std::io::Write;
    files::write_atomically(out, |w| w.write_all(text.as_bytes())).map_err(|source| {
        FitCommandError::Write {
            path: out.to_owned(),
            source,
        }
    })?;
    say(&format!(
        "wrote {} (rdbd --sim-config {} takes it)",
        out.display(),
        out.display()
    ));
    Ok(())
}

/// `rdbd fit --paper`.
fn paper(
    args: &FitArgs,
    keys: Vec<&'static str>,
    start_text: String,
) -> Result<(), FitCommandError> {
    let a = &args.paper;
    let train_seeds = fit::paper::parse_seeds("--train-seeds", &a.train_seeds)?;
    let test_seeds = fit::paper::parse_seeds("--test-seeds", &a.test_seeds)?;
    let weights = match &a.weights {
        Some(w) => fit::paper::Weights::parse(w)?,
        None => fit::paper::Weights::default(),
    };
    let mut grid = experiment::Selection {
        runs: None,
        lengths: a.lengths.clone(),
        rates: a.rates.clone(),
        gaits: a.gaits.clone(),
        seed: None,
    }
    .apply(experiment::GridSpec::paper())?;
    grid.rolling_runs = a.runs.unwrap_or(experiment::grid::PAPER_ROLLING_RUNS);
    let options = fit::paper::PaperOptions {
        keys,
        start_text: start_text.clone(),
        grid,
        train_seeds,
        test_seeds,
        evaluations: a.evaluations as usize,
        weights,
    };
    // Refused before the paths are made and anything runs.
    let start = options.check()?;
    let robot = setup::load_robot(None)?;
    let config = setup::load_config(None)?;
    let cells = experiment::prepare(
        &options.grid,
        &robot,
        &config.config,
        model::Objective::MinArticulation,
    )?;
    let inputs = experiment::BatchInputs {
        robot: &robot,
        config: &config.config,
        calibration: &config.calibration,
        sim: start,
        cells: &cells,
    };
    tracing::info!(
        "fit --paper: parameters {}; training base seeds {train:?}, held out {test:?}; \
         {} rolling cells x {} runs per seed, at most {} evaluations; loss weights {}",
        options.keys.join(", "),
        options
            .grid
            .cells()
            .iter()
            .filter(|c| c.is_rolling())
            .count(),
        options.grid.rolling_runs,
        a.evaluations,
        options.weights,
        train = options.train_seeds,
        test = options.test_seeds,
    );
    let started = std::time::Instant::now();
    let report = fit::paper::fit_paper(&options, &inputs)?;
    say(&describe_paper(&report, started.elapsed().as_secs_f64()));
    if let Some(out) = &args.out {
        let text = fit::paper::write_paper_sim_toml(&start_text, &report, &command_line())?;
        write_out(out, text)?;
    }
    Ok(())
}

/// The `--paper` report for people: the parameters, the loss on the
/// training seeds, and the scorecard on each held-out seed before and after.
fn describe_paper(r: &fit::paper::PaperReport, seconds: f64) -> String {
    let mut s = format!(
        "rdbd fit --paper: {} evaluations on training base seeds {:?}, {} simulated runs ({}), \
         {} more for the held-out scorecards; {seconds:.0} s\n",
        r.evaluations, r.train_seeds, r.fit_runs, r.termination, r.held_out_runs
    );
    s += &format!("  {:<38} {:>12} {:>12}\n", "parameter", "start", "fitted");
    for f in &r.fitted {
        s += &format!(
            "  {:<38} {:>12.5e} {:>12.5e}   x{:.3}\n",
            f.key,
            f.start,
            f.value,
            f.value / f.start
        );
    }
    let loss = |l: &fit::paper::Loss| {
        format!(
            "{:.4} (Table 2 {:.4}, Table 3 {:.4}, Table 4 {:.4})",
            l.total, l.table2, l.table3, l.table4
        )
    };
    s += &format!(
        "  surrogate loss on the training seeds (weights {}): {} before, {} after\n",
        r.weights,
        loss(&r.loss_before),
        loss(&r.loss_after)
    );
    for h in &r.held_out {
        s += &format!("held-out base seed {}:\n", h.seed);
        for (when, card, line) in [
            ("before", &h.before, &h.line_before),
            ("after ", &h.after, &h.line_after),
        ] {
            let (met, judged) = card.count();
            s += &format!(
                "  {when}  {met} of {} targets met ({judged} judged)  in one line: {line}\n",
                card.targets.len()
            );
        }
    }
    let n = r.held_out.len();
    s += &format!(
        "summary over the {n} held-out base seeds (met at k of the seeds that judge it: before -> after):\n"
    );
    if let Some(first) = r.held_out.first() {
        for (i, t) in first.after.targets.iter().enumerate() {
            let count = |card: fn(&fit::paper::HeldOut) -> &experiment::Scorecard| {
                let judged = r
                    .held_out
                    .iter()
                    .filter(|h| card(h).targets[i].met.is_some());
                let met = judged
                    .clone()
                    .filter(|h| card(h).targets[i].met == Some(true));
                format!("{} of {}", met.count(), judged.count())
            };
            s += &format!(
                "  {:<34} {} -> {}\n",
                t.name,
                count(|h| &h.before),
                count(|h| &h.after)
            );
        }
    }
    s
}

fn say(text: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stdout().lock(), "{text}");
}

/// This process's command line, quoted where a shell would need it.
fn command_line() -> String {
    std::env::args()
        .map(|a| {
            if !a.is_empty()
                && a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_./,=*:".contains(c))
            {
                a
            } else {
                format!("'{}'", a.replace('\'', r"'\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The report for people.
fn describe(r: &FitReport) -> String {
    let mut s = format!(
        "rdbd fit: {} recording(s) fitted, {} held out; {} simulations ({})\n",
        r.fit_files.len(),
        r.held_out_files.len(),
        r.simulations,
        r.termination
    );
    if r.starts.len() > 1 {
        s += &format!(
            "  {} starts (the first ended above {} times the sensors' noise); the result is {}:\n",
            r.starts.len(),
            fit::FAR_ABOVE_NOISE,
            r.starts[r.best_start].what
        );
        for start in &r.starts {
            s += &format!(
                "    {:<44} mean square {:.4e}, {} simulations\n",
                start.what, start.cost, start.simulations
            );
        }
    }
    s += &format!(
        "  {:<38} {:>12} {:>12}   {:<27} identifiable\n",
        "parameter", "start", "fitted", "95 % interval"
    );
    for f in &r.fitted {
        let why = match (f.identifiable, f.max_correlation) {
            (true, _) => "yes".to_string(),
            (false, _) if f.log_sd.is_infinite() => {
                "NO: the data say nothing of it (no information along it)".to_string()
            }
            (false, Some((other, rho))) if rho.abs() > fit::MAX_CORRELATION => {
                format!("NO: correlated {rho:+.3} with {other}")
            }
            (false, _) => format!(
                "NO: interval wider than ±{:.0} %",
                100.0 * fit::MAX_RELATIVE_HALF_WIDTH
            ),
        };
        s += &format!(
            "  {:<38} {:>12.5e} {:>12.5e}   {:<27} {why}\n",
            f.key,
            f.start,
            f.value,
            f.interval_text()
        );
    }
    s += &format!(
        "  singular values of the scaled Jacobian: {}\n",
        r.singular_values
            .iter()
            .map(|v| format!("{v:.3e}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut errors = |name: &str, e: &fit::Errors| {
        s += &format!(
            "  error on the {name}: mean square {:.4e} before, {:.4e} after (1 = sensor noise)\n",
            e.cost_before, e.cost_after
        );
        for &(c, before, after) in &e.channels {
            let (channel, unit) = CHANNELS[c];
            s += &format!(
                "    {channel:<14} RMS {before:.4} {unit} before, {after:.4} {unit} after\n"
            );
        }
    };
    errors("fitted recordings", &r.fit_errors);
    if let Some(e) = &r.held_out_errors {
        errors("held-out recordings", e);
    }
    // NaN too: a fit that ends there followed nothing.
    let cost = r.fit_errors.cost_after;
    if cost.is_nan() || cost > fit::FAR_ABOVE_NOISE {
        s += &format!(
            "  NOTE the fit ends at {:.3e} times the sensors' noise (mean square) after {} \
             start(s): a local minimum of the residuals, or physics the simulator lacks; the \
             intervals hold only for a simulator that follows the recordings. A longer \
             recording (the rim across a joint or more), more starts (--restarts) or another \
             start (--sim-config) tells which\n",
            cost,
            r.starts.len()
        );
    }
    s
}
