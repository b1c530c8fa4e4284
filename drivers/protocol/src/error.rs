//! Errors: precise ones per operation, and a small [`ErrorKind`] shared by all,
//! as embedded-hal does it.

use core::fmt;

/// What kind of failure an error is, for code that only needs to react to the
/// class (count it, show it) and not to the details.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The byte stream did not form a frame: a COBS block cut short, no
    /// delimiter within the longest frame, or a payload of the wrong length.
    Framing,
    /// The frame's CRC did not match its contents: bytes were corrupted.
    Checksum,
    /// A well-formed frame of a type this side does not know (a peer with a
    /// newer minor version, or the wrong peer).
    Unsupported,
    /// The caller's buffer cannot hold the encoded frame.
    BufferTooSmall,
}

impl fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ErrorKind::Framing => "framing error",
            ErrorKind::Checksum => "checksum error",
            ErrorKind::Unsupported => "unsupported frame",
            ErrorKind::BufferTooSmall => "buffer too small",
        })
    }
}

/// Implemented by every error of this crate.
pub trait Error: fmt::Debug + fmt::Display {
    /// The class of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

/// Why the [`Decoder`](crate::Decoder) rejected the bytes up to a delimiter.
///
/// After any of these the decoder has already resynchronised: it drops what it
/// holds and starts a new frame after the next 0x00. Nothing needs to be reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum DecodeError {
    /// A COBS code byte promised more bytes than came before the delimiter:
    /// the frame was cut (bytes lost, or the link started mid-frame).
    Cobs,
    /// More than [`MAX_INNER_LEN`](crate::MAX_INNER_LEN) decoded bytes arrived
    /// without a delimiter (a lost 0x00, or noise). Reported as soon as the
    /// limit is passed; the bytes up to the next 0x00 are then skipped silently.
    Overflow,
    /// Fewer decoded bytes than a type byte and a CRC (3): not a frame.
    TooShort {
        /// Decoded bytes between the delimiters.
        len: u8,
    },
    /// The CRC carried by the frame differs from the CRC of its contents.
    Crc {
        /// CRC computed over the type byte and payload received.
        computed: u16,
        /// CRC carried in the frame's last two bytes.
        received: u16,
    },
    /// The type byte names no frame of this protocol version (CRC was good).
    UnknownType {
        /// The type byte received.
        type_byte: u8,
    },
    /// The payload length is not the one fixed for the frame's type (CRC was
    /// good: the peer speaks a different layout, see the versioning rules).
    BadLength {
        /// The type byte received.
        type_byte: u8,
        /// Payload bytes this type has.
        expected: u8,
        /// Payload bytes received.
        actual: u8,
    },
}

impl Error for DecodeError {
    fn kind(&self) -> ErrorKind {
        match self {
            DecodeError::Cobs
            | DecodeError::Overflow
            | DecodeError::TooShort { .. }
            | DecodeError::BadLength { .. } => ErrorKind::Framing,
            DecodeError::Crc { .. } => ErrorKind::Checksum,
            DecodeError::UnknownType { .. } => ErrorKind::Unsupported,
        }
    }
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            DecodeError::Cobs => f.write_str("COBS block cut short by a delimiter"),
            DecodeError::Overflow => write!(
                f,
                "no delimiter within {} decoded bytes",
                crate::MAX_INNER_LEN
            ),
            DecodeError::TooShort { len } => {
                write!(f, "frame of {len} bytes is shorter than type and CRC")
            }
            DecodeError::Crc { computed, received } => write!(
                f,
                "CRC mismatch: computed {computed:#06X}, received {received:#06X}"
            ),
            DecodeError::UnknownType { type_byte } => {
                write!(f, "unknown frame type {type_byte:#04X}")
            }
            DecodeError::BadLength {
                type_byte,
                expected,
                actual,
            } => write!(
                f,
                "frame type {type_byte:#04X} has {actual} payload bytes, expected {expected}"
            ),
        }
    }
}

/// Why [`Frame::encode`](crate::Frame::encode) wrote nothing usable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum EncodeError {
    /// `out` is shorter than the encoded frame. A buffer of
    /// [`MAX_WIRE_LEN`](crate::MAX_WIRE_LEN) bytes always suffices.
    BufferTooSmall {
        /// Bytes this frame needs on the wire, delimiter included.
        needed: usize,
        /// Bytes the caller offered.
        available: usize,
    },
}

impl Error for EncodeError {
    fn kind(&self) -> ErrorKind {
        match self {
            EncodeError::BufferTooSmall { .. } => ErrorKind::BufferTooSmall,
        }
    }
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            EncodeError::BufferTooSmall { needed, available } => write!(
                f,
                "encoded frame needs {needed} bytes, buffer has {available}"
            ),
        }
    }
}
