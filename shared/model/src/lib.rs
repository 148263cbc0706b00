//! Machine model of a DX380LC-class excavator's digging arm (thesis §2.2, eq. 2.1).
//!
//! What it is: the pure math every other component needs about the machine — parameters
//! ([`MachineParams`], parsed and validated from `config/excavator.toml`), planar
//! kinematics of boom, arm and bucket ([`Kinematics`]: forward, closed-form inverse,
//! Jacobian), rigid-body dynamics M(θ)θ̈ + C(θ,θ̇)θ̇ + g(θ) + F_s sign(θ̇) + F_v θ̇ = τ
//! ([`ArmDynamics`]) and the hydraulic cylinders that turn pressures into joint torques
//! ([`Cylinders`]). [`ExcavatorModel`] bundles the three, built from validated parameters.
//!
//! What it is not: a simulator (no integrator, soil, valves or base motion — that is
//! `exc-plant`), an observer (`exc-observer` uses M, C, g and the Jacobian from here), or
//! anything with I/O beyond reading its own config text. No clocks, no globals, and no
//! allocation in the per-step functions (all vectors and matrices are nalgebra
//! stack types).
//!
//! # Conventions
//!
//! * **Machine frame** (thesis Fig. 2.2): planar, origin at the boom foot pin, x forward,
//!   z up. The ground under the tracks is at `z = -machine.boom_foot_height_m`.
//! * **Joint angles** θ = [θ_boom, θ_arm, θ_bucket]: θ_boom from the machine's
//!   horizontal to the boom line (foot pin → arm pin), θ_arm from the boom line to the arm
//!   line (arm pin → bucket pin), θ_bucket from the arm line to the bucket line (bucket
//!   pin → tip). All positive counter-clockwise seen with x to the right and z up. So
//!   boom up is +θ_boom; arm crowd (tip pulled towards the machine) is −θ_arm; bucket
//!   curl is −θ_bucket. In the digging posture θ_arm < 0 (the arm hangs below the boom).
//! * **Tip pose** q = [p_x, p_z, φ] with φ = θ1 + θ2 + θ3, the direction of the bucket
//!   pin → tip line ([`TipPose`]).
//! * **Tip wrench** [f_x, f_z, m] in newtons and newton-metres, m about the tip and
//!   positive in the direction of increasing φ; τ = Jᵀ f.
//! * **Torques** τ are the joint-space generalised forces of eq. 2.1, positive in the
//!   direction of positive θ. [`ArmDynamics::gravity_torque`] is the g(θ) of eq. 2.1
//!   (= +∂V/∂θ, the torque that *holds* the arm); the torque gravity exerts is −g(θ).
//! * **Cylinders**: extending the boom cylinders raises the boom (∂l/∂θ_boom > 0), extending
//!   the arm cylinder crowds the arm (∂l/∂θ_arm < 0), extending the bucket cylinder curls
//!   the bucket (∂l/∂θ_bucket < 0). Validation refuses geometry that breaks this.
//!
//! # Example
//!
//! ```
//! use exc_model::{ExcavatorModel, MachineParams, TipPose};
//! use nalgebra::Vector3;
//!
//! let params = MachineParams::embedded_default()?;
//! let model = ExcavatorModel::new(&params)?;
//! let theta = Vector3::new(0.35, -1.4, -0.5);
//! let tip: TipPose = model.kinematics.forward(&theta);
//! let back = model.kinematics.inverse(&tip)?;
//! assert!((back - theta).norm() < 1e-9);
//! let hold = model.dynamics.gravity_torque(&theta); // torque needed to hold still
//! let force = model.cylinders.cylinder_force_for_torque(&theta, &hold)?;
//! assert!(force.x > 0.0); // the boom cylinders push to hold the arm up
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod cylinders;
mod dynamics;
mod kinematics;
mod params;
mod posture;

pub use cylinders::{Cylinder, CylinderError, Cylinders};
pub use dynamics::{ArmDynamics, DynamicsAt, DynamicsError, JointFriction, LinkInertia};
pub use kinematics::{IkError, JointLimits, JointPositions, Kinematics, SingularJacobian, TipPose};
pub use params::{
    BaseParams, BucketParams, CylinderParams, DynamicsParams, HydraulicParams, JointParams,
    LinkParams, LoadError, MachineParams, MachineSection, ParamError, PerJoint, Ratings,
};
pub use posture::Posture;

use std::fmt;

/// The text of the repository's `config/excavator.toml`, compiled in so that headless
/// runs and tests have the reference machine without a file system.
pub const EMBEDDED_EXCAVATOR_TOML: &str = include_str!("../../../config/excavator.toml");

/// One of the three joints of the digging arm, in chain order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Joint {
    /// Boom foot pin: machine frame → boom.
    Boom,
    /// Arm pin: boom → arm.
    Arm,
    /// Bucket pin: arm → bucket.
    Bucket,
}

impl Joint {
    /// All joints in chain order (the index order of every `Vector3` in this crate).
    pub const ALL: [Joint; 3] = [Joint::Boom, Joint::Arm, Joint::Bucket];

    /// Index into joint-space vectors: boom 0, arm 1, bucket 2.
    pub const fn index(self) -> usize {
        match self {
            Joint::Boom => 0,
            Joint::Arm => 1,
            Joint::Bucket => 2,
        }
    }

    /// Lower-case name, as used in config keys (`links.boom.length_m`).
    pub const fn name(self) -> &'static str {
        match self {
            Joint::Boom => "boom",
            Joint::Arm => "arm",
            Joint::Bucket => "bucket",
        }
    }
}

impl fmt::Display for Joint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Kinematics, dynamics and cylinders of one machine, built from validated parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ExcavatorModel {
    /// Forward/inverse kinematics and the tip Jacobian.
    pub kinematics: Kinematics,
    /// Rigid-body dynamics of eq. 2.1 (with the bucket payload, initially empty).
    pub dynamics: ArmDynamics,
    /// Hydraulic cylinders: lengths, moment arms, pressure → torque.
    pub cylinders: Cylinders,
}

impl ExcavatorModel {
    /// Validates `params` and builds the model; the error names the offending key.
    pub fn new(params: &MachineParams) -> Result<Self, ParamError> {
        params.validate()?;
        Ok(Self {
            kinematics: Kinematics::from_params(params),
            dynamics: ArmDynamics::from_params(params),
            cylinders: Cylinders::from_params(params),
        })
    }
}
