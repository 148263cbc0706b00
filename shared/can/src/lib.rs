//! CAN for exc: the DBC codec the sensor driver and the simulator share (DESIGN §1, §8,
//! §10).
//!
//! * [`Dbc`] loads and validates a DBC file (`config/excavator.dbc`) with can-dbc, which
//!   only parses; the signal packing is here: Intel and Motorola layouts, 1–64 bits,
//!   signed and unsigned, factor and offset, range checks.
//! * [`Dbc::encode`] turns physical values into a [`CanFrame`](exc_messages::CanFrame)
//!   with its rolling counter and CRC-8/SAE-J1850 checksum ([`crc`]); [`Dbc::decode`]
//!   checks length and checksum and returns the physical values without allocating.
//! * [`CounterCheck`] / [`CounterChecks`] apply the rolling-counter rule per message;
//!   [`ErrorWindow`] decides when errors are "beyond the tolerated window".
//! * [`excavator`] names the messages and signals of the excavator's bus.
//! * [`StateDecoder`] turns one step's sensor frames into a
//!   [`MachineState`](exc_messages::MachineState): counters, checksums, freshness, ranges
//!   and the IMU-to-joint conversion (the logic of the sensor-driver process).
//!
//! * [`ActuatorWriter`] builds every `ActuatorCommand` frame: it follows the controller's
//!   references only under a valid enable lease (DESIGN §10), else writes stop frames.
//! * [`DriverGate`] is the sensor driver's logic whole: frames to states (deduplicating
//!   lockstep steps), leases and commands to actuator frames, stop frames on halts,
//!   silence and late leases; [`DriverConfig`] builds it from `sensor-driver.toml`.
//! * [`source`]: the [`FrameSource`] trait and its backends, [`CandumpReplay`] (candump
//!   logs, parsed with the `socketcan` crate) and [`SocketCanSource`] (a Linux SocketCAN
//!   interface).
//!
//! Not here: the iceoryx2 CAN channel of the simulator (this crate does not depend on
//! the bus), clocks, and what a process does with invalid data (the supervisor decides
//! that).
//!
//! ```
//! use exc_can::{Dbc, CounterCheck, CounterStatus};
//!
//! let dbc = Dbc::parse(r#"
//! VERSION ""
//! BS_:
//! BU_: Imu Driver
//! BO_ 2365526144 ImuBoom: 8 Imu
//!  SG_ Angle : 0|16@1- (0.0001,0) [-3.1416|3.1416] "rad" Driver
//!  SG_ Counter : 48|4@1+ (1,0) [0|15] "" Driver
//!  SG_ Checksum : 56|8@1+ (1,0) [0|255] "" Driver
//! "#, "example.dbc")?;
//!
//! let frame = dbc.encode("ImuBoom", &[("Angle", 0.5)], 7)?;
//! assert_eq!((frame.id, frame.extended), (0x0CFF_1080, true));
//!
//! let decoded = dbc.decode(&frame)?;
//! let angle = decoded.get("Angle").ok_or("no Angle")?;
//! assert!((angle - 0.5).abs() <= 0.5e-4); // within half a step of 1e-4 rad
//! let mut counter = CounterCheck::new(decoded.message().counter_modulus());
//! assert_eq!(counter.check(decoded.counter()), CounterStatus::First);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod actuator;
mod counter;
pub mod crc;
mod dbc;
mod error;
pub mod excavator;
pub mod gate;
mod signal;
pub mod source;
pub mod state;

pub use actuator::{
    ActuatorCodec, ActuatorConfig, ActuatorError, ActuatorStats, ActuatorWriter, Decision,
    MAX_DEADLINE_NS, StopReason,
};
pub use counter::{CounterCheck, CounterChecks, CounterStatus, ErrorWindow};
pub use dbc::{
    CHECKSUM_SIGNAL, COUNTER_SIGNAL, Dbc, Decoded, FrameEncoder, MAX_SIGNALS, Message,
    MessageHandle, MessageKey, SignalHandle, SignalKey,
};
pub use error::{CanError, DbcError};
pub use gate::{DriverConfig, DriverConfigError, DriverGate, GateStats, LEASE_WAIT_NS, Send};
pub use signal::{ByteOrder, Signal};
pub use source::{
    Batch, CandumpReplay, FrameBackend, FrameSource, Polled, ReplayConfig, ReplayStats,
    SocketCanSource, SocketStats, SourceError,
};
pub use state::{
    ErrorWindowConfig, MessageClassConfig, RangeLimits, STATE_SOURCE, StateDecoder,
    StateDecoderConfig, StateDecoderError,
};
