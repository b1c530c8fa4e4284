//! rdb-log: `rdb-log [--out-dir runs/]` records every run into one MCAP file
//! and prints its path alone on stdout when the run ends (the log, through
//! tracing, goes to stderr); `rdb-log export RUN.mcap --csv OUT.csv`;
//! `rdb-log recover FILE.part [--out FILE.mcap]`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use clap::{Parser, Subcommand};
use logging::LogFormat;
use rdb_log::receive::{run_logger, LogOptions};
use rdb_log::recorder::RecorderConfig;
use rdb_log::recover::{parse_part_name, process_alive, RecoverError, RecoverOptions};

#[derive(Parser, Debug)]
#[command(version, about = "Record rdbd's runs into MCAP files (one per run)")]
struct Cli {
    /// Directory of the run files (created if missing; refused at start if
    /// it cannot be written). The unfinished files of rdb-log processes that
    /// are gone are recovered in it at start.
    #[arg(long, default_value = "runs")]
    out_dir: PathBuf,
    /// Service prefix (default: $RDB_IPC_PREFIX or "rdb").
    #[arg(long)]
    prefix: Option<String>,
    /// Exit after the first run file is finished.
    #[arg(long)]
    once: bool,
    /// Poll period of the subscription, ms, 1 to 50 (1..=5 keeps 1 kHz without loss).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=50))]
    poll_ms: u64,
    /// Log format on stderr: text, or json (one object per line). RUST_LOG filters.
    #[arg(long, global = true, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Convert a run file to CSV: one row per cycle, named columns.
    Export {
        /// The run file.
        run: PathBuf,
        /// Output CSV.
        #[arg(long)]
        csv: PathBuf,
    },
    /// Finish a `.part` run file left by a killed rdb-log (or a full disk):
    /// every complete message, the run's documents, and where it stopped,
    /// into a new finished file. Prints the finished file's path. Without
    /// --out the `.part` is removed once that file is written whole; a file
    /// not named `.part` (a finished `.mcap`) is refused.
    Recover {
        /// The unfinished file (`.run_<id>_<pid>.mcap.part`).
        part: PathBuf,
        /// Output, never overwritten; the `.part` is kept [default: the finished run's name,
        /// beside the file, and the `.part` removed].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Keep the `.part` (without --out it is removed once the output is written).
        #[arg(long)]
        keep: bool,
    },
}

fn main() -> ExitCode {
    let cli: Cli = cmdline::parse();
    logging::init(cli.log_format);
    return_large_blocks_to_the_system();
    ipc::route_iceoryx2_log();
    match try_main(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // `rdb-log export RUN --csv /dev/stdout | head`: the reader has all it wanted.
        Err(e) if files::is_closed_pipe(e.as_ref()) => ExitCode::SUCCESS,
        Err(e) if refused(e.as_ref()) => {
            tracing::error!(error = %e, "rdb-log refused its arguments: nothing written");
            ExitCode::from(2)
        }
        Err(e) => {
            tracing::error!(error = %e, "rdb-log failed");
            ExitCode::FAILURE
        }
    }
}

/// Arguments refused before any file is written (exit 2, as a usage
/// error): an output that is the input, a file to recover that is not a
/// `.part`, is still being written, or an --out that exists.
fn refused(e: &(dyn std::error::Error + 'static)) -> bool {
    matches!(
        e.downcast_ref::<rdb_log::read::ReadError>(),
        Some(rdb_log::read::ReadError::CsvIsInput { .. })
    ) || matches!(
        e.downcast_ref::<RecoverError>(),
        Some(
            RecoverError::NotPart { .. } | RecoverError::InUse { .. } | RecoverError::Exists { .. }
        )
    )
}

/// Blocks of 128 KiB and more (each file's chunk index, chunk buffers) get
/// mappings of their own and go back to the system when freed. By default
/// glibc raises this threshold to the largest block freed, after which such
/// blocks come from the heap and stay resident when freed: rdb-log, which
/// lives through many runs, grew by a step at each new file, 1 MiB over an
/// hour's soak (docs/operating.md, "Soak").
fn return_large_blocks_to_the_system() {
    #[cfg(target_env = "gnu")]
    {
        // SAFETY: mallopt only sets a tunable of glibc's allocator; it takes
        // the allocator's own lock and is called once, at start.
        let set = unsafe { nix::libc::mallopt(nix::libc::M_MMAP_THRESHOLD, 128 * 1024) };
        if set == 0 {
            tracing::warn!(
                "mallopt(M_MMAP_THRESHOLD) refused: memory freed after a run may stay resident"
            );
        }
    }
}

fn try_main(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    if let Some(Cmd::Export { run, csv }) = &cli.cmd {
        let rows = rdb_log::read::export_csv(run, csv)?;
        tracing::info!(rows, run = %run.display(), path = %csv.display(), "CSV written");
        return Ok(());
    }
    if let Some(Cmd::Recover { part, out, keep }) = &cli.cmd {
        return Ok(recover(part, out.clone(), *keep)?);
    }
    let prefix = match &cli.prefix {
        Some(p) => ipc::ServicePrefix::new(p)?,
        None => ipc::ServicePrefix::from_env()?,
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .map_err(|e| format!("installing the SIGINT/SIGTERM handler: {e}"))?;
    }
    tracing::info!(
        state = %prefix.state(),
        events = %prefix.events(),
        out_dir = %cli.out_dir.display(),
        "recording"
    );
    let opts = LogOptions {
        prefix,
        recorder: RecorderConfig::new(cli.out_dir.clone()),
        poll: Duration::from_millis(cli.poll_ms),
        once: cli.once,
    };
    // stdout: the path alone, for scripts; the recorder logs the details.
    let stats = run_logger(opts, stop, |s| print_path(&s.path))?;
    tracing::info!(
        states = stats.states,
        events = stats.events,
        runs = stats.runs,
        lost = stats.lost,
        max_batch = stats.max_batch,
        "stopped"
    );
    Ok(())
}

/// Prints a finished file's path alone on stdout. The file is finished
/// whether or not anyone reads its name: a reader that has gone (`rdb-log |
/// head -1`) does not stop the recording, another failure is logged.
fn print_path(path: &std::path::Path) {
    if let Err(e) = files::outln!("{}", path.display()) {
        if !files::is_closed_pipe(&e) {
            tracing::warn!(error = %e, path = %path.display(), "cannot print the file's path on stdout");
        }
    }
}

/// `rdb-log recover`: refuses the file of a living process (it may still be
/// written), prints the finished file's path.
fn recover(part: &std::path::Path, out: Option<PathBuf>, keep: bool) -> Result<(), RecoverError> {
    let name = part.file_name().and_then(|n| n.to_str()).unwrap_or("");
    if let Some(p) = parse_part_name(name) {
        if p.pid != std::process::id() && process_alive(p.pid) {
            return Err(RecoverError::InUse {
                path: part.to_owned(),
                pid: p.pid,
            });
        }
    }
    // With --out the input stays: the user named where the result goes,
    // not that the original may go.
    let opts = RecoverOptions {
        keep_part: keep || out.is_some(),
        out,
    };
    let r = rdb_log::recover::recover(part, &opts)?;
    if let Some(aside) = &r.set_aside {
        tracing::error!(
            from = %part.display(),
            set_aside = %aside.display(),
            damage = %r.stopped_at,
            "the file is damaged: what could be read is recovered, the file is set aside whole"
        );
    }
    match &r.out {
        Some(path) => {
            tracing::info!(
                from = %part.display(),
                path = %path.display(),
                states = r.states,
                last_cycle = ?r.last_cycle,
                stopped_at = %r.stopped_at,
                "recovered"
            );
            print_path(path);
        }
        None => tracing::warn!(
            from = %part.display(),
            stopped_at = %r.stopped_at,
            "nothing to recover: no complete message"
        ),
    }
    Ok(())
}
