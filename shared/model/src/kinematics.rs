//! Planar kinematics of boom, arm and bucket (thesis §2.2, Fig. 2.2): forward, closed-form
//! inverse on the digging branch, and the Jacobian of q = [p_x, p_z, φ].

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::Joint;
use crate::cylinders::wrap_angle_rad;
use crate::params::MachineParams;
use crate::posture::{LinkAngles, Posture};

/// Joint angles within this of a limit count as inside it (rad); the inverse clamps them.
const LIMIT_TOLERANCE_RAD: f64 = 1e-9;

/// Bucket-tip configuration q = [p_x, p_z, φ] in the machine frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipPose {
    /// Forward of the boom foot pin (m).
    pub x_m: f64,
    /// Up from the boom foot pin (m).
    pub z_m: f64,
    /// Direction of the bucket pin → tip line, φ = θ1 + θ2 + θ3 (rad).
    pub phi_rad: f64,
}

impl TipPose {
    /// A pose from its parts.
    pub const fn new(x_m: f64, z_m: f64, phi_rad: f64) -> Self {
        Self { x_m, z_m, phi_rad }
    }

    /// As the vector q = [p_x, p_z, φ].
    pub fn to_vector(&self) -> Vector3<f64> {
        Vector3::new(self.x_m, self.z_m, self.phi_rad)
    }

    /// From the vector q = [p_x, p_z, φ].
    pub fn from_vector(q: &Vector3<f64>) -> Self {
        Self::new(q[0], q[1], q[2])
    }
}

/// The pins and the tip in the machine frame (m), for plotting and LiDAR masking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointPositions {
    /// Boom foot pin (the origin).
    pub boom_foot_m: Vector2<f64>,
    /// Arm pin (boom end).
    pub arm_pin_m: Vector2<f64>,
    /// Bucket pin (arm end).
    pub bucket_pin_m: Vector2<f64>,
    /// Bucket tip (cutting edge).
    pub tip_m: Vector2<f64>,
}

/// Joint limits per joint (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower limits `[boom, arm, bucket]`.
    pub min_rad: Vector3<f64>,
    /// Upper limits `[boom, arm, bucket]`.
    pub max_rad: Vector3<f64>,
}

impl JointLimits {
    /// The limits of the (validated) parameters.
    pub fn from_params(p: &MachineParams) -> Self {
        Self {
            min_rad: Vector3::from_fn(|i, _| p.joints.get(Joint::ALL[i]).min_rad),
            max_rad: Vector3::from_fn(|i, _| p.joints.get(Joint::ALL[i]).max_rad),
        }
    }

    /// `Ok` if every angle is within its limits, else the first joint outside.
    pub fn check(&self, theta: &Vector3<f64>) -> Result<(), IkError> {
        for joint in Joint::ALL {
            let i = joint.index();
            let (a, lo, hi) = (theta[i], self.min_rad[i], self.max_rad[i]);
            if !(lo..=hi).contains(&a) {
                return Err(IkError::JointLimit {
                    joint,
                    angle_rad: a,
                    min_rad: lo,
                    max_rad: hi,
                });
            }
        }
        Ok(())
    }

    /// Each angle clamped into its limits.
    pub fn clamp(&self, theta: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from_fn(|i, _| theta[i].clamp(self.min_rad[i], self.max_rad[i]))
    }
}

/// The inverse kinematics has no answer.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The pose had a NaN or infinite component.
    #[error("tip pose is not finite")]
    NotFinite,
    /// The bucket pin the pose implies is out of the boom + arm's reach.
    #[error(
        "unreachable: the bucket pin would be {distance_m:.3} m from the boom foot, \
         reachable {min_m:.3}–{max_m:.3} m"
    )]
    Unreachable {
        /// Distance boom foot → required bucket pin (m).
        distance_m: f64,
        /// Shortest reachable distance |L_boom − L_arm| (m).
        min_m: f64,
        /// Longest reachable distance L_boom + L_arm (m).
        max_m: f64,
    },
    /// The digging-branch solution exists but a joint is outside its limits.
    #[error("{joint} angle {angle_rad:.4} rad outside its limits [{min_rad:.4}, {max_rad:.4}] rad")]
    JointLimit {
        /// The first joint outside its limits.
        joint: Joint,
        /// Its angle (rad).
        angle_rad: f64,
        /// Its lower limit (rad).
        min_rad: f64,
        /// Its upper limit (rad).
        max_rad: f64,
    },
}

/// The Jacobian is (nearly) singular: the arm is (nearly) stretched straight or folded
/// back on the boom (det J = L_boom L_arm sin θ_arm).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("tip Jacobian is singular: |det J| = {det_m2:e} m² below {min_abs_det_m2:e} m²")]
pub struct SingularJacobian {
    /// det J (m²).
    pub det_m2: f64,
    /// The threshold it fell below (m²).
    pub min_abs_det_m2: f64,
}

/// Link lengths and joint limits: everything the kinematics needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Boom foot pin → arm pin (m).
    pub boom_length_m: f64,
    /// Arm pin → bucket pin (m).
    pub arm_length_m: f64,
    /// Bucket pin → tip (m).
    pub bucket_length_m: f64,
    /// Joint limits, enforced by [`Kinematics::inverse`].
    pub limits: JointLimits,
}

impl Kinematics {
    /// Kinematics of the (validated) parameters.
    pub fn from_params(p: &MachineParams) -> Self {
        Self {
            boom_length_m: p.links.boom.length_m,
            arm_length_m: p.links.arm.length_m,
            bucket_length_m: p.links.bucket.length_m,
            limits: JointLimits::from_params(p),
        }
    }

    fn lengths(&self) -> [f64; 3] {
        [self.boom_length_m, self.arm_length_m, self.bucket_length_m]
    }

    /// Tip pose q(θ). φ is θ1 + θ2 + θ3, not wrapped.
    pub fn forward(&self, theta: &Vector3<f64>) -> TipPose {
        self.forward_of(theta, &LinkAngles::of(theta))
    }

    /// [`Self::forward`] at a [`Posture`].
    pub fn forward_at(&self, posture: &Posture) -> TipPose {
        self.forward_of(posture.theta(), &posture.links)
    }

    fn forward_of(&self, theta: &Vector3<f64>, links: &LinkAngles) -> TipPose {
        let tip = self.joint_positions_of(links).tip_m;
        TipPose::new(tip.x, tip.y, theta.sum())
    }

    /// Boom foot, arm pin, bucket pin and tip in the machine frame.
    pub fn joint_positions(&self, theta: &Vector3<f64>) -> JointPositions {
        self.joint_positions_of(&LinkAngles::of(theta))
    }

    /// [`Self::joint_positions`] at a [`Posture`].
    pub fn joint_positions_at(&self, posture: &Posture) -> JointPositions {
        self.joint_positions_of(&posture.links)
    }

    fn joint_positions_of(&self, links: &LinkAngles) -> JointPositions {
        let [l1, l2, l3] = self.lengths();
        let [t1, t2, t3] = links.trig;
        let arm_pin_m = Vector2::new(l1 * t1.cos, l1 * t1.sin);
        let bucket_pin_m = arm_pin_m + Vector2::new(l2 * t2.cos, l2 * t2.sin);
        let tip_m = bucket_pin_m + Vector2::new(l3 * t3.cos, l3 * t3.sin);
        JointPositions {
            boom_foot_m: Vector2::zeros(),
            arm_pin_m,
            bucket_pin_m,
            tip_m,
        }
    }

    /// Closed-form inverse on the digging branch (θ_arm ≤ 0: the arm below the boom),
    /// with every joint checked against its limits. Angles are in (−π, π].
    pub fn inverse(&self, pose: &TipPose) -> Result<Vector3<f64>, IkError> {
        let theta = self.inverse_ignoring_limits(pose)?;
        // Round-off can put an exact limit posture 1e-16 outside; accept and clamp that.
        let widened = JointLimits {
            min_rad: self.limits.min_rad.add_scalar(-LIMIT_TOLERANCE_RAD),
            max_rad: self.limits.max_rad.add_scalar(LIMIT_TOLERANCE_RAD),
        };
        widened.check(&theta)?;
        Ok(self.limits.clamp(&theta))
    }

    /// The digging-branch inverse without the joint-limit check (the wrist must still be
    /// reachable). Angles are in (−π, π].
    pub fn inverse_ignoring_limits(&self, pose: &TipPose) -> Result<Vector3<f64>, IkError> {
        if !(pose.x_m.is_finite() && pose.z_m.is_finite() && pose.phi_rad.is_finite()) {
            return Err(IkError::NotFinite);
        }
        let [l1, l2, l3] = self.lengths();
        // Bucket pin ("wrist") from the tip and the bucket direction.
        let wx = pose.x_m - l3 * pose.phi_rad.cos();
        let wz = pose.z_m - l3 * pose.phi_rad.sin();
        let r2 = wx * wx + wz * wz;
        let cos_arm = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
        // 1e-12 absorbs round-off of poses exactly at full stretch or full fold.
        if !(-1.0 - 1e-12..=1.0 + 1e-12).contains(&cos_arm) {
            return Err(IkError::Unreachable {
                distance_m: r2.sqrt(),
                min_m: (l1 - l2).abs(),
                max_m: l1 + l2,
            });
        }
        let c = cos_arm.clamp(-1.0, 1.0);
        // Digging branch: sin θ_arm ≤ 0.
        let s = -((1.0 - c) * (1.0 + c)).sqrt();
        let arm = s.atan2(c);
        let boom = wrap_angle_rad(wz.atan2(wx) - (l2 * s).atan2(l1 + l2 * c));
        let bucket = wrap_angle_rad(pose.phi_rad - boom - arm);
        Ok(Vector3::new(boom, arm, bucket))
    }

    /// Jacobian J = ∂q/∂θ of q = [p_x, p_z, φ]; det J = L_boom L_arm sin θ_arm.
    pub fn jacobian(&self, theta: &Vector3<f64>) -> Matrix3<f64> {
        self.jacobian_of(&LinkAngles::of(theta))
    }

    /// [`Self::jacobian`] at a [`Posture`].
    pub fn jacobian_at(&self, posture: &Posture) -> Matrix3<f64> {
        self.jacobian_of(&posture.links)
    }

    fn jacobian_of(&self, links: &LinkAngles) -> Matrix3<f64> {
        let [l1, l2, l3] = self.lengths();
        let [t1, t2, t3] = links.trig;
        let (s1, c1) = (l1 * t1.sin, l1 * t1.cos);
        let (s2, c2) = (l2 * t2.sin, l2 * t2.cos);
        let (s3, c3) = (l3 * t3.sin, l3 * t3.cos);
        #[rustfmt::skip]
        let j = Matrix3::new(
            -(s1 + s2 + s3), -(s2 + s3), -s3,
              c1 + c2 + c3,    c2 + c3,   c3,
              1.0,             1.0,       1.0,
        );
        j
    }

    /// Joint torques τ = Jᵀ f balancing a tip wrench f = [f_x (N), f_z (N), m (N·m)]
    /// applied *to* the bucket tip (the τ_ext of eq. 2.1 for a contact force f).
    pub fn tip_wrench_to_joint_torque(
        &self,
        theta: &Vector3<f64>,
        wrench: &Vector3<f64>,
    ) -> Vector3<f64> {
        self.jacobian(theta).transpose() * wrench
    }

    /// The tip wrench f = J⁻ᵀ τ equivalent to joint torques τ; refused when |det J| is
    /// below `min_abs_det_m2` (m²).
    pub fn joint_torque_to_tip_wrench(
        &self,
        theta: &Vector3<f64>,
        torque_nm: &Vector3<f64>,
        min_abs_det_m2: f64,
    ) -> Result<Vector3<f64>, SingularJacobian> {
        let jt = self.jacobian(theta).transpose();
        let det_m2 = jt.determinant();
        let singular = SingularJacobian {
            det_m2,
            min_abs_det_m2,
        };
        if det_m2.is_nan() || det_m2.abs() < min_abs_det_m2 {
            return Err(singular);
        }
        jt.lu()
            .solve(torque_nm)
            .filter(|f| f.iter().all(|v| v.is_finite()))
            .ok_or(singular)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn kin() -> (MachineParams, Kinematics) {
        let p = MachineParams::embedded_default().expect("valid embedded config");
        let k = Kinematics::from_params(&p);
        (p, k)
    }

    fn theta_grid(k: &Kinematics, n: usize) -> Vec<Vector3<f64>> {
        let at = |i: usize, s: usize| {
            k.limits.min_rad[i]
                + (k.limits.max_rad[i] - k.limits.min_rad[i]) * s as f64 / (n - 1) as f64
        };
        let mut v = Vec::new();
        for a in 0..n {
            for b in 0..n {
                for c in 0..n {
                    v.push(Vector3::new(at(0, a), at(1, b), at(2, c)));
                }
            }
        }
        v
    }

    #[test]
    fn forward_reference_postures() {
        // Hand-computed: all links horizontal → tip at L1 + L2 + L3 = 11.45 m (DESIGN §3).
        let (_, k) = kin();
        let q = k.forward(&Vector3::zeros());
        assert!((q.x_m - 11.45).abs() < 1e-12 && q.z_m.abs() < 1e-12 && q.phi_rad == 0.0);
        // Boom vertical, arm horizontal forward, bucket pointing down:
        // arm pin (0, 6.45), bucket pin (3.2, 6.45), tip (3.2, 4.65), φ = −π/2.
        let jp = k.joint_positions(&Vector3::new(FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2));
        assert!((jp.arm_pin_m - Vector2::new(0.0, 6.45)).norm() < 1e-12);
        assert!((jp.bucket_pin_m - Vector2::new(3.2, 6.45)).norm() < 1e-12);
        assert!((jp.tip_m - Vector2::new(3.2, 4.65)).norm() < 1e-12);
    }

    #[test]
    fn working_range_is_dx380lc_like() {
        // Max digging depth below ground (boom foot 2 m up) and max reach, for orientation:
        // DX380LC brochure class ≈ 7.3–7.5 m depth, ≈ 11 m reach (3.2 m arm).
        let (p, k) = kin();
        let mut deepest = f64::INFINITY;
        let mut reach = 0.0_f64;
        for theta in theta_grid(&k, 25) {
            let q = k.forward(&theta);
            deepest = deepest.min(q.z_m);
            reach = reach.max(q.x_m);
        }
        let depth = -(deepest + p.machine.boom_foot_height_m);
        println!(
            "max digging depth {depth:.2} m below ground, max reach {reach:.2} m from the foot pin"
        );
        assert!((6.5..8.5).contains(&depth), "depth {depth}");
    }

    #[test]
    fn ik_of_fk_is_identity_over_the_joint_range() {
        let (_, k) = kin();
        let grid = theta_grid(&k, 11);
        for theta in &grid {
            let q = k.forward(theta);
            let back = k.inverse(&q).unwrap_or_else(|e| panic!("{theta:?}: {e}"));
            assert!((back - theta).amax() < 1e-9, "{theta:?} -> {back:?}");
        }
        assert_eq!(grid.len(), 1331);
    }

    #[test]
    fn fk_of_ik_round_trips_over_the_workspace() {
        // Every pose of a grid over (and beyond) the workspace: either the digging-branch
        // inverse exists and FK(IK(q)) = q, or the wrist is provably out of reach; and
        // `inverse` succeeds exactly when that solution is inside the joint limits.
        let (_, k) = kin();
        let (mut reachable, mut within, mut total) = (0, 0, 0);
        for ix in 0..=20 {
            for iz in 0..=20 {
                for iphi in 0..=12 {
                    let pose = TipPose::new(
                        2.0 + 10.0 * ix as f64 / 20.0,
                        -9.5 + 17.0 * iz as f64 / 20.0,
                        -PI + 1.5 * PI * iphi as f64 / 12.0,
                    );
                    total += 1;
                    match k.inverse_ignoring_limits(&pose) {
                        Ok(theta) => {
                            reachable += 1;
                            let q = k.forward(&theta);
                            assert!(
                                (q.x_m - pose.x_m).abs() < 1e-9 && (q.z_m - pose.z_m).abs() < 1e-9
                            );
                            assert!(wrap_angle_rad(q.phi_rad - pose.phi_rad).abs() < 1e-9);
                            assert!(theta[1] <= 0.0, "digging branch: arm below the boom");
                            let limited = k.inverse(&pose);
                            assert_eq!(limited.is_ok(), k.limits.check(&theta).is_ok(), "{pose:?}");
                            if let Ok(t) = limited {
                                within += 1;
                                assert!((t - theta).amax() < 1e-12);
                            }
                        }
                        Err(IkError::Unreachable {
                            distance_m,
                            min_m,
                            max_m,
                        }) => {
                            assert!(distance_m < min_m || distance_m > max_m, "{pose:?}");
                        }
                        Err(e) => panic!("{pose:?}: unexpected {e}"),
                    }
                }
            }
        }
        println!(
            "FK∘IK: {reachable} of {total} grid poses reachable, {within} inside the joint limits"
        );
        assert!(
            within > 0 && reachable > within,
            "the grid must exercise both outcomes"
        );
    }

    #[test]
    fn ik_errors_name_the_reason() {
        let (_, k) = kin();
        assert!(matches!(
            k.inverse(&TipPose::new(20.0, 0.0, 0.0)),
            Err(IkError::Unreachable { max_m, .. }) if (max_m - 9.65).abs() < 1e-12
        ));
        assert_eq!(
            k.inverse(&TipPose::new(f64::NAN, 0.0, 0.0)),
            Err(IkError::NotFinite)
        );
        // Reachable (same wrist), but the bucket opened 1 rad past its limit.
        let mut theta = Vector3::new(0.3, -1.4, k.limits.max_rad[2] + 1.0);
        let opened = k.forward(&theta);
        match k.inverse(&opened) {
            Err(IkError::JointLimit {
                joint: Joint::Bucket,
                angle_rad,
                ..
            }) => {
                assert!((angle_rad - theta[2]).abs() < 1e-9);
            }
            other => panic!("expected a bucket limit error, got {other:?}"),
        }
        assert!(k.inverse_ignoring_limits(&opened).is_ok());
        theta[2] = -0.5;
        // Boom below its limit.
        theta[0] = k.limits.min_rad[0] - 0.1;
        match k.inverse(&k.forward(&theta)) {
            Err(
                e @ IkError::JointLimit {
                    joint: Joint::Boom, ..
                },
            ) => {
                assert!(e.to_string().starts_with("boom angle"), "{e}");
            }
            other => panic!("expected a boom limit error, got {other:?}"),
        }
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let (_, k) = kin();
        let h = 1e-6;
        for theta in theta_grid(&k, 6) {
            let j = k.jacobian(&theta);
            for c in 0..3 {
                let mut plus = theta;
                let mut minus = theta;
                plus[c] += h;
                minus[c] -= h;
                let fd = (k.forward(&plus).to_vector() - k.forward(&minus).to_vector()) / (2.0 * h);
                let col = j.column(c);
                assert!(
                    (col - fd).norm() <= 1e-6 * col.norm(),
                    "column {c} at {theta:?}"
                );
            }
            // Closed-form determinant.
            let det = k.boom_length_m * k.arm_length_m * theta[1].sin();
            assert!((j.determinant() - det).abs() < 1e-9 * det.abs());
        }
    }

    #[test]
    fn wrench_maps_round_trip_and_refuse_singularities() {
        let (_, k) = kin();
        let theta = Vector3::new(0.35, -1.4, -0.5);
        let f = Vector3::new(-120e3, 80e3, 15e3);
        let tau = k.tip_wrench_to_joint_torque(&theta, &f);
        // Virtual work: f · (J δθ) = τ · δθ.
        let dtheta = Vector3::new(1e-3, -2e-3, 3e-3);
        let dq = k.jacobian(&theta) * dtheta;
        assert!((f.dot(&dq) - tau.dot(&dtheta)).abs() < 1e-9 * f.norm());
        let back = k
            .joint_torque_to_tip_wrench(&theta, &tau, 1e-3)
            .expect("regular");
        assert!((back - f).norm() < 1e-6);
        // A pure vertical tip force: the bucket torque is the force times the horizontal
        // lever from the bucket pin to the tip.
        let jp = k.joint_positions(&theta);
        let down = Vector3::new(0.0, -10e3, 0.0);
        let t = k.tip_wrench_to_joint_torque(&theta, &down);
        assert!((t[2] - (-10e3) * (jp.tip_m.x - jp.bucket_pin_m.x)).abs() < 1e-6);
        // Arm stretched straight: det J = 0.
        let straight = Vector3::new(0.2, 0.0, -0.3);
        assert!(k.joint_torque_to_tip_wrench(&straight, &tau, 1e-3).is_err());
    }
}
