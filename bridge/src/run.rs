//! The bridge's threads. The receive thread (the caller's: iceoryx2 ports are
//! `!Send`) drains `<prefix>/state` and `<prefix>/events` every millisecond
//! (at once again after a big batch) and hands the samples to the publishing
//! thread through a bounded queue without waiting: a full queue drops the
//! sample and counts it. It also carries Foxglove's control requests to
//! rdbd and their answers back. The publishing thread encodes the messages
//! (rdb-contract's, the MCAP files' JSON) and logs them on the Foxglove
//! channels, which copy them into each subscribed client's queue of
//! [`BACKLOG`] messages; the server's task sends from there, and a client
//! that does not read loses its oldest messages (the server logs `outbox for
//! client … full`, at most every 30 s). Nothing a client does reaches back:
//! rdbd only publishes, and the bridge's subscription only fills.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use contract::{
    json_schema, write_json, EventMessage, Message, SceneBuilder, SceneMessage, Source,
    StateMessage, TimingMessage,
};
use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use ipc::{Event, GapTracker, Observation, PendingControl, ServicePrefix, State, SubscribeOptions};

use crate::control::{self, Answer, Call};

/// Where the bridge listens unless told: this machine only.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";

/// Messages queued per client before its oldest are dropped: ≈ 1 s of
/// state and timing at 1 kHz.
pub const BACKLOG: usize = 2048;

/// Samples queued from the receive thread to the publishing thread: ≈ 4 s.
pub const QUEUE: usize = 4096;

/// More states than this in one drain: poll again at once (a replay).
const BUSY_BATCH: usize = 64;

/// How long a control request waits for rdbd's answer.
pub const CONTROL_TIMEOUT: Duration = Duration::from_secs(1);

/// How long stopping waits for the clients to take the close.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(1);

/// Losses are logged at most this often, as totals.
const REPORT_EVERY: Duration = Duration::from_secs(1);

/// What the bridge does.
#[derive(Debug, Clone)]
pub struct BridgeOptions {
    /// Service namespace.
    pub prefix: ServicePrefix,
    /// Address and port of the WebSocket server (port 0: any free one).
    pub listen: SocketAddr,
    /// Offer pause, resume, stop and Kp as Foxglove services.
    pub allow_control: bool,
    /// Sleep between drains.
    pub poll: Duration,
}

/// Totals of a bridge session.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BridgeStats {
    /// State samples received.
    pub states: u64,
    /// Events received.
    pub events: u64,
    /// Samples dropped because the publishing thread was behind.
    pub dropped: u64,
    /// Cycles missing from the bridge's own subscription (its queue overflowed).
    pub lost: u64,
    /// Control requests carried to rdbd.
    pub requests: u64,
}

/// Errors of the bridge; they name what failed.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// Attaching to the services failed.
    #[error(transparent)]
    Ipc(#[from] ipc::IpcError),
    /// The WebSocket server could not start (address in use, not this machine's).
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
    /// A Foxglove channel could not be made.
    #[error("creating the Foxglove channel {topic}: {detail}")]
    Channel {
        /// The topic.
        topic: &'static str,
        /// The SDK's error.
        detail: String,
    },
    /// The publishing thread died.
    #[error("rdb-bridge's publishing thread panicked")]
    PublisherPanicked,
}

/// The four channels: the MCAP files' topics, schemas and encodings.
#[derive(Clone)]
struct Channels {
    state: Arc<RawChannel>,
    timing: Arc<RawChannel>,
    events: Arc<RawChannel>,
    scene: Arc<RawChannel>,
}

fn channel<M: Message>(ctx: &Arc<Context>) -> Result<Arc<RawChannel>, BridgeError> {
    let schema = Schema::new(
        M::SCHEMA_NAME,
        "jsonschema",
        json_schema::<M>().into_bytes(),
    );
    ctx.channel_builder(M::TOPIC)
        .message_encoding("json")
        .schema(schema)
        .build_raw()
        .map_err(|e| BridgeError::Channel {
            topic: M::TOPIC,
            detail: e.to_string(),
        })
}

impl Channels {
    fn new(ctx: &Arc<Context>) -> Result<Channels, BridgeError> {
        Ok(Channels {
            state: channel::<StateMessage>(ctx)?,
            timing: channel::<TimingMessage>(ctx)?,
            events: channel::<EventMessage>(ctx)?,
            scene: channel::<SceneMessage>(ctx)?,
        })
    }
}

// States are the common item: boxing them would allocate per cycle.
#[allow(clippy::large_enum_variant)]
enum Item {
    State(State),
    Event(Box<Event>),
    /// An event of an earlier run, replayed by the subscription's history:
    /// for the scene's robot, not for clients.
    History(Box<Event>),
}

/// Whether event `e` goes to clients: it is newer than the bridge
/// (`start_ns`, monotonic) or of the run the states are of (`run_id`, 0 for
/// none yet). The history's older runs would reach Foxglove with their old
/// timestamps.
fn is_current(e: &Event, start_ns: u64, run_id: u64) -> bool {
    e.t_ns >= start_ns || (run_id != 0 && e.run_id == run_id)
}

/// Encodes `msg` into `buf` and logs it on `ch` at `log_time`, if a client
/// is subscribed to it.
fn log<M: Message>(ch: &RawChannel, msg: &M, log_time: u64, buf: &mut Vec<u8>) {
    if !ch.has_sinks() {
        return;
    }
    match write_json(msg, buf) {
        Ok(()) => ch.log_with_meta(buf, PartialMetadata::with_log_time(log_time)),
        Err(e) => tracing::warn!(topic = M::TOPIC, error = %e, "a message could not be encoded"),
    }
}

/// The publishing thread: samples in, Foxglove messages out.
fn publish(rx: Receiver<Item>, ch: Channels) {
    let mono_to_wall = ipc::wall_ns() as i128 - ipc::monotonic_ns() as i128;
    let wall = |t_ns: u64| (t_ns as i128 + mono_to_wall).max(0) as u64;
    let mut scene = SceneBuilder::new();
    let mut buf = Vec::with_capacity(4096);
    for item in rx {
        match item {
            Item::State(s) => {
                let t = wall(s.t_ns);
                log(&ch.state, &StateMessage::from(&s), t, &mut buf);
                log(&ch.timing, &TimingMessage::from(&s), t, &mut buf);
                if SceneBuilder::due(&s) && ch.scene.has_sinks() {
                    log(&ch.scene, &scene.build(&s, t), t, &mut buf);
                }
            }
            Item::History(e) => scene.on_event(&e),
            Item::Event(e) => {
                scene.on_event(&e);
                log(
                    &ch.events,
                    &EventMessage::new(&e, Source::Rdbd),
                    wall(e.t_ns),
                    &mut buf,
                );
            }
        }
    }
}

/// A control request sent to rdbd, waiting for its answer.
struct Pending {
    request: &'static str,
    handle: PendingControl,
    responder: foxglove::websocket::service::Responder,
    sent: Instant,
}

/// Losses since they were last logged.
#[derive(Default)]
struct Losses {
    dropped: u64,
    lost: u64,
    since: Option<Instant>,
}

impl Losses {
    fn report(&mut self, stats: &BridgeStats, force: bool) {
        if self.dropped == 0 && self.lost == 0 {
            return;
        }
        if !force && self.since.is_some_and(|t| t.elapsed() < REPORT_EVERY) {
            return;
        }
        if self.dropped > 0 {
            tracing::warn!(
                samples = self.dropped,
                total = stats.dropped,
                "rdb-bridge's publishing thread fell behind: samples dropped, Foxglove sees a gap"
            );
        }
        if self.lost > 0 {
            tracing::warn!(
                cycles = self.lost,
                total = stats.lost,
                "cycles missing from rdb-bridge's subscription (its queue overflowed)"
            );
        }
        *self = Losses {
            since: Some(Instant::now()),
            ..Losses::default()
        };
    }
}

/// The WebSocket server on its own runtime (one worker thread).
struct Server {
    runtime: tokio::runtime::Runtime,
    handle: foxglove::WebSocketServerHandle,
    addr: SocketAddr,
}

impl Server {
    /// Starts listening on `opts.listen` for the channels of `ctx`, with the
    /// control services (their calls into `calls`) when `opts.allow_control`.
    fn start(
        opts: &BridgeOptions,
        ctx: &Arc<Context>,
        calls: SyncSender<Call>,
    ) -> Result<Server, BridgeError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("rdb-bridge-ws")
            .enable_all()
            .build()
            .map_err(BridgeError::Runtime)?;
        let mut server = WebSocketServer::new()
            .context(ctx)
            .name("rdb-bridge")
            .bind(opts.listen.ip().to_string(), opts.listen.port())
            .message_backlog_size(BACKLOG);
        if opts.allow_control {
            server = server
                .services(control::services(&calls))
                .supported_encodings(["json"]);
        }
        let handle = runtime
            .block_on(server.start())
            .map_err(|e| BridgeError::Listen {
                addr: opts.listen,
                detail: e.to_string(),
            })?;
        let addr = SocketAddr::new(opts.listen.ip(), handle.port());
        Ok(Server {
            runtime,
            handle,
            addr,
        })
    }

    /// Closes every connection and stops. A client that stopped reading
    /// would hold a graceful close forever: the clients get
    /// [`SHUTDOWN_GRACE`], then dropping the shutdown handle aborts them.
    fn stop(self) {
        let shutdown = self.handle.stop();
        let closed = self
            .runtime
            .block_on(async { tokio::time::timeout(SHUTDOWN_GRACE, shutdown.wait()).await });
        if closed.is_err() {
            tracing::warn!("a client did not take the close within 1 s: its connection was cut");
        }
    }
}

/// Sends the requests Foxglove clients made to rdbd, numbered by `client`.
fn forward(
    client: &mut ipc::ControlClient,
    calls: &Receiver<Call>,
    pending: &mut Vec<Pending>,
    stats: &mut BridgeStats,
) {
    while let Ok(call) = calls.try_recv() {
        stats.requests += 1;
        let mut req = call.control;
        req.id = client.next_id();
        match client.send(req) {
            Ok(handle) => pending.push(Pending {
                request: call.request,
                handle,
                responder: call.responder,
                sent: Instant::now(),
            }),
            Err(e) => {
                tracing::warn!(request = call.request, error = %e, "control request not sent");
                call.responder
                    .respond_err(format!("{}: not sent to rdbd: {e}", call.request));
            }
        }
    }
}

/// Runs until `stop` is set. Calls `listening` with the server's address
/// once clients can connect.
pub fn run_bridge(
    opts: BridgeOptions,
    stop: Arc<AtomicBool>,
    listening: impl FnOnce(SocketAddr),
) -> Result<BridgeStats, BridgeError> {
    let start_ns = ipc::monotonic_ns();
    let (node, _) = ipc::create_node("rdb-bridge")?;
    let states = ipc::state_subscriber(&node, &opts.prefix, SubscribeOptions::STATE_LOGGER)?;
    // With the history: the run's RunInfo tells the scene which robot to draw.
    let events = ipc::event_subscriber(&node, &opts.prefix, SubscribeOptions::EVENTS)?;
    let mut client = match opts.allow_control {
        true => Some(ipc::control_client(&node, &opts.prefix)?),
        false => None,
    };

    let ctx = Context::new();
    let channels = Channels::new(&ctx)?;
    let (calls_tx, calls) = mpsc::sync_channel::<Call>(control::QUEUE);
    let server = Server::start(&opts, &ctx, calls_tx)?;
    listening(server.addr);

    let (tx, rx) = mpsc::sync_channel::<Item>(QUEUE);
    let publisher = {
        let channels = channels.clone();
        std::thread::Builder::new()
            .name("rdb-bridge-pub".into())
            .spawn(move || publish(rx, channels))
            .expect("spawning the publishing thread")
    };

    let mut stats = BridgeStats::default();
    let mut losses = Losses::default();
    let mut tracker = GapTracker::default();
    let mut pending: Vec<Pending> = Vec::new();
    let mut result = Ok(());
    let mut batch: Vec<State> = Vec::with_capacity(2048);
    let mut evs: Vec<Event> = Vec::with_capacity(256);
    let mut run_id = 0;
    let send = |item: Item, stats: &mut BridgeStats, losses: &mut Losses| match tx.try_send(item) {
        Ok(()) => true,
        Err(TrySendError::Full(_)) => {
            stats.dropped += 1;
            losses.dropped += 1;
            true
        }
        Err(TrySendError::Disconnected(_)) => false,
    };
    'poll: while !stop.load(Ordering::SeqCst) {
        batch.clear();
        if let Err(e) = states.drain(|s| batch.push(*s)) {
            result = Err(e);
            break;
        }
        if let Err(e) = events.drain(|e| evs.push(*e)) {
            result = Err(e);
            break;
        }
        stats.states += batch.len() as u64;
        stats.events += evs.len() as u64;
        // Events first: a RunInfo tells the scene of the states that follow.
        if let Some(s) = batch.last() {
            run_id = s.run_id;
        }
        for e in evs.drain(..) {
            let item = match is_current(&e, start_ns, run_id) {
                true => Item::Event(Box::new(e)),
                false => Item::History(Box::new(e)),
            };
            if !send(item, &mut stats, &mut losses) {
                break 'poll;
            }
        }
        for s in &batch {
            if let Observation::Gap { count, .. } = tracker.observe(s.run_id, s.cycle) {
                stats.lost += count;
                losses.lost += count;
            }
            if !send(Item::State(*s), &mut stats, &mut losses) {
                break 'poll;
            }
        }
        losses.report(&stats, false);
        if let Some(client) = client.as_mut() {
            forward(client, &calls, &mut pending, &mut stats);
            answer(&mut pending, &opts.prefix);
        }
        if batch.len() < BUSY_BATCH {
            std::thread::sleep(opts.poll);
        }
    }
    losses.report(&stats, true);
    for p in pending {
        p.responder.respond_err(format!(
            "{}: rdb-bridge stopped before rdbd answered",
            p.request
        ));
    }
    drop(tx);
    publisher
        .join()
        .map_err(|_| BridgeError::PublisherPanicked)?;
    server.stop();
    result?;
    Ok(stats)
}

/// Hands rdbd's answers to the clients that asked, and says so when one
/// does not come in time.
fn answer(pending: &mut Vec<Pending>, prefix: &ServicePrefix) {
    let mut i = 0;
    while i < pending.len() {
        if let Some(r) = ipc::try_response(&pending[i].handle) {
            let p = pending.swap_remove(i);
            let a = Answer::of(p.request, &r);
            tracing::info!(
                request = p.request,
                status = %a.status,
                reason = %a.reason,
                mode = %a.mode,
                "control request from Foxglove answered"
            );
            match serde_json::to_vec(&a) {
                Ok(json) => p.responder.respond_ok(json),
                Err(e) => p
                    .responder
                    .respond_err(format!("{}: encoding the answer: {e}", p.request)),
            }
        } else if pending[i].sent.elapsed() > CONTROL_TIMEOUT {
            let p = pending.swap_remove(i);
            tracing::warn!(request = p.request, "no answer from rdbd within 1 s");
            p.responder.respond_err(format!(
                "{}: no answer from rdbd within 1 s (is it running on prefix {prefix}?)",
                p.request
            ));
        } else {
            i += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc::EventKind;

    #[test]
    fn clients_get_only_the_current_run_s_events() {
        let start = 1_000;
        let event = |run_id, t_ns| Event::new(EventKind::RunInfo, run_id, 0, t_ns);
        // Newer than the bridge: forwarded, whichever run.
        assert!(is_current(&event(7, 1_000), start, 0));
        assert!(is_current(&event(7, 5_000), start, 8));
        // Replayed from before the bridge: only the run the states are of.
        assert!(is_current(&event(8, 10), start, 8));
        assert!(!is_current(&event(7, 10), start, 8));
        assert!(!is_current(&event(7, 10), start, 0));
        assert!(!is_current(&event(0, 10), start, 0));
    }
}
