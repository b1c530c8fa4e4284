//! rdb-log: `rdb-log [--out-dir runs/]` records every run into one MCAP file
//! and prints its path when the run ends; `rdb-log export RUN.mcap --csv OUT.csv`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use clap::{Parser, Subcommand};
use rdb_log::receive::{run_logger, LogOptions};
use rdb_log::recorder::RecorderConfig;

#[derive(Parser, Debug)]
#[command(version, about = "Record rdbd's runs into MCAP files (one per run)")]
struct Cli {
    /// Directory of the run files.
    #[arg(long, default_value = "runs")]
    out_dir: PathBuf,
    /// Service prefix (default: $RDB_IPC_PREFIX or "rdb").
    #[arg(long)]
    prefix: Option<String>,
    /// Exit after the first run file is finished.
    #[arg(long)]
    once: bool,
    /// Poll period of the subscription, ms (1..=5 keeps 1 kHz without loss).
    #[arg(long, default_value_t = 1)]
    poll_ms: u64,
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
}

fn main() -> ExitCode {
    match try_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rdb-log: {e}");
            ExitCode::FAILURE
        }
    }
}

fn try_main() -> Result<(), Box<dyn std::error::Error>> {
    let cli = Cli::parse();
    if let Some(Cmd::Export { run, csv }) = &cli.cmd {
        let rows = rdb_log::read::export_csv(run, csv)?;
        eprintln!("rdb-log: wrote {rows} rows to {}", csv.display());
        return Ok(());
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
    eprintln!(
        "rdb-log: recording {} and {} into {}",
        prefix.state(),
        prefix.events(),
        cli.out_dir.display()
    );
    let opts = LogOptions {
        prefix,
        recorder: RecorderConfig::new(cli.out_dir.clone()),
        poll: Duration::from_millis(cli.poll_ms.clamp(1, 50)),
        once: cli.once,
    };
    let stats = run_logger(opts, stop, |s| {
        // stdout: the path alone, for scripts. stderr: the details.
        println!("{}", s.path.display());
        eprintln!(
            "rdb-log: run {} finished ({}): {} cycles, {} lost in {} gaps, started by {}",
            s.run_id, s.end_reason, s.states, s.lost, s.gaps, s.start_reason
        );
    })?;
    eprintln!(
        "rdb-log: {} states, {} events, {} runs, {} cycles lost, largest batch {}",
        stats.states, stats.events, stats.runs, stats.lost, stats.max_batch
    );
    Ok(())
}
