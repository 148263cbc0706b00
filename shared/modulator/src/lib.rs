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
        let file: PatternFile = toml::from_str(text).map_err(|e| ModulatorError::Pattern {
            origin: origin.to_owned(),
            reason: e.to_string().trim_end().replace('\n', " "),
        })?;
        let _ = file.description;
        Self::new(file.sample, &format!("{origin} ({})", file.source))
    }

    /// Reads a pattern file.
    pub fn load(path: &Path) -> Result<Self, ModulatorError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ModulatorError::Pattern {
            origin: origin.clone(),
            reason: e.to_string(),
        })?;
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
        })
    }

    /// The pattern.
    pub fn pattern(&self) -> &ForcePattern {
        &self.pattern
    }

    /// The medium scale in use.
    pub fn scale(&self) -> f64 {
        self.scale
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
        let fb = (error_n / self.f_margin_n).clamp(-1.0, 1.0);
        let angle = trajectory_slope_rad - terrain_slope_rad;
        ModulatorOutput {
            pattern_n,
            pattern_sd_n,
            error_n,
            feedback_ratio: fb,
            coupling: [-fb * angle.sin(), fb * angle.cos()],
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
}
