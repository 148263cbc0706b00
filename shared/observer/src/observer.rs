//! The observer itself: state, one step per sample, and the tip wrench.

use exc_model::{ArmDynamics, Cylinders, ExcavatorModel, Kinematics};
use nalgebra::{Matrix2, Vector2, Vector3};

use crate::{ObserverConfig, ObserverError};

/// Field names of [`ObserverInput`], for [`ObserverError::NotFinite`].
const INPUT_FIELDS: [[&str; 3]; 4] = [
    [
        "joint_angle_rad[0]",
        "joint_angle_rad[1]",
        "joint_angle_rad[2]",
    ],
    [
        "joint_rate_rad_s[0]",
        "joint_rate_rad_s[1]",
        "joint_rate_rad_s[2]",
    ],
    [
        "head_pressure_pa[0]",
        "head_pressure_pa[1]",
        "head_pressure_pa[2]",
    ],
    [
        "rod_pressure_pa[0]",
        "rod_pressure_pa[1]",
        "rod_pressure_pa[2]",
    ],
];

/// One sample of the measurements the observer uses, all `[boom, arm, bucket]` (the
/// names and order of `MachineState`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObserverInput {
    /// Joint angles θ (rad), `exc-model` conventions.
    pub joint_angle_rad: [f64; 3],
    /// Joint rates θ̇ (rad/s).
    pub joint_rate_rad_s: [f64; 3],
    /// Head-side cylinder pressures (Pa).
    pub head_pressure_pa: [f64; 3],
    /// Rod-side cylinder pressures (Pa).
    pub rod_pressure_pa: [f64; 3],
}

impl ObserverInput {
    /// `Ok` if every value is finite, else the first field that is not.
    fn check_finite(&self) -> Result<(), ObserverError> {
        let groups = [
            &self.joint_angle_rad,
            &self.joint_rate_rad_s,
            &self.head_pressure_pa,
            &self.rod_pressure_pa,
        ];
        for (values, names) in groups.into_iter().zip(&INPUT_FIELDS) {
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(ObserverError::NotFinite { field: names[i] });
            }
        }
        Ok(())
    }
}

/// The observer's answer for one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExternalForceEstimate {
    /// Estimated external joint torque τ_ext = r `[boom, arm, bucket]` (N·m): each joint a
    /// first-order lag (time constant 1/K_O) of the true one.
    pub tau_ext_nm: Vector3<f64>,
    /// Tip wrench the environment applies on the bucket, f_ext = J⁻ᵀ τ_ext:
    /// [f_x (N), f_z (N), m (N·m)], machine frame, m about the tip positive towards
    /// increasing φ.
    pub tip_wrench: Vector3<f64>,
    /// |(f_x, f_z)|, the magnitude of the tip force (N; the moment is not included).
    pub force_norm_n: f64,
    /// |det J| was below `singular_det_m2`: the wrench is a damped least-squares answer.
    /// Its component along a straight (or folded) arm's line is then attenuated — that
    /// force passes through the boom and arm pins and is not observable from the joint
    /// torques — while the observable part is kept (scaled by σ²/(σ² + λ²), ≥ 0.99 for
    /// the reference damping). `tau_ext_nm` is unaffected.
    pub near_singular: bool,
    /// det J = L_boom L_arm sin θ_arm at this sample (m²).
    pub jacobian_det_m2: f64,
}

/// Momentum-based disturbance observer (thesis eq. 2.2 as corrected in the crate docs).
///
/// Call [`MomentumObserver::step`] once per sample, every `step_s`. The first step after
/// [`MomentumObserver::new`] or [`MomentumObserver::reset`] anchors p(0) at that sample
/// and returns a zero estimate; from there the estimate rises towards τ_ext with the
/// first-order lag 1/K_O, whether or not the bucket was in contact at the anchor.
///
/// A dropped sample (two samples' motion seen as one `step_s`) makes a transient of about
/// K_O T (M θ̈ + τ_ext) that decays with 1/K_O; a long gap should be treated as stale data.
/// No allocation; per step one M(θ), one C(θ, θ̇), g, friction, the cylinder moment arms
/// and J are evaluated: ≈ 0.55 µs in a release build on the 2-core development machine
/// (measured once, outside the tests), nearly all of it in those `exc-model` calls.
#[derive(Debug, Clone, PartialEq)]
pub struct MomentumObserver {
    kinematics: Kinematics,
    dynamics: ArmDynamics,
    cylinders: Cylinders,
    config: ObserverConfig,
    /// K_O (s⁻¹), diagonal.
    gain_per_s: Vector3<f64>,
    /// Whether p(0) has been taken.
    anchored: bool,
    /// p(0) = M θ̇ at the anchor (plus payload re-anchoring shifts).
    momentum_0: Vector3<f64>,
    /// I_k.
    integral: Vector3<f64>,
    /// r_k = τ_ext estimate.
    residual: Vector3<f64>,
    /// r_k through the output low-pass (what is published).
    filtered: Vector3<f64>,
    /// Smoothing factor of the output low-pass (1 = off).
    output_alpha: f64,
    /// The known torque τ_u − τ_μ + Cᵀθ̇ − g at the last accepted sample.
    known_torque: Vector3<f64>,
    /// The last accepted sample's θ and θ̇ (for re-anchoring on a payload change).
    last_theta: Vector3<f64>,
    last_theta_dot: Vector3<f64>,
}

impl MomentumObserver {
    /// An observer of the machine `model` (its dynamics' payload, usually none, is the
    /// observer's starting payload estimate). Refuses an invalid `config`, naming the key.
    pub fn new(model: &ExcavatorModel, config: &ObserverConfig) -> Result<Self, ObserverError> {
        config.validate()?;
        Ok(Self {
            kinematics: model.kinematics,
            dynamics: model.dynamics,
            cylinders: model.cylinders,
            config: *config,
            gain_per_s: Vector3::from(config.gain_per_s()),
            anchored: false,
            momentum_0: Vector3::zeros(),
            integral: Vector3::zeros(),
            residual: Vector3::zeros(),
            filtered: Vector3::zeros(),
            output_alpha: if config.output_lowpass_hz > 0.0 {
                1.0 - (-std::f64::consts::TAU * config.output_lowpass_hz * config.step_s).exp()
            } else {
                1.0
            },
            known_torque: Vector3::zeros(),
            last_theta: Vector3::zeros(),
            last_theta_dot: Vector3::zeros(),
        })
    }

    /// Forgets the history: the next [`MomentumObserver::step`] anchors p(0) and returns
    /// zero (the payload estimate is kept).
    pub fn reset(&mut self) {
        self.anchored = false;
        self.momentum_0 = Vector3::zeros();
        self.integral = Vector3::zeros();
        self.residual = Vector3::zeros();
        self.filtered = Vector3::zeros();
    }

    /// The validated configuration.
    pub fn config(&self) -> &ObserverConfig {
        &self.config
    }

    /// The current estimate of τ_ext (N·m), zero before the first step after a reset
    /// (after the output low-pass, if configured).
    pub fn tau_ext_nm(&self) -> Vector3<f64> {
        self.filtered
    }

    /// The payload mass the observer's model carries (kg).
    pub fn payload_estimate_kg(&self) -> f64 {
        self.dynamics.payload_kg()
    }

    /// Tells the observer's model the bucket payload (a point mass at (along, across) in
    /// the bucket frame, as `ArmDynamics::set_payload`), so that its weight and inertia
    /// stop appearing in τ_ext. p(0) (and the last sample's known torque) are re-expressed
    /// with the new model at the last sample, so the estimate does not jump; it moves to
    /// the new value with the usual lag.
    pub fn set_payload_estimate(
        &mut self,
        mass_kg: f64,
        com_along_m: f64,
        com_across_m: f64,
    ) -> Result<(), ObserverError> {
        let (theta, rate) = (self.last_theta, self.last_theta_dot);
        let terms = |d: &ArmDynamics| {
            (
                d.mass_matrix(&theta) * rate,
                d.coriolis_matrix(&theta, &rate).tr_mul(&rate) - d.gravity_torque(&theta),
            )
        };
        let (momentum_before, known_before) = terms(&self.dynamics);
        self.dynamics
            .set_payload(mass_kg, com_along_m, com_across_m)?;
        if self.anchored {
            let (momentum_after, known_after) = terms(&self.dynamics);
            self.momentum_0 += momentum_after - momentum_before;
            self.known_torque += known_after - known_before;
        }
        Ok(())
    }

    /// One sample: the estimate of τ_ext and the tip wrench. τ_u comes from the pressures
    /// through the cylinder model. A NaN or infinite input is refused, naming the field,
    /// and the observer state is left exactly as it was (the caller holds and says why).
    pub fn step(&mut self, input: &ObserverInput) -> Result<ExternalForceEstimate, ObserverError> {
        input.check_finite()?;
        let theta = Vector3::from(input.joint_angle_rad);
        let theta_dot = Vector3::from(input.joint_rate_rad_s);
        let momentum = self.dynamics.mass_matrix(&theta) * theta_dot;
        let d = &self.dynamics;
        let tau_u = self.cylinders.joint_torque_from_pressures(
            &theta,
            &input.head_pressure_pa,
            &input.rod_pressure_pa,
        );
        // ṗ − τ_ext = τ_u − τ_μ + Cᵀθ̇ − g (friction subtracted: see the crate docs).
        let known = tau_u - d.friction_torque(&theta_dot)
            + d.coriolis_matrix(&theta, &theta_dot).tr_mul(&theta_dot)
            - d.gravity_torque(&theta);
        let (momentum_0, integral, residual) = if self.anchored {
            // Trapezoid over the sample interval for the measured terms (second order;
            // see the crate docs), rectangle for the residual's own feedback.
            let integral = self.integral
                + ((known + self.known_torque) * 0.5 + self.residual) * self.config.step_s;
            let residual = self
                .gain_per_s
                .component_mul(&(momentum - self.momentum_0 - integral));
            (self.momentum_0, integral, residual)
        } else {
            (momentum, Vector3::zeros(), Vector3::zeros())
        };
        let filtered = self.filtered + (residual - self.filtered) * self.output_alpha;
        let (tip_wrench, det, near_singular) = tip_wrench(
            &self.kinematics,
            &theta,
            &filtered,
            self.config.singular_det_m2,
            self.config.singular_damping_m,
        );
        if !(residual
            .iter()
            .chain(tip_wrench.iter())
            .all(|v| v.is_finite())
            && integral.iter().all(|v| v.is_finite()))
        {
            return Err(ObserverError::EstimateNotFinite);
        }
        self.anchored = true;
        self.momentum_0 = momentum_0;
        self.integral = integral;
        self.residual = residual;
        self.filtered = filtered;
        self.known_torque = known;
        self.last_theta = theta;
        self.last_theta_dot = theta_dot;
        Ok(ExternalForceEstimate {
            tau_ext_nm: filtered,
            tip_wrench,
            force_norm_n: tip_wrench[0].hypot(tip_wrench[1]),
            near_singular,
            jacobian_det_m2: det,
        })
    }
}

/// f = J⁻ᵀ τ for q = [p_x, p_z, φ], with damped least squares near the singularity.
/// Returns (wrench, det J, near_singular).
///
/// Jᵀ f = τ splits: τ_boom − τ_arm = l₁ n₁·(f_x, f_z) and τ_arm − τ_bucket = l₂ n₂·(f_x, f_z)
/// with n_i the unit normal of link i (a 2×2 system A (f_x, f_z) = b in metres, det A =
/// det J), then m = τ_bucket − l₃ n₃·(f_x, f_z). Only the 2×2 part can be singular, and its
/// units are homogeneous, so the damping λ is a length. Below the threshold,
/// λ² = λ₀² (1 − (det/threshold)²): zero at the threshold (continuous), λ₀ at det = 0.
fn tip_wrench(
    kinematics: &Kinematics,
    theta: &Vector3<f64>,
    tau_nm: &Vector3<f64>,
    singular_det_m2: f64,
    damping_m: f64,
) -> (Vector3<f64>, f64, bool) {
    let j = kinematics.jacobian(theta);
    // J's columns are sums of the link vectors rotated by 90°: differences give each link.
    let link = |k: usize| -> Vector2<f64> {
        if k == 2 {
            Vector2::new(j[(0, 2)], j[(1, 2)])
        } else {
            Vector2::new(j[(0, k)] - j[(0, k + 1)], j[(1, k)] - j[(1, k + 1)])
        }
    };
    let (n1, n2, n3) = (link(0), link(1), link(2));
    let a = Matrix2::new(n1.x, n1.y, n2.x, n2.y);
    let b = Vector2::new(tau_nm[0] - tau_nm[1], tau_nm[1] - tau_nm[2]);
    let det = a.determinant();
    let near_singular = det.abs() < singular_det_m2;
    let force = if near_singular {
        let lambda2 = damping_m * damping_m * (1.0 - (det / singular_det_m2).powi(2));
        let normal = a.tr_mul(&a) + Matrix2::identity() * lambda2;
        // Symmetric 2×2 with λ² > 0 or det ≠ 0: positive definite, closed-form inverse.
        let inv = Matrix2::new(
            normal[(1, 1)],
            -normal[(0, 1)],
            -normal[(1, 0)],
            normal[(0, 0)],
        ) / normal.determinant();
        inv * a.tr_mul(&b)
    } else {
        Matrix2::new(a[(1, 1)], -a[(0, 1)], -a[(1, 0)], a[(0, 0)]) * b / det
    };
    let moment = tau_nm[2] - n3.dot(&force);
    (Vector3::new(force.x, force.y, moment), det, near_singular)
}

#[cfg(test)]
mod tests;
