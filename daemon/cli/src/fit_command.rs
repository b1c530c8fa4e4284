//! `rdbd fit`: the simulator's parameters fitted to recorded runs (the
//! `rdb-fit` crate), printed with their intervals and written as a sim.toml
//! (docs/operating.md, "Fitting the simulator to your robot").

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
#[derive(clap::Args, Debug, Clone)]
#[command(verbatim_doc_comment)]
pub struct FitArgs {
    /// Recordings (MCAP files of rdb-log's).
    #[arg(required = true, value_name = "RUN.mcap")]
    files: Vec<PathBuf>,
    /// The parameters to fit: dotted sim.toml keys, comma-separated, `*` and `?` as wildcards.
    #[arg(long, value_name = "KEYS", default_value = keys::DEFAULT_SELECTION)]
    params: String,
    /// Write the fitted parameters as a sim.toml (the start file with the fitted values).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// The parameters to start from and keep for the others [default: the shipped ones].
    #[arg(long, value_name = "START.toml")]
    sim_config: Option<PathBuf>,
    /// Hold the last N recordings out of the fit and report the error on them.
    #[arg(long, default_value_t = 0, value_name = "N")]
    hold_out: usize,
    /// The optimiser's patience: at most this many times (parameters + 1) simulations per recording.
    #[arg(long, default_value_t = 10, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1000))]
    patience: u64,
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
    let keys = keys::select(&args.params).map_err(FitCommandError::Params)?;
    let start = setup::load_sim_params(args.sim_config.as_deref())?;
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
        let dir = out.parent().filter(|d| !d.as_os_str().is_empty());
        setup::check_dir_of("--out", dir.unwrap_or(std::path::Path::new(".")))?;
    }
    tracing::info!(
        "fit: {} of {} recordings, parameters {}",
        args.files.len() - args.hold_out.min(args.files.len()),
        args.files.len(),
        keys.join(", ")
    );
    let options = FitOptions {
        keys,
        start,
        hold_out: args.hold_out,
        patience: args.patience as usize,
    };
    let report = fit::fit(&args.files, &options)?;
    say(&describe(&report));
    if let Some(out) = &args.out {
        let text = fit::write_sim_toml(&start_text, &report, &command_line())?;
        std::fs::write(out, text).map_err(|source| FitCommandError::Write {
            path: out.clone(),
            source,
        })?;
        say(&format!(
            "wrote {} (rdbd --sim-config {} takes it)",
            out.display(),
            out.display()
        ));
    }
    Ok(())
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
    s += &format!(
        "  {:<38} {:>12} {:>12}   {:<27} identifiable\n",
        "parameter", "start", "fitted", "95 % interval"
    );
    for f in &r.fitted {
        let why = match (f.identifiable, f.max_correlation) {
            (true, _) => "yes".to_string(),
            (false, Some((other, rho))) if rho.abs() > fit::MAX_CORRELATION => {
                format!("NO: correlated {rho:+.3} with {other}")
            }
            (false, _) => format!(
                "NO: interval wider than ±{:.0} %",
                100.0 * fit::MAX_RELATIVE_HALF_WIDTH
            ),
        };
        s += &format!(
            "  {:<38} {:>12.5e} {:>12.5e}   {:.4e}..{:.4e}   {why}\n",
            f.key, f.start, f.value, f.low, f.high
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
    s
}
