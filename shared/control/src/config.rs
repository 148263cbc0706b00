//! `config/control.toml`: the observer's gains, the modulation settings and the state
//! checks, validated with the key at fault named.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use exc_observer::ObserverConfig;
use serde::Deserialize;

use crate::ControlError;

/// The contents of `config/control.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// The momentum observer (`exc-observer`).
    pub observer: ObserverConfig,
    /// The force-pattern modulator.
    pub modulation: ModulationConfig,
    /// Checks of every machine-state sample before it reaches the observer.
    pub state: StateChecks,
    /// How the plan's clock follows the machine.
    pub tracking: Tracking,
    /// Between cycles: to the truck, pour, back to the next start.
    pub transfer: crate::TransferConfig,
    /// The strike reflex (modulated modes).
    pub reflex: ReflexConfig,
}

/// The strike reflex (`crate::reflex`): when the machine's predicted utilisation of its
/// limits reaches `trigger` (or the force is far above the pattern's spread and rising),
/// the tip reference retracts along the surface normal at `retract_speed_m_s` until the
/// utilisation is below `release`; the retraction is kept for the rest of the cut.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReflexConfig {
    /// Off: the modulated modes run without it (for comparison).
    pub enabled: bool,
    /// Predicted utilisation (1 = at a limit) that fires it, (0, 2].
    pub trigger: f64,
    /// Utilisation below which a retraction under way stops, [0, trigger].
    pub release: f64,
    /// How far ahead the utilisation is predicted from its rate, s, [0, 1].
    pub lead_s: f64,
    /// Low-pass of that rate, Hz, (0, 500].
    pub rate_filter_hz: f64,
    /// The force above pattern + this × sd (and rising) fires it too, (0, 100].
    pub pattern_sd_factor: f64,
    /// The pattern's sd is taken as at least this, N, [0, 1e6] (where the experts' spread
    /// is near zero — at contact — a few kN over the pattern is no strike).
    pub pattern_sd_floor_n: f64,
    /// Whether relief stall (the pressures) counts, besides base lift and drag.
    pub watch_stall: bool,
    /// Speed of the retraction, m/s, (0, 5].
    pub retract_speed_m_s: f64,
    /// The most it retracts in one cut, m, (0, 2].
    pub max_retract_m: f64,
    /// The reference's jump at a strike's onset, m, [0, 0.5] (then it ramps).
    pub onset_step_m: f64,
    /// Speed at which a retraction is given back while the utilisation is below
    /// `release`, m/s, [0, 5] (0: kept for the rest of the cut).
    pub restore_speed_m_s: f64,
    /// Track–ground friction coefficient the drag utilisation is estimated with, (0, 2].
    pub track_friction: f64,
    /// While a retraction is under way, its direction is chosen again every step in
    /// which the estimated force pushes the bucket into the working surface at more than
    /// this angle from the surface (a bucket hooked under a pipe, which its upward
    /// retraction drives into the pipe); otherwise it keeps the direction chosen at the
    /// onset. Degrees, [0, 90] (90: never).
    pub reaim_below_deg: f64,
}

/// How the plan's clock follows the machine.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tracking {
    /// Phase stopping: the plan advances by dt / (1 + k e²) per step, e the distance (m)
    /// between the measured tip and the plan's tip (1/m², ≥ 0; 0 = the plan's clock runs
    /// at real time whatever the machine does).
    pub phase_stop_per_m2: f64,
}

/// Force-pattern modulation settings (DESIGN §6).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModulationConfig {
    /// The expert force pattern the process set's controller follows (the learned
    /// planner's expert-like paths), relative to the configuration directory.
    pub pattern: PathBuf,
    /// The pattern of the scenarios' taught paths (`exc sim`): a path's pattern must come
    /// from paths like it.
    pub taught_pattern: PathBuf,
    /// The experts' patterns by terrain (`exc dataset`), relative to the configuration
    /// directory.
    pub pattern_set: PathBuf,
    /// What the learned plans follow: `terrain` (the pattern of the plan's terrain, from
    /// `pattern_set`), `single` (the thesis's one pattern, `pattern`) or `plan` (the one
    /// the plan carries, `pattern` when it has none).
    pub pattern_source: PatternSource,
    /// f_margin of eq. 3.1 (N): the force error at which the feedback saturates.
    pub f_margin_n: f64,
    /// Weight of the deepening side of the feedback (force below the pattern), (0, 1].
    pub deepen_gain: f64,
    /// A force error within this many pattern sd bends nothing, [0, 10].
    pub deadband_sd: f64,
    /// Estimated tip force (N) that marks ground contact: the pattern's time starts there.
    pub contact_force_n: f64,
    /// The experts' pattern's scale per soil preset (the thesis's hand-set medium
    /// factor), for the learned plans' patterns.
    pub pattern_scale: BTreeMap<String, f64>,
    /// The same for the taught paths' pattern (`taught_pattern`).
    pub taught_pattern_scale: BTreeMap<String, f64>,
    /// The online estimate of that scale (`modulated-adaptive`).
    pub adaptive: AdaptiveScale,
    /// The fill followed besides the force (`crate::fill`).
    pub fill: FillConfig,
}

/// Which pattern a medium factor is for: the two are measured on different paths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PatternKind {
    /// The experts' patterns the learned plans follow (`modulation.pattern`, `pattern_set`
    /// or the plan's own).
    Experts,
    /// The taught paths' pattern (`modulation.taught_pattern`).
    Taught,
}

/// What the controller is told of the soil it digs, by its preset's name (as an operator
/// knows "clay", not its drawn strength): the pattern's medium scale and the bank density
/// the swept fill is weighed with (`None`: the fill is not followed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Medium {
    /// The thesis's medium factor on the pattern.
    pub pattern_scale: f64,
    /// Bank density, kg/m³.
    pub bank_density_kg_per_m3: Option<f64>,
}

/// The cut's fill followed while it is dug (`crate::fill`): the swept soil's mass against
/// `target_ratio` × rated load × the share of its sweep the nominal plan has made by then.
/// Behind it the path sinks along the surface normal at `rate_m_s` × the difference (as a
/// share of rated load), ahead of it it rises, by at most `max_offset_m`; once the reflex
/// has retracted from a strike in the cut it only rises.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FillConfig {
    /// The integral: the path moves along the surface normal at this × the fill error
    /// (m/s per unit share of rated load), [0, 20]; 0 = off.
    pub rate_m_s: f64,
    /// The most the integral moves the path, m, [0, 2].
    pub max_offset_m: f64,
    /// The fill aimed at, × rated load, (0, 3].
    pub target_ratio: f64,
    /// The error is the one projected to the cut's end: the error due so far over the
    /// share of its sweep the plan has made by now, that share taken as at least this,
    /// (0, 1]. 1: the error due so far; below it the integral acts on an early shortfall
    /// by up to 1 / this harder.
    pub lead_share_floor: f64,
    /// Ahead of the target the path rises only for the projected excess beyond this
    /// (share of rated load, [0, 1]): a cut projected within the band's upper part is left
    /// to fill. 0: it rises at any excess.
    pub rise_deadband_ratio: f64,
    /// Bank density per soil preset (kg/m³): the swept volume's mass.
    pub bank_density_kg_per_m3: BTreeMap<String, f64>,
}

/// Where a learned plan's pattern comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PatternSource {
    /// The pattern of the plan's terrain (`pattern_set`).
    Terrain,
    /// One pattern for every plan (`pattern`), as the thesis has it.
    Single,
    /// The pattern each plan carries, predicted by the planner's model from the features
    /// it planned with (issue 14); `pattern` for a plan without one.
    Plan,
}

/// The medium's force scale estimated online (`modulated-adaptive`): over the first
/// `window_s` of the pattern's time after contact the controller modulates against the
/// unscaled pattern (the pattern's own medium) and integrates estimate and pattern; from
/// then on it follows the pattern × ∫estimate / ∫pattern, clamped to `scale_range`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveScale {
    /// Pattern time (s) after contact over which the scale is estimated.
    pub window_s: f64,
    /// Smallest and largest scale the estimate may take.
    pub scale_range: [f64; 2],
}

/// What a machine-state sample must satisfy to be used.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateChecks {
    /// How far (rad) a measured joint angle may lie outside the machine's joint limits
    /// (sensor noise and bias) before the sample is refused.
    pub joint_limit_margin_rad: f64,
    /// Largest plausible joint rate (rad/s); faster is a sensor fault.
    pub max_joint_rate_rad_s: f64,
    /// Largest plausible cylinder pressure (Pa).
    pub max_pressure_pa: f64,
}

impl ControlConfig {
    /// Parses and validates TOML text; `origin` names the file in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ControlError> {
        let config: ControlConfig = toml::from_str(text).map_err(|e| ControlError::Config {
            origin: origin.to_owned(),
            reason: e.to_string().trim_end().replace('\n', " "),
        })?;
        config.validate().map_err(|reason| ControlError::Config {
            origin: origin.to_owned(),
            reason,
        })?;
        Ok(config)
    }

    /// Reads `path` (normally `config/control.toml`).
    pub fn load(path: &Path) -> Result<Self, ControlError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ControlError::Config {
            origin: origin.clone(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// The patterns the learned plans follow, read from `config_dir`: the set by terrain
    /// or the single pattern, as `modulation.pattern_source` says.
    pub fn learned_patterns(
        &self,
        config_dir: &Path,
    ) -> Result<exc_modulator::Patterns, ControlError> {
        let error = |e: exc_modulator::ModulatorError| ControlError::Config {
            origin: "control.toml".into(),
            reason: format!("modulation.pattern_source: {e}"),
        };
        Ok(match self.modulation.pattern_source {
            PatternSource::Terrain => exc_modulator::Patterns::ByTerrain(
                exc_modulator::PatternSet::load(&config_dir.join(&self.modulation.pattern_set))
                    .map_err(error)?,
            ),
            PatternSource::Single => exc_modulator::Patterns::Single(
                exc_modulator::ForcePattern::load(&config_dir.join(&self.modulation.pattern))
                    .map_err(error)?,
            ),
            PatternSource::Plan => exc_modulator::Patterns::FromPlan(
                exc_modulator::ForcePattern::load(&config_dir.join(&self.modulation.pattern))
                    .map_err(error)?,
            ),
        })
    }

    /// The medium factor of `kind`'s pattern for a soil preset; an unknown preset is an
    /// error naming it.
    pub fn pattern_scale(&self, preset: &str, kind: PatternKind) -> Result<f64, ControlError> {
        let (key, table) = match kind {
            PatternKind::Experts => ("pattern_scale", &self.modulation.pattern_scale),
            PatternKind::Taught => (
                "taught_pattern_scale",
                &self.modulation.taught_pattern_scale,
            ),
        };
        table
            .get(preset)
            .copied()
            .ok_or_else(|| ControlError::Config {
                origin: "control.toml".into(),
                reason: format!(
                    "`modulation.{key}.{preset}` is missing: known presets are {}",
                    table.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            })
    }

    /// What the controller is told of the soil preset `preset` when it follows `kind`'s
    /// pattern: its pattern scale and bank density; an unknown preset is an error naming
    /// the key.
    pub fn medium(&self, preset: &str, kind: PatternKind) -> Result<Medium, ControlError> {
        Ok(Medium {
            pattern_scale: self.pattern_scale(preset, kind)?,
            bank_density_kg_per_m3: Some(self.fill_density(preset)?),
        })
    }

    /// The bank density the fill is weighed with for a soil preset; an unknown preset is
    /// an error naming it.
    pub fn fill_density(&self, preset: &str) -> Result<f64, ControlError> {
        let known = &self.modulation.fill.bank_density_kg_per_m3;
        known.get(preset).copied().ok_or_else(|| ControlError::Config {
            origin: "control.toml".into(),
            reason: format!(
                "`modulation.fill.bank_density_kg_per_m3.{preset}` is missing: known presets are {}",
                known.keys().cloned().collect::<Vec<_>>().join(", ")
            ),
        })
    }

    fn validate(&self) -> Result<(), String> {
        self.observer
            .validate()
            .map_err(|e| format!("observer: {e}"))?;
        let m = &self.modulation;
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("`{key}` = {v} must be finite and > 0"))
            }
        };
        positive("modulation.f_margin_n", m.f_margin_n)?;
        let a = &m.adaptive;
        if !(a.window_s.is_finite() && a.window_s > 0.0 && a.window_s <= 6.0) {
            return Err(format!(
                "`modulation.adaptive.window_s` = {} must be in (0, 6] s",
                a.window_s
            ));
        }
        let [lo, hi] = a.scale_range;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= 10.0) {
            return Err(format!(
                "`modulation.adaptive.scale_range` = [{lo}, {hi}] must satisfy 0 < low ≤ high ≤ 10"
            ));
        }
        positive("modulation.contact_force_n", m.contact_force_n)?;
        // Upper bounds far beyond the machine (estimates), so that a slip of the exponent
        // is refused rather than followed.
        let at_most = |key: &str, v: f64, max: f64, unit: &str| {
            if v <= max {
                Ok(())
            } else {
                Err(format!("`{key}` = {v:e} must be at most {max:e} {unit}"))
            }
        };
        at_most("modulation.contact_force_n", m.contact_force_n, 1e6, "N")?;
        let f = &m.fill;
        let fill_within = |key: &str, v: f64, lo: f64, hi: f64, lo_open: bool, unit: &str| {
            let ok = v.is_finite() && v <= hi && if lo_open { v > lo } else { v >= lo };
            if ok {
                Ok(())
            } else {
                let open = if lo_open { "(" } else { "[" };
                Err(format!(
                    "`modulation.fill.{key}` = {v} must be in {open}{lo}, {hi}]{unit}"
                ))
            }
        };
        fill_within("rate_m_s", f.rate_m_s, 0.0, 20.0, false, " m/s")?;
        fill_within("max_offset_m", f.max_offset_m, 0.0, 2.0, false, " m")?;
        fill_within("target_ratio", f.target_ratio, 0.0, 3.0, true, "")?;
        fill_within("lead_share_floor", f.lead_share_floor, 0.0, 1.0, true, "")?;
        fill_within(
            "rise_deadband_ratio",
            f.rise_deadband_ratio,
            0.0,
            1.0,
            false,
            "",
        )?;
        for (preset, rho) in &f.bank_density_kg_per_m3 {
            if !(rho.is_finite() && (500.0..=5000.0).contains(rho)) {
                return Err(format!(
                    "`modulation.fill.bank_density_kg_per_m3.{preset}` = {rho} must be in [500, 5000] kg/m³"
                ));
            }
        }
        for (key, table) in [
            ("pattern_scale", &m.pattern_scale),
            ("taught_pattern_scale", &m.taught_pattern_scale),
        ] {
            for (preset, scale) in table {
                if !(scale.is_finite() && *scale > 0.0 && *scale <= 10.0) {
                    return Err(format!(
                        "`modulation.{key}.{preset}` = {scale} must be in (0, 10]"
                    ));
                }
            }
        }
        let s = &self.state;
        if !(s.joint_limit_margin_rad.is_finite()
            && (0.0..=0.5).contains(&s.joint_limit_margin_rad))
        {
            return Err(format!(
                "`state.joint_limit_margin_rad` = {} must be in [0, 0.5]",
                s.joint_limit_margin_rad
            ));
        }
        positive("state.max_joint_rate_rad_s", s.max_joint_rate_rad_s)?;
        at_most(
            "state.max_joint_rate_rad_s",
            s.max_joint_rate_rad_s,
            20.0,
            "rad/s",
        )?;
        let k = self.tracking.phase_stop_per_m2;
        if !(k.is_finite() && (0.0..=1e4).contains(&k)) {
            return Err(format!(
                "`tracking.phase_stop_per_m2` = {k} must be in [0, 1e4]"
            ));
        }
        positive("state.max_pressure_pa", s.max_pressure_pa)?;
        at_most("state.max_pressure_pa", s.max_pressure_pa, 1e8, "Pa")?;
        self.transfer.validate()?;
        let r = &self.reflex;
        let within = |key: &str, v: f64, lo: f64, hi: f64, lo_open: bool| {
            let ok = v.is_finite() && v <= hi && if lo_open { v > lo } else { v >= lo };
            if ok {
                Ok(())
            } else {
                let open = if lo_open { "(" } else { "[" };
                Err(format!("`reflex.{key}` = {v} must be in {open}{lo}, {hi}]"))
            }
        };
        within("trigger", r.trigger, 0.0, 2.0, true)?;
        within("release", r.release, 0.0, r.trigger, false)?;
        within("lead_s", r.lead_s, 0.0, 1.0, false)?;
        within("rate_filter_hz", r.rate_filter_hz, 0.0, 500.0, true)?;
        within("pattern_sd_factor", r.pattern_sd_factor, 0.0, 100.0, true)?;
        within("pattern_sd_floor_n", r.pattern_sd_floor_n, 0.0, 1e6, false)?;
        within("retract_speed_m_s", r.retract_speed_m_s, 0.0, 5.0, true)?;
        within("max_retract_m", r.max_retract_m, 0.0, 2.0, true)?;
        within("onset_step_m", r.onset_step_m, 0.0, 0.5, false)?;
        within("restore_speed_m_s", r.restore_speed_m_s, 0.0, 5.0, false)?;
        within("track_friction", r.track_friction, 0.0, 2.0, true)?;
        within("reaim_below_deg", r.reaim_below_deg, 0.0, 90.0, false)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = include_str!("../../../config/control.toml");

    #[test]
    fn shipped_config_loads() {
        let c = ControlConfig::from_toml_str(SHIPPED, "config/control.toml").unwrap();
        // The taught cycle's pattern is the taught cycle's own force in clay.
        assert_eq!(c.pattern_scale("clay", PatternKind::Taught).unwrap(), 1.0);
        for kind in [PatternKind::Experts, PatternKind::Taught] {
            for preset in ["clay", "gravel", "sand"] {
                assert!(c.pattern_scale(preset, kind).is_ok(), "{preset} {kind:?}");
            }
        }
        let e = c
            .pattern_scale("peat", PatternKind::Experts)
            .unwrap_err()
            .to_string();
        assert!(e.contains("modulation.pattern_scale.peat"), "{e}");
        let e = c
            .pattern_scale("peat", PatternKind::Taught)
            .unwrap_err()
            .to_string();
        assert!(e.contains("modulation.taught_pattern_scale.peat"), "{e}");
        assert_eq!(c.fill_density("clay").unwrap(), 2000.0);
        let e = c.fill_density("peat").unwrap_err().to_string();
        assert!(e.contains("bank_density_kg_per_m3.peat"), "{e}");
    }

    #[test]
    fn bad_values_name_their_key() {
        for (from, to, key) in [
            ("f_margin_n = 80000.0", "f_margin_n = -1.0", "f_margin_n"),
            (
                "phase_stop_per_m2 = 25.0",
                "phase_stop_per_m2 = -1.0",
                "phase_stop_per_m2",
            ),
            (
                "contact_force_n =",
                "contact_force_n = nan #",
                "contact_force_n",
            ),
            (
                "clay = 1.1 ",
                "clay = 0.0 ",
                "modulation.pattern_scale.clay",
            ),
            (
                "gravel = 0.85 ",
                "gravel = -1 ",
                "modulation.taught_pattern_scale.gravel",
            ),
            ("window_s = 2.0", "window_s = 0.0", "adaptive.window_s"),
            (
                "scale_range = [0.3, 1.5]",
                "scale_range = [1.5, 0.3]",
                "adaptive.scale_range",
            ),
            (
                "bandwidth_hz = [20.0, 20.0, 20.0]",
                "bandwidth_hz = [20.0, 400.0, 20.0]",
                "bandwidth_hz[1]",
            ),
            (
                "max_pressure_pa =",
                "max_pressure_pa = 0.0 #",
                "max_pressure_pa",
            ),
            ("trigger = ", "trigger = 0.0 #", "reflex.trigger"),
            ("release = ", "release = 1.9 #", "reflex.release"),
            ("lead_s = ", "lead_s = -1 #", "reflex.lead_s"),
            (
                "reaim_below_deg = ",
                "reaim_below_deg = 91 #",
                "reflex.reaim_below_deg",
            ),
            ("rate_m_s = ", "rate_m_s = -1 #", "fill.rate_m_s"),
            ("max_offset_m = ", "max_offset_m = 3 #", "fill.max_offset_m"),
            ("target_ratio = ", "target_ratio = 0 #", "fill.target_ratio"),
            (
                "lead_share_floor = ",
                "lead_share_floor = 0 #",
                "fill.lead_share_floor",
            ),
            (
                "rise_deadband_ratio = ",
                "rise_deadband_ratio = -0.1 #",
                "fill.rise_deadband_ratio",
            ),
            (
                "sand = 1700.0",
                "sand = 17.0",
                "bank_density_kg_per_m3.sand",
            ),
        ] {
            assert!(SHIPPED.contains(from), "{from}");
            let text = SHIPPED.replacen(from, to, 1);
            let e = ControlConfig::from_toml_str(&text, "control.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{key}: {e}");
        }
        let e = ControlConfig::from_toml_str(&format!("{SHIPPED}\nbogus = 1\n"), "control.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bogus"), "{e}");
    }
}
