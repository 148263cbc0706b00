//! Soil: the medium presets and the force the soil puts on a bucket's cutting edge.
//!
//! * [`SoilPreset`] / [`SoilPresets`] — clay, gravel and sand from `config/soil.toml`, one
//!   preset per medium, used unchanged in every scenario (DESIGN §8).
//! * [`fundamental_earthmoving`] — the Fundamental Earthmoving Equation of Reece (1964) in
//!   the form of McKyes (1985), *Soil Cutting and Tillage*, exactly as DESIGN §8
//!   writes it, with the failure angle β found by minimising the force.
//! * [`digging_resistance`] — the FEE plus the terms that make a real bucket an order of
//!   magnitude harder to drag than the bare 2-D wedge: the bearing resistance of the blunt
//!   cutting lip ([`lip_penetration_n`]) and the surcharge of soil already heaped ahead of
//!   and in the bucket (`q` of the FEE). The payload's weight is separate
//!   ([`payload_force_n`]) because it acts at the payload's centre of mass, not the edge.
//! * [`zelenin_band`] / [`zelenin_check`] — Zelenin's empirical digging resistance, the
//!   independent band the model is checked against.
//!
//! # Cut frame and sign conventions
//!
//! The FEE is a 2-D model in the *cut frame*: `travel` is the unit direction in which the
//! cutting edge moves, `away_from_soil` the unit normal to it on the free-surface side. The
//! rake angle α is the angle between the blade and the surface *behind* the edge: the
//! blade leaves the edge along `−cos α · travel + sin α · away_from_soil` (α = 90° is a
//! blade square to the travel, α < 90° leans back over the cut). [`CutFrame::from_blade`]
//! builds the frame from the edge velocity and the blade direction.
//!
//! The soil pushes on the blade with a force P at the soil–tool friction angle δ to the
//! blade normal (McKyes 1985): on the tool it is
//! `−P sin(α+δ) · travel − P cos(α+δ) · away_from_soil`, i.e. a *tangential* part that
//! resists the motion and a *normal* part that pulls the tool into the soil (positive) or
//! lifts it out (negative, when α + δ > 90°). The lip term acts against the travel only.
//! [`SoilForce::on_tool_n`] turns the two components into a machine-frame vector.
//!
//! Every function here is pure, allocation-free and returns a typed error instead of NaN.

use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_2, PI};
use std::fmt;
use std::path::Path;

use nalgebra::Vector2;
use serde::Deserialize;

/// Standard acceleration of gravity, m/s² (CGPM 1901, exact by definition).
pub const STANDARD_GRAVITY_M_PER_S2: f64 = 9.806_65;

/// Where the presets live, relative to the repository root.
pub const DEFAULT_PRESETS_PATH: &str = "config/soil.toml";

/// Cutting-lip thickness of a 1.5–1.8 m³ bucket, m: DESIGN §8 gives 0.03–0.04 m for this
/// class (a worn edge plate plus weld bead); the middle of that band.
pub const DEFAULT_LIP_THICKNESS_M: f64 = 0.035;

// ---------------------------------------------------------------------------------------
// Presets
// ---------------------------------------------------------------------------------------

/// One soil medium: everything the soil-force model needs, in SI units (angles in degrees
/// as written in the TOML; use the `_rad` accessors in formulas).
///
/// Build it from `config/soil.toml` with [`SoilPresets`]; every field there carries its
/// unit, range and source.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SoilPreset {
    /// Bulk density of the soil in the bank (in place), kg/m³.
    pub density_kg_per_m3: f64,
    /// Cohesion c, Pa.
    pub cohesion_pa: f64,
    /// Soil–tool adhesion c_a, Pa (≤ cohesion).
    pub adhesion_pa: f64,
    /// Internal friction angle φ, degrees.
    pub internal_friction_deg: f64,
    /// Soil–tool (soil–steel) friction angle δ, degrees (≤ φ).
    pub soil_tool_friction_deg: f64,
    /// Swell factor: loose volume / bank volume, ≥ 1.
    pub swell_factor: f64,
    /// Angle of repose of the loose (dug) soil, degrees: the slope a cohesionless heap
    /// stands at.
    pub repose_angle_deg: f64,
    /// Apparent cohesion of the loose soil in the bucket, Pa (stickiness: lets a heap
    /// stand steeper than its repose angle, Culmann's critical height).
    pub loose_cohesion_pa: f64,
    /// Lower end of Zelenin's blow count C for this medium (dimensionless).
    pub zelenin_blow_count_min: f64,
    /// Upper end of Zelenin's blow count C for this medium (dimensionless).
    pub zelenin_blow_count_max: f64,
}

impl SoilPreset {
    /// φ in radians.
    pub fn internal_friction_rad(&self) -> f64 {
        self.internal_friction_deg.to_radians()
    }

    /// δ in radians.
    pub fn soil_tool_friction_rad(&self) -> f64 {
        self.soil_tool_friction_deg.to_radians()
    }

    /// Unit weight γ·g of the bank soil, N/m³.
    pub fn unit_weight_n_per_m3(&self) -> f64 {
        self.density_kg_per_m3 * STANDARD_GRAVITY_M_PER_S2
    }

    /// Density of loosened soil (in the bucket, in a spill heap), kg/m³: bank / swell.
    pub fn loose_density_kg_per_m3(&self) -> f64 {
        self.density_kg_per_m3 / self.swell_factor
    }

    /// Mass of a bank volume, kg. The terrain reports cut volumes in bank m³.
    pub fn bank_mass_kg(&self, bank_volume_m3: f64) -> f64 {
        bank_volume_m3 * self.density_kg_per_m3
    }

    /// Loose volume a bank volume occupies once dug, m³ (bank × swell).
    pub fn loose_volume_m3(&self, bank_volume_m3: f64) -> f64 {
        bank_volume_m3 * self.swell_factor
    }

    /// The steepest side slope, rad, at which a heap of this loose soil stands
    /// `width_m` wide: a hip-roofed heap of side slope ψ is (w/2) tan ψ high, and stands
    /// while that is below Culmann's critical height of a slope of angle ψ,
    /// H_c = 4 c sin ψ cos φ / (γ (1 − cos(ψ − φ))) (Culmann 1866; Das, *Principles of
    /// Geotechnical Engineering*, slope stability), with the loose soil's apparent
    /// cohesion c, its repose angle as φ and its loose unit weight γ. Cohesionless soil
    /// stands at its repose angle; a sticky one steeper (at most 80°).
    pub fn heap_angle_rad(&self, width_m: f64) -> f64 {
        let phi = self.repose_angle_deg.to_radians();
        let gamma = self.loose_density_kg_per_m3() * STANDARD_GRAVITY_M_PER_S2;
        let c = self.loose_cohesion_pa;
        let stands = |psi: f64| {
            let critical = 4.0 * c * psi.sin() * phi.cos() / (gamma * (1.0 - (psi - phi).cos()));
            critical >= 0.5 * width_m * psi.tan()
        };
        let (mut lo, mut hi) = (phi, 80f64.to_radians());
        if c <= 0.0 || width_m.is_nan() || width_m <= 0.0 || !stands(lo + 1e-6) {
            return phi;
        }
        if stands(hi) {
            return hi;
        }
        // Taller heaps are less stable: bisect the last angle that stands.
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if stands(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// Surcharge pressure of a heap of loosened soil `height_m` high, Pa
    /// (q = ρ_loose g h; zero for a non-positive height).
    pub fn surcharge_pa_from_heap(&self, height_m: f64) -> f64 {
        if height_m > 0.0 {
            self.loose_density_kg_per_m3() * STANDARD_GRAVITY_M_PER_S2 * height_m
        } else {
            0.0
        }
    }

    /// Checks every value against its physical range; the error names the key.
    pub fn validate(&self) -> Result<(), SoilConfigError> {
        self.validate_as("soil preset", "")
    }

    fn validate_as(&self, origin: &str, prefix: &str) -> Result<(), SoilConfigError> {
        let check = |key: &str, value: f64, min: f64, max: f64, allowed: String| {
            if value >= min && value <= max {
                Ok(())
            } else {
                Err(SoilConfigError::OutOfRange {
                    origin: origin.to_owned(),
                    key: format!("{prefix}{key}"),
                    value,
                    allowed,
                })
            }
        };
        check(
            "density_kg_per_m3",
            self.density_kg_per_m3,
            1000.0,
            3000.0,
            "[1000, 3000] kg/m³".into(),
        )?;
        check(
            "cohesion_pa",
            self.cohesion_pa,
            0.0,
            500e3,
            "[0, 500000] Pa".into(),
        )?;
        check(
            "adhesion_pa",
            self.adhesion_pa,
            0.0,
            self.cohesion_pa.clamp(0.0, 500e3),
            format!("[0, cohesion_pa = {}] Pa", self.cohesion_pa),
        )?;
        check(
            "internal_friction_deg",
            self.internal_friction_deg,
            0.0,
            60.0,
            "[0, 60] degrees".into(),
        )?;
        check(
            "soil_tool_friction_deg",
            self.soil_tool_friction_deg,
            0.0,
            self.internal_friction_deg.clamp(0.0, 60.0),
            format!(
                "[0, internal_friction_deg = {}] degrees",
                self.internal_friction_deg
            ),
        )?;
        check("swell_factor", self.swell_factor, 1.0, 2.0, "[1, 2]".into())?;
        check(
            "repose_angle_deg",
            self.repose_angle_deg,
            10.0,
            60.0,
            "[10, 60]".into(),
        )?;
        check(
            "loose_cohesion_pa",
            self.loose_cohesion_pa,
            0.0,
            self.cohesion_pa.max(0.0),
            format!("[0, cohesion_pa = {}]", self.cohesion_pa),
        )?;
        check(
            "zelenin_blow_count_min",
            self.zelenin_blow_count_min,
            0.1,
            50.0,
            "[0.1, 50]".into(),
        )?;
        check(
            "zelenin_blow_count_max",
            self.zelenin_blow_count_max,
            self.zelenin_blow_count_min.clamp(0.1, 50.0),
            50.0,
            format!(
                "[zelenin_blow_count_min = {}, 50]",
                self.zelenin_blow_count_min
            ),
        )?;
        Ok(())
    }
}

/// The file layout of `config/soil.toml`: one `[preset.NAME]` table per medium.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SoilFile {
    preset: BTreeMap<String, SoilPreset>,
}

/// The validated soil presets, by name (`clay`, `gravel`, `sand` in the shipped file).
#[derive(Debug, Clone, PartialEq)]
pub struct SoilPresets {
    origin: String,
    presets: BTreeMap<String, SoilPreset>,
}

impl SoilPresets {
    /// Parses and validates presets from TOML text; `origin` (a path or a label) prefixes
    /// every error message.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, SoilConfigError> {
        let file: SoilFile = toml::from_str(text).map_err(|e| SoilConfigError::Parse {
            origin: origin.to_owned(),
            detail: e.to_string().trim_end().replace('\n', " "),
        })?;
        if file.preset.is_empty() {
            return Err(SoilConfigError::Empty {
                origin: origin.to_owned(),
            });
        }
        for (name, preset) in &file.preset {
            preset.validate_as(origin, &format!("preset.{name}."))?;
        }
        Ok(Self {
            origin: origin.to_owned(),
            presets: file.preset,
        })
    }

    /// Reads, parses and validates a presets file.
    pub fn load(path: &Path) -> Result<Self, SoilConfigError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| SoilConfigError::Read {
            origin: origin.clone(),
            detail: e.to_string(),
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// The preset called `name`; the error lists the known names.
    pub fn get(&self, name: &str) -> Result<&SoilPreset, SoilConfigError> {
        self.presets
            .get(name)
            .ok_or_else(|| SoilConfigError::UnknownPreset {
                origin: self.origin.clone(),
                name: name.to_owned(),
                known: self.names().collect::<Vec<_>>().join(", "),
            })
    }

    /// The preset names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.presets.keys().map(String::as_str)
    }

    /// Where the presets came from (path or label).
    pub fn origin(&self) -> &str {
        &self.origin
    }
}

/// What is wrong with a presets file, naming the file and the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SoilConfigError {
    /// The file could not be read.
    #[error("cannot read {origin}: {detail}")]
    Read {
        /// Path.
        origin: String,
        /// The OS's reason.
        detail: String,
    },
    /// Not valid TOML, a missing key, or an unknown key (the TOML error names it).
    #[error("{origin}: {detail}")]
    Parse {
        /// Path or label.
        origin: String,
        /// The parser's message.
        detail: String,
    },
    /// No `[preset.NAME]` table at all.
    #[error("{origin}: no soil presets (expected [preset.NAME] tables)")]
    Empty {
        /// Path or label.
        origin: String,
    },
    /// A value outside its physical range.
    #[error("{origin}: {key} = {value} is outside the allowed range {allowed}")]
    OutOfRange {
        /// Path or label.
        origin: String,
        /// Dotted key, e.g. `preset.clay.internal_friction_deg`.
        key: String,
        /// The value found.
        value: f64,
        /// The allowed range, with its unit.
        allowed: String,
    },
    /// `get` with a name that is not in the file.
    #[error("{origin}: unknown soil preset {name:?}; known presets: {known}")]
    UnknownPreset {
        /// Path or label.
        origin: String,
        /// The name asked for.
        name: String,
        /// The names available, comma-separated.
        known: String,
    },
}

// ---------------------------------------------------------------------------------------
// Fundamental Earthmoving Equation
// ---------------------------------------------------------------------------------------

/// Inputs of the Fundamental Earthmoving Equation, SI units, angles in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeeInput {
    /// Unit weight γ·g of the soil, N/m³.
    pub unit_weight_n_per_m3: f64,
    /// Cohesion c, Pa.
    pub cohesion_pa: f64,
    /// Soil–tool adhesion c_a, Pa.
    pub adhesion_pa: f64,
    /// Surcharge q on the soil surface above the failure wedge, Pa.
    pub surcharge_pa: f64,
    /// Internal friction angle φ, rad, in [0, π/2).
    pub internal_friction_rad: f64,
    /// Soil–tool friction angle δ, rad, in [0, π/2).
    pub soil_tool_friction_rad: f64,
    /// Rake angle α of the blade, rad, in (0, π) (see the module doc).
    pub rake_angle_rad: f64,
    /// Cutting depth d below the free surface, m (≥ 0).
    pub depth_m: f64,
    /// Blade width w, m (≥ 0).
    pub width_m: f64,
}

/// The dimensionless FEE factors at one failure angle β.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeeFactors {
    /// N_γ = (cot α + cot β) / (2D).
    pub n_gamma: f64,
    /// N_c = (1 + cot β cot(β+φ)) / D.
    pub n_c: f64,
    /// N_q = (cot α + cot β) / D.
    pub n_q: f64,
    /// N_a = (1 − cot α cot(β+φ)) / D.
    pub n_a: f64,
}

/// The FEE solution at the force-minimising failure angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeeResult {
    /// Magnitude P of the blade force, N (at δ to the blade normal).
    pub force_n: f64,
    /// The failure angle β* that minimises P, rad (the failure plane's angle to the
    /// free surface).
    pub failure_angle_rad: f64,
    /// The factors at β*.
    pub factors: FeeFactors,
    /// Component against the travel, P sin(α+δ), N.
    pub tangential_n: f64,
    /// Component normal to the travel, pulling the tool into the soil, P cos(α+δ), N.
    pub normal_n: f64,
}

/// Why no soil force could be computed. Never a NaN instead.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SoilForceError {
    /// An input is NaN or infinite.
    #[error("{field} must be finite, got {value}")]
    NonFinite {
        /// Input name.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// An input that must be ≥ 0 is negative.
    #[error("{field} must be >= 0, got {value}")]
    Negative {
        /// Input name.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// An angle outside the range the model is defined on.
    #[error("{field} = {value} rad is outside the allowed range {allowed}")]
    AngleOutOfRange {
        /// Input name.
        field: &'static str,
        /// The value given, rad.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// α + δ + φ ≥ π: D = cos(α+δ) + sin(α+δ) cot(β+φ) ≤ 0 for every β, so the wedge
    /// mechanism does not exist (the blade faces back over the cut).
    #[error(
        "no failure wedge: rake {rake_angle_rad} rad + soil-tool friction + internal friction = {sum_rad} rad must be < π (D <= 0 for every failure angle)"
    )]
    NoFailureWedge {
        /// α, rad.
        rake_angle_rad: f64,
        /// α + δ + φ, rad.
        sum_rad: f64,
    },
}

/// The FEE factors at failure angle `failure_angle_rad` (β); `None` where the wedge does
/// not exist: β outside (0, π − φ), α outside (0, π), or D ≤ 0.
pub fn fee_factors(
    rake_angle_rad: f64,
    soil_tool_friction_rad: f64,
    internal_friction_rad: f64,
    failure_angle_rad: f64,
) -> Option<FeeFactors> {
    let (alpha, delta, phi, beta) = (
        rake_angle_rad,
        soil_tool_friction_rad,
        internal_friction_rad,
        failure_angle_rad,
    );
    if !(alpha > 0.0 && alpha < PI && beta > 0.0 && beta + phi < PI) {
        return None;
    }
    let cot_alpha = 1.0 / alpha.tan();
    let cot_beta = 1.0 / beta.tan();
    let cot_beta_phi = 1.0 / (beta + phi).tan();
    let d = (alpha + delta).cos() + (alpha + delta).sin() * cot_beta_phi;
    // D = sin(α+δ+β+φ) / sin(β+φ); below 1e-12 the factors overflow any useful range.
    if d.is_nan() || d <= 1e-12 || !cot_alpha.is_finite() || !cot_beta.is_finite() {
        return None;
    }
    let factors = FeeFactors {
        n_gamma: (cot_alpha + cot_beta) / (2.0 * d),
        n_c: (1.0 + cot_beta * cot_beta_phi) / d,
        n_q: (cot_alpha + cot_beta) / d,
        n_a: (1.0 - cot_alpha * cot_beta_phi) / d,
    };
    let finite = factors.n_gamma.is_finite()
        && factors.n_c.is_finite()
        && factors.n_q.is_finite()
        && factors.n_a.is_finite();
    finite.then_some(factors)
}

/// Scan points over the valid β range before the golden-section refinement (fallback).
const FAILURE_ANGLE_SCAN_POINTS: usize = 24;
/// Width of the final β bracket of the fallback, rad (F is flat at its minimum: the force
/// error is ~1e-12).
const FAILURE_ANGLE_TOLERANCE_RAD: f64 = 1e-7;

/// Force per unit width and depth, F / (d w) = γ d N_γ + c N_c + q N_q + c_a N_a, Pa.
#[derive(Debug, Clone, Copy)]
struct FeeWeights {
    gamma_d: f64,
    c: f64,
    q: f64,
    c_a: f64,
}

impl FeeWeights {
    fn value(&self, f: &FeeFactors) -> f64 {
        self.gamma_d * f.n_gamma + self.c * f.n_c + self.q * f.n_q + self.c_a * f.n_a
    }
}

/// The wedge geometry in terms of u = cot β, for one (α, δ, φ).
///
/// With a = cot α, s = tan φ, C = cos(α+δ), S = sin(α+δ) and cot(β+φ) = (u − s)/(1 + u s):
/// D = den(u)/(1 + u s) with den(u) = p u + r, p = C s + S, r = C − S s, and
/// N_γ = (a + u)(1 + u s)/(2 den), N_q = 2 N_γ, N_c = (1 + u²)/den,
/// N_a = (1 + a s + (s − a) u)/den. 1 + u s = sin(β+φ)/(sin β cos φ) > 0 on the whole
/// range, so D > 0 ⇔ den > 0 ⇔ u > u_min = −r/p (p cos φ = sin(α+δ+φ) > 0).
#[derive(Debug, Clone, Copy)]
struct Wedge {
    cot_alpha: f64,
    tan_phi: f64,
    p: f64,
    r: f64,
}

impl Wedge {
    fn new(alpha: f64, delta: f64, phi: f64) -> Self {
        let (sin, cos) = (alpha + delta).sin_cos();
        let tan_phi = phi.tan();
        Self {
            cot_alpha: 1.0 / alpha.tan(),
            tan_phi,
            p: cos * tan_phi + sin,
            r: cos - sin * tan_phi,
        }
    }

    fn factors(&self, u: f64) -> Option<FeeFactors> {
        let (a, s) = (self.cot_alpha, self.tan_phi);
        let den = self.p * u + self.r;
        if den.is_nan() || den <= 1e-12 || !u.is_finite() {
            return None;
        }
        let n_gamma = (a + u) * (1.0 + u * s) / (2.0 * den);
        Some(FeeFactors {
            n_gamma,
            n_c: (1.0 + u * u) / den,
            n_q: 2.0 * n_gamma,
            n_a: (1.0 + a * s + (s - a) * u) / den,
        })
    }

    /// The closed-form minimiser of F over u > u_min, when it exists.
    ///
    /// F/(d w) = (A u² + B u + E)/(p (u − u_min)) with k = γ d / 2 + q, A = k s + c,
    /// B = k (1 + a s) + c_a (s − a), E = k a + c + c_a (1 + a s). Setting the derivative
    /// to zero gives u* = u_min + √(N(u_min)/A), N the numerator, which needs A > 0 and
    /// N(u_min) > 0; otherwise (φ = 0 and c = 0, or a dominant negative adhesion term)
    /// `None` and the caller searches numerically.
    fn closed_form_minimiser(&self, w: &FeeWeights) -> Option<f64> {
        let (a, s) = (self.cot_alpha, self.tan_phi);
        let k = 0.5 * w.gamma_d + w.q;
        let big_a = k * s + w.c;
        let big_b = k * (1.0 + a * s) + w.c_a * (s - a);
        let big_e = k * a + w.c + w.c_a * (1.0 + a * s);
        let u_min = -self.r / self.p;
        let numerator_at_min = (big_a * u_min + big_b) * u_min + big_e;
        // Relative guards: below them the optimum runs off to β → 0 or β → β_max.
        let scale = big_a.abs() + big_b.abs() + big_e.abs();
        if big_a <= 1e-12 * scale || numerator_at_min <= 1e-12 * scale * (1.0 + u_min * u_min) {
            return None;
        }
        let u = u_min + (numerator_at_min / big_a).sqrt();
        u.is_finite().then_some(u)
    }
}

/// The Fundamental Earthmoving Equation (Reece 1964; McKyes 1985), exactly as
/// DESIGN §8 writes it:
///
/// F = (γ g d² N_γ + c d N_c + q d N_q + c_a d N_a) w,
/// D = cos(α+δ) + sin(α+δ) cot(β+φ),
/// N_γ = (cot α + cot β)/(2D), N_c = (1 + cot β cot(β+φ))/D,
/// N_a = (1 − cot α cot(β+φ))/D, N_q = (cot α + cot β)/D,
///
/// with the failure angle β chosen to minimise F over the range where D > 0,
/// β ∈ (0, π − α − δ − φ).
///
/// The minimiser is found in closed form: in u = cot β, F is a quadratic over a linear
/// function of u, whose minimum is at u* = u_min + √(N(u_min)/A) (derivation at the
/// private `Wedge` type; no iteration, ≈ 0.1 µs). Where that form does not apply
/// (φ = 0 with c = 0, or a dominant adhesion term) a 24-point scan and a golden-section
/// search find it; tests check both against a 4000-point brute-force scan. With d = 0 the
/// force is zero (β* is then the minimiser of the strength terms alone). The force is
/// clamped at zero: a negative F can only come from a large adhesion term with a very
/// small rake angle, outside the model's use.
pub fn fundamental_earthmoving(input: &FeeInput) -> Result<FeeResult, SoilForceError> {
    let fields = [
        ("unit_weight_n_per_m3", input.unit_weight_n_per_m3),
        ("cohesion_pa", input.cohesion_pa),
        ("adhesion_pa", input.adhesion_pa),
        ("surcharge_pa", input.surcharge_pa),
        ("internal_friction_rad", input.internal_friction_rad),
        ("soil_tool_friction_rad", input.soil_tool_friction_rad),
        ("rake_angle_rad", input.rake_angle_rad),
        ("depth_m", input.depth_m),
        ("width_m", input.width_m),
    ];
    for (field, value) in fields {
        if !value.is_finite() {
            return Err(SoilForceError::NonFinite { field, value });
        }
    }
    for (field, value) in fields[..4].iter().chain(&fields[7..]) {
        if *value < 0.0 {
            return Err(SoilForceError::Negative {
                field,
                value: *value,
            });
        }
    }
    let (alpha, delta, phi) = (
        input.rake_angle_rad,
        input.soil_tool_friction_rad,
        input.internal_friction_rad,
    );
    for (field, value) in [
        ("internal_friction_rad", phi),
        ("soil_tool_friction_rad", delta),
    ] {
        if !(0.0..FRAC_PI_2).contains(&value) {
            return Err(SoilForceError::AngleOutOfRange {
                field,
                value,
                allowed: "[0, π/2)",
            });
        }
    }
    if !(alpha > 0.0 && alpha < PI) {
        return Err(SoilForceError::AngleOutOfRange {
            field: "rake_angle_rad",
            value: alpha,
            allowed: "(0, π)",
        });
    }
    let no_wedge = SoilForceError::NoFailureWedge {
        rake_angle_rad: alpha,
        sum_rad: alpha + delta + phi,
    };
    let beta_max = PI - alpha - delta - phi;
    if beta_max <= 1e-9 {
        return Err(no_wedge);
    }

    let mut weights = FeeWeights {
        gamma_d: input.unit_weight_n_per_m3 * input.depth_m,
        c: input.cohesion_pa,
        q: input.surcharge_pa,
        c_a: input.adhesion_pa,
    };
    if weights.gamma_d == 0.0 && weights.c == 0.0 && weights.q == 0.0 && weights.c_a == 0.0 {
        // Nothing to minimise: report the β of the gravity term (the force is zero anyway).
        weights.gamma_d = 1.0;
    }
    let wedge = Wedge::new(alpha, delta, phi);
    let closed = wedge
        .closed_form_minimiser(&weights)
        .and_then(|u| wedge.factors(u).map(|f| (1f64.atan2(u), f))); // β = acot u ∈ (0, π)
    let (beta, factors) = match closed {
        Some(found) => found,
        None => minimise_numerically(alpha, delta, phi, beta_max, &weights).ok_or(no_wedge)?,
    };

    let d = input.depth_m;
    let force_n = ((input.unit_weight_n_per_m3 * d * d * factors.n_gamma
        + input.cohesion_pa * d * factors.n_c
        + input.surcharge_pa * d * factors.n_q
        + input.adhesion_pa * d * factors.n_a)
        * input.width_m)
        .max(0.0);
    Ok(FeeResult {
        force_n,
        failure_angle_rad: beta,
        factors,
        tangential_n: force_n * (alpha + delta).sin(),
        normal_n: force_n * (alpha + delta).cos(),
    })
}

/// Scan + golden-section search for the β minimising F/(d w): the fallback where the
/// closed form does not apply. `None` only if no β of the open range has D > 0, which
/// cannot happen for angles that passed validation.
fn minimise_numerically(
    alpha: f64,
    delta: f64,
    phi: f64,
    beta_max: f64,
    weights: &FeeWeights,
) -> Option<(f64, FeeFactors)> {
    let objective = |beta: f64| -> f64 {
        fee_factors(alpha, delta, phi, beta).map_or(f64::INFINITY, |f| weights.value(&f))
    };
    let step = beta_max / FAILURE_ANGLE_SCAN_POINTS as f64;
    let mut best_index = 0;
    let mut best_value = f64::INFINITY;
    for i in 0..FAILURE_ANGLE_SCAN_POINTS {
        let value = objective(step * (i as f64 + 0.5));
        if value < best_value {
            best_value = value;
            best_index = i;
        }
    }
    if !best_value.is_finite() {
        return None;
    }
    let edge = beta_max * 1e-9;
    let mut lo = (step * (best_index as f64 - 0.5)).max(edge);
    let mut hi = (step * (best_index as f64 + 1.5)).min(beta_max - edge);
    let inv_phi = (5f64.sqrt() - 1.0) / 2.0;
    let mut x1 = hi - inv_phi * (hi - lo);
    let mut x2 = lo + inv_phi * (hi - lo);
    let mut f1 = objective(x1);
    let mut f2 = objective(x2);
    while hi - lo > FAILURE_ANGLE_TOLERANCE_RAD {
        if f1 <= f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - inv_phi * (hi - lo);
            f1 = objective(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + inv_phi * (hi - lo);
            f2 = objective(x2);
        }
    }
    let refined = 0.5 * (lo + hi);
    match fee_factors(alpha, delta, phi, refined) {
        Some(f) if weights.value(&f) <= best_value => Some((refined, f)),
        _ => {
            let beta = step * (best_index as f64 + 0.5);
            fee_factors(alpha, delta, phi, beta).map(|f| (beta, f))
        }
    }
}

// ---------------------------------------------------------------------------------------
// Cutting-lip penetration (bearing capacity)
// ---------------------------------------------------------------------------------------

/// Bearing-capacity factors of a strip footing (dimensionless).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BearingCapacityFactors {
    /// N_c = (N_q − 1) cot φ (Prandtl 1921); π + 2 at φ = 0.
    pub n_c: f64,
    /// N_q = e^{π tan φ} tan²(45° + φ/2) (Reissner 1924).
    pub n_q: f64,
    /// N_γ = 2 (N_q + 1) tan φ (Vesić 1973).
    pub n_gamma: f64,
}

/// Bearing-capacity factors for internal friction angle φ (rad), as tabulated by Vesić
/// (1973) and reproduced in Das, *Principles of Foundation Engineering*, bearing-capacity
/// chapter (e.g.
/// φ = 30°: N_c 30.14, N_q 18.40, N_γ 22.40).
pub fn bearing_capacity_factors(internal_friction_rad: f64) -> BearingCapacityFactors {
    let phi = internal_friction_rad.max(0.0);
    let tan_phi = phi.tan();
    let n_q = (PI * tan_phi).exp() * (PI / 4.0 + phi / 2.0).tan().powi(2);
    // Below 1e-6 rad the cot form loses digits; its limit is π + 2.
    let n_c = if phi < 1e-6 {
        PI + 2.0
    } else {
        (n_q - 1.0) / tan_phi
    };
    BearingCapacityFactors {
        n_c,
        n_q,
        n_gamma: 2.0 * (n_q + 1.0) * tan_phi,
    }
}

/// Penetration resistance of the blunt cutting lip, N, acting against the travel.
///
/// Model (DESIGN §8 asks for "a blunt-lip bearing-capacity term"; McKyes 1985 treats the
/// penetration of a blunt tool edge with bearing-capacity theory): the lip's front face,
/// `lip_thickness_m` high and `width_m` wide, is pushed through the soil at depth
/// `depth_m` like a strip footing of breadth B = lip thickness. Its ultimate pressure is
/// Terzaghi's (1943) superposition with Vesić's (1973) factors ([`bearing_capacity_factors`]):
///
/// q_ult = c N_c + σ₀ N_q + ½ γ B N_γ, σ₀ = γ d + q (the weight of the chip above the
/// lip plus the surcharge on it),
///
/// on the buried part of the face, min(d, B) · w (so the force grows from zero as the
/// lip enters). No depth factors: Hansen's (1970) d_c, d_q stand for the shear strength
/// of undisturbed soil above the footing's level, and above the lip lies the chip the FEE
/// wedge is failing — its weight loads the lip's failure zone, its strength does not
/// confine it. (With them, the term was 54–71 % of the force at 0.4 m and put clay 148 %
/// above Zelenin's band at 0.1 m; see [`zelenin_check`].) Treating a horizontally pushed
/// lip as a footing is an estimate: the failure mechanism is the same Prandtl–Reissner
/// log-spiral wedge, rotated, but the soil's own weight acts across rather than against
/// it. Zero for `depth_m` ≤ 0.
pub fn lip_penetration_n(
    preset: &SoilPreset,
    depth_m: f64,
    width_m: f64,
    lip_thickness_m: f64,
    surcharge_pa: f64,
) -> Result<f64, SoilForceError> {
    for (field, value) in [
        ("depth_m", depth_m),
        ("width_m", width_m),
        ("lip_thickness_m", lip_thickness_m),
        ("surcharge_pa", surcharge_pa),
    ] {
        if !value.is_finite() {
            return Err(SoilForceError::NonFinite { field, value });
        }
    }
    for (field, value) in [
        ("width_m", width_m),
        ("lip_thickness_m", lip_thickness_m),
        ("surcharge_pa", surcharge_pa),
    ] {
        if value < 0.0 {
            return Err(SoilForceError::Negative { field, value });
        }
    }
    Ok(lip_penetration_unchecked(
        preset,
        &bearing_capacity_factors(preset.internal_friction_rad()),
        depth_m,
        width_m,
        lip_thickness_m,
        surcharge_pa,
    ))
}

fn lip_penetration_unchecked(
    preset: &SoilPreset,
    factors: &BearingCapacityFactors,
    depth_m: f64,
    width_m: f64,
    lip_thickness_m: f64,
    surcharge_pa: f64,
) -> f64 {
    if depth_m <= 0.0 || lip_thickness_m <= 0.0 || width_m <= 0.0 {
        return 0.0;
    }
    let gamma = preset.unit_weight_n_per_m3();
    let overburden_pa = gamma * depth_m + surcharge_pa;
    let pressure_pa = preset.cohesion_pa * factors.n_c
        + overburden_pa * factors.n_q
        + 0.5 * gamma * lip_thickness_m * factors.n_gamma;
    pressure_pa * depth_m.min(lip_thickness_m) * width_m
}

// ---------------------------------------------------------------------------------------
// The bucket's soil force
// ---------------------------------------------------------------------------------------

/// The cut the bucket's edge is making, in the cut frame (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CutGeometry {
    /// Depth of the cutting edge below the free surface, m (≤ 0: not in the soil).
    pub depth_m: f64,
    /// Cutting width (bucket width), m.
    pub width_m: f64,
    /// Rake angle α of the blade to the surface behind the edge, rad, in (0, π).
    pub rake_angle_rad: f64,
    /// Surcharge on the surface above the wedge, Pa: soil heaped ahead of the lip (not the
    /// load in the bucket). See [`SoilPreset::surcharge_pa_from_heap`].
    pub surcharge_pa: f64,
    /// Thickness of the blunt cutting lip, m ([`DEFAULT_LIP_THICKNESS_M`]).
    pub lip_thickness_m: f64,
}

/// The soil's resistance to the cut, on the tool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoilForce {
    /// Magnitude of the FEE wedge force P (surcharge included), N, at δ to the blade normal.
    pub fee_n: f64,
    /// Lip penetration force, N, against the travel.
    pub penetration_n: f64,
    /// Total component against the travel, N: P sin(α+δ) + penetration.
    pub tangential_n: f64,
    /// Total component normal to the travel, N, positive pulling the tool into the soil
    /// (away from the free surface): P cos(α+δ).
    pub normal_n: f64,
    /// Magnitude of the total force, N.
    pub total_n: f64,
    /// The failure wedge, or why there is none.
    pub wedge: WedgeState,
}

/// Whether the FEE failure wedge forms for this cut.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WedgeState {
    /// The wedge forms: failure angle β* (rad) and the factors there.
    Formed {
        /// β*, rad.
        failure_angle_rad: f64,
        /// The factors at β*.
        factors: FeeFactors,
    },
    /// α + δ + φ ≥ π: D ≤ 0 for every β, no wedge mechanism (the blade faces back over
    /// the cut, e.g. a bucket curled past its plate's useful angle). `fee_n` is zero and
    /// only the lip term acts; the caller decides whether that is acceptable.
    NoWedge {
        /// α + δ + φ, rad.
        sum_rad: f64,
    },
}

impl SoilForce {
    /// The force on the tool as a vector in whatever frame `frame` is expressed in
    /// (normally the machine frame): −tangential · travel − normal · away_from_soil.
    pub fn on_tool_n(&self, frame: &CutFrame) -> Vector2<f64> {
        -self.tangential_n * frame.travel - self.normal_n * frame.away_from_soil
    }
}

/// The cut frame: travel direction, free-surface normal and rake angle, from the edge's
/// velocity and the blade's direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CutFrame {
    travel: Vector2<f64>,
    away_from_soil: Vector2<f64>,
    rake_angle_rad: f64,
}

impl CutFrame {
    /// Builds the frame from the cutting edge's velocity and the blade direction: the unit
    /// vector from the edge along the face the chip slides on (for a bucket, along the
    /// inner bottom plate into the bucket). α is the angle between the blade and −travel;
    /// `away_from_soil` is the side of the travel line the blade rises to.
    ///
    /// `None` when the edge is (nearly) at rest (|v| < 1e-9 m/s), when the blade is
    /// parallel to the travel (no wedge), or for non-finite input.
    pub fn from_blade(edge_velocity: Vector2<f64>, blade_direction: Vector2<f64>) -> Option<Self> {
        let speed = edge_velocity.norm();
        let blade_length = blade_direction.norm();
        if !(speed > 1e-9 && speed.is_finite() && blade_length > 0.0 && blade_length.is_finite()) {
            return None;
        }
        let travel = edge_velocity / speed;
        let blade = blade_direction / blade_length;
        let along = blade.dot(&travel);
        let across = blade - along * travel;
        let across_length = across.norm();
        if across_length < 1e-9 {
            return None;
        }
        Some(Self {
            travel,
            away_from_soil: across / across_length,
            rake_angle_rad: (-along).clamp(-1.0, 1.0).acos(),
        })
    }

    /// Unit travel direction.
    pub fn travel(&self) -> Vector2<f64> {
        self.travel
    }

    /// Unit normal to the travel on the free-surface side.
    pub fn away_from_soil(&self) -> Vector2<f64> {
        self.away_from_soil
    }

    /// Rake angle α, rad, in (0, π).
    pub fn rake_angle_rad(&self) -> f64 {
        self.rake_angle_rad
    }
}

/// The soil's resistance to a cut: the FEE wedge (with surcharge) plus the lip's
/// penetration resistance (DESIGN §8). The payload's weight is not included: see
/// [`payload_force_n`].
///
/// A cut with `depth_m` ≤ 0 gives zero force (the edge is not in the soil), but the
/// angles are still checked so a bad frame is caught before contact. Where the wedge does
/// not form (α + δ + φ ≥ π) the result is `Ok` with [`WedgeState::NoWedge`], `fee_n` = 0
/// and the lip term alone; non-finite or negative inputs and α outside (0, π) are errors.
pub fn digging_resistance(
    preset: &SoilPreset,
    cut: &CutGeometry,
) -> Result<SoilForce, SoilForceError> {
    digging_resistance_with(
        preset,
        &bearing_capacity_factors(preset.internal_friction_rad()),
        cut,
    )
}

/// [`digging_resistance`] with `preset`'s bearing-capacity factors given
/// ([`bearing_capacity_factors`] of its φ, which a plant works out once instead of at
/// every step in the soil); the same numbers to the bit.
pub fn digging_resistance_with(
    preset: &SoilPreset,
    bearing: &BearingCapacityFactors,
    cut: &CutGeometry,
) -> Result<SoilForce, SoilForceError> {
    if !cut.lip_thickness_m.is_finite() {
        return Err(SoilForceError::NonFinite {
            field: "lip_thickness_m",
            value: cut.lip_thickness_m,
        });
    }
    if cut.lip_thickness_m < 0.0 {
        return Err(SoilForceError::Negative {
            field: "lip_thickness_m",
            value: cut.lip_thickness_m,
        });
    }
    if !cut.depth_m.is_finite() {
        return Err(SoilForceError::NonFinite {
            field: "depth_m",
            value: cut.depth_m,
        });
    }
    let depth_m = cut.depth_m.max(0.0);
    let fee = match fundamental_earthmoving(&FeeInput {
        unit_weight_n_per_m3: preset.unit_weight_n_per_m3(),
        cohesion_pa: preset.cohesion_pa,
        adhesion_pa: preset.adhesion_pa,
        surcharge_pa: cut.surcharge_pa,
        internal_friction_rad: preset.internal_friction_rad(),
        soil_tool_friction_rad: preset.soil_tool_friction_rad(),
        rake_angle_rad: cut.rake_angle_rad,
        depth_m,
        width_m: cut.width_m,
    }) {
        Ok(fee) => fee,
        Err(SoilForceError::NoFailureWedge { sum_rad, .. }) => {
            // Only reached with every input already checked finite and non-negative.
            let penetration_n = lip_penetration_unchecked(
                preset,
                bearing,
                depth_m,
                cut.width_m,
                cut.lip_thickness_m,
                cut.surcharge_pa,
            );
            return Ok(SoilForce {
                fee_n: 0.0,
                penetration_n,
                tangential_n: penetration_n,
                normal_n: 0.0,
                total_n: penetration_n,
                wedge: WedgeState::NoWedge { sum_rad },
            });
        }
        Err(e) => return Err(e),
    };
    let penetration_n = lip_penetration_unchecked(
        preset,
        bearing,
        depth_m,
        cut.width_m,
        cut.lip_thickness_m,
        cut.surcharge_pa,
    );
    let tangential_n = fee.tangential_n + penetration_n;
    let normal_n = fee.normal_n;
    Ok(SoilForce {
        fee_n: fee.force_n,
        penetration_n,
        tangential_n,
        normal_n,
        total_n: tangential_n.hypot(normal_n),
        wedge: WedgeState::Formed {
            failure_angle_rad: fee.failure_angle_rad,
            factors: fee.factors,
        },
    })
}

/// Weight of the payload, N (m g; zero for a non-positive mass).
pub fn payload_weight_n(payload_kg: f64) -> f64 {
    if payload_kg > 0.0 {
        payload_kg * STANDARD_GRAVITY_M_PER_S2
    } else {
        0.0
    }
}

/// The payload's weight as a machine-frame force, N: straight down, (0, −m g), for a level
/// machine. It acts at the payload's centre of mass in the bucket, not at the edge.
pub fn payload_force_n(payload_kg: f64) -> Vector2<f64> {
    Vector2::new(0.0, -payload_weight_n(payload_kg))
}

// ---------------------------------------------------------------------------------------
// Zelenin's empirical band
// ---------------------------------------------------------------------------------------

/// Zelenin's empirical digging resistance, N, as commonly quoted and as DESIGN §8 writes
/// it:
///
/// P = 10 C h^1.35 (1 + 2.6 b) (1 + 0.0075 α),
///
/// h the cut depth in **cm**, b the cutting width in m, α the cutting angle in **degrees**,
/// C the blow count of the DorNII dynamic densitometer for the soil (≈ 1–4 sand, 5–10
/// gravel, 9–16 clay). P is taken here as the cutting resistance along the travel, so it
/// is compared with [`SoilForce::tangential_n`].
///
/// Not verified against a primary source: Zelenin's books (his monographs on soil cutting;
/// Zelenin, Balovnev & Kerov, *Machines for Moving the Earth*, English translation 1985)
/// were not available here. The stored references searched only show a Russian digging
/// standard that also grades soil by the densitometer's blow count C. The formula is used
/// as quoted, as a plausibility band, never as the plant's force. Zero for a non-positive
/// depth.
pub fn zelenin_resistance_n(
    blow_count: f64,
    depth_m: f64,
    width_m: f64,
    cutting_angle_rad: f64,
) -> f64 {
    if depth_m.is_nan() || depth_m <= 0.0 {
        return 0.0;
    }
    let depth_cm = depth_m * 100.0;
    10.0 * blow_count
        * depth_cm.powf(1.35)
        * (1.0 + 2.6 * width_m)
        * (1.0 + 0.0075 * cutting_angle_rad.to_degrees())
}

/// Zelenin's band for one medium: the formula at the preset's lowest and highest C.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZeleninBand {
    /// P at `zelenin_blow_count_min`, N.
    pub min_n: f64,
    /// P at `zelenin_blow_count_max`, N.
    pub max_n: f64,
}

impl ZeleninBand {
    /// Whether `force_n` lies in the band.
    pub fn contains(&self, force_n: f64) -> bool {
        force_n >= self.min_n && force_n <= self.max_n
    }

    /// Relative distance of `force_n` outside the band: 0 inside, (F − max)/max above,
    /// (F − min)/min (negative) below.
    pub fn deviation(&self, force_n: f64) -> f64 {
        if force_n > self.max_n {
            (force_n - self.max_n) / self.max_n
        } else if force_n < self.min_n {
            (force_n - self.min_n) / self.min_n
        } else {
            0.0
        }
    }
}

/// Zelenin's band for `preset` at a cut depth, width and cutting angle.
pub fn zelenin_band(
    preset: &SoilPreset,
    depth_m: f64,
    width_m: f64,
    cutting_angle_rad: f64,
) -> ZeleninBand {
    ZeleninBand {
        min_n: zelenin_resistance_n(
            preset.zelenin_blow_count_min,
            depth_m,
            width_m,
            cutting_angle_rad,
        ),
        max_n: zelenin_resistance_n(
            preset.zelenin_blow_count_max,
            depth_m,
            width_m,
            cutting_angle_rad,
        ),
    }
}

/// Rake (= Zelenin's cutting) angle of the check, rad: 45°, the middle of the ≈ 20–70° the
/// bucket's bottom plate makes with its path during the drag (estimate).
pub const ZELENIN_CHECK_RAKE_ANGLE_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// One row of the Zelenin check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZeleninCheck {
    /// The bare FEE wedge force P (no surcharge, no lip), N.
    pub fee_only_n: f64,
    /// The full model (FEE with surcharge + lip), N.
    pub force: SoilForce,
    /// Zelenin's band, N.
    pub band: ZeleninBand,
    /// `band.deviation(force.tangential_n)`.
    pub deviation: f64,
}

/// Compares the full soil model with Zelenin's band at one cut depth and width (DESIGN §8:
/// "check the soil model at start-up or in tests against an independent empirical band").
///
/// Fixed check conditions (estimates, chosen before looking at the result): rake angle
/// [`ZELENIN_CHECK_RAKE_ANGLE_RAD`], lip [`DEFAULT_LIP_THICKNESS_M`], and a surcharge of
/// loosened soil heaped as high as the cut is deep (the chip already pushed ahead of and
/// into the bucket mid-drag). The model's tangential force is compared with the band.
///
/// With the shipped presets, at 1.5 m width (test `zelenin_table`; tangential force, kN,
/// against the band; the lip's share of it; the bare FEE wedge):
///
/// | medium | depth m | model kN | Zelenin kN | deviation | lip | bare FEE kN |
/// |---|---|---|---|---|---|---|
/// | clay | 0.1 | 42.4 | 13.2–23.5 | +81 % | 77 % | 11.2 |
/// | clay | 0.2 | 54.9 | 33.7–59.8 | inside | 61 % | 23.0 |
/// | clay | 0.3 | 68.9 | 58.2–103.4 | inside | 51 % | 35.5 |
/// | clay | 0.5 | 101.1 | 116.0–206.2 | −13 % | 37 % | 62.3 |
/// | clay | 0.8 | 160.0 | 218.7–388.8 | −27 % | 26 % | 107.2 |
/// | gravel | 0.1 | 19.5 | 7.3–14.7 | +33 % | 89 % | 1.3 |
/// | gravel | 0.2 | 34.1 | 18.7–37.4 | inside | 79 % | 3.6 |
/// | gravel | 0.3 | 51.6 | 32.3–64.7 | inside | 71 % | 7.1 |
/// | gravel | 0.5 | 95.3 | 64.4–128.9 | inside | 58 % | 17.4 |
/// | gravel | 0.8 | 182.8 | 121.5–243.0 | inside | 46 % | 41.3 |
/// | sand | 0.1 | 5.3 | 1.5–5.9 | inside | 82 % | 0.4 |
/// | sand | 0.2 | 12.0 | 3.7–15.0 | inside | 68 % | 1.5 |
/// | sand | 0.3 | 20.7 | 6.5–25.9 | inside | 58 % | 3.4 |
/// | sand | 0.5 | 43.9 | 12.9–51.5 | inside | 45 % | 9.5 |
/// | sand | 0.8 | 93.3 | 24.3–97.2 | inside | 33 % | 24.4 |
///
/// Outside, and why: the lip's cohesion term c N_c over its 3.5 cm face (≈ 31 kN in this
/// c = 40 kPa clay, about constant with depth) is an intercept Zelenin's h^1.35 has not,
/// so the shallowest cuts lie above the band (clay and gravel at 0.1 m); deeper, the
/// cohesive wedge grows with d (FEE's c d N_c) where Zelenin grows with h^1.35, so the
/// clay falls below the band from 0.5 m (its C = 9–16 describes stiffer clays than this
/// firm one at 40 kPa, T&P 1967). The granular media, whose wedge grows with d², stay
/// inside from 0.2 to 0.8 m. The bare FEE is 4–15× below the full force in sand and
/// gravel (DESIGN §8: "5–10× too low"). The model was not tuned to the band.
pub fn zelenin_check(
    preset: &SoilPreset,
    depth_m: f64,
    width_m: f64,
) -> Result<ZeleninCheck, SoilForceError> {
    let cut = CutGeometry {
        depth_m,
        width_m,
        rake_angle_rad: ZELENIN_CHECK_RAKE_ANGLE_RAD,
        surcharge_pa: preset.surcharge_pa_from_heap(depth_m),
        lip_thickness_m: DEFAULT_LIP_THICKNESS_M,
    };
    let force = digging_resistance(preset, &cut)?;
    let bare = digging_resistance(
        preset,
        &CutGeometry {
            surcharge_pa: 0.0,
            ..cut
        },
    )?;
    let band = zelenin_band(preset, depth_m, width_m, ZELENIN_CHECK_RAKE_ANGLE_RAD);
    Ok(ZeleninCheck {
        fee_only_n: bare.fee_n,
        force,
        band,
        deviation: band.deviation(force.tangential_n),
    })
}

impl fmt::Display for ZeleninCheck {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "FEE-only {:7.1} kN | FEE+q {:7.1} kN | lip {:7.1} kN | tangential {:7.1} kN | total {:7.1} kN | Zelenin {:7.1}–{:7.1} kN | deviation {:+5.1} %",
            self.fee_only_n / 1e3,
            self.force.fee_n / 1e3,
            self.force.penetration_n / 1e3,
            self.force.tangential_n / 1e3,
            self.force.total_n / 1e3,
            self.band.min_n / 1e3,
            self.band.max_n / 1e3,
            self.deviation * 100.0
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn shipped() -> SoilPresets {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/soil.toml");
        SoilPresets::load(&path).expect("config/soil.toml loads and validates")
    }

    fn reference_input(cohesion_pa: f64, adhesion_pa: f64) -> FeeInput {
        FeeInput {
            unit_weight_n_per_m3: 1800.0 * STANDARD_GRAVITY_M_PER_S2,
            cohesion_pa,
            adhesion_pa,
            surcharge_pa: 0.0,
            internal_friction_rad: 35f64.to_radians(),
            soil_tool_friction_rad: 20f64.to_radians(),
            rake_angle_rad: 60f64.to_radians(),
            depth_m: 0.5,
            width_m: 1.0,
        }
    }

    fn within(value: f64, expected: f64, relative: f64) -> bool {
        ((value - expected) / expected).abs() <= relative
    }

    /// DESIGN §8 reference vector 1: cohesionless.
    #[test]
    fn fee_reference_vector_cohesionless() {
        let r = fundamental_earthmoving(&reference_input(0.0, 0.0)).unwrap();
        let beta_deg = r.failure_angle_rad.to_degrees();
        println!(
            "FEE vector 1: beta* = {beta_deg:.3} deg, N_gamma = {:.4}, F = {:.1} N",
            r.factors.n_gamma, r.force_n
        );
        assert!(within(beta_deg, 28.1, 0.01), "beta* = {beta_deg}");
        assert!(
            within(r.factors.n_gamma, 1.82, 0.01),
            "{}",
            r.factors.n_gamma
        );
        assert!(within(r.force_n, 8030.0, 0.01), "F = {}", r.force_n);
    }

    /// DESIGN §8 reference vector 2: c = 10 kPa, c_a = 5 kPa.
    #[test]
    fn fee_reference_vector_cohesive() {
        let r = fundamental_earthmoving(&reference_input(10e3, 5e3)).unwrap();
        let beta_deg = r.failure_angle_rad.to_degrees();
        println!(
            "FEE vector 2: beta* = {beta_deg:.3} deg, N_gamma = {:.4}, N_c = {:.4}, N_a = {:.4}, F = {:.1} N",
            r.factors.n_gamma, r.factors.n_c, r.factors.n_a, r.force_n
        );
        assert!(within(r.force_n, 25.1e3, 0.01), "F = {}", r.force_n);
        // The cohesion terms barely move the optimum of this geometry.
        assert!(within(beta_deg, 28.1, 0.01), "beta* = {beta_deg}");
    }

    /// Independent check: a smooth vertical wall (α = 90°, δ = 0) is Rankine's passive
    /// case (Rankine 1857; McKyes 1985 §4.1): β* = 45° − φ/2, N_γ = K_p / 2, N_c = 2 √K_p.
    #[test]
    fn fee_reduces_to_rankine_passive_pressure() {
        for phi_deg in [0.0_f64, 10.0, 25.0, 40.0] {
            let phi = phi_deg.to_radians();
            let input = FeeInput {
                unit_weight_n_per_m3: 18e3,
                cohesion_pa: 5e3,
                adhesion_pa: 0.0,
                surcharge_pa: 0.0,
                internal_friction_rad: phi,
                soil_tool_friction_rad: 0.0,
                rake_angle_rad: FRAC_PI_2,
                depth_m: 1.0,
                width_m: 1.0,
            };
            let r = fundamental_earthmoving(&input).unwrap();
            let k_p = (PI / 4.0 + phi / 2.0).tan().powi(2);
            assert!(
                (r.failure_angle_rad - (PI / 4.0 - phi / 2.0)).abs() < 1e-5,
                "phi {phi_deg}: beta* {}",
                r.failure_angle_rad.to_degrees()
            );
            assert!(within(r.factors.n_gamma, k_p / 2.0, 1e-9));
            assert!(within(r.factors.n_c, 2.0 * k_p.sqrt(), 1e-9));
            assert!(within(
                r.force_n,
                0.5 * 18e3 * k_p + 2.0 * 5e3 * k_p.sqrt(),
                1e-9
            ));
        }
    }

    #[test]
    fn fee_direction_is_at_delta_to_the_blade_normal() {
        let input = reference_input(0.0, 0.0);
        let r = fundamental_earthmoving(&input).unwrap();
        let a_plus_d = input.rake_angle_rad + input.soil_tool_friction_rad;
        assert!(within(r.tangential_n, r.force_n * a_plus_d.sin(), 1e-12));
        assert!(within(r.normal_n, r.force_n * a_plus_d.cos(), 1e-12));
        assert!(r.normal_n > 0.0, "α + δ < 90°: the wedge pulls the tool in");
    }

    #[test]
    fn fee_invalid_geometry_is_a_typed_error() {
        let mut input = reference_input(0.0, 0.0);
        input.rake_angle_rad = 130f64.to_radians(); // 130 + 20 + 35 > 180
        assert!(matches!(
            fundamental_earthmoving(&input),
            Err(SoilForceError::NoFailureWedge { .. })
        ));
        for alpha in [0.0, -0.1, PI, 4.0] {
            input.rake_angle_rad = alpha;
            assert!(matches!(
                fundamental_earthmoving(&input),
                Err(SoilForceError::AngleOutOfRange {
                    field: "rake_angle_rad",
                    ..
                })
            ));
        }
        let mut input = reference_input(0.0, 0.0);
        input.depth_m = -0.1;
        assert!(matches!(
            fundamental_earthmoving(&input),
            Err(SoilForceError::Negative {
                field: "depth_m",
                ..
            })
        ));
        input.depth_m = f64::NAN;
        assert!(matches!(
            fundamental_earthmoving(&input),
            Err(SoilForceError::NonFinite {
                field: "depth_m",
                ..
            })
        ));
        let mut input = reference_input(0.0, 0.0);
        input.internal_friction_rad = FRAC_PI_2;
        assert!(matches!(
            fundamental_earthmoving(&input),
            Err(SoilForceError::AngleOutOfRange {
                field: "internal_friction_rad",
                ..
            })
        ));
        assert_eq!(fee_factors(1.0, 0.3, 0.6, 2.0), None, "D <= 0");
        assert_eq!(fee_factors(1.0, 0.3, 0.6, 0.0), None, "beta = 0");
    }

    #[test]
    fn fee_zero_depth_is_zero_force() {
        let mut input = reference_input(10e3, 5e3);
        input.depth_m = 0.0;
        let r = fundamental_earthmoving(&input).unwrap();
        assert_eq!(r.force_n, 0.0);
        assert!(r.failure_angle_rad.is_finite());
    }

    /// Vesić (1973) table values, as reproduced in Das, Principles of Foundation Engineering.
    #[test]
    fn bearing_capacity_factors_match_vesic_table() {
        let f0 = bearing_capacity_factors(0.0);
        assert!(within(f0.n_c, 5.14, 0.001) && within(f0.n_q, 1.0, 1e-12) && f0.n_gamma == 0.0);
        let f30 = bearing_capacity_factors(30f64.to_radians());
        assert!(within(f30.n_c, 30.14, 0.001), "{}", f30.n_c);
        assert!(within(f30.n_q, 18.40, 0.001), "{}", f30.n_q);
        assert!(within(f30.n_gamma, 22.40, 0.001), "{}", f30.n_gamma);
        let f40 = bearing_capacity_factors(40f64.to_radians());
        assert!(within(f40.n_c, 75.31, 0.001), "{}", f40.n_c);
        assert!(within(f40.n_q, 64.20, 0.001), "{}", f40.n_q);
        assert!(within(f40.n_gamma, 109.41, 0.001), "{}", f40.n_gamma);
    }

    #[test]
    fn lip_penetration_grows_from_zero_at_contact() {
        let presets = shipped();
        for name in ["clay", "gravel", "sand"] {
            let p = presets.get(name).unwrap();
            assert_eq!(lip_penetration_n(p, 0.0, 1.5, 0.035, 0.0).unwrap(), 0.0);
            assert_eq!(lip_penetration_n(p, -0.2, 1.5, 0.035, 0.0).unwrap(), 0.0);
            let small = lip_penetration_n(p, 0.001, 1.5, 0.035, 0.0).unwrap();
            let deep = lip_penetration_n(p, 0.5, 1.5, 0.035, 0.0).unwrap();
            assert!(small > 0.0 && small < deep, "{name}: {small} {deep}");
        }
        let clay = presets.get("clay").unwrap();
        assert!(lip_penetration_n(clay, 0.3, 1.5, -0.01, 0.0).is_err());
        assert!(lip_penetration_n(clay, f64::NAN, 1.5, 0.035, 0.0).is_err());
    }

    #[test]
    fn digging_resistance_combines_the_terms() {
        let presets = shipped();
        let clay = presets.get("clay").unwrap();
        let cut = CutGeometry {
            depth_m: 0.4,
            width_m: 1.5,
            rake_angle_rad: 50f64.to_radians(),
            surcharge_pa: 5e3,
            lip_thickness_m: 0.035,
        };
        let f = digging_resistance(clay, &cut).unwrap();
        let a_plus_d = cut.rake_angle_rad + clay.soil_tool_friction_rad();
        assert!(within(
            f.tangential_n,
            f.fee_n * a_plus_d.sin() + f.penetration_n,
            1e-12
        ));
        assert!(within(f.normal_n, f.fee_n * a_plus_d.cos(), 1e-12));
        assert!(within(f.total_n, f.tangential_n.hypot(f.normal_n), 1e-12));
        let out = digging_resistance(
            clay,
            &CutGeometry {
                depth_m: -0.1,
                ..cut
            },
        )
        .unwrap();
        assert_eq!((out.fee_n, out.penetration_n, out.total_n), (0.0, 0.0, 0.0));
        // More surcharge, more force.
        let heavier = digging_resistance(
            clay,
            &CutGeometry {
                surcharge_pa: 20e3,
                ..cut
            },
        )
        .unwrap();
        assert!(heavier.total_n > f.total_n);
        assert!(matches!(f.wedge, WedgeState::Formed { .. }));
        // Blade facing back over the cut: no wedge, the lip still resists.
        let curled = digging_resistance(
            clay,
            &CutGeometry {
                rake_angle_rad: 160f64.to_radians(),
                ..cut
            },
        )
        .unwrap();
        assert!(matches!(curled.wedge, WedgeState::NoWedge { .. }));
        assert_eq!(curled.fee_n, 0.0);
        assert!(curled.penetration_n > 0.0 && curled.total_n == curled.penetration_n);
        let bad = CutGeometry {
            rake_angle_rad: -0.1,
            ..cut
        };
        assert!(digging_resistance(clay, &bad).is_err());
    }

    #[test]
    fn cut_frame_from_blade_and_force_direction() {
        // Dragging toward the machine (−x) with the bottom plate rising 30° behind the edge.
        let velocity = Vector2::new(-0.8, 0.0);
        let blade = Vector2::new(30f64.to_radians().cos(), 30f64.to_radians().sin());
        let frame = CutFrame::from_blade(velocity, blade).unwrap();
        assert!((frame.rake_angle_rad() - 30f64.to_radians()).abs() < 1e-12);
        assert!((frame.away_from_soil() - Vector2::new(0.0, 1.0)).norm() < 1e-12);
        let force = SoilForce {
            fee_n: 0.0,
            penetration_n: 0.0,
            tangential_n: 10.0,
            normal_n: 2.0,
            total_n: 0.0,
            wedge: WedgeState::NoWedge { sum_rad: 4.0 },
        };
        // Resists the drag (+x on the tool) and pulls it down into the soil.
        assert!((force.on_tool_n(&frame) - Vector2::new(10.0, -2.0)).norm() < 1e-12);
        assert!(CutFrame::from_blade(Vector2::zeros(), blade).is_none());
        assert!(CutFrame::from_blade(velocity, Vector2::new(1.0, 0.0)).is_none());
        assert!(CutFrame::from_blade(Vector2::new(f64::NAN, 0.0), blade).is_none());
    }

    #[test]
    fn payload_weight_points_down() {
        assert!(within(payload_weight_n(3000.0), 29_419.95, 1e-9));
        assert_eq!(payload_force_n(1000.0).x, 0.0);
        assert!(payload_force_n(1000.0).y < 0.0);
        assert_eq!(payload_weight_n(-5.0), 0.0);
    }

    #[test]
    fn zelenin_formula_as_quoted() {
        // 10 · 1 · 10^1.35 · (1 + 2.6) · (1 + 0.0075 · 0) at h = 10 cm, b = 1 m, α = 0.
        let p = zelenin_resistance_n(1.0, 0.1, 1.0, 0.0);
        assert!(within(p, 10.0 * 10f64.powf(1.35) * 3.6, 1e-12));
        assert_eq!(zelenin_resistance_n(5.0, 0.0, 1.5, 0.7), 0.0);
        let band = ZeleninBand {
            min_n: 10.0,
            max_n: 20.0,
        };
        assert_eq!(band.deviation(15.0), 0.0);
        assert!(within(band.deviation(22.0), 0.1, 1e-12));
        assert!(within(band.deviation(5.0), -0.5, 1e-12));
    }

    /// The table for the project notes (`cargo test -p exc-plant zelenin_table -- --nocapture`).
    #[test]
    fn a_heap_stands_at_its_repose_angle_and_steeper_when_sticky() {
        let presets = shipped();
        let sand = presets.get("sand").unwrap();
        assert!((sand.heap_angle_rad(1.5).to_degrees() - 33.0).abs() < 1e-9);
        let clay = presets.get("clay").unwrap();
        let clay_deg = clay.heap_angle_rad(1.5).to_degrees();
        // Culmann at the angle found: the critical height equals the heap's (w/2) tan ψ.
        let (psi, phi) = (clay.heap_angle_rad(1.5), clay.repose_angle_deg.to_radians());
        let gamma = clay.loose_density_kg_per_m3() * STANDARD_GRAVITY_M_PER_S2;
        let critical = 4.0 * clay.loose_cohesion_pa * psi.sin() * phi.cos()
            / (gamma * (1.0 - (psi - phi).cos()));
        assert!((critical - 0.75 * psi.tan()).abs() < 1e-6, "{critical}");
        assert!(clay_deg > 60.0 && clay_deg < 80.0, "{clay_deg}");
        // Stickier stands steeper; a wider heap less steep.
        let mut stickier = clay.clone();
        stickier.loose_cohesion_pa *= 2.0;
        assert!(stickier.heap_angle_rad(1.5) > psi);
        assert!(clay.heap_angle_rad(3.0) < psi);
    }

    #[test]
    fn zelenin_table() {
        let presets = shipped();
        println!(
            "Soil model vs Zelenin, width 1.5 m, rake 45°, lip {} m, surcharge = loose heap as high as the cut",
            DEFAULT_LIP_THICKNESS_M
        );
        // The deviations documented at `zelenin_check`, in percent (0 = inside), ±1.
        let documented = [
            ("clay", [81.0, 0.0, 0.0, -13.0, -27.0]),
            ("gravel", [33.0, 0.0, 0.0, 0.0, 0.0]),
            ("sand", [0.0; 5]),
        ];
        for (name, deviations) in documented {
            let preset = presets.get(name).unwrap();
            for (depth_m, deviation_pct) in [0.1, 0.2, 0.3, 0.5, 0.8].into_iter().zip(deviations) {
                let row = zelenin_check(preset, depth_m, 1.5).unwrap();
                println!("{name:6} d = {depth_m} m: {row}");
                assert!(
                    (row.deviation * 100.0 - deviation_pct).abs() <= 1.0,
                    "{name} at {depth_m} m: deviation {:.2} %, documented {deviation_pct} %",
                    row.deviation * 100.0
                );
                // DESIGN §8: the bare wedge is well below a bucket's force in granular soil.
                if name != "clay" {
                    assert!(row.force.total_n > 3.5 * row.fee_only_n, "{row}");
                }
            }
        }
    }

    #[test]
    fn shipped_presets_are_complete_and_valid() {
        let presets = shipped();
        assert_eq!(
            presets.names().collect::<Vec<_>>(),
            ["clay", "gravel", "sand"]
        );
        for name in ["clay", "gravel", "sand"] {
            presets.get(name).unwrap().validate().unwrap();
        }
        let err = presets.get("loam").unwrap_err().to_string();
        assert!(
            err.contains("\"loam\"") && err.contains("clay, gravel, sand"),
            "{err}"
        );
    }

    const VALID: &str = r#"
        [preset.test]
        density_kg_per_m3 = 1800.0
        cohesion_pa = 10000.0
        adhesion_pa = 5000.0
        internal_friction_deg = 30.0
        soil_tool_friction_deg = 20.0
        swell_factor = 1.2
        repose_angle_deg = 33.0
        loose_cohesion_pa = 0.0
        zelenin_blow_count_min = 2.0
        zelenin_blow_count_max = 4.0
    "#;

    fn error_for(replace: &str, with: &str) -> String {
        let text = VALID.replace(replace, with);
        SoilPresets::from_toml_str(&text, "test.toml")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn validation_errors_name_the_key_and_range() {
        SoilPresets::from_toml_str(VALID, "test.toml").unwrap();
        let e = error_for("density_kg_per_m3 = 1800.0", "density_kg_per_m3 = -1.0");
        assert!(
            e.contains("test.toml")
                && e.contains("preset.test.density_kg_per_m3")
                && e.contains("[1000, 3000]"),
            "{e}"
        );
        let e = error_for(
            "internal_friction_deg = 30.0",
            "internal_friction_deg = 95.0",
        );
        assert!(
            e.contains("preset.test.internal_friction_deg") && e.contains("[0, 60]"),
            "{e}"
        );
        let e = error_for(
            "soil_tool_friction_deg = 20.0",
            "soil_tool_friction_deg = 31.0",
        );
        assert!(e.contains("preset.test.soil_tool_friction_deg"), "{e}");
        let e = error_for("adhesion_pa = 5000.0", "adhesion_pa = 20000.0");
        assert!(
            e.contains("preset.test.adhesion_pa") && e.contains("cohesion_pa"),
            "{e}"
        );
        let e = error_for("swell_factor = 1.2", "swell_factor = 0.9");
        assert!(e.contains("preset.test.swell_factor"), "{e}");
        let e = error_for("repose_angle_deg = 33.0", "repose_angle_deg = 75.0");
        assert!(
            e.contains("preset.test.repose_angle_deg") && e.contains("[10, 60]"),
            "{e}"
        );
        // Loose soil is not stickier than the bank it was dug from.
        let e = error_for("loose_cohesion_pa = 0.0", "loose_cohesion_pa = 20000.0");
        assert!(
            e.contains("preset.test.loose_cohesion_pa") && e.contains("cohesion_pa"),
            "{e}"
        );
        let e = error_for(
            "zelenin_blow_count_max = 4.0",
            "zelenin_blow_count_max = 1.0",
        );
        assert!(e.contains("preset.test.zelenin_blow_count_max"), "{e}");
        let e = error_for("swell_factor = 1.2", "swell_factor = nan");
        assert!(e.contains("preset.test.swell_factor"), "{e}");
        let e = error_for(
            "swell_factor = 1.2",
            "swell_factor = 1.2\nshear_modulus_pa = 1.0",
        );
        assert!(e.contains("shear_modulus_pa"), "unknown key named: {e}");
        let e = error_for("swell_factor = 1.2", "");
        assert!(e.contains("swell_factor"), "missing key named: {e}");
        let e = SoilPresets::from_toml_str("preset = {}", "empty.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("empty.toml") && e.contains("no soil presets"),
            "{e}"
        );
        let e = SoilPresets::load(Path::new("/nonexistent/soil.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/soil.toml"), "{e}");
    }

    proptest! {
        /// Any input gives a finite, non-negative force or a typed error — never NaN.
        #[test]
        fn fee_never_nan(
            gamma in 0.0..30e3f64,
            c in 0.0..100e3f64,
            c_a in 0.0..100e3f64,
            q in 0.0..50e3f64,
            phi in 0.0..1.5f64,
            delta in 0.0..1.5f64,
            alpha in -0.5..3.5f64,
            d in -0.5..2.0f64,
            w in 0.0..3.0f64,
        ) {
            let input = FeeInput {
                unit_weight_n_per_m3: gamma,
                cohesion_pa: c,
                adhesion_pa: c_a,
                surcharge_pa: q,
                internal_friction_rad: phi,
                soil_tool_friction_rad: delta,
                rake_angle_rad: alpha,
                depth_m: d,
                width_m: w,
            };
            if let Ok(r) = fundamental_earthmoving(&input) {
                prop_assert!(r.force_n.is_finite() && r.force_n >= 0.0);
                prop_assert!(r.failure_angle_rad > 0.0);
                prop_assert!(r.failure_angle_rad < PI - alpha - delta - phi);
                prop_assert!(r.tangential_n.is_finite() && r.normal_n.is_finite());
            }
        }

        /// The u = cot β form of the factors is the trigonometric form of DESIGN §8.
        #[test]
        fn cot_form_equals_trig_form(
            phi in 0.0..1.2f64,
            delta_frac in 0.0..1.0f64,
            alpha_frac in 0.02..0.95f64,
            beta_frac in 0.01..0.99f64,
        ) {
            let delta = phi * delta_frac;
            let alpha = alpha_frac * (PI - delta - phi);
            let beta_max = PI - alpha - delta - phi;
            let beta = beta_max * beta_frac;
            let trig = fee_factors(alpha, delta, phi, beta);
            let cot = Wedge::new(alpha, delta, phi).factors(1.0 / beta.tan());
            prop_assume!(trig.is_some() && cot.is_some());
            let (t, c) = (trig.unwrap(), cot.unwrap());
            for (x, y) in [(t.n_gamma, c.n_gamma), (t.n_c, c.n_c), (t.n_q, c.n_q), (t.n_a, c.n_a)] {
                prop_assert!((x - y).abs() <= 1e-8 * (1.0 + x.abs()), "{t:?} vs {c:?}");
            }
        }

        /// Closed form and numeric search find the same minimum.
        #[test]
        fn closed_form_equals_numeric_search(
            c in 0.0..50e3f64,
            q in 0.0..20e3f64,
            phi_deg in 1.0..45.0f64,
            delta_frac in 0.0..1.0f64,
            alpha_deg in 10.0..120.0f64,
            d in 0.05..1.0f64,
        ) {
            let (phi, alpha) = (phi_deg.to_radians(), alpha_deg.to_radians());
            let delta = phi * delta_frac;
            let beta_max = PI - alpha - delta - phi;
            prop_assume!(beta_max > 0.05);
            let weights = FeeWeights { gamma_d: 18e3 * d, c, q, c_a: 0.4 * c };
            let wedge = Wedge::new(alpha, delta, phi);
            let u = wedge.closed_form_minimiser(&weights);
            prop_assume!(u.is_some());
            let closed = weights.value(&wedge.factors(u.unwrap()).unwrap());
            let (_, numeric) = minimise_numerically(alpha, delta, phi, beta_max, &weights).unwrap();
            let numeric = weights.value(&numeric);
            prop_assert!(closed <= numeric * (1.0 + 1e-9), "{closed} vs {numeric}");
            prop_assert!(numeric <= closed * (1.0 + 1e-6), "{closed} vs {numeric}");
        }

        /// The scan + golden-section minimum is no worse than a brute-force scan.
        #[test]
        fn fee_minimum_beats_brute_force(
            c in 0.0..50e3f64,
            phi_deg in 0.0..45.0f64,
            delta_frac in 0.0..1.0f64,
            alpha_deg in 10.0..110.0f64,
            d in 0.05..1.0f64,
        ) {
            let (phi, alpha) = (phi_deg.to_radians(), alpha_deg.to_radians());
            let delta = phi * delta_frac;
            prop_assume!(alpha + delta + phi < PI - 0.05);
            let input = FeeInput {
                unit_weight_n_per_m3: 18e3,
                cohesion_pa: c,
                adhesion_pa: 0.3 * c,
                surcharge_pa: 0.0,
                internal_friction_rad: phi,
                soil_tool_friction_rad: delta,
                rake_angle_rad: alpha,
                depth_m: d,
                width_m: 1.0,
            };
            let r = fundamental_earthmoving(&input).unwrap();
            let beta_max = PI - alpha - delta - phi;
            let mut brute = f64::INFINITY;
            for i in 1..4000 {
                let beta = beta_max * i as f64 / 4000.0;
                if let Some(f) = fee_factors(alpha, delta, phi, beta) {
                    let force = (18e3 * d * d * f.n_gamma + c * d * f.n_c + 0.3 * c * d * f.n_a).max(0.0);
                    brute = brute.min(force);
                }
            }
            prop_assert!(r.force_n <= brute * (1.0 + 1e-9) + 1e-9, "{} vs {}", r.force_n, brute);
        }
    }
}
