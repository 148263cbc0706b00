//! Hydraulic cylinders: length l(θ) by the cosine rule, moment arm ∂l/∂θ, and the joint
//! torque τ = F ∂l/∂θ of the force F = A_head p_head − A_rod p_rod (DESIGN §3).
//!
//! Each cylinder (group) acts between two pins on the two links meeting at its joint, so
//! its length depends on that joint's angle alone. The boom has two cylinders in parallel
//! on the same lines: areas count twice. The bucket's real four-bar linkage (guide link
//! and H-link) is **reduced to an equivalent triangle**: one cylinder acting directly
//! between a pin on the arm and an equivalent pin on the bucket, placed so that the
//! moment arm and the stall force at the tip match the class figures near the digging
//! posture. Its moment arm therefore falls off towards the ends of the bucket range faster
//! than a real linkage's.
//!
//! Sign convention (positive force = pushing, i.e. extending): extension raises the
//! boom (∂l/∂θ_boom > 0), crowds the arm (∂l/∂θ_arm < 0) and curls the bucket
//! (∂l/∂θ_bucket < 0). Validation of [`crate::MachineParams`] enforces it.

use std::f64::consts::PI;

use nalgebra::{Rotation2, Vector2, Vector3};

use crate::Joint;
use crate::params::{CylinderParams, MachineParams};

/// Below this moment arm (m) a cylinder cannot produce a joint torque.
const MIN_MOMENT_ARM_M: f64 = 1e-6;

/// Converting a joint torque to a cylinder force is impossible.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CylinderError {
    /// The cylinder line passes (almost) through the joint pin.
    #[error("the {joint} cylinder's moment arm is {moment_arm_m} m: no force can produce a torque")]
    ZeroMomentArm {
        /// Which cylinder.
        joint: Joint,
        /// Its moment arm ∂l/∂θ (m).
        moment_arm_m: f64,
    },
    /// The torque or the angle was not finite.
    #[error("the {joint} cylinder's torque or angle is not finite")]
    NotFinite {
        /// Which cylinder.
        joint: Joint,
    },
}

/// One cylinder group (one or more identical cylinders in parallel) about its joint.
///
/// With `a` the distance from the joint pin to the parent-side pin, `b` to the
/// child-side pin and γ = γ0 + θ_joint the angle between them at the joint:
/// l² = a² + b² − 2ab cos γ and ∂l/∂θ = ab sin γ / l.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cylinder {
    /// Number of cylinders in the group.
    pub count: u32,
    /// Total head-side (piston) area of the group (m²).
    pub head_area_m2: f64,
    /// Total rod-side annulus area of the group (m²).
    pub rod_annulus_area_m2: f64,
    /// Pin-to-pin length fully retracted (m).
    pub retracted_length_m: f64,
    /// Stroke (m).
    pub stroke_m: f64,
    parent_lever_m: f64,
    child_lever_m: f64,
    gamma0_rad: f64,
    parent_pin_m: Vector2<f64>,
    child_pin_m: Vector2<f64>,
}

/// Wraps an angle to (−π, π].
pub(crate) fn wrap_angle_rad(a: f64) -> f64 {
    // `rem_euclid` is a library `fmod`; within one turn of zero it is `a` or `a + 2π`
    // (fmod of |a| < 2π is `a` itself), the same value to the bit.
    let turn = 2.0 * PI;
    let w = if (0.0..turn).contains(&a) {
        a
    } else if a > -turn && a < 0.0 {
        // (At −2π itself fmod gives −0, and −0 is kept: not this branch.)
        a + turn
    } else {
        a.rem_euclid(turn)
    };
    if w > PI { w - turn } else { w }
}

impl Cylinder {
    /// Builds the group from its parameters; `joint_in_parent_m` is the joint pin in the
    /// parent link's frame (see [`MachineParams::joint_in_parent_m`]).
    pub fn new(p: &CylinderParams, joint_in_parent_m: Vector2<f64>) -> Self {
        let n = f64::from(p.count);
        let head_one_m2 = PI / 4.0 * p.bore_m * p.bore_m;
        let rod_one_m2 = PI / 4.0 * p.rod_m * p.rod_m;
        let parent_pin_m = Vector2::new(p.parent_pin_along_m, p.parent_pin_across_m);
        let child_pin_m = Vector2::new(p.child_pin_along_m, p.child_pin_across_m);
        let a = parent_pin_m - joint_in_parent_m;
        Self {
            count: p.count,
            head_area_m2: n * head_one_m2,
            rod_annulus_area_m2: n * (head_one_m2 - rod_one_m2),
            retracted_length_m: p.retracted_length_m,
            stroke_m: p.stroke_m,
            parent_lever_m: a.norm(),
            child_lever_m: child_pin_m.norm(),
            gamma0_rad: wrap_angle_rad(child_pin_m.y.atan2(child_pin_m.x) - a.y.atan2(a.x)),
            parent_pin_m,
            child_pin_m,
        }
    }

    /// Angle γ at the joint from the parent-side pin to the child-side pin, in (−π, π].
    pub fn pin_angle_rad(&self, joint_angle_rad: f64) -> f64 {
        wrap_angle_rad(self.gamma0_rad + joint_angle_rad)
    }

    /// Pin-to-pin length at the joint angle (m), by the cosine rule.
    pub fn length_at_m(&self, joint_angle_rad: f64) -> f64 {
        let (a, b) = (self.parent_lever_m, self.child_lever_m);
        let l2 = a * a + b * b - 2.0 * a * b * (self.gamma0_rad + joint_angle_rad).cos();
        l2.max(0.0).sqrt()
    }

    /// Moment arm ∂l/∂θ_joint at the joint angle (m; equals m/rad): the signed distance
    /// from the joint pin to the cylinder line.
    pub fn moment_arm_at_m(&self, joint_angle_rad: f64) -> f64 {
        // Sine and cosine of the one angle in one call ([`Self::length_at_m`]'s formula).
        let (sin, cos) = (self.gamma0_rad + joint_angle_rad).sin_cos();
        let (a, b) = (self.parent_lever_m, self.child_lever_m);
        let l = (a * a + b * b - 2.0 * a * b * cos).max(0.0).sqrt();
        if l < 1e-9 {
            return 0.0;
        }
        a * b * sin / l
    }

    /// Force of the group, + pushing: F = A_head p_head − A_rod p_rod (N).
    pub fn force_n(&self, head_pressure_pa: f64, rod_pressure_pa: f64) -> f64 {
        self.head_area_m2 * head_pressure_pa - self.rod_annulus_area_m2 * rod_pressure_pa
    }

    /// The force range with one side at `relief_pressure_pa` and the other at zero:
    /// (full pull, full push) (N).
    pub fn force_limits_n(&self, relief_pressure_pa: f64) -> (f64, f64) {
        (
            -self.rod_annulus_area_m2 * relief_pressure_pa,
            self.head_area_m2 * relief_pressure_pa,
        )
    }

    /// The parent-side pin in the parent link's frame (m).
    pub fn parent_pin_m(&self) -> Vector2<f64> {
        self.parent_pin_m
    }

    /// The child-side pin in the child link's frame (m).
    pub fn child_pin_m(&self) -> Vector2<f64> {
        self.child_pin_m
    }
}

/// The boom, arm and bucket cylinder groups and the relief pressure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cylinders {
    /// Cylinder groups in joint order.
    pub cylinders: [Cylinder; 3],
    /// Main relief pressure (Pa).
    pub relief_pressure_pa: f64,
    link_lengths_m: [f64; 2],
}

impl Cylinders {
    /// Builds the cylinders from (validated) parameters.
    pub fn from_params(p: &MachineParams) -> Self {
        let make = |j: Joint| Cylinder::new(p.cylinders.get(j), p.joint_in_parent_m(j));
        Self {
            cylinders: [make(Joint::Boom), make(Joint::Arm), make(Joint::Bucket)],
            relief_pressure_pa: p.hydraulics.relief_pressure_pa,
            link_lengths_m: [p.links.boom.length_m, p.links.arm.length_m],
        }
    }

    /// The cylinder group driving `joint`.
    pub fn cylinder(&self, joint: Joint) -> &Cylinder {
        &self.cylinders[joint.index()]
    }

    /// Pin-to-pin length of the `joint` cylinder (m).
    pub fn cylinder_length_m(&self, joint: Joint, theta: &Vector3<f64>) -> f64 {
        self.cylinder(joint).length_at_m(theta[joint.index()])
    }

    /// Extension beyond fully retracted, 0 … stroke inside the joint limits (m).
    pub fn extension_m(&self, joint: Joint, theta: &Vector3<f64>) -> f64 {
        self.cylinder_length_m(joint, theta) - self.cylinder(joint).retracted_length_m
    }

    /// Moment arm ∂l/∂θ_joint of the `joint` cylinder (m). Sign: see the module docs.
    pub fn moment_arm_m(&self, joint: Joint, theta: &Vector3<f64>) -> f64 {
        self.cylinder(joint).moment_arm_at_m(theta[joint.index()])
    }

    /// Rate of extension l̇ = ∂l/∂θ_joint · θ̇_joint (m/s).
    pub fn length_rate_m_s(
        &self,
        joint: Joint,
        theta: &Vector3<f64>,
        theta_dot: &Vector3<f64>,
    ) -> f64 {
        self.moment_arm_m(joint, theta) * theta_dot[joint.index()]
    }

    /// All three pin-to-pin lengths (m).
    pub fn lengths_m(&self, theta: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.cylinders[i].length_at_m(theta[i]))
    }

    /// All three moment arms ∂l_i/∂θ_i (m); ∂l_i/∂θ_j = 0 for i ≠ j.
    pub fn moment_arms_m(&self, theta: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.cylinders[i].moment_arm_at_m(theta[i]))
    }

    /// Cylinder forces F = A_head p_head − A_rod p_rod of the three groups (N).
    pub fn forces_n(
        &self,
        head_pressure_pa: &[f64; 3],
        rod_pressure_pa: &[f64; 3],
    ) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.cylinders[i].force_n(head_pressure_pa[i], rod_pressure_pa[i]))
    }

    /// Joint torques τ_i = F_i ∂l_i/∂θ_i from measured pressures (N·m), indexed like the
    /// `[boom, arm, bucket]` pressure arrays of the machine state.
    pub fn joint_torque_from_pressures(
        &self,
        theta: &Vector3<f64>,
        head_pressure_pa: &[f64; 3],
        rod_pressure_pa: &[f64; 3],
    ) -> Vector3<f64> {
        self.forces_n(head_pressure_pa, rod_pressure_pa)
            .component_mul(&self.moment_arms_m(theta))
    }

    /// The cylinder forces that produce joint torques `torque_nm` (N, + pushing; the boom
    /// entry is the total of both boom cylinders).
    pub fn cylinder_force_for_torque(
        &self,
        theta: &Vector3<f64>,
        torque_nm: &Vector3<f64>,
    ) -> Result<Vector3<f64>, CylinderError> {
        let mut force_n = Vector3::zeros();
        for joint in Joint::ALL {
            let i = joint.index();
            let r = self.cylinders[i].moment_arm_at_m(theta[i]);
            if !(r.is_finite() && torque_nm[i].is_finite()) {
                return Err(CylinderError::NotFinite { joint });
            }
            if r.abs() < MIN_MOMENT_ARM_M {
                return Err(CylinderError::ZeroMomentArm {
                    joint,
                    moment_arm_m: r,
                });
            }
            force_n[i] = torque_nm[i] / r;
        }
        Ok(force_n)
    }

    /// The joint torque range reachable at relief pressure in posture θ: (lowest,
    /// highest) per joint (N·m).
    pub fn torque_limits_nm(&self, theta: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let mut lo = Vector3::zeros();
        let mut hi = Vector3::zeros();
        for i in 0..3 {
            let (pull, push) = self.cylinders[i].force_limits_n(self.relief_pressure_pa);
            let r = self.cylinders[i].moment_arm_at_m(theta[i]);
            lo[i] = (pull * r).min(push * r);
            hi[i] = (pull * r).max(push * r);
        }
        (lo, hi)
    }

    /// The two pins of the `joint` cylinder in the machine frame (parent side, child side),
    /// for plotting and for checking the cosine rule (m).
    pub fn pin_positions_m(
        &self,
        joint: Joint,
        theta: &Vector3<f64>,
    ) -> (Vector2<f64>, Vector2<f64>) {
        let [l1, l2] = self.link_lengths_m;
        let phi = [
            theta[0],
            theta[0] + theta[1],
            theta[0] + theta[1] + theta[2],
        ];
        let arm_pin = Rotation2::new(phi[0]) * Vector2::new(l1, 0.0);
        let bucket_pin = arm_pin + Rotation2::new(phi[1]) * Vector2::new(l2, 0.0);
        // (origin, rotation) of the base, boom, arm and bucket frames.
        let frames = [
            (Vector2::zeros(), 0.0),
            (Vector2::zeros(), phi[0]),
            (arm_pin, phi[1]),
            (bucket_pin, phi[2]),
        ];
        let i = joint.index();
        let c = &self.cylinders[i];
        let (po, pa) = frames[i];
        let (co, ca) = frames[i + 1];
        (
            po + Rotation2::new(pa) * c.parent_pin_m,
            co + Rotation2::new(ca) * c.child_pin_m,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ExcavatorModel;

    #[test]
    fn wrap_angle_rad_is_rem_euclid_to_the_bit() {
        const TAU: f64 = 2.0 * PI;
        let reference = |a: f64| {
            let w = a.rem_euclid(TAU);
            if w > PI { w - TAU } else { w }
        };
        let mut angles = vec![
            0.0,
            -0.0,
            PI,
            -PI,
            TAU,
            -TAU,
            0.5 * TAU,
            -0.5 * TAU,
            1e-300,
            -1e-300,
            3.0 * TAU,
            -3.0 * TAU,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            1e17,
            -1e17,
        ];
        for k in -2000..2000i32 {
            angles.push(f64::from(k) * 0.00731);
            angles.push(PI.next_up() * f64::from(k.signum()));
            angles.push(PI.next_down() * f64::from(k.signum()));
        }
        for a in angles {
            let (got, want) = (wrap_angle_rad(a), reference(a));
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "{a:e}"
            );
        }
    }

    fn model() -> (MachineParams, ExcavatorModel) {
        let p = MachineParams::embedded_default().expect("valid embedded config");
        let m = ExcavatorModel::new(&p).expect("model");
        (p, m)
    }

    /// A typical digging posture: boom 20° up, arm 80° below the boom line (pointing 60°
    /// below horizontal), bucket 29° curled from the arm line (tip pointing about straight
    /// down); the tip is then ≈ 0.36 m below the ground.
    const DIGGING_POSTURE_RAD: [f64; 3] = [0.35, -1.4, -0.5];

    fn grid(p: &MachineParams, n: usize) -> Vec<Vector3<f64>> {
        let lim = |j: Joint, k: usize| {
            let l = p.joints.get(j);
            l.min_rad + (l.max_rad - l.min_rad) * k as f64 / (n - 1) as f64
        };
        let mut out = Vec::new();
        for a in 0..n {
            for b in 0..n {
                for c in 0..n {
                    out.push(Vector3::new(
                        lim(Joint::Boom, a),
                        lim(Joint::Arm, b),
                        lim(Joint::Bucket, c),
                    ));
                }
            }
        }
        out
    }

    #[test]
    fn cosine_rule_matches_pin_positions() {
        let (p, m) = model();
        for theta in grid(&p, 5) {
            for joint in Joint::ALL {
                let (a, b) = m.cylinders.pin_positions_m(joint, &theta);
                let l = m.cylinders.cylinder_length_m(joint, &theta);
                assert!(((a - b).norm() - l).abs() < 1e-12, "{joint} at {theta:?}");
            }
        }
    }

    #[test]
    fn moment_arm_matches_finite_differences_of_length() {
        let (p, m) = model();
        let h = 1e-6;
        for theta in grid(&p, 7) {
            for joint in Joint::ALL {
                let mut plus = theta;
                let mut minus = theta;
                plus[joint.index()] += h;
                minus[joint.index()] -= h;
                let fd = (m.cylinders.cylinder_length_m(joint, &plus)
                    - m.cylinders.cylinder_length_m(joint, &minus))
                    / (2.0 * h);
                let r = m.cylinders.moment_arm_m(joint, &theta);
                assert!(
                    (fd - r).abs() <= 1e-6 * r.abs().max(1e-3),
                    "{joint}: {r} vs {fd}"
                );
            }
        }
    }

    #[test]
    fn moment_arm_signs_hold_over_the_joint_range_and_strokes_fit() {
        let (p, m) = model();
        for theta in grid(&p, 9) {
            assert!(m.cylinders.moment_arm_m(Joint::Boom, &theta) > 0.0);
            assert!(m.cylinders.moment_arm_m(Joint::Arm, &theta) < 0.0);
            assert!(m.cylinders.moment_arm_m(Joint::Bucket, &theta) < 0.0);
            for joint in Joint::ALL {
                let e = m.cylinders.extension_m(joint, &theta);
                let s = m.cylinders.cylinder(joint).stroke_m;
                assert!(
                    (-1e-9..=s + 1e-9).contains(&e),
                    "{joint} extension {e} of {s}"
                );
            }
        }
        for joint in Joint::ALL {
            let c = m.cylinders.cylinder(joint);
            let lim = p.joints.get(joint);
            let (a, b) = (c.length_at_m(lim.min_rad), c.length_at_m(lim.max_rad));
            println!(
                "{joint:>6}: length {:.3}–{:.3} m over [{:.2}, {:.2}] rad, retracted {:.3} m, \
                 stroke {:.3} m, moment arm {:.3}–{:.3} m",
                a.min(b),
                a.max(b),
                lim.min_rad,
                lim.max_rad,
                c.retracted_length_m,
                c.stroke_m,
                c.moment_arm_at_m(lim.min_rad),
                c.moment_arm_at_m(lim.max_rad),
            );
        }
    }

    #[test]
    fn areas_follow_bore_rod_and_count() {
        let (p, m) = model();
        let boom = m.cylinders.cylinder(Joint::Boom);
        let c = &p.cylinders.boom;
        assert_eq!(boom.count, 2);
        let head = PI / 4.0 * c.bore_m * c.bore_m;
        let rod = PI / 4.0 * c.rod_m * c.rod_m;
        assert!((boom.head_area_m2 - 2.0 * head).abs() < 1e-15);
        assert!((boom.rod_annulus_area_m2 - 2.0 * (head - rod)).abs() < 1e-15);
        // F = A_head p_head − A_rod p_rod.
        let f = boom.force_n(10e6, 4e6);
        assert!((f - (2.0 * head * 10e6 - 2.0 * (head - rod) * 4e6)).abs() < 1e-6);
    }

    #[test]
    fn pressure_signs_move_the_joints_as_documented() {
        // Head side of the boom cylinders pressurised: the boom rises, the tip goes up.
        // Head side of the arm cylinder: the arm crowds, the tip comes towards the machine.
        // Head side of the bucket cylinder: the bucket curls (φ decreases) and the tip, in
        // the digging posture, moves towards the machine. Rod side: all reversed.
        let (_, m) = model();
        let theta = Vector3::from(DIGGING_POSTURE_RAD);
        let j = m.kinematics.jacobian(&theta);
        for joint in Joint::ALL {
            let i = joint.index();
            let mut head = [0.0; 3];
            let mut rod = [0.0; 3];
            head[i] = 20e6;
            let tau = m
                .cylinders
                .joint_torque_from_pressures(&theta, &head, &[0.0; 3]);
            for k in 0..3 {
                if k != i {
                    assert_eq!(tau[k], 0.0, "{joint} pressure must not act on joint {k}");
                }
            }
            // Direction the joint is pushed, mapped to the tip.
            let tip_dir = j * Vector3::from_fn(|k, _| if k == i { tau[i].signum() } else { 0.0 });
            match joint {
                Joint::Boom => {
                    assert!(tau[0] > 0.0);
                    assert!(tip_dir[1] > 0.0, "boom up lifts the tip (p_z)");
                }
                Joint::Arm => {
                    assert!(tau[1] < 0.0);
                    assert!(tip_dir[0] < 0.0, "arm crowd pulls the tip in (p_x)");
                }
                Joint::Bucket => {
                    assert!(tau[2] < 0.0);
                    assert!(
                        tip_dir[2] < 0.0 && tip_dir[0] < 0.0,
                        "bucket curl: φ down, tip in"
                    );
                }
            }
            rod[i] = 20e6;
            let tau_rod = m
                .cylinders
                .joint_torque_from_pressures(&theta, &[0.0; 3], &rod);
            assert!(
                tau_rod[i] * tau[i] < 0.0,
                "{joint}: rod side reverses the torque"
            );
        }
    }

    #[test]
    fn force_for_torque_inverts_pressure_to_torque() {
        let (p, m) = model();
        let head = [12e6, 20e6, 7e6];
        let rod = [3e6, 1e6, 9e6];
        for theta in grid(&p, 4) {
            let tau = m.cylinders.joint_torque_from_pressures(&theta, &head, &rod);
            let f = m
                .cylinders
                .cylinder_force_for_torque(&theta, &tau)
                .expect("non-zero arms");
            let direct = m.cylinders.forces_n(&head, &rod);
            assert!((f - direct).norm() <= 1e-9 * direct.norm());
        }
        let bad = Vector3::new(f64::NAN, 0.0, 0.0);
        let theta = Vector3::from(DIGGING_POSTURE_RAD);
        assert!(matches!(
            m.cylinders.cylinder_force_for_torque(&theta, &bad),
            Err(CylinderError::NotFinite { joint: Joint::Boom })
        ));
    }

    #[test]
    fn stall_forces_at_relief_match_the_rated_digging_forces() {
        // ISO 6015 definitions: bucket digging force = bucket cylinder at relief (rod side
        // to tank), force at the tip perpendicular to the bucket pin → tip line, so
        // F = |τ_bucket| / L_bucket. Arm digging force = arm cylinder at relief, force at
        // the tip perpendicular to the arm pin → tip line, F = |τ_arm| / |tip − arm pin|.
        // Reference: DESIGN §3 / §8, ≈ 250 kN bucket and ≈ 210 kN arm (DX380LC, ISO).
        let (p, m) = model();
        let theta = Vector3::from(DIGGING_POSTURE_RAD);
        let relief = p.hydraulics.relief_pressure_pa;
        let tau_bucket =
            m.cylinders
                .joint_torque_from_pressures(&theta, &[0.0, 0.0, relief], &[0.0; 3]);
        let tau_arm =
            m.cylinders
                .joint_torque_from_pressures(&theta, &[0.0, relief, 0.0], &[0.0; 3]);
        let jp = m.kinematics.joint_positions(&theta);
        let bucket_n = tau_bucket[2].abs() / p.links.bucket.length_m;
        let arm_n = tau_arm[1].abs() / (jp.tip_m - jp.arm_pin_m).norm();
        println!(
            "stall at relief {:.1} MPa, posture {DIGGING_POSTURE_RAD:?} rad: bucket curl {:.1} kN \
             (rated {:.0}), arm crowd {:.1} kN (rated {:.0})",
            relief / 1e6,
            bucket_n / 1e3,
            p.ratings.bucket_digging_force_n / 1e3,
            arm_n / 1e3,
            p.ratings.arm_digging_force_n / 1e3
        );
        let within = |f: f64, rated: f64| (f - rated).abs() <= 0.25 * rated;
        assert!(within(bucket_n, 250e3), "bucket curl stall {bucket_n} N");
        assert!(within(arm_n, 210e3), "arm crowd stall {arm_n} N");
        assert!(within(bucket_n, p.ratings.bucket_digging_force_n));
        assert!(within(arm_n, p.ratings.arm_digging_force_n));
    }

    #[test]
    fn boom_can_hold_a_full_bucket_below_relief() {
        // Static holding: τ = g(θ) with a 100 % payload; the boom cylinders push (head side)
        // and need less than relief pressure, at the digging posture and with the arm
        // stretched out at boom-horizontal (a long-reach, high-moment posture).
        let (p, mut m) = model();
        m.dynamics
            .set_payload(
                p.bucket.rated_load_kg,
                p.bucket.payload_com_along_m,
                p.bucket.payload_com_across_m,
            )
            .expect("valid payload");
        for theta in [
            Vector3::from(DIGGING_POSTURE_RAD),
            Vector3::new(0.0, p.joints.arm.max_rad, -0.5),
        ] {
            let hold = m.dynamics.gravity_torque(&theta);
            let f = m
                .cylinders
                .cylinder_force_for_torque(&theta, &hold)
                .expect("arms");
            let boom = m.cylinders.cylinder(Joint::Boom);
            let head_pa = f.x / boom.head_area_m2;
            println!(
                "holding a {:.0} kg payload at {theta:?}: boom torque {:.0} kN·m, head pressure {:.1} MPa",
                p.bucket.rated_load_kg,
                hold.x / 1e3,
                head_pa / 1e6
            );
            assert!(f.x > 0.0, "the boom cylinders push to hold the arm up");
            assert!(head_pa < p.hydraulics.relief_pressure_pa, "{head_pa} Pa");
        }
    }

    #[test]
    fn torque_limits_bracket_any_pressure_pair() {
        let (p, m) = model();
        let theta = Vector3::from(DIGGING_POSTURE_RAD);
        let (lo, hi) = m.cylinders.torque_limits_nm(&theta);
        let r = p.hydraulics.relief_pressure_pa;
        for (h, rd) in [(0.0, 0.0), (r, 0.0), (0.0, r), (r, r), (0.5 * r, 0.2 * r)] {
            let tau = m
                .cylinders
                .joint_torque_from_pressures(&theta, &[h; 3], &[rd; 3]);
            for i in 0..3 {
                assert!(lo[i] - 1e-6 <= tau[i] && tau[i] <= hi[i] + 1e-6);
            }
        }
        assert!(lo[0] < 0.0 && hi[0] > 0.0);
    }
}
