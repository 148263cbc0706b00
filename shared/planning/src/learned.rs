//! The learned planner as a component (the planner process and `exc experiments` both
//! use it): the latest terrain features → the model → the cycle's plan, placed on the
//! ground the features describe, with the force pattern the model predicts for the same
//! features (issue 14) when it has one; an invalid plan with the reason when there is none.

use exc_dmp::DmpConfig;
use exc_messages::{FixedVec, Header, Name, NominalPlan, PlanPattern, TerrainFeatures};
use exc_policy::{Policy, Surface};

use crate::path::{input_of_features, plan_of, surface_of};

// A plan carries every sample a model may predict.
const _: () = assert!(exc_policy::PATTERN_MAX_SAMPLES == exc_messages::PATTERN_MAX_SAMPLES);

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
        // The profile as the line: raised by ground_m, tilted about x = 0 by the slope's
        // change.
        let tilt = slope_rad.tan() - features.slope_rad.tan();
        let mut profile = features.profile;
        let p = &features.profile;
        for (k, z) in profile.z_m.as_mut_slice().iter_mut().enumerate() {
            *z += self.ground_m + tilt * (p.x0_m + k as f64 * p.step_m);
        }
        TerrainFeatures {
            slope_rad,
            line_slope: slope_rad.tan(),
            line_offset_m: features.line_offset_m + self.ground_m,
            profile,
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
            from_features: false,
            features_stamp_ns: 0,
            ground: exc_messages::GroundProfile::default(),
            ..*like
        };
        let features = match &self.latest {
            None => return invalid("no terrain features yet"),
            Some(f) if !f.valid => {
                return invalid(&format!("features: {}", f.invalid_reason.as_str()));
            }
            Some(f) => f,
        };
        let input = input_of_features(features);
        let params = match self.policy.predict(&input) {
            Ok(p) => p,
            Err(e) => return invalid(&format!("model: {e}")),
        };
        let pattern = match self.policy.predict_pattern(&input) {
            Ok(Some(p)) => match plan_pattern(&p) {
                Ok(p) => p,
                Err(e) => return invalid(&format!("model's pattern: {e}")),
            },
            Ok(None) => PlanPattern::default(),
            Err(e) => return invalid(&format!("model's pattern: {e}")),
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
        .map(|plan| NominalPlan {
            pattern,
            from_features: true,
            features_stamp_ns: features.header.stamp_ns,
            ground: features.profile,
            ..plan
        })
        .unwrap_or_else(|e| invalid(&format!("plan: {e}")))
    }
}

/// A predicted pattern (evenly spaced from 0) as a plan carries it.
fn plan_pattern(p: &[(f64, f64, f64)]) -> Result<PlanPattern, String> {
    let step_s = p.get(1).map_or(0.0, |s| s.0);
    let mean: Vec<f64> = p.iter().map(|s| s.1).collect();
    let sd: Vec<f64> = p.iter().map(|s| s.2).collect();
    Ok(PlanPattern {
        step_s,
        mean_n: FixedVec::from_slice(&mean).map_err(|e| e.to_string())?,
        sd_n: FixedVec::from_slice(&sd).map_err(|e| e.to_string())?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ground_bias_lowers_the_ground_and_keeps_the_trench() {
        // The profile on the line, 0.5 m cells from 5 m.
        let line = |x: f64| 0.1f64.tan() * x - 2.0;
        let cells: Vec<f64> = (0..10).map(|k| line(5.0 + 0.5 * k as f64)).collect();
        let features = TerrainFeatures {
            valid: true,
            slope_rad: 0.1,
            line_slope: 0.1f64.tan(),
            line_offset_m: -2.0,
            max_depth_m: -0.3,
            profile: exc_messages::GroundProfile {
                x0_m: 5.0,
                step_m: 0.5,
                z_m: FixedVec::from_slice(&cells).unwrap(),
                observed: FixedVec::default(),
            },
            ..Default::default()
        };
        // The profile moves with the line: the planner is told one ground.
        let on_line = |f: &TerrainFeatures| {
            (0..10).all(|k| {
                let x = 5.0 + 0.5 * k as f64;
                (f.profile.z_at(x).unwrap() - (f.line_slope * x + f.line_offset_m)).abs() < 1e-9
            })
        };
        assert!(on_line(&features));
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
        assert!(on_line(&biased) && on_line(&tilted));
    }

    #[test]
    fn the_shipped_model_s_plans_carry_the_pattern_of_their_terrain() {
        let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let policy = Policy::load(&config.join("planner/model.toml")).unwrap();
        let dmp = DmpConfig::load(&config.join("dmp.toml")).unwrap();
        let mut planner = LearnedPlanner::new(policy, dmp, FeatureBias::default(), 5.0);
        let ground = |slope_deg: f64| {
            let slope_rad = f64::to_radians(slope_deg);
            TerrainFeatures {
                header: Header {
                    stamp_ns: 1_000_000 + slope_deg as u64,
                    ..Default::default()
                },
                valid: true,
                slope_rad,
                line_slope: slope_rad.tan(),
                line_offset_m: -2.0,
                max_depth_m: 0.0,
                gaussian_sigma_m: 1.0,
                gaussian_center_m: 7.0,
                profile: exc_messages::GroundProfile {
                    x0_m: 4.5,
                    step_m: 0.25,
                    z_m: FixedVec::from_slice(
                        &(0..27)
                            .map(|k| slope_rad.tan() * (4.5 + 0.25 * k as f64) - 2.0)
                            .collect::<Vec<_>>(),
                    )
                    .unwrap(),
                    observed: FixedVec::default(),
                },
                ..Default::default()
            }
        };
        let mut peaks = Vec::new();
        for slope_deg in [0.0, 30.0] {
            planner.observe(&ground(slope_deg));
            let plan = planner.plan(1, &NominalPlan::default());
            assert!(plan.valid, "{}", plan.invalid_reason.as_str());
            // The plan names the terrain it was made for, and carries its ground.
            assert!(plan.from_features);
            assert_eq!(plan.ground, ground(slope_deg).profile);
            assert_eq!(plan.features_stamp_ns, 1_000_000 + slope_deg as u64);
            let p = &plan.pattern;
            // Every 50 ms over the normalised 6.5 s cut, as the experts' patterns.
            assert_eq!((p.mean_n.len(), p.sd_n.len()), (131, 131));
            assert!((p.step_s - 0.05).abs() < 1e-9, "{}", p.step_s);
            let peak = p.mean_n.as_slice().iter().copied().fold(0.0, f64::max);
            let sd = p.sd_n.as_slice()[65];
            println!(
                "{slope_deg}°: peak {:.0} kN, mid-cut sd {:.0} kN",
                peak / 1e3,
                sd / 1e3
            );
            assert!((60e3..250e3).contains(&peak), "{peak}");
            assert!(sd > 1e3 && sd < 0.5 * peak, "{sd}");
            peaks.push(peak);
        }
        // The experts pull harder on flat ground than up a 30° slope (patterns.toml:
        // 135 kN against ≈ 100 kN at the peak).
        assert!(peaks[0] > peaks[1] + 10e3, "{peaks:?}");
    }
}
