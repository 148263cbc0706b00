//! The shipped `config/excavator.dbc` through the codec: layout, round trips, hand
//! vectors, checksum and counter detection.

use exc_can::crc::crc8_sae_j1850;
use exc_can::excavator::{self, J1939Id, signal};
use exc_can::{ByteOrder, CanError, CounterChecks, CounterStatus, Dbc, Message, SignalHandle};
use exc_messages::CanFrame;

const DBC_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/excavator.dbc");

fn dbc() -> Dbc {
    Dbc::load(DBC_PATH).expect("config/excavator.dbc loads")
}

/// Tolerance of a round trip: half a raw step, plus float noise of the scaling.
fn tolerance(resolution: f64, value: f64) -> f64 {
    resolution / 2.0 + 1e-9 * value.abs().max(1.0)
}

/// A value inside each data signal's range, to fill the signals not under test.
fn middle_values(message: &Message) -> Vec<(&str, f64)> {
    message
        .signals()
        .iter()
        .filter(|s| s.name() != signal::COUNTER && s.name() != signal::CHECKSUM)
        .map(|s| (s.name(), s.min() + 0.5 * (s.max() - s.min())))
        .collect()
}

#[test]
fn shipped_dbc_meets_the_contract() {
    let dbc = dbc();
    excavator::check_contract(&dbc).expect("every message and signal the processes use");
    assert_eq!(dbc.messages().len(), excavator::MESSAGES.len());
}

#[test]
fn ids_follow_the_j1939_layout() {
    let dbc = dbc();
    // The node attribute NmStationAddress gives each transmitter's source address.
    let text = std::fs::read_to_string(DBC_PATH).expect("readable");
    let raw = can_dbc::Dbc::try_from(text.as_str()).expect("parses");
    for m in dbc.messages() {
        assert!(m.is_extended(), "{}", m.name());
        let id = J1939Id::from_raw(m.id());
        assert_eq!(id.to_raw(), m.id());
        assert!(
            (0xFF00..=0xFFFF).contains(&id.pgn),
            "{}: PGN {:#x}",
            m.name(),
            id.pgn
        );
        let transmitter = m.transmitter().expect("every message names its sender");
        let address = raw
            .attribute_values_node
            .iter()
            .find(|a| a.name == "NmStationAddress" && a.node_name == transmitter)
            .map(|a| a.value.clone());
        assert_eq!(
            address,
            Some(can_dbc::AttributeValue::Uint(u64::from(id.source_address))),
            "{}",
            m.name()
        );
        let expected_priority = match m.name() {
            excavator::ACTUATOR_COMMAND => 2,
            name if excavator::GNSS.contains(&name) => 6,
            _ => 3,
        };
        assert_eq!(id.priority, expected_priority, "{}", m.name());
    }
    // Same PGN, one source address per link IMU.
    let imu: Vec<J1939Id> = excavator::IMU_LINKS
        .iter()
        .chain([&excavator::IMU_SWING])
        .map(|n| J1939Id::from_raw(dbc.message(n).expect("present").id()))
        .collect();
    assert!(imu.iter().all(|id| id.pgn == 0xFF10));
    assert_eq!(
        imu.iter().map(|id| id.source_address).collect::<Vec<_>>(),
        [0x80, 0x81, 0x82, 0x83]
    );
}

#[test]
fn rates_and_byte_orders() {
    let dbc = dbc();
    for m in dbc.messages() {
        let expected = if excavator::GNSS.contains(&m.name()) {
            100
        } else {
            1
        };
        assert_eq!(m.cycle_time_ms(), Some(expected), "{}", m.name());
        assert_eq!(m.len(), 8);
        assert_eq!(m.counter_modulus(), 16);
        assert!(m.comment().is_some(), "{} has a comment", m.name());
        let order = if excavator::GNSS.contains(&m.name()) {
            ByteOrder::BigEndian
        } else {
            ByteOrder::LittleEndian
        };
        assert!(
            m.signals().iter().all(|s| s.byte_order() == order),
            "{}",
            m.name()
        );
    }
}

#[test]
fn every_signal_round_trips_within_half_a_step() {
    let dbc = dbc();
    let mut checked = 0;
    for m in dbc.messages() {
        let base = middle_values(m);
        for (under_test, _) in &base {
            let s = m.signal(under_test).expect("listed");
            let span = s.max() - s.min();
            let values = [
                s.min(),
                s.max(),
                s.min() + 0.1 * span,
                s.min() + 0.37 * span,
                s.min() + 0.5 * span,
                s.min() + 0.81 * span,
                s.min() + 0.999 * span,
            ];
            for value in values {
                let values: Vec<(&str, f64)> = base
                    .iter()
                    .map(|&(n, v)| (n, if n == *under_test { value } else { v }))
                    .collect();
                let frame = dbc.encode(m.name(), &values, 11).expect("in range");
                let decoded = dbc.decode(&frame).expect("own frame decodes");
                assert_eq!(decoded.message().name(), m.name());
                assert_eq!(decoded.counter(), 11);
                for (name, expected) in &values {
                    let got = decoded.get(name).expect("decoded");
                    let resolution = m.signal(name).expect("listed").resolution();
                    assert!(
                        (got - expected).abs() <= tolerance(resolution, *expected),
                        "{}.{name}: sent {expected}, got {got}",
                        m.name()
                    );
                }
                checked += 1;
            }
        }
    }
    // 11 messages with 25 data signals, 7 values each.
    assert_eq!(checked, 25 * 7);
}

#[test]
fn every_counter_value_round_trips() {
    let dbc = dbc();
    for m in dbc.messages() {
        let values = middle_values(m);
        for counter in 0..=40u8 {
            let frame = dbc.encode(m.name(), &values, counter).expect("encodes");
            assert_eq!(dbc.decode(&frame).expect("decodes").counter(), counter % 16);
        }
    }
}

#[test]
fn intel_frame_by_hand() {
    let dbc = dbc();
    let frame = dbc
        .encode(
            excavator::IMU_BOOM,
            &[(signal::ANGLE, -0.0002), (signal::RATE, 0.03)],
            9,
        )
        .expect("encodes");
    // Angle raw -2 = 0xFFFE little-endian; Rate raw 300 = 0x012C; counter 9 in the low
    // nibble of byte 6; checksum = CRC-8/SAE-J1850 of id 0C FF 10 80 and bytes 0..6,
    // computed by hand (python, bitwise) as 0xF7.
    let expected = [0xFE, 0xFF, 0x2C, 0x01, 0x00, 0x00, 0x09, 0xF7];
    assert_eq!(frame.data, expected);
    assert_eq!(
        crc8_sae_j1850(&[0x0C, 0xFF, 0x10, 0x80, 0xFE, 0xFF, 0x2C, 0x01, 0, 0, 0x09]),
        0xF7
    );
    assert_eq!(frame.id, 0x0CFF_1080);
}

#[test]
fn motorola_frame_by_hand() {
    let dbc = dbc();
    let frame = dbc
        .encode(
            excavator::GNSS_POSITION,
            &[
                (signal::EAST, -1.0),
                (signal::NORTH, 2.56),
                (signal::FIX_TYPE, 4.0),
            ],
            5,
        )
        .expect("encodes");
    // East `7|24@0-`: raw -100 = 0xFFFF9C, most significant byte first in bytes 0..2.
    // North `31|24@0-`: raw 256 = 0x000100 in bytes 3..5. FixType `55|4@0+` is the high
    // nibble of byte 6, Counter `51|4@0+` the low one: 0x45. Checksum over
    // 18 FF 30 A0 FF FF 9C 00 01 00 45 = 0xAC.
    assert_eq!(frame.data, [0xFF, 0xFF, 0x9C, 0x00, 0x01, 0x00, 0x45, 0xAC]);
    let decoded = dbc.decode(&frame).expect("decodes");
    assert!((decoded.get(signal::EAST).expect("east") + 1.0).abs() < 1e-9);
    assert_eq!(
        excavator::gnss_fix(decoded.get(signal::FIX_TYPE).expect("fix")),
        exc_messages::GnssFix::Fixed
    );
}

#[test]
fn offset_signal_by_hand() {
    let dbc = dbc();
    let frame = dbc
        .encode(
            excavator::ACTUATOR_COMMAND,
            &[
                (signal::BOOM_ANGLE_REF, 0.0),
                (signal::ARM_ANGLE_REF, 0.0),
                (signal::BUCKET_ANGLE_REF, 0.0),
                (signal::ENABLE, excavator::ENABLE_FOLLOW),
            ],
            3,
        )
        .expect("encodes");
    // 0 rad with offset -3.2768 and factor 1e-4 is raw 32768 = 0x8000 (bytes 00 80);
    // Enable 1 at bits 52..53 and counter 3 at bits 48..51 make byte 6 = 0x13.
    assert_eq!(frame.data, [0x00, 0x80, 0x00, 0x80, 0x00, 0x80, 0x13, 0x43]);
    assert_eq!(frame.id, 0x08FF_40E0);
}

fn flips_are_detected(dbc: &Dbc, frame: CanFrame) {
    dbc.decode(&frame).expect("the original decodes");
    for bit in 0..64 {
        let mut corrupted = frame;
        corrupted.data[bit / 8] ^= 1 << (bit % 8);
        match dbc.decode(&corrupted) {
            Err(CanError::BadChecksum {
                id,
                expected,
                found,
            }) => {
                assert_eq!(id, frame.id);
                assert_ne!(expected, found);
            }
            other => panic!("bit {bit} flipped: {other:?}"),
        }
    }
}

#[test]
fn every_single_bit_flip_fails_the_checksum() {
    let dbc = dbc();
    let imu = dbc
        .encode(
            excavator::IMU_ARM,
            &[(signal::ANGLE, -1.234), (signal::RATE, 0.5)],
            2,
        )
        .expect("encodes");
    flips_are_detected(&dbc, imu);
    let gnss = dbc
        .encode(
            excavator::GNSS_ATTITUDE,
            &[
                (signal::HEADING, 4.0),
                (signal::PITCH, -0.02),
                (signal::ROLL, 0.01),
            ],
            15,
        )
        .expect("encodes");
    flips_are_detected(&dbc, gnss);
}

#[test]
fn a_frame_of_one_imu_cannot_pass_as_another() {
    let dbc = dbc();
    let mut frame = dbc
        .encode(
            excavator::IMU_BOOM,
            &[(signal::ANGLE, 0.3), (signal::RATE, 0.0)],
            0,
        )
        .expect("encodes");
    frame.id = dbc.message(excavator::IMU_ARM).expect("present").id();
    assert!(matches!(
        dbc.decode(&frame),
        Err(CanError::BadChecksum { .. })
    ));
}

#[test]
fn repeated_and_skipped_counters_are_detected() {
    let dbc = dbc();
    let mut checks = CounterChecks::new(&dbc);
    let send = |counter: u8| {
        dbc.encode(
            excavator::PRESSURE_BOOM,
            &[
                (signal::HEAD_PRESSURE, 12.0e6),
                (signal::ROD_PRESSURE, 3.0e6),
            ],
            counter,
        )
        .expect("encodes")
    };
    let mut statuses = Vec::new();
    for counter in [14, 15, 16, 16, 17, 21] {
        let frame = send(counter);
        let decoded = dbc.decode(&frame).expect("decodes");
        statuses.push(checks.check(&decoded));
    }
    assert_eq!(
        statuses,
        [
            CounterStatus::First,
            CounterStatus::InOrder,
            CounterStatus::InOrder, // 16 is 0 on the wire: 15 -> 0
            CounterStatus::Repeated,
            CounterStatus::InOrder,
            CounterStatus::Skipped(3), // 1 -> 5: 2, 3, 4 lost
        ]
    );
    let handle = dbc.handle(excavator::PRESSURE_BOOM).expect("present");
    let check = checks.get(handle.index()).expect("one per message");
    assert_eq!((check.repeated(), check.skipped_frames()), (1, 3));
    // Another message's counter is tracked separately.
    let other = dbc
        .encode(
            excavator::PRESSURE_ARM,
            &[(signal::HEAD_PRESSURE, 0.0), (signal::ROD_PRESSURE, 0.0)],
            5,
        )
        .expect("encodes");
    assert_eq!(
        checks.check(&dbc.decode(&other).expect("decodes")),
        CounterStatus::First
    );
}

#[test]
fn unknown_ids_and_wrong_lengths() {
    let dbc = dbc();
    let frame = CanFrame {
        id: 0x18FE_F100,
        extended: true,
        len: 8,
        data: [0; 8],
    };
    assert_eq!(
        dbc.decode(&frame).map(|d| d.message().name().to_string()),
        Err(CanError::UnknownId {
            id: 0x18FE_F100,
            extended: true
        })
    );
    // A known id as a standard frame is another frame.
    let mut good = dbc
        .encode(
            excavator::IMU_SWING,
            &[(signal::ANGLE, 0.0), (signal::RATE, 0.0)],
            0,
        )
        .expect("encodes");
    let mut standard = good;
    standard.extended = false;
    assert!(matches!(
        dbc.decode(&standard),
        Err(CanError::UnknownId {
            extended: false,
            ..
        })
    ));
    good.len = 7;
    assert_eq!(
        dbc.decode(&good).map(|d| d.counter()),
        Err(CanError::WrongLength {
            id: good.id,
            expected: 8,
            found: 7
        })
    );
}

#[test]
fn encode_errors_name_the_signal() {
    let dbc = dbc();
    let command = |boom: f64| {
        dbc.encode(
            excavator::ACTUATOR_COMMAND,
            &[
                (signal::BOOM_ANGLE_REF, boom),
                (signal::ARM_ANGLE_REF, -1.0),
                (signal::BUCKET_ANGLE_REF, -1.0),
                (signal::ENABLE, excavator::ENABLE_STOP),
            ],
            0,
        )
    };
    for bad in [3.2, -3.2, f64::NAN, f64::INFINITY] {
        match command(bad) {
            Err(CanError::OutOfRange {
                signal, min, max, ..
            }) => {
                assert_eq!(&*signal, signal::BOOM_ANGLE_REF);
                // The DBC's [-3.1416|3.1416]: just wider than ±π.
                let pi = std::f64::consts::PI;
                assert!(-min > pi && -min - pi < 1e-4, "{min}");
                assert!(max > pi && max - pi < 1e-4, "{max}");
            }
            other => panic!("{bad}: {other:?}"),
        }
    }
    let message = command(f64::NAN).expect_err("NaN").to_string();
    assert!(
        message.contains("ActuatorCommand.BoomAngleRef"),
        "{message}"
    );

    let imu = |values: &[(&str, f64)]| dbc.encode(excavator::IMU_BOOM, values, 0);
    assert!(matches!(
        imu(&[(signal::ANGLE, 0.0)]),
        Err(CanError::MissingSignal { signal, .. }) if &*signal == signal::RATE
    ));
    assert!(matches!(
        imu(&[(signal::ANGLE, 0.0), (signal::RATE, 0.0), (signal::ANGLE, 0.1)]),
        Err(CanError::DuplicateSignal { signal, .. }) if &*signal == signal::ANGLE
    ));
    assert!(matches!(
        imu(&[
            (signal::ANGLE, 0.0),
            (signal::RATE, 0.0),
            (signal::COUNTER, 1.0)
        ]),
        Err(CanError::ReservedSignal { .. })
    ));
    assert!(matches!(
        imu(&[(signal::ANGLE, 0.0), (signal::RATE, 0.0), ("Temperature", 1.0)]),
        Err(CanError::UnknownSignal { signal, .. }) if signal == "Temperature"
    ));
    assert_eq!(
        dbc.encode("ImuStick", &[] as &[(&str, f64)], 0),
        Err(CanError::UnknownMessage("ImuStick".to_string()))
    );
}

#[test]
fn handles_encode_like_names() {
    let dbc = dbc();
    let handle = dbc.handle(excavator::GNSS_HEIGHT).expect("present");
    let by_handle = dbc
        .encode(handle, &[(signal::UP, 12.34)], 1)
        .expect("encodes");
    let by_name = dbc
        .encode(excavator::GNSS_HEIGHT, &[(signal::UP, 12.34)], 1)
        .expect("encodes");
    assert_eq!(by_handle, by_name);
    assert_eq!(dbc.decode(&by_handle).expect("decodes").handle(), handle);
}

#[test]
fn out_of_range_on_the_wire_is_reported() {
    let dbc = dbc();
    let m = dbc.message(excavator::PRESSURE_BUCKET).expect("present");
    // HeadPressure raw 0xFFFF = 65.535 MPa, above the 50 MPa the DBC allows, with a
    // valid checksum: a sensor fault, not corruption.
    let mut data = [0xFF, 0xFF, 0x10, 0x00, 0x00, 0x00, 0x00, 0x00];
    data[7] = exc_can::crc::frame_checksum(m.id(), &data, 8, 7);
    let frame = CanFrame {
        id: m.id(),
        extended: true,
        len: 8,
        data,
    };
    match dbc.decode(&frame) {
        Err(CanError::OutOfRange { signal, value, .. }) => {
            assert_eq!(&*signal, signal::HEAD_PRESSURE);
            assert_eq!(value, 65_535_000.0);
        }
        other => panic!("{other:?}"),
    }
}

/// Frames encoded by an independent implementation: Python cantools 45.1.0
/// (`cantools.database.load_file("config/excavator.dbc", strict=True)`, then
/// `message.encode(values)`), with the checksum byte filled in by a bitwise
/// CRC-8/SAE-J1850 over the id and bytes 0..6. cantools also loads the file in strict
/// mode (overlap and length checks), which is a second opinion on its layout.
/// Message, signal values, counter, expected bytes.
type Vector<'a> = (&'a str, &'a [(&'a str, f64)], u8, [u8; 8]);

#[test]
fn frames_match_cantools() {
    let dbc = dbc();
    let cases: [Vector; 4] = [
        (
            excavator::GNSS_ATTITUDE,
            &[
                (signal::HEADING, 4.0),
                (signal::PITCH, -0.02),
                (signal::ROLL, 0.01),
            ],
            15,
            [0x9c, 0x40, 0xff, 0x38, 0x00, 0x64, 0x0f, 0x29],
        ),
        (
            excavator::GNSS_HEIGHT,
            &[(signal::UP, -123.45)],
            7,
            [0xff, 0xcf, 0xc7, 0x00, 0x00, 0x00, 0x07, 0x44],
        ),
        (
            excavator::ACTUATOR_COMMAND,
            &[
                (signal::BOOM_ANGLE_REF, 0.5),
                (signal::ARM_ANGLE_REF, -2.0),
                (signal::BUCKET_ANGLE_REF, -1.25),
                (signal::ENABLE, 1.0),
            ],
            3,
            [0x88, 0x93, 0xe0, 0x31, 0x2c, 0x4f, 0x13, 0xee],
        ),
        (
            excavator::PRESSURE_ARM,
            &[
                (signal::HEAD_PRESSURE, 21.5e6),
                (signal::ROD_PRESSURE, 3.25e6),
            ],
            12,
            [0xfc, 0x53, 0xb2, 0x0c, 0x00, 0x00, 0x0c, 0xd3],
        ),
    ];
    for (message, values, counter, expected) in cases {
        let frame = dbc.encode(message, values, counter).expect("encodes");
        assert_eq!(frame.data, expected, "{message}");
        let decoded = dbc.decode(&frame).expect("decodes");
        for (name, value) in values {
            let got = decoded.get(name).expect("decoded");
            assert!(
                (got - value).abs() < 1e-6 * value.abs().max(1.0),
                "{name}: {got}"
            );
        }
    }
}

#[test]
fn signals_resolved_once_encode_the_same_frames_as_their_names() {
    let dbc = dbc();
    for m in dbc.messages() {
        let handle = dbc.handle(m.name()).unwrap();
        let named = middle_values(m);
        let resolved: Vec<(SignalHandle, f64)> = named
            .iter()
            .map(|(name, v)| (dbc.signal_handle(handle, name).unwrap(), *v))
            .collect();
        assert_eq!(
            dbc.encode(handle, &resolved, 5).unwrap(),
            dbc.encode(m.name(), &named, 5).unwrap(),
            "{}",
            m.name()
        );
    }
    // A handle is its message's: with another message it is an unknown signal, named.
    let [a, b] = [excavator::IMU_BOOM, excavator::IMU_ARM].map(|n| dbc.handle(n).unwrap());
    let angle = dbc.signal_handle(a, signal::ANGLE).unwrap();
    let rate = dbc.signal_handle(b, signal::RATE).unwrap();
    let err = dbc.encode(b, &[(angle, 0.1), (rate, 0.0)], 0).unwrap_err();
    assert!(
        matches!(&err, CanError::UnknownSignal { signal, .. } if signal.contains("another message")),
        "{err}"
    );
    assert!(matches!(
        dbc.signal_handle(a, "NoSuch"),
        Err(CanError::UnknownSignal { .. })
    ));
}
