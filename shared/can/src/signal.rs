//! One signal: where its bits are in the payload and how raw values map to physical ones.
//!
//! Bit numbering follows the DBC convention (Vector, "DBC File Format Documentation"):
//! bit `8 * byte + k` is bit `k` (0 = least significant) of payload byte `byte`.
//!
//! * Intel (`@1`, little-endian): the start bit is the signal's least significant bit;
//!   the signal runs upward through the little-endian 64-bit word of the payload.
//! * Motorola (`@0`, big-endian): the start bit is the signal's most significant bit;
//!   from there it runs down to bit 0 of that byte, continues at bit 7 of the next byte
//!   (the "sawtooth"), and so on. That is one contiguous run in the big-endian 64-bit
//!   word of the payload, which is how it is extracted here.
//!
//! So each signal is a `(word, shift, mask)` triple computed once at load time, and
//! extraction is `(word >> shift) & mask` on the little- or big-endian word.

use std::sync::Arc;

/// Byte order of a signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ByteOrder {
    /// Intel, `@1` in a DBC.
    LittleEndian,
    /// Motorola, `@0` in a DBC.
    BigEndian,
}

/// The bit layout of a signal, validated against a message length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct BitLayout {
    pub(crate) byte_order: ByteOrder,
    /// Shift of the signal's least significant bit in the (little- or big-endian) word.
    pub(crate) shift: u32,
    /// `size` ones.
    pub(crate) mask: u64,
    /// The payload bits the signal occupies, as a little-endian word mask.
    pub(crate) occupied: u64,
}

impl BitLayout {
    /// Layout of a signal with DBC `start_bit` and `size`, or why it does not fit in
    /// `len_bytes` (0..=8) bytes.
    pub(crate) fn new(
        start_bit: u64,
        size: u64,
        byte_order: ByteOrder,
        len_bytes: u64,
    ) -> Result<BitLayout, String> {
        if !(1..=64).contains(&size) {
            return Err(format!("size {size} bits, the codec supports 1..=64"));
        }
        let payload_bits = len_bytes * 8;
        let mask = if size == 64 {
            u64::MAX
        } else {
            (1u64 << size) - 1
        };
        match byte_order {
            ByteOrder::LittleEndian => {
                if start_bit + size > payload_bits {
                    return Err(format!(
                        "bits {start_bit}..{} do not fit in {len_bytes} bytes",
                        start_bit + size - 1
                    ));
                }
                let shift = start_bit as u32; // < 64: start_bit + size <= 64
                Ok(BitLayout {
                    byte_order,
                    shift,
                    mask,
                    occupied: mask << shift,
                })
            }
            ByteOrder::BigEndian => {
                if start_bit >= payload_bits {
                    return Err(format!(
                        "start bit {start_bit} is outside {len_bytes} bytes"
                    ));
                }
                // Position in the big-endian word, counted from its most significant bit.
                let msb = (start_bit / 8) * 8 + (7 - start_bit % 8);
                let lsb = msb + size - 1;
                if lsb >= payload_bits {
                    return Err(format!(
                        "Motorola start bit {start_bit} with {size} bits runs past {len_bytes} bytes"
                    ));
                }
                let shift = (63 - lsb) as u32;
                Ok(BitLayout {
                    byte_order,
                    shift,
                    mask,
                    // The big-endian word of a payload is its little-endian word with the
                    // bytes swapped, so the same holds for a mask.
                    occupied: (mask << shift).swap_bytes(),
                })
            }
        }
    }

    /// The raw bits of the signal in `data`.
    #[inline]
    pub(crate) fn extract(&self, data: &[u8; 8]) -> u64 {
        let word = match self.byte_order {
            ByteOrder::LittleEndian => u64::from_le_bytes(*data),
            ByteOrder::BigEndian => u64::from_be_bytes(*data),
        };
        (word >> self.shift) & self.mask
    }

    /// Writes the low `size` bits of `bits` into `data`, leaving other bits alone.
    #[inline]
    pub(crate) fn insert(&self, data: &mut [u8; 8], bits: u64) {
        let field = self.mask << self.shift;
        let put = |word: u64| (word & !field) | ((bits & self.mask) << self.shift);
        *data = match self.byte_order {
            ByteOrder::LittleEndian => put(u64::from_le_bytes(*data)).to_le_bytes(),
            ByteOrder::BigEndian => put(u64::from_be_bytes(*data)).to_be_bytes(),
        };
    }
}

/// One signal of a message, as the codec uses it.
#[derive(Debug, Clone)]
pub struct Signal {
    pub(crate) name: Arc<str>,
    pub(crate) start_bit: u16,
    pub(crate) size: u8,
    pub(crate) signed: bool,
    pub(crate) factor: f64,
    pub(crate) offset: f64,
    pub(crate) min: f64,
    pub(crate) max: f64,
    pub(crate) unit: String,
    pub(crate) comment: Option<String>,
    pub(crate) layout: BitLayout,
    /// Raw values allowed by `[min|max]` (or by the bits when the DBC gives `[0|0]`).
    pub(crate) raw_min: i128,
    pub(crate) raw_max: i128,
}

impl Signal {
    /// Builds a signal and checks its scale and range, or says what is wrong.
    #[allow(clippy::too_many_arguments)] // the fields of a DBC `SG_` line
    pub(crate) fn new(
        name: &str,
        start_bit: u64,
        size: u64,
        byte_order: ByteOrder,
        signed: bool,
        factor: f64,
        offset: f64,
        (min, max): (f64, f64),
        unit: &str,
        len_bytes: u64,
    ) -> Result<Signal, String> {
        let layout = BitLayout::new(start_bit, size, byte_order, len_bytes)?;
        if !factor.is_finite() || factor == 0.0 || !offset.is_finite() {
            return Err(format!(
                "scale ({factor},{offset}) must be finite, factor non-zero"
            ));
        }
        if !min.is_finite() || !max.is_finite() || min > max {
            return Err(format!("range [{min}|{max}] is not a range"));
        }
        // Both bounds were checked above: start_bit < 64 and 1 <= size <= 64.
        let (start_bit, size) = (start_bit as u16, size as u8);
        let (bits_min, bits_max): (i128, i128) = if signed {
            (-(1i128 << (size - 1)), (1i128 << (size - 1)) - 1)
        } else {
            (0, (1i128 << size) - 1)
        };
        let to_raw = |physical: f64| ((physical - offset) / factor).round();
        let (raw_min, raw_max, min, max) = if min == 0.0 && max == 0.0 {
            // `[0|0]`: the DBC leaves the range to the bits.
            let a = bits_min as f64 * factor + offset;
            let b = bits_max as f64 * factor + offset;
            (bits_min, bits_max, a.min(b), a.max(b))
        } else {
            let (a, b) = (to_raw(min), to_raw(max));
            let (lo, hi) = (a.min(b), a.max(b));
            if lo < bits_min as f64 || hi > bits_max as f64 {
                return Err(format!(
                    "range [{min}|{max}] needs raw values {lo}..={hi}, {} {size}-bit holds {bits_min}..={bits_max}",
                    if signed { "a signed" } else { "an unsigned" }
                ));
            }
            // In range of i128 by the check above.
            (lo as i128, hi as i128, min, max)
        };
        Ok(Signal {
            name: Arc::from(name),
            start_bit,
            size,
            signed,
            factor,
            offset,
            min,
            max,
            unit: unit.to_string(),
            comment: None,
            layout,
            raw_min,
            raw_max,
        })
    }

    /// Name, unique within the message.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// DBC start bit (least significant bit for Intel, most significant for Motorola).
    pub fn start_bit(&self) -> u16 {
        self.start_bit
    }

    /// Length in bits, 1..=64.
    pub fn size(&self) -> u8 {
        self.size
    }

    /// Byte order.
    pub fn byte_order(&self) -> ByteOrder {
        self.layout.byte_order
    }

    /// Two's complement (true) or unsigned raw value.
    pub fn is_signed(&self) -> bool {
        self.signed
    }

    /// physical = raw × factor + offset.
    pub fn factor(&self) -> f64 {
        self.factor
    }

    /// physical = raw × factor + offset.
    pub fn offset(&self) -> f64 {
        self.offset
    }

    /// Smallest valid physical value.
    pub fn min(&self) -> f64 {
        self.min
    }

    /// Largest valid physical value.
    pub fn max(&self) -> f64 {
        self.max
    }

    /// Physical step of one raw count, |factor|.
    pub fn resolution(&self) -> f64 {
        self.factor.abs()
    }

    /// Unit as the DBC writes it (may be empty).
    pub fn unit(&self) -> &str {
        &self.unit
    }

    /// The DBC's `CM_ SG_` comment, if any.
    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }

    /// The raw value in `data`, sign-extended when signed.
    #[inline]
    pub(crate) fn raw(&self, data: &[u8; 8]) -> i128 {
        let bits = self.layout.extract(data);
        if self.signed {
            let unused = 64 - u32::from(self.size);
            i128::from(((bits << unused) as i64) >> unused)
        } else {
            i128::from(bits)
        }
    }

    /// Physical value of the signal in `data`: [`Self::physical`] of [`Self::raw`], to
    /// the bit, without the i128 (whose conversion to f64 is a library call).
    #[inline]
    pub(crate) fn value_in(&self, data: &[u8; 8]) -> f64 {
        let bits = self.layout.extract(data);
        let raw = if self.signed {
            let unused = 64 - u32::from(self.size);
            (((bits << unused) as i64) >> unused) as f64
        } else {
            bits as f64
        };
        raw * self.factor + self.offset
    }

    /// Physical value of a raw value.
    #[inline]
    pub(crate) fn physical(&self, raw: i128) -> f64 {
        // The same value either way; i64 → f64 is one instruction, i128 → f64 a library
        // call (only an unsigned 64-bit raw value above i64::MAX needs it).
        let raw = match i64::try_from(raw) {
            Ok(raw) => raw as f64,
            Err(_) => raw as f64,
        };
        raw * self.factor + self.offset
    }

    /// Raw value of a physical one, or `None` when outside `[min, max]` (or NaN).
    #[inline]
    pub(crate) fn to_raw(&self, physical: f64) -> Option<i128> {
        self.encoding().raw_of(physical)
    }

    /// What encoding needs of it.
    pub(crate) fn encoding(&self) -> Encoding {
        Encoding {
            min: self.min,
            max: self.max,
            offset: self.offset,
            factor: self.factor,
            raw_min: self.raw_min,
            raw_max: self.raw_max,
            layout: self.layout,
        }
    }

    /// Writes a raw value (two's complement truncated to `size` bits) into `data`.
    #[inline]
    pub(crate) fn put_raw(&self, data: &mut [u8; 8], raw: i128) {
        self.layout.insert(data, raw as u64);
    }
}

/// What encoding one signal needs, copied out of its [`Signal`]: a frame encoder keeps
/// these side by side rather than whole signals (whose names, units and comments are for
/// messages and errors).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Encoding {
    min: f64,
    max: f64,
    offset: f64,
    factor: f64,
    raw_min: i128,
    raw_max: i128,
    layout: BitLayout,
}

impl Encoding {
    /// [`Signal::to_raw`].
    #[inline]
    pub(crate) fn raw_of(&self, physical: f64) -> Option<i128> {
        if !(self.min <= physical && physical <= self.max) {
            return None;
        }
        let scaled = (physical - self.offset) / self.factor;
        // Float-to-int `as` saturates; the clamp only absorbs rounding at the ends. Within
        // ±9e18 the value rounds through i64 (a few instructions, where `round` and
        // f64 → i128 are library calls).
        let raw = if scaled.abs() < 9e18 {
            i128::from(round_half_away(scaled))
        } else {
            scaled.round() as i128
        };
        Some(raw.clamp(self.raw_min, self.raw_max))
    }

    /// `word` (a payload as a little-endian word) with the signal's bits set to `raw`
    /// (two's complement truncated to its size), the others left alone: what
    /// [`Signal::put_raw`] does to the payload's bytes.
    #[inline]
    pub(crate) fn insert(&self, word: u64, raw: i128) -> u64 {
        let l = &self.layout;
        let bits = ((raw as u64) & l.mask) << l.shift;
        let bits = match l.byte_order {
            ByteOrder::LittleEndian => bits,
            ByteOrder::BigEndian => bits.swap_bytes(),
        };
        (word & !l.occupied) | bits
    }
}

/// `x.round() as i64` for |x| < 9e18: half-way cases away from zero. `x − trunc(x)` is
/// exact, so the result is `round`'s to the bit (tested).
#[inline]
fn round_half_away(x: f64) -> i64 {
    let truncated = x as i64;
    let fraction = x - truncated as f64;
    // Without branches: the fraction of a noisy signal is a coin toss to a predictor.
    truncated + i64::from(fraction >= 0.5) - i64::from(fraction <= -0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_through_i64_matches_round_to_the_bit() {
        let mut values = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            4503599627370495.5,
            -4503599627370495.5,
            4503599627370497.0,
            8.9e18,
            -8.9e18,
            1e-300,
        ];
        // A deterministic spread of magnitudes and fractions.
        let mut x = 0.123_456_789_f64;
        for _ in 0..100_000 {
            x = (x * 7.31 + 0.377).fract();
            let magnitude = 10f64.powi((x * 19.0) as i32);
            values.push((x - 0.5) * magnitude);
            values.push(((x * 1e6).floor() + 0.5) * if x > 0.5 { 1.0 } else { -1.0 });
        }
        for v in values {
            assert_eq!(round_half_away(v), v.round() as i64, "{v:e}");
        }
    }

    fn signal(start: u64, size: u64, order: ByteOrder, signed: bool) -> Signal {
        Signal::new("s", start, size, order, signed, 1.0, 0.0, (0.0, 0.0), "", 8)
            .expect("valid layout")
    }

    fn encode_raw(s: &Signal, raw: i128) -> [u8; 8] {
        let mut data = [0u8; 8];
        s.put_raw(&mut data, raw);
        data
    }

    // Intel, start bit 4, 12 bits, value 0xABC. By the convention above the signal's
    // bits 0..3 are payload bits 4..7 (high nibble of byte 0) and its bits 4..11 are
    // payload bits 8..15 (byte 1): byte 0 = 0xC0, byte 1 = 0xAB.
    #[test]
    fn intel_hand_vector() {
        let s = signal(4, 12, ByteOrder::LittleEndian, false);
        let data = [0xC0, 0xAB, 0, 0, 0, 0, 0, 0];
        assert_eq!(s.raw(&data), 0xABC);
        assert_eq!(encode_raw(&s, 0xABC), data);
        // Signed: -2 in 12 bits is 0xFFE: byte 0 = 0xE0, byte 1 = 0xFF.
        let s = signal(4, 12, ByteOrder::LittleEndian, true);
        let data = [0xE0, 0xFF, 0, 0, 0, 0, 0, 0];
        assert_eq!(s.raw(&data), -2);
        assert_eq!(encode_raw(&s, -2), data);
    }

    // Motorola, start bit 12 (byte 1, bit 4) = the MSB, 20 bits, value 0xFEDCB =
    // 1111 1110 1101 1100 1011. The sawtooth fills byte 1 bits 4..0 with the first five
    // bits 11111 (byte 1 = 0x1F), byte 2 bits 7..0 with the next eight 11011011
    // (byte 2 = 0xDB), byte 3 bits 7..1 with the last seven 1001011 (byte 3 = 0x96,
    // bit 0 unused). The LSB is therefore at DBC bit 25.
    #[test]
    fn motorola_hand_vector() {
        let s = signal(12, 20, ByteOrder::BigEndian, false);
        let data = [0x00, 0x1F, 0xDB, 0x96, 0, 0, 0, 0];
        assert_eq!(s.raw(&data), 0xFEDCB);
        assert_eq!(encode_raw(&s, 0xFEDCB), data);
        assert_eq!(
            s.layout.occupied,
            u64::from_le_bytes([0x00, 0x1F, 0xFF, 0xFE, 0, 0, 0, 0])
        );
    }

    // Motorola, start bit 7 (MSB of byte 0), 16 bits: byte 0 is the high byte.
    // Signed -2 = 0xFFFE. Start bit 3, 12 bits: byte 0 low nibble + byte 1.
    #[test]
    fn motorola_byte_aligned_and_nibble() {
        let s = signal(7, 16, ByteOrder::BigEndian, false);
        assert_eq!(encode_raw(&s, 0x1234), [0x12, 0x34, 0, 0, 0, 0, 0, 0]);
        let s = signal(7, 16, ByteOrder::BigEndian, true);
        assert_eq!(s.raw(&[0xFF, 0xFE, 0, 0, 0, 0, 0, 0]), -2);
        let s = signal(3, 12, ByteOrder::BigEndian, false);
        assert_eq!(encode_raw(&s, 0xABC), [0x0A, 0xBC, 0, 0, 0, 0, 0, 0]);
    }

    #[test]
    fn one_and_sixty_four_bits() {
        for order in [ByteOrder::LittleEndian, ByteOrder::BigEndian] {
            let start = if order == ByteOrder::LittleEndian {
                0
            } else {
                7
            };
            let s = signal(start, 64, order, false);
            let data = [1, 2, 3, 4, 5, 6, 7, 8];
            let expected = match order {
                ByteOrder::LittleEndian => u64::from_le_bytes(data),
                ByteOrder::BigEndian => u64::from_be_bytes(data),
            };
            assert_eq!(s.raw(&data), i128::from(expected));
            assert_eq!(encode_raw(&s, i128::from(expected)), data);
            let s = signal(start, 64, order, true);
            assert_eq!(s.raw(&[0xFF; 8]), -1);
            assert_eq!(s.raw_min, i128::from(i64::MIN));
        }
        // One bit at bit 13 (byte 1, bit 5), both orders address the same bit.
        for order in [ByteOrder::LittleEndian, ByteOrder::BigEndian] {
            let s = signal(13, 1, order, false);
            assert_eq!(encode_raw(&s, 1), [0, 0x20, 0, 0, 0, 0, 0, 0]);
            // Signed 1-bit: the only values are 0 and -1.
            let s = signal(13, 1, order, true);
            assert_eq!(s.raw(&[0, 0x20, 0, 0, 0, 0, 0, 0]), -1);
        }
    }

    #[test]
    fn the_value_in_a_payload_is_the_physical_value_of_its_raw_value_to_the_bit() {
        // Every layout, signed and unsigned, a scale with a rounding product, payloads
        // from an LCG (unsigned 64-bit values above i64::MAX included).
        let mut seed = 0x2545_F491_4F6C_DD1Du64;
        for order in [ByteOrder::LittleEndian, ByteOrder::BigEndian] {
            for signed in [false, true] {
                for start in 0..64 {
                    for size in 1..=64 {
                        let Ok(s) = Signal::new(
                            "s",
                            start,
                            size,
                            order,
                            signed,
                            0.1,
                            -3.7,
                            (0.0, 0.0),
                            "",
                            8,
                        ) else {
                            continue;
                        };
                        seed = seed
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        let data = (seed ^ seed.rotate_left(29)).to_le_bytes();
                        assert_eq!(
                            s.value_in(&data).to_bits(),
                            s.physical(s.raw(&data)).to_bits(),
                            "{order:?} signed {signed} start {start} size {size}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_encoding_word_is_what_put_raw_writes() {
        // Every Intel and Motorola layout that fits 8 bytes, raw values from an LCG, into
        // payloads that already hold bits.
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        for order in [ByteOrder::LittleEndian, ByteOrder::BigEndian] {
            for start in 0..64 {
                for size in 1..=64 {
                    let Ok(s) =
                        Signal::new("s", start, size, order, true, 1.0, 0.0, (0.0, 0.0), "", 8)
                    else {
                        continue;
                    };
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let before = seed.to_le_bytes();
                    let raw = i128::from(seed.rotate_left(17) as i64);
                    let mut data = before;
                    s.put_raw(&mut data, raw);
                    let word = s.encoding().insert(u64::from_le_bytes(before), raw);
                    assert_eq!(
                        word.to_le_bytes(),
                        data,
                        "{order:?} start {start} size {size}"
                    );
                }
            }
        }
    }

    #[test]
    fn insert_leaves_neighbours_alone() {
        let s = signal(12, 20, ByteOrder::BigEndian, false);
        let mut data = [0xFF; 8];
        s.put_raw(&mut data, 0);
        // Byte 1 bits 4..0, byte 2, byte 3 bits 7..1 cleared; everything else kept.
        assert_eq!(data, [0xFF, 0xE0, 0x00, 0x01, 0xFF, 0xFF, 0xFF, 0xFF]);
    }

    #[test]
    fn layouts_that_do_not_fit_are_refused() {
        let fits = |start, size, order, len| BitLayout::new(start, size, order, len).is_ok();
        assert!(fits(56, 8, ByteOrder::LittleEndian, 8));
        assert!(!fits(57, 8, ByteOrder::LittleEndian, 8));
        assert!(!fits(0, 0, ByteOrder::LittleEndian, 8));
        assert!(!fits(0, 65, ByteOrder::LittleEndian, 8));
        assert!(fits(63, 8, ByteOrder::BigEndian, 8));
        // Motorola from bit 0 (byte 0's LSB) with 2 bits runs into byte 1: 8 bytes ok,
        // 1 byte not.
        assert!(fits(0, 2, ByteOrder::BigEndian, 2));
        assert!(!fits(0, 2, ByteOrder::BigEndian, 1));
        assert!(!fits(56, 2, ByteOrder::BigEndian, 8));
        assert!(!fits(64, 1, ByteOrder::BigEndian, 8));
        assert!(!fits(0, 8, ByteOrder::LittleEndian, 0));
    }

    #[test]
    fn range_and_scale_are_checked() {
        let make = |size, signed, factor: f64, offset: f64, range| {
            Signal::new(
                "s",
                0,
                size,
                ByteOrder::LittleEndian,
                signed,
                factor,
                offset,
                range,
                "",
                8,
            )
        };
        assert!(make(16, true, 1e-4, 0.0, (-3.2768, 3.2767)).is_ok());
        assert!(make(16, true, 1e-4, 0.0, (-3.2769, 3.2767)).is_err());
        assert!(make(16, false, 1000.0, 0.0, (0.0, 50e6)).is_ok());
        assert!(make(16, false, 1000.0, 0.0, (0.0, 70e6)).is_err());
        assert!(make(16, false, 1e-4, -3.2768, (-3.2768, 3.2767)).is_ok());
        assert!(make(8, false, 0.0, 0.0, (0.0, 1.0)).is_err());
        assert!(make(8, false, 1.0, 0.0, (2.0, 1.0)).is_err());
        assert!(make(8, false, f64::NAN, 0.0, (0.0, 1.0)).is_err());
        // A negative factor flips the raw range.
        let s = make(8, false, -1.0, 0.0, (-255.0, 0.0)).expect("valid");
        assert_eq!((s.raw_min, s.raw_max), (0, 255));
        assert_eq!(s.to_raw(-255.0), Some(255));
    }
}
