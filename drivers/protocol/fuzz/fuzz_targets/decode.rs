//! The decoder under arbitrary input. The first byte picks the mode:
//!
//! - even: the rest is a raw byte stream, fed whole, in chunks of
//!   `first / 2` bytes (at least 1) and byte by byte. It must never panic,
//!   the chunking must not change the results, every error must be one of the
//!   documented ones with consistent fields, and every frame it yields must
//!   re-encode to exactly the bytes it was decoded from. The board endpoint
//!   gets the same stream and must never drive a duty beyond full scale.
//! - odd: the rest is a frame body (type byte and payload) that gets a correct
//!   CRC and COBS, so the fuzzer explores what lies behind the CRC check (raw
//!   bytes pass it once in 65536). The result must be the one docs/protocol.md
//!   specifies for that body.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rdb_protocol::{
    cobs, crc16, AdcReadings, BoardConfig, BoardEndpoint, BoardHardware, DecodeError, Decoder,
    Error, ErrorKind, Frame, FrameType, Magnets, CRC_LEN, MAX_INNER_LEN, MAX_WIRE_LEN, TYPE_LEN,
};

struct NullHardware {
    max_duty: u16,
}

impl BoardHardware for NullHardware {
    fn read_adc(&mut self) -> AdcReadings {
        AdcReadings::default()
    }
    fn set_pwm(&mut self, duty: [i16; 3]) {
        for d in duty {
            self.max_duty = self.max_duty.max(d.unsigned_abs());
        }
    }
    fn set_magnets(&mut self, _magnets: Magnets) {}
    fn uart_write(&mut self, _frame: &[u8]) -> bool {
        true
    }
}

fn wire(frame: &Frame) -> ([u8; MAX_WIRE_LEN], usize) {
    let mut buf = [0u8; MAX_WIRE_LEN];
    let n = frame
        .encode(&mut buf)
        .expect("MAX_WIRE_LEN fits every frame");
    (buf, n)
}

/// The documented errors only, with fields that agree with the table in
/// docs/protocol.md. The wildcard arm catches a variant added without that.
fn check_error(e: DecodeError) {
    let kind = match e {
        DecodeError::Cobs | DecodeError::Overflow => ErrorKind::Framing,
        DecodeError::TooShort { len } => {
            assert!(usize::from(len) < TYPE_LEN + CRC_LEN, "{e:?}");
            ErrorKind::Framing
        }
        DecodeError::Crc { computed, received } => {
            assert_ne!(computed, received);
            ErrorKind::Checksum
        }
        DecodeError::UnknownType { type_byte } => {
            assert_eq!(FrameType::from_u8(type_byte), None);
            ErrorKind::Unsupported
        }
        DecodeError::BadLength {
            type_byte,
            expected,
            actual,
        } => {
            let ty = FrameType::from_u8(type_byte).expect("BadLength of a known type");
            assert_eq!(usize::from(expected), ty.payload_len());
            assert_ne!(expected, actual);
            ErrorKind::Framing
        }
        other => panic!("undocumented decode error {other:?}"),
    };
    assert_eq!(e.kind(), kind);
}

/// Feeds `stream` byte by byte; checks every result against the bytes since
/// the previous 0x00 and returns the results.
fn decode_checked(stream: &[u8], out: &mut Vec<Result<Frame, DecodeError>>) {
    let mut d = Decoder::new();
    let mut start = 0;
    for (i, &b) in stream.iter().enumerate() {
        if let Some(r) = d.push(b) {
            match r {
                Ok(frame) => {
                    assert_eq!(b, 0, "a frame ends at its delimiter");
                    let (buf, n) = wire(&frame);
                    assert_eq!(
                        &buf[..n],
                        &stream[start..=i],
                        "{frame:?} re-encodes differently"
                    );
                }
                Err(e) => check_error(e),
            }
            out.push(r);
        }
        if b == 0 {
            start = i + 1;
        }
    }
}

fn raw_stream(chunk: usize, stream: &[u8]) {
    let mut bytewise = Vec::new();
    decode_checked(stream, &mut bytewise);

    let mut whole = Decoder::new();
    assert!(whole.feed(stream).eq(bytewise.iter().copied()));
    let mut chunked = Decoder::new();
    let mut expected = bytewise.iter().copied();
    for piece in stream.chunks(chunk) {
        for r in chunked.feed(piece) {
            assert_eq!(expected.next(), Some(r));
        }
    }
    assert_eq!(expected.next(), None);

    let mut board = BoardEndpoint::new(NullHardware { max_duty: 0 }, BoardConfig::DEFAULT);
    for (i, piece) in stream.chunks(chunk).enumerate() {
        board.on_rx_bytes(piece);
        board.on_tick((i as u32).wrapping_mul(1000));
    }
    assert!(board.hardware().max_duty <= 10_000);
}

fn sealed_body(body: &[u8]) {
    // Twice the longest body is enough to reach Overflow.
    let body = &body[..body.len().min(2 * MAX_INNER_LEN)];
    let mut inner = [0u8; 2 * MAX_INNER_LEN + CRC_LEN];
    inner[..body.len()].copy_from_slice(body);
    let inner_len = body.len() + CRC_LEN;
    inner[body.len()..inner_len].copy_from_slice(&crc16(body).to_le_bytes());
    // A 0x00 first, as a sender may put one, then the frame and its 0x00.
    let mut stream = [0u8; 2 * MAX_INNER_LEN + CRC_LEN + 3];
    let n = cobs::encode(&inner[..inner_len], &mut stream[1..]).expect("COBS bound fits");
    let stream = &stream[..n + 2];

    let mut results = Vec::new();
    decode_checked(stream, &mut results);

    let expected = if inner_len > MAX_INNER_LEN {
        Err(DecodeError::Overflow)
    } else if body.is_empty() {
        Err(DecodeError::TooShort { len: 2 })
    } else {
        match FrameType::from_u8(body[0]) {
            None => Err(DecodeError::UnknownType { type_byte: body[0] }),
            Some(ty) if body.len() - TYPE_LEN != ty.payload_len() => Err(DecodeError::BadLength {
                type_byte: body[0],
                expected: ty.payload_len() as u8,
                actual: (body.len() - TYPE_LEN) as u8,
            }),
            // decode_checked has already compared its bytes with `stream`.
            Some(ty) => {
                let [Ok(frame)] = results[..] else {
                    panic!("{body:02X?} gave {results:?}");
                };
                assert_eq!(frame.frame_type(), ty);
                return;
            }
        }
    };
    assert_eq!(results, [expected], "body {body:02X?}");
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    if mode & 1 == 0 {
        raw_stream(usize::from(mode / 2).max(1), rest);
    } else {
        sealed_body(rest);
    }
});
