//! The boom-mounted LiDAR of the simulated machine (DESIGN §1 "lidar features", §7, §8
//! "Sensors"): a point cloud of the ground in front of the machine, in the machine frame
//! (x forward, y left, z up, origin at the boom foot pin), as the `lidar-features`
//! process receives it from a real sensor.
//!
//! What is modelled: a scanning LiDAR fixed to the boom (so it pitches with the boom
//! angle θ1) whose beams fan out in the digging plane over a field of view about a
//! boresight. Each beam is cast against the terrain's height profile
//! ([`Terrain::height_at_m`]): it marches along the ray in steps of about half a cell and
//! refines the first crossing of the surface by bisection. The return is kept if it lies
//! within the maximum range; then it is lost with probability `dropout` (absorbing or
//! specular soil, dust; independent per point) and its range gets white Gaussian noise
//! along the beam. The cloud gets its width from a few parallel scan rows at lateral
//! offsets `y` across the bucket strip; the terrain is uniform across its width (the 2-D
//! model of DESIGN §8), so the rows repeat the profile with their own noise and dropouts.
//!
//! What it sees: only the soil surface. Buried obstacles (pipe, boulder) are under it and
//! invisible, as they are to a real LiDAR. Beams that hit the ground outside the
//! simulated strip `[x_min_m, x_max_m]` (under the tracks, beyond the far end) return
//! nothing, and so do beams that start below the surface. Not modelled: occlusion by the
//! arm and bucket (the consumer masks the arm with `exc_model`'s `joint_positions`), beam
//! divergence, multiple echoes, motion during a scan, a calibrated intensity.
//!
//! The mounting, field of view and beam counts of [`LidarParams::default`] are estimates
//! (no sensor is specified for the DX380LC); range, noise and dropout come from the
//! scenario's `SensorSpec` ([`LidarParams::from_spec`]).
//!
//! ```
//! use exc_plant::lidar::{LidarParams, scan};
//! use exc_plant::terrain::{Terrain, TerrainGrid};
//! use rand::SeedableRng;
//!
//! let grid = TerrainGrid { x_min_m: 2.0, x_max_m: 13.0, cell_m: 0.01, width_m: 1.5 };
//! let ground = Terrain::flat(&grid, -2.0)?;
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let (pose, points) = scan(&ground, 0.4, &LidarParams::default(), &mut rng)?;
//! assert!(points.len() > 1000);
//! assert!(points.iter().all(|p| (p.z_m + 2.0).abs() < 0.1)); // on the ground ± noise
//! let header = pose.header(Default::default()); // frame_id "machine"
//! assert_eq!(header.frame_id.as_str(), "machine");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use exc_messages::{Header, LidarPoint, Name, POINT_CLOUD_CAPACITY, PointCloudHeader};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use nalgebra::Point2;

use crate::base::MachinePose;
use crate::scenario::SensorSpec;
use crate::terrain::Terrain;

/// `frame_id` of the clouds this module makes: the machine frame.
pub const FRAME_ID: &str = "machine";

/// The ray march starts this far above the highest terrain cell, m, so that its first
/// sample is strictly above the surface.
const MARCH_START_ABOVE_TERRAIN_M: f64 = 0.01;
/// Bisection steps refining a surface crossing: the bracket of ≤ 0.71 cell shrinks by
/// 2^30, to below 1e-10 m.
const BISECTION_STEPS: usize = 30;
/// Longest range accepted, m (the scenario allows up to 200 m).
const MAX_RANGE_LIMIT_M: f64 = 1000.0;

/// A LiDAR parameter out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LidarError {
    /// A [`LidarParams`] field is out of range.
    #[error("lidar.{key} = {value}: {reason}")]
    Param {
        /// The field.
        key: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range.
        reason: &'static str,
    },
    /// The boom angle is NaN or infinite.
    #[error("boom angle {0} rad is not finite")]
    BoomAngle(f64),
}

/// The LiDAR's mounting, scan pattern and imperfections.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarParams {
    /// Sensor origin along the boom's chord (foot pin → arm pin) from the foot pin, m.
    /// Default 2.0 (estimate: on the boom's upper face, clear of the cylinders' heads).
    pub mount_along_m: f64,
    /// Sensor origin across the chord (90° counter-clockwise, "up" for a level boom), m.
    /// Default 0.6 (estimate: on top of a boom ≈ 1 m deep whose chord runs low in it).
    pub mount_across_m: f64,
    /// Boresight pitch relative to the boom chord, rad (negative: looking down).
    /// Default −1.0 (estimate: at θ1 ≈ 0.4 rad, the boom of a scan before the cycle,
    /// the boresight points 34° below the horizon, at the middle of the digging area).
    pub boresight_pitch_rad: f64,
    /// Full field of view in the digging plane, centred on the boresight, rad, (0, π].
    /// Default 1.0 (57°; estimate: from flat ground 3 m ahead of the foot pin out to the
    /// end of a 13 m strip at θ1 ≈ 0.4 rad).
    pub field_of_view_rad: f64,
    /// Beams per row, evenly spaced over the field of view. Default 512 (0.11° apart,
    /// like a line scanner's 0.1–0.25°; estimate).
    pub beams_per_row: usize,
    /// Lateral offsets of the parallel scan rows, m (y, left positive). Default
    /// [−0.6, −0.3, 0, 0.3, 0.6]: five rows across the 1.5 m bucket strip (estimate).
    pub row_offsets_m: Vec<f64>,
    /// Maximum range, m (scenario `sensors.lidar_range_m`; default 30).
    pub max_range_m: f64,
    /// Range noise along the beam, one sigma, m (`sensors.lidar_noise_m`; default 0.01).
    pub range_noise_m: f64,
    /// Fraction of returns lost, [0, 1) (`sensors.lidar_dropout`; default 0.02).
    pub dropout: f64,
}

impl Default for LidarParams {
    fn default() -> Self {
        Self {
            mount_along_m: 2.0,
            mount_across_m: 0.6,
            boresight_pitch_rad: -1.0,
            field_of_view_rad: 1.0,
            beams_per_row: 512,
            row_offsets_m: vec![-0.6, -0.3, 0.0, 0.3, 0.6],
            max_range_m: 30.0,
            range_noise_m: 0.01,
            dropout: 0.02,
        }
    }
}

impl LidarParams {
    /// The default mounting and scan pattern with the range, noise and dropout of a
    /// scenario's sensor spec.
    pub fn from_spec(spec: &SensorSpec) -> Self {
        Self {
            max_range_m: spec.lidar_range_m,
            range_noise_m: spec.lidar_noise_m,
            dropout: spec.lidar_dropout,
            ..Self::default()
        }
    }

    /// Most points one scan gives: beams per row × rows.
    pub fn points_per_scan(&self) -> usize {
        self.beams_per_row.saturating_mul(self.row_offsets_m.len())
    }

    /// Checks every field; the error names the first one out of range.
    pub fn validate(&self) -> Result<(), LidarError> {
        let param = |key, value, reason| Err(LidarError::Param { key, value, reason });
        let within = |v: f64, lo: f64, hi: f64| v.is_finite() && lo <= v && v <= hi;
        if !within(self.mount_along_m, -30.0, 30.0) {
            return param(
                "mount_along_m",
                self.mount_along_m,
                "must be in [-30, 30] m",
            );
        }
        if !within(self.mount_across_m, -30.0, 30.0) {
            return param(
                "mount_across_m",
                self.mount_across_m,
                "must be in [-30, 30] m",
            );
        }
        if !within(
            self.boresight_pitch_rad,
            -std::f64::consts::PI,
            std::f64::consts::PI,
        ) {
            return param(
                "boresight_pitch_rad",
                self.boresight_pitch_rad,
                "must be in [-pi, pi] rad",
            );
        }
        if !(within(self.field_of_view_rad, 0.0, std::f64::consts::PI)
            && self.field_of_view_rad > 0.0)
        {
            return param(
                "field_of_view_rad",
                self.field_of_view_rad,
                "must be in (0, pi] rad",
            );
        }
        if self.beams_per_row == 0 {
            return param("beams_per_row", 0.0, "must be at least 1");
        }
        if self.row_offsets_m.is_empty() {
            return param("row_offsets_m", 0.0, "needs at least one row");
        }
        if let Some(&y) = self
            .row_offsets_m
            .iter()
            .find(|y| !within(**y, -10.0, 10.0))
        {
            return param("row_offsets_m", y, "each must be in [-10, 10] m");
        }
        if self.points_per_scan() > POINT_CLOUD_CAPACITY {
            return param(
                "beams_per_row",
                self.points_per_scan() as f64,
                "beams_per_row x rows must be at most POINT_CLOUD_CAPACITY (8192)",
            );
        }
        if !(within(self.max_range_m, 0.0, MAX_RANGE_LIMIT_M) && self.max_range_m > 0.0) {
            return param("max_range_m", self.max_range_m, "must be in (0, 1000] m");
        }
        if !within(self.range_noise_m, 0.0, 1.0) {
            return param("range_noise_m", self.range_noise_m, "must be in [0, 1] m");
        }
        if !(within(self.dropout, 0.0, 1.0) && self.dropout < 1.0) {
            return param("dropout", self.dropout, "must be in [0, 1)");
        }
        Ok(())
    }
}

/// Where the sensor is in the machine frame for one scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarPose {
    /// Sensor origin, forward, m.
    pub sensor_x_m: f64,
    /// Sensor origin, up, m.
    pub sensor_z_m: f64,
    /// Boresight pitch from the machine's horizontal, rad (nose down negative).
    pub sensor_pitch_rad: f64,
}

impl LidarPose {
    /// The cloud's header with this pose and `frame_id` [`FRAME_ID`]; `header` (sequence,
    /// stamp, source) is the caller's.
    pub fn header(&self, header: Header) -> PointCloudHeader {
        PointCloudHeader {
            header,
            frame_id: Name::new(FRAME_ID),
            sensor_x_m: self.sensor_x_m,
            sensor_z_m: self.sensor_z_m,
            sensor_pitch_rad: self.sensor_pitch_rad,
        }
    }
}

/// The sensor's pose in the machine frame at boom angle `boom_angle_rad` (θ1 of
/// DESIGN §3).
pub fn sensor_pose(boom_angle_rad: f64, params: &LidarParams) -> LidarPose {
    let (sin, cos) = boom_angle_rad.sin_cos();
    LidarPose {
        sensor_x_m: params.mount_along_m * cos - params.mount_across_m * sin,
        sensor_z_m: params.mount_along_m * sin + params.mount_across_m * cos,
        sensor_pitch_rad: boom_angle_rad + params.boresight_pitch_rad,
    }
}

/// One scan of `terrain` at boom angle `boom_angle_rad`, as a new vector. See
/// [`scan_into`], which reuses the caller's vector.
pub fn scan<R: Rng + ?Sized>(
    terrain: &Terrain,
    boom_angle_rad: f64,
    params: &LidarParams,
    rng: &mut R,
) -> Result<(LidarPose, Vec<LidarPoint>), LidarError> {
    let mut points = Vec::with_capacity(params.points_per_scan().min(POINT_CLOUD_CAPACITY));
    let pose = scan_into(terrain, boom_angle_rad, params, rng, &mut points)?;
    Ok((pose, points))
}

/// One scan of `terrain` at boom angle `boom_angle_rad`: replaces the contents of
/// `points` with the returns (machine frame; ordered by beam, near edge of the field of
/// view first, then by row) and returns the sensor's pose for the cloud's header.
///
/// At most [`LidarParams::points_per_scan`] ≤ [`POINT_CLOUD_CAPACITY`] points, all
/// finite, each within `max_range_m` of the sensor (in the scan plane), with `intensity`
/// in [0, 1]: |cos| of the incidence angle, fading by half towards the maximum range
/// (illustrative, not a calibrated reflectivity). Allocates only if `points` has less
/// capacity than that. Random draws (dropout, noise) come from `rng`, in a fixed order.
pub fn scan_into<R: Rng + ?Sized>(
    terrain: &Terrain,
    boom_angle_rad: f64,
    params: &LidarParams,
    rng: &mut R,
    points: &mut Vec<LidarPoint>,
) -> Result<LidarPose, LidarError> {
    scan_from(
        terrain,
        &MachinePose::default(),
        boom_angle_rad,
        params,
        rng,
        points,
    )
}

/// [`scan_into`] from a machine whose base has slid or pitched (`machine`): the rays leave
/// the sensor where the boom carries it in the world, and the returns are reported in the
/// machine frame, as a sensor on the machine measures them.
pub fn scan_from<R: Rng + ?Sized>(
    terrain: &Terrain,
    machine: &MachinePose,
    boom_angle_rad: f64,
    params: &LidarParams,
    rng: &mut R,
    points: &mut Vec<LidarPoint>,
) -> Result<LidarPose, LidarError> {
    params.validate()?;
    if !boom_angle_rad.is_finite() {
        return Err(LidarError::BoomAngle(boom_angle_rad));
    }
    points.clear();
    points.reserve(params.points_per_scan());
    let pose = sensor_pose(boom_angle_rad, params);
    let bounds = SurfaceBounds::of(terrain);
    let beams = params.beams_per_row;
    for beam in 0..beams {
        let u = if beams == 1 {
            0.5
        } else {
            beam as f64 / (beams - 1) as f64
        };
        let pitch_rad =
            pose.sensor_pitch_rad + (u - 0.5) * params.field_of_view_rad + machine.pitch_rad;
        let (dz, dx) = pitch_rad.sin_cos();
        let origin = machine.to_world(Point2::new(pose.sensor_x_m, pose.sensor_z_m));
        let ray = Ray {
            origin_x_m: origin.x,
            origin_z_m: origin.y,
            dx,
            dz,
        };
        let Some(range_m) = ray.cast(terrain, params.max_range_m, &bounds) else {
            continue;
        };
        let normal = terrain.surface_normal_at(ray.x_at(range_m));
        let cos_incidence = (dx * normal.x + dz * normal.y).abs();
        for &y_m in &params.row_offsets_m {
            if params.dropout > 0.0 && rng.random::<f64>() < params.dropout {
                continue;
            }
            let noise: f64 = rng.sample(StandardNormal);
            let measured_m = range_m + params.range_noise_m * noise;
            if !(measured_m > 0.0 && measured_m <= params.max_range_m) {
                continue;
            }
            let intensity =
                (cos_incidence * (1.0 - 0.5 * measured_m / params.max_range_m)).clamp(0.0, 1.0);
            let hit = machine.to_machine(Point2::new(ray.x_at(measured_m), ray.z_at(measured_m)));
            let point = LidarPoint {
                x_m: hit.x as f32,
                y_m: y_m as f32,
                z_m: hit.y as f32,
                intensity: intensity as f32,
            };
            let finite = [point.x_m, point.y_m, point.z_m, point.intensity]
                .iter()
                .all(|v| v.is_finite());
            if finite {
                points.push(point);
            }
        }
    }
    Ok(pose)
}

/// What a ray march may assume about the whole surface, computed once per scan.
#[derive(Debug, Clone, Copy)]
struct SurfaceBounds {
    /// Above every cell (by [`MARCH_START_ABOVE_TERRAIN_M`]), m.
    z_top_m: f64,
    /// Steepest |dz/dx| between neighbouring cells: the surface is Lipschitz with it.
    max_slope: f64,
}

impl SurfaceBounds {
    fn of(terrain: &Terrain) -> Self {
        let heights = terrain.heights_m();
        let z_top_m = heights.iter().fold(f64::NEG_INFINITY, |top, &z| top.max(z));
        let max_rise = heights
            .windows(2)
            .fold(0.0_f64, |rise, w| rise.max((w[1] - w[0]).abs()));
        Self {
            z_top_m: z_top_m + MARCH_START_ABOVE_TERRAIN_M,
            max_slope: max_rise / terrain.cell_m(),
        }
    }
}

/// A beam in the digging plane: origin and unit direction.
#[derive(Debug, Clone, Copy)]
struct Ray {
    origin_x_m: f64,
    origin_z_m: f64,
    dx: f64,
    dz: f64,
}

impl Ray {
    fn x_at(&self, s_m: f64) -> f64 {
        self.origin_x_m + s_m * self.dx
    }

    fn z_at(&self, s_m: f64) -> f64 {
        self.origin_z_m + s_m * self.dz
    }

    /// Height of the ray above the surface at distance `s_m` (negative: below).
    fn gap_m(&self, terrain: &Terrain, s_m: f64) -> f64 {
        self.z_at(s_m) - terrain.height_at_m(self.x_at(s_m))
    }

    /// Distance to the first crossing of the surface over the strip within `max_range_m`,
    /// or `None`.
    fn cast(&self, terrain: &Terrain, max_range_m: f64, bounds: &SurfaceBounds) -> Option<f64> {
        let z_top_m = bounds.z_top_m;
        // The part of the ray over the strip [x_min, x_max].
        let (x_lo, x_hi) = (terrain.x_min_m(), terrain.x_max_m());
        let (mut s_start, mut s_end) = (0.0_f64, max_range_m);
        if self.dx.abs() < 1e-12 {
            if !(x_lo..=x_hi).contains(&self.origin_x_m) {
                return None;
            }
        } else {
            let a = (x_lo - self.origin_x_m) / self.dx;
            let b = (x_hi - self.origin_x_m) / self.dx;
            s_start = s_start.max(a.min(b));
            s_end = s_end.min(a.max(b));
        }
        // Above the highest cell nothing is hit: start where the ray comes down to it.
        if self.origin_z_m > z_top_m {
            if self.dz >= 0.0 {
                return None;
            }
            s_start = s_start.max((self.origin_z_m - z_top_m) / -self.dz);
        }
        // NaN-safe: a NaN bound (cannot arise from a validated range) also gives None.
        if s_start.partial_cmp(&s_end).is_none_or(|o| o.is_gt()) {
            return None;
        }
        // Entering the strip below the surface: the beam hit the ground before the strip
        // (under the machine) or starts inside the soil. Either way, no return.
        let mut s_above = s_start;
        let mut gap_m = self.gap_m(terrain, s_above);
        if gap_m <= 0.0 {
            return None;
        }
        // About half a cell per step in x and in z (at most 0.71 cell along the ray);
        // the surface is linear between cell centres, so a step cannot jump over it
        // except at a peak narrower than the step. Far above the surface the step grows
        // to what cannot reach it: the gap shrinks at most at |dz| + max_slope·|dx| per
        // metre of ray (the surface is Lipschitz), so the march stays exact and
        // ranges of tens of metres cost tens of steps, not thousands.
        let min_step_m = 0.5 * terrain.cell_m() / self.dx.abs().max(self.dz.abs());
        let closing_rate = self.dz.abs() + bounds.max_slope * self.dx.abs();
        loop {
            let safe_step_m = if closing_rate > 0.0 {
                gap_m / closing_rate
            } else {
                f64::INFINITY
            };
            let s = (s_above + min_step_m.max(safe_step_m)).min(s_end);
            gap_m = self.gap_m(terrain, s);
            if gap_m <= 0.0 {
                return Some(self.bisect(terrain, s_above, s));
            }
            if s >= s_end {
                return None;
            }
            s_above = s;
        }
    }

    /// Refines a crossing between `above` (ray over the surface) and `below`.
    fn bisect(&self, terrain: &Terrain, mut above: f64, mut below: f64) -> f64 {
        for _ in 0..BISECTION_STEPS {
            let mid = 0.5 * (above + below);
            if self.gap_m(terrain, mid) > 0.0 {
                above = mid;
            } else {
                below = mid;
            }
        }
        0.5 * (above + below)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::terrain::{Obstacle, Roughness, TerrainGrid};
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The boom of a scan before the cycle (the tip raised in front of the machine).
    const BOOM_RAD: f64 = 0.4;

    fn grid() -> TerrainGrid {
        TerrainGrid {
            x_min_m: 2.0,
            x_max_m: 13.0,
            cell_m: 0.01,
            width_m: 1.5,
        }
    }

    fn params(noise_m: f64, dropout: f64) -> LidarParams {
        LidarParams {
            range_noise_m: noise_m,
            dropout,
            ..LidarParams::default()
        }
    }

    fn rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    fn median(values: &mut [f64]) -> f64 {
        values.sort_by(f64::total_cmp);
        let n = values.len();
        if n % 2 == 1 {
            values[n / 2]
        } else {
            0.5 * (values[n / 2 - 1] + values[n / 2])
        }
    }

    /// The profile from the cloud: per x bin of `bin_m` with at least 5 points, the
    /// median x and the median z.
    fn profile(points: &[LidarPoint], bin_m: f64) -> Vec<(f64, f64)> {
        let mut bins: std::collections::BTreeMap<i64, (Vec<f64>, Vec<f64>)> = Default::default();
        for p in points {
            let bin = bins
                .entry((f64::from(p.x_m) / bin_m).floor() as i64)
                .or_default();
            bin.0.push(f64::from(p.x_m));
            bin.1.push(f64::from(p.z_m));
        }
        bins.into_values()
            .filter(|(x, _)| x.len() >= 5)
            .map(|(mut x, mut z)| (median(&mut x), median(&mut z)))
            .collect()
    }

    fn check_profile(terrain: &Terrain, points: &[LidarPoint], sigma_m: f64) {
        let bins = profile(points, 0.25);
        assert!(bins.len() > 20, "only {} bins", bins.len());
        for (x, z) in bins {
            let error = z - terrain.height_at_m(x);
            assert!(
                error.abs() <= 3.0 * sigma_m,
                "x {x:.2}: z {z:.4}, error {error:.4}"
            );
        }
    }

    #[test]
    fn sensor_pose_follows_the_boom() {
        let p = LidarParams::default();
        let level = sensor_pose(0.0, &p);
        assert_eq!((level.sensor_x_m, level.sensor_z_m), (2.0, 0.6));
        assert_eq!(level.sensor_pitch_rad, -1.0);
        let up = sensor_pose(std::f64::consts::FRAC_PI_2, &p);
        assert!((up.sensor_x_m + 0.6).abs() < 1e-12 && (up.sensor_z_m - 2.0).abs() < 1e-12);
        let header = up.header(Header::default());
        assert_eq!(header.frame_id.as_str(), FRAME_ID);
        assert_eq!(header.sensor_pitch_rad, up.sensor_pitch_rad);
    }

    #[test]
    fn a_slid_and_pitched_machine_sees_the_ground_from_where_it_is() {
        let slope = Terrain::sloped(&grid(), -2.0, 6.0, 30f64.to_radians(), None).expect("terrain");
        let machine = MachinePose {
            slide_m: 0.5,
            pitch_rad: 0.02,
            pivot_m: Point2::new(1.35, -2.0),
        };
        let mut points = Vec::new();
        scan_from(
            &slope,
            &machine,
            BOOM_RAD,
            &params(0.0, 0.0),
            &mut rng(1),
            &mut points,
        )
        .expect("scan");
        assert!(points.len() > 2000, "{} points", points.len());
        for p in &points {
            // Reported in the machine frame: back in the world they lie on the surface.
            let world = machine.to_world(Point2::new(f64::from(p.x_m), f64::from(p.z_m)));
            let error = world.y - slope.height_at_m(world.x);
            assert!(error.abs() < 1e-4, "{p:?}: {error}");
        }
        // The slope's foot 0.5 m nearer than a standing machine sees it.
        let foot = points
            .iter()
            .filter(|p| f64::from(p.z_m) > -2.0 + 0.05 - 0.02 * (f64::from(p.x_m) - 1.35))
            .map(|p| f64::from(p.x_m))
            .fold(f64::INFINITY, f64::min);
        assert!((foot - 5.5).abs() < 0.2, "{foot}");
    }

    #[test]
    fn noise_free_points_lie_on_the_surface() {
        let flat = Terrain::flat(&grid(), -2.0).expect("terrain");
        let slope = Terrain::sloped(&grid(), -2.0, 6.0, 30f64.to_radians(), None).expect("terrain");
        for terrain in [&flat, &slope] {
            let (_, points) =
                scan(terrain, BOOM_RAD, &params(0.0, 0.0), &mut rng(1)).expect("scan");
            assert!(points.len() > 2000, "{} points", points.len());
            for p in &points {
                let error = f64::from(p.z_m) - terrain.height_at_m(f64::from(p.x_m));
                assert!(error.abs() < 1e-4, "{p:?}: {error}");
            }
        }
    }

    #[test]
    fn flat_ground_profile_is_recovered_and_covers_the_digging_area() {
        let terrain = Terrain::flat(&grid(), -2.0).expect("terrain");
        let (pose, points) =
            scan(&terrain, BOOM_RAD, &params(0.01, 0.0), &mut rng(2)).expect("scan");
        check_profile(&terrain, &points, 0.01);
        let x_near = points.iter().map(|p| p.x_m).fold(f32::INFINITY, f32::min);
        let x_far = points
            .iter()
            .map(|p| p.x_m)
            .fold(f32::NEG_INFINITY, f32::max);
        // The taught cycles dig between x ≈ 4.9 and 8.5 m.
        assert!(x_near < 4.0 && x_far > 11.0, "sees {x_near}..{x_far} m");
        assert!(pose.sensor_z_m > 1.0);
        let ys: std::collections::BTreeSet<i32> = points
            .iter()
            .map(|p| (p.y_m * 10.0).round() as i32)
            .collect();
        assert_eq!(ys.len(), 5, "five rows across the strip");
    }

    #[test]
    fn thirty_degree_slope_profile_is_recovered() {
        let terrain =
            Terrain::sloped(&grid(), -2.0, 6.0, 30f64.to_radians(), None).expect("terrain");
        let (_, points) = scan(&terrain, BOOM_RAD, &params(0.01, 0.0), &mut rng(3)).expect("scan");
        check_profile(&terrain, &points, 0.01);
        // The face itself is seen, not only the flat before it.
        assert!(points.iter().filter(|p| p.x_m > 7.0).count() > 500);
    }

    #[test]
    fn half_dropout_loses_about_half_the_points() {
        let terrain = Terrain::flat(&grid(), -2.0).expect("terrain");
        let (_, all) = scan(&terrain, BOOM_RAD, &params(0.0, 0.0), &mut rng(4)).expect("scan");
        let (_, kept) = scan(&terrain, BOOM_RAD, &params(0.0, 0.5), &mut rng(5)).expect("scan");
        let n = all.len() as f64;
        let k = kept.len() as f64;
        // Binomial(n, 0.5): sd = √n / 2; allow 4 sd.
        assert!((k - 0.5 * n).abs() <= 4.0 * n.sqrt() / 2.0, "{k} of {n}");
    }

    #[test]
    fn nothing_beyond_the_maximum_range() {
        let terrain = Terrain::flat(&grid(), -2.0).expect("terrain");
        // The ground is ≥ 3 m below the sensor at this boom angle.
        let short = LidarParams {
            max_range_m: 2.5,
            ..params(0.01, 0.0)
        };
        let (_, points) = scan(&terrain, BOOM_RAD, &short, &mut rng(6)).expect("scan");
        assert!(points.is_empty(), "{} points", points.len());
        let medium = LidarParams {
            max_range_m: 6.0,
            ..params(0.05, 0.0)
        };
        let (pose, points) = scan(&terrain, BOOM_RAD, &medium, &mut rng(7)).expect("scan");
        assert!(!points.is_empty());
        for p in &points {
            let range = f64::from(p.x_m - pose.sensor_x_m as f32)
                .hypot(f64::from(p.z_m - pose.sensor_z_m as f32));
            assert!(range <= 6.0 + 1e-4, "{range}");
        }
    }

    #[test]
    fn buried_obstacles_are_invisible() {
        let plain = Terrain::flat(&grid(), -2.0).expect("terrain");
        let mut with_pipe = plain.clone();
        let pipe = Obstacle::pipe_below_surface(&with_pipe, 6.5, 0.35, 0.15).expect("pipe");
        with_pipe.add_obstacle(pipe).expect("buried");
        let p = params(0.01, 0.02);
        let (_, a) = scan(&plain, BOOM_RAD, &p, &mut rng(8)).expect("scan");
        let (_, b) = scan(&with_pipe, BOOM_RAD, &p, &mut rng(8)).expect("scan");
        assert_eq!(a, b);
    }

    #[test]
    fn looking_at_the_sky_or_from_inside_the_soil_gives_nothing() {
        let terrain = Terrain::flat(&grid(), -2.0).expect("terrain");
        // Boresight 1.0 rad above the horizon, field ±0.5 rad: every beam points up.
        let (_, sky) = scan(&terrain, 2.0, &params(0.01, 0.0), &mut rng(9)).expect("scan");
        assert!(sky.is_empty());
        let buried = Terrain::flat(&grid(), 5.0).expect("terrain");
        let (_, inside) = scan(&buried, BOOM_RAD, &params(0.01, 0.0), &mut rng(9)).expect("scan");
        assert!(inside.is_empty());
    }

    #[test]
    fn same_seed_same_cloud_and_the_vector_is_reused() {
        let terrain = Terrain::flat(&grid(), -2.0).expect("terrain");
        let p = LidarParams::default();
        let (_, a) = scan(&terrain, BOOM_RAD, &p, &mut rng(10)).expect("scan");
        let mut b = Vec::with_capacity(p.points_per_scan());
        let capacity = b.capacity();
        scan_into(&terrain, BOOM_RAD, &p, &mut rng(10), &mut b).expect("scan");
        assert_eq!(a, b);
        assert_eq!(b.capacity(), capacity, "no reallocation");
        let (_, c) = scan(&terrain, BOOM_RAD, &p, &mut rng(11)).expect("scan");
        assert_ne!(a, c);
    }

    #[test]
    fn bad_parameters_are_refused_by_name() {
        let terrain = Terrain::flat(&grid(), -2.0).expect("terrain");
        let cases = [
            (
                LidarParams {
                    beams_per_row: 0,
                    ..LidarParams::default()
                },
                "beams_per_row",
            ),
            (
                LidarParams {
                    beams_per_row: 2000,
                    ..LidarParams::default()
                },
                "beams_per_row",
            ),
            (
                LidarParams {
                    dropout: 1.0,
                    ..LidarParams::default()
                },
                "dropout",
            ),
            (
                LidarParams {
                    range_noise_m: -0.01,
                    ..LidarParams::default()
                },
                "range_noise_m",
            ),
            (
                LidarParams {
                    row_offsets_m: vec![0.0, f64::NAN],
                    ..LidarParams::default()
                },
                "row_offsets_m",
            ),
            (
                LidarParams {
                    field_of_view_rad: 0.0,
                    ..LidarParams::default()
                },
                "field_of_view_rad",
            ),
        ];
        for (p, expected) in cases {
            match scan(&terrain, BOOM_RAD, &p, &mut rng(1)) {
                Err(LidarError::Param { key, .. }) => assert_eq!(key, expected),
                other => panic!("{expected}: {other:?}"),
            }
        }
        assert!(matches!(
            scan(&terrain, f64::NAN, &LidarParams::default(), &mut rng(1)),
            Err(LidarError::BoomAngle(a)) if a.is_nan()
        ));
    }

    #[test]
    fn spec_sets_range_noise_and_dropout() {
        let spec = crate::scenario::Scenario::default().sensors;
        let p = LidarParams::from_spec(&spec);
        assert_eq!(
            (p.max_range_m, p.range_noise_m, p.dropout),
            (spec.lidar_range_m, spec.lidar_noise_m, spec.lidar_dropout)
        );
        assert!(p.validate().is_ok());
        assert!(p.points_per_scan() <= POINT_CLOUD_CAPACITY);
    }

    #[test]
    fn accelerated_march_finds_the_same_hits_as_half_cell_steps() {
        let roughness = Roughness::with_rms(0.05, 3);
        let terrain = Terrain::sloped(&grid(), -2.0, 5.0, 0.5, Some(&roughness)).expect("terrain");
        let fast = SurfaceBounds::of(&terrain);
        // A huge slope bound makes every step the half-cell minimum.
        let plain = SurfaceBounds {
            max_slope: 1e12,
            ..fast
        };
        let mut hits = 0;
        for boom_rad in [0.0, 0.4, 0.8] {
            let pose = sensor_pose(boom_rad, &LidarParams::default());
            for beam in 0..200 {
                let pitch_rad = pose.sensor_pitch_rad - 0.5 + f64::from(beam) / 199.0;
                let (dz, dx) = pitch_rad.sin_cos();
                let ray = Ray {
                    origin_x_m: pose.sensor_x_m,
                    origin_z_m: pose.sensor_z_m,
                    dx,
                    dz,
                };
                let a = ray.cast(&terrain, 30.0, &fast);
                let b = ray.cast(&terrain, 30.0, &plain);
                match (a, b) {
                    (Some(a), Some(b)) => {
                        assert!(
                            (a - b).abs() < 1e-6,
                            "boom {boom_rad}, beam {beam}: {a} vs {b}"
                        );
                        hits += 1;
                    }
                    (None, None) => {}
                    _ => panic!("boom {boom_rad}, beam {beam}: {a:?} vs {b:?}"),
                }
            }
        }
        assert!(hits > 400, "{hits} hits");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// Any boom angle over any plausible terrain: finite points, inside the range,
        /// on the rows, with intensity in [0, 1], never more than the capacity.
        #[test]
        fn clouds_are_always_well_formed(
            boom_rad in -std::f64::consts::PI..std::f64::consts::PI,
            ground_z_m in -3.0..-1.0f64,
            slope_rad in -0.7..0.7f64,
            slope_start_x_m in 2.0..12.0f64,
            rms_m in 0.0..0.1f64,
            noise_m in 0.0..0.1f64,
            dropout in 0.0..0.9f64,
            max_range_m in 1.0..40.0f64,
            seed in any::<u64>(),
        ) {
            let roughness = Roughness::with_rms(rms_m, seed);
            let terrain = Terrain::sloped(&grid(), ground_z_m, slope_start_x_m, slope_rad, Some(&roughness))
                .expect("terrain");
            let p = LidarParams { max_range_m, range_noise_m: noise_m, dropout, ..LidarParams::default() };
            let (pose, points) = scan(&terrain, boom_rad, &p, &mut rng(seed)).expect("scan");
            prop_assert!(pose.sensor_x_m.is_finite() && pose.sensor_z_m.is_finite());
            prop_assert!(points.len() <= p.points_per_scan());
            prop_assert!(points.len() <= POINT_CLOUD_CAPACITY);
            for q in &points {
                prop_assert!(q.x_m.is_finite() && q.y_m.is_finite() && q.z_m.is_finite());
                prop_assert!((0.0..=1.0).contains(&q.intensity));
                prop_assert!(p.row_offsets_m.iter().any(|&y| y as f32 == q.y_m));
                let range = (f64::from(q.x_m) - pose.sensor_x_m).hypot(f64::from(q.z_m) - pose.sensor_z_m);
                prop_assert!(range <= max_range_m + 1e-4, "range {}", range);
            }
        }
    }
}
