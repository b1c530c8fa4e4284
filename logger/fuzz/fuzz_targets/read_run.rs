//! The run-file reader (`rdbd --replay`, `rdb-log export`) under arbitrary
//! bytes and mutated real recordings (seeds/). It must never panic nor
//! allocate beyond its bound (a record no larger than the file or
//! `RECORD_LIMIT_FLOOR`; `make fuzz` runs it under a memory limit), and it
//! must end: after a damaged chunk it reads on, after other damage it stops.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rdb_log::read::{read_run_from_bytes, Records};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = read_run_from_bytes(Path::new("fuzz.mcap"), data);
    for _ in Records::new(data) {}
});
