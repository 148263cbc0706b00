//! The sensor-frame decoder: one millisecond's CAN frames from the machine in, one
//! [`MachineState`] sample out (DESIGN §1 "sensor driver", §10 "invalid data").
//!
//! [`StateDecoder`] is the logic of the sensor-driver process; the process is a shell that
//! reads frames, stamps them with the run's clock and publishes what this returns. Per
//! step, [`StateDecoder::decode`] (or [`push_frame`](StateDecoder::push_frame) for each
//! frame, then [`finish_step`](StateDecoder::finish_step)):
//!
//! * decodes every frame with the [`Dbc`] (length, CRC-8 checksum, DBC `[min|max]`);
//! * checks each message's rolling counter ([`CounterCheck`]) and keeps, per message, an
//!   [`ErrorWindow`] of counter errors and one of checksum errors;
//! * holds each message's last good values, with the stamp of the step they came in;
//! * converts the link IMUs' inclinations into the joint angles of DESIGN §3 with
//!   [`excavator::joint_angles_from_link_pitch`], using the GNSS pitch of the upper
//!   structure as base pitch, and range-checks joint angles, joint rates and pressures
//!   against [`RangeLimits`];
//! * sets [`Validity`] and the cumulative
//!   [`CanErrorCounts`].
//!
//! What each kind of bad frame does:
//!
//! | frame | counted in `can_errors` | effect |
//! |---|---|---|
//! | identifier not in the DBC | `unknown_id` | ignored |
//! | wrong length or checksum | `checksum` | dropped; a bad entry in the message's checksum window |
//! | counter skipped (lost or reordered frames) | `counter` | used; a bad entry in the counter window. A skip over frames already dropped for their checksum is not counted again |
//! | counter repeated | not counted ([`StateDecoder::repeated_frames`]) | dropped, last value kept; a bad entry in the counter window |
//! | a signal outside its DBC range (J1939 "not available" 0x7FFF/0xFFFF and the like) | `out_of_range`, one per signal | dropped; the message is invalid until its next good frame |
//! | a pressure outside [`RangeLimits`] | `out_of_range`, one per signal | as above |
//! | a joint angle or rate outside [`RangeLimits`] | `out_of_range`, one per joint and step | `joints` invalid this step (the value is still reported) |
//!
//! A message's data is valid in a step when it has a good frame no older than its class's
//! `max_age_ns`, its latest frame was in range, and neither of its windows holds more
//! errors than tolerated. Between frames the last good values are held (and reported even
//! when invalid: the flags, not the numbers, say whether to trust them). `joints` needs
//! the three link IMUs, `pressures` the three pressure messages, `gnss` the three GNSS
//! messages and a fix, `swing` the swing IMU.
//!
//! Base pitch: the GNSS `Pitch`, low-passed with the time constant
//! [`StateDecoderConfig::base_pitch_time_constant_s`] over the steps where `gnss` is valid
//! (a dual-antenna pitch is noisy — about 14 mrad at 1 cm antenna noise — while the base
//! pitches only when the machine tracks; the first valid step sets it directly). It is
//! held when GNSS goes invalid, and before the first valid GNSS step it is
//! [`StateDecoderConfig::base_pitch_before_gnss_rad`] (0: a level machine). The base's
//! pitch *rate* is taken as 0 (the GNSS gives none at 1 kHz), so a pitching base shows
//! in the boom's joint rate.
//!
//! Not here: sockets and clocks (the caller passes the frames and the stamp), the actuator
//! command (its frames are checked and counted like any other, then ignored), and what to
//! do about invalid data (the supervisor decides).
//!
//! Cost: messages and signals are resolved to indices once, in [`StateDecoder::new`]; a
//! step does no heap allocation and no lookup by name.
//!
//! ```
//! use exc_can::excavator::{self, signal};
//! use exc_can::{Dbc, StateDecoder, StateDecoderConfig};
//! use exc_messages::CanFrameBatch;
//!
//! let dbc = Dbc::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/excavator.dbc"))?;
//! let mut decoder = StateDecoder::new(&dbc, StateDecoderConfig::default())?;
//! let mut batch = CanFrameBatch::default();
//! let frame = dbc.encode(excavator::IMU_SWING, &[(signal::ANGLE, 0.3), (signal::RATE, 0.0)], 0)?;
//! batch.frames.push(frame)?;
//! let state = decoder.decode(&batch, 1_000_000, 0);
//! assert!(state.valid.swing && !state.valid.joints);
//! assert!((state.swing_angle_rad - 0.3).abs() <= 0.5e-4);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::f64::consts::FRAC_PI_2;

use serde::Deserialize;

use exc_messages::{
    CanErrorCounts, CanFrame, CanFrameBatch, GnssFix, GnssPose, Header, MachineState, Name,
    Validity,
};

use crate::counter::{CounterCheck, CounterStatus, ErrorWindow};
use crate::dbc::Dbc;
use crate::error::{CanError, DbcError};
use crate::excavator::{self, signal};

/// `Header::source` of the samples (the process that publishes them).
pub const STATE_SOURCE: &str = "sensor-driver";

/// Errors of one [`ErrorWindow`]: invalid when more than `max_errors` of the last
/// `frames` frames of a message were bad. Needs `max_errors < frames`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorWindowConfig {
    /// Frames in the window, ≥ 1.
    pub frames: usize,
    /// Bad frames tolerated in the window, < `frames`.
    pub max_errors: usize,
}

/// Checks of one class of messages (IMUs, pressures or GNSS). A table given in a config
/// file replaces the class's default whole: every key is required.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MessageClassConfig {
    /// Oldest good frame still valid, ns: data older than this is stale. At least the
    /// message's `GenMsgCycleTime`.
    pub max_age_ns: u64,
    /// Window of rolling-counter errors (skips and repeats), per message.
    pub counter_window: ErrorWindowConfig,
    /// Window of checksum (and length) errors, per message.
    pub checksum_window: ErrorWindowConfig,
}

impl MessageClassConfig {
    /// IMUs and pressures (1 kHz): up to 3 missed frames are held (`max_age_ns` 3 ms,
    /// inside the supervisor's ≤ 10 ms deadlines of DESIGN §10); more than 5 bad frames
    /// in the last 100 (100 ms) invalidate. Estimates: a healthy bus loses next to none.
    pub const FAST: MessageClassConfig = MessageClassConfig {
        max_age_ns: 3_000_000,
        counter_window: ErrorWindowConfig {
            frames: 100,
            max_errors: 5,
        },
        checksum_window: ErrorWindowConfig {
            frames: 100,
            max_errors: 5,
        },
    };

    /// GNSS (10 Hz): one lost epoch is held (`max_age_ns` 250 ms = 2.5 periods); more
    /// than 2 bad frames in the last 20 (2 s) invalidate. Estimate.
    pub const GNSS: MessageClassConfig = MessageClassConfig {
        max_age_ns: 250_000_000,
        counter_window: ErrorWindowConfig {
            frames: 20,
            max_errors: 2,
        },
        checksum_window: ErrorWindowConfig {
            frames: 20,
            max_errors: 2,
        },
    };
}

/// Physical ranges beyond the DBC's `[min|max]`. Missing keys take their defaults.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RangeLimits {
    /// Joint limits `[boom, arm, bucket]`, rad; default the `[joints.*] min_rad` of
    /// `config/excavator.toml`: `[-0.75, -2.7, -2.2]`.
    pub joint_angle_min_rad: [f64; 3],
    /// Default the `max_rad` of `config/excavator.toml`: `[1.05, -0.55, 0.5]`.
    pub joint_angle_max_rad: [f64; 3],
    /// Allowed beyond the joint limits, rad, ≥ 0; default 0.1 (≈ 6°: IMU bias and noise,
    /// cylinder cushions; estimate). A joint outside limit ± margin is a sensor fault.
    pub joint_angle_margin_rad: f64,
    /// Largest |joint rate| `[boom, arm, bucket]`, rad/s, > 0; default 3.2 each, the
    /// DBC's link-rate range (digging speeds are 0.2–1 rad/s, `config/excavator.toml`;
    /// more than 3.2 is a difference of saturated or failed gyros).
    pub joint_rate_max_rad_s: [f64; 3],
    /// Lowest cylinder pressure, Pa (gauge); default 0 (the DBC's range).
    pub pressure_min_pa: f64,
    /// Highest cylinder pressure, Pa; default 50 MPa (the DBC's range; relief is
    /// ≈ 34.3 MPa, DESIGN §3, transients go above it).
    pub pressure_max_pa: f64,
}

impl Default for RangeLimits {
    fn default() -> Self {
        RangeLimits {
            joint_angle_min_rad: [-0.75, -2.7, -2.2],
            joint_angle_max_rad: [1.05, -0.55, 0.5],
            joint_angle_margin_rad: 0.1,
            joint_rate_max_rad_s: [3.2; 3],
            pressure_min_pa: 0.0,
            pressure_max_pa: 50.0e6,
        }
    }
}

/// Configuration of a [`StateDecoder`] (the sensor driver's `[decoder]` table). Missing
/// tables and keys take the defaults documented on each field.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StateDecoderConfig {
    /// Link and swing IMUs; default [`MessageClassConfig::FAST`].
    pub imu: MessageClassConfig,
    /// Cylinder pressure messages; default [`MessageClassConfig::FAST`].
    pub pressure: MessageClassConfig,
    /// The three GNSS messages; default [`MessageClassConfig::GNSS`].
    pub gnss: MessageClassConfig,
    /// Range checks.
    pub limits: RangeLimits,
    /// Base pitch used to convert IMU inclinations into joint angles before the first
    /// valid GNSS step, rad, |·| < π/2; default 0 (a level machine).
    pub base_pitch_before_gnss_rad: f64,
    /// Time constant of the low-pass on the GNSS pitch, s, [0, 600]; 0 takes every sample
    /// as is. Default 5 s (estimate: averages 50 GNSS samples, ≈ 1.4 mrad left of 14 mrad
    /// noise, while a base that settles or is tracked onto a new slope is followed within
    /// seconds).
    pub base_pitch_time_constant_s: f64,
}

impl Default for StateDecoderConfig {
    fn default() -> Self {
        StateDecoderConfig {
            imu: MessageClassConfig::FAST,
            pressure: MessageClassConfig::FAST,
            gnss: MessageClassConfig::GNSS,
            limits: RangeLimits::default(),
            base_pitch_before_gnss_rad: 0.0,
            base_pitch_time_constant_s: 5.0,
        }
    }
}

/// Why a [`StateDecoder`] cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum StateDecoderError {
    /// The DBC lacks a message or signal the decoder reads (or has one it does not know).
    #[error("state decoder: {0}")]
    Dbc(#[from] DbcError),
    /// A configuration value is unusable.
    #[error("state decoder config: {key} = {value}: {detail}")]
    Config {
        /// The key, as in the TOML table (`gnss.max_age_ns`).
        key: String,
        /// Its value.
        value: String,
        /// What is wrong with it.
        detail: String,
    },
}

/// Message slots, in this order.
const IMU_BOOM: usize = 0;
const IMU_SWING: usize = 3;
const PRESSURE_BOOM: usize = 4;
const GNSS_POSITION: usize = 7;
const GNSS_ATTITUDE: usize = 8;
const GNSS_HEIGHT: usize = 9;
const SLOT_COUNT: usize = 10;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    Imu,
    Pressure,
    Gnss,
}

impl Class {
    fn key(self) -> &'static str {
        match self {
            Class::Imu => "imu",
            Class::Pressure => "pressure",
            Class::Gnss => "gnss",
        }
    }
}

/// Each slot's message, class and the data signals it reads, in slot order.
const SLOTS: [(&str, Class, &[&str]); SLOT_COUNT] = [
    (
        excavator::IMU_BOOM,
        Class::Imu,
        &[signal::ANGLE, signal::RATE],
    ),
    (
        excavator::IMU_ARM,
        Class::Imu,
        &[signal::ANGLE, signal::RATE],
    ),
    (
        excavator::IMU_BUCKET,
        Class::Imu,
        &[signal::ANGLE, signal::RATE],
    ),
    (
        excavator::IMU_SWING,
        Class::Imu,
        &[signal::ANGLE, signal::RATE],
    ),
    (
        excavator::PRESSURE_BOOM,
        Class::Pressure,
        &[signal::HEAD_PRESSURE, signal::ROD_PRESSURE],
    ),
    (
        excavator::PRESSURE_ARM,
        Class::Pressure,
        &[signal::HEAD_PRESSURE, signal::ROD_PRESSURE],
    ),
    (
        excavator::PRESSURE_BUCKET,
        Class::Pressure,
        &[signal::HEAD_PRESSURE, signal::ROD_PRESSURE],
    ),
    (
        excavator::GNSS_POSITION,
        Class::Gnss,
        &[signal::EAST, signal::NORTH, signal::FIX_TYPE],
    ),
    (
        excavator::GNSS_ATTITUDE,
        Class::Gnss,
        &[signal::HEADING, signal::PITCH, signal::ROLL],
    ),
    (excavator::GNSS_HEIGHT, Class::Gnss, &[signal::UP]),
];

/// Most data signals a slot reads.
const MAX_SLOT_SIGNALS: usize = 3;

/// What one frame carried, once the DBC has looked at it.
enum Content {
    /// Every signal in its DBC range: the slot's values, in slot order.
    Values([f64; MAX_SLOT_SIGNALS]),
    /// This many signals outside their DBC range.
    OutOfRange(u64),
}

/// One message the decoder reads: its checks and its last good values.
#[derive(Debug, Clone)]
struct Slot {
    /// Indices in [`Message::signals`](crate::Message::signals) of the data signals read.
    signals: [usize; MAX_SLOT_SIGNALS],
    /// Signals used in `signals` and `values`.
    len: usize,
    /// Range each value must lie in beyond the DBC's (pressures), else unbounded.
    ranges: [(f64, f64); MAX_SLOT_SIGNALS],
    max_age_ns: u64,
    values: [f64; MAX_SLOT_SIGNALS],
    /// Stamp of the step of the last good frame.
    last_good_ns: Option<u64>,
    /// The latest usable frame had a value out of range.
    range_fault: bool,
    /// Frames dropped for their length or checksum since the last one that passed: a
    /// counter skip of up to this many is explained and not counted again.
    dropped: u64,
    counter: CounterCheck,
    counter_window: ErrorWindow,
    checksum_window: ErrorWindow,
}

impl Slot {
    /// A frame whose length and checksum passed: counter check, then range, then keep.
    fn receive(
        &mut self,
        counter: u8,
        content: Content,
        stamp_ns: u64,
        errors: &mut CanErrorCounts,
    ) {
        self.checksum_window.record(false);
        let status = self.counter.check(counter);
        let explained = matches!(status, CounterStatus::Skipped(n) if u64::from(n) <= self.dropped);
        self.dropped = 0;
        let counter_error = status.is_error() && !explained;
        self.counter_window.record(counter_error);
        if counter_error && status != CounterStatus::Repeated {
            errors.counter += 1;
        }
        if !status.is_usable() {
            return;
        }
        let values = match content {
            Content::Values(values) => values,
            Content::OutOfRange(signals) => {
                errors.out_of_range += signals;
                self.range_fault = true;
                return;
            }
        };
        let outside = values[..self.len]
            .iter()
            .zip(&self.ranges)
            .filter(|&(v, &(lo, hi))| !(lo..=hi).contains(v))
            .count() as u64; // <= 3
        if outside > 0 {
            errors.out_of_range += outside;
            self.range_fault = true;
            return;
        }
        self.values = values;
        self.last_good_ns = Some(stamp_ns);
        self.range_fault = false;
    }

    /// A frame of this message dropped for its length or checksum.
    fn drop_corrupted(&mut self, errors: &mut CanErrorCounts) {
        errors.checksum += 1;
        self.checksum_window.record(true);
        self.dropped = self.dropped.saturating_add(1);
    }

    /// Whether the held values may be used at `stamp_ns`. A stamp before the last good
    /// frame's (a clock stepped back) counts as age 0.
    fn is_valid(&self, stamp_ns: u64) -> bool {
        let fresh = self
            .last_good_ns
            .is_some_and(|t| stamp_ns.saturating_sub(t) <= self.max_age_ns);
        fresh
            && !self.range_fault
            && self.counter_window.is_valid()
            && self.checksum_window.is_valid()
    }
}

/// Turns each step's CAN frames into one [`MachineState`]; see the [module](crate::state) docs
/// for the checks and what each bad frame does.
#[derive(Debug, Clone)]
pub struct StateDecoder {
    dbc: Dbc,
    config: StateDecoderConfig,
    /// Slot of each DBC message, by [`MessageHandle::index`](crate::MessageHandle::index).
    slot_of: Vec<Option<usize>>,
    /// `SLOT_COUNT` slots, in the order of [`SLOTS`].
    slots: Vec<Slot>,
    errors: CanErrorCounts,
    base_pitch_rad: f64,
    /// Stamp of the last step that updated the base pitch.
    pitch_stamp_ns: Option<u64>,
    source: Name,
}

impl StateDecoder {
    /// A decoder for `dbc` (checked against [`excavator::check_contract`] and resolved
    /// to indices here) with `config` (checked: windows, ages against each message's
    /// `GenMsgCycleTime`, limits finite and ordered).
    pub fn new(dbc: &Dbc, config: StateDecoderConfig) -> Result<StateDecoder, StateDecoderError> {
        excavator::check_contract(dbc)?;
        check_limits(&config)?;
        let mut slot_of = vec![None; dbc.messages().len()];
        let mut slots = Vec::with_capacity(SLOT_COUNT);
        for (slot_index, (name, class, signal_names)) in SLOTS.into_iter().enumerate() {
            let invalid = |detail: String| DbcError::Invalid {
                source_name: dbc.source_name().to_string(),
                message: name.to_string(),
                detail,
            };
            let handle = dbc.handle(name).map_err(|e| invalid(e.to_string()))?;
            let message = dbc
                .get(handle)
                .ok_or_else(|| invalid("missing".to_string()))?;
            let mut signals = [0; MAX_SLOT_SIGNALS];
            for (index, signal_name) in signals.iter_mut().zip(signal_names) {
                *index = message
                    .signal_index(signal_name)
                    .ok_or_else(|| invalid(format!("has no signal {signal_name}")))?;
            }
            let class_config = match class {
                Class::Imu => &config.imu,
                Class::Pressure => &config.pressure,
                Class::Gnss => &config.gnss,
            };
            if let Some(cycle_ms) = message.cycle_time_ms()
                && class_config.max_age_ns < u64::from(cycle_ms) * 1_000_000
            {
                return Err(config_error(
                    format!("{}.max_age_ns", class.key()),
                    class_config.max_age_ns,
                    format!("shorter than {name}'s GenMsgCycleTime of {cycle_ms} ms in the DBC"),
                ));
            }
            if class_config.max_age_ns == 0 {
                return Err(config_error(
                    format!("{}.max_age_ns", class.key()),
                    0,
                    "must be > 0".to_string(),
                ));
            }
            let window = |which: &str, w: ErrorWindowConfig| {
                ErrorWindow::new(w.frames, w.max_errors).map_err(|e| {
                    config_error(
                        format!("{}.{which}", class.key()),
                        format!("{{ frames = {}, max_errors = {} }}", w.frames, w.max_errors),
                        e.to_string(),
                    )
                })
            };
            let unbounded = (f64::NEG_INFINITY, f64::INFINITY);
            let ranges = if class == Class::Pressure {
                let pressure = (config.limits.pressure_min_pa, config.limits.pressure_max_pa);
                [pressure, pressure, unbounded]
            } else {
                [unbounded; MAX_SLOT_SIGNALS]
            };
            slots.push(Slot {
                signals,
                len: signal_names.len(),
                ranges,
                max_age_ns: class_config.max_age_ns,
                values: [0.0; MAX_SLOT_SIGNALS],
                last_good_ns: None,
                range_fault: false,
                dropped: 0,
                counter: CounterCheck::new(message.counter_modulus()),
                counter_window: window("counter_window", class_config.counter_window)?,
                checksum_window: window("checksum_window", class_config.checksum_window)?,
            });
            if let Some(entry) = slot_of.get_mut(handle.index()) {
                *entry = Some(slot_index);
            }
        }
        Ok(StateDecoder {
            dbc: dbc.clone(),
            config,
            slot_of,
            slots,
            errors: CanErrorCounts::default(),
            base_pitch_rad: config.base_pitch_before_gnss_rad,
            pitch_stamp_ns: None,
            source: Name::new(STATE_SOURCE),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &StateDecoderConfig {
        &self.config
    }

    /// Error counts so far (as in the last sample, plus frames pushed since).
    pub fn can_errors(&self) -> CanErrorCounts {
        self.errors
    }

    /// Frames dropped so far because they repeated their message's previous counter (not
    /// in [`CanErrorCounts`], whose `counter` counts skips).
    pub fn repeated_frames(&self) -> u64 {
        self.slots.iter().map(|s| s.counter.repeated()).sum()
    }

    /// Base pitch the joint angles are computed with: the last valid GNSS pitch, or the
    /// configured value before the first.
    pub fn base_pitch_rad(&self) -> f64 {
        self.base_pitch_rad
    }

    /// Decodes one step: [`push_frame`](Self::push_frame) for every frame of `batch` in
    /// order, then [`finish_step`](Self::finish_step). `stamp_ns` is the step's time on
    /// the run's clock (the batch header is not read), `seq` the sample's sequence number.
    pub fn decode(&mut self, batch: &CanFrameBatch, stamp_ns: u64, seq: u64) -> MachineState {
        for frame in batch.frames.as_slice() {
            self.push_frame(frame, stamp_ns);
        }
        self.finish_step(stamp_ns, seq)
    }

    /// Checks one frame received in the step stamped `stamp_ns` and keeps its values if
    /// they pass. Frames of one message later in a step replace earlier ones.
    pub fn push_frame(&mut self, frame: &CanFrame, stamp_ns: u64) {
        let (slot_index, counter, content) = match self.dbc.decode(frame) {
            Ok(decoded) => {
                let Some(slot_index) = self.slot_index(decoded.handle().index()) else {
                    return; // a message the decoder does not read (the actuator command)
                };
                let slot = &self.slots[slot_index];
                let mut values = [0.0; MAX_SLOT_SIGNALS];
                for (value, &index) in values.iter_mut().zip(&slot.signals[..slot.len]) {
                    // Indices were resolved in `new` for this DBC: never NaN in practice,
                    // and a NaN would fail the range check.
                    *value = decoded.value(index).unwrap_or(f64::NAN);
                }
                (slot_index, decoded.counter(), Content::Values(values))
            }
            Err(CanError::UnknownId { .. }) => {
                self.errors.unknown_id += 1;
                return;
            }
            Err(CanError::WrongLength { .. } | CanError::BadChecksum { .. }) => {
                match self.frame_slot(frame) {
                    Some(slot_index) => self.slots[slot_index].drop_corrupted(&mut self.errors),
                    None => self.errors.checksum += 1,
                }
                return;
            }
            Err(CanError::OutOfRange { .. }) => {
                // Length and checksum passed (decode checks them first): the counter is
                // genuine, so the counter check stays in step.
                let Some((_, message)) = self.dbc.find_id(frame.id, frame.extended) else {
                    return;
                };
                let outside = message
                    .signals()
                    .iter()
                    .filter(|s| {
                        let raw = s.raw(&frame.data);
                        raw < s.raw_min || raw > s.raw_max
                    })
                    .count() as u64; // <= 64
                // The counter is unsigned and at most 8 bits wide (checked at load).
                let counter = message.counter_signal().raw(&frame.data) as u8;
                match self.frame_slot(frame) {
                    Some(slot_index) => (slot_index, counter, Content::OutOfRange(outside)),
                    None => {
                        self.errors.out_of_range += outside;
                        return;
                    }
                }
            }
            // Encoding errors; `Dbc::decode` does not return them.
            Err(
                CanError::UnknownMessage(_)
                | CanError::UnknownSignal { .. }
                | CanError::MissingSignal { .. }
                | CanError::DuplicateSignal { .. }
                | CanError::ReservedSignal { .. }
                | CanError::InvalidWindow { .. },
            ) => return,
        };
        self.slots[slot_index].receive(counter, content, stamp_ns, &mut self.errors);
    }

    /// Ends the step stamped `stamp_ns`: validity of every message, joint angles and
    /// rates from the held IMU values, range checks, and the sample numbered `seq`.
    pub fn finish_step(&mut self, stamp_ns: u64, seq: u64) -> MachineState {
        let mut valid = [false; SLOT_COUNT];
        for (v, slot) in valid.iter_mut().zip(&self.slots) {
            *v = slot.is_valid(stamp_ns);
        }
        let value = |slot: usize, signal: usize| self.slots[slot].values[signal];

        let position = GNSS_POSITION;
        let attitude = GNSS_ATTITUDE;
        let gnss = GnssPose {
            east_m: value(position, 0),
            north_m: value(position, 1),
            up_m: value(GNSS_HEIGHT, 0),
            heading_rad: value(attitude, 0),
            pitch_rad: value(attitude, 1),
            roll_rad: value(attitude, 2),
            fix: excavator::gnss_fix(value(position, 2)),
        };
        let gnss_valid =
            valid[GNSS_POSITION..=GNSS_HEIGHT].iter().all(|&v| v) && gnss.fix != GnssFix::None;
        if gnss_valid {
            let tau_s = self.config.base_pitch_time_constant_s;
            self.base_pitch_rad = match self.pitch_stamp_ns {
                Some(last) if tau_s > 0.0 => {
                    let dt_s = stamp_ns.saturating_sub(last) as f64 * 1e-9;
                    let alpha = (dt_s / tau_s).min(1.0);
                    self.base_pitch_rad + alpha * (gnss.pitch_rad - self.base_pitch_rad)
                }
                _ => gnss.pitch_rad,
            };
            self.pitch_stamp_ns = Some(stamp_ns);
        }

        let links = [0, 1, 2].map(|k| value(IMU_BOOM + k, 0));
        let link_rates = [0, 1, 2].map(|k| value(IMU_BOOM + k, 1));
        let joint_angle_rad = excavator::joint_angles_from_link_pitch(links, self.base_pitch_rad);
        let joint_rate_rad_s = excavator::joint_rates_from_link_rates(link_rates, 0.0);
        let mut joints_valid = valid[IMU_BOOM..IMU_BOOM + 3].iter().all(|&v| v);
        if joints_valid {
            let limits = &self.config.limits;
            let margin = limits.joint_angle_margin_rad;
            for k in 0..3 {
                let (lo, hi) = (
                    limits.joint_angle_min_rad[k] - margin,
                    limits.joint_angle_max_rad[k] + margin,
                );
                let angle = joint_angle_rad[k];
                if !(lo..=hi).contains(&angle) {
                    self.errors.out_of_range += 1;
                    joints_valid = false;
                }
                let rate_max = limits.joint_rate_max_rad_s[k];
                if !(-rate_max..=rate_max).contains(&joint_rate_rad_s[k]) {
                    self.errors.out_of_range += 1;
                    joints_valid = false;
                }
            }
        }

        MachineState {
            header: Header {
                seq,
                stamp_ns,
                source: self.source,
            },
            joint_angle_rad,
            joint_rate_rad_s,
            swing_angle_rad: value(IMU_SWING, 0),
            swing_rate_rad_s: value(IMU_SWING, 1),
            head_pressure_pa: [0, 1, 2].map(|k| value(PRESSURE_BOOM + k, 0)),
            rod_pressure_pa: [0, 1, 2].map(|k| value(PRESSURE_BOOM + k, 1)),
            gnss,
            valid: Validity {
                joints: joints_valid,
                swing: valid[IMU_SWING],
                pressures: valid[PRESSURE_BOOM..PRESSURE_BOOM + 3].iter().all(|&v| v),
                gnss: gnss_valid,
            },
            can_errors: self.errors,
        }
    }

    /// Slot of the message at DBC index `index`, if the decoder reads it.
    fn slot_index(&self, index: usize) -> Option<usize> {
        self.slot_of.get(index).copied().flatten()
    }

    /// Slot of the message a frame's identifier names, if the decoder reads it.
    fn frame_slot(&self, frame: &CanFrame) -> Option<usize> {
        let (handle, _) = self.dbc.find_id(frame.id, frame.extended)?;
        self.slot_index(handle.index())
    }
}

fn config_error(key: String, value: impl ToString, detail: String) -> StateDecoderError {
    StateDecoderError::Config {
        key,
        value: value.to_string(),
        detail,
    }
}

fn check_limits(config: &StateDecoderConfig) -> Result<(), StateDecoderError> {
    let limits = &config.limits;
    for k in 0..3 {
        let (lo, hi) = (limits.joint_angle_min_rad[k], limits.joint_angle_max_rad[k]);
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(config_error(
                format!("limits.joint_angle_min_rad[{k}], limits.joint_angle_max_rad[{k}]"),
                format!("{lo}, {hi}"),
                "must be finite with min < max".to_string(),
            ));
        }
        let rate = limits.joint_rate_max_rad_s[k];
        if !(rate.is_finite() && rate > 0.0) {
            return Err(config_error(
                format!("limits.joint_rate_max_rad_s[{k}]"),
                rate,
                "must be finite and > 0".to_string(),
            ));
        }
    }
    let margin = limits.joint_angle_margin_rad;
    if !(margin.is_finite() && margin >= 0.0) {
        return Err(config_error(
            "limits.joint_angle_margin_rad".to_string(),
            margin,
            "must be finite and >= 0".to_string(),
        ));
    }
    let (lo, hi) = (limits.pressure_min_pa, limits.pressure_max_pa);
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(config_error(
            "limits.pressure_min_pa, limits.pressure_max_pa".to_string(),
            format!("{lo}, {hi}"),
            "must be finite with min < max".to_string(),
        ));
    }
    let tau = config.base_pitch_time_constant_s;
    if !(tau.is_finite() && (0.0..=600.0).contains(&tau)) {
        return Err(config_error(
            "base_pitch_time_constant_s".to_string(),
            tau,
            "must be in [0, 600] s".to_string(),
        ));
    }
    let pitch = config.base_pitch_before_gnss_rad;
    if !(-FRAC_PI_2 < pitch && pitch < FRAC_PI_2) {
        return Err(config_error(
            "base_pitch_before_gnss_rad".to_string(),
            pitch,
            "must be finite with |pitch| < π/2".to_string(),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::crc::frame_checksum;
    use crate::excavator::{link_pitch_from_joint_angles, link_rates_from_joint_rates};
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;
    /// Half a raw step of the angle signals, twice (two signals enter each joint angle).
    const ANGLE_TOLERANCE: f64 = 1e-4 + 1e-9;

    fn dbc() -> Dbc {
        Dbc::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/excavator.dbc"
        ))
        .expect("config/excavator.dbc loads")
    }

    fn decoder(dbc: &Dbc) -> StateDecoder {
        StateDecoder::new(dbc, StateDecoderConfig::default()).expect("decoder")
    }

    /// What the machine is doing.
    #[derive(Debug, Clone, Copy)]
    struct Truth {
        joint_angle_rad: [f64; 3],
        joint_rate_rad_s: [f64; 3],
        swing_angle_rad: f64,
        swing_rate_rad_s: f64,
        head_pressure_pa: [f64; 3],
        rod_pressure_pa: [f64; 3],
        gnss: GnssPose,
    }

    fn truth() -> Truth {
        Truth {
            // A deep dig: the bucket's inclination wraps past -π.
            joint_angle_rad: [0.35, -1.9, -1.7],
            joint_rate_rad_s: [0.12, -0.4, 0.8],
            swing_angle_rad: -0.3,
            swing_rate_rad_s: 0.05,
            head_pressure_pa: [12.0e6, 4.5e6, 21.0e6],
            rod_pressure_pa: [3.0e6, 15.0e6, 2.5e6],
            gnss: GnssPose {
                east_m: 1234.56,
                north_m: -789.01,
                up_m: 42.3,
                heading_rad: 5.9,
                pitch_rad: 0.02,
                roll_rad: -0.01,
                fix: GnssFix::Fixed,
            },
        }
    }

    /// The sensors' side, built with the DBC encoder: one rolling counter per message.
    struct Bus {
        dbc: Dbc,
        counters: [u8; SLOT_COUNT],
    }

    impl Bus {
        fn new(dbc: &Dbc) -> Bus {
            Bus {
                dbc: dbc.clone(),
                counters: [0; SLOT_COUNT],
            }
        }

        /// The next frame of slot `slot`'s message.
        fn frame(&mut self, slot: usize, values: &[(&str, f64)]) -> CanFrame {
            let frame = self
                .dbc
                .encode(SLOTS[slot].0, values, self.counters[slot])
                .expect("encodes");
            self.counters[slot] = self.counters[slot].wrapping_add(1);
            frame
        }

        /// Every frame of slot `slot` for `truth`.
        fn message(&mut self, slot: usize, t: &Truth) -> CanFrame {
            let links = link_pitch_from_joint_angles(t.joint_angle_rad, t.gnss.pitch_rad);
            let link_rates = link_rates_from_joint_rates(t.joint_rate_rad_s, 0.0);
            use signal::*;
            match slot {
                0..=2 => self.frame(slot, &[(ANGLE, links[slot]), (RATE, link_rates[slot])]),
                IMU_SWING => self.frame(
                    slot,
                    &[(ANGLE, t.swing_angle_rad), (RATE, t.swing_rate_rad_s)],
                ),
                4..=6 => {
                    let k = slot - PRESSURE_BOOM;
                    self.frame(
                        slot,
                        &[
                            (HEAD_PRESSURE, t.head_pressure_pa[k]),
                            (ROD_PRESSURE, t.rod_pressure_pa[k]),
                        ],
                    )
                }
                GNSS_POSITION => self.frame(
                    slot,
                    &[
                        (EAST, t.gnss.east_m),
                        (NORTH, t.gnss.north_m),
                        (FIX_TYPE, excavator::fix_type(t.gnss.fix)),
                    ],
                ),
                GNSS_ATTITUDE => self.frame(
                    slot,
                    &[
                        (HEADING, t.gnss.heading_rad),
                        (PITCH, t.gnss.pitch_rad),
                        (ROLL, t.gnss.roll_rad),
                    ],
                ),
                _ => self.frame(slot, &[(UP, t.gnss.up_m)]),
            }
        }

        /// One step's batch: the seven 1 kHz messages, plus GNSS if `gnss`, except the
        /// slots in `skip` (whose counters still advance: the frames are lost).
        fn step(&mut self, t: &Truth, gnss: bool, skip: &[usize]) -> CanFrameBatch {
            let mut batch = CanFrameBatch::default();
            let last = if gnss { SLOT_COUNT } else { GNSS_POSITION };
            for slot in 0..last {
                let frame = self.message(slot, t);
                if !skip.contains(&slot) {
                    batch.frames.push(frame).expect("fits");
                }
            }
            batch
        }
    }

    /// `frame` with signal `name` set to raw bits `raw` and the checksum made right again.
    fn with_raw(dbc: &Dbc, mut frame: CanFrame, name: &str, raw: i128) -> CanFrame {
        let (_, message) = dbc.find_id(frame.id, frame.extended).expect("known id");
        let signal = message.signal(name).expect("signal");
        signal.put_raw(&mut frame.data, raw);
        let byte = message.checksum_byte();
        frame.data[byte] = frame_checksum(frame.id, &frame.data, usize::from(frame.len), byte);
        frame
    }

    fn near(a: f64, b: f64, tolerance: f64) -> bool {
        (a - b).abs() <= tolerance
    }

    #[test]
    fn round_trip_within_dbc_resolution() {
        let dbc = dbc();
        let mut decoder = decoder(&dbc);
        let mut bus = Bus::new(&dbc);
        let t = truth();
        for step in 0..40 {
            let batch = bus.step(&t, step % 10 == 0, &[]);
            let state = decoder.decode(&batch, step * MS, step);
            assert_eq!(state.valid, Validity::ALL, "step {step}");
            assert_eq!(state.can_errors, CanErrorCounts::default());
            assert_eq!((state.header.seq, state.header.stamp_ns), (step, step * MS));
            assert_eq!(state.header.source.as_str(), STATE_SOURCE);
            for k in 0..3 {
                // Boom: IMU and GNSS pitch; arm and bucket: two IMUs.
                let angle = state.joint_angle_rad[k];
                assert!(
                    near(angle, t.joint_angle_rad[k], ANGLE_TOLERANCE),
                    "{k}: {angle}"
                );
                // A joint rate is a difference of two link rates.
                let rate = state.joint_rate_rad_s[k];
                assert!(
                    near(rate, t.joint_rate_rad_s[k], 1e-4 + 1e-9),
                    "{k}: {rate}"
                );
                assert!(near(
                    state.head_pressure_pa[k],
                    t.head_pressure_pa[k],
                    500.0
                ));
                assert!(near(state.rod_pressure_pa[k], t.rod_pressure_pa[k], 500.0));
            }
            assert!(near(
                state.swing_angle_rad,
                t.swing_angle_rad,
                0.5e-4 + 1e-9
            ));
            assert!(near(
                state.swing_rate_rad_s,
                t.swing_rate_rad_s,
                0.5e-4 + 1e-9
            ));
            let g = state.gnss;
            assert!(near(g.east_m, t.gnss.east_m, 0.005 + 1e-9));
            assert!(near(g.north_m, t.gnss.north_m, 0.005 + 1e-9));
            assert!(near(g.up_m, t.gnss.up_m, 0.005 + 1e-9));
            assert!(near(g.heading_rad, t.gnss.heading_rad, 0.5e-4 + 1e-9));
            assert!(near(g.roll_rad, t.gnss.roll_rad, 0.5e-4 + 1e-9));
            assert_eq!(g.fix, GnssFix::Fixed);
        }
        assert_eq!(decoder.repeated_frames(), 0);
    }

    #[test]
    fn gnss_pitch_is_applied_and_held() {
        let dbc = dbc();
        let mut decoder = decoder(&dbc);
        let mut bus = Bus::new(&dbc);
        let mut t = truth();
        t.gnss.pitch_rad = 0.1;
        // Before any GNSS: a level machine is assumed, the boom reads θ1 + pitch.
        let state = decoder.decode(&bus.step(&t, false, &[]), 0, 0);
        assert!(state.valid.joints && !state.valid.gnss);
        assert!(near(state.joint_angle_rad[0], 0.45, ANGLE_TOLERANCE));
        // Arm and bucket are relative to the previous link: pitch cancels.
        assert!(near(state.joint_angle_rad[1], -1.9, ANGLE_TOLERANCE));
        // The first GNSS step corrects the boom in the same step.
        let state = decoder.decode(&bus.step(&t, true, &[]), MS, 1);
        assert!(state.valid.gnss);
        assert!(near(state.joint_angle_rad[0], 0.35, ANGLE_TOLERANCE));
        assert!(near(decoder.base_pitch_rad(), 0.1, 0.5e-4 + 1e-9));
        // GNSS goes silent: stale after 250 ms, its last pitch is still used.
        let mut last = state;
        for step in 2..300 {
            last = decoder.decode(&bus.step(&t, false, &[]), step * MS, step);
            assert_eq!(last.valid.gnss, step * MS <= MS + 250 * MS, "step {step}");
        }
        assert!(last.valid.joints);
        assert!(near(last.joint_angle_rad[0], 0.35, ANGLE_TOLERANCE));

        // The configured pitch before the first fix.
        let config = StateDecoderConfig {
            base_pitch_before_gnss_rad: 0.1,
            ..StateDecoderConfig::default()
        };
        let mut decoder = StateDecoder::new(&dbc, config).expect("decoder");
        let state = decoder.decode(&Bus::new(&dbc).step(&t, false, &[]), 0, 0);
        assert!(near(state.joint_angle_rad[0], 0.35, ANGLE_TOLERANCE));
    }

    #[test]
    fn corrupted_checksum_is_dropped_counted_and_too_many_invalidate() {
        let dbc = dbc();
        let mut decoder = decoder(&dbc);
        let mut bus = Bus::new(&dbc);
        let t = truth();
        let before = decoder.decode(&bus.step(&t, true, &[]), 0, 0);
        // Boom IMU corrupted on every odd step (one data bit flipped): each is dropped,
        // the held value stays fresh (1 ms old), the window fills.
        let mut moved = t;
        moved.joint_angle_rad[0] = 0.5;
        for step in 1..=200u64 {
            let mut batch = bus.step(&moved, false, &[]);
            let bad = step % 2 == 1 && step <= 11;
            if bad {
                batch.frames.as_mut_slice()[IMU_BOOM].data[0] ^= 0x01;
            }
            let state = decoder.decode(&batch, step * MS, step);
            let errors = step.min(11).div_ceil(2);
            assert_eq!(state.can_errors.checksum, errors, "step {step}");
            if step == 1 {
                // Dropped: the boom still reads the previous frame (the arm, relative to
                // the boom link, then mixes old and new inclinations).
                assert_eq!(state.joint_angle_rad[0], before.joint_angle_rad[0]);
                assert!(state.valid.joints);
            }
            // Bad frames are boom frames 1, 3, …, 11: the sixth (step 11) is one more
            // than the 5 of 100 tolerated; frame 101 pushes frame 1 out of the window.
            let expected = !(11..=100).contains(&step);
            assert_eq!(state.valid.joints, expected, "step {step}");
            assert!(state.valid.pressures && state.valid.swing);
        }
        assert_eq!(decoder.can_errors().counter, 0);

        // A frame of the wrong length is a checksum-class error too.
        let mut frame = bus.message(IMU_SWING, &t);
        frame.len = 7;
        decoder.push_frame(&frame, 201 * MS);
        assert_eq!(decoder.can_errors().checksum, 7);
    }

    #[test]
    fn counter_skip_is_counted_and_too_many_invalidate() {
        let dbc = dbc();
        let mut decoder = decoder(&dbc);
        let mut bus = Bus::new(&dbc);
        let t = truth();
        decoder.decode(&bus.step(&t, true, &[]), 0, 0);
        for step in 1..=20u64 {
            // The arm IMU's counter jumps by 2 on odd steps (a frame lost in between,
            // too short to go stale).
            if step % 2 == 1 {
                bus.counters[1] = bus.counters[1].wrapping_add(1);
            }
            let state = decoder.decode(&bus.step(&t, false, &[]), step * MS, step);
            let skips = step.div_ceil(2);
            assert_eq!(state.can_errors.counter, skips, "step {step}");
            assert_eq!(state.valid.joints, skips <= 5, "step {step}");
            assert_eq!(state.can_errors.checksum, 0);
        }
    }

    #[test]
    fn repeated_counter_keeps_the_last_value_and_a_frozen_sender_goes_stale() {
        let dbc = dbc();
        let mut decoder = decoder(&dbc);
        let mut bus = Bus::new(&dbc);
        let t = truth();
        let mut batch = bus.step(&t, true, &[]);
        // A second boom frame with the same counter and another value: not used.
        bus.counters[IMU_BOOM] = 0;
        let mut other = t;
        other.joint_angle_rad[0] = 0.6;
        let repeat = bus.message(IMU_BOOM, &other);
        batch.frames.push(repeat).expect("fits");
        let state = decoder.decode(&batch, 0, 0);
        assert!(near(state.joint_angle_rad[0], 0.35, ANGLE_TOLERANCE));
        assert_eq!(decoder.repeated_frames(), 1);
        assert_eq!(state.can_errors.counter, 0, "repeats are not counter skips");
        assert!(state.valid.joints);
        // A frozen sender repeats one frame: never used, so stale after 3 ms.
        for step in 1..=4u64 {
            let mut batch = bus.step(&t, false, &[IMU_BOOM]);
            batch.frames.push(repeat).expect("fits");
            let state = decoder.decode(&batch, step * MS, step);
            assert_eq!(state.valid.joints, step <= 3, "step {step}");
        }
    }

    #[test]
    fn unknown_ids_are_counted_not_fatal() {
        let dbc = dbc();
        let mut decoder = decoder(&dbc);
        let mut bus = Bus::new(&dbc);
        let mut batch = bus.step(&truth(), true, &[]);
        let stranger = CanFrame {
            id: 0x123,
            extended: false,
            len: 8,
            data: [0; 8],
        };
        // The boom IMU's id as a standard-format frame is not the boom IMU.
        let boom = batch.frames.as_slice()[IMU_BOOM];
        let standard = CanFrame {
            extended: false,
            id: boom.id & 0x7FF,
            ..boom
        };
        for frame in [stranger, standard] {
            batch.frames.push(frame).expect("fits");
        }
        let state = decoder.decode(&batch, 0, 0);
        assert_eq!(state.can_errors.unknown_id, 2);
        assert_eq!(state.valid, Validity::ALL);
        // The actuator command is known, checked and ignored.
        let command = dbc
            .encode(
                excavator::ACTUATOR_COMMAND,
                &[
                    (signal::BOOM_ANGLE_REF, 0.1),
                    (signal::ARM_ANGLE_REF, -1.0),
                    (signal::BUCKET_ANGLE_REF, -1.0),
                    (signal::ENABLE, excavator::ENABLE_FOLLOW),
                ],
                0,
            )
            .expect("encodes");
        decoder.push_frame(&command, MS);
        assert_eq!(decoder.can_errors(), state.can_errors);
    }

    #[test]
    fn missing_imu_frame_beyond_max_age_invalidates_joints() {
        let dbc = dbc();
        let mut decoder = decoder(&dbc);
        let mut bus = Bus::new(&dbc);
        let t = truth();
        let mut held = MachineState::default();
        for step in 0..5u64 {
            held = decoder.decode(&bus.step(&t, step == 0, &[]), step * MS, step);
        }
        assert!(held.valid.joints);
        // The bucket IMU falls silent; its frames are lost (its counter runs on).
        let mut moved = t;
        moved.joint_angle_rad[2] = -1.0;
        for step in 5..9u64 {
            let state = decoder.decode(&bus.step(&moved, false, &[2]), step * MS, step);
            // Held for 1, 2, 3 ms; invalid at 4 ms.
            assert_eq!(state.valid.joints, step < 8, "step {step}");
            assert_eq!(state.joint_angle_rad[2], held.joint_angle_rad[2]);
            assert!(state.valid.pressures && state.valid.swing);
        }
        // Back: the frame after the gap is a counter skip (within the window), valid.
        let state = decoder.decode(&bus.step(&moved, false, &[]), 9 * MS, 9);
        assert!(state.valid.joints);
        assert!(near(state.joint_angle_rad[2], -1.0, ANGLE_TOLERANCE));
        assert_eq!(state.can_errors.counter, 1);
    }

    #[test]
    fn not_available_raw_values_are_out_of_range_and_invalid() {
        let dbc = dbc();
        let mut decoder = decoder(&dbc);
        let mut bus = Bus::new(&dbc);
        let t = truth();
        decoder.decode(&bus.step(&t, true, &[]), 0, 0);
        let mut batch = bus.step(&t, false, &[]);
        let frames = batch.frames.as_mut_slice();
        // 0x7FFF in the arm IMU's signed 16-bit angle (3.2767 rad > 3.1416), 0xFFFF
        // ("not available") in the bucket cylinder's head pressure (65.5 MPa > 50).
        frames[1] = with_raw(&dbc, frames[1], signal::ANGLE, 0x7FFF);
        frames[6] = with_raw(&dbc, frames[6], signal::HEAD_PRESSURE, 0xFFFF);
        let state = decoder.decode(&batch, MS, 1);
        assert_eq!(state.can_errors.out_of_range, 2);
        assert!(!state.valid.joints && !state.valid.pressures);
        assert!(state.valid.swing && state.valid.gnss);
        assert!(
            near(state.joint_angle_rad[1], -1.9, ANGLE_TOLERANCE),
            "held"
        );
        // The next good frames make them valid again; the counters stayed in step.
        let state = decoder.decode(&bus.step(&t, false, &[]), 2 * MS, 2);
        assert_eq!(state.valid, Validity::ALL);
        assert_eq!(state.can_errors.counter, 0);
        assert_eq!(state.can_errors.out_of_range, 2);
    }

    #[test]
    fn values_outside_the_configured_limits_are_flagged() {
        let dbc = dbc();
        let config = StateDecoderConfig {
            limits: RangeLimits {
                pressure_max_pa: 40.0e6,
                ..RangeLimits::default()
            },
            ..StateDecoderConfig::default()
        };
        let mut decoder = StateDecoder::new(&dbc, config).expect("decoder");
        let mut bus = Bus::new(&dbc);
        let mut t = truth();
        // Arm stretched past its limit (-0.55 + 0.1 margin), boom pressure above 40 MPa.
        t.joint_angle_rad[1] = -0.3;
        t.head_pressure_pa[0] = 45.0e6;
        let state = decoder.decode(&bus.step(&t, true, &[]), 0, 0);
        assert_eq!(state.can_errors.out_of_range, 2);
        assert!(!state.valid.joints && !state.valid.pressures);
        // The joint value is still reported; the pressure frame was not used.
        assert!(near(state.joint_angle_rad[1], -0.3, ANGLE_TOLERANCE));
        assert_eq!(state.head_pressure_pa[0], 0.0);
        // A joint rate beyond 3.2 rad/s: boom link +2.5, arm link -1.5.
        let mut t = truth();
        t.joint_rate_rad_s = [2.5, -4.0, 0.0];
        let state = decoder.decode(&bus.step(&t, false, &[]), MS, 1);
        assert!(!state.valid.joints && state.valid.pressures);
        assert_eq!(state.can_errors.out_of_range, 3);
    }

    #[test]
    fn dbc_without_a_needed_message_is_refused() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/excavator.dbc"
        ))
        .expect("read DBC");
        let renamed = text.replace("BO_ 2365526147 ImuSwing:", "BO_ 2365526147 ImuSwung:");
        let dbc = Dbc::parse(&renamed, "renamed.dbc").expect("parses");
        let error = StateDecoder::new(&dbc, StateDecoderConfig::default())
            .expect_err("ImuSwing is missing")
            .to_string();
        assert!(
            error.contains("ImuSwing") && error.contains("renamed.dbc"),
            "{error}"
        );
    }

    #[test]
    fn config_parses_with_defaults_and_refuses_bad_values() {
        let parsed: StateDecoderConfig = toml::from_str("").expect("empty is the default");
        assert_eq!(parsed, StateDecoderConfig::default());
        let parsed: StateDecoderConfig =
            toml::from_str("[limits]\njoint_angle_margin_rad = 0.2\n").expect("parses");
        assert_eq!(parsed.limits.joint_angle_margin_rad, 0.2);
        assert_eq!(parsed.limits.pressure_max_pa, 50.0e6);
        assert_eq!(parsed.gnss, MessageClassConfig::GNSS);
        assert!(toml::from_str::<StateDecoderConfig>("stale_ns = 5").is_err());
        // A class table is all or nothing.
        assert!(toml::from_str::<StateDecoderConfig>("[gnss]\nmax_age_ns = 300000000").is_err());
        let full = "[gnss]\nmax_age_ns = 300000000\n\
                    counter_window = { frames = 10, max_errors = 1 }\n\
                    checksum_window = { frames = 10, max_errors = 1 }\n";
        let parsed: StateDecoderConfig = toml::from_str(full).expect("parses");
        assert_eq!(parsed.gnss.counter_window.frames, 10);

        let dbc = dbc();
        let refused = |config: StateDecoderConfig| match StateDecoder::new(&dbc, config) {
            Err(StateDecoderError::Config { key, .. }) => key,
            other => panic!("expected a config error, got {other:?}"),
        };
        let mut config = StateDecoderConfig::default();
        config.imu.counter_window.max_errors = 100;
        assert_eq!(refused(config), "imu.counter_window");
        let mut config = StateDecoderConfig::default();
        // GNSS is sent every 100 ms (GenMsgCycleTime): 50 ms would always be stale.
        config.gnss.max_age_ns = 50 * MS;
        assert_eq!(refused(config), "gnss.max_age_ns");
        let mut config = StateDecoderConfig::default();
        config.limits.joint_angle_min_rad[2] = f64::NAN;
        assert!(refused(config).contains("joint_angle_min_rad[2]"));
        let config = StateDecoderConfig {
            base_pitch_before_gnss_rad: 2.0,
            ..StateDecoderConfig::default()
        };
        assert_eq!(refused(config), "base_pitch_before_gnss_rad");
    }

    fn any_frame(ids: Vec<(u32, bool)>) -> impl Strategy<Value = CanFrame> {
        (
            prop::sample::select(ids),
            any::<u32>(),
            any::<bool>(),
            0u8..=10,
            any::<[u8; 8]>(),
        )
            .prop_map(|((id, extended), random_id, known, len, data)| CanFrame {
                id: if known { id } else { random_id },
                extended,
                len: if known { 8 } else { len },
                data,
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Garbage never panics, counts only grow, and what is flagged valid lies inside
        /// the limits.
        #[test]
        fn any_frames_never_panic(
            steps in prop::collection::vec(
                (
                    prop::collection::vec(
                        any_frame(dbc().messages().iter().map(|m| (m.id(), m.is_extended())).collect()),
                        0..=CAN_BATCH_CAPACITY_FOR_TESTS,
                    ),
                    0u64..5_000_000,
                ),
                1..30,
            ),
        ) {
            let dbc = dbc();
            let mut decoder = decoder(&dbc);
            let limits = RangeLimits::default();
            let (mut stamp, mut previous) = (0u64, CanErrorCounts::default());
            for (seq, (frames, dt)) in steps.into_iter().enumerate() {
                stamp += dt;
                let mut batch = CanFrameBatch::default();
                for frame in frames {
                    batch.frames.push(frame).expect("fits");
                }
                let state = decoder.decode(&batch, stamp, seq as u64);
                let e = state.can_errors;
                prop_assert!(e.checksum >= previous.checksum && e.counter >= previous.counter);
                prop_assert!(e.unknown_id >= previous.unknown_id);
                prop_assert!(e.out_of_range >= previous.out_of_range);
                previous = e;
                if state.valid.joints {
                    for k in 0..3 {
                        let a = state.joint_angle_rad[k];
                        prop_assert!(a >= limits.joint_angle_min_rad[k] - limits.joint_angle_margin_rad);
                        prop_assert!(a <= limits.joint_angle_max_rad[k] + limits.joint_angle_margin_rad);
                    }
                }
                if state.valid.pressures {
                    for p in state.head_pressure_pa.iter().chain(&state.rod_pressure_pa) {
                        prop_assert!((0.0..=50.0e6).contains(p));
                    }
                }
            }
        }
    }

    const CAN_BATCH_CAPACITY_FOR_TESTS: usize = exc_messages::CAN_BATCH_CAPACITY;
}
