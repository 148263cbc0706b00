//! The excavator's bus as `config/excavator.dbc` defines it: message and signal names
//! (so callers do not type strings), the J1939 identifier layout, and what a few signal
//! values mean.
//!
//! The IMU `Angle` signals are link inclinations from the horizontal (what an IMU
//! measures), not the joint angles of DESIGN §3; [`joint_angles_from_link_pitch`] and
//! its inverse convert. The actuator command carries joint angles.

use exc_messages::GnssFix;

use crate::dbc::{CHECKSUM_SIGNAL, COUNTER_SIGNAL, Dbc};
use crate::error::DbcError;

/// Boom IMU (1 kHz).
pub const IMU_BOOM: &str = "ImuBoom";
/// Arm IMU (1 kHz).
pub const IMU_ARM: &str = "ImuArm";
/// Bucket IMU (1 kHz).
pub const IMU_BUCKET: &str = "ImuBucket";
/// Swing IMU (1 kHz).
pub const IMU_SWING: &str = "ImuSwing";
/// The link IMUs in joint order `[boom, arm, bucket]`.
pub const IMU_LINKS: [&str; 3] = [IMU_BOOM, IMU_ARM, IMU_BUCKET];
/// Boom cylinder pressures (1 kHz).
pub const PRESSURE_BOOM: &str = "PressureBoom";
/// Arm cylinder pressures (1 kHz).
pub const PRESSURE_ARM: &str = "PressureArm";
/// Bucket cylinder pressures (1 kHz).
pub const PRESSURE_BUCKET: &str = "PressureBucket";
/// The pressure messages in joint order `[boom, arm, bucket]`.
pub const PRESSURES: [&str; 3] = [PRESSURE_BOOM, PRESSURE_ARM, PRESSURE_BUCKET];
/// GNSS east, north and fix (10 Hz, Motorola).
pub const GNSS_POSITION: &str = "GnssPosition";
/// GNSS heading, pitch and roll (10 Hz, Motorola).
pub const GNSS_ATTITUDE: &str = "GnssAttitude";
/// GNSS up (10 Hz, Motorola).
pub const GNSS_HEIGHT: &str = "GnssHeight";
/// The three GNSS messages, sent together.
pub const GNSS: [&str; 3] = [GNSS_POSITION, GNSS_ATTITUDE, GNSS_HEIGHT];
/// Joint angle references and enable, sensor driver to machine (1 kHz).
pub const ACTUATOR_COMMAND: &str = "ActuatorCommand";

/// Signal names. Counter and checksum are set by the codec, never by callers.
pub mod signal {
    /// IMU: link inclination from the horizontal, positive tip up, rad, (-π, π].
    pub const ANGLE: &str = "Angle";
    /// IMU: angular rate about the same axis, rad/s.
    pub const RATE: &str = "Rate";
    /// Pressure: head (cap) side, Pa.
    pub const HEAD_PRESSURE: &str = "HeadPressure";
    /// Pressure: rod side, Pa.
    pub const ROD_PRESSURE: &str = "RodPressure";
    /// GNSS: east of the site origin, m.
    pub const EAST: &str = "East";
    /// GNSS: north of the site origin, m.
    pub const NORTH: &str = "North";
    /// GNSS: NMEA GGA fix quality, see [`gnss_fix`](super::gnss_fix).
    pub const FIX_TYPE: &str = "FixType";
    /// GNSS: heading of the upper structure from north, clockwise, rad, [0, 2π).
    pub const HEADING: &str = "Heading";
    /// GNSS: pitch of the upper structure, nose up, rad.
    pub const PITCH: &str = "Pitch";
    /// GNSS: roll of the upper structure, right side down, rad.
    pub const ROLL: &str = "Roll";
    /// GNSS: up from the site origin, m.
    pub const UP: &str = "Up";
    /// Command: boom joint angle reference (DESIGN §3), rad.
    pub const BOOM_ANGLE_REF: &str = "BoomAngleRef";
    /// Command: arm joint angle reference, rad.
    pub const ARM_ANGLE_REF: &str = "ArmAngleRef";
    /// Command: bucket joint angle reference, rad.
    pub const BUCKET_ANGLE_REF: &str = "BucketAngleRef";
    /// The three references in joint order.
    pub const JOINT_ANGLE_REFS: [&str; 3] = [BOOM_ANGLE_REF, ARM_ANGLE_REF, BUCKET_ANGLE_REF];
    /// Command: [`ENABLE_FOLLOW`](super::ENABLE_FOLLOW) or a stop value.
    pub const ENABLE: &str = "Enable";
    /// Every message: the 4-bit rolling counter.
    pub const COUNTER: &str = crate::dbc::COUNTER_SIGNAL;
    /// Every message: the CRC-8/SAE-J1850 checksum.
    pub const CHECKSUM: &str = crate::dbc::CHECKSUM_SIGNAL;
}

/// `Enable` value: follow the references.
pub const ENABLE_FOLLOW: f64 = 1.0;
/// `Enable` value: controlled stop. (2 = error and 3 = not available also stop.)
pub const ENABLE_STOP: f64 = 0.0;

/// Whether a decoded `Enable` value lets the machine follow the references: only
/// exactly [`ENABLE_FOLLOW`], as J1939 2-bit states treat error and "not available".
pub fn is_enabled(enable: f64) -> bool {
    enable == ENABLE_FOLLOW
}

/// Every message the exc processes use, with the data signals they read or write.
pub const MESSAGES: [(&str, &[&str]); 11] = [
    (IMU_BOOM, &[signal::ANGLE, signal::RATE]),
    (IMU_ARM, &[signal::ANGLE, signal::RATE]),
    (IMU_BUCKET, &[signal::ANGLE, signal::RATE]),
    (IMU_SWING, &[signal::ANGLE, signal::RATE]),
    (
        PRESSURE_BOOM,
        &[signal::HEAD_PRESSURE, signal::ROD_PRESSURE],
    ),
    (PRESSURE_ARM, &[signal::HEAD_PRESSURE, signal::ROD_PRESSURE]),
    (
        PRESSURE_BUCKET,
        &[signal::HEAD_PRESSURE, signal::ROD_PRESSURE],
    ),
    (
        GNSS_POSITION,
        &[signal::EAST, signal::NORTH, signal::FIX_TYPE],
    ),
    (
        GNSS_ATTITUDE,
        &[signal::HEADING, signal::PITCH, signal::ROLL],
    ),
    (GNSS_HEIGHT, &[signal::UP]),
    (
        ACTUATOR_COMMAND,
        &[
            signal::BOOM_ANGLE_REF,
            signal::ARM_ANGLE_REF,
            signal::BUCKET_ANGLE_REF,
            signal::ENABLE,
        ],
    ),
];

/// Checks that `dbc` has every message of [`MESSAGES`] with exactly those data signals
/// (plus counter and checksum), so that a DBC edited out of step with the code fails at
/// start-up rather than at the first frame.
pub fn check_contract(dbc: &Dbc) -> Result<(), DbcError> {
    let invalid = |message: &str, detail: String| DbcError::Invalid {
        source_name: dbc.source_name().to_string(),
        message: message.to_string(),
        detail,
    };
    for (name, signals) in MESSAGES {
        let message = dbc
            .message(name)
            .ok_or_else(|| invalid(name, "missing; the exc processes need it".to_string()))?;
        for wanted in signals {
            if message.signal(wanted).is_none() {
                return Err(invalid(name, format!("has no signal {wanted}")));
            }
        }
        for s in message.signals() {
            let known = signals.contains(&s.name())
                || s.name() == COUNTER_SIGNAL
                || s.name() == CHECKSUM_SIGNAL;
            if !known {
                return Err(invalid(
                    name,
                    format!("signal {} is not one the exc processes know", s.name()),
                ));
            }
        }
    }
    Ok(())
}

/// `FixType` (NMEA 0183 GGA fix quality) as a [`GnssFix`]: 4 is RTK fixed; 1 (GNSS),
/// 2 (DGNSS) and 5 (RTK float) are float-class; everything else (0 invalid, 3 PPS,
/// 6 dead reckoning, 7 manual, 8 simulation) is no fix.
pub fn gnss_fix(fix_type: f64) -> GnssFix {
    match fix_type as u8 {
        4 => GnssFix::Fixed,
        1 | 2 | 5 => GnssFix::Float,
        _ => GnssFix::None,
    }
}

/// The `FixType` value a receiver sends for a [`GnssFix`] (0, 5 or 4).
pub fn fix_type(fix: GnssFix) -> f64 {
    match fix {
        GnssFix::None => 0.0,
        GnssFix::Float => 5.0,
        GnssFix::Fixed => 4.0,
    }
}

/// Wraps an angle to (-π, π].
pub fn wrap_angle(angle_rad: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    // `round` is a library call without SSE4.1; within half a turn it is ±0, and
    // `angle − TAU × ±0` is `angle + 0` (−0 becomes +0, as it does there).
    let turns = angle_rad / TAU;
    let wrapped = if turns.abs() < 0.5 {
        angle_rad + 0.0
    } else {
        angle_rad - TAU * turns.round()
    };
    if wrapped <= -PI {
        wrapped + TAU
    } else {
        wrapped
    }
}

/// Link inclinations (what the IMUs send) from joint angles `[boom, arm, bucket]` of
/// DESIGN §3 and the upper structure's pitch: boom = θ1 + pitch, arm = boom + θ2,
/// bucket = arm + θ3, each wrapped to (-π, π]. Exact for zero roll.
pub fn link_pitch_from_joint_angles(joint_angle_rad: [f64; 3], base_pitch_rad: f64) -> [f64; 3] {
    let boom = joint_angle_rad[0] + base_pitch_rad;
    let arm = boom + joint_angle_rad[1];
    let bucket = arm + joint_angle_rad[2];
    [wrap_angle(boom), wrap_angle(arm), wrap_angle(bucket)]
}

/// Joint angles `[boom, arm, bucket]` of DESIGN §3 from the link inclinations and the
/// upper structure's pitch (the GNSS pitch); differences wrapped to (-π, π], so each
/// joint must stay inside that interval.
pub fn joint_angles_from_link_pitch(link_pitch_rad: [f64; 3], base_pitch_rad: f64) -> [f64; 3] {
    [
        wrap_angle(link_pitch_rad[0] - base_pitch_rad),
        wrap_angle(link_pitch_rad[1] - link_pitch_rad[0]),
        wrap_angle(link_pitch_rad[2] - link_pitch_rad[1]),
    ]
}

/// Link angular rates (what the IMU gyros send) from joint rates and the upper
/// structure's pitch rate (0 for a machine standing still).
pub fn link_rates_from_joint_rates(joint_rate_rad_s: [f64; 3], base_rate_rad_s: f64) -> [f64; 3] {
    let boom = joint_rate_rad_s[0] + base_rate_rad_s;
    let arm = boom + joint_rate_rad_s[1];
    [boom, arm, arm + joint_rate_rad_s[2]]
}

/// Joint rates from link angular rates and the upper structure's pitch rate.
pub fn joint_rates_from_link_rates(link_rate_rad_s: [f64; 3], base_rate_rad_s: f64) -> [f64; 3] {
    [
        link_rate_rad_s[0] - base_rate_rad_s,
        link_rate_rad_s[1] - link_rate_rad_s[0],
        link_rate_rad_s[2] - link_rate_rad_s[1],
    ]
}

/// A J1939 (SAE J1939-21) 29-bit identifier: priority (bits 28..26), PGN (extended data
/// page, data page, PDU format, PDU specific for PDU2) and source address (bits 7..0).
/// For PDU1 formats (PF < 240) the PDU specific byte is a destination address instead.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct J1939Id {
    /// 0 (highest) ..= 7.
    pub priority: u8,
    /// Parameter group number, 18 bits.
    pub pgn: u32,
    /// Destination address of a PDU1 message; `None` for PDU2 (broadcast).
    pub destination: Option<u8>,
    /// Sender's address.
    pub source_address: u8,
}

impl J1939Id {
    /// Splits a 29-bit identifier (higher bits ignored).
    pub fn from_raw(id: u32) -> J1939Id {
        let priority = ((id >> 26) & 0x7) as u8;
        let pdu_format = (id >> 16) & 0xFF;
        let pdu_specific = ((id >> 8) & 0xFF) as u8;
        let page = (id >> 24) & 0x3;
        let (pgn, destination) = if pdu_format >= 240 {
            (
                (page << 16) | (pdu_format << 8) | u32::from(pdu_specific),
                None,
            )
        } else {
            ((page << 16) | (pdu_format << 8), Some(pdu_specific))
        };
        J1939Id {
            priority,
            pgn,
            destination,
            source_address: (id & 0xFF) as u8,
        }
    }

    /// The 29-bit identifier.
    pub fn to_raw(self) -> u32 {
        let destination = self.destination.map_or(0, u32::from) << 8;
        (u32::from(self.priority & 0x7) << 26)
            | ((self.pgn & 0x3_FFFF) << 8)
            | destination
            | u32::from(self.source_address)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_is_the_rounding_formula_to_the_bit() {
        use std::f64::consts::TAU;
        let reference = |a: f64| {
            let w = a - TAU * (a / TAU).round();
            if w <= -PI { w + TAU } else { w }
        };
        let mut angles = vec![
            0.0,
            -0.0,
            PI,
            -PI,
            TAU,
            -TAU,
            0.5 * TAU,
            -0.5 * TAU,
            1e-300,
            -1e-300,
            3.0 * TAU,
            -3.0 * TAU,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            1e17,
            -1e17,
        ];
        for k in -2000..2000i32 {
            angles.push(f64::from(k) * 0.00731);
            angles.push(PI.next_up() * f64::from(k.signum()));
            angles.push(PI.next_down() * f64::from(k.signum()));
        }
        for a in angles {
            let (got, want) = (wrap_angle(a), reference(a));
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "{a:e}"
            );
        }
    }

    #[test]
    fn j1939_split_and_join() {
        // Proprietary B, PGN 0xFF10, SA 0x80, priority 3.
        let id = J1939Id::from_raw(0x0CFF_1080);
        assert_eq!(
            id,
            J1939Id {
                priority: 3,
                pgn: 0xFF10,
                destination: None,
                source_address: 0x80
            }
        );
        assert_eq!(id.to_raw(), 0x0CFF_1080);
        // PDU1: TSC1 (PGN 0) from SA 0x03 to engine 0x00, priority 3: 0x0C000003.
        let tsc1 = J1939Id::from_raw(0x0C00_0003);
        assert_eq!((tsc1.pgn, tsc1.destination), (0, Some(0)));
        assert_eq!(tsc1.to_raw(), 0x0C00_0003);
        // PDU1 with a destination: 0x18EA2A00 (request PGN 0xEA00 to 0x2A from 0x00).
        let request = J1939Id::from_raw(0x18EA_2A00);
        assert_eq!((request.pgn, request.destination), (0xEA00, Some(0x2A)));
        assert_eq!(request.to_raw(), 0x18EA_2A00);
    }

    #[test]
    fn wrap_angle_interval() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-3.5) - (-3.5 + 2.0 * PI)).abs() < 1e-12);
        assert_eq!(wrap_angle(0.25), 0.25);
    }

    #[test]
    fn link_pitch_round_trip() {
        // A deep dig: boom up, arm and bucket curled back past the vertical.
        let joints = [0.6, -2.3, -1.9];
        let base = 0.05;
        let links = link_pitch_from_joint_angles(joints, base);
        assert!((links[1] - (0.65 - 2.3)).abs() < 1e-12);
        // Bucket inclination wraps: 0.65 - 2.3 - 1.9 = -3.55 -> -3.55 + 2π.
        assert!((links[2] - (-3.55 + 2.0 * PI)).abs() < 1e-12);
        let back = joint_angles_from_link_pitch(links, base);
        for (a, b) in back.iter().zip(joints) {
            assert!((a - b).abs() < 1e-12, "{back:?}");
        }
        let rates = [0.1, -0.4, 0.9];
        let link_rates = link_rates_from_joint_rates(rates, 0.0);
        assert!((link_rates[2] - 0.6).abs() < 1e-12);
        let back = joint_rates_from_link_rates(link_rates, 0.0);
        for (a, b) in back.iter().zip(rates) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    #[test]
    fn fix_type_mapping() {
        for fix in [GnssFix::None, GnssFix::Float, GnssFix::Fixed] {
            assert_eq!(gnss_fix(fix_type(fix)), fix);
        }
        assert_eq!(gnss_fix(2.0), GnssFix::Float);
        assert_eq!(gnss_fix(6.0), GnssFix::None);
    }

    #[test]
    fn only_one_enables() {
        assert!(is_enabled(ENABLE_FOLLOW));
        for stop in [0.0, 2.0, 3.0] {
            assert!(!is_enabled(stop));
        }
    }
}
