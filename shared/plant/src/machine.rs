//! The machine's arm as the plant moves it: rigid-body dynamics (eq. 2.1, from
//! `exc-model`) driven by valve-controlled cylinders that follow joint references up to
//! their flow limit and saturate at relief pressure.
//!
//! Hydraulic model (an estimate, stated): each valve-controlled cylinder acts as a flow
//! source — the pressure rises to whatever moves the load at the commanded speed, within a
//! response time constant — until the force it needs exceeds the relief force, where it
//! saturates. A saturated cylinder that barely moves is *stalled* (DESIGN §8): the
//! reference runs on, the servo error grows, the log shows it.

use exc_model::{ArmDynamics, ExcavatorModel, Joint, MachineParams, Posture};
use nalgebra::Vector3;

use crate::PlantError;

/// Servo and valve constants of the plant (all estimates for a 38 t class machine).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoParams {
    /// Largest cylinder speed each valve's flow allows `[boom, arm, bucket]` (estimate:
    /// ≈ 2 × 300 L/min pump flow over the boom head area ≈ 0.045 m² gives ≈ 0.22 m/s).
    pub max_cylinder_speed_m_s: [f64; 3],
    /// Position loop gain of the machine's joint servo (estimate).
    pub position_gain_per_s: f64,
    /// Time constant of the pressure build-up that makes the flow (estimate).
    pub response_s: f64,
    /// Tank-side (return) pressure (estimate).
    pub return_pressure_pa: f64,
    /// Below this cylinder speed a saturated cylinder counts as stalled.
    pub stall_speed_m_s: f64,
}

impl Default for ServoParams {
    fn default() -> Self {
        Self {
            max_cylinder_speed_m_s: [0.22, 0.30, 0.35],
            position_gain_per_s: 6.0,
            response_s: 0.03,
            return_pressure_pa: 0.5e6,
            stall_speed_m_s: 0.01,
        }
    }
}

/// What the arm did in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmStep {
    /// Actuator joint torques τ_u.
    pub actuator_torque_nm: Vector3<f64>,
    /// Cylinder forces (head minus rod side).
    pub cylinder_force_n: Vector3<f64>,
    /// Head-side pressures.
    pub head_pressure_pa: Vector3<f64>,
    /// Rod-side pressures.
    pub rod_pressure_pa: Vector3<f64>,
    /// Cylinders at relief and (nearly) not moving, away from their end stops.
    pub stalled: [bool; 3],
    /// Cylinders at relief (moving or not).
    pub saturated: [bool; 3],
    /// Cylinder force over the relief force in its direction (1 at relief; 0 at an end
    /// stop, where relief is the stop working, not a load).
    pub relief_ratio: [f64; 3],
}

/// The arm's state and its hydraulics.
#[derive(Debug, Clone)]
pub struct HydraulicArm {
    /// The machine model (its dynamics carry the current payload).
    pub model: ExcavatorModel,
    servo: ServoParams,
    relief_pressure_pa: f64,
    theta: Vector3<f64>,
    theta_dot: Vector3<f64>,
}

/// The terms of one arm state that every step from it shares ([`HydraulicArm::terms`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmTerms {
    theta: Vector3<f64>,
    theta_dot: Vector3<f64>,
    /// M, C, g and friction at the state.
    pub dynamics: exc_model::DynamicsAt,
    /// The cylinders' moment arms (m).
    pub arms: Vector3<f64>,
}

impl HydraulicArm {
    /// An arm at rest at `theta`.
    pub fn new(
        params: &MachineParams,
        servo: ServoParams,
        theta: Vector3<f64>,
    ) -> Result<Self, PlantError> {
        let model = ExcavatorModel::new(params).map_err(|e| PlantError::Config(e.to_string()))?;
        Ok(Self {
            model,
            servo,
            relief_pressure_pa: params.hydraulics.relief_pressure_pa,
            theta,
            theta_dot: Vector3::zeros(),
        })
    }

    /// Joint angles.
    pub fn theta(&self) -> Vector3<f64> {
        self.theta
    }

    /// Joint rates.
    pub fn theta_dot(&self) -> Vector3<f64> {
        self.theta_dot
    }

    /// One step of `dt_s`: follow `angle_ref` / `rate_ref` against the external joint
    /// torque `tau_ext` (soil and obstacles at the tip).
    pub fn step(
        &mut self,
        angle_ref: &Vector3<f64>,
        rate_ref: &Vector3<f64>,
        tau_ext: &Vector3<f64>,
        dt_s: f64,
    ) -> Result<ArmStep, PlantError> {
        let terms = self.terms();
        self.step_with(&terms, angle_ref, rate_ref, tau_ext, dt_s)
    }

    /// What every step from the arm's present state shares, whatever torque it is given:
    /// the dynamics' terms and the cylinders' moment arms.
    pub fn terms(&self) -> ArmTerms {
        self.terms_at(&Posture::new(&self.theta))
    }

    /// [`Self::terms`] from the present joint angles' `posture`.
    pub fn terms_at(&self, posture: &Posture) -> ArmTerms {
        debug_assert_eq!(posture.theta(), &self.theta, "posture of another state");
        ArmTerms {
            theta: self.theta,
            theta_dot: self.theta_dot,
            dynamics: self.model.dynamics.at_posture(posture, &self.theta_dot),
            arms: self.model.cylinders.moment_arms_m(&self.theta),
        }
    }

    /// [`Self::step`] with `terms` of the present state ([`Self::terms`]): the plant
    /// predicts a step with and without a load from one set of terms.
    pub fn step_with(
        &mut self,
        terms: &ArmTerms,
        angle_ref: &Vector3<f64>,
        rate_ref: &Vector3<f64>,
        tau_ext: &Vector3<f64>,
        dt_s: f64,
    ) -> Result<ArmStep, PlantError> {
        let drive = self.drive(terms, angle_ref, rate_ref)?;
        self.step_driven(&drive, tau_ext, dt_s)
    }

    /// Where [`Self::step_with`] would take the arm, leaving it where it is (the plant
    /// weighs a step's prediction before it takes one).
    pub fn predict(
        &self,
        terms: &ArmTerms,
        angle_ref: &Vector3<f64>,
        rate_ref: &Vector3<f64>,
        tau_ext: &Vector3<f64>,
        dt_s: f64,
    ) -> Result<Prediction, PlantError> {
        self.predict_driven(&self.drive(terms, angle_ref, rate_ref)?, tau_ext, dt_s)
    }

    /// What every step from the present state towards `angle_ref` / `rate_ref` shares,
    /// whatever external torque it meets ([`Self::predict_driven`]).
    pub fn drive<'t>(
        &self,
        terms: &'t ArmTerms,
        angle_ref: &Vector3<f64>,
        rate_ref: &Vector3<f64>,
    ) -> Result<ArmDrive<'t>, PlantError> {
        self.check_state(terms)?;
        let theta_dot = self.theta_dot;
        let at = &terms.dynamics;
        let arms = terms.arms;
        // Valve: the commanded joint rate, limited by the flow each valve can pass.
        let mut rate_cmd = rate_ref + (angle_ref - self.theta) * self.servo.position_gain_per_s;
        for j in 0..3 {
            let limit = self.servo.max_cylinder_speed_m_s[j] / arms[j].abs().max(1e-3);
            rate_cmd[j] = rate_cmd[j].clamp(-limit, limit);
        }
        // Flow source: the torque that brings the rate to the command within
        // `response_s`, before the load (which [`Self::predict_driven`] subtracts).
        let unloaded_nm = at.mass * (rate_cmd - theta_dot) / self.servo.response_s
            + at.coriolis * theta_dot
            + at.gravity
            + at.friction;
        Ok(ArmDrive { terms, unloaded_nm })
    }

    /// Refuses `terms` of another state than the present one.
    fn check_state(&self, terms: &ArmTerms) -> Result<(), PlantError> {
        if terms.theta != self.theta || terms.theta_dot != self.theta_dot {
            return Err(PlantError::Diverged(
                "arm step: the terms are of another state".into(),
            ));
        }
        Ok(())
    }

    /// [`Self::step_with`] from a [`Self::drive`] of the present state.
    pub fn step_driven(
        &mut self,
        drive: &ArmDrive,
        tau_ext: &Vector3<f64>,
        dt_s: f64,
    ) -> Result<ArmStep, PlantError> {
        let next = self.predict_driven(drive, tau_ext, dt_s)?;
        self.take(&next);
        Ok(next.step)
    }

    /// [`Self::predict`] from a [`Self::drive`] of the present state.
    pub fn predict_driven(
        &self,
        drive: &ArmDrive,
        tau_ext: &Vector3<f64>,
        dt_s: f64,
    ) -> Result<Prediction, PlantError> {
        let mut out = ArmStep::default();
        let (next, next_rate) = self.motion(drive, tau_ext, dt_s, &mut out)?;
        let cylinders = &self.model.cylinders;
        let limits = &self.model.kinematics.limits;
        for joint in Joint::ALL {
            let j = joint.index();
            let cylinder = cylinders.cylinder(joint);
            let force = out.cylinder_force_n[j];
            // Pressures that make this force, with the other side at return pressure.
            let p_return = self.servo.return_pressure_pa;
            if force >= 0.0 {
                out.rod_pressure_pa[j] = p_return;
                out.head_pressure_pa[j] =
                    (force + cylinder.rod_annulus_area_m2 * p_return) / cylinder.head_area_m2;
            } else {
                out.head_pressure_pa[j] = p_return;
                out.rod_pressure_pa[j] =
                    (cylinder.head_area_m2 * p_return - force) / cylinder.rod_annulus_area_m2;
            }
            let speed = (drive.terms.arms[j] * next_rate[j]).abs();
            // A cylinder held at the end of its stroke also reaches relief with the valve
            // open; that is the stop working, not a stall against the load.
            let at_stop = next[j] <= limits.min_rad[j] || next[j] >= limits.max_rad[j];
            out.stalled[j] = out.saturated[j] && speed < self.servo.stall_speed_m_s && !at_stop;
            let (min_n, max_n) = cylinder.force_limits_n(self.relief_pressure_pa);
            out.relief_ratio[j] = match (at_stop, force >= 0.0) {
                (true, _) => 0.0,
                (false, true) => force / max_n,
                (false, false) => force / min_n,
            };
        }
        Ok(Prediction {
            step: out,
            theta: next,
            theta_dot: next_rate,
        })
    }

    /// The joint rates [`Self::predict_driven`] would end the step with, without the
    /// pressures and relief figures (the plant's probe of the free motion).
    pub fn rates_driven(
        &self,
        drive: &ArmDrive,
        tau_ext: &Vector3<f64>,
        dt_s: f64,
    ) -> Result<Vector3<f64>, PlantError> {
        Ok(self
            .motion(drive, tau_ext, dt_s, &mut ArmStep::default())?
            .1)
    }

    /// The step's joint angles and rates; its cylinder forces and torques into `out`.
    #[inline(always)]
    fn motion(
        &self,
        drive: &ArmDrive,
        tau_ext: &Vector3<f64>,
        dt_s: f64,
        out: &mut ArmStep,
    ) -> Result<(Vector3<f64>, Vector3<f64>), PlantError> {
        let terms = drive.terms;
        self.check_state(terms)?;
        let theta = self.theta;
        let theta_dot = self.theta_dot;
        let at = &terms.dynamics;
        let cylinders = &self.model.cylinders;
        let arms = terms.arms;
        let wanted = drive.unloaded_nm - tau_ext;

        for joint in Joint::ALL {
            let j = joint.index();
            let cylinder = cylinders.cylinder(joint);
            let arm = arms[j];
            let force_wanted = if arm.abs() > 1e-6 {
                wanted[j] / arm
            } else {
                0.0
            };
            let (min_n, max_n) = cylinder.force_limits_n(self.relief_pressure_pa);
            let force = force_wanted.clamp(min_n, max_n);
            out.saturated[j] = force != force_wanted;
            out.cylinder_force_n[j] = force;
            out.actuator_torque_nm[j] = force * arm;
        }
        let theta_ddot =
            ArmDynamics::forward_dynamics_at(at, &theta_dot, &(out.actuator_torque_nm + tau_ext))
                .map_err(|e| PlantError::Diverged(format!("arm dynamics: {e}")))?;
        // Semi-implicit Euler. A joint that would pass its limit meets the cylinder's end
        // stop (estimate: rigid): it stops there, and the stop's reaction is solved for —
        // the other joints move under M_FF θ̈_F = (M θ̈)_F with the stopped joints' θ̈ = 0.
        // (Clamping alone would let the stopped joint's load leak into the others through
        // M's coupling terms and feed energy into the arm.)
        let limits = &self.model.kinematics.limits;
        let mut theta_ddot = theta_ddot;
        let mut stopped = [false; 3];
        for _ in 0..3 {
            let rate = theta_dot + theta_ddot * dt_s;
            let ahead = theta + rate * dt_s;
            let mut changed = false;
            for j in 0..3 {
                let past = (ahead[j] < limits.min_rad[j] && rate[j] < 0.0)
                    || (ahead[j] > limits.max_rad[j] && rate[j] > 0.0);
                if past && !stopped[j] {
                    stopped[j] = true;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
            let mass = at.mass;
            let load = mass * theta_ddot;
            // A stopped joint's rate goes to zero this step: θ̈_j = −θ̇_j / dt, whose
            // coupling load moves to the right-hand side of the free rows.
            let mut a = mass;
            let mut b = load;
            for j in (0..3).filter(|&j| stopped[j]) {
                let forced = -theta_dot[j] / dt_s;
                for i in 0..3 {
                    b[i] -= mass[(i, j)] * forced;
                }
            }
            for j in (0..3).filter(|&j| stopped[j]) {
                for i in 0..3 {
                    a[(i, j)] = 0.0;
                    a[(j, i)] = 0.0;
                }
                a[(j, j)] = 1.0;
                b[j] = -theta_dot[j] / dt_s;
            }
            // A's free block is a principal block of the SPD mass matrix: invertible.
            if let Some(solved) = a.lu().solve(&b) {
                theta_ddot = solved;
            }
        }
        let mut next_rate = theta_dot + theta_ddot * dt_s;
        let mut next = theta + next_rate * dt_s;
        for j in 0..3 {
            if next[j] < limits.min_rad[j] || next[j] > limits.max_rad[j] {
                next[j] = next[j].clamp(limits.min_rad[j], limits.max_rad[j]);
                next_rate[j] = 0.0;
            }
        }
        if !(next.iter().chain(next_rate.iter()).all(|v| v.is_finite())) {
            return Err(PlantError::Diverged(format!(
                "arm state not finite (θ = {next:?}, θ̇ = {next_rate:?})"
            )));
        }
        Ok((next, next_rate))
    }

    /// Moves the arm to a [`Self::predict`]ion made from its present state.
    pub fn take(&mut self, prediction: &Prediction) {
        self.theta = prediction.theta;
        self.theta_dot = prediction.theta_dot;
    }
}

/// A step's references and the state's terms, with the torque its flow source wants
/// before the load ([`HydraulicArm::drive`]): the plant weighs up to three loads per step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmDrive<'t> {
    terms: &'t ArmTerms,
    /// M (θ̇_cmd − θ̇) / response + C θ̇ + g + friction (N·m).
    unloaded_nm: Vector3<f64>,
}

/// One step's outcome before the arm takes it ([`HydraulicArm::predict`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// What the arm did.
    pub step: ArmStep,
    /// Joint angles after the step (rad).
    pub theta: Vector3<f64>,
    /// Joint rates after the step (rad/s).
    pub theta_dot: Vector3<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_from_shared_terms_is_the_step_and_terms_of_another_state_are_refused() {
        let params = MachineParams::embedded_default().unwrap();
        let theta = Vector3::new(0.35, -1.4, -0.5);
        let mut a = HydraulicArm::new(&params, ServoParams::default(), theta).unwrap();
        let mut b = a.clone();
        let (angle_ref, rate_ref) = (theta + Vector3::new(0.01, 0.0, -0.01), Vector3::zeros());
        let tau = Vector3::new(2e4, -1e4, 5e3);
        let terms = b.terms();
        assert_eq!(
            a.step(&angle_ref, &rate_ref, &tau, 1e-3).unwrap(),
            b.step_with(&terms, &angle_ref, &rate_ref, &tau, 1e-3)
                .unwrap()
        );
        assert_eq!((a.theta(), a.theta_dot()), (b.theta(), b.theta_dot()));
        // b has moved on: its old terms no longer describe it.
        assert!(
            b.step_with(&terms, &angle_ref, &rate_ref, &tau, 1e-3)
                .is_err()
        );
    }

    #[test]
    fn one_drive_weighs_any_load_as_a_prediction_does() {
        let params = MachineParams::embedded_default().unwrap();
        let mut arm = HydraulicArm::new(&params, ServoParams::default(), Vector3::zeros()).unwrap();
        let (angle_ref, rate_ref) = (Vector3::new(0.4, -1.5, -0.9), Vector3::new(0.1, 0.0, -0.2));
        for step in 0..200 {
            let terms = arm.terms();
            let drive = arm.drive(&terms, &angle_ref, &rate_ref).unwrap();
            // Free, loaded, and past relief (the bucket against a wall).
            for tau in [
                Vector3::zeros(),
                Vector3::new(4e4, -2e4, 1e4),
                Vector3::new(-9e5, 6e5, -4e5),
            ] {
                let predicted = arm
                    .predict(&terms, &angle_ref, &rate_ref, &tau, 1e-3)
                    .unwrap();
                assert_eq!(arm.predict_driven(&drive, &tau, 1e-3).unwrap(), predicted);
                assert_eq!(
                    arm.rates_driven(&drive, &tau, 1e-3).unwrap(),
                    predicted.theta_dot,
                    "step {step}"
                );
            }
            arm.step(&angle_ref, &rate_ref, &Vector3::new(4e4, -2e4, 1e4), 1e-3)
                .unwrap();
            // The arm moved on: the drive of its last state is refused.
            assert!(arm.predict_driven(&drive, &Vector3::zeros(), 1e-3).is_err());
            assert!(arm.rates_driven(&drive, &Vector3::zeros(), 1e-3).is_err());
        }
    }

    #[test]
    fn an_end_stop_holds_its_load_without_driving_the_other_joints() {
        let params = MachineParams::embedded_default().unwrap();
        // The bucket against its curl stop, boom and arm told to stay where they are.
        let theta = Vector3::new(0.2, -1.5, -2.2);
        let mut arm = HydraulicArm::new(&params, ServoParams::default(), theta).unwrap();
        // 2 MN·m curling the bucket further into its stop (a stuck bucket in the soil).
        let tau_ext = Vector3::new(0.0, 0.0, -2.0e6);
        for _ in 0..500 {
            arm.step(&theta, &Vector3::zeros(), &tau_ext, 1e-3).unwrap();
        }
        assert_eq!(arm.theta()[2], -2.2, "the stop holds");
        // The stop's reaction carries the load: the other joints stay near their
        // references (clamping alone let this load spin boom and arm at > 1 rad/s).
        for j in 0..2 {
            assert!(
                (arm.theta()[j] - theta[j]).abs() < 0.02 && arm.theta_dot()[j].abs() < 0.05,
                "joint {j}: θ = {}, θ̇ = {}",
                arm.theta()[j],
                arm.theta_dot()[j]
            );
        }
    }
}
