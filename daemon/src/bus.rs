//! The loop's bus over iceoryx2: `rdb/state` every cycle, `rdb/events`, and
//! the `rdb/control` server. Ports are `!Send`: build this on the loop thread.

use crate::run::Bus;
use ipc::{
    ControlRequest, ControlResponse, ControlServer, Event, EventPublisher, IpcError, ServicePrefix,
    State, StatePublisher,
};

pub struct IpcBus {
    // Kept alive for the ports; dropped last.
    _node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    state: StatePublisher,
    events: EventPublisher,
    control: ControlServer,
    /// Dead nodes removed at start-up (processes killed with -9).
    pub cleaned_dead_nodes: u64,
}

impl IpcBus {
    /// Creates the node (cleaning dead ones, so call it before the loop) and
    /// the three ports.
    pub fn open(prefix: &ServicePrefix) -> Result<IpcBus, IpcError> {
        let (node, cleaned) = ipc::create_node("rdbd")?;
        let state = ipc::state_publisher(&node, prefix)?;
        let events = ipc::event_publisher(&node, prefix)?;
        let control = ipc::control_server(&node, prefix)?;
        Ok(IpcBus {
            _node: node,
            state,
            events,
            control,
            cleaned_dead_nodes: cleaned,
        })
    }

    pub fn state_stats(&self) -> ipc::PublishStats {
        self.state.stats()
    }
}

impl Bus for IpcBus {
    fn publish_state(&mut self, state: &State) {
        self.state.publish(state);
    }

    fn publish_event(&mut self, event: &Event) {
        self.events.publish(event);
    }

    fn poll_requests(&mut self, handle: &mut dyn FnMut(&ControlRequest) -> ControlResponse) {
        self.control.poll(handle);
    }
}
