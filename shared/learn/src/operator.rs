//! A simulated operator: how an expert, a semi-expert or a novice moves the bucket tip
//! through one digging cycle, and how they react to the load on the way (thesis §3.1).
//!
//! The cycle is drawn per operator class: the digging time (ground contact → tip 0.5 m
//! above the ground) and its spread from Table 3.2; depth, entry point and cut length are
//! estimates for this machine class, chosen so that the payload lands near the table's
//! 3.9–4.1 t. The path follows the ground the operator sees before the cycle (a human
//! sees the terrain): it enters at the surface, drags at the chosen depth below it, curls
//! and lifts out. On the way the operator feels the load (Table 3.1, answers 4 and 6:
//! "lift or lower the boom", "reduce load for durability"): above their force threshold
//! they lift the path, below their lower threshold they lower it, with their reaction lag.

use exc_model::TipPose;
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// The three operator classes of the thesis's data (Table 3.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum OperatorClass {
    /// > 20 years: steady, short cycles, low force.
    Expert,
    /// > 10 years.
    Semi,
    /// An engineer who operates now and then.
    Novice,
}

impl OperatorClass {
    /// Every class, in the order of the table.
    pub const ALL: [OperatorClass; 3] = [Self::Expert, Self::Semi, Self::Novice];

    /// `expert`, `semi`, `novice` (the names on the command line and in the logs).
    pub fn name(self) -> &'static str {
        match self {
            Self::Expert => "expert",
            Self::Semi => "semi",
            Self::Novice => "novice",
        }
    }

    /// The class named `name`, or an error listing the names.
    pub fn parse(name: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == name)
            .ok_or_else(|| format!("unknown operator '{name}' (expert, semi, novice)"))
    }

    /// The class's habits.
    pub fn habits(self) -> Habits {
        match self {
            // Cycle times: thesis Table 3.2 (μ, σ). The rest: estimates (see Habits).
            Self::Expert => Habits {
                dig_s: (6.19, 0.77),
                depth_m: (0.50, 0.04),
                length_m: (3.3, 0.15),
                entry_x_sd_m: 0.10,
                force_high_n: 185e3,
                force_low_n: 60e3,
                reaction_m_per_s: 0.30,
                lag_s: 0.15,
            },
            Self::Semi => Habits {
                dig_s: (7.26, 1.32),
                depth_m: (0.52, 0.09),
                length_m: (3.3, 0.30),
                entry_x_sd_m: 0.20,
                force_high_n: 215e3,
                force_low_n: 50e3,
                reaction_m_per_s: 0.25,
                lag_s: 0.30,
            },
            Self::Novice => Habits {
                dig_s: (7.89, 1.29),
                depth_m: (0.52, 0.06),
                length_m: (3.3, 0.30),
                entry_x_sd_m: 0.25,
                force_high_n: 245e3,
                force_low_n: 40e3,
                reaction_m_per_s: 0.20,
                lag_s: 0.45,
            },
        }
    }
}

/// How a class of operator digs: a mean and a standard deviation per drawn quantity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Habits {
    /// Ground contact → tip 0.5 m above the ground (s): thesis Table 3.2.
    pub dig_s: (f64, f64),
    /// Depth of the drag below the surface (m): estimate.
    pub depth_m: (f64, f64),
    /// Horizontal length of the cut (m): estimate (the taught cuts are 3–3.5 m).
    pub length_m: (f64, f64),
    /// Spread of the entry point around [`ENTRY_X_M`] (m): estimate.
    pub entry_x_sd_m: f64,
    /// Above this felt tip force the operator lifts the boom (N): estimate (the thesis's
    /// experts dig with less force than the others for a similar payload).
    pub force_high_n: f64,
    /// Below this, in the drag, they lower it (N): estimate.
    pub force_low_n: f64,
    /// How fast they move the path when they react (m/s): estimate.
    pub reaction_m_per_s: f64,
    /// Time constant of their feel for the load (s): estimate.
    pub lag_s: f64,
}

/// Where operators enter the ground, forward of the boom foot (m): estimate, the taught
/// cuts' entry (config/trajectories).
pub const ENTRY_X_M: f64 = 8.4;
/// Approach: from above and beyond the entry point to it (s; estimate).
pub const APPROACH_S: f64 = 0.8;
/// The approach starts this far above the entry point (m) and this far beyond it.
pub const APPROACH_HEIGHT_M: f64 = 0.45;
/// See [`APPROACH_HEIGHT_M`].
pub const APPROACH_BEYOND_M: f64 = 0.30;
/// After the weighing height the tip rises on to this height above the ground (m)...
pub const OUT_HEIGHT_M: f64 = 1.0;
/// ... in this time (s).
pub const OUT_S: f64 = 0.5;
pub use exc_plant::weighing::WEIGH_HEIGHT_M;

/// One cycle as the operator means to dig it (drawn from their habits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleIntent {
    /// Where the tip meets the ground (m).
    pub entry_x_m: f64,
    /// Drag depth below the surface (m).
    pub depth_m: f64,
    /// Horizontal cut length (m).
    pub length_m: f64,
    /// Ground contact → 0.5 m above the ground (s).
    pub dig_s: f64,
}

fn draw(rng: &mut impl Rng, (mean, sd): (f64, f64), lo: f64, hi: f64) -> f64 {
    let value = Normal::new(mean, sd.max(0.0)).map_or(mean, |n| n.sample(rng));
    value.clamp(lo, hi)
}

impl CycleIntent {
    /// A cycle drawn from `habits` (each quantity clamped to what the machine can do).
    pub fn draw(habits: &Habits, rng: &mut impl Rng) -> Self {
        Self {
            entry_x_m: draw(rng, (ENTRY_X_M, habits.entry_x_sd_m), 7.8, 9.0),
            depth_m: draw(rng, habits.depth_m, 0.2, 0.65),
            length_m: draw(rng, habits.length_m, 2.5, 3.9),
            dig_s: draw(rng, habits.dig_s, 4.5, 11.0),
        }
    }
}

/// The template of a cut in the surface's frame, over the digging time u ∈ [0, 1]:
/// (u, fraction of the cut length behind the entry, fraction of the depth below the
/// surface, height above the surface (m), bucket angle φ (rad)). Estimate, after the
/// taught cuts (config/trajectories): penetration and drag merge (as the thesis's experts
/// do, Fig. 3.2), the curl begins two thirds in.
const TEMPLATE: [(f64, f64, f64, f64, f64); 7] = [
    (0.00, 0.00, 0.00, 0.00, -1.55),
    (0.10, 0.10, 0.70, 0.00, -1.70),
    (0.22, 0.25, 1.00, 0.00, -1.90),
    (0.55, 0.65, 1.00, 0.00, -2.35),
    (0.72, 0.85, 0.75, 0.00, -2.85),
    (0.86, 0.95, 0.00, 0.15, -3.20),
    (1.00, 1.00, 0.00, WEIGH_HEIGHT_M, -3.40),
];

/// The bucket angle at the approach's start and after the weighing (rad).
const PHI_APPROACH_RAD: f64 = -1.40;
const PHI_OUT_RAD: f64 = -3.45;

/// The ground as the operator saw it before the cycle: heights `z` at cells from `x0_m`
/// every `cell_m`.
#[derive(Debug, Clone, PartialEq)]
pub struct Ground {
    x0_m: f64,
    cell_m: f64,
    z_m: Vec<f64>,
}

impl Ground {
    /// From cell heights.
    pub fn new(x0_m: f64, cell_m: f64, z_m: Vec<f64>) -> Self {
        Self { x0_m, cell_m, z_m }
    }

    /// The height at `x_m`, linearly interpolated, held beyond the ends.
    pub fn z_at(&self, x_m: f64) -> f64 {
        let n = self.z_m.len();
        if n == 0 {
            return f64::NAN;
        }
        let u = ((x_m - self.x0_m) / self.cell_m).clamp(0.0, (n - 1) as f64);
        let i = (u.floor() as usize).min(n.saturating_sub(2));
        let frac = u - i as f64;
        if n == 1 {
            return self.z_m[0];
        }
        self.z_m[i] + (self.z_m[i + 1] - self.z_m[i]) * frac
    }
}

/// The tip path of one cycle over the ground the operator saw: approach, dig, out.
#[derive(Debug, Clone, PartialEq)]
pub struct DigPath {
    intent: CycleIntent,
    ground: Ground,
}

impl DigPath {
    /// The path of `intent` over `ground`.
    pub fn new(intent: CycleIntent, ground: Ground) -> Self {
        Self { intent, ground }
    }

    /// What the operator meant to dig.
    pub fn intent(&self) -> &CycleIntent {
        &self.intent
    }

    /// The ground it was planned on.
    pub fn ground(&self) -> &Ground {
        &self.ground
    }

    /// Approach + dig + out (s).
    pub fn duration_s(&self) -> f64 {
        APPROACH_S + self.intent.dig_s + OUT_S
    }

    /// Planned time of ground contact from the path's start (s).
    pub fn contact_s(&self) -> f64 {
        APPROACH_S
    }

    /// The pose at `t_s` from the path's start (clamped to its ends), with the path
    /// raised by `lift_m` (the operator's reaction) while in the ground.
    pub fn pose(&self, t_s: f64, lift_m: f64) -> TipPose {
        let i = &self.intent;
        let entry_z = self.ground.z_at(i.entry_x_m);
        let t = t_s.clamp(0.0, self.duration_s());
        if t < APPROACH_S {
            let u = t / APPROACH_S;
            return TipPose::new(
                i.entry_x_m + APPROACH_BEYOND_M * (1.0 - u),
                entry_z + APPROACH_HEIGHT_M * (1.0 - u),
                PHI_APPROACH_RAD + (TEMPLATE[0].4 - PHI_APPROACH_RAD) * u,
            );
        }
        let u = (t - APPROACH_S) / i.dig_s;
        if u <= 1.0 {
            let k = TEMPLATE
                .partition_point(|p| p.0 <= u)
                .clamp(1, TEMPLATE.len() - 1);
            let (a, b) = (TEMPLATE[k - 1], TEMPLATE[k]);
            let w = ((u - a.0) / (b.0 - a.0)).clamp(0.0, 1.0);
            let lerp = |p: f64, q: f64| p + (q - p) * w;
            let x = i.entry_x_m - i.length_m * lerp(a.1, b.1);
            let below = i.depth_m * lerp(a.2, b.2);
            // The reaction moves the path only while it is below the surface.
            let lift = if below > 0.0 { lift_m.min(below) } else { 0.0 };
            let z = self.ground.z_at(x) - below + lerp(a.3, b.3) + lift;
            return TipPose::new(x, z, lerp(a.4, b.4));
        }
        let w = ((t - APPROACH_S - i.dig_s) / OUT_S).clamp(0.0, 1.0);
        let x = i.entry_x_m - i.length_m;
        let height = WEIGH_HEIGHT_M + (OUT_HEIGHT_M - WEIGH_HEIGHT_M) * w;
        TipPose::new(
            x,
            self.ground.z_at(x) + height,
            TEMPLATE[TEMPLATE.len() - 1].4 + (PHI_OUT_RAD - TEMPLATE[TEMPLATE.len() - 1].4) * w,
        )
    }
}

/// The operator's feel for the load and what they do about it: the path's lift (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reaction {
    habits: Habits,
    felt_n: f64,
    lift_m: f64,
}

/// Most the operator lifts the path above, and lowers it below, the intended cut (m).
pub const MAX_LIFT_M: f64 = 0.35;
/// See [`MAX_LIFT_M`].
pub const MAX_LOWER_M: f64 = 0.15;

impl Reaction {
    /// At rest, as the cycle starts.
    pub fn new(habits: Habits) -> Self {
        Self {
            habits,
            felt_n: 0.0,
            lift_m: 0.0,
        }
    }

    /// One step of `dt_s` with the tip force `force_n` at digging time `u` ∈ [0, 1]; the
    /// path's lift after it. They react during the drag only (entry and curl are moves
    /// they make regardless).
    pub fn step(&mut self, force_n: f64, u: f64, dt_s: f64) -> f64 {
        let h = &self.habits;
        let alpha = (dt_s / h.lag_s.max(dt_s)).min(1.0);
        self.felt_n += alpha * (force_n - self.felt_n);
        if (0.10..=0.75).contains(&u) {
            let rate = h.reaction_m_per_s * dt_s;
            if self.felt_n > h.force_high_n {
                self.lift_m += rate;
            } else if self.felt_n < h.force_low_n && u > 0.25 {
                self.lift_m -= rate;
            }
            self.lift_m = self.lift_m.clamp(-MAX_LOWER_M, MAX_LIFT_M);
        }
        self.lift_m
    }

    /// The lift now (m).
    pub fn lift_m(&self) -> f64 {
        self.lift_m
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use rand::SeedableRng;

    fn flat() -> Ground {
        Ground::new(0.0, 0.05, vec![-2.0; 300])
    }

    fn intent() -> CycleIntent {
        CycleIntent {
            entry_x_m: 8.4,
            depth_m: 0.4,
            length_m: 3.3,
            dig_s: 6.0,
        }
    }

    #[test]
    fn the_path_touches_the_ground_at_contact_and_is_weighed_half_a_metre_up() {
        let path = DigPath::new(intent(), flat());
        let contact = path.pose(path.contact_s(), 0.0);
        assert!((contact.x_m - 8.4).abs() < 1e-12 && (contact.z_m + 2.0).abs() < 1e-12);
        let start = path.pose(0.0, 0.0);
        assert!(start.z_m > contact.z_m + 0.4 && start.x_m > contact.x_m);
        let weighed = path.pose(path.contact_s() + 6.0, 0.0);
        assert!((weighed.z_m - (-1.5)).abs() < 1e-12);
        // The drag is at the intended depth.
        let drag = path.pose(path.contact_s() + 0.4 * 6.0, 0.0);
        assert!((drag.z_m - (-2.4)).abs() < 1e-9, "{drag:?}");
    }

    #[test]
    fn on_a_slope_the_cut_follows_the_surface() {
        // 30° rising away from x = 6 m.
        let z: Vec<f64> = (0..300)
            .map(|k| -2.0 + (k as f64 * 0.05 - 6.0).max(0.0) * 30f64.to_radians().tan())
            .collect();
        let ground = Ground::new(0.0, 0.05, z);
        let path = DigPath::new(intent(), ground.clone());
        for u in [0.3, 0.4, 0.5] {
            let p = path.pose(path.contact_s() + u * 6.0, 0.0);
            assert!((ground.z_at(p.x_m) - p.z_m - 0.4).abs() < 1e-9);
        }
    }

    #[test]
    fn a_heavy_load_lifts_the_path_and_a_light_one_lowers_it() {
        let habits = OperatorClass::Expert.habits();
        let mut heavy = Reaction::new(habits);
        let mut light = Reaction::new(habits);
        for k in 0..2000 {
            let u = 0.3 + 0.2 * k as f64 / 2000.0;
            heavy.step(300e3, u, 1e-3);
            light.step(10e3, u, 1e-3);
        }
        assert!(heavy.lift_m() > 0.3 && heavy.lift_m() <= MAX_LIFT_M);
        assert!(light.lift_m() < -0.1 && light.lift_m() >= -MAX_LOWER_M);
        // Outside the drag nothing changes.
        let mut entry = Reaction::new(habits);
        entry.step(300e3, 0.05, 1.0);
        assert_eq!(entry.lift_m(), 0.0);
    }

    #[test]
    fn drawn_cycles_spread_as_the_class_does() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let times = |class: OperatorClass, rng: &mut rand_chacha::ChaCha8Rng| {
            let v: Vec<f64> = (0..400)
                .map(|_| CycleIntent::draw(&class.habits(), rng).dig_s)
                .collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let sd = (v.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
            (mean, sd)
        };
        let (expert, expert_sd) = times(OperatorClass::Expert, &mut rng);
        let (novice, novice_sd) = times(OperatorClass::Novice, &mut rng);
        assert!((expert - 6.19).abs() < 0.15 && (expert_sd - 0.77).abs() < 0.15);
        assert!((novice - 7.89).abs() < 0.2 && novice_sd > expert_sd);
        assert_eq!(OperatorClass::parse("semi"), Ok(OperatorClass::Semi));
        assert!(OperatorClass::parse("pro").is_err());
    }
}
