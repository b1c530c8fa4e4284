//! Damaging MCAP files as a disk or a copy would: where an rdb-log file's
//! records, lengths and chunk data lie, and single bit flips in them.
//! Parsed by hand from the MCAP layout (opcode, u64 length, body), so a test
//! does not depend on the reader it checks.

use std::ops::Range;

/// The magic bytes at both ends of an MCAP file.
const MAGIC_LEN: usize = 8;
/// Opcode and length before every record's body.
const RECORD_HEAD: usize = 9;
const OP_CHUNK: u8 = 0x06;

/// One record between chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordAt {
    /// Where its opcode is.
    pub offset: usize,
    /// Its type.
    pub opcode: u8,
    /// Its body's length.
    pub len: usize,
}

impl RecordAt {
    /// Where it ends.
    pub fn end(&self) -> usize {
        self.offset + RECORD_HEAD + self.len
    }
}

fn u64_at(buf: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(buf[at..at + 8].try_into().unwrap())
}

fn u32_at(buf: &[u8], at: usize) -> usize {
    u32::from_le_bytes(buf[at..at + 4].try_into().unwrap()) as usize
}

/// The whole records of `buf` after the magic, in order, up to the first
/// one that does not fit (a cut file's unfinished chunk).
pub fn records(buf: &[u8]) -> Vec<RecordAt> {
    let mut out = Vec::new();
    let mut at = MAGIC_LEN;
    while at + RECORD_HEAD <= buf.len() {
        let len = u64_at(buf, at + 1);
        if len > (buf.len() - at - RECORD_HEAD) as u64 {
            break;
        }
        let r = RecordAt {
            offset: at,
            opcode: buf[at],
            len: len as usize,
        };
        out.push(r);
        at = r.end();
    }
    out
}

/// Every length field of the whole records of `buf`, as (offset, bytes):
/// each record's length, and in a chunk's header its uncompressed size,
/// compression name length and compressed size.
pub fn length_fields(buf: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for r in records(buf) {
        out.push((r.offset + 1, 8));
        if r.opcode == OP_CHUNK {
            // start time, end time, uncompressed size, CRC, compression, compressed size
            let body = r.offset + RECORD_HEAD;
            out.push((body + 16, 8));
            out.push((body + 28, 4));
            let compression = u32_at(buf, body + 28);
            out.push((body + 32 + compression, 8));
        }
    }
    out
}

/// The compressed data of each whole chunk of `buf`.
pub fn chunk_data(buf: &[u8]) -> Vec<Range<usize>> {
    records(buf)
        .into_iter()
        .filter(|r| r.opcode == OP_CHUNK)
        .map(|r| {
            let body = r.offset + RECORD_HEAD;
            let compression = u32_at(buf, body + 28);
            let data = body + 32 + compression + 8;
            data..r.end()
        })
        .collect()
}

/// `buf` with bit `bit` of byte `offset` flipped.
pub fn flipped(buf: &[u8], offset: usize, bit: u32) -> Vec<u8> {
    let mut b = buf.to_vec();
    b[offset] ^= 1 << bit;
    b
}

/// Every message's channel, sequence and data, read without checking any
/// CRC (as rdb-log read files before it checked them), or None when the
/// reading failed. Lengths are bounded by the file (beyond it rdb-log's
/// old reader aborted).
pub fn messages_unchecked(buf: &[u8]) -> Option<Vec<(u16, u32, Vec<u8>)>> {
    use mcap::sans_io::{LinearReaderOptions, MessageReadEvent, MessageReader};
    let options = LinearReaderOptions::default().with_record_length_limit(buf.len());
    let mut reader = MessageReader::new_with_options(options);
    let mut rest = buf;
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            MessageReadEvent::ReadRequest(need) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            MessageReadEvent::Message(m) => {
                out.push((m.channel.id, m.sequence, m.data.into_owned()))
            }
        }
    }
    Some(out)
}

/// The first bit flip, byte by byte through the data of `buf`'s chunk
/// `chunk`, that changes a message while the file still reads without an
/// error when no CRC is checked: a damage only the chunk's CRC tells.
pub fn silently_altering_flip(buf: &[u8], chunk: usize) -> Option<(usize, u32)> {
    let original = messages_unchecked(buf).expect("an undamaged file");
    let data = chunk_data(buf).get(chunk)?.clone();
    for offset in data {
        for bit in 0..8 {
            let damaged = flipped(buf, offset, bit);
            if let Some(m) = messages_unchecked(&damaged) {
                if m.len() == original.len() && m != original {
                    return Some((offset, bit));
                }
            }
        }
    }
    None
}
