//! Terrain: the soil surface in the digging plane, the bucket's cut through it, and the
//! obstacles bedded in it (DESIGN §8).
//!
//! The surface is a height profile z(x) in the machine frame (x forward, z up, origin at
//! the boom foot pin, which stands ≈ 2 m above flat ground, so flat ground is at
//! z ≈ −2 m). It is stored on uniform cells of `cell_m` (1–2 cm) over `[x_min_m, x_max_m]`
//! in front of the machine; each cell holds one height, at its centre, and represents the
//! soil over the whole cell and over the strip `width_m` wide (the bucket's width) across
//! the digging plane. Heights between cell centres are linearly interpolated; beyond the
//! first and last centres they are constant.
//!
//! Volume bookkeeping is exact by construction: the soil volume above a datum is
//! Σ (z_k − datum) · cell_m · width_m, [`Terrain::cut_below`] returns exactly the volume it
//! takes away in those terms and [`Terrain::deposit`] exactly the volume it adds, so the
//! plant can move soil between terrain, bucket and spill and conserve mass. Volumes are
//! *bank* volumes (in-place soil); multiply by the preset's density for mass and by its
//! swell factor for loose volume in the bucket.
//!
//! Obstacles ([`Obstacle`]: a pipe, a circle in the profile; a boulder, an axis-aligned
//! box) are rigid bodies bedded in the soil. They are not part of the height profile and
//! not counted in its volume; the bucket meets them through a compliant contact
//! ([`obstacle_contact_force`], stiffness 1–10 MN/m, [`ContactParameters`]), so the force
//! rises over a few centimetres instead of in one step.

use nalgebra::{Point2, Vector2};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Deserialize;

/// Smallest cell accepted, m.
pub const MIN_CELL_M: f64 = 0.001;
/// Largest cell accepted, m (the profile must resolve a bucket lip and a pipe).
pub const MAX_CELL_M: f64 = 0.1;
/// Most cells a terrain may have (guards against a typo allocating gigabytes).
pub const MAX_CELLS: usize = 1_000_000;
/// Steepest slope accepted, rad (80°): steeper than any soil stands.
pub const MAX_SLOPE_RAD: f64 = 80.0 * std::f64::consts::PI / 180.0;

/// Obstacle contact stiffness, N/m: 5 MN/m, the middle of the 1–10 MN/m DESIGN §8 states
/// for a pipe or boulder bedded in soil (estimate: a 1.5 m wide lip on a compliant soil
/// layer; at 5 MN/m a 200 kN push compresses it by 4 cm).
pub const DEFAULT_CONTACT_STIFFNESS_N_PER_M: f64 = 5e6;
/// Obstacle contact damping, N·s/m: 1e5, ζ ≈ 0.3 for the ≈ 3 t effective mass of bucket
/// and arm at the tip against 5 MN/m (estimate; critical would be 2√(k m) ≈ 2.4e5).
pub const DEFAULT_CONTACT_DAMPING_N_S_PER_M: f64 = 1e5;

/// A configuration or input value that is not acceptable, naming its key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {value}: {reason}")]
pub struct TerrainError {
    /// Dotted key or argument name, e.g. `terrain.cell_m`, `obstacle.depth_m`.
    pub key: String,
    /// The offending value, as text.
    pub value: String,
    /// What is wrong, with the allowed range.
    pub reason: String,
}

impl TerrainError {
    /// The same error with `prefix` put before the key, so a caller can say where in its
    /// configuration the value came from: `e.prefixed("terrain.")` turns `cell_m` into
    /// `terrain.cell_m`.
    pub fn prefixed(mut self, prefix: &str) -> Self {
        self.key.insert_str(0, prefix);
        self
    }

    fn new(key: &str, value: impl ToString, reason: impl Into<String>) -> Self {
        Self {
            key: key.to_owned(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

fn check_range(key: &str, value: f64, min: f64, max: f64, unit: &str) -> Result<(), TerrainError> {
    if value >= min && value <= max {
        Ok(())
    } else {
        Err(TerrainError::new(
            key,
            value,
            format!("must be in [{min}, {max}] {unit}"),
        ))
    }
}

fn check_finite(key: &str, value: f64) -> Result<(), TerrainError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(TerrainError::new(key, value, "must be finite"))
    }
}

// ---------------------------------------------------------------------------------------
// Grid and construction
// ---------------------------------------------------------------------------------------

/// Extent and resolution of a terrain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TerrainGrid {
    /// Near end of the profile, m (machine frame x).
    pub x_min_m: f64,
    /// Far end, m; rounded up to a whole number of cells.
    pub x_max_m: f64,
    /// Cell length along x, m, in [[`MIN_CELL_M`], [`MAX_CELL_M`]].
    pub cell_m: f64,
    /// Strip width across the digging plane (the bucket width), m.
    pub width_m: f64,
}

impl TerrainGrid {
    /// Checks the grid and returns its cell count.
    pub fn validate(&self) -> Result<usize, TerrainError> {
        check_finite("x_min_m", self.x_min_m)?;
        check_finite("x_max_m", self.x_max_m)?;
        check_range("cell_m", self.cell_m, MIN_CELL_M, MAX_CELL_M, "m")?;
        check_range("width_m", self.width_m, 0.1, 10.0, "m")?;
        if self.x_max_m <= self.x_min_m {
            return Err(TerrainError::new(
                "x_max_m",
                self.x_max_m,
                format!("must be greater than x_min_m = {}", self.x_min_m),
            ));
        }
        let cells = ((self.x_max_m - self.x_min_m) / self.cell_m - 1e-9)
            .ceil()
            .max(1.0);
        if cells > MAX_CELLS as f64 {
            return Err(TerrainError::new(
                "cell_m",
                self.cell_m,
                format!(
                    "gives {cells} cells over [{}, {}] m; at most {MAX_CELLS}",
                    self.x_min_m, self.x_max_m
                ),
            ));
        }
        // `cells` is a positive whole number ≤ MAX_CELLS, so the cast is exact.
        Ok(cells as usize)
    }
}

/// Correlation length of roughness when a configuration gives only its amplitude, m:
/// 0.3 m, a bucket-length-scale unevenness of dug ground (estimate).
pub const DEFAULT_ROUGHNESS_CORRELATION_LENGTH_M: f64 = 0.3;

/// Seeded random roughness added to a profile: Gaussian white noise smoothed with a
/// Gaussian kernel of standard deviation `correlation_length_m`, then shifted to zero mean
/// and scaled to `rms_m`. The same seed always gives the same surface (ChaCha8).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Roughness {
    /// Root-mean-square height deviation, m, in [0, 0.5].
    pub rms_m: f64,
    /// Correlation length (kernel σ), m, in [cell_m, 10].
    pub correlation_length_m: f64,
    /// Random seed.
    pub seed: u64,
}

impl Roughness {
    /// Roughness of `rms_m` with [`DEFAULT_ROUGHNESS_CORRELATION_LENGTH_M`].
    pub fn with_rms(rms_m: f64, seed: u64) -> Self {
        Self {
            rms_m,
            correlation_length_m: DEFAULT_ROUGHNESS_CORRELATION_LENGTH_M,
            seed,
        }
    }
}

/// The soil surface z(x) and the obstacles bedded in it. See the module doc.
#[derive(Debug, Clone, PartialEq)]
pub struct Terrain {
    x_min_m: f64,
    cell_m: f64,
    width_m: f64,
    heights_m: Vec<f64>,
    obstacles: Vec<Obstacle>,
}

impl Terrain {
    fn from_fn(grid: &TerrainGrid, height: impl Fn(f64) -> f64) -> Result<Self, TerrainError> {
        let cells = grid.validate()?;
        let mut terrain = Self {
            x_min_m: grid.x_min_m,
            cell_m: grid.cell_m,
            width_m: grid.width_m,
            heights_m: Vec::with_capacity(cells),
            obstacles: Vec::new(),
        };
        for k in 0..cells {
            let x = terrain.cell_centre_x_m(k);
            terrain.heights_m.push(height(x));
        }
        terrain.check_heights("heights")?;
        Ok(terrain)
    }

    fn check_heights(&self, key: &str) -> Result<(), TerrainError> {
        match self.heights_m.iter().position(|z| !z.is_finite()) {
            None => Ok(()),
            Some(k) => Err(TerrainError::new(
                &format!("{key}[{k}]"),
                self.heights_m[k],
                "height must be finite",
            )),
        }
    }

    /// Flat ground at `ground_z_m` (machine frame; ≈ −2 m for the boom foot 2 m above it).
    pub fn flat(grid: &TerrainGrid, ground_z_m: f64) -> Result<Self, TerrainError> {
        check_finite("ground_z_m", ground_z_m)?;
        Self::from_fn(grid, |_| ground_z_m)
    }

    /// Flat ground at `ground_z_m` up to `slope_start_x_m`, then a plane slope of
    /// `slope_rad`: z = ground_z_m + tan(slope_rad) · max(0, x − slope_start_x_m).
    ///
    /// Sign: a **positive** slope **rises away from the machine** (a bank in front, dug
    /// uphill); a negative slope falls away (the edge of a pit, dug downhill). The thesis's
    /// slope scenarios use ≈ 30–35°. `|slope_rad|` ≤ [`MAX_SLOPE_RAD`]. Optional seeded
    /// roughness is added on top.
    pub fn sloped(
        grid: &TerrainGrid,
        ground_z_m: f64,
        slope_start_x_m: f64,
        slope_rad: f64,
        roughness: Option<&Roughness>,
    ) -> Result<Self, TerrainError> {
        check_finite("ground_z_m", ground_z_m)?;
        check_finite("slope_start_x_m", slope_start_x_m)?;
        check_range("slope_rad", slope_rad, -MAX_SLOPE_RAD, MAX_SLOPE_RAD, "rad")?;
        let rise = slope_rad.tan();
        let mut terrain =
            Self::from_fn(grid, |x| ground_z_m + rise * (x - slope_start_x_m).max(0.0))?;
        if let Some(roughness) = roughness {
            terrain.add_roughness(roughness, "roughness.")?;
        }
        Ok(terrain)
    }

    /// A profile through `points` (x strictly increasing, finite), linearly interpolated at
    /// the cell centres and held constant beyond the first and last point.
    pub fn from_points(grid: &TerrainGrid, points: &[Point2<f64>]) -> Result<Self, TerrainError> {
        if points.is_empty() {
            return Err(TerrainError::new(
                "points",
                "[]",
                "needs at least one point",
            ));
        }
        for (i, p) in points.iter().enumerate() {
            check_finite(&format!("points[{i}].x"), p.x)?;
            check_finite(&format!("points[{i}].z"), p.y)?;
            if i > 0 && p.x <= points[i - 1].x {
                return Err(TerrainError::new(
                    &format!("points[{i}].x"),
                    p.x,
                    format!(
                        "must be greater than points[{}].x = {}",
                        i - 1,
                        points[i - 1].x
                    ),
                ));
            }
        }
        Self::from_fn(grid, |x| interpolate_points(points, x))
    }

    /// Adds seeded roughness (see [`Roughness`]); keys in errors are prefixed with `prefix`.
    pub fn add_roughness(
        &mut self,
        roughness: &Roughness,
        prefix: &str,
    ) -> Result<(), TerrainError> {
        check_range(&format!("{prefix}rms_m"), roughness.rms_m, 0.0, 0.5, "m")?;
        check_range(
            &format!("{prefix}correlation_length_m"),
            roughness.correlation_length_m,
            self.cell_m,
            10.0,
            "m (at least one cell)",
        )?;
        let n = self.heights_m.len();
        if roughness.rms_m == 0.0 || n < 2 {
            return Ok(());
        }
        let sigma_cells = roughness.correlation_length_m / self.cell_m;
        // Kernel half-width 3σ, at least one cell; σ ≤ 10 m / 1 mm bounds it at 30 000.
        let half = (3.0 * sigma_cells).ceil().max(1.0) as usize;
        let kernel: Vec<f64> = (0..=2 * half)
            .map(|i| {
                let u = (i as f64 - half as f64) / sigma_cells;
                (-0.5 * u * u).exp()
            })
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(roughness.seed);
        let noise: Vec<f64> = (0..n + 2 * half)
            .map(|_| rng.sample::<f64, _>(StandardNormal))
            .collect();
        let mut bumps: Vec<f64> = (0..n)
            .map(|k| {
                kernel
                    .iter()
                    .zip(&noise[k..k + kernel.len()])
                    .map(|(w, e)| w * e)
                    .sum::<f64>()
            })
            .collect();
        let mean = bumps.iter().sum::<f64>() / n as f64;
        let rms = (bumps.iter().map(|b| (b - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        if rms.is_nan() || rms <= 0.0 {
            return Ok(());
        }
        let scale = roughness.rms_m / rms;
        for (z, b) in self.heights_m.iter_mut().zip(bumps.iter_mut()) {
            *z += (*b - mean) * scale;
        }
        Ok(())
    }

    // -----------------------------------------------------------------------------------
    // Geometry queries
    // -----------------------------------------------------------------------------------

    /// Number of cells.
    pub fn cell_count(&self) -> usize {
        self.heights_m.len()
    }

    /// Cell length, m.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// Strip width across the digging plane, m.
    pub fn width_m(&self) -> f64 {
        self.width_m
    }

    /// Near end of the profile, m.
    pub fn x_min_m(&self) -> f64 {
        self.x_min_m
    }

    /// Far end of the profile, m (a whole number of cells from `x_min_m`).
    pub fn x_max_m(&self) -> f64 {
        self.x_min_m + self.cell_m * self.heights_m.len() as f64
    }

    /// x of the centre of cell `k`, m.
    pub fn cell_centre_x_m(&self, k: usize) -> f64 {
        self.x_min_m + (k as f64 + 0.5) * self.cell_m
    }

    /// Cell heights, m, near to far.
    pub fn heights_m(&self) -> &[f64] {
        &self.heights_m
    }

    /// The obstacles bedded in the soil.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// Surface height at `x_m`, m: linear between cell centres, constant beyond the ends.
    pub fn height_at_m(&self, x_m: f64) -> f64 {
        let (k, t) = self.interval(x_m);
        match self.heights_m.get(k + 1) {
            Some(next) => self.heights_m[k] + t * (next - self.heights_m[k]),
            None => self.heights_m[k],
        }
    }

    /// Surface slope dz/dx at `x_m` (dimensionless; positive rising away from the machine),
    /// of the interpolated profile; zero beyond the first and last cell centres.
    pub fn slope_at(&self, x_m: f64) -> f64 {
        let u = (x_m - self.x_min_m) / self.cell_m - 0.5;
        let last = self.heights_m.len() - 1;
        if !(u >= 0.0 && u < last as f64) {
            return 0.0;
        }
        // 0 ≤ u < last, so the cast is in range (and truncation is the floor: `floor` is a
        // library call without SSE4.1).
        let k = u as usize;
        (self.heights_m[k + 1] - self.heights_m[k]) / self.cell_m
    }

    /// Unit upward normal of the surface at `x_m`.
    pub fn surface_normal_at(&self, x_m: f64) -> Vector2<f64> {
        let s = self.slope_at(x_m);
        Vector2::new(-s, 1.0) / (1.0 + s * s).sqrt()
    }

    /// How far `point_m` lies below the surface, m (negative above it).
    pub fn depth_below_surface_m(&self, point_m: Point2<f64>) -> f64 {
        self.height_at_m(point_m.x) - point_m.y
    }

    /// The whole profile.
    pub fn profile(&self) -> ProfileSlice<'_> {
        ProfileSlice {
            first_centre_x_m: self.cell_centre_x_m(0),
            cell_m: self.cell_m,
            heights_m: &self.heights_m,
        }
    }

    /// The cells whose centres lie in `[x_from_m, x_to_m]` (either order; may be empty).
    pub fn profile_between(&self, x_from_m: f64, x_to_m: f64) -> ProfileSlice<'_> {
        let (first, last) = self.centres_within(x_from_m.min(x_to_m), x_from_m.max(x_to_m));
        let range = if first <= last { first..last + 1 } else { 0..0 };
        ProfileSlice {
            first_centre_x_m: self.cell_centre_x_m(range.start),
            cell_m: self.cell_m,
            heights_m: &self.heights_m[range],
        }
    }

    /// Soil volume above `datum_z_m`, m³: Σ (z_k − datum) · cell_m · width_m (negative
    /// where the surface is below the datum). Compensated summation, so differences of
    /// large volumes stay accurate.
    pub fn volume_m3(&self, datum_z_m: f64) -> f64 {
        let (mut sum, mut compensation) = (0.0_f64, 0.0_f64);
        for z in &self.heights_m {
            let term = z - datum_z_m;
            let t = sum + term;
            // Neumaier's variant of Kahan summation.
            if sum.abs() >= term.abs() {
                compensation += (sum - t) + term;
            } else {
                compensation += (term - t) + sum;
            }
            sum = t;
        }
        (sum + compensation) * self.cell_m * self.width_m
    }

    /// Index of the interval between cell centres containing `x_m`, and the fraction along
    /// it (clamped to the ends; a NaN `x_m` gives cell 0).
    fn interval(&self, x_m: f64) -> (usize, f64) {
        let u = (x_m - self.x_min_m) / self.cell_m - 0.5;
        let last = self.heights_m.len() - 1;
        if u.is_nan() || u <= 0.0 {
            (0, 0.0)
        } else if u >= last as f64 {
            (last, 0.0)
        } else {
            // 0 < u < last, so the cast is in range (truncation is the floor).
            let k = u as usize;
            (k, u - k as f64)
        }
    }

    /// Cell containing `x_m`, clamped to the terrain (cells are [lo, hi) intervals).
    fn cell_index(&self, x_m: f64) -> usize {
        // The floor of `u` without `floor` (a library call without SSE4.1): ⌊u⌋ ≤ 0 is
        // u < 1, ⌊u⌋ ≥ last (a whole number) is u ≥ last, and between them truncation is
        // the floor.
        let u = (x_m - self.x_min_m) / self.cell_m;
        let last = self.heights_m.len() - 1;
        if u.is_nan() || u < 1.0 {
            0
        } else if u >= last as f64 {
            last
        } else {
            u as usize
        }
    }

    /// First and last cell whose centre lies in [lo, hi] (first > last when none).
    fn centres_within(&self, lo: f64, hi: f64) -> (usize, usize) {
        let n = self.heights_m.len() as f64;
        let first = ((lo - self.x_min_m) / self.cell_m - 0.5)
            .ceil()
            .clamp(0.0, n);
        let last = ((hi - self.x_min_m) / self.cell_m - 0.5).floor();
        let valid = last >= 0.0 && first <= last && first < n && lo <= hi;
        if !valid {
            return (1, 0);
        }
        // Both are whole numbers in [0, n].
        (first as usize, (last.min(n - 1.0)) as usize)
    }

    // -----------------------------------------------------------------------------------
    // Digging
    // -----------------------------------------------------------------------------------

    /// Cuts the soil along the cutting edge's path from `from_m` (previous step) to `to_m`
    /// (this step) and returns the bank volume removed, m³ (≥ 0).
    ///
    /// Every cell the path's x-span overlaps is lowered to the lowest point of the path
    /// over that cell, if its surface lies above it; nothing is ever raised. The removed
    /// volume is Σ (old − new) · cell_m · width_m, exactly what [`Terrain::volume_m3`]
    /// loses. Paths may run in either direction, be vertical (a plunge lowers the cell it
    /// is in to its lowest end) or lie partly or wholly outside the terrain (the part
    /// outside cuts nothing). Allocation-free; a non-finite point is an error and changes
    /// nothing.
    pub fn cut_below(
        &mut self,
        from_m: Point2<f64>,
        to_m: Point2<f64>,
    ) -> Result<f64, TerrainError> {
        for (key, value) in [
            ("edge_path.from.x", from_m.x),
            ("edge_path.from.z", from_m.y),
            ("edge_path.to.x", to_m.x),
            ("edge_path.to.z", to_m.y),
        ] {
            check_finite(key, value)?;
        }
        let (x_lo, x_hi) = (from_m.x.min(to_m.x), from_m.x.max(to_m.x));
        if x_hi < self.x_min_m || x_lo > self.x_max_m() {
            return Ok(0.0);
        }
        let run = to_m.x - from_m.x;
        let vertical = run.abs() < 1e-12;
        let z_at = |x: f64| -> f64 {
            let t = ((x - from_m.x) / run).clamp(0.0, 1.0);
            from_m.y + t * (to_m.y - from_m.y)
        };
        let mut removed_height_m = 0.0;
        for k in self.cell_index(x_lo)..=self.cell_index(x_hi) {
            let cell_lo = self.x_min_m + k as f64 * self.cell_m;
            let a = x_lo.max(cell_lo);
            let b = x_hi.min(cell_lo + self.cell_m);
            let floor_z = if vertical {
                from_m.y.min(to_m.y)
            } else {
                z_at(a).min(z_at(b))
            };
            let z = &mut self.heights_m[k];
            if *z > floor_z {
                removed_height_m += *z - floor_z;
                *z = floor_z;
            }
        }
        Ok(removed_height_m * self.cell_m * self.width_m)
    }

    /// Puts `volume_m3` of bank soil back (spill, surcharge ahead of the bucket) by raising
    /// the cells whose centres lie in `[x_from_m, x_to_m]` (either order) evenly; a range
    /// narrower than a cell raises the one cell containing its midpoint. The range is
    /// clipped to the terrain; soil falling wholly outside it is not placed. Returns the
    /// volume placed, m³, exactly what [`Terrain::volume_m3`] gains. Allocation-free.
    pub fn deposit(
        &mut self,
        x_from_m: f64,
        x_to_m: f64,
        volume_m3: f64,
    ) -> Result<f64, TerrainError> {
        check_finite("deposit.x_from_m", x_from_m)?;
        check_finite("deposit.x_to_m", x_to_m)?;
        check_finite("deposit.volume_m3", volume_m3)?;
        if volume_m3 < 0.0 {
            return Err(TerrainError::new(
                "deposit.volume_m3",
                volume_m3,
                "must be >= 0",
            ));
        }
        let lo = x_from_m.min(x_to_m).max(self.x_min_m);
        let hi = x_from_m.max(x_to_m).min(self.x_max_m());
        if volume_m3 == 0.0 || lo > hi {
            return Ok(0.0);
        }
        let (mut first, mut last) = self.centres_within(lo, hi);
        if first > last {
            first = self.cell_index(0.5 * (lo + hi));
            last = first;
        }
        let cells = (last - first + 1) as f64;
        let raise_m = volume_m3 / (cells * self.cell_m * self.width_m);
        for z in &mut self.heights_m[first..=last] {
            *z += raise_m;
        }
        Ok(raise_m * cells * self.cell_m * self.width_m)
    }

    // -----------------------------------------------------------------------------------
    // Obstacles
    // -----------------------------------------------------------------------------------

    /// Beds `obstacle` in the soil after checking that it lies inside the terrain's x range
    /// (else an error keyed `x_m`) and wholly below the surface (else `depth_m`, the soil
    /// cover of [`Obstacle::pipe_below_surface`]); prefix the key with
    /// [`TerrainError::prefixed`], e.g. `"obstacle."`.
    pub fn add_obstacle(&mut self, obstacle: Obstacle) -> Result<(), TerrainError> {
        self.check_obstacle(&obstacle)?;
        self.obstacles.push(obstacle);
        Ok(())
    }

    fn check_obstacle(&self, obstacle: &Obstacle) -> Result<(), TerrainError> {
        match obstacle {
            Obstacle::Pipe { centre_m, radius_m } => {
                check_finite("x_m", centre_m.x)?;
                check_finite("depth_m", centre_m.y)?;
                check_range("radius_m", *radius_m, 0.01, 2.0, "m")?;
            }
            Obstacle::Boulder { min_m, max_m } => {
                check_finite("x_m", min_m.x)?;
                check_finite("x_m", max_m.x)?;
                check_finite("depth_m", min_m.y)?;
                check_finite("depth_m", max_m.y)?;
                check_range("length_m", max_m.x - min_m.x, 0.01, 10.0, "m")?;
                check_range("height_m", max_m.y - min_m.y, 0.01, 10.0, "m")?;
            }
        }
        let (x0, x1) = obstacle.x_extent_m();
        if x0 < self.x_min_m || x1 > self.x_max_m() {
            return Err(TerrainError::new(
                "x_m",
                format!("[{x0}, {x1}] m"),
                format!(
                    "the obstacle must lie inside the terrain's x range [{}, {}] m",
                    self.x_min_m,
                    self.x_max_m()
                ),
            ));
        }
        // Below the surface at its ends, at its top and at every cell centre in between.
        let centre_x = 0.5 * (x0 + x1);
        let (first, last) = self.centres_within(x0, x1);
        let inner = (first..=last)
            .filter(|_| first <= last)
            .map(|k| self.cell_centre_x_m(k));
        for x in [x0, centre_x, x1].into_iter().chain(inner) {
            if let Some(top) = obstacle.top_z_at_m(x) {
                let surface = self.height_at_m(x);
                if top.is_nan() || top >= surface {
                    return Err(TerrainError::new(
                        "depth_m",
                        format!("top at z = {top:.3} m, x = {x:.3} m"),
                        format!(
                            "the obstacle must be buried: the surface there is at z = {surface:.3} m"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The deepest penetration of `point_m` into any obstacle.
    pub fn penetration_of(&self, point_m: Point2<f64>) -> Option<Penetration> {
        deepest(
            self.obstacles
                .iter()
                .map(|o| o.penetration_of_point(point_m)),
        )
    }

    /// The deepest penetration of any point of the segment `a_m`–`b_m` into any obstacle.
    pub fn penetration_of_segment(
        &self,
        a_m: Point2<f64>,
        b_m: Point2<f64>,
    ) -> Option<Penetration> {
        deepest(
            self.obstacles
                .iter()
                .map(|o| o.penetration_of_segment(a_m, b_m)),
        )
    }

    /// [`obstacle_contact_force`] for this terrain's obstacles.
    pub fn obstacle_contact_force_n(
        &self,
        tip_m: Point2<f64>,
        tip_velocity_m_per_s: Vector2<f64>,
        contact: &ContactParameters,
    ) -> Vector2<f64> {
        obstacle_contact_force(&self.obstacles, tip_m, tip_velocity_m_per_s, contact)
    }
}

fn interpolate_points(points: &[Point2<f64>], x: f64) -> f64 {
    let i = points.partition_point(|p| p.x <= x);
    if i == 0 {
        points[0].y
    } else if i == points.len() {
        points[points.len() - 1].y
    } else {
        let (a, b) = (points[i - 1], points[i]);
        a.y + (x - a.x) / (b.x - a.x) * (b.y - a.y)
    }
}

fn deepest(candidates: impl Iterator<Item = Option<Penetration>>) -> Option<Penetration> {
    candidates
        .flatten()
        .fold(None, |best: Option<Penetration>, p| match best {
            Some(b) if b.depth_m >= p.depth_m => Some(b),
            _ => Some(p),
        })
}

/// A run of consecutive cells of the profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileSlice<'a> {
    /// x of the first cell's centre, m.
    pub first_centre_x_m: f64,
    /// Cell length, m.
    pub cell_m: f64,
    /// Heights, m.
    pub heights_m: &'a [f64],
}

impl ProfileSlice<'_> {
    /// (x, z) of every cell centre, m.
    pub fn points(&self) -> impl Iterator<Item = Point2<f64>> + '_ {
        self.heights_m
            .iter()
            .enumerate()
            .map(|(i, z)| Point2::new(self.first_centre_x_m + i as f64 * self.cell_m, *z))
    }
}

// ---------------------------------------------------------------------------------------
// Obstacles and contact
// ---------------------------------------------------------------------------------------

/// A rigid body bedded in the soil, in the machine frame (x forward, z up; `Point2::y` is
/// z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Obstacle {
    /// A pipe across the digging plane: a circle in the profile.
    Pipe {
        /// Centre, m.
        centre_m: Point2<f64>,
        /// Outer radius, m.
        radius_m: f64,
    },
    /// A boulder: an axis-aligned box in the profile.
    Boulder {
        /// Lower-near corner (x_min, z_min), m.
        min_m: Point2<f64>,
        /// Upper-far corner (x_max, z_max), m.
        max_m: Point2<f64>,
    },
}

/// How far a point is inside an obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Penetration {
    /// Penetration depth, m (> 0).
    pub depth_m: f64,
    /// Unit normal out of the obstacle: the direction the contact pushes the tool.
    pub normal: Vector2<f64>,
    /// The penetrating point (for a segment: its deepest point), m.
    pub point_m: Point2<f64>,
}

impl Obstacle {
    /// A pipe centred at `x_m` whose top lies `depth_m` (soil cover) below `terrain`'s
    /// current surface there. Errors are keyed `x_m`, `depth_m`, `radius_m`; the pipe is
    /// not added (see [`Terrain::add_obstacle`], which checks that it is buried everywhere).
    pub fn pipe_below_surface(
        terrain: &Terrain,
        x_m: f64,
        depth_m: f64,
        radius_m: f64,
    ) -> Result<Self, TerrainError> {
        check_finite("x_m", x_m)?;
        check_range(
            "depth_m",
            depth_m,
            0.001,
            20.0,
            "m (soil cover over the top)",
        )?;
        check_range("radius_m", radius_m, 0.01, 2.0, "m")?;
        let top_z = terrain.height_at_m(x_m) - depth_m;
        Ok(Self::Pipe {
            centre_m: Point2::new(x_m, top_z - radius_m),
            radius_m,
        })
    }

    /// A boulder centred at `x_m`, `length_m` long and `height_m` high, whose top lies
    /// `depth_m` below `terrain`'s current surface at `x_m`. Errors are keyed `x_m`,
    /// `depth_m`, `length_m`, `height_m`.
    pub fn boulder_below_surface(
        terrain: &Terrain,
        x_m: f64,
        depth_m: f64,
        length_m: f64,
        height_m: f64,
    ) -> Result<Self, TerrainError> {
        check_finite("x_m", x_m)?;
        check_range(
            "depth_m",
            depth_m,
            0.001,
            20.0,
            "m (soil cover over the top)",
        )?;
        check_range("length_m", length_m, 0.01, 10.0, "m")?;
        check_range("height_m", height_m, 0.01, 10.0, "m")?;
        let top_z = terrain.height_at_m(x_m) - depth_m;
        Ok(Self::Boulder {
            min_m: Point2::new(x_m - 0.5 * length_m, top_z - height_m),
            max_m: Point2::new(x_m + 0.5 * length_m, top_z),
        })
    }

    /// The obstacle's x extent, m.
    pub fn x_extent_m(&self) -> (f64, f64) {
        match self {
            Self::Pipe { centre_m, radius_m } => (centre_m.x - radius_m, centre_m.x + radius_m),
            Self::Boulder { min_m, max_m } => (min_m.x, max_m.x),
        }
    }

    /// Height of the obstacle's top at `x_m`, m; `None` outside its x extent.
    pub fn top_z_at_m(&self, x_m: f64) -> Option<f64> {
        match self {
            Self::Pipe { centre_m, radius_m } => {
                let dx = x_m - centre_m.x;
                (dx.abs() <= *radius_m)
                    .then(|| centre_m.y + (radius_m * radius_m - dx * dx).max(0.0).sqrt())
            }
            Self::Boulder { min_m, max_m } => (x_m >= min_m.x && x_m <= max_m.x).then_some(max_m.y),
        }
    }

    /// Penetration of `point_m` into the obstacle; `None` outside it (or for NaN input).
    pub fn penetration_of_point(&self, point_m: Point2<f64>) -> Option<Penetration> {
        match self {
            Self::Pipe { centre_m, radius_m } => {
                let offset = point_m - centre_m;
                let distance = offset.norm();
                if distance.is_nan() || distance >= *radius_m {
                    return None;
                }
                // At the exact centre any direction is as good: push up, out of the ground.
                let normal = if distance > 1e-12 {
                    offset / distance
                } else {
                    Vector2::new(0.0, 1.0)
                };
                Some(Penetration {
                    depth_m: radius_m - distance,
                    normal,
                    point_m,
                })
            }
            Self::Boulder { min_m, max_m } => {
                let faces = box_face_distances(min_m, max_m, point_m);
                let (face, depth) =
                    faces
                        .iter()
                        .copied()
                        .enumerate()
                        .fold(
                            (0, f64::INFINITY),
                            |best, (i, d)| if d < best.1 { (i, d) } else { best },
                        );
                if depth.is_nan() || depth <= 0.0 {
                    return None;
                }
                Some(Penetration {
                    depth_m: depth,
                    normal: BOX_FACE_NORMALS[face],
                    point_m,
                })
            }
        }
    }

    /// The deepest penetration of any point of the segment `a_m`–`b_m`; `None` if the
    /// segment misses the obstacle.
    pub fn penetration_of_segment(
        &self,
        a_m: Point2<f64>,
        b_m: Point2<f64>,
    ) -> Option<Penetration> {
        let along = b_m - a_m;
        let length2 = along.norm_squared();
        match self {
            Self::Pipe { centre_m, .. } => {
                // The point of the segment closest to the centre is the deepest.
                let t = if length2 > 0.0 {
                    ((centre_m - a_m).dot(&along) / length2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                self.penetration_of_point(a_m + t * along)
            }
            Self::Boulder { min_m, max_m } => {
                // Depth is min over the four faces of a linear function of t: concave, so
                // its maximum is at an end or where two face distances are equal.
                let d0 = box_face_distances(min_m, max_m, a_m);
                let d1 = box_face_distances(min_m, max_m, b_m);
                let depth_at = |t: f64| -> f64 {
                    (0..4)
                        .map(|i| d0[i] + t * (d1[i] - d0[i]))
                        .fold(f64::INFINITY, f64::min)
                };
                let mut best_t = 0.0;
                let mut best = depth_at(0.0);
                let mut consider = |t: f64| {
                    if (0.0..=1.0).contains(&t) {
                        let d = depth_at(t);
                        if d > best {
                            best = d;
                            best_t = t;
                        }
                    }
                };
                consider(1.0);
                for i in 0..4 {
                    for j in i + 1..4 {
                        let slope = (d1[i] - d0[i]) - (d1[j] - d0[j]);
                        if slope.abs() > 1e-15 {
                            consider((d0[j] - d0[i]) / slope);
                        }
                    }
                }
                if best.is_nan() || best <= 0.0 {
                    return None;
                }
                self.penetration_of_point(a_m + best_t * along)
            }
        }
    }
}

/// Outward normals of the box faces, in the order of [`box_face_distances`]: top first,
/// so a tie pushes the tool up and out of the ground.
const BOX_FACE_NORMALS: [Vector2<f64>; 4] = [
    Vector2::new(0.0, 1.0),
    Vector2::new(-1.0, 0.0),
    Vector2::new(1.0, 0.0),
    Vector2::new(0.0, -1.0),
];

/// Signed distances of `p` inside the box's faces (top, near, far, bottom); all positive
/// inside.
fn box_face_distances(min_m: &Point2<f64>, max_m: &Point2<f64>, p: Point2<f64>) -> [f64; 4] {
    [max_m.y - p.y, p.x - min_m.x, max_m.x - p.x, p.y - min_m.y]
}

/// Compliant contact between the tool and the obstacles (DESIGN §8: a perfectly rigid
/// contact cannot be avoided by any force feedback).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactParameters {
    /// Contact stiffness, N/m, in [1e6, 1e7] (DESIGN §8: 1–10 MN/m).
    pub stiffness_n_per_m: f64,
    /// Contact damping, N·s/m, in [0, 1e7].
    pub damping_n_s_per_m: f64,
}

impl Default for ContactParameters {
    fn default() -> Self {
        Self {
            stiffness_n_per_m: DEFAULT_CONTACT_STIFFNESS_N_PER_M,
            damping_n_s_per_m: DEFAULT_CONTACT_DAMPING_N_S_PER_M,
        }
    }
}

impl ContactParameters {
    /// Checks the ranges (keys `stiffness_n_per_m`, `damping_n_s_per_m`).
    pub fn validate(&self) -> Result<(), TerrainError> {
        check_range("stiffness_n_per_m", self.stiffness_n_per_m, 1e6, 1e7, "N/m")?;
        check_range(
            "damping_n_s_per_m",
            self.damping_n_s_per_m,
            0.0,
            1e7,
            "N·s/m",
        )
    }
}

/// Contact force on the tool tip from the obstacles, N (machine frame): for each obstacle
/// the tip is inside, a spring–damper along the outward normal,
/// F = max(0, k · depth − c · (v · n)) · n (Kelvin–Voigt, clamped so the contact only
/// pushes). Zero when the tip touches nothing. Pure and allocation-free.
pub fn obstacle_contact_force(
    obstacles: &[Obstacle],
    tip_m: Point2<f64>,
    tip_velocity_m_per_s: Vector2<f64>,
    contact: &ContactParameters,
) -> Vector2<f64> {
    let mut force = Vector2::zeros();
    for obstacle in obstacles {
        if let Some(p) = obstacle.penetration_of_point(tip_m) {
            let approach = tip_velocity_m_per_s.dot(&p.normal);
            let magnitude =
                contact.stiffness_n_per_m * p.depth_m - contact.damping_n_s_per_m * approach;
            if magnitude > 0.0 {
                force += magnitude * p.normal;
            }
        }
    }
    force
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn grid() -> TerrainGrid {
        TerrainGrid {
            x_min_m: 2.0,
            x_max_m: 10.0,
            cell_m: 0.02,
            width_m: 1.5,
        }
    }

    fn close(a: f64, b: f64, tolerance: f64) -> bool {
        (a - b).abs() <= tolerance
    }

    #[test]
    fn flat_terrain_geometry() {
        let t = Terrain::flat(&grid(), -2.0).unwrap();
        assert_eq!(t.cell_count(), 400);
        assert!(close(t.x_max_m(), 10.0, 1e-12));
        assert_eq!(t.height_at_m(5.0), -2.0);
        assert_eq!(t.height_at_m(-100.0), -2.0);
        assert_eq!(t.slope_at(5.0), 0.0);
        assert_eq!(t.surface_normal_at(5.0), Vector2::new(0.0, 1.0));
        assert!(close(t.volume_m3(-3.0), 1.0 * 8.0 * 1.5, 1e-12));
        assert!(close(
            t.depth_below_surface_m(Point2::new(5.0, -2.3)),
            0.3,
            1e-12
        ));
        assert_eq!(t.profile().heights_m.len(), 400);
        let slice = t.profile_between(3.0, 3.1);
        assert_eq!(slice.heights_m.len(), 5);
        assert!(close(slice.first_centre_x_m, 3.01, 1e-12));
        assert_eq!(slice.points().count(), 5);
        assert!(t.profile_between(20.0, 30.0).heights_m.is_empty());
    }

    #[test]
    fn slope_sign_rises_away_from_the_machine() {
        let slope = 30f64.to_radians();
        let up = Terrain::sloped(&grid(), -2.0, 4.0, slope, None).unwrap();
        assert_eq!(up.height_at_m(3.0), -2.0);
        assert!(close(up.height_at_m(6.0), -2.0 + 2.0 * slope.tan(), 1e-9));
        assert!(close(up.slope_at(6.0), slope.tan(), 1e-9));
        let n = up.surface_normal_at(6.0);
        assert!(n.x < 0.0 && n.y > 0.0, "a rising bank faces the machine");
        let down = Terrain::sloped(&grid(), -2.0, 4.0, -slope, None).unwrap();
        assert!(down.height_at_m(6.0) < -2.0);
        assert!(down.slope_at(6.0) < 0.0);
        let e = Terrain::sloped(&grid(), -2.0, 4.0, 1.5, None).unwrap_err();
        assert_eq!(e.key, "slope_rad");
    }

    #[test]
    fn from_points_interpolates() {
        let points = [
            Point2::new(3.0, -2.0),
            Point2::new(5.0, -1.0),
            Point2::new(7.0, -3.0),
        ];
        let t = Terrain::from_points(&grid(), &points).unwrap();
        assert!(close(t.height_at_m(4.0), -1.5, 1e-9));
        assert!(close(t.height_at_m(6.5), -2.5, 1e-9));
        assert_eq!(t.height_at_m(2.1), -2.0);
        assert_eq!(t.height_at_m(9.0), -3.0);
        assert!(close(t.slope_at(4.0), 0.5, 1e-9));
        let e = Terrain::from_points(&grid(), &[Point2::new(3.0, 0.0), Point2::new(3.0, 1.0)])
            .unwrap_err();
        assert_eq!(e.key, "points[1].x");
        let e = Terrain::from_points(&grid(), &[Point2::new(3.0, f64::NAN)]).unwrap_err();
        assert_eq!(e.key, "points[0].z");
        assert!(Terrain::from_points(&grid(), &[]).is_err());
    }

    #[test]
    fn roughness_is_seeded_and_scaled() {
        let r = Roughness {
            rms_m: 0.03,
            correlation_length_m: 0.2,
            seed: 7,
        };
        let a = Terrain::sloped(&grid(), -2.0, 4.0, 0.0, Some(&r)).unwrap();
        let b = Terrain::sloped(&grid(), -2.0, 4.0, 0.0, Some(&r)).unwrap();
        let c =
            Terrain::sloped(&grid(), -2.0, 4.0, 0.0, Some(&Roughness { seed: 8, ..r })).unwrap();
        assert_eq!(a, b, "same seed, same surface");
        assert_ne!(a, c, "another seed, another surface");
        let n = a.cell_count() as f64;
        let mean = a.heights_m().iter().map(|z| z + 2.0).sum::<f64>() / n;
        let rms = (a
            .heights_m()
            .iter()
            .map(|z| (z + 2.0 - mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        assert!(
            close(mean, 0.0, 1e-12) && close(rms, 0.03, 1e-12),
            "{mean} {rms}"
        );
        let e = Terrain::sloped(
            &grid(),
            -2.0,
            4.0,
            0.0,
            Some(&Roughness {
                correlation_length_m: 0.001,
                ..r
            }),
        )
        .unwrap_err();
        assert_eq!(e.key, "roughness.correlation_length_m");
    }

    #[test]
    fn grid_validation_names_the_key() {
        let bad = |g: TerrainGrid| Terrain::flat(&g, -2.0).unwrap_err().key;
        assert_eq!(
            bad(TerrainGrid {
                cell_m: 0.0,
                ..grid()
            }),
            "cell_m"
        );
        assert_eq!(
            bad(TerrainGrid {
                cell_m: -0.01,
                ..grid()
            }),
            "cell_m"
        );
        assert_eq!(
            bad(TerrainGrid {
                x_max_m: 1.0,
                ..grid()
            }),
            "x_max_m"
        );
        assert_eq!(
            bad(TerrainGrid {
                x_min_m: f64::NAN,
                ..grid()
            }),
            "x_min_m"
        );
        assert_eq!(
            bad(TerrainGrid {
                width_m: 0.0,
                ..grid()
            }),
            "width_m"
        );
        assert_eq!(
            bad(TerrainGrid {
                x_max_m: 1e6,
                cell_m: 0.001,
                ..grid()
            }),
            "cell_m"
        );
        assert_eq!(
            Terrain::flat(&grid(), f64::INFINITY).unwrap_err().key,
            "ground_z_m"
        );
        let e = Terrain::flat(
            &TerrainGrid {
                cell_m: 0.0,
                ..grid()
            },
            -2.0,
        )
        .unwrap_err()
        .prefixed("terrain.");
        assert_eq!(e.key, "terrain.cell_m");
        assert!(e.to_string().contains("terrain.cell_m = 0"), "{e}");
    }

    #[test]
    fn horizontal_cut_removes_exactly_the_slab() {
        let mut t = Terrain::flat(&grid(), -2.0).unwrap();
        let before = t.volume_m3(-3.0);
        // From x = 6.005 back to x = 5.005 (toward the machine), 0.2 m deep: cells 150..=200.
        let removed = t
            .cut_below(Point2::new(6.005, -2.2), Point2::new(5.005, -2.2))
            .unwrap();
        let cells = t.heights_m().iter().filter(|z| **z < -2.0).count();
        assert_eq!(cells, 51);
        assert!(close(removed, 0.2 * 0.02 * 1.5 * 51.0, 1e-12));
        assert!(close(before - t.volume_m3(-3.0), removed, 1e-12));
        assert!(close(t.height_at_m(5.5), -2.2, 1e-12));
        // Again along the same path: nothing left to cut.
        assert_eq!(
            t.cut_below(Point2::new(6.005, -2.2), Point2::new(5.005, -2.2))
                .unwrap(),
            0.0
        );
        // Above the ground: nothing.
        assert_eq!(
            t.cut_below(Point2::new(8.0, -1.0), Point2::new(7.0, -1.5))
                .unwrap(),
            0.0
        );
        // Outside the terrain: nothing.
        assert_eq!(
            t.cut_below(Point2::new(20.0, -5.0), Point2::new(21.0, -5.0))
                .unwrap(),
            0.0
        );
    }

    #[test]
    fn vertical_plunge_lowers_its_cell() {
        let mut t = Terrain::flat(&grid(), -2.0).unwrap();
        let x = 7.005;
        let removed = t
            .cut_below(Point2::new(x, -1.5), Point2::new(x, -2.3))
            .unwrap();
        assert!(close(removed, 0.3 * 0.02 * 1.5, 1e-12));
        assert_eq!(t.heights_m().iter().filter(|z| **z < -2.0).count(), 1);
        assert!(
            t.cut_below(Point2::new(f64::NAN, 0.0), Point2::new(x, -2.3))
                .is_err()
        );
    }

    #[test]
    fn sloped_cut_follows_the_edge() {
        let mut t = Terrain::flat(&grid(), -2.0).unwrap();
        t.cut_below(Point2::new(4.0, -2.0), Point2::new(5.0, -2.5))
            .unwrap();
        // Each cell is lowered to the lowest point of the path over it.
        for p in t.profile_between(4.0, 5.0).points() {
            let path_z_at_cell_end = -2.0 - 0.5 * ((p.x + 0.01).min(5.0) - 4.0);
            assert!(close(p.y, path_z_at_cell_end, 1e-12), "{p:?}");
        }
    }

    #[test]
    fn deposit_places_the_volume() {
        let mut t = Terrain::flat(&grid(), -2.0).unwrap();
        let before = t.volume_m3(-3.0);
        let placed = t.deposit(6.0, 6.4, 0.06).unwrap();
        assert!(close(placed, 0.06, 1e-15));
        assert!(close(t.volume_m3(-3.0) - before, 0.06, 1e-12));
        assert!(close(t.height_at_m(6.2), -2.0 + 0.06 / (0.4 * 1.5), 1e-12));
        // A point deposit goes into one cell.
        let placed = t.deposit(8.003, 8.003, 0.003).unwrap();
        assert!(close(placed, 0.003, 1e-15));
        assert!(close(
            t.heights_m()[300],
            -2.0 + 0.003 / (0.02 * 1.5),
            1e-12
        ));
        // Outside the terrain: nothing placed.
        assert_eq!(t.deposit(20.0, 21.0, 1.0).unwrap(), 0.0);
        assert_eq!(
            t.deposit(6.0, 6.4, -1.0).unwrap_err().key,
            "deposit.volume_m3"
        );
    }

    #[test]
    fn pipe_penetration_and_contact() {
        let pipe = Obstacle::Pipe {
            centre_m: Point2::new(6.0, -3.0),
            radius_m: 0.2,
        };
        assert_eq!(pipe.penetration_of_point(Point2::new(6.0, -2.7)), None);
        let p = pipe.penetration_of_point(Point2::new(6.0, -2.85)).unwrap();
        assert!(close(p.depth_m, 0.05, 1e-12));
        assert!((p.normal - Vector2::new(0.0, 1.0)).norm() < 1e-12);
        // A segment passing over the pipe's top, 0.03 m into it.
        let s = pipe
            .penetration_of_segment(Point2::new(5.5, -2.83), Point2::new(6.5, -2.83))
            .unwrap();
        assert!(close(s.depth_m, 0.03, 1e-12) && close(s.point_m.x, 6.0, 1e-12));
        let contact = ContactParameters::default();
        let f =
            obstacle_contact_force(&[pipe], Point2::new(6.0, -2.85), Vector2::zeros(), &contact);
        assert!((f - Vector2::new(0.0, 5e6 * 0.05)).norm() < 1e-6);
        // Moving in adds damping; moving out fast enough never pulls.
        let f_in = obstacle_contact_force(
            &[pipe],
            Point2::new(6.0, -2.85),
            Vector2::new(0.0, -0.5),
            &contact,
        );
        assert!(close(f_in.y, 5e6 * 0.05 + 1e5 * 0.5, 1e-6));
        let f_out = obstacle_contact_force(
            &[pipe],
            Point2::new(6.0, -2.85),
            Vector2::new(0.0, 10.0),
            &contact,
        );
        assert_eq!(f_out, Vector2::zeros());
        let nan = obstacle_contact_force(
            &[pipe],
            Point2::new(f64::NAN, -2.85),
            Vector2::zeros(),
            &contact,
        );
        assert_eq!(nan, Vector2::zeros());
    }

    #[test]
    fn boulder_penetration() {
        let boulder = Obstacle::Boulder {
            min_m: Point2::new(5.0, -3.0),
            max_m: Point2::new(5.6, -2.5),
        };
        let p = boulder
            .penetration_of_point(Point2::new(5.3, -2.52))
            .unwrap();
        assert!(close(p.depth_m, 0.02, 1e-12) && p.normal == Vector2::new(0.0, 1.0));
        let p = boulder
            .penetration_of_point(Point2::new(5.59, -2.7))
            .unwrap();
        assert!(close(p.depth_m, 0.01, 1e-12) && p.normal == Vector2::new(1.0, 0.0));
        assert_eq!(boulder.penetration_of_point(Point2::new(4.9, -2.7)), None);
        // A segment dragged toward the machine through the boulder's near part.
        let s = boulder
            .penetration_of_segment(Point2::new(5.2, -2.6), Point2::new(4.8, -2.6))
            .unwrap();
        assert!(close(s.depth_m, 0.1, 1e-12), "{s:?}");
        assert!(close(s.point_m.x, 5.1, 1e-12) || close(s.point_m.x, 5.2, 1e-12));
        assert_eq!(
            boulder.penetration_of_segment(Point2::new(4.0, -2.4), Point2::new(6.0, -2.4)),
            None
        );
    }

    #[test]
    fn obstacle_placement_and_validation_name_the_key() {
        let mut t = Terrain::flat(&grid(), -2.0).unwrap();
        let pipe = Obstacle::pipe_below_surface(&t, 6.0, 0.6, 0.15).unwrap();
        assert_eq!(
            pipe,
            Obstacle::Pipe {
                centre_m: Point2::new(6.0, -2.75),
                radius_m: 0.15
            }
        );
        t.add_obstacle(pipe).unwrap();
        assert!(t.penetration_of(Point2::new(6.0, -2.62)).is_some());
        assert!(t.penetration_of(Point2::new(6.0, -2.58)).is_none());
        let key = |r: Result<Obstacle, TerrainError>| r.unwrap_err().prefixed("obstacle.").key;
        assert_eq!(
            key(Obstacle::pipe_below_surface(&t, 6.0, -0.1, 0.15)),
            "obstacle.depth_m"
        );
        assert_eq!(
            key(Obstacle::pipe_below_surface(&t, 6.0, 0.5, 0.0)),
            "obstacle.radius_m"
        );
        assert_eq!(
            key(Obstacle::pipe_below_surface(&t, f64::NAN, 0.5, 0.1)),
            "obstacle.x_m"
        );
        assert_eq!(
            key(Obstacle::boulder_below_surface(&t, 6.0, 0.5, 0.0, 0.3)),
            "obstacle.length_m"
        );
        // Outside the terrain's x range.
        let near_end = Obstacle::pipe_below_surface(&t, 9.95, 0.6, 0.15).unwrap();
        let e = t.add_obstacle(near_end).unwrap_err().prefixed("obstacle.");
        assert_eq!(e.key, "obstacle.x_m");
        assert!(e.reason.contains("inside the terrain"), "{e}");
        // Sticking out of the surface.
        let e = t
            .add_obstacle(Obstacle::Pipe {
                centre_m: Point2::new(6.0, -2.1),
                radius_m: 0.2,
            })
            .unwrap_err();
        assert_eq!(e.key, "depth_m");
        // A long boulder under a falling slope: covered at its centre, but its far end
        // pokes out of the surface.
        let mut falling = Terrain::sloped(&grid(), -2.0, 4.0, -30f64.to_radians(), None).unwrap();
        let boulder = Obstacle::boulder_below_surface(&falling, 5.0, 0.1, 2.0, 0.3).unwrap();
        let e = falling.add_obstacle(boulder).unwrap_err();
        assert_eq!(e.key, "depth_m");
        assert!(e.reason.contains("buried"), "{e}");
        assert_eq!(
            falling.obstacles().len(),
            0,
            "a rejected obstacle is not added"
        );
    }

    #[test]
    fn contact_parameters_validate() {
        ContactParameters::default().validate().unwrap();
        let e = ContactParameters {
            stiffness_n_per_m: 1e9,
            ..ContactParameters::default()
        }
        .validate()
        .unwrap_err()
        .prefixed("obstacle.");
        assert_eq!(e.key, "obstacle.stiffness_n_per_m");
    }

    /// One step of a random cut/deposit sequence.
    #[derive(Debug, Clone)]
    enum Step {
        /// Move the edge to (x, z); `vertical` keeps the previous x.
        Cut { x: f64, z: f64, vertical: bool },
        /// Deposit a volume over [x, x + length].
        Deposit { x: f64, length: f64, volume: f64 },
    }

    fn step() -> impl Strategy<Value = Step> {
        prop_oneof![
            4 => (-1.0..12.0f64, -3.5..-1.0f64, proptest::bool::weighted(0.2))
                .prop_map(|(x, z, vertical)| Step::Cut { x, z, vertical }),
            1 => (0.0..12.0f64, 0.0..1.0f64, 0.0..0.05f64)
                .prop_map(|(x, length, volume)| Step::Deposit { x, length, volume }),
        ]
    }

    proptest! {
        /// Volume changes by exactly −removed / +placed; cuts never raise and never leave a
        /// cell above the path; nothing becomes NaN.
        #[test]
        fn cut_and_deposit_conserve_volume(
            x_min in 0.0..3.0f64,
            span in 0.5..8.0f64,
            cell in 0.01..0.03f64,
            slope_deg in -35.0..35.0f64,
            rms in 0.0..0.05f64,
            seed in 0u64..1000,
            start in (0.0..10.0f64, -3.0..-1.0f64),
            steps in proptest::collection::vec(step(), 1..60),
        ) {
            let grid = TerrainGrid { x_min_m: x_min, x_max_m: x_min + span, cell_m: cell, width_m: 1.5 };
            let roughness = Roughness { rms_m: rms, correlation_length_m: 0.1, seed };
            let mut t = Terrain::sloped(&grid, -2.0, x_min + 0.3 * span, slope_deg.to_radians(), Some(&roughness)).unwrap();
            let datum = t.heights_m().iter().copied().fold(f64::INFINITY, f64::min) - 0.5;
            let initial = t.volume_m3(datum);
            let (mut total_removed, mut total_placed) = (0.0, 0.0);
            let mut edge = Point2::new(start.0, start.1);
            for s in steps {
                let before_heights = t.heights_m().to_vec();
                let before = t.volume_m3(datum);
                match s {
                    Step::Cut { x, z, vertical } => {
                        let next = Point2::new(if vertical { edge.x } else { x }, z);
                        let removed = t.cut_below(edge, next).unwrap();
                        prop_assert!(removed >= 0.0 && removed.is_finite());
                        let change = before - t.volume_m3(datum);
                        // The change is a difference of two whole volumes: their rounding
                        // (≈ 1e-16 of each) bounds it, however small the cut.
                        prop_assert!((change - removed).abs() <= 1e-9 * removed.max(1e-6) + 1e-13 * before.abs(), "{change} vs {removed}");
                        for (k, (new, old)) in t.heights_m().iter().zip(&before_heights).enumerate() {
                            prop_assert!(new.is_finite());
                            prop_assert!(new <= old, "cell {k} raised");
                            // A cell whose centre the path spans lies on or below the path.
                            let xc = t.cell_centre_x_m(k);
                            let (lo, hi) = (edge.x.min(next.x), edge.x.max(next.x));
                            if xc >= lo && xc <= hi && hi > lo {
                                let path_z = edge.y + (xc - edge.x) / (next.x - edge.x) * (next.y - edge.y);
                                prop_assert!(*new <= path_z + 1e-9, "cell {k} above the path");
                            }
                        }
                        total_removed += removed;
                        edge = next;
                    }
                    Step::Deposit { x, length, volume } => {
                        let placed = t.deposit(x, x + length, volume).unwrap();
                        prop_assert!(placed >= 0.0 && placed <= volume * (1.0 + 1e-12));
                        let change = t.volume_m3(datum) - before;
                        prop_assert!((change - placed).abs() <= 1e-9 * placed.max(1e-6) + 1e-13 * before.abs(), "{change} vs {placed}");
                        total_placed += placed;
                    }
                }
            }
            let net = t.volume_m3(datum) - initial;
            let moved = total_removed + total_placed;
            prop_assert!((net - (total_placed - total_removed)).abs() <= 1e-9 * moved.max(1e-6));
        }
    }
}
