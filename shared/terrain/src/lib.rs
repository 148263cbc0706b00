//! Terrain features from a LiDAR point cloud (DESIGN §7, thesis §3.2, Fig. 3.5): what the
//! planner is told about the ground in front of the machine.
//!
//! 1. The points of the digging strip: finite, within `strip_half_width_m` of the digging
//!    plane (|y|) and inside `[x_min_m, x_max_m]` (machine frame).
//! 2. Their profile z(x): the median height of each `cell_m` cell holding at least
//!    `min_points_per_cell` points (a median: dropouts and stray returns do not move it).
//! 3. A least-squares fit of a tilted line plus a Gaussian,
//!    z(x) = a x + b + A exp(−(x − μ)² / 2σ²), by Levenberg–Marquardt (the
//!    `levenberg-marquardt` crate), started from the straight-line fit and the deepest
//!    residual. σ is fitted as ln σ, so it stays positive.
//!    When it does not converge (on ground without a dip the Gaussian's μ and σ are
//!    undetermined) the straight line is the fit if its residual is within bounds.
//! 4. Features: slope = atan a, depth = A when the dip is real (|A| above
//!    `min_dip_m`, σ inside its bounds, μ on the profile), else 0; the fit's RMS residual.
//!
//! Anything that cannot give a trustworthy answer is **invalid with the reason**: too few
//! points or cells, a fit that did not converge, a residual above `max_rms_m`, non-finite
//! numbers. Never a guess. No I/O: `processes/lidar-features` feeds it clouds.

use exc_messages::{
    FixedVec, GROUND_PROFILE_MAX_CELLS, GroundProfile, Header, LidarPoint, Name, TerrainFeatures,
};
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{Dyn, Owned, U5, Vector5};
use serde::Deserialize;

/// Settings of the extraction (`config/lidar-features.toml`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureConfig {
    /// Half the width of the digging strip around the arm's plane (m).
    pub strip_half_width_m: f64,
    /// Near end of the profile (m, machine frame).
    pub x_min_m: f64,
    /// Far end of the profile (m).
    pub x_max_m: f64,
    /// Profile cell length (m).
    pub cell_m: f64,
    /// Points a cell needs to count.
    pub min_points_per_cell: usize,
    /// Cells the profile needs for a fit.
    pub min_cells: usize,
    /// Largest RMS residual of a usable fit (m).
    pub max_rms_m: f64,
    /// A Gaussian shallower than this is no dip: depth 0 (m).
    pub min_dip_m: f64,
    /// Bounds of a dip's width σ (m).
    pub sigma_range_m: [f64; 2],
}

/// A configuration value that cannot work.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("lidar-features config: `{key}` = {value}: {detail}")]
pub struct ConfigError {
    /// The key at fault.
    pub key: &'static str,
    /// Its value.
    pub value: String,
    /// Why.
    pub detail: &'static str,
}

/// How far from the machine a profile may reach (m): beyond any LiDAR of such a machine
/// (estimate).
const MAX_RANGE_M: f64 = 100.0;
/// The most cells a profile may have.
const MAX_CELLS: usize = 100_000;

impl FeatureConfig {
    /// Reads and checks `config/lidar-features.toml` (or another file); the error names
    /// the file and the key.
    pub fn load(path: &std::path::Path) -> Result<Self, String> {
        let origin = path.display();
        let text =
            std::fs::read_to_string(path).map_err(|e| format!("cannot read {origin}: {e}"))?;
        let config: Self =
            toml::from_str(&text).map_err(|e| format!("{origin}: {}", e.to_string().trim_end()))?;
        config.validate().map_err(|e| format!("{origin}: {e}"))?;
        Ok(config)
    }

    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |key, value: f64, detail| {
            Err(ConfigError {
                key,
                value: value.to_string(),
                detail,
            })
        };
        let positive = [
            ("strip_half_width_m", self.strip_half_width_m),
            ("cell_m", self.cell_m),
            ("max_rms_m", self.max_rms_m),
            ("min_dip_m", self.min_dip_m),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return bad(key, value, "must be finite and > 0");
            }
        }
        // Upper bounds: the LiDAR sees ≈ 100 m at most (estimate); beyond it a value is a
        // slip of the exponent, and the profile's cells are allocated from them.
        let at_most = [
            ("strip_half_width_m", self.strip_half_width_m, 50.0),
            ("max_rms_m", self.max_rms_m, 10.0),
            ("min_dip_m", self.min_dip_m, 10.0),
            ("cell_m", self.cell_m, 10.0),
        ];
        for (key, value, max) in at_most {
            if value > max {
                return bad(
                    key,
                    value,
                    "is beyond any LiDAR profile (see the doc for the bounds)",
                );
            }
        }
        let within = |x: f64| x.is_finite() && x.abs() <= MAX_RANGE_M;
        if !(within(self.x_min_m) && within(self.x_max_m) && self.x_min_m < self.x_max_m) {
            return bad(
                "x_max_m",
                self.x_max_m,
                "must be above x_min_m, both within ±100 m of the machine",
            );
        }
        if (self.x_max_m - self.x_min_m) / self.cell_m > MAX_CELLS as f64 {
            return bad(
                "cell_m",
                self.cell_m,
                "makes more than 100000 profile cells over x_min_m..x_max_m",
            );
        }
        if self.min_cells < 6 {
            return bad(
                "min_cells",
                self.min_cells as f64,
                "must be ≥ 6 (five parameters are fitted)",
            );
        }
        if self.min_cells > MAX_CELLS {
            return bad(
                "min_cells",
                self.min_cells as f64,
                "is more than the 100000 cells a profile may have",
            );
        }
        if self.min_points_per_cell > exc_messages::POINT_CLOUD_CAPACITY {
            return bad(
                "min_points_per_cell",
                self.min_points_per_cell as f64,
                "is more than a whole point cloud holds (8192)",
            );
        }
        if self.min_points_per_cell == 0 {
            return bad("min_points_per_cell", 0.0, "must be ≥ 1");
        }
        let [lo, hi] = self.sigma_range_m;
        if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo < hi && hi <= MAX_RANGE_M) {
            return bad(
                "sigma_range_m",
                lo,
                "must be [low, high] with 0 < low < high",
            );
        }
        Ok(())
    }
}

/// The fitted curve z(x) = a x + b + A exp(−(x − μ)² / 2σ²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    /// Line slope a.
    pub a: f64,
    /// Line offset b (m).
    pub b: f64,
    /// Gaussian amplitude A (m; negative: a dip).
    pub amplitude_m: f64,
    /// Gaussian centre μ (m).
    pub center_m: f64,
    /// Gaussian width σ (m).
    pub sigma_m: f64,
    /// RMS residual over the profile (m).
    pub rms_m: f64,
}

impl Fit {
    /// The curve at `x_m`.
    pub fn z_at(&self, x_m: f64) -> f64 {
        let u = (x_m - self.center_m) / self.sigma_m;
        self.a * x_m + self.b + self.amplitude_m * (-0.5 * u * u).exp()
    }
}

/// The profile of the digging strip: `(x, z)` per cell with enough points, by x.
pub fn profile(points: &[LidarPoint], config: &FeatureConfig) -> (Vec<(f64, f64)>, u32) {
    let cells = ((config.x_max_m - config.x_min_m) / config.cell_m).ceil() as usize;
    let mut bins: Vec<Vec<f64>> = vec![Vec::new(); cells];
    let mut used = 0u32;
    for p in points {
        let (x, y, z) = (f64::from(p.x_m), f64::from(p.y_m), f64::from(p.z_m));
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            continue;
        }
        if y.abs() > config.strip_half_width_m || x < config.x_min_m || x >= config.x_max_m {
            continue;
        }
        let k = ((x - config.x_min_m) / config.cell_m) as usize;
        if let Some(bin) = bins.get_mut(k) {
            bin.push(z);
            used += 1;
        }
    }
    let profile = bins
        .iter_mut()
        .enumerate()
        .filter(|(_, bin)| bin.len() >= config.min_points_per_cell)
        .map(|(k, bin)| {
            let mid = bin.len() / 2;
            let (_, median, _) = bin.select_nth_unstable_by(mid, f64::total_cmp);
            (config.x_min_m + (k as f64 + 0.5) * config.cell_m, *median)
        })
        .collect();
    (profile, used)
}

/// The least-squares problem of the fit: parameters [a, b, A, μ, ln σ].
struct LineAndGaussian<'a> {
    profile: &'a [(f64, f64)],
    p: Vector5<f64>,
}

impl LineAndGaussian<'_> {
    fn gaussian(&self, x: f64) -> f64 {
        let sigma = self.p[4].exp();
        let u = (x - self.p[3]) / sigma;
        (-0.5 * u * u).exp()
    }
}

impl LeastSquaresProblem<f64, Dyn, U5> for LineAndGaussian<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, U5>;
    type ParameterStorage = Owned<f64, U5>;

    fn set_params(&mut self, x: &Vector5<f64>) {
        self.p = *x;
    }

    fn params(&self) -> Vector5<f64> {
        self.p
    }

    fn residuals(&self) -> Option<nalgebra::DVector<f64>> {
        let [a, b, amp] = [self.p[0], self.p[1], self.p[2]];
        Some(nalgebra::DVector::from_iterator(
            self.profile.len(),
            self.profile
                .iter()
                .map(|&(x, z)| a * x + b + amp * self.gaussian(x) - z),
        ))
    }

    fn jacobian(&self) -> Option<nalgebra::OMatrix<f64, Dyn, U5>> {
        let (amp, mu) = (self.p[2], self.p[3]);
        let sigma2 = (2.0 * self.p[4]).exp();
        let mut j = nalgebra::OMatrix::<f64, Dyn, U5>::zeros(self.profile.len());
        for (row, &(x, _)) in self.profile.iter().enumerate() {
            let g = self.gaussian(x);
            let d = x - mu;
            j[(row, 0)] = x;
            j[(row, 1)] = 1.0;
            j[(row, 2)] = g;
            j[(row, 3)] = amp * g * d / sigma2;
            j[(row, 4)] = amp * g * d * d / sigma2;
        }
        Some(j)
    }
}

/// Why a profile gave no usable fit. The texts are short: they travel in a 32-byte
/// `Name` (the features' `invalid_reason`, and the planner's reason with "features: "
/// before it).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Invalid {
    /// Too few cells with enough points.
    #[error("{cells}/{needed} profile cells")]
    TooFewCells {
        /// Cells found.
        cells: usize,
        /// Cells needed.
        needed: usize,
    },
    /// The optimiser stopped without converging.
    #[error("fit did not converge")]
    NotConverged,
    /// The fitted curve is off the points.
    #[error("residual {rms_m:.2} > {max_m:.2} m")]
    Residual {
        /// RMS residual.
        rms_m: f64,
        /// The limit.
        max_m: f64,
    },
    /// NaN or infinity in the result.
    #[error("fit not finite")]
    NotFinite,
}

/// The least-squares line z = a x + b of the profile and its RMS residual.
pub fn fit_line(profile: &[(f64, f64)]) -> (f64, f64, f64) {
    let n = profile.len().max(1) as f64;
    let (mx, mz) = profile
        .iter()
        .fold((0.0, 0.0), |(x, z), p| (x + p.0 / n, z + p.1 / n));
    let (sxz, sxx) = profile.iter().fold((0.0, 0.0), |(xz, xx), p| {
        (xz + (p.0 - mx) * (p.1 - mz), xx + (p.0 - mx) * (p.0 - mx))
    });
    let a = if sxx > 0.0 { sxz / sxx } else { 0.0 };
    let b = mz - a * mx;
    let sq: f64 = profile
        .iter()
        .map(|&(x, z)| (z - (a * x + b)).powi(2))
        .sum();
    (a, b, (sq / n).sqrt())
}

/// Fits the profile: the line by least squares, then line and Gaussian by LM.
pub fn fit(profile: &[(f64, f64)], config: &FeatureConfig) -> Result<Fit, Invalid> {
    if profile.len() < config.min_cells {
        return Err(Invalid::TooFewCells {
            cells: profile.len(),
            needed: config.min_cells,
        });
    }
    let n = profile.len() as f64;
    let (a0, b0, _) = fit_line(profile);
    let mx = profile.iter().map(|p| p.0).sum::<f64>() / n;
    // The deepest point below the line starts the Gaussian.
    let (x_deep, r_deep) = profile
        .iter()
        .map(|&(x, z)| (x, z - (a0 * x + b0)))
        .fold((mx, 0.0), |best, c| if c.1 < best.1 { c } else { best });
    let span = profile[profile.len() - 1].0 - profile[0].0;
    let sigma0 = (span / 8.0).clamp(config.sigma_range_m[0], config.sigma_range_m[1]);
    let problem = LineAndGaussian {
        profile,
        p: Vector5::new(a0, b0, r_deep, x_deep, sigma0.ln()),
    };
    let (problem, report) = LevenbergMarquardt::new().minimize(problem);
    if !report.termination.was_successful() {
        // On ground without a dip the Gaussian's centre and width are undetermined and the
        // optimiser may not settle: the line alone is the answer if it fits.
        let sq: f64 = profile
            .iter()
            .map(|&(x, z)| (z - (a0 * x + b0)).powi(2))
            .sum();
        let rms_m = (sq / n).sqrt();
        if rms_m.is_finite() && rms_m <= config.max_rms_m {
            return Ok(Fit {
                a: a0,
                b: b0,
                amplitude_m: 0.0,
                center_m: x_deep,
                sigma_m: sigma0,
                rms_m,
            });
        }
        return Err(Invalid::NotConverged);
    }
    let p = problem.p;
    if !p.iter().all(|v| v.is_finite()) {
        return Err(Invalid::NotFinite);
    }
    let result = Fit {
        a: p[0],
        b: p[1],
        amplitude_m: p[2],
        center_m: p[3],
        sigma_m: p[4].exp(),
        rms_m: (2.0 * report.objective_function / n).sqrt(),
    };
    if !result.rms_m.is_finite() {
        return Err(Invalid::NotFinite);
    }
    if result.rms_m > config.max_rms_m {
        return Err(Invalid::Residual {
            rms_m: result.rms_m,
            max_m: config.max_rms_m,
        });
    }
    Ok(result)
}

/// When the whole strip does not fit, its near end is dropped in steps of this much and
/// the fit tried again, while `min_cells` remain: a slope whose foot lies inside the strip
/// (a knee the line and Gaussian cannot describe) is then fitted where the bucket enters,
/// from the far end. Estimate: 10 profile cells, a tenth of a typical cut.
pub const NEAR_TRIM_STEP_M: f64 = 0.5;

/// The features of one cloud (`scan_seq` its sequence number), valid or saying why not.
pub fn extract(points: &[LidarPoint], scan_seq: u64, config: &FeatureConfig) -> TerrainFeatures {
    let (profile, used) = profile(points, config);
    let ground = ground_profile(&profile, config);
    let whole = extract_profile(&profile, used, scan_seq, config);
    if whole.valid {
        return TerrainFeatures {
            profile: ground,
            ..whole
        };
    }
    let mut from_m = config.x_min_m;
    loop {
        from_m += NEAR_TRIM_STEP_M;
        let start = profile.partition_point(|p| p.0 < from_m);
        if profile.len() - start < config.min_cells {
            return TerrainFeatures {
                profile: ground,
                ..whole
            };
        }
        let trimmed = extract_profile(&profile[start..], used, scan_seq, config);
        if trimmed.valid {
            return TerrainFeatures {
                profile: ground,
                ..trimmed
            };
        }
    }
}

/// Cells of the ground profile a plan carries (m): a tenth of a bucket's 1.5 m mouth would
/// be finer than the fill needs; a quarter metre keeps a slope's foot and a trench's wall
/// (estimate).
pub const GROUND_CELL_M: f64 = 0.25;

/// The profile resampled to [`GROUND_CELL_M`] cells over `x_min_m..=x_max_m` (coarser if
/// that makes more than the message holds), each the profile linearly interpolated there
/// and held beyond its ends, and marked observed where the profile has a point within
/// half a cell; empty without a profile.
pub fn ground_profile(profile: &[(f64, f64)], config: &FeatureConfig) -> GroundProfile {
    let (Some(first), Some(last)) = (profile.first(), profile.last()) else {
        return GroundProfile::default();
    };
    let span = config.x_max_m - config.x_min_m;
    let max_steps = (GROUND_PROFILE_MAX_CELLS - 1) as f64;
    let step_m = GROUND_CELL_M.max(span / max_steps);
    let cells = ((span / step_m).floor() as usize + 1).min(GROUND_PROFILE_MAX_CELLS);
    let z_at = |x: f64| {
        if x <= first.0 {
            return first.1;
        }
        if x >= last.0 {
            return last.1;
        }
        let i = profile.partition_point(|p| p.0 <= x);
        let (a, b) = (profile[i - 1], profile[i]);
        a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0)
    };
    let z: Vec<f64> = (0..cells)
        .map(|k| z_at(config.x_min_m + k as f64 * step_m))
        .collect();
    // Seen: a median within half a cell (the profile's points are x-sorted).
    let observed: Vec<bool> = (0..cells)
        .map(|k| {
            let x = config.x_min_m + k as f64 * step_m;
            let i = profile.partition_point(|p| p.0 < x);
            let near = |p: &(f64, f64)| (p.0 - x).abs() <= 0.5 * step_m;
            profile.get(i).is_some_and(near) || (i > 0 && near(&profile[i - 1]))
        })
        .collect();
    GroundProfile {
        x0_m: config.x_min_m,
        step_m,
        // At most GROUND_PROFILE_MAX_CELLS by construction.
        z_m: FixedVec::from_slice(&z).unwrap_or_default(),
        observed: FixedVec::from_slice(&observed).unwrap_or_default(),
    }
}

fn extract_profile(
    profile: &[(f64, f64)],
    used: u32,
    scan_seq: u64,
    config: &FeatureConfig,
) -> TerrainFeatures {
    let mut features = TerrainFeatures {
        header: Header::default(),
        scan_seq,
        points_used: used,
        ..Default::default()
    };
    let result = match fit(profile, config) {
        Ok(result) => result,
        Err(why) => {
            features.invalid_reason = Name::new(&why.to_string());
            return features;
        }
    };
    let (x_first, x_last) = (profile[0].0, profile[profile.len() - 1].0);
    let [sigma_lo, sigma_hi] = config.sigma_range_m;
    // A dip counts when it is deep enough, of a plausible width and on the profile; a
    // flat or evenly sloped ground has none (its Gaussian is noise).
    let dip = result.amplitude_m < -config.min_dip_m
        && (sigma_lo..=sigma_hi).contains(&result.sigma_m)
        && (x_first..=x_last).contains(&result.center_m);
    // Without a plausible dip the Gaussian may have bent the line (a wide one can stand
    // in for part of a slope): the ground is then the straight line alone, if it fits.
    let result = if dip {
        result
    } else {
        let (a, b, rms_m) = fit_line(profile);
        if !(rms_m.is_finite() && rms_m <= config.max_rms_m) {
            features.invalid_reason = Name::new(
                &Invalid::Residual {
                    rms_m,
                    max_m: config.max_rms_m,
                }
                .to_string(),
            );
            return features;
        }
        Fit {
            a,
            b,
            amplitude_m: 0.0,
            rms_m,
            ..result
        }
    };
    features.valid = true;
    features.slope_rad = result.a.atan();
    features.max_depth_m = if dip { result.amplitude_m } else { 0.0 };
    features.line_slope = result.a;
    features.line_offset_m = result.b;
    features.gaussian_amplitude_m = result.amplitude_m;
    features.gaussian_center_m = result.center_m;
    features.gaussian_sigma_m = result.sigma_m;
    features.fit_rms_m = result.rms_m;
    features
}
