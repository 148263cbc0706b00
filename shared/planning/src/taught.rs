//! A taught path served as the plan of every cycle, moved with the ground.

use std::path::Path;

use exc_control::plan::{shifted_up, surface_z_m};
use exc_messages::{Name, NominalPlan};

use crate::PlanningError;

/// Serves a taught plan: cycle 0 as it is; each next one moved by how much the ground
/// under its footprint has gone down since the first LiDAR scan, and invalid (the machine
/// waits) once that is more than `max_lowering_m`, or before any scan.
#[derive(Debug, Clone)]
pub struct TaughtPlanner {
    taught: NominalPlan,
    max_lowering_m: f64,
    /// The ground under the footprint at the first scan, and at the latest.
    first_z: Option<f64>,
    latest_z: Option<f64>,
}

impl TaughtPlanner {
    /// Serves `taught`, never lowered more than `max_lowering_m`.
    pub fn new(taught: NominalPlan, max_lowering_m: f64) -> Self {
        Self {
            taught,
            max_lowering_m,
            first_z: None,
            latest_z: None,
        }
    }

    /// The taught plan of a JSON file (a `NominalPlan`, as `exc run` writes it for the
    /// scenario's taught path); the file and what is wrong with it are named.
    pub fn load(path: &Path, max_lowering_m: f64) -> Result<Self, PlanningError> {
        let error =
            |detail: String| PlanningError::TaughtPlan(format!("{}: {detail}", path.display()));
        let text = std::fs::read_to_string(path).map_err(|e| error(e.to_string()))?;
        let taught: NominalPlan = serde_json::from_str(&text).map_err(|e| error(e.to_string()))?;
        if !taught.valid {
            return Err(error("the taught plan is marked invalid".into()));
        }
        Ok(Self::new(taught, max_lowering_m))
    }

    /// The taught plan as given.
    pub fn taught(&self) -> &NominalPlan {
        &self.taught
    }

    /// A LiDAR scan's points `(x, z)` (machine frame): the ground under the footprint.
    pub fn observe(&mut self, points: impl IntoIterator<Item = (f64, f64)>) {
        let (from, to) = (self.taught.dims[0].start, self.taught.dims[0].goal);
        if let Some(z) = surface_z_m(points, from, to) {
            self.first_z.get_or_insert(z);
            self.latest_z = Some(z);
        }
    }

    /// The plan of `cycle` (cycle 0: the taught plan as it is).
    pub fn plan(&self, cycle: u64) -> NominalPlan {
        if cycle == 0 {
            return self.taught;
        }
        let invalid = |reason: String| NominalPlan {
            cycle,
            valid: false,
            invalid_reason: Name::new(&reason),
            ..self.taught
        };
        match (self.first_z, self.latest_z) {
            (Some(first), Some(now)) if first - now > self.max_lowering_m => invalid(format!(
                "{:.2} m down, limit {:.2} m",
                first - now,
                self.max_lowering_m
            )),
            (Some(first), Some(now)) => NominalPlan {
                cycle,
                ..shifted_up(&self.taught, now - first)
            },
            _ => invalid("no LiDAR scan of the ground under the plan".into()),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A valid taught plan from x 8 m to 5 m.
    pub(crate) fn taught() -> NominalPlan {
        let mut plan = NominalPlan {
            valid: true,
            ..Default::default()
        };
        plan.dims[0].start = 8.0;
        plan.dims[0].goal = 5.0;
        plan.dims[1].start = -1.0;
        plan.dims[1].goal = -1.2;
        plan
    }

    fn ground(z: f64) -> Vec<(f64, f64)> {
        (0..50)
            .map(|i| (5.0 + 3.0 * f64::from(i) / 49.0, z))
            .collect()
    }

    #[test]
    fn each_cycle_follows_the_ground_down_to_the_limit() {
        let mut t = TaughtPlanner::new(taught(), 1.0);
        assert_eq!(t.plan(0), taught());
        assert!(!t.plan(1).valid, "no scan yet");
        t.observe(ground(-2.0));
        t.observe(ground(-2.4));
        let next = t.plan(1);
        assert!(next.valid);
        assert!((next.dims[1].start - (-1.4)).abs() < 1e-12);
        assert!((next.dims[1].goal - (-1.6)).abs() < 1e-12);
        assert_eq!(next.dims[0].start, 8.0, "x unchanged");
        t.observe(ground(-3.1));
        let deep = t.plan(2);
        assert!(!deep.valid);
        assert!(
            deep.invalid_reason.as_str().contains("1.10 m down"),
            "{:?}",
            deep.invalid_reason
        );
    }

    #[test]
    fn a_plan_file_is_read_or_named_in_the_error() {
        let dir = std::env::temp_dir().join(format!("exc-taught-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("taught.json");
        std::fs::write(&file, serde_json::to_string(&taught()).unwrap()).unwrap();
        assert_eq!(TaughtPlanner::load(&file, 1.0).unwrap().taught(), &taught());
        std::fs::write(&file, "{\"cycle\": 1").unwrap();
        let error = TaughtPlanner::load(&file, 1.0).unwrap_err().to_string();
        assert!(error.contains("taught.json"), "{error}");
        let invalid = NominalPlan {
            valid: false,
            ..taught()
        };
        std::fs::write(&file, serde_json::to_string(&invalid).unwrap()).unwrap();
        let error = TaughtPlanner::load(&file, 1.0).unwrap_err().to_string();
        assert!(error.contains("invalid"), "{error}");
        let error = TaughtPlanner::load(&dir.join("none.json"), 1.0)
            .unwrap_err()
            .to_string();
        assert!(error.contains("none.json"), "{error}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
