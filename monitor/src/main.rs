//! rdb-mon: `rdb-mon` (terminal UI), `rdb-mon --print` (one line per 100 ms),
//! `rdb-mon --send pause|resume|stop|estop|kp=VALUE[@JOINT]` (one request).
//!
//! It logs through rdb-logging (stderr; [`LOGGING_HELP`] says where the
//! UI's log goes): its own losses and staleness, its control requests and
//! their answers. rdbd's events are rdbd's log; here they are debug lines.

use std::fs::{File, OpenOptions};
use std::io::{IsTerminal, Seek, SeekFrom, Write};
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Parser;
use ipc::{
    try_response, ControlClient, ControlKind, ControlRequest, EventKind, Mode, PendingControl,
    RunEndReason, ServicePrefix, SubscribeOptions, JOINT_ALL,
};
use logging::LogFormat;
use nix::sys::memfd::{memfd_create, MFdFlags};
use nix::unistd::{dup, dup2_stderr};
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use rdb_mon::app::{describe, Action, Keys};
use rdb_mon::model::{Change, Model, Watch};
use rdb_mon::{print, ui};
use tracing::{debug, error, info, warn};

/// Where the log goes (the end of `--help`).
const LOGGING_HELP: &str = "\
Logging: on stderr, filtered by RUST_LOG (default info), as --log-format text
or json. --print and --send log to stderr as they run. The UI owns the
terminal, so while it is up its log is held back (in memory) and written to
stderr when it closes, or, with --log-file FILE, appended to FILE as it
happens (follow it with `tail -f FILE` in another terminal).";

/// The longest plot window: 600 s at up to 200 points a second is 120 000
/// points held and drawn (a window of days would grow without bound).
const MAX_WINDOW_S: f64 = 600.0;

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Live monitor of rdbd (attach and detach at will)",
    after_help = LOGGING_HELP
)]
struct Cli {
    /// Service prefix (default: $RDB_IPC_PREFIX or "rdb").
    #[arg(long)]
    prefix: Option<String>,
    /// No UI: print one status line every 100 ms (format: docs/ipc.md).
    #[arg(long)]
    print: bool,
    /// With --print: exit after this many seconds.
    #[arg(long, value_parser = cmdline::positive)]
    duration: Option<f64>,
    /// Plot window, seconds (up to 600: the history is held in memory).
    #[arg(long, default_value_t = 10.0, value_parser = cmdline::in_range(0.0, true, MAX_WINDOW_S))]
    window: f64,
    /// Kp step of +/-, 0.001 to 1 (0.1 = 10 %: + multiplies Kp by 1.1, - divides it by 1.1).
    #[arg(long, default_value_t = 0.1, value_parser = cmdline::in_range(0.001, false, 1.0))]
    kp_step: f64,
    /// Send one request and print the answer: pause, resume, stop, estop,
    /// kp=VALUE (all joints) or kp=VALUE@J (joint 1..3).
    #[arg(long)]
    send: Option<String>,
    /// Log as `text` (coloured on a terminal) or `json` (one object per line).
    #[arg(long, value_name = "FORMAT", default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    /// UI only: append the log to FILE while the UI is up, instead of holding
    /// it back until the UI closes.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["print", "send"])]
    log_file: Option<PathBuf>,
}

/// While the UI owns the terminal, stderr (where the log writes) points at a
/// file instead: `--log-file`, appended to as it happens, or an in-memory
/// file whose contents go to the real stderr on drop. Dropping restores
/// stderr, also while a panic unwinds, so a panic message is replayed after
/// the terminal is restored.
struct StderrAside {
    real: OwnedFd,
    held: Option<File>,
}

impl StderrAside {
    fn new(log_file: Option<&Path>) -> Result<StderrAside, String> {
        let (file, held) = match log_file {
            Some(p) => {
                let f = OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(p)
                    .map_err(|e| format!("--log-file {}: {e}", p.display()))?;
                (f, false)
            }
            None => {
                let fd = memfd_create("rdb-mon-log", MFdFlags::MFD_CLOEXEC)
                    .map_err(|e| format!("cannot hold the log back (memfd_create): {e}"))?;
                (File::from(fd), true)
            }
        };
        let real = dup(std::io::stderr()).map_err(|e| format!("cannot save stderr: {e}"))?;
        dup2_stderr(&file).map_err(|e| format!("cannot point stderr at the log: {e}"))?;
        Ok(StderrAside {
            real,
            held: held.then_some(file),
        })
    }
}

impl Drop for StderrAside {
    fn drop(&mut self) {
        // If stderr cannot be restored there is nowhere to say so.
        if dup2_stderr(&self.real).is_err() {
            return;
        }
        if let Some(held) = self.held.as_mut() {
            let _ = held
                .seek(SeekFrom::Start(0))
                .and_then(|_| std::io::copy(held, &mut std::io::stderr()));
        }
    }
}

/// One log line per change of what the monitor sees.
fn log_changes(watch: &mut Watch, model: &Model, now_ns: u64) {
    watch.look(model, now_ns, |c| match c {
        Change::Stale => {
            warn!("STALE: no sample from rdbd within 100 ms (is it running on this prefix?)")
        }
        Change::Live => info!("samples arriving"),
        Change::Lost(n) => warn!(
            cycles = n,
            total = model.tracker.lost,
            "this monitor missed cycles (its queue overflowed)"
        ),
    });
}

/// rdbd's events as debug lines (rdbd logs them itself).
fn log_event(e: &ipc::Event) {
    let (run_id, cycle, text) = (e.run_id, e.cycle, e.text());
    match e.kind() {
        Some(EventKind::Fault) => debug!(run_id, cycle, text, "rdbd: fault"),
        Some(EventKind::Message) => debug!(run_id, cycle, level = e.key, text, "rdbd: message"),
        Some(EventKind::RunStart) => debug!(run_id, trajectory = text, "rdbd: run started"),
        Some(EventKind::RunEnd) => debug!(
            run_id,
            reason = RunEndReason::from_u32(e.code).map(RunEndReason::name),
            "rdbd: run ended"
        ),
        Some(EventKind::ModeChange) => debug!(
            run_id,
            cycle,
            mode = Mode::from_u8(e.key).map(Mode::name),
            "rdbd: mode changed"
        ),
        _ => {}
    }
}

fn main() -> ExitCode {
    match try_main() {
        Ok(code) => code,
        Err(e) => {
            error!("{e}");
            ExitCode::FAILURE
        }
    }
}

fn try_main() -> Result<ExitCode, Box<dyn std::error::Error>> {
    let cli: Cli = cmdline::parse();
    let ui = !cli.print && cli.send.is_none();
    let on_terminal = std::io::stdout().is_terminal();
    // Stderr is set aside before the subscriber is made, so that it sees no
    // terminal and writes no colour codes into the file. If setting aside
    // fails, the subscriber still writes to the real stderr, which then shows
    // the error.
    let aside = (ui && on_terminal).then(|| StderrAside::new(cli.log_file.as_deref()));
    logging::init(cli.log_format);
    ipc::route_iceoryx2_log();
    let _aside = aside.transpose()?;
    if ui && !on_terminal {
        return Err("the UI needs a terminal on stdout: use --print or --send in scripts".into());
    }
    let prefix = match &cli.prefix {
        Some(p) => ServicePrefix::new(p)?,
        None => ServicePrefix::from_env()?,
    };
    let (node, _) = ipc::create_node("rdb-mon")?;
    if let Some(req) = &cli.send {
        let request = parse_send(req)?;
        return send_one(ipc::control_client(&node, &prefix), &prefix, req, request);
    }
    // A full state service leaves the UI its e-stop (issue 18): it starts
    // without the state; --print, which has no e-stop, fails.
    let (states, state_full) =
        match ipc::state_subscriber(&node, &prefix, SubscribeOptions::STATE_MONITOR) {
            Ok(s) => (Some(s), None),
            Err(e) => match rdb_mon::app::state_full(&prefix.state(), &e.to_string()) {
                Some(why) if ui => {
                    warn!("{why}: e-stop only");
                    (None, Some(why))
                }
                why => {
                    let why = why.unwrap_or_else(|| e.to_string());
                    return Err(format!("{why}; `rdb-mon --send estop` still stops the run").into());
                }
            },
        };
    // --print always has the state here: a refusal ended it above.
    if let Some(states) = states.as_ref().filter(|_| cli.print) {
        info!(prefix = prefix.as_str(), "attached");
        let stop = Arc::new(AtomicBool::new(false));
        {
            let stop = stop.clone();
            ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
                .map_err(|e| format!("installing the SIGINT/SIGTERM handler: {e}"))?;
        }
        let mut model = Model::new(cli.window);
        let mut watch = Watch::default();
        let t0 = Instant::now();
        let mut next = t0;
        let out = std::io::stdout();
        while !stop.load(Ordering::SeqCst) {
            if cli
                .duration
                .is_some_and(|d| t0.elapsed().as_secs_f64() >= d)
            {
                break;
            }
            states.drain(|s| model.push(s))?;
            next += Duration::from_millis(100);
            let now = ipc::monotonic_ns();
            log_changes(&mut watch, &model, now);
            let line = print::line(&model, now);
            let mut o = out.lock();
            if writeln!(o, "{line}").and_then(|_| o.flush()).is_err() {
                break; // stdout closed (e.g. `| head`)
            }
            drop(o);
            // Keep draining while waiting so the queue never overflows.
            while Instant::now() < next {
                states.drain(|s| model.push(s))?;
                std::thread::sleep(
                    Duration::from_millis(5).min(next.saturating_duration_since(Instant::now())),
                );
            }
        }
        return Ok(ExitCode::SUCCESS);
    }
    let events = ipc::event_subscriber(&node, &prefix, SubscribeOptions::EVENTS)?;
    // Without a control client the monitor still watches, and still e-stops.
    let client = ipc::control_client(&node, &prefix)
        .inspect_err(|e| warn!("{}", control_unavailable(&prefix, e)))
        .map_err(|e| control_unavailable(&prefix, &e));
    let estop_only = state_full.map(|why| {
        rdb_mon::app::estop_only_lines(&why, client.as_ref().map(|_| ()).map_err(String::as_str))
    });
    if estop_only.is_none() {
        info!(prefix = prefix.as_str(), "attached");
    }
    tui(
        &cli,
        &prefix,
        states.as_ref(),
        estop_only.as_deref(),
        &events,
        client,
    )?;
    Ok(ExitCode::SUCCESS)
}

fn parse_send(s: &str) -> Result<ControlRequest, String> {
    let id = ipc::monotonic_ns();
    Ok(match s {
        "pause" => ControlRequest::new(id, ControlKind::Pause),
        "resume" => ControlRequest::new(id, ControlKind::Resume),
        "stop" => ControlRequest::new(id, ControlKind::Stop),
        "estop" => ControlRequest::new(id, ControlKind::EStop),
        s if s.starts_with("kp=") => {
            let v = &s[3..];
            let (val, joint) = match v.split_once('@') {
                Some((val, j)) => {
                    let j: u8 = j
                        .parse()
                        .map_err(|_| format!("bad joint in {s:?} (1..3)"))?;
                    if !(1..=3).contains(&j) {
                        return Err(format!("bad joint in {s:?} (1..3)"));
                    }
                    (val, j - 1)
                }
                None => (v, JOINT_ALL),
            };
            let value: f32 = val.parse().map_err(|_| format!("bad Kp value in {s:?}"))?;
            ControlRequest::set_kp(id, joint, value)
        }
        _ => {
            return Err(format!(
                "unknown request {s:?}: pause, resume, stop, estop, kp=V[@J]"
            ))
        }
    })
}

/// Why this monitor has no control client ([`rdb_mon::app::control_unavailable`]).
fn control_unavailable(prefix: &ServicePrefix, e: &ipc::IpcError) -> String {
    rdb_mon::app::control_unavailable(&prefix.control(), &e.to_string())
}

/// The e-stop that no number of control clients can block: SIGUSR1 to the
/// rdbd that holds `prefix`, logged with `why` control could not carry it.
/// Returns its pid.
fn estop_by_signal(prefix: &ServicePrefix, why: &str) -> Result<u32, String> {
    let pid = ipc::prefix_owner(prefix)
        .map_err(|e| e.to_string())?
        .ok_or_else(|| {
            format!("no rdbd holds prefix {prefix} (is it running, as this user, on this prefix?)")
        })?;
    let target = nix::unistd::Pid::from_raw(pid as i32);
    nix::sys::signal::kill(target, ipc::ESTOP_SIGNAL)
        .map_err(|e| format!("signalling rdbd (pid {pid}): {e}"))?;
    warn!(pid, why, "e-stop sent as SIGUSR1");
    Ok(pid)
}

/// `--send`'s answer on stdout. What was sent is sent whether or not anyone
/// reads the answer, and the exit status says it too: a reader that has gone
/// (`| true`) is no error, another failure is logged.
fn print_answer(line: &str) {
    if let Err(e) = files::outln!("{line}") {
        if !files::is_closed_pipe(&e) {
            warn!(error = %e, "cannot print the answer on stdout");
        }
    }
}

/// Falls back on the signal for an e-stop that control could not deliver.
fn estop_fallback(
    prefix: &ServicePrefix,
    why: &str,
) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let pid = estop_by_signal(prefix, why)?;
    print_answer(&format!(
        "estop: sent to rdbd (pid {pid}) as SIGUSR1 ({why})"
    ));
    Ok(ExitCode::SUCCESS)
}

fn send_one(
    client: Result<ControlClient, ipc::IpcError>,
    prefix: &ServicePrefix,
    s: &str,
    req: ControlRequest,
) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let estop = req.kind() == Some(ControlKind::EStop);
    let mut client = match client {
        Ok(c) => c,
        Err(e) if estop => return estop_fallback(prefix, &control_unavailable(prefix, &e)),
        Err(e) => {
            return Err(format!(
                "{s}: {}",
                control_unavailable(prefix, &e).replace("the e-stop", "`rdb-mon --send estop`")
            )
            .into())
        }
    };
    debug!(request = s, id = req.id, "sending");
    match client.request(req, Duration::from_secs(1)) {
        Ok(Some(r)) if estop && !r.is_accepted() && r.reason == ipc::RejectReason::Busy as u8 => {
            estop_fallback(prefix, &describe(s, &r))
        }
        Ok(Some(r)) => {
            print_answer(&describe(s, &r));
            Ok(if r.is_accepted() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Ok(None) if estop => estop_fallback(prefix, "control gave no answer within 1 s"),
        Ok(None) => {
            print_answer(&format!(
                "{s}: no answer within 1 s (is rdbd running on this prefix?)"
            ));
            Ok(ExitCode::from(2))
        }
        Err(e) if estop => estop_fallback(prefix, &e.to_string()),
        Err(e) => Err(e.into()),
    }
}

struct Pending {
    label: &'static str,
    handle: PendingControl,
    sent: Instant,
    estop: bool,
}

/// The TUI's e-stop by signal, as its status line tells it.
fn estop_status(prefix: &ServicePrefix, why: &str) -> String {
    match estop_by_signal(prefix, why) {
        Ok(pid) => {
            format!("E-STOP: sent to rdbd (pid {pid}) as SIGUSR1 ({why})")
        }
        Err(e) => {
            error!("E-STOP not sent: {e}");
            format!("E-STOP NOT SENT: {e}")
        }
    }
}

fn tui(
    cli: &Cli,
    prefix: &ServicePrefix,
    states: Option<&ipc::StateSubscriber>,
    estop_only: Option<&[String]>,
    events: &ipc::EventSubscriber,
    mut client: Result<ControlClient, String>,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut model = Model::new(cli.window);
    let mut watch = Watch::default();
    let mut keys = Keys::new(cli.kp_step as f32);
    let mut pending: Vec<Pending> = Vec::new();
    // An e-stop-only screen says it already.
    let mut status = match estop_only {
        Some(_) => String::new(),
        None => client.as_ref().err().cloned().unwrap_or_default(),
    };
    let mut terminal = ratatui::init();
    let result = (|| -> Result<(), Box<dyn std::error::Error>> {
        loop {
            if let Some(states) = states {
                states.drain(|s| model.push(s))?;
            }
            events.drain(|e| {
                model.on_event(e);
                log_event(e);
                match e.kind() {
                    Some(EventKind::Fault) | Some(EventKind::Message) => {
                        status = format!("event: {}", e.text())
                    }
                    Some(EventKind::RunStart) => status = format!("run started: {}", e.text()),
                    Some(EventKind::RunEnd) => status = "run ended".into(),
                    _ => {}
                }
            })?;
            pending.retain(|p| {
                if let Some(r) = try_response(&p.handle) {
                    status = describe(p.label, &r);
                    info!(request = p.label, accepted = r.is_accepted(), "{status}");
                    if p.estop && r.reason == ipc::RejectReason::Busy as u8 {
                        status = estop_status(prefix, &status);
                    }
                    false
                } else if p.sent.elapsed() > Duration::from_secs(1) {
                    status = format!("{}: no answer within 1 s (no rdbd?)", p.label);
                    warn!(request = p.label, "no answer within 1 s");
                    if p.estop {
                        status = estop_status(prefix, "control gave no answer within 1 s");
                    }
                    false
                } else {
                    true
                }
            });
            let now = ipc::monotonic_ns();
            if states.is_some() {
                log_changes(&mut watch, &model, now);
            }
            terminal.draw(|f| {
                ui::draw(
                    f,
                    &ui::View {
                        model: &model,
                        now_ns: now,
                        prefix: prefix.as_str(),
                        status: &status,
                        confirm_estop: keys.confirm_estop,
                        joint: keys.joint,
                        estop_only,
                    },
                )
            })?;
            if event::poll(Duration::from_millis(33))? {
                if let Event::Key(k) = event::read()? {
                    if k.kind != KeyEventKind::Press {
                        continue;
                    }
                    let c = match k.code {
                        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => 'q',
                        KeyCode::Char(c) => c,
                        KeyCode::Esc => 'n',
                        _ => continue,
                    };
                    match keys.on_key(c, model.latest.map(|s| s.kp)) {
                        Action::Quit => return Ok(()),
                        Action::None => {}
                        Action::Send(label, reqs) => {
                            // All of a key's requests or none: +/- on all
                            // joints is three, and a client has at most
                            // MAX_ACTIVE_REQUESTS_PER_CLIENT unanswered, so
                            // a fast repeat sent part of them and left the
                            // joints at different gains. (An e-stop is one
                            // request and always tried.)
                            if !rdb_mon::app::all_fit(pending.len(), &reqs) {
                                warn!(
                                    request = label,
                                    unanswered = pending.len(),
                                    "not sent: earlier requests still unanswered"
                                );
                                status = format!(
                                    "{label}: not sent, {} earlier request(s) still unanswered; press again",
                                    pending.len()
                                );
                                continue;
                            }
                            for r in reqs {
                                let estop = r.kind() == Some(ControlKind::EStop);
                                let sent = match client.as_mut() {
                                    Ok(c) => c.send(r).map_err(|e| e.to_string()),
                                    Err(why) => Err(why.clone()),
                                };
                                match sent {
                                    Ok(handle) => {
                                        debug!(request = label, id = r.id, "sent");
                                        pending.push(Pending {
                                            label,
                                            handle,
                                            sent: Instant::now(),
                                            estop,
                                        })
                                    }
                                    Err(e) if estop => status = estop_status(prefix, &e),
                                    Err(e) => {
                                        warn!(request = label, error = %e, "not sent");
                                        status = format!("{label}: {e}")
                                    }
                                }
                            }
                            if status.is_empty() || !status.contains(label) {
                                status = format!("{label}: sent…");
                            }
                        }
                    }
                }
            }
        }
    })();
    ratatui::restore();
    result
}
