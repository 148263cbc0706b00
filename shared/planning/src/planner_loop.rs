//! The planner process's logic: which plan is current and when the next one is made.

use exc_messages::{ControllerStatus, CyclePhase, LidarPoint, NominalPlan, TerrainFeatures};

use crate::{FeatureBias, LearnedPlanner, PlanningError, TaughtPlanner};

/// Where the plans come from.
#[derive(Debug, Clone)]
pub enum PlanSource {
    /// The learned planner, from the LiDAR features.
    Learned(Box<LearnedPlanner>),
    /// A taught path, moved with the ground the LiDAR scans.
    Taught(Box<TaughtPlanner>),
}

impl PlanSource {
    /// The taught plan of the JSON file `path` ([`TaughtPlanner::load`]).
    pub fn taught(path: &std::path::Path, max_lowering_m: f64) -> Result<Self, PlanningError> {
        Ok(Self::Taught(Box::new(TaughtPlanner::load(
            path,
            max_lowering_m,
        )?)))
    }

    /// The learned planner of the model card `model`, checked against the DMP settings
    /// of `config_dir/dmp.toml`, told the features with `bias`, never planning deeper than
    /// `max_lowering_m` below the first ground it saw.
    pub fn learned(
        config_dir: &std::path::Path,
        model: &std::path::Path,
        bias: FeatureBias,
        max_lowering_m: f64,
    ) -> Result<Self, PlanningError> {
        if !(max_lowering_m.is_finite() && max_lowering_m >= 0.0) {
            let text = format!("max lowering {max_lowering_m} m: must be finite and ≥ 0");
            return Err(PlanningError::Config(text));
        }
        let dmp_path = config_dir.join("dmp.toml");
        let dmp = exc_dmp::DmpConfig::load(&dmp_path)
            .map_err(|e| PlanningError::Config(format!("{}: {e}", dmp_path.display())))?;
        let shown = model.display();
        let policy = exc_policy::Policy::load(model).map_err(|e| {
            PlanningError::Config(format!("cannot load the planner's model {shown}: {e}"))
        })?;
        policy
            .check_dmp(dmp.tau_s, dmp.basis, dmp.gains.alpha_s)
            .map_err(|e| {
                PlanningError::Config(format!("{shown} does not fit {}: {e}", dmp_path.display()))
            })?;
        tracing::info!(model = %shown, trained_on = %policy.card.trained_on, "learned planner");
        Ok(Self::Learned(Box::new(LearnedPlanner::new(
            policy,
            dmp,
            bias,
            max_lowering_m,
        ))))
    }
}

/// The current plan and the rules for the next (DESIGN §1):
///
/// * The next cycle's plan is made when the controller reports the current one `Done`.
/// * Learned: without valid features there is no plan — an invalid plan says why, and as
///   soon as features allow, the plan follows (under a new cycle number: the controller
///   refuses a cycle once). A new reason for having none is published too.
/// * The process re-offers [`PlannerLoop::current`] periodically, so a controller that
///   starts or restarts late still gets it.
#[derive(Debug, Clone)]
pub struct PlannerLoop {
    source: PlanSource,
    current: NominalPlan,
}

impl PlannerLoop {
    /// The planner with its first plan (cycle 0) made.
    pub fn new(source: PlanSource) -> Self {
        let current = match &source {
            PlanSource::Learned(l) => l.plan(0, &NominalPlan::default()),
            PlanSource::Taught(t) => t.plan(0),
        };
        log_plan(&current);
        Self { source, current }
    }

    /// The current plan.
    pub fn current(&self) -> &NominalPlan {
        &self.current
    }

    /// True if the planner uses the LiDAR's points (taught plans follow the ground).
    pub fn wants_clouds(&self) -> bool {
        matches!(self.source, PlanSource::Taught(_))
    }

    /// A LiDAR scan (machine frame): taught plans follow the ground under them.
    pub fn on_cloud(&mut self, points: &[LidarPoint]) {
        if let PlanSource::Taught(t) = &mut self.source {
            t.observe(points.iter().map(|p| (f64::from(p.x_m), f64::from(p.z_m))));
        }
    }

    /// New terrain features: the plan to publish when one could not be made before and
    /// now can (or still cannot, for another reason).
    pub fn on_features(&mut self, features: &TerrainFeatures) -> Option<NominalPlan> {
        let PlanSource::Learned(l) = &mut self.source else {
            return None;
        };
        l.observe(features);
        if self.current.valid {
            return None;
        }
        let next = l.plan(self.current.cycle + 1, &self.current);
        if next.valid {
            self.current = next;
        } else if next.invalid_reason != self.current.invalid_reason {
            self.current.invalid_reason = next.invalid_reason;
        } else {
            return None;
        }
        log_plan(&self.current);
        Some(self.current)
    }

    /// The controller's status: the next cycle's plan when it reports the current one
    /// `Done`.
    pub fn on_status(&mut self, status: &ControllerStatus) -> Option<NominalPlan> {
        let done = status.phase == CyclePhase::Done && status.cycle == self.current.cycle;
        if !(done && self.current.valid) {
            return None;
        }
        let cycle = self.current.cycle + 1;
        self.current = match &self.source {
            PlanSource::Learned(l) => l.plan(cycle, &self.current),
            PlanSource::Taught(t) => t.plan(cycle),
        };
        log_plan(&self.current);
        Some(self.current)
    }
}

fn log_plan(plan: &NominalPlan) {
    if plan.valid {
        tracing::info!(
            cycle = plan.cycle,
            start_x_m = format!("{:.2}", plan.dims[0].start),
            start_z_m = format!("{:.2}", plan.dims[1].start),
            terrain_slope_deg = format!("{:.1}", plan.terrain_slope_rad.to_degrees()),
            "plan served"
        );
    } else {
        let reason = plan.invalid_reason.as_str();
        tracing::warn!(cycle = plan.cycle, reason, "no plan");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::taught::tests::taught;

    fn done(cycle: u64) -> ControllerStatus {
        ControllerStatus {
            cycle,
            phase: CyclePhase::Done,
            ..Default::default()
        }
    }

    #[test]
    fn a_learned_planner_without_valid_features_says_why_once_per_reason() {
        let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let model = config.join("planner/model.toml");
        let source = PlanSource::learned(&config, &model, FeatureBias::default(), 5.0).unwrap();
        let mut p = PlannerLoop::new(source);
        assert!(!p.wants_clouds());
        assert_eq!(
            p.current().invalid_reason.as_str(),
            "no terrain features yet"
        );
        let invalid = TerrainFeatures {
            valid: false,
            invalid_reason: exc_messages::Name::new("too few points"),
            ..Default::default()
        };
        let said = p.on_features(&invalid).unwrap();
        assert_eq!((said.cycle, said.valid), (0, false));
        assert_eq!(said.invalid_reason.as_str(), "features: too few points");
        assert_eq!(
            p.on_features(&invalid),
            None,
            "the same reason is not said again"
        );
        // A Done of an invalid plan's cycle makes no next plan.
        assert_eq!(p.on_status(&done(0)), None);
        let error = PlanSource::learned(
            &config,
            &config.join("none.toml"),
            FeatureBias::default(),
            5.0,
        )
        .unwrap_err()
        .to_string();
        assert!(error.contains("none.toml"), "{error}");
        let error =
            PlanSource::learned(&config, &model, FeatureBias::default(), f64::NAN).unwrap_err();
        assert!(error.to_string().contains("max lowering"), "{error}");
    }

    #[test]
    fn the_next_plan_follows_a_done_cycle_only() {
        let mut p = PlannerLoop::new(PlanSource::Taught(Box::new(TaughtPlanner::new(
            taught(),
            1.0,
        ))));
        assert_eq!(p.current().cycle, 0);
        assert!(p.wants_clouds());
        let digging = ControllerStatus {
            cycle: 0,
            phase: CyclePhase::Digging,
            ..Default::default()
        };
        assert_eq!(p.on_status(&digging), None);
        assert_eq!(p.on_status(&done(7)), None, "another cycle's Done");
        let ground: Vec<LidarPoint> = (0..50)
            .map(|i| LidarPoint {
                x_m: 5.0 + 0.06 * i as f32,
                z_m: -2.0,
                ..Default::default()
            })
            .collect();
        p.on_cloud(&ground);
        let next = p.on_status(&done(0)).unwrap();
        assert_eq!((next.cycle, next.valid), (1, true));
        // Done reported again (statuses repeat): no third plan.
        assert_eq!(p.on_status(&done(0)), None);
        // Features mean nothing to a taught planner.
        assert_eq!(p.on_features(&TerrainFeatures::default()), None);
    }
}
