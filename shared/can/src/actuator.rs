//! The actuator-command writer: the only code that builds `ActuatorCommand` frames, and
//! the place where the enable lease of DESIGN §10 is enforced.
//!
//! [`ActuatorWriter`] is a component of the sensor-driver process. The process hands it
//! the latest [`EnableLease`] from the supervisor, the latest [`JointCommand`] from the
//! controller and the latest measured joint angles, each as it arrives, and once per
//! step asks for the frame to put on the bus with [`ActuatorWriter::frame`]. The frame
//! says `Enable` = [`ENABLE_FOLLOW`] with the command's joint angle references only when
//! every one of these holds at `now_ns`, checked in this order:
//!
//! | check | else [`StopReason`] |
//! |---|---|
//! | a lease has been received | [`NoLease`](StopReason::NoLease) |
//! | the latest lease is `enabled` (a halt is an explicit stop) | [`LeaseDisabled`](StopReason::LeaseDisabled) |
//! | `now_ns` < the lease's `valid_until_ns`, clamped to `max_lease_horizon_ns` after the lease was stamped or received, whichever is earlier | [`LeaseExpired`](StopReason::LeaseExpired) |
//! | a command has been received | [`NoCommand`](StopReason::NoCommand) |
//! | the command is at most `command_max_age_ns` old (age from the earlier of its stamp and its reception), and answers a state at most `command_max_age_ns` older than the newest ([`ActuatorWriter::set_state_stamp`]) | [`StaleCommand`](StopReason::StaleCommand) |
//! | the command is not `hold` | [`Hold`](StopReason::Hold) |
//! | the three angle references are finite | [`NotFinite`](StopReason::NotFinite) |
//! | the three angle references are inside the DBC's `[min\|max]` | [`OutOfRange`](StopReason::OutOfRange) |
//!
//! Otherwise the frame says `Enable` = [`ENABLE_STOP`] (a controlled stop), and its angle
//! references are, first that is usable (finite and inside the DBC range): the last
//! measured joint angles ([`ActuatorWriter::set_measured`]), the references of the last
//! frame that followed, or zeros (each clamped into the DBC range, so a DBC whose range
//! excludes 0 still encodes). A machine that ignores `Enable` would at worst hold where it
//! is. Every frame, followed or stopped, takes the next value of the rolling counter.
//!
//! Not here: sockets and clocks (the caller passes `now_ns` and reception stamps from the
//! run's clock), and deciding *whether* to enable (the supervisor does). The writer never
//! panics and never returns an error once built: any doubt gives a stop frame.
//!
//! ```
//! use exc_can::{ActuatorConfig, ActuatorWriter, Dbc, Decision, StopReason};
//! use exc_can::excavator::{self, signal};
//! use exc_messages::{EnableLease, JointCommand};
//!
//! let dbc = Dbc::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/excavator.dbc"))?;
//! let mut writer = ActuatorWriter::new(&dbc, ActuatorConfig::default())?;
//! let (_, decision) = writer.frame(0);
//! assert_eq!(decision, Decision::Stop(StopReason::NoLease));
//!
//! writer.set_lease(&EnableLease { valid_until_ns: 10_000_000, enabled: true, ..Default::default() }, 0);
//! let mut command = JointCommand::default();
//! command.joint_angle_ref_rad = [0.3, -1.2, -0.8];
//! writer.set_command(&command, 0);
//! let (frame, decision) = writer.frame(1_000_000);
//! assert_eq!(decision, Decision::Follow);
//! let decoded = dbc.decode(&frame)?;
//! assert!(excavator::is_enabled(decoded.get(signal::ENABLE).ok_or("no Enable")?));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use serde::Deserialize;

use exc_messages::{CanFrame, EnableLease, JointCommand};

use crate::CanError;
use crate::dbc::{Dbc, Decoded, FrameEncoder, MessageHandle, SignalHandle};
use crate::error::DbcError;
use crate::excavator::{self, ENABLE_FOLLOW, ENABLE_STOP, signal};

/// Longest lease horizon and command age the writer accepts in its configuration, ns:
/// the "≤ 10 ms" deadline of DESIGN §10.
pub const MAX_DEADLINE_NS: u64 = 10_000_000;

/// Configuration of an [`ActuatorWriter`] (the sensor driver's `[actuator]` table).
/// Missing keys take the defaults documented on each field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorConfig {
    /// Oldest joint command still followed, ns, in 1..=10 ms; default 3 ms (3 control
    /// periods at 1 kHz: one late or lost command is bridged, a controller that stops
    /// answering is not; the same budget as the IMUs' `max_age_ns`). Age is measured
    /// from the earlier of the command's stamp and its reception.
    pub command_max_age_ns: u64,
    /// Furthest a lease may reach past the earlier of its stamp and its reception, ns,
    /// in 1..=10 ms; default 10 ms (DESIGN §10). A lease whose `valid_until_ns` reaches
    /// further is clamped to this horizon (and counted in
    /// [`ActuatorStats::leases_clamped`]), so a wrong or stuck supervisor clock cannot
    /// grant a longer enable.
    pub max_lease_horizon_ns: u64,
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        ActuatorConfig {
            command_max_age_ns: 3_000_000,
            max_lease_horizon_ns: MAX_DEADLINE_NS,
        }
    }
}

/// Why an [`ActuatorWriter`] cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum ActuatorError {
    /// The DBC lacks the actuator command or one of its signals (or breaks the bus
    /// contract of [`excavator::check_contract`]).
    #[error("actuator writer: {0}")]
    Dbc(#[from] DbcError),
    /// A configuration value is unusable.
    #[error("actuator config: {key} = {value}: {detail}")]
    Config {
        /// The key, as in the TOML table.
        key: String,
        /// Its value.
        value: String,
        /// What is wrong with it.
        detail: String,
    },
}

/// Why a frame says stop. See the [module](crate::actuator) docs for the order of the checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StopReason {
    /// No lease received yet.
    NoLease,
    /// `now_ns` is at or past the lease's (possibly clamped) `valid_until_ns`.
    LeaseExpired,
    /// The latest lease has `enabled` = false: the supervisor halted.
    LeaseDisabled,
    /// No joint command received yet.
    NoCommand,
    /// The latest command is older than `command_max_age_ns`.
    StaleCommand,
    /// The controller asks to hold.
    Hold,
    /// An angle reference is NaN or infinite.
    NotFinite,
    /// An angle reference is outside the DBC's `[min|max]` for it (cannot be encoded).
    OutOfRange,
    /// Lockstep: no lease judged the step within the driver's lease wait (the supervisor
    /// is gone or stuck); written by [`ActuatorWriter::stop_frame`], never by the checks.
    LeaseLate,
}

/// What [`ActuatorWriter::frame`] decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Decision {
    /// `Enable` = follow, with the command's references.
    Follow,
    /// `Enable` = stop, for this reason.
    Stop(StopReason),
}

/// Frames written since the writer was built, by decision.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ActuatorStats {
    /// Frames with `Enable` = follow.
    pub followed: u64,
    /// Stop frames: no lease yet.
    pub no_lease: u64,
    /// Stop frames: lease expired.
    pub lease_expired: u64,
    /// Stop frames: lease disabled.
    pub lease_disabled: u64,
    /// Stop frames: no command yet.
    pub no_command: u64,
    /// Stop frames: stale command.
    pub stale_command: u64,
    /// Stop frames: the controller holds.
    pub hold: u64,
    /// Stop frames: a reference was not finite.
    pub not_finite: u64,
    /// Stop frames: a reference was outside the DBC range.
    pub out_of_range: u64,
    /// Stop frames: lockstep, no lease judged the step in time.
    pub lease_late: u64,
    /// Leases whose `valid_until_ns` was clamped to `max_lease_horizon_ns`.
    pub leases_clamped: u64,
    /// Frames the DBC encoder refused although the checks passed; each was replaced by
    /// the stop frame built at start-up. Never expected: 0 unless the codec has a bug.
    pub encode_failures: u64,
}

impl ActuatorStats {
    /// Stop frames written for `reason`.
    pub fn stopped(&self, reason: StopReason) -> u64 {
        match reason {
            StopReason::NoLease => self.no_lease,
            StopReason::LeaseExpired => self.lease_expired,
            StopReason::LeaseDisabled => self.lease_disabled,
            StopReason::NoCommand => self.no_command,
            StopReason::StaleCommand => self.stale_command,
            StopReason::Hold => self.hold,
            StopReason::NotFinite => self.not_finite,
            StopReason::OutOfRange => self.out_of_range,
            StopReason::LeaseLate => self.lease_late,
        }
    }

    /// Stop frames written, all reasons.
    pub fn stopped_total(&self) -> u64 {
        self.no_lease
            + self.lease_expired
            + self.lease_disabled
            + self.no_command
            + self.stale_command
            + self.hold
            + self.not_finite
            + self.out_of_range
            + self.lease_late
    }

    fn count(&mut self, decision: Decision) {
        let counter = match decision {
            Decision::Follow => &mut self.followed,
            Decision::Stop(StopReason::NoLease) => &mut self.no_lease,
            Decision::Stop(StopReason::LeaseExpired) => &mut self.lease_expired,
            Decision::Stop(StopReason::LeaseDisabled) => &mut self.lease_disabled,
            Decision::Stop(StopReason::NoCommand) => &mut self.no_command,
            Decision::Stop(StopReason::StaleCommand) => &mut self.stale_command,
            Decision::Stop(StopReason::Hold) => &mut self.hold,
            Decision::Stop(StopReason::NotFinite) => &mut self.not_finite,
            Decision::Stop(StopReason::OutOfRange) => &mut self.out_of_range,
            Decision::Stop(StopReason::LeaseLate) => &mut self.lease_late,
        };
        *counter = counter.saturating_add(1);
    }
}

/// The latest lease, as the writer uses it.
#[derive(Debug, Clone, Copy)]
struct Lease {
    enabled: bool,
    /// `valid_until_ns`, clamped to the horizon.
    until_ns: u64,
}

/// The latest command, as the writer uses it.
#[derive(Debug, Clone, Copy)]
struct Command {
    hold: bool,
    angle_ref_rad: [f64; 3],
    /// The earlier of the command's stamp and its reception.
    since_ns: u64,
    /// The stamp of the machine state it answers.
    answers_ns: u64,
}

/// Builds every `ActuatorCommand` frame; see the [module](crate::actuator) docs.
#[derive(Debug, Clone)]
pub struct ActuatorWriter {
    dbc: Dbc,
    codec: ActuatorCodec,
    config: ActuatorConfig,
    /// DBC `[min, max]` of the three angle references, in joint order.
    ref_ranges: [(f64, f64); 3],
    lease: Option<Lease>,
    command: Option<Command>,
    measured_rad: Option<[f64; 3]>,
    /// The newest machine state's stamp.
    newest_state_ns: Option<u64>,
    last_followed_rad: Option<[f64; 3]>,
    /// Free running; the codec takes it modulo the counter's range (16), which divides
    /// 256, so wrapping keeps the sequence.
    counter: u8,
    /// A stop frame built in `new`, for the (never expected) case that encoding fails.
    fallback_stop: CanFrame,
    stats: ActuatorStats,
}

impl ActuatorWriter {
    /// A writer for `dbc` (checked against [`excavator::check_contract`]) with `config`
    /// (both deadlines in 1..=[`MAX_DEADLINE_NS`]).
    pub fn new(dbc: &Dbc, config: ActuatorConfig) -> Result<ActuatorWriter, ActuatorError> {
        excavator::check_contract(dbc)?;
        let deadline = |key: &str, value: u64| {
            if (1..=MAX_DEADLINE_NS).contains(&value) {
                Ok(())
            } else {
                Err(ActuatorError::Config {
                    key: key.to_string(),
                    value: value.to_string(),
                    detail: format!("must be in 1..={MAX_DEADLINE_NS} ns (DESIGN §10)"),
                })
            }
        };
        deadline("command_max_age_ns", config.command_max_age_ns)?;
        deadline("max_lease_horizon_ns", config.max_lease_horizon_ns)?;

        let invalid = |detail: String| DbcError::Invalid {
            source_name: dbc.source_name().to_string(),
            message: excavator::ACTUATOR_COMMAND.to_string(),
            detail,
        };
        let handle = dbc
            .handle(excavator::ACTUATOR_COMMAND)
            .map_err(|e| invalid(e.to_string()))?;
        let message = dbc
            .get(handle)
            .ok_or_else(|| invalid("missing".to_string()))?;
        let mut ref_ranges = [(0.0, 0.0); 3];
        for (range, name) in ref_ranges.iter_mut().zip(signal::JOINT_ANGLE_REFS) {
            let s = message
                .signal(name)
                .ok_or_else(|| invalid(format!("has no signal {name}")))?;
            *range = (s.min(), s.max());
        }
        let zeros = ref_ranges.map(|(lo, hi)| 0.0_f64.clamp(lo, hi));
        let codec = ActuatorCodec::new(dbc).map_err(|e| invalid(e.to_string()))?;
        let fallback_stop = codec
            .encode(dbc, zeros, ENABLE_STOP, 0)
            .map_err(|e| invalid(format!("cannot encode a stop frame: {e}")))?;
        Ok(ActuatorWriter {
            dbc: dbc.clone(),
            codec,
            config,
            ref_ranges,
            lease: None,
            command: None,
            measured_rad: None,
            newest_state_ns: None,
            last_followed_rad: None,
            counter: 0,
            fallback_stop,
            stats: ActuatorStats::default(),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ActuatorConfig {
        &self.config
    }

    /// Frames written so far, by decision.
    pub fn stats(&self) -> ActuatorStats {
        self.stats
    }

    /// Takes `lease`, received at `received_ns` (run's clock), as the latest: it replaces
    /// any earlier lease, also an enabled one by a disabled one and back (the supervisor
    /// latches halts; the writer obeys the latest word). Its `valid_until_ns` is clamped
    /// to `max_lease_horizon_ns` after the earlier of its stamp and `received_ns`.
    pub fn set_lease(&mut self, lease: &EnableLease, received_ns: u64) {
        let since_ns = lease.header.stamp_ns.min(received_ns);
        let horizon_ns = since_ns.saturating_add(self.config.max_lease_horizon_ns);
        if lease.enabled && lease.valid_until_ns > horizon_ns {
            self.stats.leases_clamped = self.stats.leases_clamped.saturating_add(1);
        }
        self.lease = Some(Lease {
            enabled: lease.enabled,
            until_ns: lease.valid_until_ns.min(horizon_ns),
        });
    }

    /// Takes `command`, received at `received_ns` (run's clock), as the latest. Its age
    /// is counted from the earlier of its `header.stamp_ns` (the machine state it
    /// answers) and `received_ns`. Only the angle references and `hold` are used; the
    /// rate feed-forward has no signal on this bus.
    pub fn set_command(&mut self, command: &JointCommand, received_ns: u64) {
        self.command = Some(Command {
            hold: command.hold,
            angle_ref_rad: command.joint_angle_ref_rad,
            since_ns: command.header.stamp_ns.min(received_ns),
            answers_ns: command.header.stamp_ns,
        });
    }

    /// The stamp of the newest machine state published: a command answering a state more
    /// than `command_max_age_ns` older than it is stale, however recently it arrived (a
    /// controller that wakes up after a freeze with a backlog is not followed on it).
    pub fn set_state_stamp(&mut self, stamp_ns: u64) {
        self.newest_state_ns = Some(self.newest_state_ns.map_or(stamp_ns, |s| s.max(stamp_ns)));
    }

    /// The last measured joint angles `[boom, arm, bucket]`, rad: the references of stop
    /// frames. Angles that are not finite or outside the DBC range are kept but not
    /// used (the stop frame falls back, see the [module](crate::actuator) docs).
    pub fn set_measured(&mut self, angles_rad: [f64; 3]) {
        self.measured_rad = Some(angles_rad);
    }

    /// What a frame at `now_ns` would say, without writing it (no counter or stats).
    pub fn decide(&self, now_ns: u64) -> Decision {
        match self.check(now_ns) {
            Ok(_) => Decision::Follow,
            Err(reason) => Decision::Stop(reason),
        }
    }

    /// The `ActuatorCommand` frame for the step at `now_ns` and why it says what it
    /// says. Takes the next rolling-counter value and counts the decision.
    pub fn frame(&mut self, now_ns: u64) -> (CanFrame, Decision) {
        let counter = self.counter;
        self.counter = self.counter.wrapping_add(1);
        let followed = self.check(now_ns).and_then(|angle_ref_rad| {
            self.codec
                .encode(&self.dbc, angle_ref_rad, ENABLE_FOLLOW, counter)
                .map(|frame| (frame, angle_ref_rad))
                // Finite and inside [min, max] but refused (rounding at a range edge):
                // stop, as for any reference the DBC cannot carry.
                .map_err(|_| StopReason::OutOfRange)
        });
        let (frame, decision) = match followed {
            Ok((frame, angle_ref_rad)) => {
                self.last_followed_rad = Some(angle_ref_rad);
                (frame, Decision::Follow)
            }
            Err(reason) => (self.encode_stop(counter), Decision::Stop(reason)),
        };
        self.stats.count(decision);
        (frame, decision)
    }

    /// A stop frame for `reason` whatever the checks say (a step the gate knows must not
    /// be followed). Takes the next rolling-counter value and counts the decision.
    pub fn stop_frame(&mut self, reason: StopReason) -> (CanFrame, Decision) {
        let counter = self.counter;
        self.counter = self.counter.wrapping_add(1);
        let decision = Decision::Stop(reason);
        let frame = self.encode_stop(counter);
        self.stats.count(decision);
        (frame, decision)
    }

    fn encode_stop(&mut self, counter: u8) -> CanFrame {
        let refs = self.stop_refs();
        match self.codec.encode(&self.dbc, refs, ENABLE_STOP, counter) {
            Ok(frame) => frame,
            Err(_) => {
                self.stats.encode_failures = self.stats.encode_failures.saturating_add(1);
                self.fallback_stop
            }
        }
    }

    /// The checks of the [module](crate::actuator) docs, in order: the references to
    /// follow, or the first reason to stop.
    fn check(&self, now_ns: u64) -> Result<[f64; 3], StopReason> {
        let lease = self.lease.ok_or(StopReason::NoLease)?;
        if !lease.enabled {
            return Err(StopReason::LeaseDisabled);
        }
        if now_ns >= lease.until_ns {
            return Err(StopReason::LeaseExpired);
        }
        let command = self.command.ok_or(StopReason::NoCommand)?;
        // A command stamped after `now_ns` (a clock stepped back) counts as age 0.
        let behind_ns = self
            .newest_state_ns
            .map_or(0, |newest| newest.saturating_sub(command.answers_ns));
        if now_ns.saturating_sub(command.since_ns) > self.config.command_max_age_ns
            || behind_ns > self.config.command_max_age_ns
        {
            return Err(StopReason::StaleCommand);
        }
        if command.hold {
            return Err(StopReason::Hold);
        }
        if !command.angle_ref_rad.iter().all(|a| a.is_finite()) {
            return Err(StopReason::NotFinite);
        }
        if !self.in_range(&command.angle_ref_rad) {
            return Err(StopReason::OutOfRange);
        }
        Ok(command.angle_ref_rad)
    }

    /// References of a stop frame: measured angles, else the last followed references,
    /// else zeros clamped into the DBC range.
    fn stop_refs(&self) -> [f64; 3] {
        [self.measured_rad, self.last_followed_rad]
            .into_iter()
            .flatten()
            .find(|refs| refs.iter().all(|a| a.is_finite()) && self.in_range(refs))
            .unwrap_or_else(|| self.ref_ranges.map(|(lo, hi)| 0.0_f64.clamp(lo, hi)))
    }

    fn in_range(&self, refs: &[f64; 3]) -> bool {
        refs.iter()
            .zip(&self.ref_ranges)
            .all(|(a, &(lo, hi))| (lo..=hi).contains(a))
    }
}

/// The `ActuatorCommand` message's signals, resolved once: its frames encoded and decoded
/// without a name lookup (a simulator reads and a driver writes one every millisecond).
/// Only meaningful with the [`Dbc`] it was built from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActuatorCodec {
    handle: MessageHandle,
    refs: [SignalHandle; 3],
    enable: SignalHandle,
}

impl ActuatorCodec {
    /// The codec of `dbc`'s `ActuatorCommand`; the error names what the DBC lacks.
    pub fn new(dbc: &Dbc) -> Result<Self, CanError> {
        let handle = dbc.handle(excavator::ACTUATOR_COMMAND)?;
        let signal = |name| dbc.signal_handle(handle, name);
        let [boom, arm, bucket] = signal::JOINT_ANGLE_REFS;
        Ok(Self {
            handle,
            refs: [signal(boom)?, signal(arm)?, signal(bucket)?],
            enable: signal(signal::ENABLE)?,
        })
    }

    /// The message's handle.
    pub fn handle(&self) -> MessageHandle {
        self.handle
    }

    /// An encoder of the frames [`Self::encode`] makes (the same bytes), with the signals
    /// resolved once for a sender of one every millisecond: values `[boom, arm, bucket,
    /// enable]`.
    pub fn frame_encoder(&self, dbc: &Dbc) -> Result<FrameEncoder<4>, CanError> {
        let [boom, arm, bucket] = self.refs;
        FrameEncoder::new(dbc, self.handle, [boom, arm, bucket, self.enable])
    }

    /// The frame of joint angle references `refs_rad` and `Enable` = `enable`, with
    /// rolling counter `counter` (taken modulo the counter's range).
    pub fn encode(
        &self,
        dbc: &Dbc,
        refs_rad: [f64; 3],
        enable: f64,
        counter: u8,
    ) -> Result<CanFrame, CanError> {
        let values = [
            (self.refs[0], refs_rad[0]),
            (self.refs[1], refs_rad[1]),
            (self.refs[2], refs_rad[2]),
            (self.enable, enable),
        ];
        dbc.encode(self.handle, &values, counter)
    }

    /// The references (rad) and `Enable` of a decoded frame, or `None` when it is not an
    /// `ActuatorCommand`.
    pub fn decode(&self, decoded: &Decoded<'_>) -> Option<([f64; 3], f64)> {
        if decoded.handle() != self.handle {
            return None;
        }
        let [a, b, c] = self.refs.map(|s| decoded.get_handle(s));
        Some(([a?, b?, c?], decoded.get_handle(self.enable)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exc_messages::Header;

    const MS: u64 = 1_000_000;
    /// Half a raw step of the reference signals (0.0001 rad), plus rounding.
    const REF_TOLERANCE: f64 = 0.5e-4 + 1e-9;
    const REFS: [f64; 3] = [0.35, -1.9, -1.7];
    const MEASURED: [f64; 3] = [0.3, -1.85, -1.6];

    fn dbc() -> Dbc {
        Dbc::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/excavator.dbc"
        ))
        .expect("config/excavator.dbc loads")
    }

    fn lease(stamp_ns: u64, valid_until_ns: u64, enabled: bool) -> EnableLease {
        EnableLease {
            header: Header {
                stamp_ns,
                ..Default::default()
            },
            valid_until_ns,
            enabled,
        }
    }

    fn command(stamp_ns: u64, refs: [f64; 3]) -> JointCommand {
        JointCommand {
            header: Header {
                stamp_ns,
                ..Default::default()
            },
            joint_angle_ref_rad: refs,
            ..Default::default()
        }
    }

    /// A writer with an enabled lease over [0, 10 ms) and a command at 0.
    fn following(dbc: &Dbc) -> ActuatorWriter {
        let mut writer = ActuatorWriter::new(dbc, ActuatorConfig::default()).expect("writer");
        writer.set_measured(MEASURED);
        writer.set_lease(&lease(0, 10 * MS, true), 0);
        writer.set_command(&command(0, REFS), 0);
        writer
    }

    /// `(enable, refs, counter)` of an actuator frame.
    fn read(dbc: &Dbc, frame: &CanFrame) -> (f64, [f64; 3], u8) {
        let decoded = dbc.decode(frame).expect("decodes");
        assert_eq!(decoded.message().name(), excavator::ACTUATOR_COMMAND);
        let enable = decoded.get(signal::ENABLE).expect("Enable");
        let refs = signal::JOINT_ANGLE_REFS.map(|s| decoded.get(s).expect("ref"));
        (enable, refs, decoded.counter())
    }

    fn near(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= REF_TOLERANCE)
    }

    #[test]
    fn the_codec_writes_what_names_write_and_reads_only_commands() {
        let dbc = dbc();
        let codec = ActuatorCodec::new(&dbc).expect("codec");
        let frame = codec.encode(&dbc, REFS, ENABLE_FOLLOW, 5).expect("encodes");
        let by_name = [
            (signal::BOOM_ANGLE_REF, REFS[0]),
            (signal::ARM_ANGLE_REF, REFS[1]),
            (signal::BUCKET_ANGLE_REF, REFS[2]),
            (signal::ENABLE, ENABLE_FOLLOW),
        ];
        let named = dbc
            .encode(excavator::ACTUATOR_COMMAND, &by_name, 5)
            .expect("encodes");
        assert_eq!(frame, named);
        // The resolved encoder writes the same bytes, also for stops and every counter,
        // and refuses what `encode` refuses.
        let encoder = codec.frame_encoder(&dbc).expect("encoder");
        for counter in 0..20u8 {
            for enable in [ENABLE_FOLLOW, ENABLE_STOP] {
                let [a, b, c] = REFS.map(|r| r + 0.01 * f64::from(counter));
                assert_eq!(
                    encoder.encode([a, b, c, enable], counter).expect("encodes"),
                    codec
                        .encode(&dbc, [a, b, c], enable, counter)
                        .expect("encodes")
                );
            }
        }
        assert!(
            encoder
                .encode([f64::NAN, 0.0, 0.0, ENABLE_FOLLOW], 0)
                .is_err()
        );
        assert!(
            codec
                .encode(&dbc, [f64::NAN, 0.0, 0.0], ENABLE_FOLLOW, 0)
                .is_err()
        );
        let (refs, enable) = codec
            .decode(&dbc.decode(&frame).expect("decodes"))
            .expect("a command");
        assert!(near(refs, REFS));
        assert_eq!(enable, ENABLE_FOLLOW);
        // Any other message is not a command, whatever its layout.
        let other = dbc
            .messages()
            .iter()
            .find(|m| m.name() != excavator::ACTUATOR_COMMAND)
            .expect("another message");
        let values: Vec<(&str, f64)> = other
            .signals()
            .iter()
            .filter(|s| s.name() != other.counter_signal().name())
            .filter(|s| s.name() != other.checksum_signal().name())
            .map(|s| (s.name(), s.min().max(0.0).min(s.max())))
            .collect();
        let frame = dbc.encode(other.name(), &values, 0).expect("encodes");
        assert_eq!(codec.decode(&dbc.decode(&frame).expect("decodes")), None);
        // A DBC without the message is named in the error.
        let text = "VERSION \"\"\nBU_: A\nBO_ 1 Other: 8 A\n SG_ Counter : 0|4@1+ (1,0) [0|15] \"\" A\n SG_ Checksum : 56|8@1+ (1,0) [0|255] \"\" A\n";
        let bare = Dbc::parse(text, "bare.dbc").expect("a valid DBC");
        let err = ActuatorCodec::new(&bare).expect_err("no ActuatorCommand");
        assert!(
            err.to_string().contains(excavator::ACTUATOR_COMMAND),
            "{err}"
        );
    }

    #[test]
    fn follows_a_fresh_command_under_a_valid_lease() {
        let dbc = dbc();
        let mut writer = following(&dbc);
        let (frame, decision) = writer.frame(MS);
        assert_eq!(decision, Decision::Follow);
        let (enable, refs, _) = read(&dbc, &frame);
        assert!(excavator::is_enabled(enable));
        assert!(near(refs, REFS), "{refs:?}");
        assert_eq!(writer.stats().followed, 1);
        assert_eq!(writer.stats().stopped_total(), 0);
    }

    #[test]
    fn nothing_received_stops_with_no_lease_then_no_command() {
        let dbc = dbc();
        let mut writer = ActuatorWriter::new(&dbc, ActuatorConfig::default()).expect("writer");
        let (frame, decision) = writer.frame(0);
        assert_eq!(decision, Decision::Stop(StopReason::NoLease));
        // Nothing measured or followed yet: zeros.
        let (enable, refs, _) = read(&dbc, &frame);
        assert_eq!(enable, ENABLE_STOP);
        assert!(near(refs, [0.0; 3]), "{refs:?}");
        writer.set_lease(&lease(0, 5 * MS, true), 0);
        assert_eq!(writer.frame(MS).1, Decision::Stop(StopReason::NoCommand));
        assert_eq!(writer.stats().no_lease, 1);
        assert_eq!(writer.stats().no_command, 1);
    }

    #[test]
    fn lease_expiry_stops_in_the_first_call_at_valid_until() {
        let dbc = dbc();
        let mut writer = following(&dbc);
        writer.set_lease(&lease(0, 2 * MS, true), 0);
        writer.set_command(&command(2 * MS - 1, REFS), 2 * MS - 1);
        assert_eq!(writer.frame(2 * MS - 1).1, Decision::Follow);
        let (frame, decision) = writer.frame(2 * MS);
        assert_eq!(decision, Decision::Stop(StopReason::LeaseExpired));
        let (enable, refs, _) = read(&dbc, &frame);
        assert!(!excavator::is_enabled(enable));
        // Stop frames hold the measured angles, not the last followed references.
        assert!(near(refs, MEASURED), "{refs:?}");
        // A renewed lease resumes following.
        writer.set_lease(&lease(2 * MS, 4 * MS, true), 2 * MS);
        assert_eq!(writer.frame(2 * MS).1, Decision::Follow);
        assert_eq!(writer.stats().lease_expired, 1);
    }

    #[test]
    fn lease_reaching_past_the_horizon_is_clamped() {
        let dbc = dbc();
        let mut writer = following(&dbc);
        // Claims a whole second from its stamp at 1 ms; received at 3 ms. The horizon
        // (10 ms) runs from the stamp, the earlier of the two.
        writer.set_lease(&lease(MS, 1_000 * MS, true), 3 * MS);
        writer.set_command(&command(11 * MS - 1, REFS), 11 * MS - 1);
        assert_eq!(writer.frame(11 * MS - 1).1, Decision::Follow);
        assert_eq!(
            writer.frame(11 * MS).1,
            Decision::Stop(StopReason::LeaseExpired)
        );
        assert_eq!(writer.stats().leases_clamped, 1);
        // A lease stamped in the future is clamped from its reception instead.
        writer.set_lease(&lease(u64::MAX / 2, u64::MAX, true), 20 * MS);
        writer.set_command(&command(30 * MS - 1, REFS), 30 * MS - 1);
        assert_eq!(writer.frame(30 * MS - 1).1, Decision::Follow);
        assert_eq!(
            writer.frame(30 * MS).1,
            Decision::Stop(StopReason::LeaseExpired)
        );
    }

    #[test]
    fn disabled_lease_stops_even_before_valid_until() {
        let dbc = dbc();
        let mut writer = following(&dbc);
        writer.set_lease(&lease(0, 10 * MS, false), 0);
        let (frame, decision) = writer.frame(MS);
        assert_eq!(decision, Decision::Stop(StopReason::LeaseDisabled));
        assert_eq!(read(&dbc, &frame).0, ENABLE_STOP);
        assert_eq!(writer.stats().lease_disabled, 1);
    }

    #[test]
    fn stale_command_stops() {
        let dbc = dbc();
        let mut writer = following(&dbc);
        // Exactly the maximum age still follows; one ns more does not.
        assert_eq!(writer.frame(3 * MS).1, Decision::Follow);
        assert_eq!(
            writer.frame(3 * MS + 1).1,
            Decision::Stop(StopReason::StaleCommand)
        );
        // Received just now, but answering a state 5 ms old: stale too.
        writer.set_command(&command(MS, REFS), 6 * MS);
        assert_eq!(
            writer.frame(6 * MS).1,
            Decision::Stop(StopReason::StaleCommand)
        );
        assert_eq!(writer.stats().stale_command, 2);
    }

    #[test]
    fn a_command_answering_a_state_far_behind_the_newest_is_stale() {
        // Issue 13: a controller frozen for 200 ms answered its backlog of old states in
        // a burst on waking, and each answer was followed (its age was counted from its
        // reception). On a clock where reception says nothing (the answer arrives "now"),
        // the newest state decides.
        let dbc = dbc();
        let mut writer = following(&dbc);
        writer.set_state_stamp(200 * MS);
        writer.set_command(&command(10 * MS, REFS), 0);
        assert_eq!(writer.frame(0).1, Decision::Stop(StopReason::StaleCommand));
        // Exactly the maximum age behind still follows; the newest state's answer too.
        writer.set_command(&command(197 * MS, REFS), 0);
        assert_eq!(writer.frame(0).1, Decision::Follow);
        writer.set_command(&command(200 * MS, REFS), 0);
        assert_eq!(writer.frame(0).1, Decision::Follow);
        // An older state stamp never moves the newest back.
        writer.set_state_stamp(5 * MS);
        assert_eq!(writer.frame(0).1, Decision::Follow);
    }

    #[test]
    fn hold_stops_at_the_last_followed_refs_when_nothing_is_measured() {
        let dbc = dbc();
        let mut writer = ActuatorWriter::new(&dbc, ActuatorConfig::default()).expect("writer");
        writer.set_lease(&lease(0, 10 * MS, true), 0);
        writer.set_command(&command(0, REFS), 0);
        assert_eq!(writer.frame(0).1, Decision::Follow);
        let mut hold = command(MS, [0.0; 3]);
        hold.hold = true;
        writer.set_command(&hold, MS);
        let (frame, decision) = writer.frame(MS);
        assert_eq!(decision, Decision::Stop(StopReason::Hold));
        let (enable, refs, _) = read(&dbc, &frame);
        assert_eq!(enable, ENABLE_STOP);
        assert!(near(refs, REFS), "{refs:?}");
        assert_eq!(writer.stats().hold, 1);
    }

    #[test]
    fn nan_or_out_of_range_anywhere_stops() {
        let dbc = dbc();
        let mut writer = following(&dbc);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            writer.set_command(&command(0, [0.1, bad, -1.0]), 0);
            assert_eq!(writer.frame(0).1, Decision::Stop(StopReason::NotFinite));
        }
        writer.set_command(&command(0, [0.1, -1.0, 4.0]), 0);
        assert_eq!(writer.frame(0).1, Decision::Stop(StopReason::OutOfRange));
        // NaN measured angles are not used as stop references: zeros (nothing followed).
        writer.set_measured([f64::NAN, 0.0, 0.0]);
        writer.set_command(&command(0, [f64::NAN; 3]), 0);
        let (frame, decision) = writer.frame(0);
        assert_eq!(decision, Decision::Stop(StopReason::NotFinite));
        let (enable, refs, _) = read(&dbc, &frame);
        assert_eq!(enable, ENABLE_STOP);
        assert!(near(refs, [0.0; 3]), "{refs:?}");
        assert_eq!(writer.stats().not_finite, 4);
        assert_eq!(writer.stats().out_of_range, 1);
        assert_eq!(writer.stats().encode_failures, 0);
    }

    #[test]
    fn counter_rolls_over_every_frame_followed_or_not() {
        let dbc = dbc();
        let mut writer = following(&dbc);
        let counters: Vec<u8> = (0..40u64)
            .map(|k| {
                // Alternate follow and stop: the counter does not care.
                let now = if k % 2 == 0 { MS } else { 20 * MS };
                read(&dbc, &writer.frame(now).0).2
            })
            .collect();
        let expected: Vec<u8> = (0..40u8).map(|k| k % 16).collect();
        assert_eq!(counters, expected);
        assert_eq!(writer.stats().followed, 20);
        assert_eq!(writer.stats().lease_expired, 20);
        // 300 frames later (past the u8 wrap) the sequence is unbroken.
        let mut last = *counters.last().expect("frames");
        for _ in 0..300 {
            let counter = read(&dbc, &writer.frame(MS).0).2;
            assert_eq!(counter, (last + 1) % 16);
            last = counter;
        }
    }

    #[test]
    fn decoded_stop_frame_is_not_enabled() {
        let dbc = dbc();
        let mut writer = following(&dbc);
        let (frame, decision) = writer.frame(50 * MS);
        assert!(matches!(decision, Decision::Stop(_)));
        let decoded = dbc.decode(&frame).expect("decodes");
        let enable = decoded.get(signal::ENABLE).expect("Enable");
        assert_eq!(enable, ENABLE_STOP);
        assert!(!excavator::is_enabled(enable));
    }

    proptest::proptest! {
        /// Whatever arrives in whatever order: no panic, every frame decodes, and a
        /// frame follows exactly when the lease and the command allow it.
        #[test]
        fn any_inputs_never_panic_and_follow_only_when_allowed(
            events in proptest::collection::vec(
                (0u8..4, proptest::num::u64::ANY, proptest::num::u64::ANY, proptest::bool::ANY,
                 proptest::array::uniform3(proptest::num::f64::ANY)),
                1..60,
            )
        ) {
            let dbc = dbc();
            let mut writer = ActuatorWriter::new(&dbc, ActuatorConfig::default()).expect("writer");
            for (kind, a, b, flag, refs) in events {
                match kind {
                    0 => writer.set_lease(&lease(a, b, flag), a),
                    1 => {
                        let mut c = command(a, refs);
                        c.hold = flag;
                        writer.set_command(&c, b);
                    }
                    2 => writer.set_measured(refs),
                    _ => {
                        let expected = writer.decide(a);
                        let (frame, decision) = writer.frame(a);
                        proptest::prop_assert_eq!(decision, expected);
                        let (enable, sent, _) = read(&dbc, &frame);
                        proptest::prop_assert_eq!(excavator::is_enabled(enable), decision == Decision::Follow);
                        proptest::prop_assert!(sent.iter().all(|r| r.is_finite()));
                    }
                }
            }
            proptest::prop_assert_eq!(writer.stats().encode_failures, 0);
        }
    }

    #[test]
    fn config_defaults_and_refusals() {
        let config: ActuatorConfig = toml::from_str("").expect("empty table");
        assert_eq!(config, ActuatorConfig::default());
        assert_eq!(config.command_max_age_ns, 3_000_000);
        assert_eq!(config.max_lease_horizon_ns, 10_000_000);
        assert!(toml::from_str::<ActuatorConfig>("lease_grace_ns = 1").is_err());
        let dbc = dbc();
        for (config, key) in [
            (
                ActuatorConfig {
                    max_lease_horizon_ns: 20_000_000,
                    ..Default::default()
                },
                "max_lease_horizon_ns",
            ),
            (
                ActuatorConfig {
                    command_max_age_ns: 0,
                    ..Default::default()
                },
                "command_max_age_ns",
            ),
        ] {
            let error = ActuatorWriter::new(&dbc, config).expect_err("refused");
            assert!(error.to_string().contains(key), "{error}");
        }
    }
}
