//! CLI of [`kit::fake`]: a stand-in for rdbd that publishes synthetic State
//! and events, for trying rdb-log and rdb-mon without hardware:
//!
//! ```text
//! cargo run -p rdb-test-kit --example fake-rdbd -- --seconds 10
//! ```
//!
//! On exit it prints one line: `fake-rdbd sent=N loan_failed=N send_failed=N
//! max_receivers=N missed=N last_cycle=N run_id=N control=N`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use clap::Parser;
use ipc::ServicePrefix;
use kit::fake::{run_fake, FakeOptions};

#[derive(Parser, Debug)]
#[command(about = "Publish synthetic rdbd State/Event samples")]
struct Args {
    /// Service prefix (default: $RDB_IPC_PREFIX or "rdb").
    #[arg(long)]
    prefix: Option<String>,
    /// Seconds per run.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Number of runs, back to back (each with its own run id).
    #[arg(long, default_value_t = 1)]
    runs: u32,
    /// Idle seconds between runs (no state published).
    #[arg(long, default_value_t = 0.0)]
    pause: f64,
    /// Cycle rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Trajectory name carried by RunStart.
    #[arg(long, default_value = "fake_8mm_10dps")]
    trajectory: String,
    /// Do not send RunEnd (as if the daemon died).
    #[arg(long)]
    no_run_end: bool,
    /// Set has_truth and a true φ.
    #[arg(long)]
    sim: bool,
}

fn main() {
    if let Err(e) = run() {
        eprintln!("fake-rdbd: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let a = Args::parse();
    let prefix = match &a.prefix {
        Some(p) => ServicePrefix::new(p)?,
        None => ServicePrefix::from_env()?,
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))?;
    }
    let opts = FakeOptions {
        prefix,
        seconds: a.seconds,
        runs: a.runs,
        pause: a.pause,
        rate: a.rate,
        trajectory: a.trajectory,
        no_run_end: a.no_run_end,
        sim: a.sim,
    };
    let report = run_fake(&opts, &stop)?;
    println!("{report}");
    // Let readers drain the final events before the publisher disappears.
    std::thread::sleep(Duration::from_millis(200));
    Ok(())
}
