//! Encoding a cycle's messages allocates nothing once the buffer has grown to
//! a message's size (the writer thread does this 2000 times a second).

use contract::{write_json, EventMessage, Source, StateMessage, TimingMessage};
use ipc::{Event, EventKind, State};

#[test]
fn encoding_into_a_grown_buffer_allocates_nothing() {
    let mut buf = Vec::with_capacity(4096);
    let mut s = State {
        run_id: 1,
        mode: 2,
        psi: f64::NAN,
        ..State::default()
    };
    let e = Event::new(EventKind::Gap, 1, 2, 3).with_text("rdb-log: cycles missing");
    let mut ok = true;
    // allocation-counter counts this thread only.
    let info = allocation_counter::measure(|| {
        for c in 0..1000u64 {
            s.cycle = c;
            s.t_run_ns = c * 1_000_000;
            s.theta_ref[0] = (c as f64 * 1e-3).sin();
            ok &= write_json(&StateMessage::from(&s), &mut buf).is_ok();
            ok &= write_json(&TimingMessage::from(&s), &mut buf).is_ok();
            ok &= write_json(&EventMessage::new(&e, Source::RdbLog), &mut buf).is_ok();
        }
    });
    assert!(ok, "an encode failed");
    assert_eq!(
        info.count_total, 0,
        "encoding allocated {} times ({} bytes)",
        info.count_total, info.bytes_total
    );
}
