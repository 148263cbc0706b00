//! Property tests: decoding outside input never panics; random layouts round-trip.

use exc_can::{ByteOrder, CanError, Dbc};
use exc_messages::CanFrame;
use proptest::prelude::*;

const DBC_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/excavator.dbc");

fn dbc() -> Dbc {
    Dbc::load(DBC_PATH).expect("config/excavator.dbc loads")
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Any frame at all: an error or a decode, never a panic.
    #[test]
    fn decode_of_arbitrary_frames_never_panics(
        id in any::<u32>(),
        extended in any::<bool>(),
        len in any::<u8>(),
        data in any::<[u8; 8]>(),
    ) {
        let dbc = dbc();
        let _ = dbc.decode(&CanFrame { id, extended, len, data });
    }

    /// Known ids with arbitrary payloads reach the checksum and value paths. A payload
    /// with a correct checksum decodes or fails only on range.
    #[test]
    fn decode_of_known_ids_with_arbitrary_payloads(
        which in any::<prop::sample::Index>(),
        len in 0u8..=9,
        mut data in any::<[u8; 8]>(),
        fix_checksum in any::<bool>(),
    ) {
        let dbc = dbc();
        let m = &dbc.messages()[which.index(dbc.messages().len())];
        if fix_checksum {
            data[m.checksum_byte()] =
                exc_can::crc::frame_checksum(m.id(), &data, 8, m.checksum_byte());
        }
        let frame = CanFrame { id: m.id(), extended: true, len, data };
        match dbc.decode(&frame) {
            Ok(decoded) => {
                prop_assert_eq!(len, 8);
                prop_assert_eq!(decoded.message().name(), m.name());
                for (signal, value) in decoded.iter() {
                    prop_assert!(value >= signal.min() - signal.resolution());
                    prop_assert!(value <= signal.max() + signal.resolution());
                }
            }
            Err(CanError::WrongLength { .. }) => prop_assert_ne!(len, 8),
            Err(CanError::BadChecksum { .. }) => prop_assert!(!fix_checksum),
            Err(CanError::OutOfRange { .. }) => {}
            Err(other) => prop_assert!(false, "unexpected {other:?}"),
        }
    }

    /// Whatever the caller passes, encode errors or produces a frame that decodes to
    /// the values within half a step.
    #[test]
    fn encode_of_arbitrary_values(
        which in any::<prop::sample::Index>(),
        values in prop::collection::vec(
            prop_oneof![any::<f64>(), -4.0f64..4.0, 0.0f64..5.0e7, -90000.0f64..90000.0],
            4,
        ),
        counter in any::<u8>(),
    ) {
        let dbc = dbc();
        let m = &dbc.messages()[which.index(dbc.messages().len())];
        let names: Vec<&str> = m
            .signals()
            .iter()
            .map(|s| s.name())
            .filter(|n| *n != exc_can::COUNTER_SIGNAL && *n != exc_can::CHECKSUM_SIGNAL)
            .collect();
        let given: Vec<(&str, f64)> = names.iter().copied().zip(values.iter().copied()).collect();
        match dbc.encode(m.name(), &given, counter) {
            Ok(frame) => {
                let decoded = dbc.decode(&frame).expect("own frame decodes");
                prop_assert_eq!(decoded.counter(), counter % 16);
                for (name, value) in &given {
                    let s = m.signal(name).expect("listed");
                    let got = decoded.get(name).expect("decoded");
                    prop_assert!((got - value).abs() <= s.resolution() / 2.0 + 1e-9 * value.abs().max(1.0));
                }
            }
            Err(CanError::OutOfRange { value, min, max, .. }) => {
                prop_assert!(!(min <= value && value <= max));
            }
            Err(other) => prop_assert!(false, "unexpected {other:?}"),
        }
    }
}

/// A random signal: byte order, start bit, size, signedness.
fn signal_layout() -> impl Strategy<Value = (bool, u64, u64, bool)> {
    (any::<bool>(), 0u64..64, 1u64..=64, any::<bool>())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    /// A DBC with one random signal (plus counter and checksum in bytes 6 and 7, in the
    /// first 6 bytes the random signal may or may not fit) is either refused at load or
    /// round-trips every raw value it claims to hold; the bits it writes are exactly
    /// the ones its layout says.
    #[test]
    fn random_layouts_load_or_refuse_and_round_trip(
        (intel, start, size, signed) in signal_layout(),
        raw in any::<u64>(),
    ) {
        let order = if intel { 1 } else { 0 };
        let sign = if signed { '-' } else { '+' };
        let text = format!(
            "VERSION \"\"\nBS_:\nBU_: A\nBO_ 100 M: 8 A\n SG_ S : {start}|{size}@{order}{sign} (1,0) [0|0] \"\" A\n SG_ Counter : 48|4@1+ (1,0) [0|15] \"\" A\n SG_ Checksum : 56|8@1+ (1,0) [0|255] \"\" A\n"
        );
        // It fits when every bit is inside the 8 bytes and clear of the counter (bits
        // 48..=51) and the checksum (byte 7), by an independent bit-by-bit walk.
        let reserved = 0xFF0F_u64 << 48;
        let fits = signal_bits(intel, start, size)
            .is_some_and(|bits| bits & reserved == 0);
        let Ok(dbc) = Dbc::parse(&text, "random.dbc") else {
            prop_assert!(!fits, "refused a layout that fits: {}", text);
            return Ok(());
        };
        prop_assert!(fits, "accepted a layout that does not fit: {}", text);
        let s = dbc.messages()[0].signal("S").expect("signal S");
        prop_assert_eq!(s.byte_order(), if intel { ByteOrder::LittleEndian } else { ByteOrder::BigEndian });
        // Keep the raw value inside the signal's bits, then map it to a physical value.
        let bits = if size == 64 { raw } else { raw & ((1u64 << size) - 1) };
        let physical = if signed && size < 64 && bits >> (size - 1) == 1 {
            (bits as i128 - (1i128 << size)) as f64
        } else if signed && size == 64 {
            bits as i64 as f64
        } else {
            bits as f64
        };
        let frame = dbc.encode("M", &[("S", physical)], 0).expect("in range");
        let decoded = dbc.decode(&frame).expect("decodes");
        let got = decoded.get("S").expect("S");
        // f64 holds 53 bits exactly; above that compare relatively.
        prop_assert!((got - physical).abs() <= physical.abs() * 1e-15, "{got} vs {physical}");
        // Only the signal's own bits (and counter/checksum bytes) may be set.
        let expected_bits = signal_bits(intel, start, size).expect("fits");
        let payload = u64::from_le_bytes(frame.data) & !reserved;
        prop_assert_eq!(payload & !expected_bits, 0, "stray bits for {}", text);
        if size <= 53 {
            prop_assert_eq!(payload, bits_to_payload(bits, intel, start, size));
        }
    }
}

/// DBC bit number of signal bit `k` (0 = LSB), independent of the codec's
/// shift-and-mask: `start + k` for Intel; for Motorola, walking down the sawtooth from
/// the MSB at `start` (bit 7 of a byte is followed by bit 0's successor, bit 7 of the
/// next byte). `None` past the 8 bytes.
fn dbc_bit(intel: bool, start: u64, size: u64, k: u64) -> Option<u64> {
    let bit = if intel {
        start + k
    } else {
        // Steps from the MSB: size - 1 - k. Each step goes one bit down, or from bit 0
        // of a byte to bit 7 of the next.
        let mut bit = start;
        for _ in 0..(size - 1 - k) {
            bit = if bit.is_multiple_of(8) {
                bit + 15
            } else {
                bit - 1
            };
        }
        bit
    };
    (bit < 64).then_some(bit)
}

/// The payload bits (little-endian word) a signal occupies, or `None` if it leaves the frame.
fn signal_bits(intel: bool, start: u64, size: u64) -> Option<u64> {
    (0..size).try_fold(0u64, |acc, k| {
        dbc_bit(intel, start, size, k).map(|b| acc | 1 << b)
    })
}

/// Where the codec must put `bits`, placed bit by bit.
fn bits_to_payload(bits: u64, intel: bool, start: u64, size: u64) -> u64 {
    (0..size)
        .filter(|k| bits >> k & 1 == 1)
        .filter_map(|k| dbc_bit(intel, start, size, k))
        .fold(0u64, |acc, b| acc | 1 << b)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// The IMU and pressure messages' encoders write what `Dbc::encode` writes, byte for
    /// byte, and refuse what it refuses (values anywhere, in range or not, NaN included).
    #[test]
    fn a_frame_encoder_writes_what_the_dbc_writes(
        which in 0usize..7,
        a in prop_oneof![-1e8f64..1e8, -4.0f64..4.0, Just(f64::NAN)],
        b in prop_oneof![-1e8f64..1e8, -4.0f64..4.0, Just(f64::NAN)],
        counter in any::<u8>(),
    ) {
        use exc_can::{FrameEncoder, excavator, excavator::signal};
        let dbc = dbc();
        let (name, signals) = if which < 4 {
            let imus = [excavator::IMU_BOOM, excavator::IMU_ARM, excavator::IMU_BUCKET, excavator::IMU_SWING];
            (imus[which], [signal::ANGLE, signal::RATE])
        } else {
            (excavator::PRESSURES[which - 4], [signal::HEAD_PRESSURE, signal::ROD_PRESSURE])
        };
        let handle = dbc.handle(name).unwrap();
        let keys = signals.map(|s| dbc.signal_handle(handle, s).unwrap());
        let encoder = FrameEncoder::new(&dbc, handle, keys).unwrap();
        let fast = encoder.encode([a, b], counter);
        let generic = dbc.encode(handle, &[(keys[0], a), (keys[1], b)], counter);
        match (fast, generic) {
            (Ok(f), Ok(g)) => prop_assert_eq!(f, g),
            (Err(f), Err(g)) => prop_assert_eq!(f.to_string(), g.to_string()),
            (f, g) => prop_assert!(false, "encoder {f:?}, dbc {g:?}"),
        }
    }
}

#[test]
fn a_frame_encoder_refuses_a_signal_set_that_is_not_the_messages() {
    use exc_can::{FrameEncoder, excavator, excavator::signal};
    let dbc = dbc();
    let imu = dbc.handle(excavator::IMU_BOOM).unwrap();
    let angle = dbc.signal_handle(imu, signal::ANGLE).unwrap();
    let rate = dbc.signal_handle(imu, signal::RATE).unwrap();
    let counter = dbc.signal_handle(imu, exc_can::COUNTER_SIGNAL).unwrap();
    let other = dbc.handle(excavator::IMU_ARM).unwrap();
    let others = dbc.signal_handle(other, signal::RATE).unwrap();
    let refused = |e: Result<FrameEncoder<2>, CanError>| e.unwrap_err().to_string();
    let missing = FrameEncoder::new(&dbc, imu, [angle])
        .unwrap_err()
        .to_string();
    assert!(missing.contains(signal::RATE), "{missing}");
    assert!(refused(FrameEncoder::new(&dbc, imu, [angle, angle])).contains(signal::ANGLE));
    assert!(
        refused(FrameEncoder::new(&dbc, imu, [angle, counter])).contains(exc_can::COUNTER_SIGNAL)
    );
    assert!(refused(FrameEncoder::new(&dbc, imu, [angle, others])).contains("another message"));
    assert!(FrameEncoder::new(&dbc, imu, [rate, angle]).is_ok());
}
