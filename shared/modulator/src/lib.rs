//! Force-pattern modulation (thesis §3.3, eq. 3.1–3.2; DESIGN §6): compare the estimated
//! bucket-tip force with the expert force pattern and turn the difference into the DMP
//! coupling term that bends the nominal path along the normal of the working surface.
//!
//! * [`ForcePattern`] — the experts' force over the normalised cycle (mean and spread,
//!   from ground contact to the tip 0.5 m above ground), read from `config/expert/`.
//! * [`Modulator::step`] — f_e = f − s·pattern(t) (s: the medium's scale),
//!   fb = clamp(f_e / f_margin, −1, 1) (eq. 3.1; the thesis's piecewise form is this
//!   clamp), C = [−fb sin(θ_trj − θ_slope), fb cos(θ_trj − θ_slope)] (eq. 3.2): up
//!   (shallower) when the force is above the pattern, down (deeper) when below.
//!
//! What it is not: it does not estimate the force (`exc-observer`) nor integrate the DMP
//! (`exc-dmp`); it holds no clock — the caller passes the cycle time.
//!
//! ```
//! use exc_modulator::{ForcePattern, Modulator, PatternSample};
//! let pattern = ForcePattern::new(vec![
//!     PatternSample { t_s: 0.0, mean_n: 0.0, sd_n: 0.0 },
//!     PatternSample { t_s: 6.5, mean_n: 80e3, sd_n: 5e3 },
//! ], "example")?;
//! let modulator = Modulator::new(pattern, 1.0, 5000.0)?;
//! let out = modulator.step(3.25, 50e3, 0.0, 0.0);
//! assert_eq!(out.feedback_ratio, 1.0); // 10 kN above the pattern: saturated
//! assert!(out.coupling[1] > 0.0);      // push the tip up (shallower)
//! # Ok::<(), exc_modulator::ModulatorError>(())
//! ```

use std::path::Path;

use serde::Deserialize;

/// The thesis's f_margin (§4.1): the force error at which feedback saturates.
pub const THESIS_F_MARGIN_N: f64 = 5000.0;

/// A pattern or a setting that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModulatorError {
    /// The pattern file is unreadable or malformed.
    #[error("{origin}: {reason}")]
    Pattern {
        /// The file.
        origin: String,
        /// What is wrong.
        reason: String,
    },
    /// A setting outside its range.
    #[error("`{key}` = {value} is outside {range}")]
    OutOfRange {
        /// The setting.
        key: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range.
        range: &'static str,
    },
}

/// One sample of the pattern.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatternSample {
    /// Time in the normalised cycle (0 = ground contact).
    pub t_s: f64,
    /// Mean excavation force of the experts at that time.
    pub mean_n: f64,
    /// Their standard deviation.
    pub sd_n: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PatternFile {
    description: String,
    source: String,
    sample: Vec<PatternSample>,
}

/// A pattern file's TOML, errors naming `origin`.
fn parse<T: serde::de::DeserializeOwned>(text: &str, origin: &str) -> Result<T, ModulatorError> {
    toml::from_str(text).map_err(|e| ModulatorError::Pattern {
        origin: origin.to_owned(),
        reason: e.to_string().trim_end().replace('\n', " "),
    })
}

/// A file's text and its name for errors.
fn read(path: &Path) -> Result<(String, String), ModulatorError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ModulatorError::Pattern {
        origin: origin.clone(),
        reason: e.to_string(),
    })?;
    Ok((text, origin))
}

/// The expert force pattern over the normalised cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct ForcePattern {
    samples: Vec<PatternSample>,
    /// Where the pattern comes from (file comment or data set).
    pub source: String,
}

/// The largest force a pattern may hold: 10 MN, thirty times a 40 t machine's tip force
/// (estimate), so that only a slip of the exponent is refused.
pub const MAX_PATTERN_FORCE_N: f64 = 1e7;
/// The longest pattern: the longest DMP `tau_s` (config/dmp.toml allows (0, 100] s).
pub const MAX_PATTERN_S: f64 = 100.0;

impl ForcePattern {
    /// A pattern from samples: at least two, times strictly increasing from 0, forces finite
    /// and non-negative.
    pub fn new(samples: Vec<PatternSample>, source: &str) -> Result<Self, ModulatorError> {
        let invalid = |reason: String| ModulatorError::Pattern {
            origin: source.to_owned(),
            reason,
        };
        if samples.len() < 2 {
            return Err(invalid(format!(
                "needs at least 2 samples, has {}",
                samples.len()
            )));
        }
        for (i, s) in samples.iter().enumerate() {
            if !(s.t_s.is_finite() && s.mean_n.is_finite() && s.sd_n.is_finite()) {
                return Err(invalid(format!(
                    "sample[{i}] has a value that is not finite"
                )));
            }
            if s.mean_n < 0.0 || s.sd_n < 0.0 {
                return Err(invalid(format!(
                    "sample[{i}]: force and spread must be >= 0"
                )));
            }
            if s.mean_n > MAX_PATTERN_FORCE_N || s.sd_n > MAX_PATTERN_FORCE_N {
                return Err(invalid(format!(
                    "sample[{i}]: force {:e} N and spread {:e} N must be at most {MAX_PATTERN_FORCE_N:e} N",
                    s.mean_n, s.sd_n
                )));
            }
            if s.t_s > MAX_PATTERN_S {
                return Err(invalid(format!(
                    "sample[{i}].t_s = {:e} s is beyond {MAX_PATTERN_S} s (the longest DMP)",
                    s.t_s
                )));
            }
            if i == 0 && s.t_s != 0.0 {
                return Err(invalid(format!("sample[0].t_s must be 0, got {}", s.t_s)));
            }
            if i > 0 && s.t_s <= samples[i - 1].t_s {
                return Err(invalid(format!(
                    "sample[{i}].t_s must be later than sample[{}]",
                    i - 1
                )));
            }
        }
        Ok(Self {
            samples,
            source: source.to_owned(),
        })
    }

    /// Parses a pattern file (`description`, `source`, `[[sample]]` with `t_s`, `mean_n`,
    /// `sd_n`).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ModulatorError> {
        let file: PatternFile = parse(text, origin)?;
        let _ = file.description;
        Self::new(file.sample, &format!("{origin} ({})", file.source))
    }

    /// Reads a pattern file.
    pub fn load(path: &Path) -> Result<Self, ModulatorError> {
        let (text, origin) = read(path)?;
        Self::from_toml_str(&text, &origin)
    }

    /// Duration of the pattern.
    pub fn duration_s(&self) -> f64 {
        self.samples.last().map_or(0.0, |s| s.t_s)
    }

    /// Mean and spread at `t_s`, linearly interpolated, held at the ends.
    pub fn at(&self, t_s: f64) -> (f64, f64) {
        let samples = &self.samples;
        let t = t_s.clamp(0.0, self.duration_s());
        let i = samples
            .partition_point(|s| s.t_s <= t)
            .clamp(1, samples.len() - 1);
        let (a, b) = (samples[i - 1], samples[i]);
        let u = ((t - a.t_s) / (b.t_s - a.t_s)).clamp(0.0, 1.0);
        (
            a.mean_n + u * (b.mean_n - a.mean_n),
            a.sd_n + u * (b.sd_n - a.sd_n),
        )
    }

    /// The samples.
    pub fn samples(&self) -> &[PatternSample] {
        &self.samples
    }
}

/// What the modulator made of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModulatorOutput {
    /// The scaled pattern at this time.
    pub pattern_n: f64,
    /// The scaled pattern's spread (standard deviation) at this time.
    pub pattern_sd_n: f64,
    /// f_e: measured minus scaled pattern.
    pub error_n: f64,
    /// fb of eq. 3.1, in [−1, 1].
    pub feedback_ratio: f64,
    /// C of eq. 3.2 in (x, z): the direction to bend the tip path, magnitude |fb|.
    pub coupling: [f64; 2],
}

/// The force-pattern modulator.
#[derive(Debug, Clone, PartialEq)]
pub struct Modulator {
    pattern: ForcePattern,
    scale: f64,
    f_margin_n: f64,
    deepen_gain: f64,
    deadband_sd: f64,
}

impl Modulator {
    /// A modulator following `pattern` × `scale` (the medium's factor, DESIGN §6) with the
    /// saturation margin `f_margin_n` (thesis: 5000 N).
    pub fn new(pattern: ForcePattern, scale: f64, f_margin_n: f64) -> Result<Self, ModulatorError> {
        if !(scale.is_finite() && scale > 0.0 && scale <= 10.0) {
            return Err(ModulatorError::OutOfRange {
                key: "modulator.pattern_scale",
                value: scale,
                range: "(0, 10]",
            });
        }
        if !(f_margin_n.is_finite() && f_margin_n > 0.0 && f_margin_n <= 1e6) {
            return Err(ModulatorError::OutOfRange {
                key: "modulator.f_margin_n",
                value: f_margin_n,
                range: "(0, 1e6] N",
            });
        }
        Ok(Self {
            pattern,
            scale,
            f_margin_n,
            deepen_gain: 1.0,
            deadband_sd: 0.0,
        })
    }

    /// Shapes the feedback (issue 14): a force error within `deadband_sd` × the pattern's
    /// sd is the experts' own spread and bends nothing (the excess beyond it does), and
    /// the deepening side (force below the pattern) is weighted by `deepen_gain` ∈ (0, 1]
    /// — soil resistance grows steeply with depth, so going down overshoots where going
    /// up relieves. `(1, 0)` is eq. 3.1 as the thesis has it.
    pub fn with_shaping(
        mut self,
        deepen_gain: f64,
        deadband_sd: f64,
    ) -> Result<Self, ModulatorError> {
        if !(deepen_gain.is_finite() && deepen_gain > 0.0 && deepen_gain <= 1.0) {
            return Err(ModulatorError::OutOfRange {
                key: "modulator.deepen_gain",
                value: deepen_gain,
                range: "(0, 1]",
            });
        }
        if !(deadband_sd.is_finite() && (0.0..=10.0).contains(&deadband_sd)) {
            return Err(ModulatorError::OutOfRange {
                key: "modulator.deadband_sd",
                value: deadband_sd,
                range: "[0, 10]",
            });
        }
        self.deepen_gain = deepen_gain;
        self.deadband_sd = deadband_sd;
        Ok(self)
    }

    /// The pattern.
    pub fn pattern(&self) -> &ForcePattern {
        &self.pattern
    }

    /// The medium scale in use.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Follows `pattern` from now on (a new plan's terrain), at the same scale.
    pub fn set_pattern(&mut self, pattern: ForcePattern) {
        self.pattern = pattern;
    }

    /// Replaces the medium scale (e.g. from an online estimate); out-of-range values are
    /// refused and the old scale kept.
    pub fn set_scale(&mut self, scale: f64) -> Result<(), ModulatorError> {
        let checked = Self::new(self.pattern.clone(), scale, self.f_margin_n)?;
        self.scale = checked.scale;
        Ok(())
    }

    /// Eq. 3.1–3.2 at cycle time `t_s` for the measured (estimated) force magnitude, the
    /// nominal path's slope θ_trj and the terrain's slope θ_slope. A non-finite force
    /// gives no feedback (fb = 0).
    pub fn step(
        &self,
        t_s: f64,
        force_n: f64,
        trajectory_slope_rad: f64,
        terrain_slope_rad: f64,
    ) -> ModulatorOutput {
        let (mean, sd) = self.pattern.at(t_s);
        let pattern_n = mean * self.scale;
        let pattern_sd_n = sd * self.scale;
        if !force_n.is_finite() {
            return ModulatorOutput {
                pattern_n,
                pattern_sd_n,
                ..Default::default()
            };
        }
        let error_n = force_n - pattern_n;
        let band = self.deadband_sd * pattern_sd_n;
        let beyond = error_n.signum() * (error_n.abs() - band).max(0.0);
        let fb = (beyond / self.f_margin_n).clamp(-1.0, 1.0);
        let fb = if fb < 0.0 { fb * self.deepen_gain } else { fb };
        ModulatorOutput {
            pattern_n,
            pattern_sd_n,
            error_n,
            feedback_ratio: fb,
            coupling: coupling(fb, trajectory_slope_rad, terrain_slope_rad),
        }
    }
}

/// Eq. 3.2: the coupling C in (x, z) of a feedback ratio `fb` on a path of slope θ_trj
/// over ground of slope θ_slope: along the working surface's normal, up for fb > 0.
pub fn coupling(fb: f64, trajectory_slope_rad: f64, terrain_slope_rad: f64) -> [f64; 2] {
    let angle = trajectory_slope_rad - terrain_slope_rad;
    [-fb * angle.sin(), fb * angle.cos()]
}

/// The experts' patterns by terrain (`config/expert/patterns.toml`, written by `exc
/// dataset` from the same expert cycles the planner imitates): one pattern per terrain of
/// the demonstrations, keyed by the slope its cycles' features measured. The pattern for
/// a plan is the one of its terrain's slope, interpolated sample by sample between the
/// two nearest (clamped beyond the ends) — the pattern that fits the plan, where a single
/// mean over every terrain (the thesis's) is too high on slopes and too low on flat
/// ground.
#[derive(Debug, Clone, PartialEq)]
pub struct PatternSet {
    /// (slope, pattern), slopes strictly increasing; every pattern has the same times.
    terrains: Vec<(f64, String, ForcePattern)>,
    /// Where the set comes from.
    pub source: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PatternSetFile {
    description: String,
    source: String,
    terrain: Vec<TerrainPatternFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TerrainPatternFile {
    name: String,
    slope_rad: f64,
    cycles: usize,
    sample: Vec<PatternSample>,
}

impl PatternSet {
    /// A set from (terrain name, its slope, its pattern): at least one, slopes distinct and
    /// within ±π/2, every pattern sampled at the same times.
    pub fn new(
        mut terrains: Vec<(String, f64, ForcePattern)>,
        source: &str,
    ) -> Result<Self, ModulatorError> {
        let invalid = |reason: String| ModulatorError::Pattern {
            origin: source.to_owned(),
            reason,
        };
        if terrains.is_empty() {
            return Err(invalid("has no terrain".into()));
        }
        for (name, slope, _) in &terrains {
            if !(slope.is_finite() && slope.abs() < std::f64::consts::FRAC_PI_2) {
                return Err(invalid(format!(
                    "terrain `{name}`: slope_rad = {slope} is not a slope"
                )));
            }
        }
        terrains.sort_by(|a, b| a.1.total_cmp(&b.1));
        for pair in terrains.windows(2) {
            if pair[1].1 - pair[0].1 < 1e-6 {
                return Err(invalid(format!(
                    "terrains `{}` and `{}` have the same slope",
                    pair[0].0, pair[1].0
                )));
            }
        }
        let times = |p: &ForcePattern| p.samples().iter().map(|s| s.t_s).collect::<Vec<_>>();
        let first = times(&terrains[0].2);
        for (name, _, p) in &terrains {
            if times(p) != first {
                return Err(invalid(format!(
                    "terrain `{name}` is not sampled at the same times as `{}`",
                    terrains[0].0
                )));
            }
        }
        Ok(Self {
            terrains: terrains.into_iter().map(|(n, s, p)| (s, n, p)).collect(),
            source: source.to_owned(),
        })
    }

    /// Parses a pattern-set file (`origin` names it in errors).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ModulatorError> {
        let file: PatternSetFile = parse(text, origin)?;
        let _ = file.description;
        let source = format!("{origin} ({})", file.source);
        let terrains = file
            .terrain
            .into_iter()
            .map(|t| {
                let _ = t.cycles;
                let pattern =
                    ForcePattern::new(t.sample, &format!("{origin}: terrain `{}`", t.name))?;
                Ok((t.name, t.slope_rad, pattern))
            })
            .collect::<Result<Vec<_>, ModulatorError>>()?;
        Self::new(terrains, &source)
    }

    /// Reads a pattern-set file.
    pub fn load(path: &Path) -> Result<Self, ModulatorError> {
        let (text, origin) = read(path)?;
        Self::from_toml_str(&text, &origin)
    }

    /// The terrains: (name, slope).
    pub fn terrains(&self) -> impl Iterator<Item = (&str, f64)> {
        self.terrains.iter().map(|(s, n, _)| (n.as_str(), *s))
    }

    /// The pattern for a plan made for ground of `slope_rad`.
    pub fn for_slope(&self, slope_rad: f64) -> ForcePattern {
        let t = &self.terrains;
        let i = t.partition_point(|(s, _, _)| *s <= slope_rad);
        let (a, b, u) = if i == 0 {
            (&t[0], &t[0], 0.0)
        } else if i == t.len() {
            (&t[i - 1], &t[i - 1], 0.0)
        } else {
            let (lo, hi) = (&t[i - 1], &t[i]);
            (lo, hi, ((slope_rad - lo.0) / (hi.0 - lo.0)).clamp(0.0, 1.0))
        };
        let samples =
            a.2.samples()
                .iter()
                .zip(b.2.samples())
                .map(|(x, y)| PatternSample {
                    t_s: x.t_s,
                    mean_n: x.mean_n + u * (y.mean_n - x.mean_n),
                    sd_n: x.sd_n + u * (y.sd_n - x.sd_n),
                })
                .collect();
        ForcePattern {
            samples,
            source: format!("{} at {:.1}°", self.source, slope_rad.to_degrees()),
        }
    }
}

/// The pattern a controller follows: one for every plan (the thesis's), the one of each
/// plan's terrain, or the one each plan carries.
#[derive(Debug, Clone, PartialEq)]
pub enum Patterns {
    /// The same pattern for every plan.
    Single(ForcePattern),
    /// The pattern of the plan's terrain slope.
    ByTerrain(PatternSet),
    /// The pattern the planner's model predicted with the plan (issue 14); this one for a
    /// plan that carries none.
    FromPlan(ForcePattern),
}

impl From<ForcePattern> for Patterns {
    fn from(p: ForcePattern) -> Self {
        Patterns::Single(p)
    }
}

impl Patterns {
    /// The pattern for a plan made for ground of `slope_rad`.
    pub fn for_slope(&self, slope_rad: f64) -> ForcePattern {
        match self {
            Patterns::Single(p) | Patterns::FromPlan(p) => p.clone(),
            Patterns::ByTerrain(set) => set.for_slope(slope_rad),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn ramp() -> ForcePattern {
        ForcePattern::new(
            vec![
                PatternSample {
                    t_s: 0.0,
                    mean_n: 0.0,
                    sd_n: 0.0,
                },
                PatternSample {
                    t_s: 2.0,
                    mean_n: 40e3,
                    sd_n: 4e3,
                },
                PatternSample {
                    t_s: 6.5,
                    mean_n: 40e3,
                    sd_n: 4e3,
                },
            ],
            "test",
        )
        .unwrap()
    }

    #[test]
    fn feedback_is_the_clamped_ratio_of_eq_3_1() {
        let m = Modulator::new(ramp(), 0.5, THESIS_F_MARGIN_N).unwrap();
        // At t = 1 s the pattern is 20 kN, scaled 10 kN.
        let out = m.step(1.0, 12_500.0, 0.0, 0.0);
        assert!((out.pattern_n - 10e3).abs() < 1e-9);
        assert!((out.feedback_ratio - 0.5).abs() < 1e-12);
        assert_eq!(m.step(1.0, 100e3, 0.0, 0.0).feedback_ratio, 1.0);
        assert_eq!(m.step(1.0, 0.0, 0.0, 0.0).feedback_ratio, -1.0);
        assert_eq!(m.step(1.0, f64::NAN, 0.0, 0.0).feedback_ratio, 0.0);
    }

    #[test]
    fn coupling_points_along_the_surface_normal_as_eq_3_2() {
        let m = Modulator::new(ramp(), 1.0, THESIS_F_MARGIN_N).unwrap();
        // Flat path on flat ground, force too high: straight up.
        let up = m.step(3.0, 100e3, 0.0, 0.0).coupling;
        assert!((up[0]).abs() < 1e-12 && (up[1] - 1.0).abs() < 1e-12);
        // Force too low: straight down (deeper).
        let down = m.step(3.0, 0.0, 0.0, 0.0).coupling;
        assert!((down[1] + 1.0).abs() < 1e-12);
        // Path 30° steeper than the terrain: the normal tilts back by 30°.
        let tilted = m.step(3.0, 100e3, 30f64.to_radians(), 0.0).coupling;
        assert!((tilted[0] + 0.5).abs() < 1e-12 && (tilted[1] - 3f64.sqrt() / 2.0).abs() < 1e-12);
        let unit = (tilted[0].powi(2) + tilted[1].powi(2)).sqrt();
        assert!((unit - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_patterns_and_settings_are_refused_by_name() {
        let error = ForcePattern::from_toml_str(
            "description = \"x\"\nsource = \"y\"\nsample = []\n",
            "p.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            error.contains("p.toml") && error.contains("at least 2"),
            "{error}"
        );
        let bad = "description = \"x\"\nsource = \"y\"\n[[sample]]\nt_s = 0.0\nmean_n = -1.0\nsd_n = 0.0\n[[sample]]\nt_s = 1.0\nmean_n = 1.0\nsd_n = 0.0\n";
        assert!(
            ForcePattern::from_toml_str(bad, "p.toml")
                .unwrap_err()
                .to_string()
                .contains("sample[0]")
        );
        let error = Modulator::new(ramp(), 0.0, 5000.0).unwrap_err().to_string();
        assert!(error.contains("modulator.pattern_scale"), "{error}");
        assert!(Modulator::new(ramp(), 1.0, f64::NAN).is_err());
        let mut m = Modulator::new(ramp(), 1.0, 5000.0).unwrap();
        assert!(m.set_scale(-1.0).is_err());
        assert_eq!(m.scale(), 1.0);
    }

    fn flat(mean: f64, sd: f64) -> ForcePattern {
        ForcePattern::new(
            [0.0, 3.0, 6.5]
                .iter()
                .map(|&t_s| PatternSample {
                    t_s,
                    mean_n: mean,
                    sd_n: sd,
                })
                .collect(),
            "flat",
        )
        .unwrap()
    }

    #[test]
    fn a_plans_pattern_is_its_terrains_and_interpolated_between_terrains() {
        let set = PatternSet::new(
            vec![
                ("slope-30".into(), 0.5, flat(80e3, 10e3)),
                ("flat".into(), 0.0, flat(120e3, 20e3)),
            ],
            "set",
        )
        .unwrap();
        let at = |slope: f64| set.for_slope(slope).at(3.0);
        assert_eq!(at(0.0), (120e3, 20e3));
        assert_eq!(at(0.5), (80e3, 10e3));
        let (mean, sd) = at(0.25);
        assert!((mean - 100e3).abs() < 1e-6 && (sd - 15e3).abs() < 1e-6);
        // Beyond the demonstrated terrains: the nearest, not an extrapolation.
        assert_eq!(at(-0.3), (120e3, 20e3));
        assert_eq!(at(0.9), (80e3, 10e3));
        // The thesis's single pattern for comparison: the same for every terrain.
        let single = Patterns::from(flat(90e3, 5e3));
        assert_eq!(single.for_slope(0.4).at(3.0), (90e3, 5e3));
    }

    #[test]
    fn a_set_that_cannot_be_interpolated_is_refused() {
        let other_times = ForcePattern::new(
            vec![
                PatternSample {
                    t_s: 0.0,
                    mean_n: 0.0,
                    sd_n: 0.0,
                },
                PatternSample {
                    t_s: 6.5,
                    mean_n: 1.0,
                    sd_n: 0.0,
                },
            ],
            "x",
        )
        .unwrap();
        for (terrains, needle) in [
            (vec![], "no terrain"),
            (
                vec![
                    ("a".into(), 0.1, flat(1.0, 0.0)),
                    ("b".into(), 0.1, flat(2.0, 0.0)),
                ],
                "same slope",
            ),
            (
                vec![
                    ("a".into(), 0.0, flat(1.0, 0.0)),
                    ("b".into(), 0.3, other_times),
                ],
                "same times",
            ),
            (vec![("a".into(), f64::NAN, flat(1.0, 0.0))], "not a slope"),
        ] {
            let error = PatternSet::new(terrains, "set.toml")
                .unwrap_err()
                .to_string();
            assert!(
                error.contains(needle) && error.contains("set.toml"),
                "{error}"
            );
        }
    }

    #[test]
    fn the_shipped_terrain_patterns_reproduce_the_experts_mean_pattern() {
        // Both written by `exc dataset` from the same expert cycles: the terrains'
        // patterns weighted by their cycles are the mean over all of them.
        let set = include_str!("../../../config/expert/patterns.toml");
        let single = include_str!("../../../config/expert/pattern.toml");
        let set = PatternSet::from_toml_str(set, "patterns.toml").unwrap();
        let single = ForcePattern::from_toml_str(single, "pattern.toml").unwrap();
        let file: PatternSetFile =
            toml::from_str(include_str!("../../../config/expert/patterns.toml")).unwrap();
        let total: usize = file.terrain.iter().map(|t| t.cycles).sum();
        assert!(set.terrains().count() >= 2);
        for (k, sample) in single.samples().iter().enumerate() {
            let mean: f64 = file
                .terrain
                .iter()
                .map(|t| t.sample[k].mean_n * t.cycles as f64)
                .sum::<f64>()
                / total as f64;
            // The files round to 0.1 N; a mean clamped at 0 may differ by its rounding.
            assert!(
                (mean - sample.mean_n).abs() < 0.1,
                "t = {}: {mean} vs {}",
                sample.t_s,
                sample.mean_n
            );
        }
    }

    #[test]
    fn the_shaped_feedback_ignores_the_spread_and_deepens_gently() {
        let m = Modulator::new(ramp(), 1.0, 10e3)
            .unwrap()
            .with_shaping(0.5, 1.0)
            .unwrap();
        // At t = 3 s the pattern is 40 ± 4 kN.
        assert_eq!(m.step(3.0, 43e3, 0.0, 0.0).feedback_ratio, 0.0);
        assert!((m.step(3.0, 49e3, 0.0, 0.0).feedback_ratio - 0.5).abs() < 1e-12);
        assert!((m.step(3.0, 31e3, 0.0, 0.0).feedback_ratio + 0.25).abs() < 1e-12);
        assert!(
            Modulator::new(ramp(), 1.0, 10e3)
                .unwrap()
                .with_shaping(0.0, 1.0)
                .is_err()
        );
        assert!(
            Modulator::new(ramp(), 1.0, 10e3)
                .unwrap()
                .with_shaping(1.0, -1.0)
                .is_err()
        );
    }
}
