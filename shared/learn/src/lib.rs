//! Learning from operators (thesis §3, DESIGN §7): the simulated operators that stand in
//! for real operator logs (`exc demos`), and the way from logs to a dataset (`exc
//! dataset`): cycles segmented from ground contact to the tip 0.5 m above the ground,
//! normalised to 6.5 s and encoded as DMPs, with the terrain features seen before each
//! cycle, the expert force pattern and the operators' statistics.
//!
//! Nothing here does file I/O: logs come in as bytes, results go out as values.

pub mod dataset;
pub mod demo;
pub mod learned;
pub mod operator;

/// The learned planner (online planning lives in `exc-planning`; re-exported here for the
/// offline tools).
pub mod planner {
    pub use exc_planning::{FeatureBias, LearnedPlanner};
}

/// Why a demonstration or a dataset could not be made.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A setting, a configuration file or an input log (the text names it).
    #[error("{0}")]
    Input(String),
    /// The model's output makes no plan.
    #[error("{0}")]
    Planning(#[from] exc_planning::PlanningError),
    /// The plant failed.
    #[error("plant: {0}")]
    Plant(#[from] exc_plant::PlantError),
}
