//! Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999), encoder side.
//!
//! The streaming decoder lives in [`crate::Decoder`], which undoes COBS one byte
//! at a time so that it never holds more than one decoded frame.
//!
//! COBS replaces every 0x00 of a block of data so that 0x00 can delimit frames:
//! the output is a series of blocks `[code][code - 1 data bytes]`, where a code
//! below 0xFF means "and then a zero" (dropped after the last block) and 0xFF
//! means "254 data bytes, no zero". Overhead: one byte per started 254 bytes.

/// Bytes that COBS produces, at most, for `n` bytes of input (without the
/// 0x00 delimiter): `n` data bytes plus one code byte per started 254-byte
/// block, and one code byte even for `n == 0`.
#[must_use]
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 1
}

/// COBS-encodes `src` into the start of `dst` and returns the number of bytes
/// written (no delimiter is written), or `None` if `dst` is shorter than
/// [`max_encoded_len`]`(src.len())` requires for this input.
pub fn encode(src: &[u8], dst: &mut [u8]) -> Option<usize> {
    if dst.is_empty() {
        return None;
    }
    // Position of the code byte of the block being filled, and that code.
    let mut code_at = 0;
    let mut code: u8 = 1;
    let mut out = 1;
    for (i, &byte) in src.iter().enumerate() {
        if byte == 0 {
            dst[code_at] = code;
            code_at = out;
            *dst.get_mut(out)? = 0; // placeholder for the next code byte
            out += 1;
            code = 1;
        } else {
            *dst.get_mut(out)? = byte;
            out += 1;
            code += 1;
            // A full block (254 data bytes, code 0xFF) carries no zero. Open a
            // new block only if input follows, as the reference encoder does.
            if code == 0xFF && i + 1 < src.len() {
                dst[code_at] = code;
                code_at = out;
                *dst.get_mut(out)? = 0;
                out += 1;
                code = 1;
            }
        }
    }
    dst[code_at] = code;
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enc(src: &[u8]) -> ([u8; 600], usize) {
        let mut dst = [0u8; 600];
        let n = encode(src, &mut dst).unwrap();
        (dst, n)
    }

    /// Examples from the COBS paper and its Wikipedia article.
    #[test]
    fn known_vectors() {
        let cases: &[(&[u8], &[u8])] = &[
            (&[], &[0x01]),
            (&[0x00], &[0x01, 0x01]),
            (&[0x00, 0x00], &[0x01, 0x01, 0x01]),
            (&[0x00, 0x11, 0x00], &[0x01, 0x02, 0x11, 0x01]),
            (&[0x11, 0x22, 0x00, 0x33], &[0x03, 0x11, 0x22, 0x02, 0x33]),
            (&[0x11, 0x22, 0x33, 0x44], &[0x05, 0x11, 0x22, 0x33, 0x44]),
            (&[0x11, 0x00, 0x00, 0x00], &[0x02, 0x11, 0x01, 0x01, 0x01]),
        ];
        for (src, expected) in cases {
            let (dst, n) = enc(src);
            assert_eq!(&dst[..n], *expected, "input {src:02X?}");
        }
    }

    #[test]
    fn long_runs_without_zero() {
        let src: [u8; 254] = core::array::from_fn(|i| i as u8 + 1);
        let (dst, n) = enc(&src);
        assert_eq!(n, 255);
        assert_eq!(dst[0], 0xFF);
        assert_eq!(&dst[1..255], &src[..]);

        // 255 bytes: a full block, then a block of one.
        let src: [u8; 255] = core::array::from_fn(|i| (i % 255) as u8 + 1);
        let (dst, n) = enc(&src);
        assert_eq!(n, 257);
        assert_eq!(dst[0], 0xFF);
        assert_eq!(dst[255], 0x02);
        assert_eq!(dst[256], 0xFF);
    }

    #[test]
    fn never_emits_zero_and_respects_bound() {
        for len in 0..520 {
            let src: [u8; 520] = core::array::from_fn(|i| if i % 7 == 3 { 0 } else { i as u8 | 1 });
            let (dst, n) = enc(&src[..len]);
            assert!(n <= max_encoded_len(len));
            assert!(dst[..n].iter().all(|&b| b != 0));
        }
    }

    #[test]
    fn short_buffer_is_none_not_panic() {
        let src = [1u8, 0, 2, 3, 0, 0, 4];
        let (_, n) = enc(&src);
        for cap in 0..n {
            let mut dst = [0u8; 16];
            assert_eq!(encode(&src, &mut dst[..cap]), None, "cap {cap}");
        }
    }
}
