//! rdb-bridge: `rdb-bridge [--listen 127.0.0.1:8765] [--allow-control]` serves
//! rdbd's live run to Foxglove over WebSocket; `rdb-bridge --runs DIR` serves
//! the recordings in DIR instead, with playback control. It prints the address clients
//! connect to (`ws://HOST:PORT`) alone on stdout once it listens; the log,
//! through tracing, goes to stderr.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use clap::Parser;
use logging::LogFormat;
use rdb_bridge::playback::{run_playback, PlaybackOptions, LIST_SERVICE, OPEN_SERVICE};
use rdb_bridge::run::{run_bridge, BridgeOptions, DEFAULT_LISTEN};

/// What `--help` adds about the address.
const LISTEN_HELP: &str = "\
Security: the WebSocket server has no authentication and no encryption. On a
loopback address (127.0.0.1, the default, any 127.x.y.z, or ::1) only this
machine's users reach it. --listen 0.0.0.0:8765 (or one interface's address)
lets every machine that can reach this one read the run as it goes, and with
--allow-control pause, resume and stop it and change Kp: open it wider only
on a lab network you trust, or reach it from elsewhere through an SSH tunnel
(ssh -L 8765:127.0.0.1:8765). With 0.0.0.0 the address printed is not one
to connect to: clients use this machine's address.
There is no limit on clients: each one costs a queue and a share of the
encoding; the server (the foxglove SDK) cannot refuse one.

Slow clients: a client that cannot keep up loses its oldest messages. The
server says so only as `outbox for client ADDR full`, one line per 30 s for
all clients together; the bridge is not told per client. The `stopped` line's
dropped= counts only what the bridge's own queue dropped, not these.

Recordings: --runs DIR serves rdb-log's runs in DIR (*.mcap; damaged or cut
files are skipped with a warning) instead of the live run, with Foxglove's
playback bar: play, pause, seek and speed over the run's time range. One run
at a time (the newest, or --run NAME); the services /rdb/runs/list and
/rdb/runs/open {\"run\": NAME} list and switch them (switching restarts the
server on the same port: clients reconnect). The playback is shared by all
clients.";

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Serve rdbd's live run, or its recordings (--runs), to Foxglove (WebSocket, the MCAP files' channels)",
    after_help = LISTEN_HELP
)]
struct Cli {
    /// Address and port to listen on (port 0: any free port; the address is
    /// printed). Anything but a loopback address (127.0.0.0/8, ::1) opens the
    /// run to the network: see below.
    #[arg(long, value_name = "ADDR", default_value = DEFAULT_LISTEN)]
    listen: String,
    /// Service prefix (default: $RDB_IPC_PREFIX or "rdb").
    #[arg(long)]
    prefix: Option<String>,
    /// Offer pause, resume, stop and set_kp to Foxglove clients (Foxglove
    /// services under /rdb/control/); rdbd validates each as it does rdb-mon's.
    #[arg(long)]
    allow_control: bool,
    /// Poll period of the subscription, ms, 1 to 50 (1..=5 keeps 1 kHz
    /// without loss).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=50))]
    poll_ms: u64,
    /// Serve the recordings in DIR (rdb-log's *.mcap) with playback control,
    /// not the live run.
    #[arg(long, value_name = "DIR", conflicts_with = "allow_control")]
    runs: Option<PathBuf>,
    /// With --runs: the recording to open first (its file name, `.mcap`
    /// optional); default: the newest.
    #[arg(long, value_name = "NAME", requires = "runs")]
    run: Option<String>,
    /// Log format on stderr: text, or json (one object per line). RUST_LOG filters.
    #[arg(long, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
}

fn main() -> ExitCode {
    let cli: Cli = cmdline::parse();
    logging::init(cli.log_format);
    ipc::route_iceoryx2_log();
    match try_main(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!(error = %e, "rdb-bridge failed");
            ExitCode::FAILURE
        }
    }
}

/// `--listen`'s value as an address, or an error that says what it takes.
fn listen_addr(s: &str) -> Result<SocketAddr, String> {
    s.parse().map_err(|_| {
        format!("--listen {s:?}: not an address and port (e.g. 127.0.0.1:8765, 0.0.0.0:8765, [::1]:8765)")
    })
}

fn try_main(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    let listen = listen_addr(&cli.listen)?;
    if let Some(runs) = cli.runs {
        return serve_recordings(PlaybackOptions {
            runs,
            run: cli.run,
            listen,
        });
    }
    let prefix = match &cli.prefix {
        Some(p) => ipc::ServicePrefix::new(p)?,
        None => ipc::ServicePrefix::from_env()?,
    };
    let stop = stop_flag()?;
    let opts = BridgeOptions {
        prefix: prefix.clone(),
        listen,
        allow_control: cli.allow_control,
        poll: Duration::from_millis(cli.poll_ms),
    };
    let control = cli.allow_control;
    let stats = run_bridge(opts, stop, |addr| {
        if !addr.ip().is_loopback() {
            tracing::warn!(
                %addr,
                control,
                "listening beyond this machine: anyone who reaches this address reads the run{}",
                if control { " and can pause, stop and retune it" } else { "" }
            );
        }
        if addr.ip().is_unspecified() {
            tracing::info!(
                port = addr.port(),
                "listening on every interface: clients elsewhere connect to ws://<this machine's address>:{}",
                addr.port()
            );
        }
        tracing::info!(
            %addr,
            state = %prefix.state(),
            events = %prefix.events(),
            control,
            "serving Foxglove: Open connection, Foxglove WebSocket, ws://{addr}"
        );
        // stdout: the address alone, for scripts and tests.
        println!("ws://{addr}");
    })?;
    tracing::info!(
        states = stats.states,
        events = stats.events,
        dropped = stats.dropped,
        lost = stats.lost,
        requests = stats.requests,
        "stopped (dropped: the bridge's own queue only; what slow clients lost shows \
         only as the server's `outbox for client ADDR full` lines, one per 30 s)"
    );
    Ok(())
}

fn stop_flag() -> Result<Arc<AtomicBool>, String> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
        .map_err(|e| format!("installing the SIGINT/SIGTERM handler: {e}"))?;
    Ok(stop)
}

fn serve_recordings(opts: PlaybackOptions) -> Result<(), Box<dyn std::error::Error>> {
    let stop = stop_flag()?;
    let dir = opts.runs.clone();
    run_playback(opts, stop, |addr, runs, current| {
        if !addr.ip().is_loopback() {
            tracing::warn!(%addr, "listening beyond this machine: anyone who reaches this address reads the recordings");
        }
        tracing::info!(
            %addr,
            dir = %dir.display(),
            recordings = runs.len(),
            current = %current.name,
            "serving recordings: Open connection, Foxglove WebSocket, ws://{addr}; \
             {LIST_SERVICE} lists them, {OPEN_SERVICE} opens another"
        );
        println!("ws://{addr}");
    })?;
    tracing::info!("stopped");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The parser `main` uses (negative numbers as values).
    fn parse<const N: usize>(args: [&str; N]) -> Result<Cli, clap::Error> {
        cmdline::try_parse_from(args)
    }

    #[test]
    fn the_command_line_is_well_formed_and_listens_on_loopback_by_default() {
        cmdline::assert_command::<Cli>();
        let cli = parse(["rdb-bridge"]).unwrap();
        let addr = listen_addr(&cli.listen).unwrap();
        assert!(addr.ip().is_loopback());
        assert_eq!(addr.port(), 8765);
        assert!(!cli.allow_control);
        // The poll period: 1 to 50 ms, anything else refused by name.
        assert_eq!(
            parse(["rdb-bridge", "--poll-ms", "50"]).unwrap().poll_ms,
            50
        );
        for bad in ["0", "51", "x"] {
            let e = parse(["rdb-bridge", "--poll-ms", bad])
                .unwrap_err()
                .to_string();
            assert!(e.contains("--poll-ms"), "{bad}: {e}");
        }
        // --run needs --runs; --runs does not take --allow-control.
        assert!(parse(["rdb-bridge", "--run", "x"]).is_err());
        assert!(parse(["rdb-bridge", "--runs", "d", "--allow-control"]).is_err());
        let cli = parse(["rdb-bridge", "--runs", "d", "--run", "x"]).unwrap();
        assert_eq!(
            (cli.runs.unwrap(), cli.run.unwrap()),
            ("d".into(), "x".to_string())
        );
        let e = listen_addr("8765").unwrap_err();
        assert!(
            e.contains("--listen \"8765\"") && e.contains("0.0.0.0:8765"),
            "{e}"
        );
    }
}
