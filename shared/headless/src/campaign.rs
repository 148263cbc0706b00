//! A randomized campaign (`exc experiments --campaign N`): cases drawn from the
//! distributions of `config/campaign.toml` — family (flat, slope, biased plan, buried
//! obstacle), medium with its soil parameters, slope, roughness, plan depth error,
//! obstacle — each one world that every mode digs from the same seed.
//!
//! A case is a function of its seed alone ([`Campaign::case`]): case `i` of a campaign
//! starting at seed `S` is the case of seed `S + i`, whatever N, so a campaign's slices
//! can be run anywhere and a case can be rerun by its seed.
//!
//! Every range is checked at load against what the plant accepts (the soil loader's and
//! the scenario's ranges): a distribution that would draw a world the plant refuses is an
//! error naming its key, not a failed case hours later.

use std::collections::BTreeMap;
use std::path::Path;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use exc_plant::soil::SoilPreset;

/// A campaign file that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CampaignError {
    /// Unreadable or malformed.
    #[error("{origin}: {reason}")]
    File {
        /// The file.
        origin: String,
        /// What is wrong.
        reason: String,
    },
    /// A range the plant does not accept, or an empty or inverted one.
    #[error("{origin}: `{key}` = {value}: {reason}")]
    Range {
        /// The file.
        origin: String,
        /// The key.
        key: String,
        /// Its value as written.
        value: String,
        /// What is allowed.
        reason: String,
    },
}

/// A closed interval `[lo, hi]` to draw uniformly from.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(try_from = "[f64; 2]", into = "[f64; 2]")]
pub struct Range {
    /// Lower end.
    pub lo: f64,
    /// Upper end (≥ `lo`; equal: a fixed value).
    pub hi: f64,
}

impl TryFrom<[f64; 2]> for Range {
    type Error = String;
    fn try_from([lo, hi]: [f64; 2]) -> Result<Self, String> {
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(format!("[{lo}, {hi}] is not finite"));
        }
        if lo > hi {
            return Err(format!("[{lo}, {hi}] is inverted (lower end first)"));
        }
        Ok(Self { lo, hi })
    }
}

impl From<Range> for [f64; 2] {
    fn from(r: Range) -> Self {
        [r.lo, r.hi]
    }
}

impl Range {
    fn draw(self, rng: &mut ChaCha8Rng) -> f64 {
        if self.hi > self.lo {
            rng.random_range(self.lo..=self.hi)
        } else {
            self.lo
        }
    }

    /// Whether every value of the range lies in `[lo, hi]`.
    fn within(self, lo: f64, hi: f64) -> bool {
        self.lo >= lo && self.hi <= hi
    }

    /// Whether `x` lies in the range.
    pub fn contains(self, x: f64) -> bool {
        (self.lo..=self.hi).contains(&x)
    }
}

/// The four case families the table groups by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    /// Flat ground, the plan made for it.
    Flat,
    /// Ground sloping up away from the machine.
    Slope,
    /// Flat ground, the plan made for ground higher or lower than it is.
    Biased,
    /// Flat ground with a buried pipe or boulder.
    Obstacle,
}

impl Family {
    /// Every family, in table order.
    pub const ALL: [Family; 4] = [
        Family::Flat,
        Family::Slope,
        Family::Biased,
        Family::Obstacle,
    ];

    /// `flat`, `slope`, `biased`, `obstacle` (DESIGN §14).
    pub fn name(self) -> &'static str {
        match self {
            Family::Flat => "flat",
            Family::Slope => "slope",
            Family::Biased => "biased",
            Family::Obstacle => "obstacle",
        }
    }
}

/// One medium of the campaign: a preset of `config/soil.toml` with its strength and
/// density drawn around it.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Medium {
    /// The preset it perturbs (`clay`, `gravel`, `sand`); also what the controller is told
    /// the medium is (its pattern scale).
    pub preset: String,
    /// Relative frequency.
    pub weight: f64,
    /// Cohesion c, Pa. Adhesion and the loose soil's cohesion keep the preset's ratio to it.
    pub cohesion_pa: Range,
    /// Internal friction φ, degrees. The soil–tool friction keeps the preset's δ/φ.
    pub internal_friction_deg: Range,
    /// Bank density, kg/m³.
    pub density_kg_per_m3: Range,
}

/// The terrain's distributions.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainDraw {
    /// Seeded surface roughness, every family, m.
    pub roughness_m: Range,
    /// The slope family's ground slope, degrees (rising away from the machine).
    pub slope_deg: Range,
    /// Where the slope begins, m from the boom foot.
    pub slope_start_x_m: Range,
}

/// The biased family's error.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlanDraw {
    /// How much deeper the plan's ground is than the real one, m (positive: the plan
    /// cuts too deep; negative: too shallow).
    pub depth_error_m: Range,
    /// Smaller errors are redrawn: the family is about plans that are wrong.
    pub min_abs_depth_error_m: f64,
}

/// The obstacle family's distributions.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleDraw {
    /// Relative frequency of each kind (`pipe`, `boulder`).
    pub kinds: BTreeMap<String, f64>,
    /// Depth of its top below the surface, m.
    pub depth_m: Range,
    /// Its centre along the cut, m from the boom foot.
    pub x_m: Range,
    /// Bedding stiffness, N/m.
    pub stiffness_n_per_m: Range,
    /// Pipe radius, m.
    pub pipe_radius_m: Range,
    /// Boulder length along the cut, m.
    pub boulder_length_m: Range,
    /// Boulder height, m.
    pub boulder_height_m: Range,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct CampaignFile {
    base_scenario: String,
    slope_trajectory: String,
    families: BTreeMap<Family, f64>,
    media: BTreeMap<String, Medium>,
    terrain: TerrainDraw,
    plan: PlanDraw,
    obstacle: ObstacleDraw,
}

/// The campaign's distributions, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Campaign {
    /// The scenario every case starts from (sensors, supervisor, terrain extent).
    pub base_scenario: String,
    /// The taught path whose start the slope family's arm starts at.
    pub slope_trajectory: String,
    families: Vec<(Family, f64)>,
    media: Vec<(String, Medium)>,
    /// Terrain distributions.
    pub terrain: TerrainDraw,
    /// Plan-error distribution.
    pub plan: PlanDraw,
    /// Obstacle distributions.
    pub obstacle: ObstacleDraw,
}

/// A buried obstacle of a case.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseObstacle {
    /// `pipe` or `boulder`.
    pub kind: String,
    /// Depth of its top below the surface, m.
    pub depth_m: f64,
    /// Centre along x, m.
    pub x_m: f64,
    /// Bedding stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Pipe radius, m (pipes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub radius_m: Option<f64>,
    /// Boulder length and height, m (boulders).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub length_m: Option<f64>,
    /// Boulder height, m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height_m: Option<f64>,
}

/// One drawn world.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Case {
    /// The seed it was drawn from, and the seed of its noise and roughness.
    pub seed: u64,
    /// Its family.
    pub family: Family,
    /// The medium's name in the campaign (`clay`, `stiff-clay`, ...).
    pub medium: String,
    /// The preset it perturbs (and the controller is told).
    pub preset: String,
    /// Drawn cohesion, Pa.
    pub cohesion_pa: f64,
    /// Drawn internal friction, degrees.
    pub internal_friction_deg: f64,
    /// Drawn bank density, kg/m³.
    pub density_kg_per_m3: f64,
    /// Ground slope, degrees.
    pub slope_deg: f64,
    /// Where the slope begins, m.
    pub slope_start_x_m: f64,
    /// Surface roughness, m.
    pub roughness_m: f64,
    /// Plan depth error, m (positive: the plan cuts too deep).
    pub plan_depth_error_m: f64,
    /// The buried obstacle, if any.
    pub obstacle: Option<CaseObstacle>,
}

fn pick<'a, T>(items: &'a [(T, f64)], rng: &mut ChaCha8Rng) -> &'a T {
    let total: f64 = items.iter().map(|(_, w)| w).sum();
    let mut u = rng.random_range(0.0..total);
    for (item, w) in items {
        if u < *w {
            return item;
        }
        u -= w;
    }
    // Rounding at the top end: the last item with weight.
    &items[items.len() - 1].0
}

impl Campaign {
    /// Reads and checks a campaign file.
    pub fn load(path: &Path) -> Result<Self, CampaignError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| CampaignError::File {
            origin: origin.clone(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Parses and checks a campaign from TOML text (`origin` names it in errors).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, CampaignError> {
        let file: CampaignFile = toml::from_str(text).map_err(|e| CampaignError::File {
            origin: origin.to_owned(),
            reason: e.to_string().trim_end().replace('\n', " "),
        })?;
        let range_error = |key: String, value: String, reason: &str| CampaignError::Range {
            origin: origin.to_owned(),
            key,
            value,
            reason: reason.to_owned(),
        };
        let check = |key: &str, r: Range, lo: f64, hi: f64, unit: &str| {
            if r.within(lo, hi) {
                Ok(())
            } else {
                Err(range_error(
                    key.to_owned(),
                    format!("[{}, {}]", r.lo, r.hi),
                    &format!("the plant accepts [{lo}, {hi}] {unit}"),
                ))
            }
        };
        let weights = |key: &str, w: &mut dyn Iterator<Item = (String, f64)>| {
            let mut any = false;
            for (name, weight) in w {
                if !(0.0..=1e6).contains(&weight) {
                    return Err(range_error(
                        format!("{key}.{name}"),
                        weight.to_string(),
                        "a relative frequency in [0, 1e6]",
                    ));
                }
                any |= weight > 0.0;
            }
            if any {
                Ok(())
            } else {
                Err(range_error(
                    key.to_owned(),
                    "no weight above 0".into(),
                    "at least one entry must be drawn",
                ))
            }
        };
        weights(
            "families",
            &mut file.families.iter().map(|(f, w)| (f.name().to_owned(), *w)),
        )?;
        weights(
            "media",
            &mut file.media.iter().map(|(n, m)| (n.clone(), m.weight)),
        )?;
        weights(
            "obstacle.kinds",
            &mut file.obstacle.kinds.iter().map(|(n, w)| (n.clone(), *w)),
        )?;
        for (name, m) in &file.media {
            let key = |k: &str| format!("media.{name}.{k}");
            if !["clay", "gravel", "sand"].contains(&m.preset.as_str()) {
                return Err(range_error(
                    key("preset"),
                    m.preset.clone(),
                    "one of clay, gravel, sand (config/soil.toml)",
                ));
            }
            // The soil loader's ranges (SoilPreset::validate).
            check(&key("cohesion_pa"), m.cohesion_pa, 0.0, 500e3, "Pa")?;
            check(
                &key("internal_friction_deg"),
                m.internal_friction_deg,
                0.0,
                60.0,
                "degrees",
            )?;
            check(
                &key("density_kg_per_m3"),
                m.density_kg_per_m3,
                1000.0,
                3000.0,
                "kg/m³",
            )?;
        }
        for kind in file.obstacle.kinds.keys() {
            if kind != "pipe" && kind != "boulder" {
                return Err(range_error(
                    format!("obstacle.kinds.{kind}"),
                    kind.clone(),
                    "pipe or boulder",
                ));
            }
        }
        // The scenario's ranges (Scenario::validate), for the base scenario's strip
        // (x 0–20 m, shared/plant/src/scenario.rs defaults).
        let t = &file.terrain;
        check("terrain.roughness_m", t.roughness_m, 0.0, 0.2, "m")?;
        check("terrain.slope_deg", t.slope_deg, -45.0, 45.0, "degrees")?;
        check("terrain.slope_start_x_m", t.slope_start_x_m, 0.0, 20.0, "m")?;
        // The learned planner is told the error as a feature bias: beyond ±1 m the plan
        // is for another site, not a wrong one (estimate).
        check(
            "plan.depth_error_m",
            file.plan.depth_error_m,
            -1.0,
            1.0,
            "m",
        )?;
        let p = &file.plan;
        let largest = p.depth_error_m.lo.abs().max(p.depth_error_m.hi.abs());
        if !(p.min_abs_depth_error_m.is_finite()
            && p.min_abs_depth_error_m >= 0.0
            && p.min_abs_depth_error_m < largest)
        {
            return Err(range_error(
                "plan.min_abs_depth_error_m".into(),
                p.min_abs_depth_error_m.to_string(),
                &format!("must be ≥ 0 and below the largest |depth_error_m| = {largest} m"),
            ));
        }
        let o = &file.obstacle;
        check(
            "obstacle.depth_m",
            o.depth_m,
            0.0,
            5.0,
            "m below the surface",
        )?;
        check("obstacle.x_m", o.x_m, 0.0, 20.0, "m")?;
        check(
            "obstacle.stiffness_n_per_m",
            o.stiffness_n_per_m,
            1e6,
            1e7,
            "N/m (DESIGN §8)",
        )?;
        check("obstacle.pipe_radius_m", o.pipe_radius_m, 0.01, 2.0, "m")?;
        check(
            "obstacle.boulder_length_m",
            o.boulder_length_m,
            0.01,
            5.0,
            "m",
        )?;
        check(
            "obstacle.boulder_height_m",
            o.boulder_height_m,
            0.01,
            5.0,
            "m",
        )?;
        Ok(Self {
            base_scenario: file.base_scenario,
            slope_trajectory: file.slope_trajectory,
            families: file.families.into_iter().collect(),
            media: file.media.into_iter().collect(),
            terrain: file.terrain,
            plan: file.plan,
            obstacle: file.obstacle,
        })
    }

    /// The media, by name.
    pub fn media(&self) -> impl Iterator<Item = (&str, &Medium)> {
        self.media.iter().map(|(n, m)| (n.as_str(), m))
    }

    /// The case of `seed`: the same seed gives the same case.
    pub fn case(&self, seed: u64) -> Case {
        // A stream of its own, so that the case's world and its noise (the simulator's
        // seed) are not the same numbers.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6361_6d70_6169_676e);
        let family = *pick(&self.families, &mut rng);
        let (medium, m) = {
            let (name, m) = pick_named(&self.media, &mut rng);
            (name.clone(), m)
        };
        let t = &self.terrain;
        let roughness_m = t.roughness_m.draw(&mut rng);
        let (slope_deg, slope_start_x_m) = match family {
            Family::Slope => (t.slope_deg.draw(&mut rng), t.slope_start_x_m.draw(&mut rng)),
            _ => (0.0, t.slope_start_x_m.lo),
        };
        let plan_depth_error_m = match family {
            Family::Biased => loop {
                let e = self.plan.depth_error_m.draw(&mut rng);
                if e.abs() >= self.plan.min_abs_depth_error_m {
                    break e;
                }
            },
            _ => 0.0,
        };
        let obstacle = (family == Family::Obstacle).then(|| {
            let o = &self.obstacle;
            let kinds: Vec<(String, f64)> = o.kinds.iter().map(|(k, w)| (k.clone(), *w)).collect();
            let kind = pick(&kinds, &mut rng).clone();
            let depth_m = o.depth_m.draw(&mut rng);
            let x_m = o.x_m.draw(&mut rng);
            let stiffness_n_per_m = o.stiffness_n_per_m.draw(&mut rng);
            let (radius_m, length_m, height_m) = if kind == "pipe" {
                (Some(o.pipe_radius_m.draw(&mut rng)), None, None)
            } else {
                (
                    None,
                    Some(o.boulder_length_m.draw(&mut rng)),
                    Some(o.boulder_height_m.draw(&mut rng)),
                )
            };
            CaseObstacle {
                kind,
                depth_m,
                x_m,
                stiffness_n_per_m,
                radius_m,
                length_m,
                height_m,
            }
        });
        Case {
            seed,
            family,
            medium,
            preset: m.preset.clone(),
            cohesion_pa: m.cohesion_pa.draw(&mut rng),
            internal_friction_deg: m.internal_friction_deg.draw(&mut rng),
            density_kg_per_m3: m.density_kg_per_m3.draw(&mut rng),
            slope_deg,
            slope_start_x_m,
            roughness_m,
            plan_depth_error_m,
            obstacle,
        }
    }
}

fn pick_named<'a>(items: &'a [(String, Medium)], rng: &mut ChaCha8Rng) -> (&'a String, &'a Medium) {
    let weighted: Vec<(usize, f64)> = items
        .iter()
        .enumerate()
        .map(|(i, (_, m))| (i, m.weight))
        .collect();
    let i = *pick(&weighted, rng);
    (&items[i].0, &items[i].1)
}

impl Case {
    /// The scenario overrides (`--set KEY=VALUE`) that make the base scenario this case's
    /// world: seed, medium, terrain, the planner's bias, the obstacle.
    pub fn scenario_sets(&self, campaign: &Campaign) -> Vec<String> {
        let mut sets = vec![
            format!("seed={}", self.seed),
            format!("soil.preset={}", self.preset),
            format!("terrain.roughness_m={}", self.roughness_m),
            format!("terrain.slope_deg={}", self.slope_deg),
            format!("terrain.slope_start_x_m={}", self.slope_start_x_m),
            // The planner's ground lies `error` below the real one: a positive error is a
            // plan that cuts too deep (the wrong-terrain scenario's −0.4 m bias).
            format!(
                "planner.features_bias.max_depth_m={}",
                -self.plan_depth_error_m
            ),
        ];
        if self.family == Family::Slope {
            sets.push(format!("trajectory.file={}", campaign.slope_trajectory));
        }
        match &self.obstacle {
            None => sets.push("obstacle.kind=none".into()),
            Some(o) => {
                sets.push(format!("obstacle.kind={}", o.kind));
                sets.push(format!("obstacle.x_m={}", o.x_m));
                sets.push(format!("obstacle.depth_m={}", o.depth_m));
                sets.push(format!(
                    "obstacle.stiffness_n_per_m={}",
                    o.stiffness_n_per_m
                ));
                if let Some(r) = o.radius_m {
                    sets.push(format!("obstacle.radius_m={r}"));
                }
                if let Some(l) = o.length_m {
                    sets.push(format!("obstacle.length_m={l}"));
                }
                if let Some(h) = o.height_m {
                    sets.push(format!("obstacle.height_m={h}"));
                }
            }
        }
        sets
    }

    /// The preset with this case's strength and density: adhesion, the loose soil's
    /// cohesion and the soil–tool friction keep their ratios to what they follow.
    pub fn soil(&self, preset: &SoilPreset) -> SoilPreset {
        let ratio = |part: f64, whole: f64| if whole > 0.0 { part / whole } else { 0.0 };
        let adhesion = ratio(preset.adhesion_pa, preset.cohesion_pa);
        let loose = ratio(preset.loose_cohesion_pa, preset.cohesion_pa);
        let delta = ratio(preset.soil_tool_friction_deg, preset.internal_friction_deg);
        SoilPreset {
            density_kg_per_m3: self.density_kg_per_m3,
            cohesion_pa: self.cohesion_pa,
            adhesion_pa: adhesion * self.cohesion_pa,
            loose_cohesion_pa: loose * self.cohesion_pa,
            internal_friction_deg: self.internal_friction_deg,
            soil_tool_friction_deg: delta * self.internal_friction_deg,
            ..preset.clone()
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn shipped() -> Campaign {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/campaign.toml");
        Campaign::load(&path).unwrap()
    }

    #[test]
    fn a_case_is_a_function_of_its_seed() {
        let c = shipped();
        assert_eq!(c.case(17), c.case(17));
        assert_ne!(c.case(17), c.case(18));
        // The same seed in a fresh load: nothing hidden in the campaign's state.
        assert_eq!(shipped().case(1234), c.case(1234));
    }

    #[test]
    fn every_draw_stays_inside_the_files_ranges_and_every_family_and_medium_is_drawn() {
        let c = shipped();
        let mut families = std::collections::BTreeSet::new();
        let mut media = std::collections::BTreeSet::new();
        for seed in 0..2000 {
            let case = c.case(seed);
            families.insert(case.family);
            media.insert(case.medium.clone());
            let (_, m) = c.media().find(|(n, _)| *n == case.medium).unwrap();
            assert!(m.cohesion_pa.contains(case.cohesion_pa), "{case:?}");
            assert!(m.internal_friction_deg.contains(case.internal_friction_deg));
            assert!(m.density_kg_per_m3.contains(case.density_kg_per_m3));
            assert!(c.terrain.roughness_m.contains(case.roughness_m));
            match case.family {
                Family::Slope => assert!(c.terrain.slope_deg.contains(case.slope_deg)),
                _ => assert_eq!(case.slope_deg, 0.0),
            }
            match case.family {
                Family::Biased => {
                    assert!(c.plan.depth_error_m.contains(case.plan_depth_error_m));
                    assert!(case.plan_depth_error_m.abs() >= c.plan.min_abs_depth_error_m);
                }
                _ => assert_eq!(case.plan_depth_error_m, 0.0),
            }
            assert_eq!(case.obstacle.is_some(), case.family == Family::Obstacle);
            if let Some(o) = &case.obstacle {
                assert!(c.obstacle.depth_m.contains(o.depth_m));
                assert!(c.obstacle.x_m.contains(o.x_m));
                assert!(c.obstacle.stiffness_n_per_m.contains(o.stiffness_n_per_m));
            }
        }
        assert_eq!(families.len(), 4, "{families:?}");
        assert_eq!(media.len(), c.media.len(), "{media:?}");
    }

    #[test]
    fn a_range_the_plant_refuses_is_an_error_naming_its_key() {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/campaign.toml"),
        )
        .unwrap();
        let cases = [
            (
                "slope_deg = [5.0, 35.0]",
                "slope_deg = [5.0, 60.0]",
                "terrain.slope_deg",
            ),
            (
                "stiffness_n_per_m = [1.0e6, 1.0e7]",
                "stiffness_n_per_m = [1.0e5, 1.0e7]",
                "obstacle.stiffness_n_per_m",
            ),
            (
                "roughness_m = [0.0, 0.05]",
                "roughness_m = [0.05, 0.0]",
                "roughness_m",
            ),
            (
                "density_kg_per_m3 = [1600.0, 1900.0]",
                "density_kg_per_m3 = [600.0, 1900.0]",
                "media.sand.density_kg_per_m3",
            ),
        ];
        for (from, to, key) in cases {
            assert!(text.contains(from), "the shipped file has `{from}`");
            let error = Campaign::from_toml_str(&text.replacen(from, to, 1), "campaign.toml")
                .unwrap_err()
                .to_string();
            assert!(error.contains(key), "{to}: {error}");
        }
    }

    #[test]
    fn the_cases_soil_keeps_the_presets_ratios() {
        let preset = SoilPreset {
            density_kg_per_m3: 2000.0,
            cohesion_pa: 40e3,
            adhesion_pa: 16e3,
            internal_friction_deg: 20.0,
            soil_tool_friction_deg: 13.0,
            swell_factor: 1.22,
            repose_angle_deg: 35.0,
            loose_cohesion_pa: 2e3,
            zelenin_blow_count_min: 9.0,
            zelenin_blow_count_max: 16.0,
        };
        let campaign = shipped();
        let case = (0..)
            .map(|seed| campaign.case(seed))
            .find(|c| c.cohesion_pa > 0.0 && c.preset == "clay")
            .unwrap();
        let soil = case.soil(&preset);
        assert!((soil.adhesion_pa / soil.cohesion_pa - 0.4).abs() < 1e-12);
        assert!((soil.soil_tool_friction_deg / soil.internal_friction_deg - 0.65).abs() < 1e-12);
        soil.validate().unwrap();
    }
}
