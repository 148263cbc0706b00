//! The message types. Angles are radians, lengths metres, forces newtons, pressures
//! pascals, times nanoseconds unless a field name says otherwise. Joint arrays are ordered
//! `[boom, arm, bucket]` (thesis §2.2: boom angle from the machine's horizontal, arm and
//! bucket relative to the previous link).

use iceoryx2::prelude::ZeroCopySend;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::{FixedVec, Name};

/// Joint order of every `[f64; 3]` joint array.
pub const JOINTS: [&str; 3] = ["boom", "arm", "bucket"];

/// Common to every message.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.Header")]
pub struct Header {
    /// Per-publisher sequence number, starting at 0; a gap means lost messages.
    pub seq: u64,
    /// Time of the data, from the run's clock (monotonic ns in realtime, sim ns in lockstep).
    pub stamp_ns: u64,
    /// Name of the publishing process.
    pub source: Name,
}

// ---------------------------------------------------------------------------------------
// CAN

/// Maximum frames in one [`CanFrameBatch`] (one 1 ms step of the machine's bus).
pub const CAN_BATCH_CAPACITY: usize = 32;

/// One classic CAN frame.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.CanFrame")]
pub struct CanFrame {
    /// Identifier: 29-bit when `extended`, else 11-bit.
    pub id: u32,
    /// 29-bit (J1939-style) identifier.
    pub extended: bool,
    /// Data length code, 0..=8.
    pub len: u8,
    /// Payload; bytes past `len` are zero.
    pub data: [u8; 8],
}

/// The CAN frames of one step, in bus order.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.CanFrameBatch")]
pub struct CanFrameBatch {
    /// Common header; `stamp_ns` is the time the batch was read from (or is due on) the bus.
    pub header: Header,
    /// The frames.
    pub frames: FixedVec<CanFrame, CAN_BATCH_CAPACITY>,
}

impl CanFrameBatch {
    /// A batch of `frames` from `source`, stamped `stamp_ns`, and how many frames did not
    /// fit (the last ones).
    pub fn of(source: &str, stamp_ns: u64, frames: &[CanFrame]) -> (Self, usize) {
        let mut batch = Self {
            header: Header {
                stamp_ns,
                source: Name::new(source),
                ..Default::default()
            },
            ..Default::default()
        };
        let kept = frames
            .iter()
            .take_while(|f| batch.frames.push(**f).is_ok())
            .count();
        (batch, frames.len() - kept)
    }
}

// ---------------------------------------------------------------------------------------
// Machine state

/// RTK-GNSS fix quality.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[type_name("exc.GnssFix")]
pub enum GnssFix {
    /// No position.
    #[default]
    None,
    /// Single-point or float solution (decimetres to metres).
    Float,
    /// RTK fixed (centimetres).
    Fixed,
}

/// Cabin pose from the RTK-GNSS receiver, in a local east-north-up frame.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.GnssPose")]
pub struct GnssPose {
    /// East of the site origin.
    pub east_m: f64,
    /// North of the site origin.
    pub north_m: f64,
    /// Up from the site origin.
    pub up_m: f64,
    /// Heading of the upper structure, from north, clockwise.
    pub heading_rad: f64,
    /// Pitch of the upper structure, nose up positive.
    pub pitch_rad: f64,
    /// Roll of the upper structure, right side down positive.
    pub roll_rad: f64,
    /// Fix quality.
    pub fix: GnssFix,
}

/// Which parts of a [`MachineState`] passed every check (fresh, counter, checksum, range).
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.Validity")]
pub struct Validity {
    /// Boom, arm and bucket angles and rates.
    pub joints: bool,
    /// Swing angle and rate.
    pub swing: bool,
    /// The six cylinder pressures.
    pub pressures: bool,
    /// GNSS pose.
    pub gnss: bool,
}

impl Validity {
    /// Every part valid.
    pub const ALL: Validity = Validity {
        joints: true,
        swing: true,
        pressures: true,
        gnss: true,
    };

    /// What the controller needs: joints and pressures.
    pub fn control_ready(&self) -> bool {
        self.joints && self.pressures
    }
}

/// Cumulative counts of CAN frames the sensor driver rejected or could not use.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.CanErrorCounts")]
pub struct CanErrorCounts {
    /// Frames dropped for a wrong checksum.
    pub checksum: u64,
    /// Frames whose rolling counter skipped (lost or reordered frames).
    pub counter: u64,
    /// Frames with an identifier the DBC does not know.
    pub unknown_id: u64,
    /// Decoded signals outside their configured range.
    pub out_of_range: u64,
}

/// The machine as the sensors see it, one sample per 1 ms step (sensor driver output).
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.MachineState")]
pub struct MachineState {
    /// Common header.
    pub header: Header,
    /// Joint angles `[boom, arm, bucket]` from the IMUs.
    pub joint_angle_rad: [f64; 3],
    /// Joint rates `[boom, arm, bucket]` from the IMUs.
    pub joint_rate_rad_s: [f64; 3],
    /// Swing angle of the upper structure.
    pub swing_angle_rad: f64,
    /// Swing rate.
    pub swing_rate_rad_s: f64,
    /// Head-side cylinder pressures `[boom, arm, bucket]`.
    pub head_pressure_pa: [f64; 3],
    /// Rod-side cylinder pressures `[boom, arm, bucket]`.
    pub rod_pressure_pa: [f64; 3],
    /// Cabin pose.
    pub gnss: GnssPose,
    /// Which parts passed every check.
    pub valid: Validity,
    /// Frames rejected so far.
    pub can_errors: CanErrorCounts,
}

// ---------------------------------------------------------------------------------------
// LiDAR and terrain

/// Maximum points in one point cloud slice.
pub const POINT_CLOUD_CAPACITY: usize = 8192;

/// One LiDAR return.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.LidarPoint")]
pub struct LidarPoint {
    /// Forward, in the frame named by the cloud's `frame_id`.
    pub x_m: f32,
    /// Left.
    pub y_m: f32,
    /// Up.
    pub z_m: f32,
    /// Return intensity, 0..1.
    pub intensity: f32,
}

/// User header of a point cloud: the slice of [`LidarPoint`]s follows it.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.PointCloudHeader")]
pub struct PointCloudHeader {
    /// Common header; `stamp_ns` is the end of the scan.
    pub header: Header,
    /// Frame of the points: `machine` (boom-foot origin, x forward, z up) or `lidar`.
    pub frame_id: Name,
    /// Sensor origin in the machine frame, forward.
    pub sensor_x_m: f64,
    /// Sensor origin in the machine frame, up.
    pub sensor_z_m: f64,
    /// Sensor pitch in the machine frame, nose down negative.
    pub sensor_pitch_rad: f64,
}

/// Most cells of a [`GroundProfile`]: 0.25 m cells over 16 m of reach.
pub const GROUND_PROFILE_MAX_CELLS: usize = 64;

/// The ground's height along the digging strip as the LiDAR saw it (issue 14): cell k is
/// at `x0_m + k · step_m` (machine frame), its height the profile's there. The features'
/// line and Gaussian describe a plan's terrain; this is the ground itself, where a slope's
/// foot or a trench's wall is not a line. Empty: no profile.
///
/// A cell the scanner could not see (no returns near it: the floor behind a trench's near
/// wall, in the cab's shadow) holds the height interpolated across the hole, which cuts
/// the corner above the real ground; `observed` says which cells were seen.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.GroundProfile")]
pub struct GroundProfile {
    /// Forward of the boom foot pin, of the first cell.
    pub x0_m: f64,
    /// Between cells.
    pub step_m: f64,
    /// Up from the boom foot pin, per cell.
    pub z_m: FixedVec<f64, GROUND_PROFILE_MAX_CELLS>,
    /// Per cell: true when the scan had returns within half a cell of it. Empty (a
    /// profile from before this field, or one built by hand): every cell observed.
    #[serde(default)]
    pub observed: FixedVec<bool, GROUND_PROFILE_MAX_CELLS>,
}

impl GroundProfile {
    /// The ground's height at `x_m`, linearly interpolated and held beyond the ends
    /// (`None` when the profile is empty).
    pub fn z_at(&self, x_m: f64) -> Option<f64> {
        let z = self.z_m.as_slice();
        let last = z.len().checked_sub(1)?;
        if last == 0 || self.step_m.is_nan() || self.step_m <= 0.0 {
            return z.first().copied();
        }
        let u = ((x_m - self.x0_m) / self.step_m).clamp(0.0, last as f64);
        let k = (u.floor() as usize).min(last - 1);
        let f = u - k as f64;
        Some(z[k] + f * (z[k + 1] - z[k]))
    }

    /// Whether cell `k` was seen by the scan (true for a profile without `observed`).
    pub fn observed(&self, k: usize) -> bool {
        let observed = self.observed.as_slice();
        observed.is_empty() || observed.get(k).copied().unwrap_or(false)
    }
}

/// Terrain in front of the machine, from the Gaussian fit of DESIGN §7 (thesis Fig. 3.5).
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.TerrainFeatures")]
pub struct TerrainFeatures {
    /// Common header.
    pub header: Header,
    /// `seq` of the point cloud this fit used.
    pub scan_seq: u64,
    /// False when the fit must not be used (too few points, NaN, bad residual).
    pub valid: bool,
    /// Why the features are invalid; empty when valid.
    pub invalid_reason: Name,
    /// Slope (tilt) angle of the working surface, atan(a).
    pub slope_rad: f64,
    /// Deepest point of the profile below the fitted line (negative = below).
    pub max_depth_m: f64,
    /// Fitted line z = a x + b: slope a (dimensionless).
    pub line_slope: f64,
    /// Fitted line offset b.
    pub line_offset_m: f64,
    /// Gaussian amplitude A.
    pub gaussian_amplitude_m: f64,
    /// Gaussian centre μ.
    pub gaussian_center_m: f64,
    /// Gaussian width σ.
    pub gaussian_sigma_m: f64,
    /// Root-mean-square residual of the fit.
    pub fit_rms_m: f64,
    /// Points inside the digging strip that entered the fit.
    pub points_used: u32,
    /// The ground the fit was made from (the whole strip, also where the fit was trimmed).
    #[serde(default)]
    pub profile: GroundProfile,
}

// ---------------------------------------------------------------------------------------
// Plan and command

/// Maximum Gaussian basis functions per DMP dimension.
pub const DMP_MAX_BASIS: usize = 64;

/// Maximum samples of a plan's force pattern: the planner's 131 (every 50 ms over the
/// normalised 6.5 s cut) with room for a finer one.
pub const PATTERN_MAX_SAMPLES: usize = 256;

/// The force pattern a plan is to be dug with (issue 14): the experts' force predicted for
/// the plan's terrain by the planner's model, over the normalised cut from ground contact,
/// every `step_s`. Empty (no samples): the plan carries none and the controller follows
/// its configured pattern.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.PlanPattern")]
pub struct PlanPattern {
    /// Time between samples (s); sample k is at k · step_s after contact.
    pub step_s: f64,
    /// The experts' mean tip force at each sample (N).
    pub mean_n: FixedVec<f64, PATTERN_MAX_SAMPLES>,
    /// Their spread (standard deviation) around it (N), as many as `mean_n`.
    pub sd_n: FixedVec<f64, PATTERN_MAX_SAMPLES>,
}

/// Bucket-tip configuration q = [p_x, p_z, φ] in the machine frame (thesis §2.2).
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.TipPose")]
pub struct TipPose {
    /// Forward of the boom foot pin.
    pub x_m: f64,
    /// Up from the boom foot pin.
    pub z_m: f64,
    /// Bucket orientation φ = θ1 + θ2 + θ3.
    pub phi_rad: f64,
}

/// One DMP dimension (thesis eq. 2.3–2.5): start, goal and basis weights.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.DmpParameters")]
pub struct DmpParameters {
    /// y0, in the dimension's unit (m for x and z, rad for φ).
    pub start: f64,
    /// g, same unit.
    pub goal: f64,
    /// Weights w_i of the Gaussian basis, centres spread over s as DESIGN §5 says.
    pub weights: FixedVec<f64, DMP_MAX_BASIS>,
}

/// The nominal digging trajectory of one cycle, as DMP parameters for x, z and φ.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.NominalPlan")]
pub struct NominalPlan {
    /// Common header.
    pub header: Header,
    /// Cycle this plan is for, counting from 0.
    pub cycle: u64,
    /// False when the planner has no usable input; the controller then holds.
    pub valid: bool,
    /// Why the plan is invalid; empty when valid.
    pub invalid_reason: Name,
    /// DMP time constant τ.
    pub tau_s: f64,
    /// Canonical system decay α_s (eq. 2.4).
    pub alpha_s: f64,
    /// `[x, z, φ]`.
    pub dims: [DmpParameters; 3],
    /// θ_trj of eq. 3.2: slope of the nominal path.
    pub trajectory_slope_rad: f64,
    /// θ_slope of eq. 3.2: slope of the terrain the plan was made for.
    pub terrain_slope_rad: f64,
    /// The force pattern predicted with the plan (empty when the planner has none).
    #[serde(default)]
    pub pattern: PlanPattern,
    /// True when the plan was made from terrain features (a learned plan); false for a
    /// taught plan or an invalid one.
    #[serde(default)]
    pub from_features: bool,
    /// `stamp_ns` of those features: the terrain the plan is for (0 when not
    /// `from_features`).
    #[serde(default)]
    pub features_stamp_ns: u64,
    /// The ground the plan was made for, as its features saw it (empty for a taught plan).
    #[serde(default)]
    pub ground: GroundProfile,
}

/// Joint references for the machine's servo, one per 1 ms step (controller output).
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.JointCommand")]
pub struct JointCommand {
    /// Common header; `stamp_ns` equals the machine state it answers.
    pub header: Header,
    /// `seq` of the machine state this command answers (lockstep pairs on it).
    pub state_seq: u64,
    /// True: hold the current position (no valid plan or state).
    pub hold: bool,
    /// Why the controller holds; empty otherwise.
    pub hold_reason: Name,
    /// Angle references `[boom, arm, bucket]`.
    pub joint_angle_ref_rad: [f64; 3],
    /// Rate feed-forward `[boom, arm, bucket]`.
    pub joint_rate_ref_rad_s: [f64; 3],
    /// The tip pose the references come from (after modulation).
    pub tip_ref: TipPose,
}

// ---------------------------------------------------------------------------------------
// Force

/// Force and moment at the bucket tip, machine frame.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.TipWrench")]
pub struct TipWrench {
    /// Force along x (forward).
    pub force_x_n: f64,
    /// Force along z (up).
    pub force_z_n: f64,
    /// Moment about the tip (y axis).
    pub moment_nm: f64,
}

impl TipWrench {
    /// Magnitude of the planar force.
    pub fn force_norm_n(&self) -> f64 {
        self.force_x_n.hypot(self.force_z_n)
    }
}

/// The momentum observer's estimate (thesis §2.3) and what the modulator made of it.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.ForceEstimate")]
pub struct ForceEstimate {
    /// Common header; `stamp_ns` equals the machine state it comes from.
    pub header: Header,
    /// False when the input state was invalid (the estimate is then held at its last value).
    pub valid: bool,
    /// External joint torques τ_ext `[boom, arm, bucket]`.
    pub tau_ext_nm: [f64; 3],
    /// f_ext = J^{-T} τ_ext.
    pub tip: TipWrench,
    /// |f_ext| in the plane.
    pub force_norm_n: f64,
    /// True when J was near-singular and the wrench is a damped estimate.
    pub near_singular: bool,
    /// Expert force pattern at this phase of the cycle, scaled for the medium.
    pub pattern_force_n: f64,
    /// The pattern's spread (the experts' standard deviation) at this phase, scaled alike.
    pub pattern_sd_n: f64,
    /// Feedback ratio fb of eq. 3.1, in [-1, 1].
    pub feedback_ratio: f64,
}

// ---------------------------------------------------------------------------------------
// Supervisor and health

/// Whether the supervisor acts on a halt or only records it (DESIGN §9).
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[type_name("exc.SupervisorMode")]
pub enum SupervisorMode {
    /// Halts: the enable lease stops.
    #[default]
    Enforce,
    /// Records when it would halt and lets the cycle finish (experiments).
    Monitor,
}

/// The supervisor's state.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[type_name("exc.SupervisorState")]
pub enum SupervisorState {
    /// Waiting for every critical process and a fresh state.
    #[default]
    Starting,
    /// The enable lease is being issued.
    Enabled,
    /// Latched halt; only an explicit reset clears it.
    Halted,
}

/// Why the supervisor halted.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[type_name("exc.HaltReason")]
pub enum HaltReason {
    /// Not halted.
    #[default]
    None,
    /// Estimated tip force above the overload limit.
    ForceOverload,
    /// A critical process died.
    ProcessDead,
    /// A critical process missed its heartbeat deadline.
    ProcessSilent,
    /// Machine state older than its deadline.
    StaleState,
    /// NaN, out-of-range value, or CAN checks failed beyond the tolerated window.
    InvalidData,
    /// A joint outside its configured limits.
    JointLimit,
    /// An operator or tool asked for a stop.
    Requested,
    /// The supervisor's own loop did not run for longer than the state deadline (it was
    /// stopped or starved): what it would measure next is its own lateness.
    SupervisorOverrun,
    /// A process that is not of the set (it was not there when the set started) joined
    /// it while it was running.
    UnknownProcess,
}

/// Published by the supervisor at a fixed rate and on every change.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.SupervisorStatus")]
pub struct SupervisorStatus {
    /// Common header.
    pub header: Header,
    /// Enforce or monitor.
    pub mode: SupervisorMode,
    /// Current state.
    pub state: SupervisorState,
    /// The (first) reason of the latched halt; in monitor mode the first would-be halt.
    pub halt_reason: HaltReason,
    /// Detail: the process, channel or value concerned.
    pub halt_detail: Name,
    /// When the halt was latched; 0 if never.
    pub halted_at_ns: u64,
    /// Halts that monitor mode recorded without acting.
    pub would_halt_count: u32,
    /// Largest estimated tip force seen since the last reset.
    pub max_force_n: f64,
    /// Why the machine waits although nothing is wrong with it: the planner's reason
    /// when its current plan is invalid (e.g. no valid terrain features); empty otherwise.
    pub waiting_for: Name,
}

/// Where the controller is in a digging cycle.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[type_name("exc.CyclePhase")]
pub enum CyclePhase {
    /// No plan.
    #[default]
    Idle,
    /// Moving the bucket to the plan's start (from the truck, or wherever it was).
    Returning,
    /// Following the plan, the bucket not yet in the ground.
    Approach,
    /// In contact: the pattern's time runs and the modulator acts.
    Digging,
    /// Past the pattern's end: the plan finishes without coupling.
    Finishing,
    /// The plan is over: carrying the load to the truck, opening the bucket, pouring.
    Dumping,
    /// The cycle is complete: holding over the truck until the next plan.
    Done,
}

/// What the controller is doing, on every change and every 100 ms.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.ControllerStatus")]
pub struct ControllerStatus {
    /// Common header; the stamp is the machine state's it answered.
    pub header: Header,
    /// The cycle of the plan in hand (0 with none).
    pub cycle: u64,
    /// The phase of that cycle.
    pub phase: CyclePhase,
    /// Time along the plan (s; slowed while the bucket lags).
    pub plan_elapsed_s: f64,
    /// Steps held since the controller started.
    pub holds: u64,
    /// The soil the cut has swept so far as the controller weighs it (its fill
    /// estimate, × rated load; issue 14), 0 before contact or without the fill followed.
    #[serde(default)]
    pub swept_fill_ratio: f64,
}

/// What an operator or tool asks of the supervisor.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[type_name("exc.SupervisorAction")]
pub enum SupervisorAction {
    /// Nothing (a request with no action is ignored).
    #[default]
    None,
    /// Clear a latched halt (`exc reset`): back to `Starting`, enabled again once every
    /// check passes.
    Reset,
    /// Halt now (`Requested`, with the detail).
    Stop,
}

/// A request to the supervisor (`exc reset`).
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.SupervisorRequest")]
pub struct SupervisorRequest {
    /// Common header; `source` names who asks.
    pub header: Header,
    /// What is asked.
    pub action: SupervisorAction,
    /// Why (logged; the halt detail of a stop).
    pub detail: Name,
    /// The requesting process's pid (logged with its executable; 0 if not given).
    pub pid: u32,
}

/// Permission for the sensor driver to forward actuator commands until `valid_until_ns`.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.EnableLease")]
pub struct EnableLease {
    /// Common header.
    pub header: Header,
    /// The lease expires at this time of the run's clock.
    pub valid_until_ns: u64,
    /// False: an explicit stop (a halt), regardless of `valid_until_ns`.
    pub enabled: bool,
}

/// Lifecycle of a process, as its heartbeat reports it.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[type_name("exc.ProcessState")]
pub enum ProcessState {
    /// Opening ports, loading config.
    #[default]
    Starting,
    /// In its loop.
    Running,
    /// Finishing after a stop request.
    Stopping,
}

/// Every process publishes one at a fixed rate on the shared heartbeat channel.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.Heartbeat")]
pub struct Heartbeat {
    /// Common header; `source` names the process.
    pub header: Header,
    /// Operating-system process id.
    pub pid: u32,
    /// Lifecycle state.
    pub state: ProcessState,
    /// Loop iterations that ran later than their period allowed (missed ticks).
    pub loop_overruns: u64,
    /// Input deadlines missed (no data within the deadline).
    pub deadline_misses: u64,
    /// The loop's period; 0 for a purely event-driven loop.
    pub period_ns: u64,
    /// The worst lateness behind the overruns and misses: a tick's delay past its
    /// schedule, or the longest silence of an input that missed its deadline (ns; 0
    /// without any).
    pub worst_late_ns: u64,
}

// ---------------------------------------------------------------------------------------
// Simulator truth and recorder status

/// What really happened in the plant this step; only the simulator knows it.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.SimGroundTruth")]
pub struct SimGroundTruth {
    /// Common header.
    pub header: Header,
    /// Plant step index.
    pub step: u64,
    /// True joint angles `[boom, arm, bucket]`.
    pub joint_angle_rad: [f64; 3],
    /// True joint rates.
    pub joint_rate_rad_s: [f64; 3],
    /// True bucket-tip pose.
    pub tip: TipPose,
    /// Contact wrench of soil and obstacles on the bucket, at the tip.
    pub contact: TipWrench,
    /// The whole external load on the empty machine's bucket at the tip: contact plus the
    /// weight and inertia of the carried soil (what the force observer estimates; the
    /// moment is not computed and is 0).
    pub external: TipWrench,
    /// Cylinder forces `[boom, arm, bucket]` (head minus rod side).
    pub cylinder_force_n: [f64; 3],
    /// Soil in the bucket.
    pub bucket_soil_kg: f64,
    /// Soil spilled from the bucket so far (since the simulator started).
    pub spilled_soil_kg: f64,
    /// Soil poured into the truck so far (since the simulator started).
    pub dumped_soil_kg: f64,
    /// Height of the terrain under the tip now (m, machine frame): the ground as dug.
    pub ground_z_m: f64,
    /// A lift episode is on: the tipping moment reached what the machine's weight holds,
    /// and has not yet fallen below 90 % of it (DESIGN §8 hysteresis).
    pub base_lifted: bool,
    /// A drag episode is on: the horizontal force reached track friction (same hysteresis).
    pub base_dragged: bool,
    /// A cylinder at relief pressure and not moving `[boom, arm, bucket]`, this step.
    pub cylinder_stalled: [bool; 3],
    /// A relief-stall episode is on: a cylinder stalled, and its force has not yet fallen
    /// below 90 % of relief.
    #[serde(default)]
    pub relief_stalled: bool,
    /// Tipping moment over the holding moment (1 = at the tipping limit).
    #[serde(default)]
    pub lift_ratio: f64,
    /// Horizontal tip force over track friction (1 = at the sliding limit).
    #[serde(default)]
    pub drag_ratio: f64,
    /// Largest cylinder force over its relief force (1 = at relief).
    #[serde(default)]
    pub stall_ratio: f64,
    /// Pitch of the base off the ground (rad, nose up positive; 0 while it stands).
    #[serde(default)]
    pub base_pitch_rad: f64,
    /// How far the base has slid forward since the start (m).
    #[serde(default)]
    pub base_slide_m: f64,
}

/// Maximum channels a [`RecorderStatus`] reports.
pub const RECORDER_STATUS_CHANNELS: usize = 24;

/// Per-channel counts of the recorder.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.ChannelStats")]
pub struct ChannelStats {
    /// Channel name (without the service prefix).
    pub channel: Name,
    /// Messages written to the log.
    pub received: u64,
    /// Messages lost before the recorder read them (gaps in `seq`).
    pub dropped: u64,
}

/// The recorder's own status: what it wrote and what it lost.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("exc.RecorderStatus")]
pub struct RecorderStatus {
    /// Common header.
    pub header: Header,
    /// Messages written so far.
    pub messages_written: u64,
    /// Bytes of the log file so far.
    pub bytes_written: u64,
    /// Per-channel counts.
    pub channels: FixedVec<ChannelStats, RECORDER_STATUS_CHANNELS>,
}
