//! rdb-mon: `rdb-mon` (terminal UI), `rdb-mon --print` (one line per 100 ms),
//! `rdb-mon --send pause|resume|stop|estop|kp=VALUE[@JOINT]` (one request).

use std::io::Write;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Parser;
use ipc::{
    try_response, ControlClient, ControlKind, ControlRequest, EventKind, PendingControl,
    ServicePrefix, SubscribeOptions, JOINT_ALL,
};
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use rdb_mon::app::{describe, Action, Keys};
use rdb_mon::model::Model;
use rdb_mon::{print, ui};

#[derive(Parser, Debug)]
#[command(version, about = "Live monitor of rdbd (attach and detach at will)")]
struct Cli {
    /// Service prefix (default: $RDB_IPC_PREFIX or "rdb").
    #[arg(long)]
    prefix: Option<String>,
    /// No UI: print one status line every 100 ms (format: docs/ipc.md).
    #[arg(long)]
    print: bool,
    /// With --print: exit after this many seconds.
    #[arg(long)]
    duration: Option<f64>,
    /// Plot window, seconds.
    #[arg(long, default_value_t = 10.0)]
    window: f64,
    /// Kp step of +/- (0.1 = 10 %).
    #[arg(long, default_value_t = 0.1)]
    kp_step: f32,
    /// Send one request and print the answer: pause, resume, stop, estop,
    /// kp=VALUE (all joints) or kp=VALUE@J (joint 1..3).
    #[arg(long)]
    send: Option<String>,
}

fn main() -> ExitCode {
    match try_main() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("rdb-mon: {e}");
            ExitCode::FAILURE
        }
    }
}

fn try_main() -> Result<ExitCode, Box<dyn std::error::Error>> {
    let cli = Cli::parse();
    let prefix = match &cli.prefix {
        Some(p) => ServicePrefix::new(p)?,
        None => ServicePrefix::from_env()?,
    };
    let (node, _) = ipc::create_node("rdb-mon")?;
    if let Some(req) = &cli.send {
        let mut client = ipc::control_client(&node, &prefix)?;
        return send_one(&mut client, req);
    }
    let states = ipc::state_subscriber(&node, &prefix, SubscribeOptions::STATE_MONITOR)?;
    if cli.print {
        let stop = Arc::new(AtomicBool::new(false));
        {
            let stop = stop.clone();
            ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
                .map_err(|e| format!("installing the SIGINT/SIGTERM handler: {e}"))?;
        }
        let mut model = Model::new(cli.window);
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
            let line = print::line(&model, ipc::monotonic_ns());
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
    let mut client = ipc::control_client(&node, &prefix)?;
    tui(&cli, &prefix, &states, &events, &mut client)?;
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

fn send_one(client: &mut ControlClient, s: &str) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let req = parse_send(s)?;
    match client.request(req, Duration::from_secs(1))? {
        Some(r) => {
            println!("{}", describe(s, &r));
            Ok(if r.is_accepted() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        None => {
            println!("{s}: no answer within 1 s (is rdbd running on this prefix?)");
            Ok(ExitCode::from(2))
        }
    }
}

struct Pending {
    label: &'static str,
    handle: PendingControl,
    sent: Instant,
}

fn tui(
    cli: &Cli,
    prefix: &ServicePrefix,
    states: &ipc::StateSubscriber,
    events: &ipc::EventSubscriber,
    client: &mut ControlClient,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut model = Model::new(cli.window);
    let mut keys = Keys::new(cli.kp_step);
    let mut pending: Vec<Pending> = Vec::new();
    let mut status = String::new();
    let mut terminal = ratatui::init();
    let result = (|| -> Result<(), Box<dyn std::error::Error>> {
        loop {
            states.drain(|s| model.push(s))?;
            events.drain(|e| match e.kind() {
                Some(EventKind::Fault) | Some(EventKind::Message) => {
                    status = format!("event: {}", e.text())
                }
                Some(EventKind::RunStart) => status = format!("run started: {}", e.text()),
                Some(EventKind::RunEnd) => status = "run ended".into(),
                _ => {}
            })?;
            pending.retain(|p| {
                if let Some(r) = try_response(&p.handle) {
                    status = describe(p.label, &r);
                    false
                } else if p.sent.elapsed() > Duration::from_secs(1) {
                    status = format!("{}: no answer within 1 s (no rdbd?)", p.label);
                    false
                } else {
                    true
                }
            });
            let now = ipc::monotonic_ns();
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
                            for r in reqs {
                                match client.send(r) {
                                    Ok(handle) => pending.push(Pending {
                                        label,
                                        handle,
                                        sent: Instant::now(),
                                    }),
                                    Err(e) => status = format!("{label}: {e}"),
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
