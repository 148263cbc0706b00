//! The message contract of exc: every type that crosses a process boundary, and the
//! names of the channels that carry them.
//!
//! Each message is `#[repr(C)]`, fixed-size and [`ZeroCopySend`], so iceoryx2 moves it
//! through shared memory without serialisation; point clouds are the one exception and
//! travel as an iceoryx2 slice of [`LidarPoint`] behind a [`PointCloudHeader`]. Every
//! message starts with a [`Header`] `{seq, stamp_ns, source}`; the stamp comes from the
//! run's clock (wall-clock monotonic in `realtime`, sim time in `lockstep`), never from a
//! component. All quantities are SI and the unit is in the field name.
//!
//! The same types serialise to JSON (serde) with a JSON Schema (schemars) for the MCAP
//! log, so a recorded channel reads exactly like the struct that was sent.
//!
//! This crate depends on nothing else of ours (DESIGN §2); the channel table is in
//! [`channels`].
//!
//! ```
//! use exc_messages::{channels, Message, MachineState};
//! let mut state = MachineState::default();
//! state.joint_angle_rad = [0.3, -1.2, -0.8];
//! assert_eq!(MachineState::TYPE_NAME, "exc.MachineState");
//! assert_eq!(channels::MACHINE_STATE.name, "machine_state");
//! ```

pub mod channels;
mod erased;
mod fixed;
mod types;

pub use erased::{ErasedMessage, Sample};
pub use fixed::{CapacityError, FixedVec, NAME_CAPACITY, Name};
pub use iceoryx2::prelude::ZeroCopySend;
pub use types::*;

use schemars::JsonSchema;
use serde::Serialize;
use serde::de::DeserializeOwned;

/// A fixed-size message of the contract.
pub trait Message:
    Copy
    + std::fmt::Debug
    + Default
    + ZeroCopySend
    + Serialize
    + DeserializeOwned
    + JsonSchema
    + Send
    + 'static
{
    /// The type's name in logs and in iceoryx2's type check, e.g. `exc.MachineState`.
    const TYPE_NAME: &'static str;

    /// The common header.
    fn header(&self) -> &Header;

    /// The common header, to stamp before sending.
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! impl_message {
    ($($ty:ident),* $(,)?) => {
        $(
            impl Message for $ty {
                const TYPE_NAME: &'static str = concat!("exc.", stringify!($ty));
                fn header(&self) -> &Header {
                    &self.header
                }
                fn header_mut(&mut self) -> &mut Header {
                    &mut self.header
                }
            }
        )*
    };
}

impl_message!(
    CanFrameBatch,
    MachineState,
    TerrainFeatures,
    NominalPlan,
    JointCommand,
    ForceEstimate,
    ControllerStatus,
    SupervisorRequest,
    SupervisorStatus,
    EnableLease,
    Heartbeat,
    SimGroundTruth,
    RecorderStatus,
);

#[cfg(test)]
mod tests;
