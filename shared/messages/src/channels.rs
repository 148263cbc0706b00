//! The channels of the system: one name, one message type, one nominal rate each.
//!
//! A channel's iceoryx2 service name is `{prefix}/{channel}`; the prefix (default `exc`,
//! environment variable [`PREFIX_ENV`]) lets several process sets — tests, above all —
//! run side by side on one machine without seeing each other.

use std::fmt;
use std::marker::PhantomData;

use crate::{
    CanFrameBatch, ControllerStatus, EnableLease, ForceEstimate, Heartbeat, JointCommand,
    MachineState, Message, NominalPlan, RecorderStatus, SimGroundTruth, SupervisorRequest,
    SupervisorStatus, TerrainFeatures,
};

/// Environment variable that sets the service prefix of a process set.
pub const PREFIX_ENV: &str = "EXC_PREFIX";

/// Prefix used when [`PREFIX_ENV`] is not set.
pub const DEFAULT_PREFIX: &str = "exc";

/// A typed channel: its name and the rate it is published at in normal operation.
pub struct Channel<T> {
    /// Name below the prefix, e.g. `machine_state`.
    pub name: &'static str,
    /// Nominal publish rate; sizes subscriber buffers (one second's worth) and tells
    /// `exc topics` what to expect.
    pub rate_hz: f64,
    _type: PhantomData<fn() -> T>,
}

impl<T> Channel<T> {
    /// A channel called `name` carrying `T`. The system's channels are the constants
    /// below; this is for tests and tools that need a private one.
    pub const fn new(name: &'static str, rate_hz: f64) -> Self {
        Self {
            name,
            rate_hz,
            _type: PhantomData,
        }
    }
}

impl<T: Message> Channel<T> {
    /// The untyped description of this channel.
    pub fn info(&self) -> &'static ChannelInfo {
        // Cannot fail: every typed channel constant is listed in ALL (checked by a test).
        find(self.name).unwrap_or(&ALL[0])
    }
}

/// CAN frames from the machine (or the sim's shared-memory CAN bus) to the sensor driver.
pub const CAN_FROM_MACHINE: Channel<CanFrameBatch> = Channel::new("can/from_machine", 1000.0);
/// Actuator CAN frames from the sensor driver to the machine.
pub const CAN_TO_MACHINE: Channel<CanFrameBatch> = Channel::new("can/to_machine", 1000.0);
/// Decoded, checked machine state (sensor driver).
pub const MACHINE_STATE: Channel<MachineState> = Channel::new("machine_state", 1000.0);
/// Terrain features from the LiDAR fit.
pub const TERRAIN_FEATURES: Channel<TerrainFeatures> = Channel::new("terrain_features", 10.0);
/// Nominal plan for the next cycle (planner).
pub const NOMINAL_PLAN: Channel<NominalPlan> = Channel::new("nominal_plan", 1.0);
/// Joint references (controller).
pub const JOINT_COMMAND: Channel<JointCommand> = Channel::new("joint_command", 1000.0);
/// Observer estimate and modulator state (controller).
pub const FORCE_ESTIMATE: Channel<ForceEstimate> = Channel::new("force_estimate", 1000.0);
/// Cycle and phase (controller).
pub const CONTROLLER_STATUS: Channel<ControllerStatus> = Channel::new("controller/status", 100.0);
/// Requests to the supervisor (`exc reset`).
pub const SUPERVISOR_REQUEST: Channel<SupervisorRequest> = Channel::new("supervisor/request", 10.0);
/// Supervisor state and halt reason.
pub const SUPERVISOR_STATUS: Channel<SupervisorStatus> = Channel::new("supervisor/status", 100.0);
/// Enable lease for the sensor driver's actuator output.
pub const ENABLE_LEASE: Channel<EnableLease> = Channel::new("supervisor/enable", 1000.0);
/// Heartbeats of every process (many publishers, one channel).
pub const HEARTBEAT: Channel<Heartbeat> = Channel::new("heartbeat", 10.0);
/// Plant truth, for logs and evaluation only (sim).
pub const SIM_GROUND_TRUTH: Channel<SimGroundTruth> = Channel::new("sim/ground_truth", 1000.0);
/// The recorder's counts.
pub const RECORDER_STATUS: Channel<RecorderStatus> = Channel::new("recorder/status", 1.0);

/// The point cloud channel: a slice of [`crate::LidarPoint`] behind a
/// [`crate::PointCloudHeader`], so it is not a [`Channel`] of a fixed-size message.
pub const POINT_CLOUD_NAME: &str = "lidar/points";
/// Nominal scan rate of the LiDAR.
pub const POINT_CLOUD_RATE_HZ: f64 = 10.0;

/// Which message type a channel carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ChannelKind {
    /// [`CanFrameBatch`]
    CanFrameBatch,
    /// [`MachineState`]
    MachineState,
    /// Point cloud slice.
    PointCloud,
    /// [`TerrainFeatures`]
    TerrainFeatures,
    /// [`NominalPlan`]
    NominalPlan,
    /// [`JointCommand`]
    JointCommand,
    /// [`ForceEstimate`]
    ForceEstimate,
    /// [`ControllerStatus`]
    ControllerStatus,
    /// [`SupervisorRequest`]
    SupervisorRequest,
    /// [`SupervisorStatus`]
    SupervisorStatus,
    /// [`EnableLease`]
    EnableLease,
    /// [`Heartbeat`]
    Heartbeat,
    /// [`SimGroundTruth`]
    SimGroundTruth,
    /// [`RecorderStatus`]
    RecorderStatus,
}

/// A channel without its type parameter, for tools that handle every channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelInfo {
    /// Name below the prefix.
    pub name: &'static str,
    /// Nominal publish rate.
    pub rate_hz: f64,
    /// Message type.
    pub kind: ChannelKind,
}

const fn info<T>(channel: &Channel<T>, kind: ChannelKind) -> ChannelInfo {
    ChannelInfo {
        name: channel.name,
        rate_hz: channel.rate_hz,
        kind,
    }
}

/// Every channel of the contract.
pub const ALL: &[ChannelInfo] = &[
    info(&CAN_FROM_MACHINE, ChannelKind::CanFrameBatch),
    info(&CAN_TO_MACHINE, ChannelKind::CanFrameBatch),
    info(&MACHINE_STATE, ChannelKind::MachineState),
    ChannelInfo {
        name: POINT_CLOUD_NAME,
        rate_hz: POINT_CLOUD_RATE_HZ,
        kind: ChannelKind::PointCloud,
    },
    info(&TERRAIN_FEATURES, ChannelKind::TerrainFeatures),
    info(&NOMINAL_PLAN, ChannelKind::NominalPlan),
    info(&JOINT_COMMAND, ChannelKind::JointCommand),
    info(&FORCE_ESTIMATE, ChannelKind::ForceEstimate),
    info(&CONTROLLER_STATUS, ChannelKind::ControllerStatus),
    info(&SUPERVISOR_REQUEST, ChannelKind::SupervisorRequest),
    info(&SUPERVISOR_STATUS, ChannelKind::SupervisorStatus),
    info(&ENABLE_LEASE, ChannelKind::EnableLease),
    info(&HEARTBEAT, ChannelKind::Heartbeat),
    info(&SIM_GROUND_TRUTH, ChannelKind::SimGroundTruth),
    info(&RECORDER_STATUS, ChannelKind::RecorderStatus),
];

/// The channel called `name` (below the prefix).
pub fn find(name: &str) -> Option<&'static ChannelInfo> {
    ALL.iter().find(|channel| channel.name == name)
}

/// A validated service prefix.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ServicePrefix(String);

/// The prefix is empty, too long, or has a character outside `[A-Za-z0-9_.-]` and `/`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PrefixError(pub String);

impl fmt::Display for PrefixError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "service prefix {:?} is invalid: use 1-64 characters of A-Z a-z 0-9 _ . - /, \
             not starting or ending with /",
            self.0
        )
    }
}

impl std::error::Error for PrefixError {}

impl ServicePrefix {
    /// Checks and wraps `prefix`.
    pub fn new(prefix: &str) -> Result<Self, PrefixError> {
        let allowed = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-' | '/');
        let ok = !prefix.is_empty()
            && prefix.len() <= 64
            && prefix.chars().all(allowed)
            && !prefix.starts_with('/')
            && !prefix.ends_with('/')
            && !prefix.contains("//");
        if ok {
            Ok(Self(prefix.to_owned()))
        } else {
            Err(PrefixError(prefix.to_owned()))
        }
    }

    /// The prefix from [`PREFIX_ENV`], or [`DEFAULT_PREFIX`] when it is unset.
    pub fn from_env() -> Result<Self, PrefixError> {
        match std::env::var(PREFIX_ENV) {
            Ok(value) => Self::new(&value),
            Err(_) => Self::new(DEFAULT_PREFIX),
        }
    }

    /// The prefix text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Full service name of `channel`.
    pub fn service_name(&self, channel: &str) -> String {
        format!("{}/{channel}", self.0)
    }

    /// The channel name of `service`, if it lies under this prefix.
    pub fn channel_of<'a>(&self, service: &'a str) -> Option<&'a str> {
        service.strip_prefix(self.0.as_str())?.strip_prefix('/')
    }
}

impl Default for ServicePrefix {
    fn default() -> Self {
        Self(DEFAULT_PREFIX.to_owned())
    }
}

impl fmt::Display for ServicePrefix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl ChannelKind {
    /// Type name of the message, as in [`Message::TYPE_NAME`]; point clouds are
    /// `exc.PointCloud`.
    pub fn type_name(self) -> &'static str {
        crate::with_message_type!(self, T => T::TYPE_NAME, cloud => "exc.PointCloud")
    }
}

/// Runs `$body` with `$T` bound to the message type of a [`ChannelKind`], or `$cloud`
/// for the point cloud channel. Lets tools that handle every channel stay generic.
///
/// ```
/// use exc_messages::{channels::ChannelKind, with_message_type, Message};
/// let size = with_message_type!(ChannelKind::MachineState,
///     T => std::mem::size_of::<T>(), cloud => 0);
/// assert_eq!(size, std::mem::size_of::<exc_messages::MachineState>());
/// ```
#[macro_export]
macro_rules! with_message_type {
    ($kind:expr, $T:ident => $body:expr, cloud => $cloud:expr) => {{
        use $crate::channels::ChannelKind as __Kind;
        match $kind {
            __Kind::CanFrameBatch => {
                type $T = $crate::CanFrameBatch;
                $body
            }
            __Kind::MachineState => {
                type $T = $crate::MachineState;
                $body
            }
            __Kind::TerrainFeatures => {
                type $T = $crate::TerrainFeatures;
                $body
            }
            __Kind::NominalPlan => {
                type $T = $crate::NominalPlan;
                $body
            }
            __Kind::JointCommand => {
                type $T = $crate::JointCommand;
                $body
            }
            __Kind::ForceEstimate => {
                type $T = $crate::ForceEstimate;
                $body
            }
            __Kind::ControllerStatus => {
                type $T = $crate::ControllerStatus;
                $body
            }
            __Kind::SupervisorRequest => {
                type $T = $crate::SupervisorRequest;
                $body
            }
            __Kind::SupervisorStatus => {
                type $T = $crate::SupervisorStatus;
                $body
            }
            __Kind::EnableLease => {
                type $T = $crate::EnableLease;
                $body
            }
            __Kind::Heartbeat => {
                type $T = $crate::Heartbeat;
                $body
            }
            __Kind::SimGroundTruth => {
                type $T = $crate::SimGroundTruth;
                $body
            }
            __Kind::RecorderStatus => {
                type $T = $crate::RecorderStatus;
                $body
            }
            __Kind::PointCloud => $cloud,
        }
    }};
}
