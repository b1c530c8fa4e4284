//! `rdb-log recover` under arbitrary bytes and mutated real recordings
//! (seeds/), written into memory. It must never panic nor allocate beyond
//! its bound (`make fuzz` runs it under a memory limit), and what it writes
//! must be a whole MCAP file, whatever it was given: every record reads
//! back without damage, and it holds the messages recovery counted.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rdb_log::read::{Item, Records};
use rdb_log::recover::recover_into;
use std::io::Cursor;

fuzz_target!(|data: &[u8]| {
    // Only the sink can fail, and memory does not.
    let r = recover_into(data, ".run_1_1.mcap.part", Cursor::new(Vec::new()))
        .expect("recovery into memory");
    let Some(sink) = r.sink else {
        assert_eq!(r.result.messages, 0);
        return;
    };
    let out = sink.into_inner();
    let mut messages = 0;
    for item in Records::new(&out) {
        match item.expect("a recovered file reads whole") {
            Item::Message(_) => messages += 1,
            Item::Header { .. } | Item::Metadata(_) => {}
        }
    }
    assert_eq!(
        messages, r.result.messages,
        "every message recovered is in the file"
    );
});
