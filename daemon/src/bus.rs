//! The loop's bus. Two halves:
//!
//! - [`RingBus`], on the loop thread: pushes each cycle's [`State`] and every
//!   [`Event`] into wait-free SPSC rings (`rtrb`) and takes control requests
//!   from a third. Never blocks, never allocates: a full ring drops and counts.
//! - the bus thread ([`spawn_bus_thread`]), a normal thread: drains the rings
//!   into iceoryx2 (`rdb/state`, `rdb/events`) and serves `rdb/control`,
//!   forwarding each request to the loop and its answer back.
//!
//! Why not publish from the loop directly: iceoryx2 0.10 allocates a 48-byte
//! `Rc` for every loaned sample (`ChunkMutSharedState::new`), and its ports
//! take an internal lock; the loop thread must do neither. The hop costs up
//! to one period of latency to readers, none to the loop.

use crate::run::Bus;
use ipc::{
    ControlRequest, ControlResponse, ControlServer, Event, EventPublisher, IpcError, Mode,
    RejectReason, ServicePrefix, State, StatePublisher,
};
use rtrb::{Consumer, Producer, RingBuffer};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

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
    pub events_dropped: AtomicU64,
    /// Samples published into shared memory.
    pub states_published: AtomicU64,
    /// Samples iceoryx2 refused (no free chunk to loan).
    pub states_publish_failed: AtomicU64,
    pub control_handled: AtomicU64,
}

/// The loop thread's half.
pub struct RingBus {
    states: Producer<State>,
    events: Producer<Event>,
    requests: Consumer<ControlRequest>,
    responses: Producer<ControlResponse>,
    counters: Arc<BusCounters>,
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

    fn poll_requests(&mut self, handle: &mut dyn FnMut(&ControlRequest) -> ControlResponse) {
        while let Ok(r) = self.requests.pop() {
            let answer = handle(&r);
            // The ring holds CONTROL_RING answers and the bus thread waits for
            // each before sending the next request: it cannot be full.
            let _ = self.responses.push(answer);
        }
    }
}

/// The bus thread: owns the iceoryx2 node and ports (created on it: they are `!Send`).
pub struct BusThread {
    pub counters: Arc<BusCounters>,
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<Result<(), IpcError>>>,
}

impl BusThread {
    /// Publishes what is still in the rings, then stops the thread.
    pub fn finish(mut self) -> Result<(), IpcError> {
        self.stop.store(true, Ordering::SeqCst);
        match self.handle.take().map(|h| h.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Ok(()),
            None => Ok(()),
        }
    }
}

struct Ports {
    _node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    state: StatePublisher,
    events: EventPublisher,
    control: ControlServer,
}

/// Opens the services on a new thread and returns the loop's half once they
/// are up (so a shared-memory error is reported before the run starts). The
/// thread keeps off `avoid_cpu` (the loop's) where there is another CPU.
/// Spawn it from an ordinary thread: it inherits its creator's scheduling.
pub fn spawn_bus_thread(
    prefix: ServicePrefix,
    avoid_cpu: Option<usize>,
) -> Result<(RingBus, BusThread), IpcError> {
    let (state_tx, mut state_rx) = RingBuffer::<State>::new(STATE_RING);
    let (event_tx, mut event_rx) = RingBuffer::<Event>::new(EVENT_RING);
    let (mut request_tx, request_rx) = RingBuffer::<ControlRequest>::new(CONTROL_RING);
    let (response_tx, mut response_rx) = RingBuffer::<ControlResponse>::new(CONTROL_RING);
    let counters = Arc::new(BusCounters::default());
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), IpcError>>();
    let (c, s) = (counters.clone(), stop.clone());
    let handle = std::thread::Builder::new()
        .name("rdbd-bus".into())
        .spawn(move || -> Result<(), IpcError> {
            if let Some(cpu) = avoid_cpu {
                crate::rt::keep_off_cpu(cpu);
            }
            let open = || -> Result<Ports, IpcError> {
                let (node, _cleaned) = ipc::create_node("rdbd")?;
                Ok(Ports {
                    state: ipc::state_publisher(&node, &prefix)?,
                    events: ipc::event_publisher(&node, &prefix)?,
                    control: ipc::control_server(&node, &prefix)?,
                    _node: node,
                })
            };
            let mut ports = match open() {
                Ok(p) => {
                    let _ = ready_tx.send(Ok(()));
                    p
                }
                Err(e) => {
                    // Reported through `ready`; the thread has nothing more to do.
                    let _ = ready_tx.send(Err(e));
                    return Ok(());
                }
            };
            let mut last_mode = Mode::Idle;
            let mut last_connect = Instant::now();
            loop {
                // History reaches a new reader only when the publisher looks for
                // new connections: do that every 100 ms, so a logger or monitor
                // joining mid-run learns the run's events without waiting for
                // the next one.
                if last_connect.elapsed() >= Duration::from_millis(100) {
                    ports.events.update_connections();
                    ports.state.update_connections();
                    last_connect = Instant::now();
                }
                let stopping = s.load(Ordering::SeqCst);
                while let Ok(e) = event_rx.pop() {
                    ports.events.publish(&e);
                }
                while let Ok(st) = state_rx.pop() {
                    last_mode = st.mode().unwrap_or(last_mode);
                    if ports.state.publish(&st) {
                        c.states_published.fetch_add(1, Ordering::Relaxed);
                    } else {
                        c.states_publish_failed.fetch_add(1, Ordering::Relaxed);
                    }
                }
                if stopping {
                    return Ok(());
                }
                ports.control.poll(|req| {
                    c.control_handled.fetch_add(1, Ordering::Relaxed);
                    if request_tx.push(*req).is_err() {
                        return ControlResponse::rejected(
                            req.id,
                            RejectReason::Busy,
                            last_mode,
                            [0.0; 3],
                        );
                    }
                    let asked = Instant::now();
                    loop {
                        // A late answer to an earlier, timed-out request is dropped.
                        if let Ok(r) = response_rx.pop() {
                            if r.id == req.id {
                                return r;
                            }
                        }
                        if asked.elapsed() > CONTROL_ANSWER_TIMEOUT {
                            return ControlResponse::rejected(
                                req.id,
                                RejectReason::Busy,
                                last_mode,
                                [0.0; 3],
                            );
                        }
                        std::thread::sleep(Duration::from_micros(200));
                    }
                });
                std::thread::sleep(Duration::from_micros(500));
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
        requests: request_rx,
        responses: response_tx,
        counters: counters.clone(),
    };
    Ok((
        bus,
        BusThread {
            counters,
            stop,
            handle: Some(handle),
        },
    ))
}
