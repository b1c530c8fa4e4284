//! `rdb-bridge --runs DIR`: the recordings rdb-log wrote (`DIR/*.mcap`)
//! served over the same WebSocket protocol as a live run, with Foxglove's
//! playback control (play, pause, seek, speed) over the run's time range.
//!
//! * [`scan`] reads every `*.mcap` of the directory through (every chunk's
//!   CRC checked, rdb-runfile's reader); a file that is damaged, cut short
//!   or empty is skipped with a warning that names it.
//! * One run is served at a time: the SDK fixes the time range it announces
//!   (`dataStartTime`/`dataEndTime` of `serverInfo`) when the server starts,
//!   so opening another run (the `/rdb/runs/open` service) restarts the
//!   server on the same port with that run's range; clients reconnect.
//! * The opened run is held in memory (its messages uncompressed). The
//!   channels, schemas, payloads and log times are the file's, byte for
//!   byte: the scene, the states and the events come out as they went in.
//! * The playback clock is one for all clients (the SDK broadcasts the
//!   playback state to every client): what one client does, all see.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use foxglove::websocket::service::{Handler, Request, Responder, Service, ServiceSchema};
use foxglove::websocket::{
    Capability, PlaybackCommand, PlaybackControlRequest, PlaybackState, PlaybackStatus,
    ServerListener,
};
use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use contract::Message as _;

use crate::run::BACKLOG;

/// The service that lists the recordings.
pub const LIST_SERVICE: &str = "/rdb/runs/list";
/// The service that opens one.
pub const OPEN_SERVICE: &str = "/rdb/runs/open";

/// Fastest playback accepted (Foxglove offers up to 20×; faster would only
/// fill the clients' queues).
pub const MAX_SPEED: f32 = 100.0;

/// How often a playing server tells the clients its time.
const TIME_EVERY: Duration = Duration::from_millis(20);

/// Sleep of the playing thread between batches.
const TICK: Duration = Duration::from_millis(1);

/// How long stopping waits for the clients to take the close.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(1);

/// What `rdb-bridge --runs` does.
#[derive(Debug, Clone)]
pub struct PlaybackOptions {
    /// The directory of recordings.
    pub runs: PathBuf,
    /// The recording to open first (its file name, with or without
    /// `.mcap`); `None`: the newest (the last by name: rdb-log's names
    /// start with the date and time).
    pub run: Option<String>,
    /// Address and port of the WebSocket server.
    pub listen: SocketAddr,
}

/// One recording found in the directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Recording {
    /// File name without `.mcap`: what `/rdb/runs/open` and `--run` take.
    pub name: String,
    /// Log time of its first message, ns since the epoch.
    pub start_ns: u64,
    /// Log time of its last message.
    pub end_ns: u64,
    /// Messages in it.
    pub messages: u64,
    /// `/rdb/state` messages (one per cycle).
    pub states: u64,
    #[serde(skip)]
    #[schemars(skip)]
    path: PathBuf,
}

impl Recording {
    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Errors of playback; each names what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum PlaybackError {
    /// The directory cannot be listed.
    #[error("--runs {}: {source}", dir.display())]
    Dir {
        /// The directory.
        dir: PathBuf,
        /// The OS's error.
        source: std::io::Error,
    },
    /// Nothing to play.
    #[error(
        "--runs {}: no recording to play ({skipped} *.mcap file(s) skipped, see the warnings above; \
         rdb-log writes its runs as YYYYMMDD-HHMMSS_<trajectory>_<run_id>.mcap)",
        dir.display()
    )]
    Empty {
        /// The directory.
        dir: PathBuf,
        /// Files skipped as unreadable.
        skipped: usize,
    },
    /// `--run NAME` names no recording.
    #[error("--run {name:?}: no such recording in {} (there are: {known})", dir.display())]
    NoSuchRun {
        /// What was asked.
        name: String,
        /// The directory.
        dir: PathBuf,
        /// The names there are.
        known: String,
    },
    /// The recording could not be read when it was opened.
    #[error("opening {}: {detail}", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// What failed.
        detail: String,
    },
    /// The WebSocket server could not start.
    #[error("--listen {addr}: {detail}")]
    Listen {
        /// The address asked for.
        addr: SocketAddr,
        /// The server's error.
        detail: String,
    },
    /// The server's runtime could not be made.
    #[error("starting the WebSocket server's runtime: {0}")]
    Runtime(std::io::Error),
}

/// A channel of a recording.
struct ChannelDef {
    topic: String,
    encoding: String,
    schema: Option<(String, String, Vec<u8>)>,
}

/// A message of a recording.
struct Msg {
    log_time: u64,
    channel: usize,
    data: Vec<u8>,
}

/// A recording read into memory, in log-time order.
struct Loaded {
    channels: Vec<ChannelDef>,
    messages: Vec<Msg>,
}

/// Reads the whole file at `path`, every CRC checked: its channels and
/// messages, or what is wrong with it.
fn read(path: &Path) -> Result<Loaded, String> {
    let buf = runfile::read_file(path).map_err(|e| e.to_string())?;
    if !buf.starts_with(mcap::MAGIC) {
        return Err("not an MCAP file (it does not start with the MCAP magic bytes)".into());
    }
    let mut ids: BTreeMap<u16, usize> = BTreeMap::new();
    let mut channels = Vec::new();
    let mut messages = Vec::new();
    for item in runfile::Records::new(&buf) {
        let item = item.map_err(|e| {
            let cut = matches!(e, mcap::McapError::UnexpectedEof);
            format!(
                "damaged after {} messages: {e}{}",
                messages.len(),
                if cut {
                    " (cut short after it was written, e.g. a copy that did not finish; \
                     the unfinished run file of a killed rdb-log is a `.part`, which \
                     `rdb-log recover FILE.part` finishes)"
                } else {
                    ""
                }
            )
        })?;
        let runfile::Item::Message(m) = item else {
            continue;
        };
        let channel = *ids.entry(m.channel.id).or_insert_with(|| {
            channels.push(ChannelDef {
                topic: m.channel.topic.clone(),
                encoding: m.channel.message_encoding.clone(),
                schema: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| (s.name.clone(), s.encoding.clone(), s.data.to_vec())),
            });
            channels.len() - 1
        });
        messages.push(Msg {
            log_time: m.log_time,
            channel,
            data: m.data.into_owned(),
        });
    }
    if messages.is_empty() {
        return Err("no messages in it".into());
    }
    // Stable: messages of one log time keep the file's order.
    messages.sort_by_key(|m| m.log_time);
    Ok(Loaded { channels, messages })
}

/// The playable recordings of `dir`, by name. A file that cannot be played
/// is skipped with a warning naming it; an error only when `dir` cannot be
/// listed or holds nothing to play.
pub fn scan(dir: &Path) -> Result<Vec<Recording>, PlaybackError> {
    let entries = std::fs::read_dir(dir).map_err(|source| PlaybackError::Dir {
        dir: dir.to_owned(),
        source,
    })?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap") && p.is_file())
        .collect();
    paths.sort();
    let mut found = Vec::new();
    let mut skipped = 0;
    for path in paths {
        match read(&path) {
            Ok(run) => {
                let state_ch = run
                    .channels
                    .iter()
                    .position(|c| c.topic == contract::StateMessage::TOPIC);
                found.push(Recording {
                    name: name_of(&path),
                    start_ns: run.messages[0].log_time,
                    end_ns: run.messages[run.messages.len() - 1].log_time,
                    messages: run.messages.len() as u64,
                    states: run
                        .messages
                        .iter()
                        .filter(|m| Some(m.channel) == state_ch)
                        .count() as u64,
                    path,
                });
            }
            Err(e) => {
                skipped += 1;
                tracing::warn!(
                    file = %path.display(),
                    "skipping a recording that cannot be played: {}: {e}",
                    path.display()
                );
            }
        }
    }
    if found.is_empty() {
        return Err(PlaybackError::Empty {
            dir: dir.to_owned(),
            skipped,
        });
    }
    Ok(found)
}

fn name_of(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The index of the recording `name` (with or without `.mcap`) in `runs`.
fn find(runs: &[Recording], name: &str) -> Option<usize> {
    let name = name.strip_suffix(".mcap").unwrap_or(name);
    runs.iter().position(|r| r.name == name)
}

/// The playback clock, one for all clients.
#[derive(Debug, Clone)]
struct Clock {
    status: PlaybackStatus,
    speed: f32,
    /// Playback time at `base_at`.
    base_time: u64,
    base_at: Instant,
    start: u64,
    end: u64,
    /// Counts seeks; the playing thread repositions when it changes.
    seeks: u64,
}

impl Clock {
    fn new(start: u64, end: u64) -> Clock {
        Clock {
            status: PlaybackStatus::Paused,
            speed: 1.0,
            base_time: start,
            base_at: Instant::now(),
            start,
            end,
            seeks: 0,
        }
    }

    /// Playback time at `at`.
    fn time(&self, at: Instant) -> u64 {
        match self.status {
            PlaybackStatus::Playing => {
                // Integers for the absolute time: an f64 of ~1.8e18 ns is
                // 256 ns coarse and would never reach `end` exactly.
                let run = at.saturating_duration_since(self.base_at).as_nanos() as f64;
                let played = (run * f64::from(self.speed)) as u64;
                self.base_time.saturating_add(played).min(self.end)
            }
            _ => self.base_time,
        }
    }

    fn rebase(&mut self, at: Instant) {
        self.base_time = self.time(at);
        self.base_at = at;
    }

    fn state(&self, at: Instant, did_seek: bool) -> PlaybackState {
        PlaybackState {
            status: self.status,
            current_time: self.time(at),
            playback_speed: self.speed,
            did_seek,
            request_id: None,
        }
    }

    /// Applies a client's request; the state to answer with.
    fn apply(&mut self, req: &PlaybackControlRequest, at: Instant) -> PlaybackState {
        self.rebase(at);
        let speed = req.playback_speed;
        if speed.is_finite() && speed > 0.0 {
            self.speed = speed.min(MAX_SPEED);
        }
        let mut did_seek = false;
        if let Some(t) = req.seek_time {
            self.base_time = t.clamp(self.start, self.end);
            self.seeks += 1;
            did_seek = true;
        }
        match req.playback_command {
            PlaybackCommand::Play => {
                // Play at the end starts over.
                if !did_seek && self.base_time >= self.end {
                    self.base_time = self.start;
                    self.seeks += 1;
                    did_seek = true;
                }
                self.status = PlaybackStatus::Playing;
            }
            PlaybackCommand::Pause => self.status = PlaybackStatus::Paused,
        }
        self.state(at, did_seek)
    }
}

/// The server's playback-control listener: the SDK calls it on its task and
/// broadcasts the state returned.
struct Control {
    clock: Arc<Mutex<Clock>>,
}

impl ServerListener for Control {
    fn on_playback_control_request(&self, req: PlaybackControlRequest) -> Option<PlaybackState> {
        let mut clock = self.clock.lock().unwrap_or_else(|p| p.into_inner());
        let state = clock.apply(&req, Instant::now());
        tracing::debug!(?req, ?state, "playback control");
        Some(state)
    }
}

/// The request of `/rdb/runs/open`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OpenRequest {
    /// The recording's name as `/rdb/runs/list` gives it (`.mcap` may be added).
    pub run: String,
}

/// The answer of `/rdb/runs/list`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunList {
    /// The recording being served.
    pub current: String,
    /// Every playable recording, by name.
    pub runs: Vec<Recording>,
}

/// A call of one of the two services, for the main thread.
enum Call {
    List(Responder),
    Open(String, Responder),
}

struct RunsHandler {
    open: bool,
    calls: SyncSender<Call>,
}

impl Handler for RunsHandler {
    fn call(&self, request: Request, responder: Responder) {
        let service = if self.open {
            OPEN_SERVICE
        } else {
            LIST_SERVICE
        };
        if request.encoding() != "json" {
            return responder.respond_err(format!(
                "{service}: encoding {:?}: this service takes json",
                request.encoding()
            ));
        }
        let call = if self.open {
            match serde_json::from_slice::<OpenRequest>(request.payload()) {
                Ok(r) => Call::Open(r.run, responder),
                Err(e) => {
                    return responder.respond_err(format!(
                        "{service}: the request is not {{\"run\": NAME}}: {e}"
                    ))
                }
            }
        } else {
            Call::List(responder)
        };
        // Never wait here: this runs on the server's task.
        match self.calls.try_send(call) {
            Ok(()) => {}
            Err(TrySendError::Full(Call::List(r) | Call::Open(_, r))) => {
                r.respond_err(format!("{service}: busy, try again"))
            }
            Err(TrySendError::Disconnected(Call::List(r) | Call::Open(_, r))) => {
                r.respond_err(format!("{service}: rdb-bridge is stopping"))
            }
        }
    }
}

fn json_schema<T: JsonSchema>(name: &str) -> Schema {
    let mut schema = schemars::schema_for!(T);
    schema.insert("title".into(), name.into());
    Schema::new(
        name,
        "jsonschema",
        schema.to_value().to_string().into_bytes(),
    )
}

fn services(calls: &SyncSender<Call>) -> Vec<Service> {
    #[derive(JsonSchema)]
    struct NoArguments {}
    let list = ServiceSchema::new("rdb.runs.list")
        .with_request("json", json_schema::<NoArguments>("rdb.NoArguments"))
        .with_response("json", json_schema::<RunList>("rdb.RunList"));
    let open = ServiceSchema::new("rdb.runs.open")
        .with_request("json", json_schema::<OpenRequest>("rdb.OpenRequest"))
        .with_response("json", json_schema::<Recording>("rdb.Recording"));
    vec![
        Service::builder(LIST_SERVICE, list).handler(RunsHandler {
            open: false,
            calls: calls.clone(),
        }),
        Service::builder(OPEN_SERVICE, open).handler(RunsHandler {
            open: true,
            calls: calls.clone(),
        }),
    ]
}

/// One recording being served: the server, its channels, the playing thread.
struct Session {
    /// Holds the channels: the server advertises them while it lives.
    _ctx: Arc<Context>,
    runtime: tokio::runtime::Runtime,
    server: Arc<foxglove::WebSocketServerHandle>,
    player: std::thread::JoinHandle<()>,
    done: Arc<AtomicBool>,
    addr: SocketAddr,
}

impl Session {
    fn start(
        rec: &Recording,
        listen: SocketAddr,
        calls: &SyncSender<Call>,
    ) -> Result<Session, PlaybackError> {
        let loaded = read(&rec.path).map_err(|detail| PlaybackError::Open {
            path: rec.path.clone(),
            detail,
        })?;
        let ctx = Context::new();
        let mut channels: Vec<Arc<RawChannel>> = Vec::new();
        for c in &loaded.channels {
            let mut b = ctx.channel_builder(&c.topic).message_encoding(&c.encoding);
            if let Some((name, encoding, data)) = &c.schema {
                b = b.schema(Schema::new(name, encoding, data.clone()));
            }
            channels.push(b.build_raw().map_err(|e| PlaybackError::Open {
                path: rec.path.clone(),
                detail: format!("channel {}: {e}", c.topic),
            })?);
        }
        let (start, end) = (loaded.messages[0].log_time, rec.end_ns);
        let clock = Arc::new(Mutex::new(Clock::new(start, end)));
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("rdb-bridge-ws")
            .enable_all()
            .build()
            .map_err(PlaybackError::Runtime)?;
        let server = WebSocketServer::new()
            .context(&ctx)
            .name(format!("rdb-bridge: {}", rec.name))
            .bind(listen.ip().to_string(), listen.port())
            .message_backlog_size(BACKLOG)
            .capabilities([Capability::Time])
            .playback_time_range(start, end)
            .listener(Arc::new(Control {
                clock: clock.clone(),
            }))
            .services(services(calls))
            .supported_encodings(["json"]);
        let handle = runtime
            .block_on(server.start())
            .map_err(|e| PlaybackError::Listen {
                addr: listen,
                detail: e.to_string(),
            })?;
        let addr = SocketAddr::new(listen.ip(), handle.port());
        let server = Arc::new(handle);
        let done = Arc::new(AtomicBool::new(false));
        let player = {
            let (server, done) = (server.clone(), done.clone());
            std::thread::Builder::new()
                .name("rdb-bridge-play".into())
                .spawn(move || play(loaded, channels, clock, server, done))
                .expect("spawning the playing thread")
        };
        tracing::info!(
            run = %rec.name,
            file = %rec.path.display(),
            start_ns = start,
            end_ns = end,
            seconds = format_args!("{:.1}", (end - start) as f64 * 1e-9),
            messages = rec.messages,
            "recording opened: paused at its start"
        );
        Ok(Session {
            _ctx: ctx,
            runtime,
            server,
            player,
            done,
            addr,
        })
    }

    fn stop(self) {
        self.done.store(true, Ordering::SeqCst);
        if self.player.join().is_err() {
            tracing::error!("rdb-bridge's playing thread panicked");
        }
        let Ok(handle) = Arc::try_unwrap(self.server) else {
            return;
        };
        let shutdown = handle.stop();
        let closed = self
            .runtime
            .block_on(async { tokio::time::timeout(SHUTDOWN_GRACE, shutdown.wait()).await });
        if closed.is_err() {
            tracing::warn!("a client did not take the close within 1 s: its connection was cut");
        }
    }
}

/// The playing thread: logs the messages whose log time the clock has
/// passed. After a seek it first logs, for each channel, the last message
/// at or before the new time, so that a paused viewer shows that instant
/// (the robot's scene, the state).
fn play(
    run: Loaded,
    channels: Vec<Arc<RawChannel>>,
    clock: Arc<Mutex<Clock>>,
    server: Arc<foxglove::WebSocketServerHandle>,
    done: Arc<AtomicBool>,
) {
    let msgs = &run.messages;
    let log = |m: &Msg| {
        channels[m.channel].log_with_meta(&m.data, PartialMetadata::with_log_time(m.log_time))
    };
    let mut cursor = 0;
    let mut seeks = 0;
    let mut last_time = None::<Instant>;
    let mut ended = false;
    while !done.load(Ordering::SeqCst) {
        let c = clock.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let now = c.time(Instant::now());
        if c.seeks != seeks {
            seeks = c.seeks;
            ended = false;
            cursor = msgs.partition_point(|m| m.log_time <= now);
            let mut latest: Vec<Option<usize>> = vec![None; channels.len()];
            let mut missing = channels.len();
            for i in (0..cursor).rev() {
                if missing == 0 {
                    break;
                }
                let slot = &mut latest[msgs[i].channel];
                if slot.is_none() {
                    *slot = Some(i);
                    missing -= 1;
                }
            }
            let mut backfill: Vec<usize> = latest.into_iter().flatten().collect();
            backfill.sort_unstable();
            for i in backfill {
                log(&msgs[i]);
            }
            server.broadcast_time(now);
        }
        if c.status == PlaybackStatus::Playing {
            while cursor < msgs.len() && msgs[cursor].log_time <= now {
                log(&msgs[cursor]);
                cursor += 1;
            }
            if last_time.is_none_or(|t| t.elapsed() >= TIME_EVERY) {
                server.broadcast_time(now);
                last_time = Some(Instant::now());
            }
            if cursor == msgs.len() && now >= c.end && !ended {
                ended = true;
                let state = {
                    let mut c = clock.lock().unwrap_or_else(|p| p.into_inner());
                    // Unless a client asked for something else meanwhile.
                    if c.seeks == seeks && c.status == PlaybackStatus::Playing {
                        c.rebase(Instant::now());
                        c.status = PlaybackStatus::Ended;
                    }
                    c.state(Instant::now(), false)
                };
                server.broadcast_time(now);
                server.broadcast_playback_state(state);
            }
        }
        std::thread::sleep(TICK);
    }
}

/// Serves the recordings of `opts.runs` until `stop` is set. Calls
/// `listening` with the server's address once clients can connect.
pub fn run_playback(
    opts: PlaybackOptions,
    stop: Arc<AtomicBool>,
    listening: impl FnOnce(SocketAddr, &[Recording], &Recording),
) -> Result<(), PlaybackError> {
    if !opts.runs.is_dir() {
        return Err(PlaybackError::Dir {
            dir: opts.runs.clone(),
            source: std::io::Error::new(
                std::io::ErrorKind::NotFound,
                if opts.runs.exists() {
                    "not a directory"
                } else {
                    "no such directory"
                },
            ),
        });
    }
    let runs = scan(&opts.runs)?;
    let mut current = match &opts.run {
        None => runs.len() - 1,
        Some(name) => find(&runs, name).ok_or_else(|| PlaybackError::NoSuchRun {
            name: name.clone(),
            dir: opts.runs.clone(),
            known: runs
                .iter()
                .map(|r| r.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })?,
    };
    let (calls_tx, calls) = mpsc::sync_channel::<Call>(16);
    let mut session = Session::start(&runs[current], opts.listen, &calls_tx)?;
    // The port stays the same across runs (port 0 was a free one).
    let listen = session.addr;
    listening(listen, &runs, &runs[current]);
    while !stop.load(Ordering::SeqCst) {
        let Some(next) = serve_calls(&calls, &runs, current) else {
            continue;
        };
        session.stop();
        session = match Session::start(&runs[next], listen, &calls_tx) {
            Ok(s) => {
                current = next;
                s
            }
            Err(e) => {
                tracing::error!(error = %e, "the recording asked for cannot be opened: serving the one before");
                Session::start(&runs[current], listen, &calls_tx)?
            }
        };
    }
    session.stop();
    Ok(())
}

/// Answers the calls that came in the next 50 ms; the recording to open,
/// if one was asked for.
fn serve_calls(calls: &Receiver<Call>, runs: &[Recording], current: usize) -> Option<usize> {
    match calls.recv_timeout(Duration::from_millis(50)).ok()? {
        Call::List(r) => {
            let list = RunList {
                current: runs[current].name.clone(),
                runs: runs.to_vec(),
            };
            match serde_json::to_vec(&list) {
                Ok(json) => r.respond_ok(json),
                Err(e) => r.respond_err(format!("{LIST_SERVICE}: {e}")),
            }
            None
        }
        Call::Open(name, r) => match find(runs, &name) {
            None => {
                r.respond_err(format!(
                    "{OPEN_SERVICE}: no recording {name:?} (call {LIST_SERVICE} for the names)"
                ));
                None
            }
            Some(i) => {
                match serde_json::to_vec(&runs[i]) {
                    Ok(json) => r.respond_ok(json),
                    Err(e) => r.respond_err(format!("{OPEN_SERVICE}: {e}")),
                }
                tracing::info!(run = %runs[i].name, "opening another recording: the server restarts on the same port, clients reconnect");
                // Let the answer leave before the connection closes.
                std::thread::sleep(Duration::from_millis(200));
                Some(i)
            }
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(cmd: PlaybackCommand, speed: f32, seek: Option<u64>) -> PlaybackControlRequest {
        PlaybackControlRequest {
            playback_command: cmd,
            playback_speed: speed,
            seek_time: seek,
            request_id: "r".into(),
        }
    }

    #[test]
    fn the_clock_plays_pauses_seeks_and_changes_speed() {
        let t0 = Instant::now();
        let mut c = Clock::new(1_000, 1_000 + 10_000_000_000);
        assert_eq!(
            c.time(t0 + Duration::from_secs(1)),
            1_000,
            "paused at start"
        );
        let s = c.apply(&req(PlaybackCommand::Play, 2.0, None), t0);
        assert_eq!((s.status, s.did_seek), (PlaybackStatus::Playing, false));
        assert_eq!(c.time(t0 + Duration::from_secs(1)), 1_000 + 2_000_000_000);
        c.apply(
            &req(PlaybackCommand::Pause, 2.0, None),
            t0 + Duration::from_secs(1),
        );
        assert_eq!(c.time(t0 + Duration::from_secs(5)), 1_000 + 2_000_000_000);
        let s = c.apply(
            &req(PlaybackCommand::Pause, 1.0, Some(5_000_000_000)),
            t0 + Duration::from_secs(5),
        );
        assert!(s.did_seek);
        assert_eq!((s.current_time, c.seeks), (5_000_000_000, 1));
        // Beyond the end: clamped; playing on stops at the end; play again restarts.
        c.apply(&req(PlaybackCommand::Play, 0.0, Some(u64::MAX)), t0);
        assert_eq!(c.speed, 1.0, "a speed of 0 is ignored");
        assert_eq!(c.time(t0 + Duration::from_secs(3)), c.end);
        c.status = PlaybackStatus::Ended;
        let s = c.apply(&req(PlaybackCommand::Play, 500.0, None), t0);
        assert_eq!((s.current_time, s.did_seek), (c.start, true));
        assert_eq!(c.speed, MAX_SPEED);
    }

    #[test]
    fn a_missing_dir_and_an_empty_one_are_errors_that_say_so() {
        let e = scan(Path::new("/nonexistent/runs"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("--runs /nonexistent/runs: "), "{e}");
        let dir = std::env::temp_dir().join(format!("rdb-bridge-empty-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("notes.txt"), "not a run").unwrap();
        std::fs::write(dir.join("bad.mcap"), "not an mcap file").unwrap();
        let e = scan(&dir).unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(
            e.contains("no recording to play (1 *.mcap file(s) skipped"),
            "{e}"
        );
    }
}
