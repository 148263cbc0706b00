//! The learned planner as a component (the planner process and `exc experiments` both
//! use it): the latest terrain features → the model → the cycle's plan, placed on the
//! ground the features describe; an invalid plan with the reason when there is none.

use exc_dmp::DmpConfig;
use exc_messages::{Header, Name, NominalPlan, TerrainFeatures};
use exc_policy::{Policy, Surface};

use crate::path::{input_of_features, plan_of, surface_of};

/// A documented bias of the features handed to the model (DESIGN §9 wrong-terrain).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FeatureBias {
    /// Added to the fitted ground's height under the plan (negative: the plan is made
    /// for ground that much deeper than it is; the features' trench depth, relative to
    /// that ground, is unchanged).
    pub ground_m: f64,
    /// Added to the slope angle.
    pub slope_rad: f64,
}

impl FeatureBias {
    /// The features as the planner is told them.
    pub fn apply(&self, features: &TerrainFeatures) -> TerrainFeatures {
        if *self == Self::default() {
            return *features;
        }
        let slope_rad = features.slope_rad + self.slope_rad;
        TerrainFeatures {
            slope_rad,
            line_slope: slope_rad.tan(),
            line_offset_m: features.line_offset_m + self.ground_m,
            ..*features
        }
    }
}

/// Plans each cycle from the latest valid features.
#[derive(Debug, Clone)]
pub struct LearnedPlanner {
    policy: Policy,
    dmp: DmpConfig,
    bias: FeatureBias,
    max_lowering_m: f64,
    latest: Option<TerrainFeatures>,
    first: Option<Surface>,
}

impl LearnedPlanner {
    /// A planner with `policy` (checked against `dmp` by the caller), the features'
    /// `bias` and no plan deeper than `max_lowering_m` below the first ground it saw.
    pub fn new(policy: Policy, dmp: DmpConfig, bias: FeatureBias, max_lowering_m: f64) -> Self {
        Self {
            policy,
            dmp,
            bias,
            max_lowering_m,
            latest: None,
            first: None,
        }
    }

    /// The latest features, as the planner was told them (biased).
    pub fn latest(&self) -> Option<&TerrainFeatures> {
        self.latest.as_ref()
    }

    /// Takes the features of a new scan.
    pub fn observe(&mut self, features: &TerrainFeatures) {
        let features = self.bias.apply(features);
        if features.valid && self.first.is_none() {
            self.first = Some(surface_of(&features));
        }
        self.latest = Some(features);
    }

    /// The plan of `cycle`; invalid (like `like`, with the reason) when the features are
    /// missing or invalid, the model refuses them, or the plan would go too deep.
    pub fn plan(&self, cycle: u64, like: &NominalPlan) -> NominalPlan {
        let invalid = |reason: &str| NominalPlan {
            cycle,
            valid: false,
            invalid_reason: Name::new(reason),
            ..*like
        };
        let features = match &self.latest {
            None => return invalid("no terrain features yet"),
            Some(f) if !f.valid => {
                return invalid(&format!("features: {}", f.invalid_reason.as_str()));
            }
            Some(f) => f,
        };
        let params = match self.policy.predict(&input_of_features(features)) {
            Ok(p) => p,
            Err(e) => return invalid(&format!("model: {e}")),
        };
        let surface = surface_of(features);
        if let Some(first) = &self.first {
            let down = first.z_at(params.start_x_m) - surface.z_at(params.start_x_m);
            if down > self.max_lowering_m {
                return invalid(&format!(
                    "{down:.2} m down, limit {:.2} m",
                    self.max_lowering_m
                ));
            }
        }
        let header = Header {
            source: Name::new("planner"),
            ..Default::default()
        };
        plan_of(
            &params,
            &surface,
            features.slope_rad,
            &self.dmp,
            header,
            cycle,
        )
        .unwrap_or_else(|e| invalid(&format!("plan: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ground_bias_lowers_the_ground_and_keeps_the_trench() {
        let features = TerrainFeatures {
            valid: true,
            slope_rad: 0.1,
            line_slope: 0.1f64.tan(),
            line_offset_m: -2.0,
            max_depth_m: -0.3,
            ..Default::default()
        };
        let biased = FeatureBias {
            ground_m: -0.4,
            slope_rad: 0.0,
        }
        .apply(&features);
        assert!((biased.line_offset_m + 2.4).abs() < 1e-12);
        assert_eq!(biased.max_depth_m, features.max_depth_m);
        assert!((biased.line_slope - features.line_slope).abs() < 1e-12);
        let tilted = FeatureBias {
            ground_m: 0.0,
            slope_rad: 0.2,
        }
        .apply(&features);
        assert!((tilted.line_slope.atan() - 0.3).abs() < 1e-12);
    }
}
