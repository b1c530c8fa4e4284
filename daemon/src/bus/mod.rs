//! The loop's bus. Two halves:
//!
//! - [`RingBus`], on the loop thread: pushes each cycle's [`State`] and every
//!   [`Event`] into wait-free SPSC rings (`rtrb`) and takes control requests
//!   from a third. Never blocks, never allocates: a full ring drops and counts.
//! - the bus thread ([`spawn_bus_thread`]), a normal thread: drains the rings
//!   into iceoryx2 (`rdb/state`, `rdb/events`) and serves `rdb/control`,
//!   forwarding each request to the loop and its answer back. It also tells
//!   the run in log lines ([`narrate`]) as states and events pass through.
//!
//! Nothing is lost silently: what either half drops is counted in
//! [`BusCounters`], and [`BusThread::finish`] returns it with the bus
//! thread's panic, if it had one ([`BusSummary`], the run report's `bus`).
//!
//! Why not publish from the loop directly: iceoryx2 0.10 allocates a 48-byte
//! `Rc` for every loaned sample (`ChunkMutSharedState::new`), and its ports
//! take an internal lock; the loop thread must do neither. The hop costs up
//! to one period of latency to readers, none to the loop.

pub mod narrate;

use ipc::{
    ControlRequest, ControlResponse, ControlServer, Event, EventPublisher, IpcError, Mode,
    RejectReason, ServicePrefix, State, StatePublisher,
};
use rtrb::{Consumer, Producer, RingBuffer};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Where the loop publishes: [`RingBus`] in a live run, [`NullBus`] for
/// `--no-ipc` and batch runs; a replay and the tests have their own.
/// (Requests come in through an [`Operator`](crate::run::requests::Operator).)
pub trait Bus {
    /// Publishes one cycle's state. Must not block or allocate.
    fn publish_state(&mut self, state: &State);
    /// Publishes an event (mode change, fault, request acknowledgement, run
    /// start/end). Must not block.
    fn publish_event(&mut self, event: &Event);
}

/// A bus that drops everything (for `--no-ipc` and batch runs).
#[derive(Debug, Default)]
pub struct NullBus;

impl Bus for NullBus {
    fn publish_state(&mut self, _: &State) {}
    fn publish_event(&mut self, _: &Event) {}
}

/// 4 s of states at 1 kHz: the bus thread may stall that long before the loop
/// drops any (readers then see a gap in the cycle index).
pub const STATE_RING: usize = 4096;
pub const EVENT_RING: usize = 256;
pub const CONTROL_RING: usize = 16;
/// How long the bus thread waits for the loop to answer a control request.
pub const CONTROL_ANSWER_TIMEOUT: Duration = Duration::from_millis(100);

/// Counters shared by both halves.
#[derive(Debug, Default)]
pub struct BusCounters {
    /// States the loop could not push (ring full): a stalled bus thread.
    pub states_dropped: AtomicU64,
    /// Events likewise (a request's ControlAck among them).
    pub events_dropped: AtomicU64,
    /// Samples published into shared memory.
    pub states_published: AtomicU64,
    /// Samples iceoryx2 refused (no free chunk to loan).
    pub states_publish_failed: AtomicU64,
    pub control_handled: AtomicU64,
    /// Answers the loop could not hand back (answer ring full).
    pub acks_ring_full: AtomicU64,
    /// Answers that came after the bus thread stopped waiting: the client
    /// was told Busy, but the loop took the request.
    pub acks_late: AtomicU64,
    /// Answers whose client had gone (or was not sent to), as iceoryx2's
    /// server counts them.
    pub acks_client_gone: AtomicU64,
}

/// What the bus did in a run: the run report's `bus` section.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct BusSummary {
    /// The bus thread's panic message: from then on readers saw nothing
    /// more of the run and requests went unanswered (the loop ran on).
    pub panicked: Option<String>,
    pub states_published: u64,
    /// Not handed to the bus thread (ring full: it was stalled, or dead).
    pub states_dropped: u64,
    /// Refused by shared memory (no free chunk).
    pub states_publish_failed: u64,
    pub events_dropped: u64,
    /// rdb/control requests served.
    pub requests: u64,
    /// Answers to requests that never reached their client.
    pub acks_dropped: u64,
    pub acks_dropped_by: AcksDropped,
}

/// Where answers were dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct AcksDropped {
    /// The loop's answer ring was full.
    pub ring_full: u64,
    /// Later than the bus thread waits (`CONTROL_ANSWER_TIMEOUT`): the
    /// client got Busy for a request the loop took.
    pub late: u64,
    /// The client had gone when its answer was ready.
    pub client_gone: u64,
}

impl BusCounters {
    /// The counts now, with the bus thread's panic.
    pub fn summary(&self, panicked: Option<String>) -> BusSummary {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        let by = AcksDropped {
            ring_full: get(&self.acks_ring_full),
            late: get(&self.acks_late),
            client_gone: get(&self.acks_client_gone),
        };
        BusSummary {
            panicked,
            states_published: get(&self.states_published),
            states_dropped: get(&self.states_dropped),
            states_publish_failed: get(&self.states_publish_failed),
            events_dropped: get(&self.events_dropped),
            requests: get(&self.control_handled),
            acks_dropped: by.ring_full + by.late + by.client_gone,
            acks_dropped_by: by,
        }
    }
}

/// The loop thread's publishing half.
pub struct RingBus {
    states: Producer<State>,
    events: Producer<Event>,
    counters: Arc<BusCounters>,
}

impl RingBus {
    /// Free room in the state ring. A replay, which may run faster than the
    /// bus thread publishes, waits for room instead of dropping states; a
    /// live run never waits.
    pub fn state_room(&self) -> usize {
        self.states.slots()
    }

    /// Whether the bus thread has gone (it panicked): nothing empties the
    /// rings any more, so waiting for room would wait for ever.
    pub fn abandoned(&self) -> bool {
        self.states.is_abandoned()
    }
}

/// The loop thread's end of `<prefix>/control`: the requests the bus thread
/// forwards, and the answers it waits for.
pub struct RingControl {
    requests: Consumer<ControlRequest>,
    responses: Producer<ControlResponse>,
    counters: Arc<BusCounters>,
}

impl RingControl {
    /// Hands each pending request to `handle` and sends its answer back.
    /// Never blocks.
    pub fn poll(&mut self, handle: &mut dyn FnMut(&ControlRequest) -> ControlResponse) {
        while let Ok(r) = self.requests.pop() {
            let answer = handle(&r);
            // Full only when late answers (to requests the bus thread gave
            // up waiting for) pile up: that client already had its Busy.
            if self.responses.push(answer).is_err() {
                self.counters.acks_ring_full.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

impl Bus for RingBus {
    fn publish_state(&mut self, state: &State) {
        if self.states.push(*state).is_err() {
            self.counters.states_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn publish_event(&mut self, event: &Event) {
        if self.events.push(*event).is_err() {
            self.counters.events_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The bus thread: owns the iceoryx2 node and ports (created on it: they are `!Send`).
pub struct BusThread {
    pub counters: Arc<BusCounters>,
    stop: Arc<AtomicBool>,
    handle: std::thread::JoinHandle<()>,
}

impl BusThread {
    /// Publishes what is still in the rings, stops the thread, and says
    /// what the bus did, with the thread's panic if it panicked.
    pub fn finish(self) -> BusSummary {
        self.stop.store(true, Ordering::SeqCst);
        let panicked = self.handle.join().err().map(|p| panic_message(&*p));
        self.counters.summary(panicked)
    }
}

/// A panic's message (`panic!` with a literal, or formatted).
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    match (
        payload.downcast_ref::<&str>(),
        payload.downcast_ref::<String>(),
    ) {
        (Some(s), _) => (*s).to_string(),
        (_, Some(s)) => s.clone(),
        _ => "(no message)".to_string(),
    }
}

/// The bus thread's iceoryx2 side (created on that thread: ports are `!Send`).
struct Ports {
    _node: ipc::IpcNode,
    state: StatePublisher,
    events: EventPublisher,
    control: ControlServer,
    /// Declared last, so released after the ports are gone.
    _claim: ipc::PrefixClaim,
}

impl Ports {
    fn open(prefix: &ServicePrefix) -> Result<Ports, IpcError> {
        // One rdbd per prefix: a second (a run or a replay) stops here,
        // before the run starts, naming the one that holds it.
        let claim = ipc::claim_prefix(prefix)?;
        let (node, _cleaned) = ipc::create_node("rdbd")?;
        Ok(Ports {
            state: ipc::state_publisher(&node, prefix)?,
            events: ipc::event_publisher(&node, prefix)?,
            control: ipc::control_server(&node, prefix)?,
            _node: node,
            _claim: claim,
        })
    }
}

/// The bus thread's end of the rings.
struct RingEnds {
    states: Consumer<State>,
    events: Consumer<Event>,
    requests: Producer<ControlRequest>,
    responses: Consumer<ControlResponse>,
}

/// Opens the services on a new thread and returns the loop's halves once they
/// are up (so a shared-memory error is reported before the run starts). The
/// thread keeps off `avoid_cpu` (the loop's) where there is another CPU.
/// Spawn it from an ordinary thread: it inherits its creator's scheduling.
pub fn spawn_bus_thread(
    prefix: ServicePrefix,
    avoid_cpu: Option<usize>,
) -> Result<(RingBus, RingControl, BusThread), IpcError> {
    let (state_tx, state_rx) = RingBuffer::<State>::new(STATE_RING);
    let (event_tx, event_rx) = RingBuffer::<Event>::new(EVENT_RING);
    let (request_tx, request_rx) = RingBuffer::<ControlRequest>::new(CONTROL_RING);
    let (response_tx, response_rx) = RingBuffer::<ControlResponse>::new(CONTROL_RING);
    let ends = RingEnds {
        states: state_rx,
        events: event_rx,
        requests: request_tx,
        responses: response_rx,
    };
    let counters = Arc::new(BusCounters::default());
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), IpcError>>();
    let (c, s) = (counters.clone(), stop.clone());
    let handle = std::thread::Builder::new()
        .name("rdbd-bus".into())
        .spawn(move || {
            if let Some(cpu) = avoid_cpu {
                crate::rt::keep_off_cpu(cpu);
            }
            match Ports::open(&prefix) {
                Ok(ports) => {
                    let _ = ready_tx.send(Ok(()));
                    relay(ports, ends, &c, &s);
                }
                // Reported through `ready`; the thread has nothing more to do.
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            }
        })
        .map_err(|e| IpcError::Node {
            node: "rdbd-bus".into(),
            detail: e.to_string(),
        })?;
    match ready_rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => {
            let _ = handle.join();
            return Err(e);
        }
        Err(_) => {
            return Err(IpcError::Node {
                node: "rdbd-bus".into(),
                detail: "bus thread died".into(),
            })
        }
    }
    let bus = RingBus {
        states: state_tx,
        events: event_tx,
        counters: counters.clone(),
    };
    let control = RingControl {
        requests: request_rx,
        responses: response_tx,
        counters: counters.clone(),
    };
    Ok((
        bus,
        control,
        BusThread {
            counters,
            stop,
            handle,
        },
    ))
}

/// The bus thread's work until `stop`: every ~0.5 ms, publish what the loop
/// pushed (events first, numbered; then states), tell the log what changed,
/// and serve control requests.
fn relay(mut ports: Ports, mut ends: RingEnds, counters: &BusCounters, stop: &AtomicBool) {
    let mut narrator = narrate::Narrator::default();
    let mut last_mode = Mode::Idle;
    let mut last_connect = Instant::now();
    let mut event_seq: u32 = 0;
    loop {
        // History reaches a new reader only when the publisher looks for
        // new connections: do that every 100 ms, so a logger or monitor
        // joining mid-run learns the run's events without waiting for the
        // next one.
        if last_connect.elapsed() >= Duration::from_millis(100) {
            ports.events.update_connections();
            ports.state.update_connections();
            last_connect = Instant::now();
        }
        let stopping = stop.load(Ordering::SeqCst);
        while let Ok(mut e) = ends.events.pop() {
            e.seq = event_seq;
            event_seq = event_seq.wrapping_add(1);
            ports.events.publish(&e);
            if let Some(note) = narrator.on_event(&e) {
                note.emit();
            }
        }
        while let Ok(st) = ends.states.pop() {
            last_mode = st.mode().unwrap_or(last_mode);
            if ports.state.publish(&st) {
                counters.states_published.fetch_add(1, Ordering::Relaxed);
            } else {
                counters
                    .states_publish_failed
                    .fetch_add(1, Ordering::Relaxed);
            }
            for note in narrator.on_state(&st) {
                note.emit();
            }
        }
        if stopping {
            // Answers still here came after their request's wait ended.
            while ends.responses.pop().is_ok() {
                counters.acks_late.fetch_add(1, Ordering::Relaxed);
            }
            return;
        }
        ports.control.poll(|req| {
            counters.control_handled.fetch_add(1, Ordering::Relaxed);
            forward_request(req, &mut ends, last_mode, counters)
        });
        counters
            .acks_client_gone
            .store(ports.control.response_failed, Ordering::Relaxed);
        std::thread::sleep(Duration::from_micros(500));
    }
}

/// Hands one control request to the loop and waits up to
/// [`CONTROL_ANSWER_TIMEOUT`] for its answer; `Busy` if the ring is full or
/// the loop does not answer in time (a loop that has ended, or stalls).
fn forward_request(
    req: &ControlRequest,
    ends: &mut RingEnds,
    mode: Mode,
    counters: &BusCounters,
) -> ControlResponse {
    let busy = || ControlResponse::rejected(req.id, RejectReason::Busy, mode, [0.0; 3]);
    if ends.requests.push(*req).is_err() {
        return busy();
    }
    let asked = Instant::now();
    loop {
        // A late answer to an earlier, timed-out request is dropped (its
        // client was told Busy), and counted.
        if let Ok(r) = ends.responses.pop() {
            if r.id == req.id {
                return r;
            }
            counters.acks_late.fetch_add(1, Ordering::Relaxed);
        }
        if asked.elapsed() > CONTROL_ANSWER_TIMEOUT {
            return busy();
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}
