//! The machine's base on the ground: it holds the arm's loads with its weight and track
//! friction, and tips or slides when they exceed them (DESIGN §8).
//!
//! Two degrees of freedom, both zero while the base holds:
//!
//! * **pitch** ψ (rad, nose up positive, as the GNSS reports it) about a tipping line —
//!   the ground under the front idler (ψ < 0, forward) or under the rear sprocket
//!   (ψ > 0, backward). The moment about the line is that of the weights of base, boom,
//!   arm, bucket and payload at their positions plus the tip force at the tip; while it
//!   turns the base away from the ground, I ψ̈ = M with I the machine's inertia about the
//!   line. A base that comes back down stops on the ground (plastic contact, estimate).
//! * **slide** s (m, forward positive) along the ground: the tip force's horizontal part
//!   beyond track friction μ N (N = weight − the tip force's vertical part) accelerates the
//!   whole machine, m s̈ = f_x − μ N sign(ṡ), until it stops (static and kinetic friction
//!   taken equal, estimate).
//!
//! Quasi-static for the arm (an estimate): the arm's own inertial reactions on the base
//! are left out, and the arm's dynamics stay in the machine frame (its gravity is not
//! turned by ψ, a few degrees at most). The world frame is the machine frame of the base
//! at rest where the cycle started: terrain, soil and obstacles are in it.

use exc_model::MachineParams;
use nalgebra::{Point2, Rotation2, Vector2};

/// Ground friction coefficient of the tracks (DESIGN §8: drag beyond 0.55 × normal force).
pub const TRACK_FRICTION: f64 = 0.55;

/// The base's parameters, from `config/excavator.toml`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseParams {
    /// The whole machine (kg).
    pub operating_mass_kg: f64,
    /// The machine without boom, arm and bucket (kg).
    pub base_mass_kg: f64,
    /// Its centre of mass, machine frame (m).
    pub base_com_m: Point2<f64>,
    /// Its radius of gyration about that centre (m).
    pub base_radius_of_gyration_m: f64,
    /// Forward tipping line: the ground under the front idler (machine frame, m).
    pub front_edge_m: Point2<f64>,
    /// Backward tipping line: the ground under the rear sprocket (machine frame, m).
    pub rear_edge_m: Point2<f64>,
    /// m/s².
    pub gravity_mps2: f64,
    /// Track–ground friction coefficient.
    pub track_friction: f64,
}

impl BaseParams {
    /// From the machine's parameters.
    pub fn from_machine(p: &MachineParams) -> Self {
        let ground_z = -p.machine.boom_foot_height_m;
        Self {
            operating_mass_kg: p.machine.operating_mass_kg,
            base_mass_kg: p.base_mass_kg(),
            base_com_m: Point2::new(p.base.com_x_m, p.base.com_z_m),
            base_radius_of_gyration_m: p.base.radius_of_gyration_m,
            front_edge_m: Point2::new(p.base.front_idler_x_m, ground_z),
            rear_edge_m: Point2::new(p.base.rear_sprocket_x_m, ground_z),
            gravity_mps2: p.dynamics.gravity_mps2,
            track_friction: TRACK_FRICTION,
        }
    }
}

/// What holds the base and how much of it the loads use, this step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseLoad {
    /// Moment of everything about the forward tipping line, N·m, counter-clockwise (nose
    /// up) positive: the base tips forward when it is negative.
    pub front_moment_nm: f64,
    /// The same about the backward tipping line: the base tips backward when positive.
    pub rear_moment_nm: f64,
    /// The base's own weight's moment about the front line (what holds it; > 0).
    pub front_holding_nm: f64,
    /// The base's own weight's moment about the rear line, clockwise (> 0).
    pub rear_holding_nm: f64,
    /// Ground normal force, N.
    pub normal_n: f64,
    /// Horizontal tip force on the machine, N.
    pub horizontal_n: f64,
}

impl BaseLoad {
    /// The larger of the forward and the backward tipping utilisation: the attachment's,
    /// the payload's and the tip force's moment over the base weight's (1 = the base lifts).
    pub fn lift_ratio(&self) -> f64 {
        let forward = 1.0 - self.front_moment_nm / self.front_holding_nm;
        let backward = 1.0 + self.rear_moment_nm / self.rear_holding_nm;
        forward.max(backward)
    }

    /// Horizontal force over track friction (1 = the base slides).
    pub fn drag_ratio(&self, track_friction: f64) -> f64 {
        self.horizontal_n.abs() / (track_friction * self.normal_n.max(1.0))
    }
}

/// Where the machine frame is in the world frame: slid along the ground and pitched about
/// a tipping line (the identity for a base standing where it started).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MachinePose {
    /// Slide along the ground, m.
    pub slide_m: f64,
    /// Pitch, rad (nose up positive).
    pub pitch_rad: f64,
    /// The tipping line it turns about, machine frame (any point when the pitch is 0).
    pub pivot_m: Point2<f64>,
}

impl MachinePose {
    /// A machine-frame point in the world frame.
    pub fn to_world(&self, p_m: Point2<f64>) -> Point2<f64> {
        let e = self.pivot_m;
        e + Rotation2::new(self.pitch_rad) * (p_m - e) + Vector2::new(self.slide_m, 0.0)
    }

    /// A world point in the machine frame.
    pub fn to_machine(&self, p_w: Point2<f64>) -> Point2<f64> {
        let e = self.pivot_m;
        e + Rotation2::new(-self.pitch_rad) * (p_w - Vector2::new(self.slide_m, 0.0) - e)
    }
}

/// The base's pose and motion relative to where it stood.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Base {
    params: BaseParams,
    /// Pitch, rad (nose up positive).
    pub pitch_rad: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate_rad_s: f64,
    /// Slide along the ground, m (forward positive).
    pub slide_m: f64,
    /// Slide rate, m/s.
    pub slide_rate_m_s: f64,
    /// The rotation by `pitch_rad`, kept for the pitch it was made for: a step turns
    /// a dozen vectors by the same pitch, and each sine and cosine is a library call.
    rotation: (f64, Rotation2<f64>),
}

impl Base {
    /// A base standing on level ground.
    pub fn new(params: BaseParams) -> Self {
        Self {
            params,
            pitch_rad: 0.0,
            pitch_rate_rad_s: 0.0,
            slide_m: 0.0,
            slide_rate_m_s: 0.0,
            rotation: (0.0, Rotation2::new(0.0)),
        }
    }

    /// The rotation by the present pitch (machine frame → world frame).
    fn rotation(&self) -> Rotation2<f64> {
        match self.rotation {
            (pitch, rotation) if pitch.to_bits() == self.pitch_rad.to_bits() => rotation,
            _ => Rotation2::new(self.pitch_rad),
        }
    }

    /// Its parameters.
    pub fn params(&self) -> &BaseParams {
        &self.params
    }

    /// Off the ground about a tipping line.
    pub fn lifted(&self) -> bool {
        self.pitch_rad != 0.0
    }

    /// Sliding.
    pub fn sliding(&self) -> bool {
        self.slide_rate_m_s != 0.0
    }

    /// The tipping line it turns about (machine frame): front when pitched forward, rear
    /// when backward, none on the ground.
    fn pivot_m(&self) -> Option<Point2<f64>> {
        if self.pitch_rad < 0.0 {
            Some(self.params.front_edge_m)
        } else if self.pitch_rad > 0.0 {
            Some(self.params.rear_edge_m)
        } else {
            None
        }
    }

    /// Where its machine frame is in the world.
    pub fn pose(&self) -> MachinePose {
        MachinePose {
            slide_m: self.slide_m,
            pitch_rad: self.pitch_rad,
            pivot_m: self.pivot_m().unwrap_or(self.params.front_edge_m),
        }
    }

    /// A machine-frame point in the world frame.
    pub fn to_world(&self, p_m: Point2<f64>) -> Point2<f64> {
        // [`MachinePose::to_world`]'s formula, with the kept rotation.
        let e = self.pose().pivot_m;
        e + self.rotation() * (p_m - e) + Vector2::new(self.slide_m, 0.0)
    }

    /// A machine-frame direction in the world frame.
    pub fn rotate_to_world(&self, v_m: Vector2<f64>) -> Vector2<f64> {
        self.rotation() * v_m
    }

    /// A world direction in the machine frame. (The inverse rotation is the transpose:
    /// sin(−x) = −sin x, so it is `Rotation2::new(−pitch)` to the bit.)
    pub fn rotate_to_machine(&self, v_w: Vector2<f64>) -> Vector2<f64> {
        self.rotation().inverse() * v_w
    }

    /// Velocity of the machine's point at world position `p_w` due to the base's motion.
    pub fn velocity_at(&self, p_w: Point2<f64>) -> Vector2<f64> {
        let slide = Vector2::new(self.slide_rate_m_s, 0.0);
        match self.pivot_m() {
            Some(e) => {
                let r = p_w - (e + Vector2::new(self.slide_m, 0.0));
                slide + self.pitch_rate_rad_s * Vector2::new(-r.y, r.x)
            }
            None => slide,
        }
    }

    /// The loads on the base now: `masses` are the attachment's and the payload's (kg at
    /// machine-frame positions), `force_n` the soil's and obstacles' force on the bucket
    /// (world frame) at `tip_w`.
    pub fn load(
        &self,
        masses: &[(f64, Point2<f64>)],
        tip_w: Point2<f64>,
        force_n: Vector2<f64>,
    ) -> BaseLoad {
        let g = self.params.gravity_mps2;
        let moment_about = |edge_m: Point2<f64>| {
            let e = self.to_world(edge_m);
            let of = |p: Point2<f64>, f: Vector2<f64>| {
                let r = p - e;
                r.x * f.y - r.y * f.x
            };
            let base = of(
                self.to_world(self.params.base_com_m),
                Vector2::new(0.0, -self.params.base_mass_kg * g),
            );
            let rest: f64 = masses
                .iter()
                .map(|&(m, p)| of(self.to_world(p), Vector2::new(0.0, -m * g)))
                .sum::<f64>()
                + of(tip_w, force_n);
            (base, base + rest)
        };
        let (front_base, front) = moment_about(self.params.front_edge_m);
        let (rear_base, rear) = moment_about(self.params.rear_edge_m);
        BaseLoad {
            front_moment_nm: front,
            rear_moment_nm: rear,
            front_holding_nm: front_base,
            rear_holding_nm: -rear_base,
            normal_n: self.params.operating_mass_kg * g - force_n.y,
            horizontal_n: force_n.x,
        }
    }

    /// Inertia of the machine about a tipping line (kg·m²): the base about its centre of
    /// mass plus every mass's parallel-axis term.
    fn inertia_about(&self, edge_m: Point2<f64>, masses: &[(f64, Point2<f64>)]) -> f64 {
        let p = &self.params;
        p.base_mass_kg
            * (p.base_radius_of_gyration_m.powi(2) + (p.base_com_m - edge_m).norm_squared())
            + masses
                .iter()
                .map(|&(m, r)| m * (r - edge_m).norm_squared())
                .sum::<f64>()
    }

    /// One step of `dt_s` under these loads; returns them (as [`Base::load`] computed
    /// them before the step).
    pub fn step(
        &mut self,
        masses: &[(f64, Point2<f64>)],
        tip_w: Point2<f64>,
        force_n: Vector2<f64>,
        dt_s: f64,
    ) -> BaseLoad {
        let load = self.load(masses, tip_w, force_n);
        // Pitch: about the line it already turns about, or the one the moment lifts it off.
        let turning = match self.pivot_m() {
            Some(e) if self.pitch_rad < 0.0 => Some((e, load.front_moment_nm)),
            Some(e) => Some((e, load.rear_moment_nm)),
            None if load.front_moment_nm < 0.0 => {
                Some((self.params.front_edge_m, load.front_moment_nm))
            }
            None if load.rear_moment_nm > 0.0 => {
                Some((self.params.rear_edge_m, load.rear_moment_nm))
            }
            None => None,
        };
        if let Some((edge, moment)) = turning {
            let before = self.pitch_rad;
            self.pitch_rate_rad_s += moment / self.inertia_about(edge, masses) * dt_s;
            self.pitch_rad += self.pitch_rate_rad_s * dt_s;
            // Back on the ground (or a lift that did not start): it stands again.
            let landed = (before < 0.0 && self.pitch_rad >= 0.0)
                || (before > 0.0 && self.pitch_rad <= 0.0)
                || (before == 0.0 && self.pitch_rad.signum() != moment.signum());
            if landed {
                self.pitch_rad = 0.0;
                self.pitch_rate_rad_s = 0.0;
            }
            self.rotation = (self.pitch_rad, Rotation2::new(self.pitch_rad));
        }
        // Slide.
        let p = &self.params;
        let friction_n = p.track_friction * load.normal_n.max(0.0);
        let m = p.operating_mass_kg;
        if self.slide_rate_m_s != 0.0 {
            let v = self.slide_rate_m_s;
            let next = v + (load.horizontal_n - friction_n * v.signum()) / m * dt_s;
            self.slide_rate_m_s = if next.signum() != v.signum() {
                0.0
            } else {
                next
            };
        } else if load.horizontal_n.abs() > friction_n {
            let f = load.horizontal_n;
            self.slide_rate_m_s = (f - friction_n * f.signum()) / m * dt_s;
        }
        self.slide_m += self.slide_rate_m_s * dt_s;
        load
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> MachineParams {
        MachineParams::embedded_default().unwrap()
    }

    #[test]
    fn the_kept_rotation_turns_as_the_pitch_does_to_the_bit() {
        let mut base = Base::new(BaseParams::from_machine(&shipped()));
        let (p, v) = (Point2::new(4.2, -1.3), Vector2::new(-0.7, 2.9));
        for k in -300..=300 {
            let pitch = f64::from(k) * 1.7e-3;
            for kept in [false, true] {
                base.pitch_rad = pitch;
                base.slide_m = 0.01 * f64::from(k);
                if kept {
                    base.rotation = (pitch, Rotation2::new(pitch));
                }
                let bits = |v: Vector2<f64>| (v.x.to_bits(), v.y.to_bits());
                assert_eq!(
                    bits(base.to_world(p).coords),
                    bits(base.pose().to_world(p).coords),
                    "{pitch}"
                );
                assert_eq!(
                    bits(base.rotate_to_world(v)),
                    bits(Rotation2::new(pitch) * v)
                );
                assert_eq!(
                    bits(base.rotate_to_machine(v)),
                    bits(Rotation2::new(-pitch) * v),
                    "{pitch}"
                );
            }
        }
    }

    #[test]
    fn tipping_moments_equal_a_hand_calculation_from_the_config() {
        let p = shipped();
        let base = Base::new(BaseParams::from_machine(&p));
        let g = p.dynamics.gravity_mps2;
        // Boom 3.4 t at (3, 1), bucket and payload 4.6 t at (8, −2.5), a tip force of
        // (100, −150) kN at (8.5, −2.6) (m, machine frame).
        let masses = [
            (3400.0, Point2::new(3.0, 1.0)),
            (4600.0, Point2::new(8.0, -2.5)),
        ];
        let tip = Point2::new(8.5, -2.6);
        let force = Vector2::new(100e3, -150e3);
        let load = base.load(&masses, tip, force);
        let ground = -p.machine.boom_foot_height_m;
        let base_kg = p.machine.operating_mass_kg
            - p.links.boom.mass_kg
            - p.links.arm.mass_kg
            - p.links.bucket.mass_kg;
        let (xf, xr, xc) = (
            p.base.front_idler_x_m,
            p.base.rear_sprocket_x_m,
            p.base.com_x_m,
        );
        // About a line at (x_e, ground): a weight m at x gives −m g (x − x_e); the force
        // (fx, fz) at (x, z) gives (x − x_e) fz − (z − ground) fx.
        let about = |xe: f64| {
            -base_kg * g * (xc - xe) - 3400.0 * g * (3.0 - xe) - 4600.0 * g * (8.0 - xe)
                + (8.5 - xe) * -150e3
                - (-2.6 - ground) * 100e3
        };
        let close = |a: f64, b: f64| (a - b).abs() <= 0.02 * b.abs();
        assert!(
            close(load.front_moment_nm, about(xf)),
            "{} vs {}",
            load.front_moment_nm,
            about(xf)
        );
        assert!(
            close(load.rear_moment_nm, about(xr)),
            "{} vs {}",
            load.rear_moment_nm,
            about(xr)
        );
        assert!(close(load.front_holding_nm, base_kg * g * (xf - xc)));
        assert!(close(load.rear_holding_nm, base_kg * g * (xc - xr)));
        // The shipped base holds ≈ 800 kN·m forward (DESIGN §8) before the attachment
        // takes its share.
        assert!(
            (load.front_holding_nm - 800e3).abs() < 10e3,
            "{}",
            load.front_holding_nm
        );
        assert!(close(
            load.normal_n,
            p.machine.operating_mass_kg * g + 150e3
        ));
    }

    #[test]
    fn a_push_past_the_holding_moment_pitches_the_base_and_it_lands_again() {
        let p = shipped();
        let mut base = Base::new(BaseParams::from_machine(&p));
        let masses = [(6650.0, Point2::new(5.0, -0.5))];
        let tip = Point2::new(9.0, -2.0);
        // The soil pulling the bucket down by 50 kN at 9 m (a bucket hooked under a slab
        // and lifted) stays within the forward hold; pushing it up by 150 kN (the bucket
        // pressed down on hard ground) lifts the machine's front about the rear sprocket.
        let hooked = base.load(&masses, tip, Vector2::new(0.0, -50e3));
        assert!(hooked.lift_ratio() < 1.0, "{}", hooked.lift_ratio());
        let press = Vector2::new(0.0, 150e3);
        let load = base.load(&masses, tip, press);
        assert!(load.lift_ratio() > 1.0, "{}", load.lift_ratio());
        for _ in 0..50 {
            base.step(&masses, tip, press, 1e-3);
        }
        assert!(base.pitch_rad > 1e-3, "nose up: {}", base.pitch_rad);
        assert!(base.lifted());
        // The tip rises with the front.
        assert!(base.to_world(tip).y > tip.y);
        for _ in 0..2000 {
            base.step(&masses, tip, Vector2::zeros(), 1e-3);
        }
        assert_eq!(base.pitch_rad, 0.0, "back on the ground");
        assert!(!base.lifted());
        assert_eq!(base.to_world(tip), tip);
    }

    #[test]
    fn a_pull_beyond_track_friction_slides_the_base_until_it_drops() {
        let p = shipped();
        let mut base = Base::new(BaseParams::from_machine(&p));
        let masses = [(6650.0, Point2::new(5.0, -0.5))];
        let tip = Point2::new(6.0, -2.3);
        let weight = p.machine.operating_mass_kg * p.dynamics.gravity_mps2;
        let under = Vector2::new(0.5 * weight, 0.0);
        base.step(&masses, tip, under, 1e-3);
        assert!(!base.sliding(), "0.5 W < 0.55 W holds");
        let pull = Vector2::new(0.7 * weight, 0.0);
        for _ in 0..100 {
            base.step(&masses, tip, pull, 1e-3);
        }
        assert!(base.sliding() && base.slide_m > 0.0, "{base:?}");
        for _ in 0..1000 {
            base.step(&masses, tip, Vector2::zeros(), 1e-3);
        }
        assert!(!base.sliding());
        let moved = base.slide_m;
        // (0.7 − 0.55) g for 0.1 s (7 mm, 0.15 m/s), then 0.55 g to a stop (2 mm).
        assert!(moved > 0.0 && moved < 0.05, "{moved}");
    }
}
