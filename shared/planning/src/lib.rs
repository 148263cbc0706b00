//! Online planning (DESIGN §1, §7): what the planner process on the excavator computer
//! runs, without the simulator or the offline learning pipeline (those are `exc-plant`
//! and `exc-learn`, which build on this crate, not the other way round).
//!
//! * [`LearnedPlanner`] — the latest terrain features → the MLP (`exc-policy`) → the
//!   cycle's DMP plan on the ground the features describe ([`path`]: the way from the
//!   model's output to a plan, shared with the offline evaluation).
//! * [`TaughtPlanner`] — a taught path (a plan file) moved by how much the ground under
//!   its footprint has gone down since the first LiDAR scan.
//! * [`PlannerLoop`] — the process's logic: the current plan, the next one when the
//!   controller reports a cycle `Done`, a plan made as soon as features allow.
//!
//! No I/O except [`TaughtPlanner::load`] reading its plan file.

pub mod learned;
pub mod path;
mod planner_loop;
mod taught;

pub use learned::{FeatureBias, LearnedPlanner};
pub use planner_loop::{PlanSource, PlannerLoop};
pub use taught::TaughtPlanner;

/// The normalised cycle (s; thesis §3.2: the experts' mean, rounded).
pub const NORMALISED_S: f64 = 6.5;
/// Samples of a normalised path or force profile: every 50 ms over 6.5 s, both ends.
pub const PROFILE_SAMPLES: usize = 131;

/// Why a plan cannot be made or a planner built.
#[derive(Debug, thiserror::Error)]
pub enum PlanningError {
    /// The model's output does not make a DMP or a plan.
    #[error("{0}")]
    Model(String),
    /// A configuration file, a model card or a setting that cannot be used (the text
    /// names it).
    #[error("{0}")]
    Config(String),
    /// A taught plan file that cannot be used (the text names it).
    #[error("{0}")]
    TaughtPlan(String),
}
