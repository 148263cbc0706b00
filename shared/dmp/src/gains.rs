//! Gains of the transformation and canonical systems, their presets, and the
//! `config/dmp.toml` file that selects them.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::DmpError;

/// The cycle duration every demonstration is normalised to (thesis §3.2: the experts'
/// mean excavation time, Table 3.2) and the DMP's τ by default.
pub const CYCLE_TAU_S: f64 = 6.5;

/// α_s = ln 100: the phase falls from 1 to 0.01 at t = τ (as movement_primitives'
/// `goal_s = 0.01`). The thesis gives no α_s.
pub const ALPHA_S_DEFAULT: f64 = 4.605_170_185_988_092;

/// Gains of one DMP (thesis eq. 2.4 and 2.6 in first-order form, DESIGN §5).
///
/// Units, with y in m (or rad for φ) and C dimensionless (|C| ≤ 1, DESIGN §6):
/// α_y, β_y, α_s dimensionless; c1 in m (rad) per unit C; c2 in m·s (rad·s) per unit C.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpGains {
    /// α_y: damping gain of τ v̇ = α_y(β_y(g − y) − v) + …; range (0, 200].
    pub alpha_y: f64,
    /// β_y: spring gain (per α_y); ζ = ½·√(α_y/β_y), critical at β_y = α_y/4; range (0, 200].
    pub beta_y: f64,
    /// α_s: canonical decay, τ ṡ = −α_s s (eq. 2.4); s(τ) = e^(−α_s); range (0, 50].
    pub alpha_s: f64,
    /// c1: velocity-level coupling, τ ẏ = v + c1 C; range [0, 100].
    pub c1: f64,
    /// c2: acceleration-level coupling, τ v̇ = … + c2 Ċ; range [0, 1000].
    pub c2: f64,
}

impl DmpGains {
    /// The thesis's gains (§2.4, eq. 2.6): α_y = 5, β_y = √20, c1 = 0.05, c2 = 0.3, with
    /// our α_s = ln 100. ζ = ½√(5/√20) ≈ 0.53: under-damped (the thesis's "β = α/4 is
    /// critical" is right as a rule, but 5/4 ≠ √20). With τ = 6.5 s the coupling is inert:
    /// a constant unit C shifts the path by only c1/β_y ≈ 11 mm.
    pub const THESIS: DmpGains = DmpGains {
        alpha_y: 5.0,
        beta_y: 4.472_135_954_999_58,
        alpha_s: ALPHA_S_DEFAULT,
        c1: 0.05,
        c2: 0.3,
    };

    /// The project's default (DESIGN §6; the reasoning and the measurements behind it are
    /// in `config/dmp.toml`), for τ = [`CYCLE_TAU_S`]: α_y = 25, β_y = α_y/4 (critically
    /// damped, Ijspeert et al. 2013), α_s = ln 100, c1 = 1.625 m (c1/τ = 0.25 m/s; steady
    /// shift c1/β_y = 0.26 m per unit C), c2 = 0 (no acceleration-level term).
    pub const DEFAULT: DmpGains = DmpGains {
        alpha_y: 25.0,
        beta_y: 6.25,
        alpha_s: ALPHA_S_DEFAULT,
        c1: 1.625,
        c2: 0.0,
    };

    /// A preset by name: `"default"` or `"thesis"`.
    pub fn preset(name: &str) -> Result<DmpGains, DmpError> {
        match name {
            "default" => Ok(Self::DEFAULT),
            "thesis" => Ok(Self::THESIS),
            other => Err(DmpError::UnknownPreset(other.to_owned())),
        }
    }

    /// Check every gain against its range; the error names the key (`gains.<name>`).
    pub fn validate(&self) -> Result<(), DmpError> {
        check_open("gains.alpha_y", self.alpha_y, 200.0, "(0, 200]")?;
        check_open("gains.beta_y", self.beta_y, 200.0, "(0, 200]")?;
        check_open("gains.alpha_s", self.alpha_s, 50.0, "(0, 50]")?;
        check_closed("gains.c1", self.c1, 100.0, "[0, 100] (m or rad per unit C)")?;
        check_closed(
            "gains.c2",
            self.c2,
            1000.0,
            "[0, 1000] (m·s or rad·s per unit C)",
        )?;
        Ok(())
    }

    /// Damping ratio ζ = α_y / (2√(α_y β_y)) of the transformation system (independent of τ).
    pub fn damping_ratio(&self) -> f64 {
        self.alpha_y / (2.0 * (self.alpha_y * self.beta_y).sqrt())
    }

    /// Steady-state shift of y under a constant coupling C, per unit C: c1/β_y (from
    /// τ ẏ = v + c1 C = 0 and α_y(β_y(g − y) − v) = 0 once f ≈ 0). Independent of τ.
    pub fn steady_shift_per_unit_c(&self) -> f64 {
        self.c1 / self.beta_y
    }
}

impl Default for DmpGains {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// `lo < value ≤ hi`, finite.
fn check_open(key: &'static str, value: f64, hi: f64, range: &'static str) -> Result<(), DmpError> {
    if value.is_finite() && value > 0.0 && value <= hi {
        Ok(())
    } else {
        Err(DmpError::OutOfRange { key, value, range })
    }
}

/// `0 ≤ value ≤ hi`, finite.
fn check_closed(
    key: &'static str,
    value: f64,
    hi: f64,
    range: &'static str,
) -> Result<(), DmpError> {
    if value.is_finite() && (0.0..=hi).contains(&value) {
        Ok(())
    } else {
        Err(DmpError::OutOfRange { key, value, range })
    }
}

/// The contents of `config/dmp.toml`: τ, the basis size and the gains shared by the
/// planner (which imitates and sends weights) and the controller (which steps them).
/// Both must use the same file: the weights are only meaningful with the gains they
/// were fitted with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DmpConfig {
    /// τ of every DMP (s): the normalised cycle duration; range (0, 100].
    pub tau_s: f64,
    /// Basis functions per dimension; range 2..=[`MAX_BASIS`](crate::MAX_BASIS).
    pub basis: usize,
    /// The gains.
    pub gains: DmpGains,
}

impl Default for DmpConfig {
    fn default() -> Self {
        Self {
            tau_s: CYCLE_TAU_S,
            basis: 30,
            gains: DmpGains::DEFAULT,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    tau_s: f64,
    basis: usize,
    gains: GainsFile,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GainsFile {
    preset: Option<String>,
    alpha_y: Option<f64>,
    beta_y: Option<f64>,
    alpha_s: Option<f64>,
    c1: Option<f64>,
    c2: Option<f64>,
}

impl DmpConfig {
    /// Parse and validate TOML text. `[gains]` may name a `preset` (`"default"` when
    /// absent); each gain key given overrides the preset's value.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<DmpConfig, DmpError> {
        let file: ConfigFile = toml::from_str(text).map_err(|e| DmpError::Config {
            origin: origin.to_owned(),
            reason: e.to_string().trim_end().replace('\n', " "),
        })?;
        // Every error of the file names it.
        let in_file = |e: DmpError| DmpError::Config {
            origin: origin.to_owned(),
            reason: e.to_string(),
        };
        let base =
            DmpGains::preset(file.gains.preset.as_deref().unwrap_or("default")).map_err(in_file)?;
        let gains = DmpGains {
            alpha_y: file.gains.alpha_y.unwrap_or(base.alpha_y),
            beta_y: file.gains.beta_y.unwrap_or(base.beta_y),
            alpha_s: file.gains.alpha_s.unwrap_or(base.alpha_s),
            c1: file.gains.c1.unwrap_or(base.c1),
            c2: file.gains.c2.unwrap_or(base.c2),
        };
        let config = DmpConfig {
            tau_s: file.tau_s,
            basis: file.basis,
            gains,
        };
        config.validate().map_err(in_file)?;
        Ok(config)
    }

    /// Read, parse and validate a file (normally `config/dmp.toml`).
    pub fn load(path: &Path) -> Result<DmpConfig, DmpError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| DmpError::Config {
            origin: origin.clone(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Check τ, the basis size and the gains; the error names the key.
    pub fn validate(&self) -> Result<(), DmpError> {
        check_open("tau_s", self.tau_s, 100.0, "(0, 100] s")?;
        crate::dmp::check_basis("basis", self.basis)?;
        self.gains.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = include_str!("../../../config/dmp.toml");

    #[test]
    fn shipped_config_is_the_default() {
        let config = DmpConfig::from_toml_str(SHIPPED, "config/dmp.toml").unwrap();
        assert_eq!(config, DmpConfig::default());
    }

    #[test]
    fn presets_validate_and_have_the_stated_damping() {
        DmpGains::THESIS.validate().unwrap();
        DmpGains::DEFAULT.validate().unwrap();
        assert!((DmpGains::THESIS.damping_ratio() - 0.529).abs() < 1e-3);
        assert!((DmpGains::DEFAULT.damping_ratio() - 1.0).abs() < 1e-12);
        assert!((DmpGains::THESIS.beta_y - 20f64.sqrt()).abs() < 1e-12);
        assert!((ALPHA_S_DEFAULT - 100f64.ln()).abs() < 1e-12);
    }

    #[test]
    fn bad_gains_name_their_key() {
        type Spoil = fn(&mut DmpGains);
        let cases: [(Spoil, &str); 6] = [
            (|g| g.alpha_y = -1.0, "gains.alpha_y"),
            (|g| g.beta_y = f64::NAN, "gains.beta_y"),
            (|g| g.alpha_s = 0.0, "gains.alpha_s"),
            (|g| g.c1 = -0.1, "gains.c1"),
            (|g| g.c2 = f64::INFINITY, "gains.c2"),
            (|g| g.alpha_y = 1e6, "gains.alpha_y"),
        ];
        for (spoil, key) in cases {
            let mut gains = DmpGains::DEFAULT;
            spoil(&mut gains);
            match gains.validate() {
                Err(DmpError::OutOfRange { key: k, .. }) => assert_eq!(k, key),
                other => panic!("{key}: expected OutOfRange, got {other:?}"),
            }
            let message = gains.validate().unwrap_err().to_string();
            assert!(message.contains(key), "{message}");
        }
    }

    #[test]
    fn config_preset_and_overrides() {
        let text = "tau_s = 6.5\nbasis = 20\n[gains]\npreset = \"thesis\"\nc1 = 0.5\n";
        let config = DmpConfig::from_toml_str(text, "t").unwrap();
        assert_eq!(
            config.gains,
            DmpGains {
                c1: 0.5,
                ..DmpGains::THESIS
            }
        );
        assert_eq!(config.basis, 20);
    }

    #[test]
    fn config_errors_name_the_key() {
        let unknown = "tau_s = 6.5\nbasis = 30\n[gains]\nc3 = 1.0\n";
        let e = DmpConfig::from_toml_str(unknown, "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c3"), "{e}");
        let preset = "tau_s = 6.5\nbasis = 30\n[gains]\npreset = \"fast\"\n";
        let e = DmpConfig::from_toml_str(preset, "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("gains.preset") && e.contains("fast"), "{e}");
        let tau = "tau_s = -1.0\nbasis = 30\n[gains]\n";
        let e = DmpConfig::from_toml_str(tau, "t").unwrap_err().to_string();
        assert!(e.contains("tau_s"), "{e}");
        let basis = "tau_s = 6.5\nbasis = 65\n[gains]\n";
        let e = DmpConfig::from_toml_str(basis, "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("basis") && e.contains("64"), "{e}");
        let gain = "tau_s = 6.5\nbasis = 30\n[gains]\nbeta_y = -2.0\n";
        let e = DmpConfig::from_toml_str(gain, "t").unwrap_err().to_string();
        assert!(e.contains("gains.beta_y"), "{e}");
    }
}
