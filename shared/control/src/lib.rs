//! The 1 kHz control component of exc (thesis §2.3–§3.3; DESIGN §4–§6): per machine-state
//! sample, check the state, estimate the bucket-tip force with the momentum observer,
//! compare it with the expert force pattern, bend the nominal DMP with the coupling of
//! eq. 3.2, and turn the tip pose into joint references by inverse kinematics.
//!
//! * [`Controller`] — the component the controller process wraps (and `exc sim` runs
//!   headless): [`Controller::set_plan`] at the start of a cycle, [`Controller::step`]
//!   once per sample. It holds, saying why, on an invalid state or plan.
//! * [`ControlConfig`] — `config/control.toml`.
//! * [`plan`] — a demonstrated path imitated into a `NominalPlan` message and back.
//! * [`reflex`] — the strike reflex: the machine's utilisation of its limits predicted
//!   from the estimate and the pressures; past its trigger the tip retracts at once.
//! * [`TransferConfig`] — between cycles, the load carried to the truck and poured, and
//!   the bucket returned to the next plan's start.
//!
//! What it is not: it does no I/O, reads no clock, and decides nothing about safety: the
//! supervisor (`exc-supervisor`) judges the estimate it publishes, and the sensor driver
//! alone writes actuator frames.

mod config;
mod controller;
mod controller_loop;
pub mod fill;
pub mod plan;
pub mod reflex;
mod transfer;

pub use config::{
    ControlConfig, FillConfig, Medium, ModulationConfig, PatternKind, PatternSource, ReflexConfig,
    StateChecks, Tracking,
};
pub use controller::{ControlMode, ControlOutput, ControlStats, Controller};
pub use controller_loop::{ControllerLoop, LoopOutput, STATUS_EVERY};
pub use exc_messages::CyclePhase;
pub use transfer::{PoseConfig, TransferConfig};

/// A configuration, plan or pattern the controller cannot use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// A configuration file or value is wrong.
    #[error("{origin}: {reason}")]
    Config {
        /// The file.
        origin: String,
        /// What is wrong, naming the key.
        reason: String,
    },
    /// A plan cannot be followed.
    #[error("plan refused: {0}")]
    Plan(String),
}
