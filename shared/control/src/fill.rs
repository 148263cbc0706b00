//! The cut's fill, followed while it is dug (issue 14): how much soil the cutting edge has
//! taken so far, from where it has been, against how much it should have taken by now.
//!
//! The force pattern alone does not fill the bucket: the force a given fill takes differs
//! with the soil (stiff clay pushes back harder for the same cut) and with the path (a
//! shallow cut up a slope feels the experts' force and still takes too little). So the
//! modulator also watches the fill.
//!
//! * [`SweptFill`] — the soil above the cutting edge's path: from ground contact, the area
//!   between the ground and the tip, counted once along the cut as the tip moves towards
//!   the machine, × the bucket's width × the medium's bank density. The ground is the
//!   profile the plan was made for (the LiDAR's, carried by the plan) put through the
//!   contact point, or without one the line through it at the plan's terrain slope. The
//!   same geometry as the plant's cut, but from what the controller knows: the measured
//!   tip, the plan's ground and the medium's handbook density, not the drawn soil.
//! * [`FillReference`] — when the fill should come in: the share of its own sweep the
//!   nominal plan has made by each time of its clock.
//!
//! * [`EdgeTrace`] — where the cutting edge has been: the ground the scanner could not see
//!   (a trench's floor behind its near wall, in the cab's shadow) is no higher than the
//!   edge's own lowest pass there, since the edge cuts the ground down to its path.
//!
//! What it is not: it does not weigh (the payload is known only at the weighing, after the
//! cut), and knows nothing of spill: past the bucket's capacity it counts on.

use exc_messages::GroundProfile;
use nalgebra::Vector2;

/// How far (m) the contact point may lie from the plan's ground profile for the profile to
/// be taken as it is: the features' fit tolerance (config/lidar-features.toml's residual,
/// config/campaign.toml's smallest plan error), ten times the LiDAR's range noise.
pub const PROFILE_TRUST_M: f64 = 0.1;

/// Cells of an [`EdgeTrace`] (m): the LiDAR profile's own cells
/// (config/lidar-features.toml `cell_m`).
pub const EDGE_TRACE_CELL_M: f64 = 0.05;

/// Where the cutting edge has been over the digging strip (machine frame): the lowest
/// height it reached in each [`EDGE_TRACE_CELL_M`] cell. The ground is cut down to the
/// edge's path, so each is a bound the ground there lies under now — except where soil
/// was put back since (spill heaped in front of a full bucket), which the bound ignores.
/// Valid while the machine stands where it dug (its frame is the ground's).
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeTrace {
    x0_m: f64,
    lowest_m: Vec<f64>,
}

impl EdgeTrace {
    /// A trace over `x0_m..x1_m` (machine frame) with nothing recorded.
    pub fn new(x0_m: f64, x1_m: f64) -> Self {
        let cells = ((x1_m - x0_m) / EDGE_TRACE_CELL_M).ceil().max(0.0) as usize;
        Self {
            x0_m,
            lowest_m: vec![f64::INFINITY; cells],
        }
    }

    fn cell(&self, x_m: f64) -> Option<usize> {
        let u = (x_m - self.x0_m) / EDGE_TRACE_CELL_M;
        (u >= 0.0 && u < self.lowest_m.len() as f64).then_some(u as usize)
    }

    /// The edge is at `tip` (x, z in m); a non-finite or off-strip tip is not recorded.
    pub fn record(&mut self, tip: Vector2<f64>) {
        if let (Some(k), true) = (self.cell(tip.x), tip.y.is_finite()) {
            self.lowest_m[k] = self.lowest_m[k].min(tip.y);
        }
    }

    /// The lowest the edge has been within a cell of `x_m` (`None` where it has not been).
    pub fn lowest_near(&self, x_m: f64) -> Option<f64> {
        let reach = [x_m - EDGE_TRACE_CELL_M, x_m, x_m + EDGE_TRACE_CELL_M];
        let lowest = reach
            .iter()
            .filter_map(|&x| self.cell(x))
            .map(|k| self.lowest_m[k])
            .fold(f64::INFINITY, f64::min);
        lowest.is_finite().then_some(lowest)
    }

    /// `profile` with each cell the scan did not see lowered to the edge's lowest pass
    /// there, where that is below it (the seen cells are the scan's as they are).
    pub fn bound(&self, profile: &GroundProfile) -> GroundProfile {
        let mut bounded = *profile;
        for (k, z) in bounded.z_m.as_mut_slice().iter_mut().enumerate() {
            if profile.observed(k) {
                continue;
            }
            let x = profile.x0_m + k as f64 * profile.step_m;
            if let Some(lowest) = self.lowest_near(x) {
                *z = z.min(lowest);
            }
        }
        bounded
    }
}

/// The ground the fill is measured from.
#[derive(Debug, Clone, PartialEq)]
enum Ground {
    /// A line through `origin` along `tangent` (depth along `normal`).
    Line {
        origin: Vector2<f64>,
        tangent: Vector2<f64>,
        normal: Vector2<f64>,
    },
    /// The profile the plan was made for, shifted by `shift_m` (depth vertical).
    Profile {
        profile: Box<GroundProfile>,
        shift_m: f64,
    },
}

/// The soil the cutting edge has swept since contact.
#[derive(Debug, Clone, PartialEq)]
pub struct SweptFill {
    ground: Ground,
    /// Furthest progress towards the machine (m: along the line's tangent, or x), so that
    /// going back over swept ground counts nothing.
    reached_m: f64,
    area_m2: f64,
}

impl SweptFill {
    /// Starts at the tip's contact point `contact` (x, z in m) on ground of `slope_rad`
    /// (rising away from the machine): the ground is the line through it.
    pub fn start(contact: Vector2<f64>, slope_rad: f64) -> Self {
        let (s, c) = slope_rad.sin_cos();
        Self {
            ground: Ground::Line {
                origin: contact,
                tangent: Vector2::new(c, s),
                normal: Vector2::new(-s, c),
            },
            reached_m: 0.0,
            area_m2: 0.0,
        }
    }

    /// Starts at `contact` on the ground `profile` describes. Where the contact is within
    /// [`PROFILE_TRUST_M`] of that ground the profile is taken as it is (contact is sensed
    /// only once the lip is a few centimetres in); farther off, the profile is wrong by
    /// that much (a plan made for ground higher or lower than it is) and is shifted to
    /// pass through the contact point: its shape, the contact's height. An empty profile
    /// is the line of [`SweptFill::start`].
    pub fn start_on(contact: Vector2<f64>, slope_rad: f64, profile: &GroundProfile) -> Self {
        let Some(z) = profile.z_at(contact.x) else {
            return Self::start(contact, slope_rad);
        };
        let off_m = contact.y - z;
        let shift_m = if off_m.abs() <= PROFILE_TRUST_M {
            0.0
        } else {
            off_m
        };
        Self::on_profile(profile, shift_m, contact.x)
    }

    /// Starts at `x_m` on `profile` raised by `shift_m`.
    fn on_profile(profile: &GroundProfile, shift_m: f64, x_m: f64) -> Self {
        Self {
            ground: Ground::Profile {
                profile: Box::new(*profile),
                shift_m,
            },
            reached_m: x_m,
            area_m2: 0.0,
        }
    }

    /// The tip is at `tip`: adds the area below the ground over the new progress towards
    /// the machine; the swept area so far (m², per metre of bucket width).
    pub fn step(&mut self, tip: Vector2<f64>) -> f64 {
        let (along, depth) = match &self.ground {
            Ground::Line {
                origin,
                tangent,
                normal,
            } => {
                let d = tip - origin;
                (d.dot(tangent), -d.dot(normal))
            }
            Ground::Profile { profile, shift_m } => {
                let ground = profile.z_at(tip.x).map_or(tip.y, |z| z + shift_m);
                (tip.x, ground - tip.y)
            }
        };
        if along < self.reached_m {
            self.area_m2 += depth.max(0.0) * (self.reached_m - along);
            self.reached_m = along;
        }
        self.area_m2
    }

    /// The swept area so far (m² per metre of width).
    pub fn area_m2(&self) -> f64 {
        self.area_m2
    }
}

/// When the fill should come in: the share of its own sweep the nominal plan has made by
/// each time of its clock, over the plan's ground (its profile, or the line through its
/// start at its terrain slope). A cut that follows its plan takes its soil at the plan's pace; so the fill due
/// at a time is the target × this share.
#[derive(Debug, Clone, PartialEq)]
pub struct FillReference {
    /// (plan time s, share ∈ [0, 1]), times increasing.
    share: Vec<(f64, f64)>,
}

impl FillReference {
    /// The reference of a path sampled as (time s, x m, z m) over ground of `slope_rad`
    /// through its first point. A path that sweeps nothing below that line (or has fewer
    /// than two samples) gives a share growing linearly with time.
    pub fn from_path(path: &[(f64, f64, f64)], slope_rad: f64) -> Self {
        Self::from_path_on(path, slope_rad, &GroundProfile::default())
    }

    /// The same over the ground `profile` describes (as the plan was told it), the line
    /// when it is empty.
    pub fn from_path_on(path: &[(f64, f64, f64)], slope_rad: f64, profile: &GroundProfile) -> Self {
        let Some(&(t0, x0, z0)) = path.first() else {
            return Self {
                share: vec![(0.0, 0.0), (1.0, 1.0)],
            };
        };
        let mut swept = match profile.z_at(x0) {
            Some(_) => SweptFill::on_profile(profile, 0.0, x0),
            None => SweptFill::start(Vector2::new(x0, z0), slope_rad),
        };
        let mut share: Vec<(f64, f64)> = path
            .iter()
            .map(|&(t, x, z)| (t, swept.step(Vector2::new(x, z))))
            .collect();
        let total = swept.area_m2();
        let t_end = path.last().map_or(t0, |p| p.0);
        if path.len() < 2 || total < 1e-6 || t_end <= t0 {
            let span = (t_end - t0).max(1e-9);
            for (t, s) in &mut share {
                *s = ((*t - t0) / span).clamp(0.0, 1.0);
            }
            if share.len() < 2 {
                share = vec![(t0, 0.0), (t0 + 1.0, 1.0)];
            }
        } else {
            for (_, s) in &mut share {
                *s /= total;
            }
        }
        Self { share }
    }

    /// The share of the fill due by plan time `t_s`, linearly interpolated, 0 before the
    /// path and 1 after it.
    pub fn share_at(&self, t_s: f64) -> f64 {
        let s = &self.share;
        let i = s.partition_point(|(t, _)| *t <= t_s);
        if i == 0 {
            return 0.0;
        }
        if i == s.len() {
            return 1.0;
        }
        let (a, b) = (s[i - 1], s[i]);
        a.1 + (b.1 - a.1) * (t_s - a.0) / (b.0 - a.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_drag_sweeps_depth_times_length_once() {
        // Contact at (8, 0) on flat ground; the tip goes 0.4 m down, then drags 2 m towards
        // the machine, then back out 0.5 m and in again over the same ground.
        let mut fill = SweptFill::start(Vector2::new(8.0, 0.0), 0.0);
        fill.step(Vector2::new(8.0, -0.4));
        for i in 1..=200 {
            fill.step(Vector2::new(8.0 - i as f64 * 0.01, -0.4));
        }
        assert!((fill.area_m2() - 0.8).abs() < 1e-9, "{}", fill.area_m2());
        fill.step(Vector2::new(6.5, -0.4));
        assert!(
            (fill.step(Vector2::new(6.0, -0.4)) - 0.8).abs() < 1e-9,
            "no second count"
        );
        // Above the ground nothing is swept.
        assert!((fill.step(Vector2::new(5.0, 0.2)) - 0.8).abs() < 1e-9);
    }

    #[test]
    fn on_a_slope_depth_is_measured_from_the_sloping_ground() {
        // Ground rising 30° away from the machine; the tip 0.3 m below it along its normal
        // moving 1 m down the slope sweeps 0.3 m².
        let slope = 30f64.to_radians();
        let (s, c) = slope.sin_cos();
        let contact = Vector2::new(8.0, 1.0);
        let mut fill = SweptFill::start(contact, slope);
        let below = |along: f64| contact + Vector2::new(c, s) * along - Vector2::new(-s, c) * 0.3;
        fill.step(below(0.0));
        for i in 1..=100 {
            fill.step(below(-(i as f64) * 0.01));
        }
        assert!((fill.area_m2() - 0.3).abs() < 1e-9, "{}", fill.area_m2());
    }

    #[test]
    fn on_a_profile_the_ground_s_knee_counts_and_a_wrong_height_is_corrected_at_contact() {
        use exc_messages::FixedVec;
        // Flat at −2 m to 6 m, then rising 30°: 0.25 m cells from 4.5 m.
        let ground = |x: f64| -2.0 + (x - 6.0f64).max(0.0) * 30f64.to_radians().tan();
        let cells: Vec<f64> = (0..27).map(|k| ground(4.5 + 0.25 * k as f64)).collect();
        let profile = GroundProfile {
            x0_m: 4.5,
            step_m: 0.25,
            z_m: FixedVec::from_slice(&cells).unwrap(),
            observed: FixedVec::default(),
        };
        // A level drag at −2.4 m from 8 m to 5 m: under the face the depth grows to
        // 0.4 + 2 tan 30° m at 8 m; area 0.4 × 3 + ½ · 2 · 2 tan 30°.
        let truth = 0.4 * 3.0 + 2.0 * 30f64.to_radians().tan();
        let drag = |fill: &mut SweptFill| {
            for i in 0..=300 {
                fill.step(Vector2::new(8.0 - i as f64 * 0.01, -2.4));
            }
            fill.area_m2()
        };
        // Contact sensed 3 cm into the face: within the trust, the profile as it is.
        let contact = Vector2::new(8.0, ground(8.0) - 0.03);
        let mut on = SweptFill::start_on(contact, 30f64.to_radians(), &profile);
        let area = drag(&mut on);
        assert!((area - truth).abs() < 0.01, "{area} vs {truth}");
        // A profile 0.3 m too low (a biased plan) is put through the contact point.
        let low: Vec<f64> = cells.iter().map(|z| z - 0.3).collect();
        let biased = GroundProfile {
            z_m: FixedVec::from_slice(&low).unwrap(),
            ..profile
        };
        let mut corrected = SweptFill::start_on(Vector2::new(8.0, ground(8.0)), 0.5, &biased);
        let area = drag(&mut corrected);
        assert!((area - truth).abs() < 0.01, "{area} vs {truth}");
        // Without a profile it is the line.
        let empty = SweptFill::start_on(contact, 0.5, &GroundProfile::default());
        assert_eq!(empty, SweptFill::start(contact, 0.5));
    }

    #[test]
    fn unseen_ground_is_bounded_by_the_edge_s_earlier_passes_and_seen_ground_is_not() {
        use exc_messages::FixedVec;
        // A trench the last cut left: its floor at −3 m from 5.5 m to 7.5 m. The scan saw
        // the surface, the floor from 6.5 m and the far wall; the near wall's shadow
        // (5.25–6.25 m) is the straight line across it.
        let truth = |x: f64| {
            if x <= 5.25 || x >= 8.5 {
                -2.0
            } else if x < 5.5 {
                -2.0 - (x - 5.25) * 4.0
            } else if x <= 7.5 {
                -3.0
            } else {
                -3.0 + (x - 7.5)
            }
        };
        let xs: Vec<f64> = (0..27).map(|k| 4.5 + 0.25 * k as f64).collect();
        let hole = |x: f64| (5.3..6.3).contains(&x);
        let scanned: Vec<f64> = xs
            .iter()
            .map(|&x| if hole(x) { -2.0 - (x - 5.25) } else { truth(x) })
            .collect();
        let seen: Vec<bool> = xs.iter().map(|&x| !hole(x)).collect();
        let profile = GroundProfile {
            x0_m: 4.5,
            step_m: 0.25,
            z_m: FixedVec::from_slice(&scanned).unwrap(),
            observed: FixedVec::from_slice(&seen).unwrap(),
        };
        // The last cut's edge: along the floor from 8.5 m to 5.5 m, then out up the wall.
        let mut trace = EdgeTrace::new(0.0, 16.0);
        for i in 0..=300 {
            let x = 8.5 - 0.01 * i as f64;
            trace.record(Vector2::new(x, truth(x)));
        }
        for i in 0..=100 {
            trace.record(Vector2::new(
                5.5 - 0.0025 * i as f64,
                -3.0 + 0.01 * i as f64,
            ));
        }
        let bounded = trace.bound(&profile);
        for (k, &x) in xs.iter().enumerate() {
            let z = bounded.z_m.as_slice()[k];
            if hole(x) {
                assert!(
                    (z - truth(x)).abs() < 0.05,
                    "unseen {x} m: {z} vs {}",
                    truth(x)
                );
            } else {
                assert_eq!(z, scanned[k], "seen {x} m kept as scanned");
            }
        }
        // This cut, 0.2 m below the floor from 8 m to 5.6 m: the scanned profile counts the
        // shadow's wedge too; the bounded one the true 0.2 m × 2.4 m and the far wall's
        // ½ · 0.5² m² above the floor.
        let drag = |ground: &GroundProfile| {
            let mut fill = SweptFill::start_on(Vector2::new(8.0, truth(8.0)), 0.0, ground);
            for i in 0..=240 {
                fill.step(Vector2::new(8.0 - 0.01 * i as f64, -3.2));
            }
            fill.area_m2()
        };
        let true_m2 = 0.2 * 2.4 + 0.5 * 0.5 * 0.5;
        assert!(
            drag(&profile) > true_m2 + 0.2,
            "scanned: {}",
            drag(&profile)
        );
        assert!(
            (drag(&bounded) - true_m2).abs() < 0.03,
            "{}",
            drag(&bounded)
        );
        // Where the edge has not been, or only above the ground, nothing changes.
        let mut above = EdgeTrace::new(0.0, 16.0);
        assert_eq!(above.bound(&profile), profile);
        for i in 0..=600 {
            above.record(Vector2::new(4.5 + 0.01 * i as f64, 0.5));
        }
        above.record(Vector2::new(f64::NAN, -9.0));
        above.record(Vector2::new(-3.0, -9.0));
        assert_eq!(above.bound(&profile), profile);
    }

    #[test]
    fn the_fill_is_due_at_the_pace_the_plan_sweeps() {
        // A plan that goes 0.4 m down over its first second (sweeping nothing: it does
        // not advance), drags 2 m at that depth over the next two and rises in the last:
        // half its sweep is due at 2 s, all of it at 3 s.
        let path: Vec<(f64, f64, f64)> = (0..=400)
            .map(|i| {
                let t = i as f64 * 0.01;
                let (x, z) = match t {
                    t if t <= 1.0 => (8.0, -0.4 * t),
                    t if t <= 3.0 => (8.0 - (t - 1.0), -0.4),
                    t => (6.0, -0.4 + 0.4 * (t - 3.0)),
                };
                (t, x, z)
            })
            .collect();
        let r = FillReference::from_path(&path, 0.0);
        assert_eq!(r.share_at(-1.0), 0.0);
        assert!(r.share_at(1.0).abs() < 1e-9);
        assert!((r.share_at(2.0) - 0.5).abs() < 0.01, "{}", r.share_at(2.0));
        assert!((r.share_at(3.0) - 1.0).abs() < 1e-9);
        assert_eq!(r.share_at(9.0), 1.0);
        // A path that never goes below its start: the fill is due evenly over its time.
        let flat: Vec<(f64, f64, f64)> = (0..=10)
            .map(|i| (i as f64, 8.0 - i as f64 * 0.1, 0.5))
            .collect();
        assert!((FillReference::from_path(&flat, 0.0).share_at(5.0) - 0.5).abs() < 1e-9);
    }
}
