//! Run files damaged inside a chunk, read back: the damage is an error that
//! names it, and reading goes on after the chunk.

use runfile::Records;

/// Found by `make fuzz` (logger/fuzz, target read_run): an uncompressed
/// chunk whose records run past its records length. mcap's reader took
/// them on trust and its count of what was left in the chunk underflowed
/// (a panic with overflow checks; without them a count near 2^64 to read
/// on from). Now the chunk is refused before mcap reads its records.
#[test]
fn a_record_past_its_chunks_records_is_an_error_and_the_reading_ends() {
    let bytes = include_bytes!("data/chunk-record-past-its-records.mcap");
    let items: Vec<_> = Records::new(bytes).take(1000).collect();
    assert!(items.len() < 1000, "the reading ends");
    let errors: Vec<String> = items
        .iter()
        .filter_map(|i| i.as_ref().err().map(|e| e.to_string()))
        .collect();
    assert!(
        errors
            .iter()
            .any(|e| e.contains("Chunk ended in the middle of a record")),
        "{errors:?}"
    );
}
