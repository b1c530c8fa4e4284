//! The streaming decoder: bytes in, frames or errors out.

use crate::error::DecodeError;
use crate::frame::{Frame, MAX_INNER_LEN};

/// Size of the decoder's only buffer: one inner frame, [`MAX_INNER_LEN`]
/// (1 type + 28 payload, SAMPLE_TIMED's, + 2 CRC = 31 bytes). COBS is undone as bytes arrive,
/// so the encoded form is never stored.
pub const DECODER_BUF_LEN: usize = MAX_INNER_LEN;

/// Where the COBS decoder is within a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// After a delimiter (or at start-up): the next non-zero byte is the first
    /// code byte of a frame; a 0x00 here is an empty frame and is ignored.
    Idle,
    /// The current block is complete; the next byte is a code byte or the
    /// delimiter. `zero_before_next` is set when the finished block's code was
    /// below 0xFF, so a 0x00 belongs to the data if another block follows.
    BlockEnd { zero_before_next: bool },
    /// Inside a block: `remaining` data bytes still to come.
    Data { remaining: u8, zero_after: bool },
    /// An error was reported mid-frame; drop everything up to the next 0x00.
    Skip,
}

/// A streaming, self-synchronising frame decoder.
///
/// Feed it the received bytes in whatever pieces they arrive
/// ([`push`](Self::push) one byte, or [`feed`](Self::feed) a slice). At each
/// 0x00 delimiter it yields the frame, or a [`DecodeError`] that says exactly
/// what was wrong; an [`Overflow`](DecodeError::Overflow) is reported as soon
/// as it happens. After any error it resynchronises by itself at the next
/// 0x00, so a corrupt or cut frame costs that frame and nothing more.
///
/// It never panics, never allocates, and holds [`DECODER_BUF_LEN`] bytes.
/// Zero-length frames (two delimiters in a row) are ignored silently, which
/// lets a sender put a 0x00 *before* a frame to flush a receiver's partial
/// frame, e.g. after a reset.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; DECODER_BUF_LEN],
    len: usize,
    state: State,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// A decoder waiting for the first delimiter or code byte.
    ///
    /// Bytes before the first 0x00 are treated as a frame start: if the link
    /// was opened mid-frame, the first result is usually an error, never a
    /// wrong frame (the CRC sees to that, to 1 in 65536).
    #[must_use]
    pub const fn new() -> Self {
        Decoder {
            buf: [0; DECODER_BUF_LEN],
            len: 0,
            state: State::Idle,
        }
    }

    /// Drops any partial frame; the next byte starts a new frame.
    pub fn reset(&mut self) {
        self.len = 0;
        self.state = State::Idle;
    }

    /// Whether the decoder holds part of a frame (bytes since the last 0x00).
    #[must_use]
    pub fn in_frame(&self) -> bool {
        self.state != State::Idle
    }

    /// Feeds one byte. Returns `None` while a frame is incomplete (or for an
    /// empty frame), `Some(Ok(frame))` at the delimiter of a good frame, and
    /// `Some(Err(_))` at the delimiter of a bad one or at an overflow.
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame, DecodeError>> {
        if byte == 0x00 {
            let state = self.state;
            let len = self.len;
            self.reset();
            return match state {
                State::Idle | State::Skip => None,
                State::Data { .. } => Some(Err(DecodeError::Cobs)),
                // The last block's implied zero is not data: never stored.
                State::BlockEnd { .. } => Some(Frame::decode_inner(&self.buf[..len])),
            };
        }
        match self.state {
            State::Skip => None,
            State::Idle => {
                self.start_block(byte);
                None
            }
            State::BlockEnd { zero_before_next } => {
                if zero_before_next {
                    if let Some(err) = self.store(0x00) {
                        return Some(Err(err));
                    }
                }
                self.start_block(byte);
                None
            }
            State::Data {
                remaining,
                zero_after,
            } => {
                if let Some(err) = self.store(byte) {
                    return Some(Err(err));
                }
                self.state = if remaining <= 1 {
                    State::BlockEnd {
                        zero_before_next: zero_after,
                    }
                } else {
                    State::Data {
                        remaining: remaining - 1,
                        zero_after,
                    }
                };
                None
            }
        }
    }

    /// Feeds a slice: an iterator over the results it completes, in order.
    ///
    /// The iterator consumes bytes only as it is advanced; bytes it has not
    /// reached when dropped are not fed (see [`Feed::remaining`]). Collect
    /// every result, e.g. `for r in decoder.feed(bytes) { ... }`.
    pub fn feed<'d, 'b>(&'d mut self, bytes: &'b [u8]) -> Feed<'d, 'b> {
        Feed {
            decoder: self,
            bytes,
        }
    }

    fn start_block(&mut self, code: u8) {
        let zero_after = code != 0xFF;
        self.state = if code == 1 {
            State::BlockEnd {
                zero_before_next: zero_after,
            }
        } else {
            State::Data {
                remaining: code - 1,
                zero_after,
            }
        };
    }

    /// Appends a decoded byte, or reports an overflow and starts skipping.
    fn store(&mut self, byte: u8) -> Option<DecodeError> {
        if let Some(slot) = self.buf.get_mut(self.len) {
            *slot = byte;
            self.len += 1;
            None
        } else {
            self.len = 0;
            self.state = State::Skip;
            Some(DecodeError::Overflow)
        }
    }
}

/// Iterator returned by [`Decoder::feed`].
#[derive(Debug)]
pub struct Feed<'d, 'b> {
    decoder: &'d mut Decoder,
    bytes: &'b [u8],
}

impl<'b> Feed<'_, 'b> {
    /// The bytes not yet fed to the decoder.
    #[must_use]
    pub fn remaining(&self) -> &'b [u8] {
        self.bytes
    }
}

impl Iterator for Feed<'_, '_> {
    type Item = Result<Frame, DecodeError>;

    fn next(&mut self) -> Option<Self::Item> {
        while let Some((&byte, rest)) = self.bytes.split_first() {
            self.bytes = rest;
            if let Some(result) = self.decoder.push(byte) {
                return Some(result);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{Command, Magnets, MAX_WIRE_LEN};

    fn command() -> Frame {
        Frame::Command(Command {
            seq: 0x0102_0304,
            duty: [0, -10_000, 10_000],
            magnets: Magnets::MAGNET_0,
            last_sample_seq: 0,
        })
    }

    fn wire(f: &Frame) -> ([u8; MAX_WIRE_LEN], usize) {
        let mut out = [0u8; MAX_WIRE_LEN];
        let n = f.encode(&mut out).unwrap();
        (out, n)
    }

    #[test]
    fn decodes_one_frame_byte_by_byte() {
        let f = command();
        let (out, n) = wire(&f);
        let mut d = Decoder::new();
        for &b in &out[..n - 1] {
            assert_eq!(d.push(b), None);
        }
        assert_eq!(d.push(0), Some(Ok(f)));
        assert!(!d.in_frame());
    }

    #[test]
    fn empty_frames_are_ignored() {
        let mut d = Decoder::new();
        assert_eq!(d.feed(&[0, 0, 0]).count(), 0);
    }

    #[test]
    fn cut_frame_is_cobs_error_then_recovers() {
        let f = command();
        let (out, n) = wire(&f);
        let mut stream = [0u8; 2 * MAX_WIRE_LEN];
        // First frame cut after 5 bytes, then its delimiter, then a whole one.
        stream[..5].copy_from_slice(&out[..5]);
        stream[5] = 0;
        stream[6..6 + n].copy_from_slice(&out[..n]);
        let mut d = Decoder::new();
        let mut results = d.feed(&stream[..6 + n]);
        assert_eq!(results.next(), Some(Err(DecodeError::Cobs)));
        assert_eq!(results.next(), Some(Ok(f)));
        assert_eq!(results.next(), None);
    }

    #[test]
    fn overflow_reported_once_then_recovers() {
        let mut d = Decoder::new();
        let junk = [0x55u8; 100];
        let errors: usize = d
            .feed(&junk)
            .filter(|r| *r == Err(DecodeError::Overflow))
            .count();
        assert_eq!(errors, 1);
        assert_eq!(d.push(0), None);
        let (out, n) = wire(&Frame::Stop);
        assert_eq!(d.feed(&out[..n]).next(), Some(Ok(Frame::Stop)));
    }

    #[test]
    fn encoded_one_byte_is_too_short() {
        let mut d = Decoder::new();
        // COBS [0x02 0x83] decodes to [0x83]: one byte.
        let mut results = d.feed(&[0x02, 0x83, 0x00]);
        assert_eq!(results.next(), Some(Err(DecodeError::TooShort { len: 1 })));
    }

    #[test]
    fn feed_remaining() {
        let (out, n) = wire(&Frame::Start);
        let mut stream = [0u8; 10];
        stream[..n].copy_from_slice(&out[..n]);
        stream[n..2 * n].copy_from_slice(&out[..n]);
        let mut d = Decoder::new();
        let mut it = d.feed(&stream);
        assert_eq!(it.next(), Some(Ok(Frame::Start)));
        assert_eq!(it.remaining().len(), 10 - n);
    }
}
