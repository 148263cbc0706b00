//! Machine parameters: the typed form of `config/excavator.toml`, and its validation.

use std::f64::consts::PI;
use std::fmt;
use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::Joint;
use crate::cylinders::Cylinder;

/// Every parameter of the machine model, as read from `config/excavator.toml`.
///
/// Built with [`MachineParams::from_toml_str`] or [`MachineParams::load`], which parse and
/// [`validate`](MachineParams::validate); a hand-built value should be validated too.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineParams {
    /// Whole-machine figures.
    pub machine: MachineSection,
    /// Upper and lower structure without the digging arm (for tipping).
    pub base: BaseParams,
    /// Bucket capacity and payload placement.
    pub bucket: BucketParams,
    /// Hydraulic system.
    pub hydraulics: HydraulicParams,
    /// Published digging forces, used to check the cylinder geometry.
    pub ratings: Ratings,
    /// Constants of the dynamic model.
    pub dynamics: DynamicsParams,
    /// Link geometry and inertia.
    pub links: PerJoint<LinkParams>,
    /// Joint limits and friction.
    pub joints: PerJoint<JointParams>,
    /// Cylinder geometry.
    pub cylinders: PerJoint<CylinderParams>,
}

/// One value per joint, as the `[x.boom]`, `[x.arm]`, `[x.bucket]` tables.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerJoint<T> {
    /// Boom (joint 1).
    pub boom: T,
    /// Arm (joint 2).
    pub arm: T,
    /// Bucket (joint 3).
    pub bucket: T,
}

impl<T> PerJoint<T> {
    /// The entry of `joint`.
    pub fn get(&self, joint: Joint) -> &T {
        match joint {
            Joint::Boom => &self.boom,
            Joint::Arm => &self.arm,
            Joint::Bucket => &self.bucket,
        }
    }
}

/// `[machine]`: whole-machine figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineSection {
    /// Operating mass of the whole machine, digging arm included (kg).
    pub operating_mass_kg: f64,
    /// Height of the boom foot pin above the ground under the tracks (m).
    pub boom_foot_height_m: f64,
}

/// `[base]`: the machine without boom, arm and bucket, in the machine frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseParams {
    /// x of the front idler axle, i.e. of the forward tipping line (m).
    pub front_idler_x_m: f64,
    /// z of the front idler axle (m); the tipping line itself is on the ground below it.
    pub front_idler_z_m: f64,
    /// x of the base's centre of mass (m).
    pub com_x_m: f64,
    /// z of the base's centre of mass (m).
    pub com_z_m: f64,
    /// x of the rear sprocket axle, i.e. of the backward tipping line (m).
    pub rear_sprocket_x_m: f64,
    /// Radius of gyration of the base about its centre of mass, for its pitch (m).
    pub radius_of_gyration_m: f64,
}

/// `[bucket]`: capacity and payload.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BucketParams {
    /// SAE heaped capacity (m³): the struck volume plus a heap at 1:1 (45°) over the
    /// mouth (SAE J296).
    pub heaped_capacity_m3: f64,
    /// Cutting width (m).
    pub width_m: f64,
    /// Length of the bucket's mouth, lip to the top of the back wall (m): with the width,
    /// the base of the heap above the struck volume.
    pub mouth_length_m: f64,
    /// Rated (100 % fill) payload (kg).
    pub rated_load_kg: f64,
    /// Payload centre of mass along the bucket line from the bucket pin (m).
    pub payload_com_along_m: f64,
    /// Payload centre of mass across the bucket line, + to the bowl side (m).
    pub payload_com_across_m: f64,
}

impl BucketParams {
    /// Volume of a hip-roofed heap over the mouth whose sides stand at `side_rad` (m³):
    /// on a mouth a × b (a ≤ b) it is (a/2) tan ψ high and holds a h (3b − a) / 6.
    pub fn heap_volume_m3(&self, side_rad: f64) -> f64 {
        let a = self.width_m.min(self.mouth_length_m);
        let b = self.width_m.max(self.mouth_length_m);
        let h = 0.5 * a * side_rad.tan();
        a * h * (3.0 * b - a) / 6.0
    }

    /// The struck volume (m³): the SAE heaped capacity less its 1:1 heap.
    pub fn struck_capacity_m3(&self) -> f64 {
        self.heaped_capacity_m3 - self.heap_volume_m3(std::f64::consts::FRAC_PI_4)
    }
}

/// `[hydraulics]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HydraulicParams {
    /// Main relief pressure (with power boost) (Pa).
    pub relief_pressure_pa: f64,
}

/// `[ratings]`: published ISO 6015 digging forces at relief pressure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ratings {
    /// Bucket digging (curl) force at the tip (N).
    pub bucket_digging_force_n: f64,
    /// Arm digging (crowd) force at the tip (N).
    pub arm_digging_force_n: f64,
}

/// `[dynamics]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamicsParams {
    /// Gravitational acceleration (m/s²).
    pub gravity_mps2: f64,
    /// ε of the smoothed Coulomb friction F_s tanh(θ̇/ε) (rad/s).
    pub coulomb_smoothing_rad_s: f64,
}

/// `[links.<joint>]`: one rigid link, in its own frame (origin at its proximal pin, "along"
/// towards the next pin or the tip, "across" 90° counter-clockwise from it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkParams {
    /// Pin-to-pin length (bucket: pin to tip) (m).
    pub length_m: f64,
    /// Mass, including the cylinders carried by the link (kg).
    pub mass_kg: f64,
    /// Centre of mass along the link from its proximal pin (m).
    pub com_along_m: f64,
    /// Centre of mass across the link (m).
    pub com_across_m: f64,
    /// Moment of inertia about the centre of mass (kg·m²).
    pub inertia_com_kgm2: f64,
}

/// `[joints.<joint>]`: limits and friction of one joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointParams {
    /// Lower joint limit (rad).
    pub min_rad: f64,
    /// Upper joint limit (rad).
    pub max_rad: f64,
    /// Coulomb friction torque F_s (N·m).
    pub coulomb_friction_nm: f64,
    /// Viscous friction coefficient F_v (N·m·s/rad).
    pub viscous_friction_nm_s_per_rad: f64,
}

/// `[cylinders.<joint>]`: the cylinder(s) driving one joint. The parent pin is in the
/// frame of the link before the joint (for the boom: the machine frame, along = x,
/// across = z), the child pin in the frame of the link after it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderParams {
    /// Number of identical cylinders in parallel on the same lines (boom: 2).
    pub count: u32,
    /// Bore (piston) diameter (m).
    pub bore_m: f64,
    /// Rod diameter (m).
    pub rod_m: f64,
    /// Parent-side pin, along the parent link (m).
    pub parent_pin_along_m: f64,
    /// Parent-side pin, across the parent link (m).
    pub parent_pin_across_m: f64,
    /// Child-side pin, along the child link (m).
    pub child_pin_along_m: f64,
    /// Child-side pin, across the child link (m).
    pub child_pin_across_m: f64,
    /// Pin-to-pin length fully retracted (m).
    pub retracted_length_m: f64,
    /// Stroke (m); fully extended length = retracted + stroke.
    pub stroke_m: f64,
}

/// A parameter value is out of range or inconsistent with another.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// A single value is outside its allowed range (or not finite).
    #[error("`{key}` = {value}: allowed {allowed}")]
    OutOfRange {
        /// Dotted key, e.g. `links.boom.length_m`.
        key: String,
        /// The value found.
        value: f64,
        /// The allowed range with unit, e.g. `(0, 30] m`.
        allowed: String,
    },
    /// A value contradicts another (limits crossed, rod wider than bore, geometry).
    #[error("`{key}`: {reason}")]
    Inconsistent {
        /// Dotted key of the value to change.
        key: String,
        /// What is wrong.
        reason: String,
    },
}

impl ParamError {
    /// The dotted key the error is about.
    pub fn key(&self) -> &str {
        match self {
            ParamError::OutOfRange { key, .. } | ParamError::Inconsistent { key, .. } => key,
        }
    }
}

/// Reading, parsing or validating a parameter file failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The path tried.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid TOML for [`MachineParams`] (unknown or missing key, bad type).
    #[error("{source_name}: {message}")]
    Parse {
        /// File name or other label of the text.
        source_name: String,
        /// The parser's message, with line, column and key.
        message: String,
    },
    /// The text parsed but a value is not acceptable.
    #[error("{source_name}: {error}")]
    Invalid {
        /// File name or other label of the text.
        source_name: String,
        /// What is wrong, naming the key.
        #[source]
        error: ParamError,
    },
}

impl LoadError {
    /// The dotted key at fault, when validation (not parsing or I/O) failed.
    pub fn key(&self) -> Option<&str> {
        match self {
            LoadError::Invalid { error, .. } => Some(error.key()),
            _ => None,
        }
    }
}

/// An allowed interval for one kind of value, with its unit.
#[derive(Clone, Copy)]
struct Allowed {
    lo: f64,
    lo_closed: bool,
    hi: f64,
    hi_closed: bool,
    unit: &'static str,
}

impl Allowed {
    const fn open_closed(lo: f64, hi: f64, unit: &'static str) -> Self {
        Self {
            lo,
            lo_closed: false,
            hi,
            hi_closed: true,
            unit,
        }
    }
    const fn closed(lo: f64, hi: f64, unit: &'static str) -> Self {
        Self {
            lo,
            lo_closed: true,
            hi,
            hi_closed: true,
            unit,
        }
    }
    fn contains(&self, v: f64) -> bool {
        // NaN fails every comparison, so it is refused here too.
        let above = if self.lo_closed {
            v >= self.lo
        } else {
            v > self.lo
        };
        let below = if self.hi_closed {
            v <= self.hi
        } else {
            v < self.hi
        };
        above && below
    }
}

impl fmt::Display for Allowed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}{}, {}{} {} (finite)",
            if self.lo_closed { '[' } else { '(' },
            self.lo,
            self.hi,
            if self.hi_closed { ']' } else { ')' },
            self.unit
        )
    }
}

const LENGTH_M: Allowed = Allowed::open_closed(0.0, 30.0, "m");
const POSITION_M: Allowed = Allowed::closed(-30.0, 30.0, "m");
const MASS_KG: Allowed = Allowed::open_closed(0.0, 200_000.0, "kg");
const INERTIA_KGM2: Allowed = Allowed::open_closed(0.0, 1.0e7, "kg·m²");
const ANGLE_RAD: Allowed = Allowed::closed(-PI, PI, "rad");
const FRICTION_NM: Allowed = Allowed::closed(0.0, 1.0e7, "N·m");
const VISCOUS_NMS: Allowed = Allowed::closed(0.0, 1.0e8, "N·m·s/rad");
const PRESSURE_PA: Allowed = Allowed::open_closed(0.0, 1.0e8, "Pa");
const FORCE_N: Allowed = Allowed::open_closed(0.0, 1.0e7, "N");
const DIAMETER_M: Allowed = Allowed::open_closed(0.0, 1.0, "m");
const VOLUME_M3: Allowed = Allowed::open_closed(0.0, 20.0, "m³");
const GRAVITY_MPS2: Allowed = Allowed::closed(0.0, 20.0, "m/s²");
const SMOOTHING_RAD_S: Allowed = Allowed::open_closed(0.0, 10.0, "rad/s");
const CYLINDER_COUNT: Allowed = Allowed::closed(1.0, 4.0, "cylinders");

/// Tolerance on the stroke check: joint limits may reach the stroke ends within this (m).
const STROKE_TOLERANCE_M: f64 = 1e-6;

fn check(key: &str, value: f64, allowed: Allowed) -> Result<(), ParamError> {
    if value.is_finite() && allowed.contains(value) {
        Ok(())
    } else {
        Err(ParamError::OutOfRange {
            key: key.to_owned(),
            value,
            allowed: allowed.to_string(),
        })
    }
}

fn inconsistent(key: String, reason: String) -> ParamError {
    ParamError::Inconsistent { key, reason }
}

impl MachineParams {
    /// Parses and validates the text of an `excavator.toml`; `source_name` (usually the
    /// file name) labels every error.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, LoadError> {
        let params: MachineParams = toml::from_str(text).map_err(|e| LoadError::Parse {
            source_name: source_name.to_owned(),
            message: e.to_string(),
        })?;
        params.validate().map_err(|error| LoadError::Invalid {
            source_name: source_name.to_owned(),
            error,
        })?;
        Ok(params)
    }

    /// Reads, parses and validates the file at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, LoadError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| LoadError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The repository's `config/excavator.toml` as compiled into the crate
    /// ([`crate::EMBEDDED_EXCAVATOR_TOML`]).
    pub fn embedded_default() -> Result<Self, LoadError> {
        Self::from_toml_str(
            crate::EMBEDDED_EXCAVATOR_TOML,
            "config/excavator.toml (embedded)",
        )
    }

    /// Mass of the machine without boom, arm and bucket (kg).
    pub fn base_mass_kg(&self) -> f64 {
        self.machine.operating_mass_kg
            - Joint::ALL
                .iter()
                .map(|&j| self.links.get(j).mass_kg)
                .sum::<f64>()
    }

    /// Where joint `joint` sits in its parent link's frame: the boom foot at the machine
    /// origin, the arm pin at the boom's end, the bucket pin at the arm's end.
    pub fn joint_in_parent_m(&self, joint: Joint) -> Vector2<f64> {
        match joint {
            Joint::Boom => Vector2::zeros(),
            Joint::Arm => Vector2::new(self.links.boom.length_m, 0.0),
            Joint::Bucket => Vector2::new(self.links.arm.length_m, 0.0),
        }
    }

    /// Checks every value's range and the relations between values. The first problem
    /// found is returned, naming its key and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        let m = &self.machine;
        check("machine.operating_mass_kg", m.operating_mass_kg, MASS_KG)?;
        check(
            "machine.boom_foot_height_m",
            m.boom_foot_height_m,
            Allowed::open_closed(0.0, 10.0, "m"),
        )?;

        let b = &self.base;
        check("base.front_idler_x_m", b.front_idler_x_m, POSITION_M)?;
        check("base.front_idler_z_m", b.front_idler_z_m, POSITION_M)?;
        check("base.com_x_m", b.com_x_m, POSITION_M)?;
        check("base.com_z_m", b.com_z_m, POSITION_M)?;
        check("base.rear_sprocket_x_m", b.rear_sprocket_x_m, POSITION_M)?;
        check(
            "base.radius_of_gyration_m",
            b.radius_of_gyration_m,
            LENGTH_M,
        )?;

        let bk = &self.bucket;
        check(
            "bucket.heaped_capacity_m3",
            bk.heaped_capacity_m3,
            VOLUME_M3,
        )?;
        check(
            "bucket.width_m",
            bk.width_m,
            Allowed::open_closed(0.0, 5.0, "m"),
        )?;
        check(
            "bucket.mouth_length_m",
            bk.mouth_length_m,
            Allowed::open_closed(0.0, 5.0, "m"),
        )?;
        check("bucket.rated_load_kg", bk.rated_load_kg, MASS_KG)?;
        check(
            "bucket.payload_com_along_m",
            bk.payload_com_along_m,
            POSITION_M,
        )?;
        check(
            "bucket.payload_com_across_m",
            bk.payload_com_across_m,
            POSITION_M,
        )?;

        check(
            "hydraulics.relief_pressure_pa",
            self.hydraulics.relief_pressure_pa,
            PRESSURE_PA,
        )?;
        check(
            "ratings.bucket_digging_force_n",
            self.ratings.bucket_digging_force_n,
            FORCE_N,
        )?;
        check(
            "ratings.arm_digging_force_n",
            self.ratings.arm_digging_force_n,
            FORCE_N,
        )?;
        check(
            "dynamics.gravity_mps2",
            self.dynamics.gravity_mps2,
            GRAVITY_MPS2,
        )?;
        check(
            "dynamics.coulomb_smoothing_rad_s",
            self.dynamics.coulomb_smoothing_rad_s,
            SMOOTHING_RAD_S,
        )?;

        for joint in Joint::ALL {
            let n = joint.name();
            let l = self.links.get(joint);
            check(&format!("links.{n}.length_m"), l.length_m, LENGTH_M)?;
            check(&format!("links.{n}.mass_kg"), l.mass_kg, MASS_KG)?;
            check(&format!("links.{n}.com_along_m"), l.com_along_m, POSITION_M)?;
            check(
                &format!("links.{n}.com_across_m"),
                l.com_across_m,
                POSITION_M,
            )?;
            check(
                &format!("links.{n}.inertia_com_kgm2"),
                l.inertia_com_kgm2,
                INERTIA_KGM2,
            )?;

            let j = self.joints.get(joint);
            check(&format!("joints.{n}.min_rad"), j.min_rad, ANGLE_RAD)?;
            check(&format!("joints.{n}.max_rad"), j.max_rad, ANGLE_RAD)?;
            if j.min_rad >= j.max_rad {
                return Err(inconsistent(
                    format!("joints.{n}.min_rad"),
                    format!(
                        "min_rad ({}) must be below max_rad ({})",
                        j.min_rad, j.max_rad
                    ),
                ));
            }
            check(
                &format!("joints.{n}.coulomb_friction_nm"),
                j.coulomb_friction_nm,
                FRICTION_NM,
            )?;
            check(
                &format!("joints.{n}.viscous_friction_nm_s_per_rad"),
                j.viscous_friction_nm_s_per_rad,
                VISCOUS_NMS,
            )?;
        }

        // The inverse kinematics returns the digging branch θ_arm ∈ (−π, 0) (arm below the
        // boom); limits outside it would describe postures it can never return.
        let arm = &self.joints.arm;
        if arm.max_rad >= 0.0 || arm.min_rad <= -PI {
            return Err(inconsistent(
                "joints.arm.max_rad".into(),
                format!(
                    "the arm range [{}, {}] rad must lie inside (-π, 0): the digging branch \
                     with the arm below the boom (θ_arm = 0 and ±π are singular)",
                    arm.min_rad, arm.max_rad
                ),
            ));
        }

        let base_mass_kg = self.base_mass_kg();
        if base_mass_kg.is_nan() || base_mass_kg <= 0.0 {
            return Err(inconsistent(
                "machine.operating_mass_kg".into(),
                format!(
                    "operating mass {} kg must exceed the sum of the link masses (base mass \
                     would be {base_mass_kg} kg)",
                    m.operating_mass_kg
                ),
            ));
        }
        if b.front_idler_x_m <= b.com_x_m {
            return Err(inconsistent(
                "base.front_idler_x_m".into(),
                format!(
                    "the front idler ({} m) must be ahead of the base's centre of mass ({} m), \
                     or the empty machine tips forward by itself",
                    b.front_idler_x_m, b.com_x_m
                ),
            ));
        }

        if b.rear_sprocket_x_m >= b.com_x_m {
            return Err(inconsistent(
                "base.rear_sprocket_x_m".into(),
                format!(
                    "the rear sprocket ({} m) must be behind the base's centre of mass ({} m), \
                     or the empty machine tips backward by itself",
                    b.rear_sprocket_x_m, b.com_x_m
                ),
            ));
        }

        for joint in Joint::ALL {
            self.validate_cylinder(joint)?;
        }
        Ok(())
    }

    fn validate_cylinder(&self, joint: Joint) -> Result<(), ParamError> {
        let n = joint.name();
        let c = self.cylinders.get(joint);
        check(
            &format!("cylinders.{n}.count"),
            f64::from(c.count),
            CYLINDER_COUNT,
        )?;
        check(&format!("cylinders.{n}.bore_m"), c.bore_m, DIAMETER_M)?;
        check(&format!("cylinders.{n}.rod_m"), c.rod_m, DIAMETER_M)?;
        if c.rod_m >= c.bore_m {
            return Err(inconsistent(
                format!("cylinders.{n}.rod_m"),
                format!(
                    "rod diameter {} m must be below the bore {} m",
                    c.rod_m, c.bore_m
                ),
            ));
        }
        check(
            &format!("cylinders.{n}.parent_pin_along_m"),
            c.parent_pin_along_m,
            POSITION_M,
        )?;
        check(
            &format!("cylinders.{n}.parent_pin_across_m"),
            c.parent_pin_across_m,
            POSITION_M,
        )?;
        check(
            &format!("cylinders.{n}.child_pin_along_m"),
            c.child_pin_along_m,
            POSITION_M,
        )?;
        check(
            &format!("cylinders.{n}.child_pin_across_m"),
            c.child_pin_across_m,
            POSITION_M,
        )?;
        check(
            &format!("cylinders.{n}.retracted_length_m"),
            c.retracted_length_m,
            LENGTH_M,
        )?;
        check(&format!("cylinders.{n}.stroke_m"), c.stroke_m, LENGTH_M)?;
        if c.stroke_m >= c.retracted_length_m {
            return Err(inconsistent(
                format!("cylinders.{n}.stroke_m"),
                format!(
                    "stroke {} m must be shorter than the retracted length {} m (the barrel \
                     holds the rod)",
                    c.stroke_m, c.retracted_length_m
                ),
            ));
        }

        let joint_in_parent = self.joint_in_parent_m(joint);
        let parent = Vector2::new(c.parent_pin_along_m, c.parent_pin_across_m) - joint_in_parent;
        let child = Vector2::new(c.child_pin_along_m, c.child_pin_across_m);
        if parent.norm() < 1e-3 || child.norm() < 1e-3 {
            return Err(inconsistent(
                format!("cylinders.{n}.parent_pin_along_m"),
                format!("both pins must be at least 1 mm from the {n} joint pin"),
            ));
        }

        let cyl = Cylinder::new(c, joint_in_parent);
        let lim = self.joints.get(joint);
        // γ (angle at the joint between the two pins) must stay inside (0, π) for a
        // positive moment arm or (−π, 0) for a negative one over the whole joint range:
        // then the moment arm never vanishes, l(θ) is monotonic and its extremes are at
        // the limits.
        let (g_lo, g_hi) = (
            cyl.pin_angle_rad(lim.min_rad),
            cyl.pin_angle_rad(lim.max_rad),
        );
        let span = lim.max_rad - lim.min_rad;
        let want_positive = joint == Joint::Boom;
        let ok = if want_positive {
            g_lo > 0.0 && g_lo + span < PI
        } else {
            g_hi < 0.0 && g_hi - span > -PI
        };
        if !ok {
            let wanted = match joint {
                Joint::Boom => "extending the boom cylinders must raise the boom (∂l/∂θ > 0)",
                Joint::Arm => "extending the arm cylinder must crowd the arm (∂l/∂θ < 0)",
                Joint::Bucket => "extending the bucket cylinder must curl the bucket (∂l/∂θ < 0)",
            };
            return Err(inconsistent(
                format!("cylinders.{n}.child_pin_along_m"),
                format!(
                    "{wanted} over the whole joint range [{}, {}] rad; the pin angle at the joint \
                     runs from {:.3} to {:.3} rad",
                    lim.min_rad, lim.max_rad, g_lo, g_hi
                ),
            ));
        }

        let (l_a, l_b) = (cyl.length_at_m(lim.min_rad), cyl.length_at_m(lim.max_rad));
        let (l_min, l_max) = (l_a.min(l_b), l_a.max(l_b));
        if l_min < c.retracted_length_m - STROKE_TOLERANCE_M {
            return Err(inconsistent(
                format!("cylinders.{n}.retracted_length_m"),
                format!(
                    "the joint range needs a pin-to-pin length of {l_min:.4} m, shorter than \
                     the retracted length {} m",
                    c.retracted_length_m
                ),
            ));
        }
        let extended = c.retracted_length_m + c.stroke_m;
        if l_max > extended + STROKE_TOLERANCE_M {
            return Err(inconsistent(
                format!("cylinders.{n}.stroke_m"),
                format!(
                    "the joint range needs a pin-to-pin length of {l_max:.4} m, longer than \
                     retracted + stroke = {extended} m"
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference() -> MachineParams {
        MachineParams::embedded_default().expect("config/excavator.toml must be valid")
    }

    fn key_of(p: &MachineParams) -> String {
        p.validate().expect_err("must be refused").key().to_owned()
    }

    #[test]
    fn embedded_config_parses_and_validates() {
        let p = reference();
        // Values quoted in DESIGN §3.
        assert_eq!(p.links.boom.length_m, 6.45);
        assert_eq!(p.links.arm.length_m, 3.2);
        assert_eq!(p.hydraulics.relief_pressure_pa, 34.3e6);
        // Operating weight ≈ 373 kN (DESIGN §8).
        let weight_n = p.machine.operating_mass_kg * p.dynamics.gravity_mps2;
        assert!((weight_n - 373e3).abs() < 2e3, "weight {weight_n} N");
    }

    #[test]
    fn file_on_disk_matches_embedded() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/excavator.toml");
        assert_eq!(MachineParams::load(path).expect("loads"), reference());
    }

    #[test]
    fn base_restoring_moment_is_near_design_lift_threshold() {
        // DESIGN §8: lift when the moment about the front idler exceeds ≈ 800 kN·m.
        let p = reference();
        let m =
            p.base_mass_kg() * p.dynamics.gravity_mps2 * (p.base.front_idler_x_m - p.base.com_x_m);
        println!(
            "base restoring moment about the front idler: {:.0} kN·m",
            m / 1e3
        );
        assert!((m - 800e3).abs() < 80e3, "restoring moment {m} N·m");
    }

    #[test]
    fn zero_link_length_is_refused_naming_the_key() {
        let mut p = reference();
        p.links.boom.length_m = 0.0;
        let err = p.validate().expect_err("refused");
        assert_eq!(err.key(), "links.boom.length_m");
        let msg = err.to_string();
        assert!(
            msg.contains("links.boom.length_m") && msg.contains("(0, 30] m"),
            "{msg}"
        );
    }

    #[test]
    fn each_bad_value_names_its_key() {
        let mut p = reference();
        p.links.arm.mass_kg = -1.0;
        assert_eq!(key_of(&p), "links.arm.mass_kg");

        let mut p = reference();
        p.links.bucket.inertia_com_kgm2 = 0.0;
        assert_eq!(key_of(&p), "links.bucket.inertia_com_kgm2");

        let mut p = reference();
        p.hydraulics.relief_pressure_pa = 0.0;
        assert_eq!(key_of(&p), "hydraulics.relief_pressure_pa");

        let mut p = reference();
        p.cylinders.bucket.rod_m = p.cylinders.bucket.bore_m;
        assert_eq!(key_of(&p), "cylinders.bucket.rod_m");

        let mut p = reference();
        p.joints.boom.min_rad = p.joints.boom.max_rad;
        assert_eq!(key_of(&p), "joints.boom.min_rad");

        let mut p = reference();
        p.links.arm.com_across_m = f64::NAN;
        assert_eq!(key_of(&p), "links.arm.com_across_m");

        let mut p = reference();
        p.dynamics.coulomb_smoothing_rad_s = f64::INFINITY;
        assert_eq!(key_of(&p), "dynamics.coulomb_smoothing_rad_s");

        let mut p = reference();
        p.cylinders.boom.count = 0;
        assert_eq!(key_of(&p), "cylinders.boom.count");

        let mut p = reference();
        p.machine.operating_mass_kg = 6000.0; // less than boom + arm + bucket
        assert_eq!(key_of(&p), "machine.operating_mass_kg");

        let mut p = reference();
        p.joints.arm.max_rad = 0.2; // crosses the straight-arm singularity
        assert_eq!(key_of(&p), "joints.arm.max_rad");

        // The base and bucket keys of issue 12.
        let mut p = reference();
        p.base.rear_sprocket_x_m = p.base.com_x_m + 0.1; // the empty machine tips backward
        assert_eq!(key_of(&p), "base.rear_sprocket_x_m");

        let mut p = reference();
        p.base.radius_of_gyration_m = 0.0;
        assert_eq!(key_of(&p), "base.radius_of_gyration_m");

        let mut p = reference();
        p.bucket.mouth_length_m = f64::NAN;
        assert_eq!(key_of(&p), "bucket.mouth_length_m");
    }

    #[test]
    fn the_sae_heap_over_the_mouth_and_the_struck_volume() {
        // 1.5 × 1.5 m mouth: a 1:1 pyramid 0.75 m high holds 1.5² × 0.75 / 3 = 0.5625 m³,
        // so the struck volume is 1.8 − 0.5625 m³.
        let p = reference();
        let heap = p.bucket.heap_volume_m3(std::f64::consts::FRAC_PI_4);
        assert!((heap - 0.5625).abs() < 1e-9, "{heap}");
        assert!((p.bucket.struck_capacity_m3() - 1.2375).abs() < 1e-9);
    }

    #[test]
    fn mirrored_cylinder_is_refused() {
        // Mirroring the arm cylinder's tail pin across the arm line turns extension into
        // arm-out: the sign convention every torque relies on breaks.
        let mut p = reference();
        p.cylinders.arm.child_pin_across_m = -p.cylinders.arm.child_pin_across_m;
        p.cylinders.arm.child_pin_along_m = -p.cylinders.arm.child_pin_along_m;
        let err = p.validate().expect_err("refused");
        assert_eq!(err.key(), "cylinders.arm.child_pin_along_m", "{err}");
    }

    #[test]
    fn stroke_must_cover_the_joint_range() {
        let mut p = reference();
        p.cylinders.boom.stroke_m -= 0.1;
        let err = p.validate().expect_err("refused");
        assert_eq!(err.key(), "cylinders.boom.stroke_m", "{err}");

        let mut p = reference();
        p.cylinders.bucket.retracted_length_m += 0.1;
        p.cylinders.bucket.stroke_m -= 0.1;
        let err = p.validate().expect_err("refused");
        assert_eq!(err.key(), "cylinders.bucket.retracted_length_m", "{err}");
    }

    #[test]
    fn text_errors_name_the_source_and_the_key() {
        let bad = crate::EMBEDDED_EXCAVATOR_TOML.replacen(
            "[links.boom]",
            "[links.boom]\nlenght_m = 1.0",
            1,
        );
        let err = MachineParams::from_toml_str(&bad, "my.toml").expect_err("unknown key");
        let msg = err.to_string();
        assert!(
            msg.starts_with("my.toml:") && msg.contains("lenght_m"),
            "{msg}"
        );

        let zero = crate::EMBEDDED_EXCAVATOR_TOML.replacen("length_m = 6.45", "length_m = 0.0", 1);
        assert_ne!(
            zero,
            crate::EMBEDDED_EXCAVATOR_TOML,
            "the boom length line must exist"
        );
        let err = MachineParams::from_toml_str(&zero, "my.toml").expect_err("zero length");
        assert_eq!(err.key(), Some("links.boom.length_m"));
        assert!(
            err.to_string()
                .starts_with("my.toml: `links.boom.length_m` = 0"),
            "{err}"
        );
    }

    #[test]
    fn missing_file_names_the_path() {
        let err = MachineParams::load("/nonexistent/excavator.toml").expect_err("no file");
        assert!(
            err.to_string().contains("/nonexistent/excavator.toml"),
            "{err}"
        );
    }

    proptest::proptest! {
        /// Outside input: replacing any one number of the file with an arbitrary value
        /// never panics, and whatever validates yields a usable model.
        #[test]
        fn arbitrary_value_never_panics(line in 0usize..200, value in proptest::num::f64::ANY) {
            let text = crate::EMBEDDED_EXCAVATOR_TOML;
            let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
            let numeric: Vec<usize> = lines
                .iter()
                .enumerate()
                .filter(|(_, l)| l.contains(" = ") && !l.trim_start().starts_with('#'))
                .map(|(i, _)| i)
                .collect();
            let i = numeric[line % numeric.len()];
            let key = lines[i].split(" = ").next().unwrap_or_default().to_owned();
            let literal = if value.is_nan() { "nan".to_owned() } else if value.is_infinite() {
                if value > 0.0 { "inf".to_owned() } else { "-inf".to_owned() }
            } else { format!("{value:e}") };
            lines[i] = format!("{key} = {literal}");
            let mutated = lines.join("\n");
            if let Ok(p) = MachineParams::from_toml_str(&mutated, "mutated") {
                let model = crate::ExcavatorModel::new(&p).expect("validated params build");
                let mid = (p.joints.boom.min_rad + p.joints.boom.max_rad) / 2.0;
                let theta = nalgebra::Vector3::new(mid, -1.5, -0.5);
                proptest::prop_assert!(model.kinematics.forward(&theta).x_m.is_finite());
                proptest::prop_assert!(model.dynamics.mass_matrix(&theta).iter().all(|v| v.is_finite()));
            }
        }
    }
}
