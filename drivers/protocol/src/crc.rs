//! CRC-16/CCITT-FALSE.
//!
//! Named CRC-16/IBM-3740 in the RevEng catalogue ("CRC-16/CCITT-FALSE" and
//! "CRC-16/AUTOSAR" are aliases): width 16, poly 0x1021, init 0xFFFF,
//! refin false, refout false, xorout 0x0000, check 0x29B1 (the CRC of the nine
//! ASCII bytes `123456789`). It is the CRC most MCU CRC peripherals compute with
//! their reset settings, so firmware can use hardware for it.

/// The generator polynomial, x^16 + x^12 + x^5 + 1 (normal form, high bit implied).
pub const CRC_POLY: u16 = 0x1021;
/// The register's value before the first byte.
pub const CRC_INIT: u16 = 0xFFFF;
/// The CRC of the ASCII bytes `123456789`: a self-test for any implementation.
pub const CRC_CHECK: u16 = 0x29B1;

/// One table entry per byte value, built at compile time (512 bytes of flash).
const TABLE: [u16; 256] = build_table();

const fn build_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ CRC_POLY
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

/// Continues a CRC over `data` from the register value `crc`.
///
/// `crc16_update(CRC_INIT, data)` is [`crc16`]; splitting `data` anywhere and
/// chaining the calls gives the same result.
#[must_use]
pub const fn crc16_update(mut crc: u16, data: &[u8]) -> u16 {
    let mut i = 0;
    while i < data.len() {
        let index = ((crc >> 8) as u8 ^ data[i]) as usize;
        crc = (crc << 8) ^ TABLE[index];
        i += 1;
    }
    crc
}

/// CRC-16/CCITT-FALSE of `data`.
#[must_use]
pub const fn crc16(data: &[u8]) -> u16 {
    crc16_update(CRC_INIT, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit-by-bit reference, straight from the definition.
    fn crc16_bitwise(data: &[u8]) -> u16 {
        let mut crc = CRC_INIT;
        for &byte in data {
            crc ^= u16::from(byte) << 8;
            for _ in 0..8 {
                crc = if crc & 0x8000 != 0 {
                    (crc << 1) ^ CRC_POLY
                } else {
                    crc << 1
                };
            }
        }
        crc
    }

    #[test]
    fn check_value() {
        assert_eq!(crc16(b"123456789"), CRC_CHECK);
        assert_eq!(crc16_bitwise(b"123456789"), CRC_CHECK);
    }

    #[test]
    fn empty_is_init() {
        assert_eq!(crc16(&[]), CRC_INIT);
    }

    #[test]
    fn table_matches_bitwise() {
        let data: [u8; 256] = core::array::from_fn(|i| (i as u8).wrapping_mul(37) ^ 0x5A);
        for len in 0..data.len() {
            assert_eq!(crc16(&data[..len]), crc16_bitwise(&data[..len]));
        }
    }

    #[test]
    fn chaining() {
        let data = b"rolling disk biped";
        for split in 0..=data.len() {
            let (a, b) = data.split_at(split);
            assert_eq!(crc16_update(crc16(a), b), crc16(data));
        }
    }
}
