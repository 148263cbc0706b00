//! The machine's bus sensors as the simulator sends them (DESIGN §1, §8 "Sensors"): link
//! IMUs (boom, arm, bucket: inclination and rate; swing: angle and rate), cylinder pressure
//! transducers (head and rod side of boom, arm and bucket cylinders) and the RTK-GNSS
//! receiver (cabin pose), encoded as CAN frames with `config/excavator.dbc` through
//! [`exc_can::Dbc`], rolling counters and checksums included. The sensor driver decodes
//! exactly these frames, so the simulated machine and a real one look the same to it.
//!
//! What is modelled:
//!
//! * IMU `Angle` is the link's *inclination from the horizontal* (what an inclinometer
//!   measures), not the joint angle of DESIGN §3: boom = θ1 + base pitch, arm = boom + θ2,
//!   bucket = arm + θ3 ([`exc_can::excavator::link_pitch_from_joint_angles`]). Each link
//!   IMU has a constant mounting bias of magnitude `imu_angle_bias_rad` with a sign drawn
//!   from the seed, plus white Gaussian noise `imu_angle_noise_rad`. The gyro `Rate` gets
//!   white noise `imu_rate_noise_rad_s`, no bias. The swing unit (a gyro fused with the
//!   swing encoder, as the DBC says) gets the same noise, no bias.
//! * Pressures get white Gaussian noise `pressure_noise_pa` (gauge pressure, Pa).
//! * GNSS east/north/up get white noise `gnss_noise_m`; heading, pitch and roll get
//!   √2 · `gnss_noise_m` / [`GNSS_ANTENNA_BASELINE_M`] (the angle error of a dual-antenna
//!   baseline whose two ends each err by `gnss_noise_m`; estimate). The fix is sent as is.
//! * Every value is wrapped (angles, heading) or clamped into its signal's `[min|max]` of
//!   the DBC before encoding, as a real sensor saturates: a pressure is never negative on
//!   the wire, a rate beyond ±3.2 rad/s reads ±3.2. A NaN is not clamped: it is an error,
//!   because the plant behind it has failed.
//!
//! Not modelled (estimates would be guesses): bias drift, latency, quantisation beyond
//! the DBC's, lost or corrupted frames (fault injection adds those on the bus).
//!
//! Timing: one call of [`SensorModel::frames`] per 1 ms plant step gives one frame of
//! each IMU and pressure message (1 kHz, `GenMsgCycleTime` 1) and, on every
//! [`GNSS_PERIOD_STEPS`]-th step (step 0 included), the three GNSS frames with one shared
//! counter value (10 Hz). Same seed, same inputs: same frames.
//!
//! ```
//! use exc_can::Dbc;
//! use exc_plant::scenario::Scenario;
//! use exc_plant::sensors::{SensorInput, SensorModel};
//!
//! let dbc = Dbc::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/excavator.dbc"))?;
//! let mut sensors = SensorModel::new(&dbc, &Scenario::default().sensors, 7)?;
//! let input = SensorInput { joint_angle_rad: [0.4, -1.6, -1.2], ..SensorInput::default() };
//! let batch = sensors.frames(0, &input)?;
//! assert_eq!(batch.frames.len(), 10); // 4 IMUs + 3 pressures + 3 GNSS at step 0
//! assert_eq!(sensors.frames(1, &input)?.frames.len(), 7);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::f64::consts::{SQRT_2, TAU};

use exc_can::excavator::{self, signal};
use exc_can::{CanError, Dbc, DbcError, FrameEncoder, MessageHandle, SignalKey};
use exc_messages::{CAN_BATCH_CAPACITY, CanFrame, CanFrameBatch, GnssPose};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::scenario::SensorSpec;

/// The plant step the sensor model is called at, ms (the 1 kHz of DESIGN §8).
pub const STEP_MS: u32 = 1;
/// GNSS frames go out on every this many steps: 100 × 1 ms = the 100 ms `GenMsgCycleTime`
/// of the GNSS messages in `config/excavator.dbc` (checked at construction).
pub const GNSS_PERIOD_STEPS: u64 = 100;
/// Distance between the two GNSS antennas on the cabin roof, m, for the attitude noise
/// (estimate: a 35–40 t excavator's counterweight-to-cab roof gives ≈ 2 m).
pub const GNSS_ANTENNA_BASELINE_M: f64 = 2.0;
/// Most frames one step produces: 4 IMUs + 3 pressure messages + 3 GNSS messages.
pub const MAX_FRAMES_PER_STEP: usize = 10;

const _: () = assert!(MAX_FRAMES_PER_STEP <= CAN_BATCH_CAPACITY);

/// The true machine quantities the sensors measure in one step (no plant types, so the
/// sensor model does not depend on the world's internals).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SensorInput {
    /// Joint angles θ `[boom, arm, bucket]` of DESIGN §3, rad.
    pub joint_angle_rad: [f64; 3],
    /// Joint rates θ̇ `[boom, arm, bucket]`, rad/s.
    pub joint_rate_rad_s: [f64; 3],
    /// Swing angle of the upper structure over the undercarriage, counter-clockwise, rad.
    pub swing_angle_rad: f64,
    /// Swing rate, rad/s.
    pub swing_rate_rad_s: f64,
    /// Pitch rate of the upper structure (nose up positive; 0 while the base stands),
    /// rad/s; it adds to every link IMU's rate.
    pub base_pitch_rate_rad_s: f64,
    /// Head (cap) side cylinder pressures `[boom, arm, bucket]`, gauge, Pa.
    pub head_pressure_pa: [f64; 3],
    /// Rod side cylinder pressures `[boom, arm, bucket]`, gauge, Pa.
    pub rod_pressure_pa: [f64; 3],
    /// True cabin pose. Its `pitch_rad` is also the base pitch the link IMUs see.
    pub gnss: GnssPose,
}

/// Why the sensor model cannot be built or cannot encode a step.
#[derive(Debug, thiserror::Error)]
pub enum SensorError {
    /// The DBC lacks a message or signal the model sends.
    #[error("sensor model: {0}")]
    Dbc(#[from] DbcError),
    /// A DBC message's send period does not match the simulator's schedule.
    #[error(
        "{source_name}: {message} has GenMsgCycleTime {cycle_time_ms} ms; the simulator sends it every {expected_ms} ms"
    )]
    CycleTime {
        /// The DBC file.
        source_name: String,
        /// The message.
        message: &'static str,
        /// Its cycle time in the DBC, ms.
        cycle_time_ms: u32,
        /// The period the simulator uses, ms.
        expected_ms: u64,
    },
    /// A noise parameter is not a finite, non-negative number.
    #[error("sensors.{key} = {value}: must be finite and >= 0")]
    Spec {
        /// The `SensorSpec` field.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// A value could not be encoded (only a NaN gets this far: everything else is clamped).
    #[error("step {step}: cannot encode {message}: {source}")]
    Encode {
        /// The plant step.
        step: u64,
        /// The message.
        message: &'static str,
        /// The codec's reason.
        #[source]
        source: CanError,
    },
    /// More frames than a [`CanFrameBatch`] holds (cannot happen with the excavator DBC:
    /// at most [`MAX_FRAMES_PER_STEP`] ≤ [`CAN_BATCH_CAPACITY`]).
    #[error("step {step}: more than {CAN_BATCH_CAPACITY} frames")]
    BatchFull {
        /// The plant step.
        step: u64,
    },
}

/// `[min, max]` of one DBC signal.
#[derive(Debug, Clone, Copy)]
struct Bounds {
    min_value: f64,
    max_value: f64,
}

impl Bounds {
    fn of(dbc: &Dbc, message: &str, signal: &str) -> Result<Self, SensorError> {
        let s = dbc
            .message(message)
            .and_then(|m| m.signal(signal))
            .ok_or_else(|| DbcError::Invalid {
                source_name: dbc.source_name().to_string(),
                message: message.to_string(),
                detail: format!("has no signal {signal}"),
            })?;
        Ok(Self {
            min_value: s.min(),
            max_value: s.max(),
        })
    }

    /// The value saturated into the range. `Dbc` guarantees finite bounds with
    /// min ≤ max, so `clamp` cannot panic; a NaN stays NaN and fails the encode.
    fn clamp(self, value: f64) -> f64 {
        value.clamp(self.min_value, self.max_value)
    }
}

/// A message with two data signals (an IMU or a pressure pair) and its rolling counter.
#[derive(Debug, Clone)]
struct PairMessage {
    name: &'static str,
    encoder: FrameEncoder<2>,
    bounds: [Bounds; 2],
    counter: u8,
}

impl PairMessage {
    fn new(dbc: &Dbc, name: &'static str, signals: [&'static str; 2]) -> Result<Self, SensorError> {
        let handle = dbc.handle(name).map_err(|e| unknown(dbc, name, e))?;
        let signal = |s: &str| {
            dbc.signal_handle(handle, s)
                .map_err(|e| unknown(dbc, name, e))
        };
        let keys = [signal(signals[0])?, signal(signals[1])?];
        Ok(Self {
            name,
            encoder: FrameEncoder::new(dbc, handle, keys).map_err(|e| unknown(dbc, name, e))?,
            bounds: [
                Bounds::of(dbc, name, signals[0])?,
                Bounds::of(dbc, name, signals[1])?,
            ],
            counter: 0,
        })
    }

    /// Encodes `values` (clamped) with the next counter value and appends the frame.
    fn send(
        &mut self,
        step: u64,
        values: [f64; 2],
        batch: &mut CanFrameBatch,
    ) -> Result<(), SensorError> {
        let clamped = [
            self.bounds[0].clamp(values[0]),
            self.bounds[1].clamp(values[1]),
        ];
        let frame = self
            .encoder
            .encode(clamped, self.counter)
            .map_err(|source| SensorError::Encode {
                step,
                message: self.name,
                source,
            })?;
        self.counter = self.counter.wrapping_add(1);
        push(batch, step, frame)
    }
}

/// Handles and ranges of the three GNSS messages, which share one counter.
#[derive(Debug, Clone, Copy)]
struct Gnss {
    position: MessageHandle,
    attitude: MessageHandle,
    height: MessageHandle,
    east: Bounds,
    north: Bounds,
    fix: Bounds,
    heading: Bounds,
    pitch: Bounds,
    roll: Bounds,
    up: Bounds,
    counter: u8,
}

impl Gnss {
    fn new(dbc: &Dbc) -> Result<Self, SensorError> {
        use excavator::{GNSS_ATTITUDE, GNSS_HEIGHT, GNSS_POSITION};
        let handle = |name| dbc.handle(name).map_err(|e| unknown(dbc, name, e));
        Ok(Self {
            position: handle(GNSS_POSITION)?,
            attitude: handle(GNSS_ATTITUDE)?,
            height: handle(GNSS_HEIGHT)?,
            east: Bounds::of(dbc, GNSS_POSITION, signal::EAST)?,
            north: Bounds::of(dbc, GNSS_POSITION, signal::NORTH)?,
            fix: Bounds::of(dbc, GNSS_POSITION, signal::FIX_TYPE)?,
            heading: Bounds::of(dbc, GNSS_ATTITUDE, signal::HEADING)?,
            pitch: Bounds::of(dbc, GNSS_ATTITUDE, signal::PITCH)?,
            roll: Bounds::of(dbc, GNSS_ATTITUDE, signal::ROLL)?,
            up: Bounds::of(dbc, GNSS_HEIGHT, signal::UP)?,
            counter: 0,
        })
    }
}

/// The noise distributions of a [`SensorSpec`].
#[derive(Debug, Clone, Copy)]
struct Noise {
    imu_angle: Normal<f64>,
    imu_rate: Normal<f64>,
    pressure: Normal<f64>,
    gnss_position: Normal<f64>,
    gnss_attitude: Normal<f64>,
}

impl Noise {
    fn new(spec: &SensorSpec) -> Result<Self, SensorError> {
        let normal = |key: &'static str, sigma: f64| {
            if !(sigma.is_finite() && sigma >= 0.0) {
                return Err(SensorError::Spec { key, value: sigma });
            }
            Normal::new(0.0, sigma).map_err(|_| SensorError::Spec { key, value: sigma })
        };
        Ok(Self {
            imu_angle: normal("imu_angle_noise_rad", spec.imu_angle_noise_rad)?,
            imu_rate: normal("imu_rate_noise_rad_s", spec.imu_rate_noise_rad_s)?,
            pressure: normal("pressure_noise_pa", spec.pressure_noise_pa)?,
            gnss_position: normal("gnss_noise_m", spec.gnss_noise_m)?,
            gnss_attitude: normal(
                "gnss_noise_m",
                SQRT_2 * spec.gnss_noise_m / GNSS_ANTENNA_BASELINE_M,
            )?,
        })
    }
}

/// The bus sensors of the simulated machine: turns the true state of each step into the
/// CAN frames of `config/excavator.dbc`. See the module doc for what is modelled.
#[derive(Debug, Clone)]
pub struct SensorModel {
    dbc: Dbc,
    /// `[boom, arm, bucket, swing]`.
    imus: [PairMessage; 4],
    /// `[boom, arm, bucket]`.
    pressures: [PairMessage; 3],
    gnss: Gnss,
    noise: Noise,
    /// Constant inclination bias of the link IMUs `[boom, arm, bucket]`, rad.
    imu_angle_bias_rad: [f64; 3],
    rng: ChaCha8Rng,
}

impl SensorModel {
    /// A sensor model sending on `dbc` (checked against the excavator bus contract and
    /// its cycle times), with the noise of `spec` and every random draw (biases, noise)
    /// from `seed` (ChaCha8).
    pub fn new(dbc: &Dbc, spec: &SensorSpec, seed: u64) -> Result<Self, SensorError> {
        excavator::check_contract(dbc)?;
        check_cycle_times(dbc)?;
        let noise = Noise::new(spec)?;
        let bias = spec.imu_angle_bias_rad;
        if !(bias.is_finite() && bias >= 0.0) {
            return Err(SensorError::Spec {
                key: "imu_angle_bias_rad",
                value: bias,
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut imu_angle_bias_rad = [0.0; 3];
        for b in &mut imu_angle_bias_rad {
            *b = if rng.random_bool(0.5) { bias } else { -bias };
        }
        let imu = |name| PairMessage::new(dbc, name, [signal::ANGLE, signal::RATE]);
        let pressure =
            |name| PairMessage::new(dbc, name, [signal::HEAD_PRESSURE, signal::ROD_PRESSURE]);
        Ok(Self {
            imus: [
                imu(excavator::IMU_BOOM)?,
                imu(excavator::IMU_ARM)?,
                imu(excavator::IMU_BUCKET)?,
                imu(excavator::IMU_SWING)?,
            ],
            pressures: [
                pressure(excavator::PRESSURE_BOOM)?,
                pressure(excavator::PRESSURE_ARM)?,
                pressure(excavator::PRESSURE_BUCKET)?,
            ],
            gnss: Gnss::new(dbc)?,
            dbc: dbc.clone(),
            noise,
            imu_angle_bias_rad,
            rng,
        })
    }

    /// The constant inclination bias drawn for the link IMUs `[boom, arm, bucket]`, rad
    /// (each ± `imu_angle_bias_rad`). A joint angle decoded from them errs by the
    /// difference of neighbouring biases.
    pub fn imu_angle_bias_rad(&self) -> [f64; 3] {
        self.imu_angle_bias_rad
    }

    /// The DBC the frames are encoded with.
    pub fn dbc(&self) -> &Dbc {
        &self.dbc
    }

    /// The frames of plant step `step` (1 ms each, from 0) for the true state `input`:
    /// the four IMUs and three pressure messages, and on every [`GNSS_PERIOD_STEPS`]-th
    /// step the three GNSS messages, in that order. The batch header is left at its
    /// default for the caller to stamp. No heap allocation (except in an error).
    pub fn frames(&mut self, step: u64, input: &SensorInput) -> Result<CanFrameBatch, SensorError> {
        let mut batch = CanFrameBatch::default();
        self.frames_into(step, input, &mut batch)?;
        Ok(batch)
    }

    /// [`Self::frames`] into `batch` (emptied first, header left alone): a simulator
    /// reuses one batch instead of building and copying one every millisecond.
    pub fn frames_into(
        &mut self,
        step: u64,
        input: &SensorInput,
        batch: &mut CanFrameBatch,
    ) -> Result<(), SensorError> {
        batch.frames.clear();
        let links =
            excavator::link_pitch_from_joint_angles(input.joint_angle_rad, input.gnss.pitch_rad);
        let link_rates = excavator::link_rates_from_joint_rates(
            input.joint_rate_rad_s,
            input.base_pitch_rate_rad_s,
        );
        let angles = [
            links[0] + self.imu_angle_bias_rad[0],
            links[1] + self.imu_angle_bias_rad[1],
            links[2] + self.imu_angle_bias_rad[2],
            input.swing_angle_rad,
        ];
        let rates = [
            link_rates[0],
            link_rates[1],
            link_rates[2],
            input.swing_rate_rad_s,
        ];
        for (k, imu) in self.imus.iter_mut().enumerate() {
            let angle =
                excavator::wrap_angle(angles[k] + self.noise.imu_angle.sample(&mut self.rng));
            let rate = rates[k] + self.noise.imu_rate.sample(&mut self.rng);
            imu.send(step, [angle, rate], batch)?;
        }
        for (k, pressure) in self.pressures.iter_mut().enumerate() {
            let head = input.head_pressure_pa[k] + self.noise.pressure.sample(&mut self.rng);
            let rod = input.rod_pressure_pa[k] + self.noise.pressure.sample(&mut self.rng);
            pressure.send(step, [head, rod], batch)?;
        }
        if step.is_multiple_of(GNSS_PERIOD_STEPS) {
            self.send_gnss(step, &input.gnss, batch)?;
        }
        Ok(())
    }

    fn send_gnss(
        &mut self,
        step: u64,
        pose: &GnssPose,
        batch: &mut CanFrameBatch,
    ) -> Result<(), SensorError> {
        use excavator::{GNSS_ATTITUDE, GNSS_HEIGHT, GNSS_POSITION};
        let (g, rng, noise) = (&mut self.gnss, &mut self.rng, &self.noise);
        let mut position = |value: f64| value + noise.gnss_position.sample(rng);
        let east = g.east.clamp(position(pose.east_m));
        let north = g.north.clamp(position(pose.north_m));
        let up = g.up.clamp(position(pose.up_m));
        let mut attitude = |value: f64| value + noise.gnss_attitude.sample(rng);
        let heading = g.heading.clamp(attitude(pose.heading_rad).rem_euclid(TAU));
        let pitch = g.pitch.clamp(attitude(pose.pitch_rad));
        let roll = g.roll.clamp(attitude(pose.roll_rad));
        let fix = g.fix.clamp(excavator::fix_type(pose.fix));

        let frames = [
            encode(
                &self.dbc,
                step,
                GNSS_POSITION,
                g.position,
                &[
                    (signal::EAST, east),
                    (signal::NORTH, north),
                    (signal::FIX_TYPE, fix),
                ],
                g.counter,
            )?,
            encode(
                &self.dbc,
                step,
                GNSS_ATTITUDE,
                g.attitude,
                &[
                    (signal::HEADING, heading),
                    (signal::PITCH, pitch),
                    (signal::ROLL, roll),
                ],
                g.counter,
            )?,
            encode(
                &self.dbc,
                step,
                GNSS_HEIGHT,
                g.height,
                &[(signal::UP, up)],
                g.counter,
            )?,
        ];
        // The three GNSS frames of one epoch share one counter value (config/excavator.dbc).
        g.counter = g.counter.wrapping_add(1);
        for frame in frames {
            push(batch, step, frame)?;
        }
        Ok(())
    }
}

fn encode<S: SignalKey>(
    dbc: &Dbc,
    step: u64,
    message: &'static str,
    handle: MessageHandle,
    values: &[(S, f64)],
    counter: u8,
) -> Result<CanFrame, SensorError> {
    dbc.encode(handle, values, counter)
        .map_err(|source| SensorError::Encode {
            step,
            message,
            source,
        })
}

fn push(batch: &mut CanFrameBatch, step: u64, frame: CanFrame) -> Result<(), SensorError> {
    batch
        .frames
        .push(frame)
        .map_err(|_| SensorError::BatchFull { step })
}

fn unknown(dbc: &Dbc, message: &str, error: CanError) -> SensorError {
    SensorError::Dbc(DbcError::Invalid {
        source_name: dbc.source_name().to_string(),
        message: message.to_string(),
        detail: error.to_string(),
    })
}

/// The DBC's `GenMsgCycleTime`s, where given, must match what [`SensorModel::frames`]
/// sends: 1 ms for IMUs and pressures, [`GNSS_PERIOD_STEPS`] ms for GNSS.
fn check_cycle_times(dbc: &Dbc) -> Result<(), SensorError> {
    let fast = excavator::IMU_LINKS
        .iter()
        .chain(&[excavator::IMU_SWING])
        .chain(&excavator::PRESSURES)
        .map(|&name| (name, u64::from(STEP_MS)));
    let gnss = excavator::GNSS
        .iter()
        .map(|&name| (name, GNSS_PERIOD_STEPS * u64::from(STEP_MS)));
    for (name, expected_ms) in fast.chain(gnss) {
        let cycle_time_ms = dbc.message(name).and_then(|m| m.cycle_time_ms());
        if let Some(cycle_time_ms) = cycle_time_ms
            && u64::from(cycle_time_ms) != expected_ms
        {
            return Err(SensorError::CycleTime {
                source_name: dbc.source_name().to_string(),
                message: name,
                cycle_time_ms,
                expected_ms,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use exc_can::excavator::{
        joint_angles_from_link_pitch, joint_rates_from_link_rates, link_pitch_from_joint_angles,
        wrap_angle,
    };
    use exc_messages::GnssFix;
    use proptest::prelude::*;

    fn dbc() -> Dbc {
        Dbc::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/excavator.dbc"
        ))
        .expect("config/excavator.dbc loads")
    }

    fn quiet_spec() -> SensorSpec {
        SensorSpec {
            imu_angle_noise_rad: 0.0,
            imu_rate_noise_rad_s: 0.0,
            imu_angle_bias_rad: 0.0,
            pressure_noise_pa: 0.0,
            gnss_noise_m: 0.0,
            ..Scenario::default().sensors
        }
    }

    fn input() -> SensorInput {
        SensorInput {
            // A deep dig: the bucket inclination wraps past -π.
            joint_angle_rad: [0.35, -1.9, -1.7],
            joint_rate_rad_s: [0.12, -0.4, 0.8],
            swing_angle_rad: -0.3,
            swing_rate_rad_s: 0.05,
            base_pitch_rate_rad_s: 0.0,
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

    /// What the sensor driver would read back from one step's frames.
    #[derive(Debug, Default, Clone, Copy)]
    struct Readback {
        link_pitch_rad: [f64; 3],
        link_rate_rad_s: [f64; 3],
        swing_rad: f64,
        swing_rate_rad_s: f64,
        head_pa: [f64; 3],
        rod_pa: [f64; 3],
        gnss: Option<GnssPose>,
        imu_counters: [u8; 4],
        pressure_counters: [u8; 3],
        gnss_counters: [u8; 3],
    }

    fn read(dbc: &Dbc, batch: &CanFrameBatch) -> Readback {
        let mut r = Readback::default();
        let mut gnss = GnssPose::default();
        let mut gnss_seen = 0;
        for frame in batch.frames.as_slice() {
            let d = dbc.decode(frame).expect("every frame decodes");
            let name = d.message().name();
            let value = |s: &str| d.get(s).expect("signal present");
            if let Some(k) = excavator::IMU_LINKS.iter().position(|&n| n == name) {
                r.link_pitch_rad[k] = value(signal::ANGLE);
                r.link_rate_rad_s[k] = value(signal::RATE);
                r.imu_counters[k] = d.counter();
            } else if name == excavator::IMU_SWING {
                r.swing_rad = value(signal::ANGLE);
                r.swing_rate_rad_s = value(signal::RATE);
                r.imu_counters[3] = d.counter();
            } else if let Some(k) = excavator::PRESSURES.iter().position(|&n| n == name) {
                r.head_pa[k] = value(signal::HEAD_PRESSURE);
                r.rod_pa[k] = value(signal::ROD_PRESSURE);
                r.pressure_counters[k] = d.counter();
            } else if let Some(k) = excavator::GNSS.iter().position(|&n| n == name) {
                gnss_seen += 1;
                r.gnss_counters[k] = d.counter();
                match k {
                    0 => {
                        gnss.east_m = value(signal::EAST);
                        gnss.north_m = value(signal::NORTH);
                        gnss.fix = excavator::gnss_fix(value(signal::FIX_TYPE));
                    }
                    1 => {
                        gnss.heading_rad = value(signal::HEADING);
                        gnss.pitch_rad = value(signal::PITCH);
                        gnss.roll_rad = value(signal::ROLL);
                    }
                    _ => gnss.up_m = value(signal::UP),
                }
            } else {
                panic!("unexpected message {name}");
            }
        }
        assert!(
            gnss_seen == 0 || gnss_seen == 3,
            "GNSS frames come in threes"
        );
        r.gnss = (gnss_seen == 3).then_some(gnss);
        r
    }

    fn near(a: f64, b: f64, tolerance: f64) -> bool {
        (a - b).abs() <= tolerance
    }

    #[test]
    fn noise_free_frames_decode_to_the_inputs_within_resolution() {
        let dbc = dbc();
        let mut sensors = SensorModel::new(&dbc, &quiet_spec(), 1).expect("model");
        let truth = input();
        let mut base_pitch = None;
        for step in 0..=GNSS_PERIOD_STEPS {
            let batch = sensors.frames(step, &truth).expect("frames");
            let gnss_step = step % GNSS_PERIOD_STEPS == 0;
            assert_eq!(batch.frames.len(), if gnss_step { 10 } else { 7 });
            assert!(batch.frames.len() <= CAN_BATCH_CAPACITY);
            let r = read(&dbc, &batch);
            if let Some(g) = r.gnss {
                assert!(gnss_step);
                let t = truth.gnss;
                for (a, b) in [
                    (g.east_m, t.east_m),
                    (g.north_m, t.north_m),
                    (g.up_m, t.up_m),
                ] {
                    assert!(near(a, b, 0.005 + 1e-9), "{a} vs {b}");
                }
                for (a, b) in [
                    (g.heading_rad, t.heading_rad),
                    (g.pitch_rad, t.pitch_rad),
                    (g.roll_rad, t.roll_rad),
                ] {
                    assert!(near(a, b, 0.5e-4 + 1e-9), "{a} vs {b}");
                }
                assert_eq!(g.fix, GnssFix::Fixed);
                base_pitch = Some(g.pitch_rad);
            }
            // The driver's conversion, with the GNSS pitch it last read.
            let pitch = base_pitch.expect("GNSS at step 0");
            let links = link_pitch_from_joint_angles(truth.joint_angle_rad, truth.gnss.pitch_rad);
            for (k, (read, sent)) in r.link_pitch_rad.iter().zip(links).enumerate() {
                let error = wrap_angle(read - sent);
                assert!(error.abs() <= 0.5e-4 + 1e-9, "link {k}: {error}");
            }
            let joints = joint_angles_from_link_pitch(r.link_pitch_rad, pitch);
            let rates = joint_rates_from_link_rates(r.link_rate_rad_s, 0.0);
            for k in 0..3 {
                // Two half steps of 1e-4 rad (boom: IMU and GNSS pitch; others: two IMUs).
                assert!(near(joints[k], truth.joint_angle_rad[k], 1e-4 + 1e-9));
                // A joint rate is a difference of two link rates: two half steps.
                assert!(near(rates[k], truth.joint_rate_rad_s[k], 1e-4 + 1e-9));
                assert!(near(r.head_pa[k], truth.head_pressure_pa[k], 500.0 + 1e-6));
                assert!(near(r.rod_pa[k], truth.rod_pressure_pa[k], 500.0 + 1e-6));
            }
            assert!(near(r.swing_rad, truth.swing_angle_rad, 0.5e-4 + 1e-9));
            assert!(near(
                r.swing_rate_rad_s,
                truth.swing_rate_rad_s,
                0.5e-4 + 1e-9
            ));
        }
    }

    #[test]
    fn counters_roll_per_message_and_gnss_frames_share_one() {
        let dbc = dbc();
        let mut sensors = SensorModel::new(&dbc, &quiet_spec(), 1).expect("model");
        let truth = input();
        for step in 0..20 * GNSS_PERIOD_STEPS {
            let r = read(&dbc, &sensors.frames(step, &truth).expect("frames"));
            let expected = (step % 16) as u8;
            assert_eq!(r.imu_counters, [expected; 4], "step {step}");
            assert_eq!(r.pressure_counters, [expected; 3], "step {step}");
            if r.gnss.is_some() {
                let epoch = ((step / GNSS_PERIOD_STEPS) % 16) as u8;
                assert_eq!(r.gnss_counters, [epoch; 3], "step {step}");
            }
        }
    }

    /// Mean and standard deviation.
    fn stats(samples: &[f64]) -> (f64, f64) {
        let n = samples.len() as f64;
        let mean = samples.iter().sum::<f64>() / n;
        let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, var.sqrt())
    }

    /// Mean within 5 standard errors of `bias`, sd within 6 % of √(σ² + q²/12) (the
    /// DBC's rounding to steps of `q` adds q²/12).
    fn check_stats(what: &str, errors: &[f64], bias: f64, sigma: f64, q: f64) {
        let (mean, sd) = stats(errors);
        let expected_sd = (sigma * sigma + q * q / 12.0).sqrt();
        let standard_error = expected_sd / (errors.len() as f64).sqrt();
        assert!(
            near(mean, bias, 5.0 * standard_error + 1e-12),
            "{what}: mean {mean}, bias {bias}"
        );
        assert!(
            near(sd, expected_sd, 0.06 * expected_sd),
            "{what}: sd {sd}, expected {expected_sd}"
        );
    }

    #[test]
    fn noise_has_the_spec_sigma_and_the_imu_bias() {
        let dbc = dbc();
        let spec = Scenario::default().sensors;
        let mut sensors = SensorModel::new(&dbc, &spec, 2024).expect("model");
        let bias = sensors.imu_angle_bias_rad();
        for b in bias {
            assert_eq!(b.abs(), spec.imu_angle_bias_rad);
        }
        let truth = input();
        let links = link_pitch_from_joint_angles(truth.joint_angle_rad, truth.gnss.pitch_rad);
        let link_rates = excavator::link_rates_from_joint_rates(truth.joint_rate_rad_s, 0.0);
        let steps = 40 * GNSS_PERIOD_STEPS; // 4000 IMU and pressure samples, 40 GNSS
        let mut angle = vec![Vec::new(); 3];
        let mut joint = vec![Vec::new(); 3];
        let mut rate = vec![Vec::new(); 3];
        let mut head = vec![Vec::new(); 3];
        let mut swing = Vec::new();
        for step in 0..steps {
            let r = read(&dbc, &sensors.frames(step, &truth).expect("frames"));
            let joints = joint_angles_from_link_pitch(r.link_pitch_rad, truth.gnss.pitch_rad);
            for k in 0..3 {
                angle[k].push(wrap_angle(r.link_pitch_rad[k] - links[k]));
                joint[k].push(joints[k] - truth.joint_angle_rad[k]);
                rate[k].push(r.link_rate_rad_s[k] - link_rates[k]);
                head[k].push(r.head_pa[k] - truth.head_pressure_pa[k]);
            }
            swing.push(r.swing_rad - truth.swing_angle_rad);
        }
        for k in 0..3 {
            let (s, q) = (spec.imu_angle_noise_rad, 1e-4);
            check_stats("link angle", &angle[k], bias[k], s, q);
            // A joint angle is a difference of two inclinations: biases subtract, noise adds.
            let joint_bias = if k == 0 {
                bias[0]
            } else {
                bias[k] - bias[k - 1]
            };
            let joint_sigma = if k == 0 { s } else { SQRT_2 * s };
            let joint_q = if k == 0 { q } else { SQRT_2 * q };
            check_stats("joint angle", &joint[k], joint_bias, joint_sigma, joint_q);
            check_stats("rate", &rate[k], 0.0, spec.imu_rate_noise_rad_s, 1e-4);
            check_stats("pressure", &head[k], 0.0, spec.pressure_noise_pa, 1e3);
        }
        check_stats("swing", &swing, 0.0, spec.imu_angle_noise_rad, 1e-4);
    }

    #[test]
    fn gnss_noise_has_the_spec_sigma() {
        let dbc = dbc();
        let spec = SensorSpec {
            gnss_noise_m: 0.05,
            ..Scenario::default().sensors
        };
        let mut sensors = SensorModel::new(&dbc, &spec, 3).expect("model");
        let truth = input();
        let (mut east, mut up, mut heading) = (Vec::new(), Vec::new(), Vec::new());
        for epoch in 0..400 {
            let batch = sensors
                .frames(epoch * GNSS_PERIOD_STEPS, &truth)
                .expect("frames");
            let g = read(&dbc, &batch).gnss.expect("GNSS step");
            east.push(g.east_m - truth.gnss.east_m);
            up.push(g.up_m - truth.gnss.up_m);
            heading.push(g.heading_rad - truth.gnss.heading_rad);
        }
        // 400 samples: the sd is known to ≈ 3.5 %; allow 15 %.
        for (what, errors, sigma, q) in [
            ("east", &east, 0.05, 0.01),
            ("up", &up, 0.05, 0.01),
            (
                "heading",
                &heading,
                SQRT_2 * 0.05 / GNSS_ANTENNA_BASELINE_M,
                1e-4,
            ),
        ] {
            let (mean, sd) = stats(errors);
            let expected = (sigma * sigma + q * q / 12.0_f64).sqrt();
            assert!(mean.abs() < 5.0 * expected / 20.0, "{what}: mean {mean}");
            assert!(
                near(sd, expected, 0.15 * expected),
                "{what}: sd {sd} vs {expected}"
            );
        }
    }

    #[test]
    fn same_seed_same_frames_other_seed_other_noise() {
        let dbc = dbc();
        let spec = Scenario::default().sensors;
        let mut a = SensorModel::new(&dbc, &spec, 11).expect("model");
        let mut b = SensorModel::new(&dbc, &spec, 11).expect("model");
        let mut c = SensorModel::new(&dbc, &spec, 12).expect("model");
        let truth = input();
        let mut differs = false;
        for step in 0..300 {
            let fa = a.frames(step, &truth).expect("frames");
            assert_eq!(fa, b.frames(step, &truth).expect("frames"));
            differs |= fa != c.frames(step, &truth).expect("frames");
        }
        assert!(differs);
    }

    #[test]
    fn out_of_range_values_saturate_on_the_wire() {
        let dbc = dbc();
        let mut sensors = SensorModel::new(&dbc, &quiet_spec(), 1).expect("model");
        let mut truth = input();
        truth.head_pressure_pa = [-2.0e6, 80.0e6, 0.0];
        truth.joint_rate_rad_s = [5.0, 0.0, 0.0];
        truth.swing_angle_rad = 7.0;
        truth.gnss.heading_rad = -0.5;
        truth.gnss.pitch_rad = 0.0;
        truth.gnss.east_m = 1.0e6;
        let r = read(&dbc, &sensors.frames(0, &truth).expect("frames"));
        assert_eq!(r.head_pa[0], 0.0);
        assert_eq!(r.head_pa[1], 50.0e6);
        assert!(near(r.link_rate_rad_s[0], 3.2, 1e-9));
        assert!(near(r.swing_rad, wrap_angle(7.0), 0.5e-4 + 1e-9));
        let g = r.gnss.expect("GNSS at step 0");
        assert!(near(g.heading_rad, TAU - 0.5, 0.5e-4 + 1e-9));
        assert!(near(g.east_m, 83886.0, 1e-6));
    }

    #[test]
    fn nan_is_an_error_naming_the_message_and_step() {
        let dbc = dbc();
        let mut sensors = SensorModel::new(&dbc, &quiet_spec(), 1).expect("model");
        let mut truth = input();
        truth.rod_pressure_pa[1] = f64::NAN;
        match sensors.frames(5, &truth) {
            Err(SensorError::Encode { step, message, .. }) => {
                assert_eq!((step, message), (5, excavator::PRESSURE_ARM));
            }
            other => panic!("expected an encode error, got {other:?}"),
        }
    }

    #[test]
    fn bad_spec_and_mismatched_dbc_are_refused() {
        let dbc = dbc();
        let spec = SensorSpec {
            pressure_noise_pa: -1.0,
            ..Scenario::default().sensors
        };
        assert!(matches!(
            SensorModel::new(&dbc, &spec, 1),
            Err(SensorError::Spec {
                key: "pressure_noise_pa",
                ..
            })
        ));
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/excavator.dbc"
        ))
        .expect("read DBC");
        let slow = text.replace(
            "BA_ \"GenMsgCycleTime\" BO_ 2566860960 100;",
            "BA_ \"GenMsgCycleTime\" BO_ 2566860960 200;",
        );
        let slow = Dbc::parse(&slow, "slow.dbc").expect("parses");
        assert!(matches!(
            SensorModel::new(&slow, &Scenario::default().sensors, 1),
            Err(SensorError::CycleTime { .. })
        ));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        /// Any finite state, however wild, gives frames that decode: values are wrapped or
        /// saturated into the DBC's ranges, never refused.
        #[test]
        fn any_finite_state_encodes_and_decodes(
            theta in prop::array::uniform3(-10.0..10.0f64),
            rate in prop::array::uniform3(-20.0..20.0f64),
            swing in -20.0..20.0f64,
            head in prop::array::uniform3(-1e8..1e8f64),
            rod in prop::array::uniform3(-1e8..1e8f64),
            position in prop::array::uniform3(-1e6..1e6f64),
            attitude in prop::array::uniform3(-10.0..10.0f64),
            seed in any::<u64>(),
            step in 0u64..1000,
        ) {
            let dbc = dbc();
            let mut sensors =
                SensorModel::new(&dbc, &Scenario::default().sensors, seed).expect("model");
            let truth = SensorInput {
                joint_angle_rad: theta,
                joint_rate_rad_s: rate,
                swing_angle_rad: swing,
                swing_rate_rad_s: rate[0],
                base_pitch_rate_rad_s: rate[1] * 0.1,
                head_pressure_pa: head,
                rod_pressure_pa: rod,
                gnss: GnssPose {
                    east_m: position[0],
                    north_m: position[1],
                    up_m: position[2],
                    heading_rad: attitude[0],
                    pitch_rad: attitude[1],
                    roll_rad: attitude[2],
                    fix: GnssFix::Float,
                },
            };
            let batch = sensors.frames(step * GNSS_PERIOD_STEPS, &truth).expect("frames");
            prop_assert_eq!(batch.frames.len(), MAX_FRAMES_PER_STEP);
            for frame in batch.frames.as_slice() {
                prop_assert!(dbc.decode(frame).is_ok());
            }
        }
    }
}
