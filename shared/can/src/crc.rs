//! The frame checksum: CRC-8/SAE-J1850.
//!
//! Parameters (reveng "Catalogue of parametrised CRC algorithms", CRC-8/SAE-J1850):
//! width 8, polynomial 0x1D, init 0xFF, input and output not reflected, xorout 0xFF,
//! check value 0x4B over ASCII `123456789`. It is the 8-bit CRC of SAE J1850 and of the
//! AUTOSAR CRC library (`Crc_CalculateCRC8`, used by E2E profile 1). It detects every
//! single-bit and every odd-weight error in a frame, and every burst of up to 8 bits.
//!
//! What a frame's checksum covers (the rule `config/excavator.dbc` states): the 4 bytes
//! of the identifier, most significant first, then the payload bytes `0..len` except
//! the checksum's own byte. Covering the identifier makes a frame of one sensor
//! unusable as another's with the same layout.

/// Byte-wise lookup table of the polynomial 0x1D, built at compile time.
const TABLE: [u8; 256] = {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x1D
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

/// `SHIFTED[k][x]`: what byte `x` leaves in the register when `k` more bytes follow it,
/// those bytes' own share aside. The CRC is linear, so a payload's checksum is the XOR of
/// one lookup per byte, each independent of the others (a byte-serial loop waits for
/// each lookup before the next): `SHIFTED[0]` is [`TABLE`], and each next table is the
/// one before it followed by a zero byte.
const SHIFTED: [[u8; 256]; 8] = {
    let mut tables = [TABLE; 8];
    let mut k = 1;
    while k < 8 {
        let mut x = 0;
        while x < 256 {
            tables[k][x] = TABLE[tables[k - 1][x] as usize];
            x += 1;
        }
        k += 1;
    }
    tables
};

const INIT: u8 = 0xFF;
const XOR_OUT: u8 = 0xFF;

fn update(crc: u8, bytes: &[u8]) -> u8 {
    bytes
        .iter()
        .fold(crc, |crc, &byte| TABLE[usize::from(crc ^ byte)])
}

/// CRC-8/SAE-J1850 of `bytes`.
pub fn crc8_sae_j1850(bytes: &[u8]) -> u8 {
    update(INIT, bytes) ^ XOR_OUT
}

/// The checksum of a frame: CRC-8/SAE-J1850 over the identifier (4 bytes, big-endian)
/// and `data[..len]` without `data[checksum_byte]`. `len` is clamped to 8.
pub fn frame_checksum(id: u32, data: &[u8; 8], len: usize, checksum_byte: usize) -> u8 {
    payload_checksum(id_state(id), data, len, checksum_byte)
}

/// The CRC's state after the identifier's 4 bytes: a message's identifier is fixed, so
/// a codec computes it once ([`payload_checksum`]).
pub fn id_state(id: u32) -> u8 {
    update(INIT, &id.to_be_bytes())
}

/// [`frame_checksum`] from the identifier's [`id_state`].
pub fn payload_checksum(id_state: u8, data: &[u8; 8], len: usize, checksum_byte: usize) -> u8 {
    let len = len.min(8);
    let word = u64::from_le_bytes(*data);
    // The covered bytes, in order from the lowest byte of a word: the payload without
    // the checksum's byte (when that byte is inside it).
    let (covered, n) = if checksum_byte < len {
        let low = word & ((1u64 << (8 * checksum_byte)) - 1);
        let high = (word >> (8 * checksum_byte) >> 8) << (8 * checksum_byte);
        (low | high, len - 1)
    } else {
        (word, len)
    };
    if n == 0 {
        return id_state ^ XOR_OUT;
    }
    // Right-aligned in 8 slots, the identifier's state folded into the first byte: the
    // empty slots before it are zero bytes from state zero, which leave it zero. One
    // lookup per slot, by how many slots follow it, and none waits for another.
    let mask = u64::MAX >> (8 * (8 - n));
    let slots = ((covered & mask) ^ u64::from(id_state)) << (8 * (8 - n));
    let bytes = slots.to_le_bytes();
    let mut crc = 0;
    for (j, &byte) in bytes.iter().enumerate() {
        crc ^= SHIFTED[7 - j][usize::from(byte)];
    }
    crc ^ XOR_OUT
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit-at-a-time reference, written from the parameters, independent of the table.
    fn crc8_bitwise(bytes: &[u8]) -> u8 {
        let mut crc: u8 = 0xFF;
        for &byte in bytes {
            crc ^= byte;
            for _ in 0..8 {
                crc = if crc & 0x80 != 0 {
                    (crc << 1) ^ 0x1D
                } else {
                    crc << 1
                };
            }
        }
        crc ^ 0xFF
    }

    #[test]
    fn check_value_of_the_catalogue() {
        assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
    }

    /// Test vectors of AUTOSAR SWS CRC Library, "8-bit SAE J1850 CRC Calculation".
    #[test]
    fn autosar_vectors() {
        let vectors: [(&[u8], u8); 7] = [
            (&[0x00, 0x00, 0x00, 0x00], 0x59),
            (&[0xF2, 0x01, 0x83], 0x37),
            (&[0x0F, 0xAA, 0x00, 0x55], 0x79),
            (&[0x00, 0xFF, 0x55, 0x11], 0xB8),
            (
                &[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF],
                0xCB,
            ),
            (&[0x92, 0x6B, 0x55], 0x8C),
            (&[0xFF, 0xFF, 0xFF, 0xFF], 0x74),
        ];
        for (bytes, crc) in vectors {
            assert_eq!(crc8_sae_j1850(bytes), crc, "{bytes:02x?}");
        }
    }

    #[test]
    fn table_matches_bitwise_reference() {
        for byte in 0..=255u8 {
            for prefix in [0x00u8, 0x5A, 0xFF] {
                let bytes = [prefix, byte, byte.wrapping_mul(7)];
                assert_eq!(crc8_sae_j1850(&bytes), crc8_bitwise(&bytes));
            }
        }
    }

    #[test]
    fn the_payload_checksum_is_the_byte_serial_crc() {
        // Every length and checksum position, payloads from a fixed LCG.
        let mut seed = 0x2545_F491_4F6C_DD1Du64;
        for _ in 0..2000 {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let data = seed.to_le_bytes();
            let id_state = (seed >> 7) as u8;
            for len in 0..=8 {
                for checksum_byte in 0..=8 {
                    let payload = &data[..len];
                    let serial = match (
                        payload.get(..checksum_byte),
                        payload.get(checksum_byte + 1..),
                    ) {
                        (Some(b), Some(a)) => update(update(id_state, b), a),
                        _ => update(id_state, payload),
                    } ^ XOR_OUT;
                    assert_eq!(
                        payload_checksum(id_state, &data, len, checksum_byte),
                        serial,
                        "{data:02x?} len {len} checksum byte {checksum_byte}"
                    );
                }
            }
        }
    }

    #[test]
    fn frame_checksum_skips_its_own_byte_and_covers_the_id() {
        let data = [1, 2, 3, 4, 5, 6, 7, 0xAA];
        let id: u32 = 0x0CFF_1080;
        let mut covered = id.to_be_bytes().to_vec();
        covered.extend_from_slice(&data[..7]);
        assert_eq!(frame_checksum(id, &data, 8, 7), crc8_sae_j1850(&covered));
        // The checksum byte itself is not covered.
        let mut other = data;
        other[7] = 0x55;
        assert_eq!(
            frame_checksum(id, &data, 8, 7),
            frame_checksum(id, &other, 8, 7)
        );
        // The id is.
        assert_ne!(
            frame_checksum(id, &data, 8, 7),
            frame_checksum(id + 1, &data, 8, 7)
        );
    }
}
