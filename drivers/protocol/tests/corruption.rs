//! Three million frames through one decoder, most of them damaged the ways a
//! serial link damages them: bytes changed, the tail lost, bytes repeated,
//! two frames spliced, plain noise. A seeded generator, so that a failure
//! reproduces (the proptests in codec.rs explore; this one counts). About 2 s
//! in the dev profile.
//!
//! Asserted: nothing panics; every error is one of the documented ones
//! (docs/protocol.md, "What a receiver does with a bad frame") with the kind
//! that table gives; every frame that decodes re-encodes to exactly the bytes
//! it came from; an intact frame always decodes; damage the CRC is
//! guaranteed to catch is always caught; and a damaged frame is accepted no
//! more often than a 16-bit CRC allows.

use rdb_protocol::{
    AdcReadings, Command, DecodeError, Decoder, Error, ErrorKind, Frame, FrameType, Hello,
    HelloRequest, MagnetPolicy, Magnets, ProtocolVersion, Sample, StatusFlags, CRC_LEN,
    MAX_WIRE_LEN, TYPE_LEN,
};

/// Frames generated; each gets one kind of damage (or none) in turn.
const CASES: usize = 3_000_000;
const SEED: u64 = 0x5EED_0F12;

/// SplitMix64: tiny, fast, and good enough to pick bytes and positions.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (n > 0; the modulo bias is irrelevant here).
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn u8(&mut self) -> u8 {
        self.next() as u8
    }
    fn u16(&mut self) -> u16 {
        self.next() as u16
    }
    fn u32(&mut self) -> u32 {
        self.next() as u32
    }
}

fn random_frame(rng: &mut Rng) -> Frame {
    let version = |rng: &mut Rng| ProtocolVersion {
        major: rng.u8(),
        minor: rng.u8(),
    };
    match rng.below(6) {
        0 => Frame::Hello(Hello {
            version: version(rng),
            adc_bits: rng.u8(),
            magnet_policy: MagnetPolicy::from_u8(rng.u8()),
            pwm_full_scale: rng.u16(),
            sample_period_us: rng.u16(),
            watchdog_timeout_ms: rng.u16(),
            board_id: rng.u32(),
        }),
        1 => Frame::Sample(Sample {
            seq: rng.u32(),
            board_time_us: rng.u32(),
            adc: AdcReadings {
                pots: [rng.u16(), rng.u16(), rng.u16()],
                motor_shunt: rng.u16(),
                magnet_shunt: rng.u16(),
            },
            status: StatusFlags::from_bits(rng.u16()),
            last_command_seq: rng.u32(),
        }),
        2 => Frame::HelloRequest(HelloRequest {
            version: version(rng),
        }),
        3 => Frame::Command(Command {
            seq: rng.u32(),
            duty: [rng.u16() as i16, rng.u16() as i16, rng.u16() as i16],
            magnets: Magnets::from_bits(rng.u8()),
            last_sample_seq: rng.u32(),
        }),
        4 => Frame::Start,
        _ => Frame::Stop,
    }
}

/// The frame's COBS bytes, without the delimiter.
fn cobs_bytes(frame: &Frame) -> Vec<u8> {
    let mut buf = [0u8; MAX_WIRE_LEN];
    let n = frame.encode(&mut buf).unwrap();
    buf[..n - 1].to_vec()
}

/// Indices of the COBS code bytes in `enc` (a frame's COBS bytes).
fn code_positions(enc: &[u8]) -> Vec<usize> {
    let mut at = Vec::new();
    let mut i = 0;
    while i < enc.len() {
        at.push(i);
        i += usize::from(enc[i]);
    }
    at
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Damage {
    None,
    /// One data byte (not a COBS code byte) changed to another non-zero
    /// value: a burst of at most 8 bits in the inner frame, which
    /// CRC-16/CCITT detects always.
    DataByte,
    /// 1 to 4 bytes anywhere replaced by random values (0x00 included, which
    /// splits the frame).
    Flip,
    /// Every data byte after the type byte replaced by a random non-zero
    /// value, the COBS code bytes kept: the frame reaches the CRC check with
    /// contents that are random to it.
    Scramble,
    /// The tail lost: the delimiter comes early.
    Truncate,
    /// A run of bytes received twice.
    Duplicate,
    /// The head of one frame, then the tail of another (bytes and a delimiter
    /// lost in between).
    Splice,
    /// Random bytes, 0x00 included.
    Noise,
}

const DAMAGES: [Damage; 8] = [
    Damage::None,
    Damage::DataByte,
    Damage::Flip,
    Damage::Scramble,
    Damage::Truncate,
    Damage::Duplicate,
    Damage::Splice,
    Damage::Noise,
];

/// Damages `a` (and splices with `b`); returns the bytes to send before a
/// delimiter.
fn damage(rng: &mut Rng, how: Damage, a: &[u8], b: &[u8]) -> Vec<u8> {
    let mut bytes = a.to_vec();
    match how {
        Damage::None => {}
        Damage::DataByte => {
            let codes = code_positions(a);
            let data: Vec<usize> = (0..a.len()).filter(|i| !codes.contains(i)).collect();
            // Start and Stop are code byte, type byte, two CRC bytes: never
            // all code bytes, since the type byte is never 0x00.
            let i = data[rng.below(data.len())];
            let mut v = a[i];
            while v == a[i] || v == 0 {
                v = rng.u8();
            }
            bytes[i] = v;
        }
        Damage::Flip => {
            for _ in 0..1 + rng.below(4) {
                let i = rng.below(bytes.len());
                bytes[i] = rng.u8();
            }
        }
        Damage::Scramble => {
            let codes = code_positions(a);
            // Index 1 is the type byte (never 0x00, so never a code byte).
            for (i, byte) in bytes.iter_mut().enumerate().skip(2) {
                if !codes.contains(&i) {
                    *byte = 1 + rng.below(255) as u8;
                }
            }
        }
        Damage::Truncate => bytes.truncate(rng.below(a.len())),
        Damage::Duplicate => {
            let start = rng.below(a.len());
            let end = start + 1 + rng.below(a.len() - start);
            let run = a[start..end].to_vec();
            bytes.splice(end..end, run);
        }
        Damage::Splice => {
            bytes.truncate(1 + rng.below(a.len()));
            bytes.extend_from_slice(&b[rng.below(b.len())..]);
        }
        Damage::Noise => {
            bytes = (0..rng.below(40)).map(|_| rng.u8()).collect();
        }
    }
    bytes
}

/// The documented errors with their kinds (docs/protocol.md), and fields
/// that agree with each other. The wildcard arm catches a new variant.
fn check_error(e: DecodeError) {
    let kind = match e {
        DecodeError::Cobs | DecodeError::Overflow => ErrorKind::Framing,
        DecodeError::TooShort { len } => {
            assert!(usize::from(len) < TYPE_LEN + CRC_LEN, "{e:?}");
            ErrorKind::Framing
        }
        DecodeError::Crc { computed, received } => {
            assert_ne!(computed, received, "{e:?}");
            ErrorKind::Checksum
        }
        DecodeError::UnknownType { type_byte } => {
            assert_eq!(FrameType::from_u8(type_byte), None, "{e:?}");
            ErrorKind::Unsupported
        }
        DecodeError::BadLength {
            type_byte,
            expected,
            actual,
        } => {
            let ty = FrameType::from_u8(type_byte).expect("BadLength names a known type");
            assert_eq!(usize::from(expected), ty.payload_len(), "{e:?}");
            assert_ne!(expected, actual, "{e:?}");
            ErrorKind::Framing
        }
        other => panic!("undocumented decode error {other:?}"),
    };
    assert_eq!(e.kind(), kind, "{e:?}");
    assert!(!e.to_string().is_empty());
}

/// What became of a segment (the bytes up to a delimiter, or an overflow).
#[derive(Debug, Clone, Copy)]
enum Outcome {
    /// Decoded, and it is the frame that was sent.
    Intact,
    /// Decoded, but nobody sent these bytes: the CRC matched damaged bytes.
    FalseAccept,
    Cobs,
    Overflow,
    TooShort,
    Crc,
    /// Rejected after a matching CRC, for its type or its length.
    UnknownType,
    BadLength,
}

const OUTCOMES: usize = 8;

impl Outcome {
    fn of(r: &Result<Frame, DecodeError>, genuine: bool) -> Outcome {
        match r {
            Ok(_) if genuine => Outcome::Intact,
            Ok(_) => Outcome::FalseAccept,
            Err(DecodeError::Cobs) => Outcome::Cobs,
            Err(DecodeError::Overflow) => Outcome::Overflow,
            Err(DecodeError::TooShort { .. }) => Outcome::TooShort,
            Err(DecodeError::Crc { .. }) => Outcome::Crc,
            Err(DecodeError::UnknownType { .. }) => Outcome::UnknownType,
            Err(_) => Outcome::BadLength,
        }
    }
}

#[test]
fn damaged_frames_are_rejected_and_intact_ones_decoded() {
    let mut rng = Rng(SEED);
    let mut decoder = Decoder::new();
    // Outcomes per kind of damage.
    let mut tally = [[0u64; OUTCOMES]; DAMAGES.len()];
    let mut stream = Vec::with_capacity(4 * MAX_WIRE_LEN);
    for case in 0..CASES {
        let how = DAMAGES[case % DAMAGES.len()];
        let (fa, fb) = (random_frame(&mut rng), random_frame(&mut rng));
        let (a, b) = (cobs_bytes(&fa), cobs_bytes(&fb));
        // A 0x00 before and after: each case stands alone, as after a resync.
        stream.clear();
        stream.push(0);
        stream.extend(damage(&mut rng, how, &a, &b));
        stream.push(0);

        let mut results = Vec::new();
        let mut start = 0;
        for (i, &byte) in stream.iter().enumerate() {
            if let Some(r) = decoder.push(byte) {
                let segment = &stream[start..i];
                // Only a delimiter ends a segment (an overflow comes earlier).
                let genuine =
                    byte == 0 && (segment == a || (how == Damage::Splice && segment == b));
                match r {
                    Ok(frame) => {
                        assert_eq!(byte, 0, "case {case}: a frame ends at a delimiter");
                        assert_eq!(
                            cobs_bytes(&frame),
                            segment,
                            "case {case}: {frame:?} does not re-encode to its bytes"
                        );
                        if genuine {
                            assert!(frame == fa || frame == fb, "case {case}: {frame:?}");
                        }
                    }
                    Err(e) => {
                        check_error(e);
                        assert!(!genuine, "case {case}: an intact frame gave {e:?}");
                    }
                }
                tally[case % DAMAGES.len()][Outcome::of(&r, genuine) as usize] += 1;
                results.push(r);
            }
            if byte == 0 {
                start = i + 1;
            }
        }

        match how {
            Damage::None => assert_eq!(results, [Ok(fa)], "case {case}"),
            Damage::DataByte => assert!(
                matches!(results[..], [Err(DecodeError::Crc { .. })]),
                "case {case}: one changed data byte gave {results:?}"
            ),
            // A prefix keeps the type byte and is too short for it.
            Damage::Truncate => assert!(
                results.iter().all(Result::is_err),
                "case {case}: a truncated frame gave {results:?}"
            ),
            _ => {}
        }
    }

    eprintln!("{CASES} cases, seed {SEED:#x}; outcomes per damage:");
    for (how, row) in DAMAGES.iter().zip(&tally) {
        eprintln!("  {how:>9?}: {row:?}");
    }
    eprintln!("  (Intact, FalseAccept, Cobs, Overflow, TooShort, Crc, UnknownType, BadLength)");

    // How often the CRC matched damaged bytes. Damage that is not a short
    // burst looks random to the CRC, which then matches with probability
    // 2^-16 (one of 65536 values): passes are Binomial(checked, 2^-16), and
    // CRC-16 allows their mean plus six standard deviations, no more. Bursts
    // of at most 16 bits are always detected (DataByte asserted it); most
    // Flip damage is one, so Flip is counted only in the second, looser line.
    let crc_rate = |skip: &[Damage]| {
        let (mut checked, mut passed, mut accepted) = (0u64, 0u64, 0u64);
        for (how, row) in DAMAGES.iter().zip(&tally) {
            if matches!(how, Damage::None | Damage::DataByte) || skip.contains(how) {
                continue;
            }
            let pass = row[Outcome::FalseAccept as usize]
                + row[Outcome::UnknownType as usize]
                + row[Outcome::BadLength as usize];
            checked += pass + row[Outcome::Crc as usize];
            passed += pass;
            accepted += row[Outcome::FalseAccept as usize];
        }
        let mean = checked as f64 / 65536.0;
        let bound = mean + 6.0 * mean.sqrt() + 1.0;
        eprintln!(
            "CRC matched {passed} of {checked} damaged frames ({:.2} x 2^-16; expected \
             {mean:.1}, bound {bound:.1}), {accepted} of them decoded{}",
            passed as f64 * 65536.0 / checked as f64,
            if skip.is_empty() {
                ", Flip included"
            } else {
                ""
            },
        );
        assert!(
            (passed as f64) <= bound,
            "{passed} CRC matches in {checked}: more than CRC-16 allows"
        );
        checked
    };
    let checked = crc_rate(&[Damage::Flip]);
    assert!(checked >= 300_000, "too few damaged frames reached the CRC");
    crc_rate(&[]);
}
