//! The plant: the arm of [`crate::machine`] digging in the terrain of [`crate::terrain`]
//! with the soil forces of [`crate::soil`], the bucket filling from the swept soil and
//! spilling above its heap limit, buried obstacles in compliant contact, and the base
//! watched for lift, drag and cylinder stall (DESIGN §8). One [`Plant::step`] is one
//! millisecond of machine time; everything it does is in SI units in the machine frame.

use exc_model::{ArmDynamics, MachineParams, Posture};
use nalgebra::{Point2, Vector2, Vector3};

use crate::PlantError;
use crate::base::{Base, BaseParams};
use crate::machine::{ArmStep, HydraulicArm, ServoParams};
use crate::soil::{
    BearingCapacityFactors, CutFrame, CutGeometry, SoilPreset, bearing_capacity_factors,
    digging_resistance_with,
};
use crate::terrain::{ContactParameters, Terrain};

/// The bucket pours while its opening faces at least this far below the horizontal
/// (estimate: loose soil slides out of a steel bucket tilted past ≈ 20°, about the
/// soil-steel friction angle).
pub const POUR_TILT_RAD: f64 = 0.35;
/// Time for a bucket full to its spill limit to pour out (estimate: ≈ 1 s for a
/// 2 m³ bucket, as operators' dump times).
pub const POUR_TIME_S: f64 = 1.0;
/// Height of the truck's rim above the ground the machine stands on (estimate: the
/// loading height of a 30–40 t dump truck, ≈ 3.2 m). The planar model has no swing: soil
/// poured with the tip above the rim goes into the truck (out of the arm's plane);
/// poured lower, it falls on the ground under the tip.
pub const TRUCK_RIM_HEIGHT_M: f64 = 3.2;
/// Cutting-edge (lip) thickness for the penetration term (DESIGN §8: 0.03–0.04 m).
pub const LIP_THICKNESS_M: f64 = 0.035;
/// How far ahead of the cutting edge the uncut surface is read for the cut depth: where
/// the edge will be this much later at its (smoothed) speed (estimate: 0.1 s, a few
/// terrain cells at cutting speed), at most [`CUT_LOOKAHEAD_M`].
pub const CUT_LOOKAHEAD_S: f64 = 0.1;
/// The look-ahead's limit, m (a few terrain cells; estimate).
pub const CUT_LOOKAHEAD_M: f64 = 0.05;
/// Band of the back shell that bears on the soil when the bucket is pushed back-first into
/// it (estimate: about a sixth of the 1.8 m bucket).
pub const BEARING_LENGTH_M: f64 = 0.3;
/// Push of the back shell into the soil at which its bearing capacity is fully mobilised
/// (estimate: 10 % of the 0.3 m bearing band; a footing reaches its ultimate load at a
/// settlement of ≈ 5–10 % of its breadth in dense soil and more in loose, Vesić 1973).
pub const BEARING_MOBILISATION_M: f64 = 0.03;
/// Where the bucket meets obstacles: the lip and points of its floor and heel along the
/// tip → pin chord, as fractions of it (estimate: the floor and heel span about the first
/// 60 % of the 1.8 m chord; points 0.27 m apart, closer than a pipe's 0.3 m diameter).
pub const SHELL_CONTACT_FRACTIONS: [f64; 5] = [0.0, 0.15, 0.3, 0.45, 0.6];
/// Friction coefficient of the bucket's steel on a buried obstacle (estimate: steel on
/// steel or concrete, dry to wet, 0.3–0.5).
pub const OBSTACLE_FRICTION: f64 = 0.4;
/// Slip speed below which obstacle friction is regularised (tanh(v / this); estimate:
/// well below digging speeds, above the servo's millimetre-per-second jitter).
pub const SLIP_SPEED_M_S: f64 = 0.01;
/// Largest rake angle the FEE is evaluated at (100°, estimate). McKyes's wedge describes a
/// blade up to about vertical; beyond, the bucket is swept upward or backward through the
/// cut with its lip leaning over it, where the FEE's factors grow without bound (they
/// diverge at α = π − δ − φ, ≈ 147° in clay) although no wedge is pushed.
pub const MAX_RAKE_RAD: f64 = 100.0 * std::f64::consts::PI / 180.0;
/// Time constant of the edge velocity that sets the cut frame (estimate: a few tens of
/// steps, far shorter than the bucket's motion changes).
pub const CUT_FRAME_SMOOTHING_S: f64 = 0.02;
/// Below this tip speed the cut frame (direction of travel) is kept from the last motion.
pub const FRAME_MIN_SPEED_M_S: f64 = 0.01;
/// Bandwidth of the joint acceleration used for the carried soil's inertia in
/// [`PlantTruth::external_force_n`] (estimate: above the arm's motion, below the servo's
/// step-to-step chatter).
pub const CARRIED_ACCELERATION_HZ: f64 = 50.0;
/// An overload releases when its utilisation falls below this fraction of its limit
/// (DESIGN §8: episodes "on at the limit, off below 90 %"), so a load that hovers at the
/// limit is one episode, not one per millisecond.
pub const OVERLOAD_RELEASE: f64 = 0.9;

/// One kind of overload (lift, drag or relief stall) counted as episodes with
/// hysteresis and as time: on when `engage` holds, off once `hold` no longer does.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct OverloadEpisodes {
    /// The overload is on now.
    pub on: bool,
    /// Episodes so far (each switch on).
    pub episodes: u32,
    /// Time spent on, s.
    pub seconds: f64,
    /// The longest single episode so far, s (the one under way counts as it runs).
    pub longest_s: f64,
    /// How long the episode under way has lasted, s.
    current_s: f64,
}

impl OverloadEpisodes {
    /// Takes one step of `dt_s`: switches on when `engage` (the limit reached), stays on
    /// while `hold` (above [`OVERLOAD_RELEASE`] of it). Returns whether it is on.
    pub fn update(&mut self, engage: bool, hold: bool, dt_s: f64) -> bool {
        if !self.on && engage {
            self.on = true;
            self.episodes += 1;
            self.current_s = 0.0;
        } else if self.on && !hold {
            self.on = false;
        }
        if self.on {
            self.seconds += dt_s;
            self.current_s += dt_s;
            self.longest_s = self.longest_s.max(self.current_s);
        }
        self.on
    }

    /// Follows a state already decided elsewhere (the plant's, read from its truth).
    pub fn follow(&mut self, on: bool, dt_s: f64) -> bool {
        self.update(on, on, dt_s)
    }
}

/// The overloads of DESIGN §8 and §9: base lift, base drag and relief stall, and the time
/// any of them is on.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Overloads {
    /// The base tips (pitches off the ground about a track end).
    pub lift: OverloadEpisodes,
    /// The base slides (horizontal force beyond track friction).
    pub drag: OverloadEpisodes,
    /// A cylinder stalls at relief pressure.
    pub stall: OverloadEpisodes,
    /// Any of the three (its `seconds` is `overload_s`).
    pub any: OverloadEpisodes,
}

impl Overloads {
    /// Lift + drag + stall episodes (`overload_events`).
    pub fn events(&self) -> u32 {
        self.lift.episodes + self.drag.episodes + self.stall.episodes
    }

    /// Takes the three states decided this step (lift, drag, stall) and keeps the union.
    pub fn follow(&mut self, [lift, drag, stall]: [bool; 3], dt_s: f64) {
        self.lift.follow(lift, dt_s);
        self.drag.follow(drag, dt_s);
        self.stall.follow(stall, dt_s);
        self.any.follow(lift || drag || stall, dt_s);
    }
}

/// The bucket's contact this step (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Contact {
    /// The soil's cutting resistance (FEE and lip), at the tip.
    cutting_n: Vector2<f64>,
    /// The back shell's bearing, at the tip.
    bearing_n: Vector2<f64>,
    /// The obstacles' force on lip and shell, moved to the tip...
    obstacle_n: Vector2<f64>,
    /// ... with its moment about the tip.
    obstacle_moment_nm: f64,
    /// Cut depth at the tip.
    depth_m: f64,
}

/// What the plant knows and the sensors do not: the truth of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantTruth {
    /// Machine time since the start.
    pub time_s: f64,
    /// Joint angles.
    pub theta: Vector3<f64>,
    /// Joint rates.
    pub theta_dot: Vector3<f64>,
    /// Tip position (x, z) and φ in the world frame (the machine frame of the base where
    /// it stood at the start; they differ once the base pitches or slides).
    pub tip: Vector3<f64>,
    /// Moment about the tip of the obstacles' contact on the lip and shell, N·m.
    pub contact_moment_nm: f64,
    /// Contact force of soil and obstacles on the bucket, at the tip (x, z), world frame.
    pub contact_force_n: Vector2<f64>,
    /// Everything outside the empty machine that loads the bucket, as a tip force (x, z):
    /// the contact force plus the weight and inertia of the soil the bucket carries (the
    /// inertia at the joint acceleration low-passed at [`CARRIED_ACCELERATION_HZ`]). This is what an observer built on the empty
    /// machine's model sees (τ_ext of its model mapped through J⁻ᵀ) and what the
    /// observer's estimate is judged against.
    pub external_force_n: Vector2<f64>,
    /// The hydraulics this step.
    pub arm: ArmStep,
    /// Soil in the bucket.
    pub bucket_soil_kg: f64,
    /// Soil spilled so far.
    pub spilled_soil_kg: f64,
    /// Soil poured into the truck so far.
    pub dumped_soil_kg: f64,
    /// Cut depth below the current surface at the tip (0 above ground).
    pub cut_depth_m: f64,
    /// The attachment's, payload's and tip force's tipping moment over the base weight's
    /// holding moment (the larger of forward and backward; 1 = the base lifts).
    pub lift_ratio: f64,
    /// Horizontal force over what track friction holds (1 = at the sliding limit).
    pub drag_ratio: f64,
    /// The largest cylinder force over its relief force (1 = at relief; 0 at an end stop).
    pub stall_ratio: f64,
    /// A lift episode is on (at the limit, until below [`OVERLOAD_RELEASE`] of it).
    pub base_lifted: bool,
    /// A drag episode is on.
    pub base_dragged: bool,
    /// A relief-stall episode is on (a cylinder stalled, until below
    /// [`OVERLOAD_RELEASE`] of relief).
    pub relief_stalled: bool,
    /// The base's pitch, rad (nose up positive; 0 on the ground).
    pub base_pitch_rad: f64,
    /// Its rate, rad/s.
    pub base_pitch_rate_rad_s: f64,
    /// How far the base has slid forward since the start, m.
    pub base_slide_m: f64,
}

/// Soil bookkeeping of the cycle (bank mass, kg).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SoilLedger {
    /// Taken from the terrain by the cutting edge.
    pub removed_kg: f64,
    /// Put back on the terrain by spilling (or pouring below the truck's rim).
    pub returned_kg: f64,
    /// Poured into the truck.
    pub dumped_kg: f64,
    /// In the bucket now.
    pub in_bucket_kg: f64,
}

/// The simulated machine in its world.
#[derive(Debug, Clone)]
pub struct Plant {
    arm: HydraulicArm,
    /// The machine's dynamics with an empty bucket, for [`PlantTruth::external_force_n`].
    empty: ArmDynamics,
    /// Joint acceleration low-passed at [`CARRIED_ACCELERATION_HZ`].
    theta_ddot_smooth: Vector3<f64>,
    /// That low-pass's step and gain (an `exp` per step otherwise).
    carried_alpha: (f64, f64),
    terrain: Terrain,
    soil: SoilPreset,
    /// The soil's bearing-capacity factors (they depend on its φ alone).
    bearing: BearingCapacityFactors,
    contact: ContactParameters,
    bucket_width_m: f64,
    spill_limit_kg: f64,
    payload_com: (f64, f64),
    ground_z_m: f64,
    /// The base on the ground: it pitches and slides when the loads exceed its hold.
    base: Base,
    time_s: f64,
    last_tip: Point2<f64>,
    last_frame: Option<CutFrame>,
    /// The tip velocity low-passed over [`CUT_FRAME_SMOOTHING_S`].
    travel_velocity: Vector2<f64>,
    /// The bucket's angular rate (world) low-passed the same way, rad/s.
    tip_rate_smooth_rad_s: f64,
    /// The step of the last [`Plant::step`] (s).
    step_s: f64,
    /// The normal of first contact of each shell contact point inside an obstacle.
    obstacle_entry: [Option<Vector2<f64>>; SHELL_CONTACT_FRACTIONS.len()],
    /// How far the back shell has been pushed into the soil (m, for its bearing).
    back_push_m: f64,
    ledger: SoilLedger,
    /// Lift, drag and relief-stall episodes and time since the start.
    pub overloads: Overloads,
    truth: PlantTruth,
    /// The arm's posture at the end of the last step: the next step starts from it.
    posture: Posture,
}

impl Plant {
    /// The machine at rest at joint angles `theta` in `terrain` of `soil`.
    pub fn new(
        params: &MachineParams,
        soil: &SoilPreset,
        terrain: Terrain,
        contact: ContactParameters,
        theta: Vector3<f64>,
    ) -> Result<Self, PlantError> {
        let arm = HydraulicArm::new(params, ServoParams::default(), theta)?;
        let tip = arm.model.kinematics.forward(&theta);
        // The bucket holds its struck volume of loose soil plus the heap the medium stands
        // in over the mouth (DESIGN §8): more for a sticky clay than for dry sand.
        let spill_limit_kg = bucket_capacity_kg(params, soil);
        let empty = arm.model.dynamics;
        Ok(Self {
            arm,
            empty,
            theta_ddot_smooth: Vector3::zeros(),
            carried_alpha: (f64::NAN, 0.0),
            terrain,
            soil: soil.clone(),
            bearing: bearing_capacity_factors(soil.internal_friction_rad()),
            contact,
            bucket_width_m: params.bucket.width_m,
            spill_limit_kg,
            payload_com: (
                params.bucket.payload_com_along_m,
                params.bucket.payload_com_across_m,
            ),
            ground_z_m: -params.machine.boom_foot_height_m,
            base: Base::new(BaseParams::from_machine(params)),
            time_s: 0.0,
            last_tip: Point2::new(tip.x_m, tip.z_m),
            last_frame: None,
            travel_velocity: Vector2::zeros(),
            tip_rate_smooth_rad_s: 0.0,
            step_s: 1e-3,
            obstacle_entry: Default::default(),
            back_push_m: 0.0,
            ledger: SoilLedger::default(),
            overloads: Overloads::default(),
            truth: PlantTruth {
                theta,
                tip: Vector3::new(tip.x_m, tip.z_m, tip.phi_rad),
                ..Default::default()
            },
            posture: Posture::new(&theta),
        })
    }

    /// The truth after the last step.
    pub fn truth(&self) -> &PlantTruth {
        &self.truth
    }

    /// The terrain as it is now.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// Moves the machine onto fresh ground: `terrain` replaces the current one (an
    /// operator who has dug a spot out tracks or swings to the next strip; the arm's
    /// state and the soil ledger carry on). Refused while the bucket cuts or touches the
    /// ground, or with a grid of another size.
    pub fn replace_terrain(&mut self, terrain: Terrain) -> Result<(), PlantError> {
        if self.truth.cut_depth_m > 0.0 || self.truth.contact_force_n.norm() > 0.0 {
            return Err(PlantError::Config(format!(
                "the terrain can only be replaced with the bucket out of the ground (cut \
                 depth {:.3} m, contact force {:.0} N, tip at x = {:.2} m, z = {:.2} m)",
                self.truth.cut_depth_m,
                self.truth.contact_force_n.norm(),
                self.truth.tip.x,
                self.truth.tip.y
            )));
        }
        if terrain.cell_count() != self.terrain.cell_count()
            || terrain.x_min_m() != self.terrain.x_min_m()
        {
            return Err(PlantError::Config(
                "the new terrain must have the grid of the old one".into(),
            ));
        }
        self.terrain = terrain;
        self.obstacle_entry = Default::default();
        Ok(())
    }

    /// Where the machine frame is in the world (the base's slide and pitch).
    pub fn machine_pose(&self) -> crate::base::MachinePose {
        self.base.pose()
    }

    /// The arm (model and state).
    pub fn arm(&self) -> &HydraulicArm {
        &self.arm
    }

    /// Soil bookkeeping.
    pub fn ledger(&self) -> SoilLedger {
        self.ledger
    }

    /// Soil in the bucket when it is full to the spill limit.
    pub fn spill_limit_kg(&self) -> f64 {
        self.spill_limit_kg
    }

    /// Pours soil out of a bucket whose opening faces down past [`POUR_TILT_RAD`]: into
    /// the truck above [`TRUCK_RIM_HEIGHT_M`], else onto the ground under the tip. The
    /// opening's normal is the pin → tip direction turned back by 90°, (sin φ, −cos φ):
    /// it faces the machine at φ = −π/2 and up when the bucket is curled (φ ≈ −3.9).
    fn pour(&mut self, phi_rad: f64, tip: Point2<f64>, dt_s: f64) -> Result<(), PlantError> {
        // (An empty bucket pours nothing: its opening is not looked at.)
        if self.ledger.in_bucket_kg <= 0.0 || -phi_rad.cos() > -POUR_TILT_RAD.sin() {
            return Ok(());
        }
        let kg = (self.spill_limit_kg / POUR_TIME_S * dt_s).min(self.ledger.in_bucket_kg);
        if tip.y >= self.ground_z_m + TRUCK_RIM_HEIGHT_M {
            self.ledger.dumped_kg += kg;
            self.ledger.in_bucket_kg -= kg;
        } else {
            let placed_m3 = self
                .terrain
                .deposit(tip.x - 0.3, tip.x + 0.3, kg / self.soil.density_kg_per_m3)
                .map_err(|e| PlantError::Diverged(format!("terrain deposit: {e}")))?;
            let placed_kg = placed_m3 * self.soil.density_kg_per_m3;
            self.ledger.returned_kg += placed_kg;
            // The volume's round trip may leave −1e-17 kg: an empty bucket is empty.
            self.ledger.in_bucket_kg = (self.ledger.in_bucket_kg - placed_kg).max(0.0);
        }
        Ok(())
    }

    /// Compliant contact of the bucket's lip and shell with buried obstacles: a penalty
    /// force at each point of [`SHELL_CONTACT_FRACTIONS`] inside an obstacle, along its
    /// surface normal, k d − c v_n (never pulling), with Coulomb friction
    /// [`OBSTACLE_FRICTION`] along the surface (regularised below [`SLIP_SPEED_M_S`]), both
    /// on the lip's and shell's motion over the last [`CUT_FRAME_SMOOTHING_S`] (`velocity`,
    /// `rate`): a bucket resting on a pipe at relief jitters by a few cm/s from one
    /// millisecond to the next, and friction on that flipped sign every step. The normal is the obstacle's nearest surface's; a point that
    /// has gone so deep that it turned by more than 90° from the normal of its first
    /// contact (past a pipe's centre line) keeps that first one, so it cannot slip through
    /// to the far side.
    /// Returns the force (world frame) and its moment about the tip.
    fn obstacle_contact(
        &mut self,
        tip: Point2<f64>,
        velocity: Vector2<f64>,
        rate_rad_s: f64,
        blade: Vector2<f64>,
    ) -> (Vector2<f64>, f64) {
        let (mut force, mut moment) = (Vector2::zeros(), 0.0);
        for (k, fraction) in SHELL_CONTACT_FRACTIONS.iter().enumerate() {
            let r = blade * *fraction;
            let point = tip + r;
            let Some(p) = self.terrain.penetration_of(point) else {
                self.obstacle_entry[k] = None;
                continue;
            };
            let entry = *self.obstacle_entry[k].get_or_insert(p.normal);
            let normal = if p.normal.dot(&entry) > 0.0 {
                p.normal
            } else {
                entry
            };
            let velocity = velocity + rate_rad_s * Vector2::new(-r.y, r.x);
            let pressing = (self.contact.stiffness_n_per_m * p.depth_m
                - self.contact.damping_n_s_per_m * velocity.dot(&normal))
            .max(0.0);
            let tangent = Vector2::new(-normal.y, normal.x);
            let slip = velocity.dot(&tangent);
            let f = normal * pressing
                - tangent * (OBSTACLE_FRICTION * pressing * (slip / SLIP_SPEED_M_S).tanh());
            force += f;
            moment += r.x * f.y - r.y * f.x;
        }
        (force, moment)
    }

    /// The bucket's contact with soil and obstacles now: the soil's cutting resistance
    /// (before the no-reversal limit of [`Plant::step`]), the back shell's bearing, the
    /// obstacles' force and moment, and the cut depth.
    fn contact_forces(
        &mut self,
        tip: Point2<f64>,
        tip_velocity: Vector2<f64>,
        tip_rate_rad_s: f64,
        blade: Vector2<f64>,
    ) -> Contact {
        // The direction of travel is that of the edge's motion over the last
        // CUT_FRAME_SMOOTHING_S (the chip and its wedge do not turn within a millisecond;
        // a frame that followed each step's velocity made the soil force, the velocity
        // and the cut depth chatter at period 2), and of real motion only: a stalled
        // bucket's velocity is noise, and a frame that followed it would flip the force.
        let alpha = (self.step_s / CUT_FRAME_SMOOTHING_S).min(1.0);
        self.travel_velocity += (tip_velocity - self.travel_velocity) * alpha;
        let travel_velocity = self.travel_velocity;
        self.tip_rate_smooth_rad_s += (tip_rate_rad_s - self.tip_rate_smooth_rad_s) * alpha;
        if travel_velocity.norm() > FRAME_MIN_SPEED_M_S
            && let Some(frame) = CutFrame::from_blade(travel_velocity, blade)
        {
            self.last_frame = Some(frame);
        }
        // The cut depth is that of the soil the edge is about to cut: the cells behind it
        // were lowered to its path on the last step. The look-ahead is where the edge will
        // be, so it scales with the travel's horizontal speed: a bucket swept (nearly)
        // vertically reads its own column, and one creeping at the foot of a cut face
        // meets the face as it reaches it instead of jumping its full height into the
        // depth whenever its millimetre jitter turns forward.
        let ahead_x =
            tip.x + (travel_velocity.x * CUT_LOOKAHEAD_S).clamp(-CUT_LOOKAHEAD_M, CUT_LOOKAHEAD_M);
        let surface = self
            .terrain
            .height_at_m(tip.x)
            .max(self.terrain.height_at_m(ahead_x));
        let depth = (surface - tip.y).max(0.0);
        let (obstacle, obstacle_moment_nm) =
            self.obstacle_contact(tip, travel_velocity, self.tip_rate_smooth_rad_s, blade);
        let mut soil = Vector2::zeros();
        let mut bearing_n = Vector2::zeros();
        if depth > 0.0
            && let Some(frame) = self.last_frame
        {
            // Lifting out of the cut, the FEE's depth is the chip's thickness across the
            // travel: the full face for a horizontal drag, shrinking as the edge turns up,
            // to nothing for a vertical lift, where no soil lies above the edge's own
            // (already cut) column. Going down, the face ahead is intact: full depth.
            let travel = frame.travel();
            let chip_m = if travel.y > 0.0 {
                depth * travel.x.abs()
            } else {
                depth
            };
            let cut = CutGeometry {
                depth_m: chip_m,
                width_m: self.bucket_width_m,
                rake_angle_rad: frame.rake_angle_rad().clamp(0.1, MAX_RAKE_RAD),
                // Only the soil ahead of the lip loads the wedge (the load already in the
                // bucket rests on its floor and shell, not on the failure surface): the
                // loosened chip pushed up ahead of the edge, heaped about as high as the
                // cut is deep (estimate, as the Zelenin check's), and any spill, which
                // lies on the terrain ahead and deepens the cut itself.
                surcharge_pa: self.soil.surcharge_pa_from_heap(chip_m),
                lip_thickness_m: LIP_THICKNESS_M,
            };
            // Geometry outside the FEE's validity (D ≤ 0) gives no wedge force; the
            // penetration and obstacle terms still act.
            if let Ok(force) = digging_resistance_with(&self.soil, &self.bearing, &cut) {
                // The FEE's factors grow without bound as the rake nears π − δ − φ (the
                // blade pushed nearly face-on or backwards: no wedge forms). Such a push is
                // a footing pressed into the soil, so its resistance is capped at the
                // Terzaghi/Vesić bearing capacity of the blade's face (depth × width). At
                // normal rakes the FEE force is far below it (0.3 m in clay: 91 kN ≪ 290 kN).
                let factors = self.bearing;
                let gamma = self.soil.unit_weight_n_per_m3();
                let q_ult = self.soil.cohesion_pa * factors.n_c
                    + cut.surcharge_pa * factors.n_q
                    + 0.5 * gamma * chip_m * factors.n_gamma;
                let cap_n = q_ult * chip_m * self.bucket_width_m;
                let magnitude = force.tangential_n.hypot(force.normal_n);
                let scale = if magnitude > cap_n {
                    cap_n / magnitude
                } else {
                    1.0
                };
                // A bucket is not a thin blade: its heel bears on the floor of the cut, so
                // the normal component may push the bucket out of the soil but does not pull
                // it in (a thin tine's "suction", which the heel carries).
                // Cutting needs motion: the resistance is mobilised with the edge's speed
                // up to FRAME_MIN_SPEED_M_S (a regularised Coulomb law), so a bucket at
                // rest in the cut is held by its shell and the passivity limit, and its
                // millimetre jitter does not switch the wedge force on and off.
                let mobilised = (travel_velocity.norm() / FRAME_MIN_SPEED_M_S).min(1.0);
                soil = (-force.tangential_n * frame.travel()
                    - force.normal_n.min(0.0) * frame.away_from_soil())
                    * scale
                    * mobilised;
            }
            // Pushed back-first into the soil (not edge- or mouth-first), the bucket's back
            // shell bears on it: Terzaghi's q = c N_c + γ d N_q + ½ γ B N_γ (Vesić's
            // factors) over a band of the shell, against that motion. The back faces the
            // bowl side of the pin → tip line, 90° counter-clockwise (exc-model).
            let line = -blade / blade.norm().max(1e-9);
            let back = Vector2::new(-line.y, line.x);
            // A footing's bearing capacity is mobilised by settling into the soil, not by
            // a speed: the push into it builds up over BEARING_MOBILISATION_M and relaxes
            // as the back moves away (a slow back-first drift meets a slowly growing
            // resistance, not the full capacity at once; a bucket that jitters on the
            // soil keeps the resistance its push has built instead of switching it on
            // and off with the sign of its speed).
            let into = travel_velocity.dot(&back);
            self.back_push_m =
                (self.back_push_m + into * self.step_s).clamp(0.0, BEARING_MOBILISATION_M);
            if self.back_push_m > 0.0 {
                let factors = self.bearing;
                let gamma = self.soil.unit_weight_n_per_m3();
                let q_ult = self.soil.cohesion_pa * factors.n_c
                    + gamma * depth * factors.n_q
                    + 0.5 * gamma * BEARING_LENGTH_M * factors.n_gamma;
                // On the part of the band that is in the soil (as the lip's face: the force
                // grows from nothing as the shell enters, instead of jumping with the
                // first millimetre of depth).
                let bearing = q_ult * depth.min(BEARING_LENGTH_M) * self.bucket_width_m;
                let mobilised = (self.back_push_m / BEARING_MOBILISATION_M).min(1.0);
                bearing_n = -back * bearing * mobilised;
            }
        } else {
            self.back_push_m = 0.0;
        }
        Contact {
            cutting_n: soil,
            bearing_n,
            obstacle_n: obstacle,
            obstacle_moment_nm,
            depth_m: depth,
        }
    }

    /// One step of `dt_s` towards the joint references.
    pub fn step(
        &mut self,
        angle_ref: &Vector3<f64>,
        rate_ref: &Vector3<f64>,
        dt_s: f64,
    ) -> Result<&PlantTruth, PlantError> {
        self.step_s = dt_s;
        let theta = self.arm.theta();
        let theta_dot = self.arm.theta_dot();
        if self.posture.theta() != &theta {
            self.posture = Posture::new(&theta);
        }
        let posture = self.posture;
        let kinematics = &self.arm.model.kinematics;
        let pose = kinematics.forward_at(&posture);
        let joints = kinematics.joint_positions_at(&posture);
        let jacobian = kinematics.jacobian_at(&posture);
        // The arm works in the machine frame; soil, terrain and obstacles are in the world
        // frame, which the base's pitch and slide move the machine frame in.
        let base = self.base;
        let tip = base.to_world(Point2::new(pose.x_m, pose.z_m));
        let tip_velocity_of = |theta_dot: &Vector3<f64>| {
            let v = jacobian * theta_dot;
            base.rotate_to_world(Vector2::new(v[0], v[1])) + base.velocity_at(tip)
        };
        let tip_velocity = tip_velocity_of(&theta_dot);
        let blade = base.rotate_to_world(joints.bucket_pin_m - Vector2::new(pose.x_m, pose.z_m));

        let tip_rate_rad_s = (jacobian * theta_dot)[2] + base.pitch_rate_rad_s;
        let contact = self.contact_forces(tip, tip_velocity, tip_rate_rad_s, blade);
        let depth = contact.depth_m;
        let mut soil = contact.cutting_n;
        // Forces at the tip and a moment about it, world frame → joint torques.
        let wrench_torque = |f: Vector2<f64>, moment_nm: f64| {
            let f = base.rotate_to_machine(f);
            jacobian.transpose() * Vector3::new(f.x, f.y, moment_nm)
        };
        // What does not depend on the cutting resistance's share: the obstacles and the
        // back shell's bearing (a reaction to how far the shell has been pushed in, which
        // the passivity limit below must not switch with the sign of a jittering speed).
        let (obstacle, obstacle_moment_nm) = (
            contact.obstacle_n + contact.bearing_n,
            contact.obstacle_moment_nm,
        );
        // Soil resistance is passive and can at most stop the bucket, never throw it back.
        // Hundreds of kN on a few tonnes make it a stiff damper for an explicit 1 ms step, so
        // the step is predicted without and with it, and the resistance is limited to what
        // brings the tip's free motion to rest.
        // Every prediction starts from the same state: one set of terms serves them all,
        // and when the soil's resistance needs no limit, the full prediction is the step.
        let terms = self.arm.terms_at(&posture);
        let drive = self.arm.drive(&terms, angle_ref, rate_ref)?;
        let mut soil_share = 1.0;
        let mut predicted = None;
        if soil.norm() > 0.0 {
            let free_rates = self.arm.rates_driven(
                &drive,
                &wrench_torque(obstacle, obstacle_moment_nm),
                dt_s,
            )?;
            let v_free = tip_velocity_of(&free_rates);
            let speed = v_free.norm();
            if speed > 1e-9 {
                let direction = v_free / speed;
                // Passive: no part of the soil's resistance may push the bucket along its
                // own motion (the cut frame follows the motion with a lag, so after a
                // quick reversal its force would otherwise assist it).
                let assisting = soil.dot(&direction);
                if assisting > 0.0 {
                    soil -= direction * assisting;
                }
                let full = self.arm.predict_driven(
                    &drive,
                    &wrench_torque(obstacle + soil, obstacle_moment_nm),
                    dt_s,
                )?;
                let along_full = tip_velocity_of(&full.theta_dot).dot(&direction);
                if along_full < 0.0 {
                    soil_share = speed / (speed - along_full);
                } else {
                    predicted = Some(full);
                }
            } else {
                soil_share = 0.0;
            }
        }
        let force = obstacle + soil * soil_share;
        let tau_ext = wrench_torque(force, obstacle_moment_nm);
        // The carried soil's share, seen from the empty machine's model:
        // (M − M₀) θ̈ + (C − C₀) θ̇ + (g − g₀) with the payload this step started with. θ̈ is
        // low-passed at CARRIED_ACCELERATION_HZ: the servo's millisecond chatter is no load
        // any sensor could resolve, the bucket's swings and reversals are.
        let loaded = self.arm.model.dynamics;
        // (soil × 1 is soil to the bit: the full prediction had this very torque.)
        let arm_step = match predicted {
            Some(full) => {
                self.arm.take(&full);
                full.step
            }
            None => self.arm.step_driven(&drive, &tau_ext, dt_s)?,
        };
        let alpha = match self.carried_alpha {
            (dt, alpha) if dt == dt_s => alpha,
            _ => {
                let alpha = 1.0 - (-std::f64::consts::TAU * CARRIED_ACCELERATION_HZ * dt_s).exp();
                self.carried_alpha = (dt_s, alpha);
                alpha
            }
        };
        let theta_ddot = (self.arm.theta_dot() - theta_dot) / dt_s;
        self.theta_ddot_smooth += (theta_ddot - self.theta_ddot_smooth) * alpha;
        let at = &terms.dynamics;
        let (empty_mass, empty_coriolis) = self.empty.mass_and_coriolis_at(&posture, &theta_dot);
        let carried = (at.mass - empty_mass) * self.theta_ddot_smooth
            + (at.coriolis - empty_coriolis) * theta_dot
            + at.gravity
            - self.empty.gravity_torque_at(&posture);
        let external = jacobian
            .transpose()
            .lu()
            .solve(&(tau_ext - carried))
            .map_or(base.rotate_to_machine(force), |w| Vector2::new(w[0], w[1]));

        // The base carries the arm: its weights (payload included) where they are, and
        // the tip force. It pitches or slides when they exceed its hold.
        let links = loaded.links();
        let coms = loaded.link_com_positions_at(&posture);
        let masses: [(f64, Point2<f64>); 3] =
            std::array::from_fn(|i| (links[i].mass_kg, Point2::from(coms[i])));
        let load = self.base.step(&masses, tip, force, dt_s);

        // The cutting edge's path since the last step takes the soil above it.
        self.posture = Posture::new(&self.arm.theta());
        let new_pose = self.arm.model.kinematics.forward_at(&self.posture);
        let new_tip = self.base.to_world(Point2::new(new_pose.x_m, new_pose.z_m));
        let new_phi = new_pose.phi_rad + self.base.pitch_rad;
        let removed_m3 = self
            .terrain
            .cut_below(self.last_tip, new_tip)
            .map_err(|e| PlantError::Diverged(format!("terrain cut: {e}")))?;
        let removed_kg = self.soil.bank_mass_kg(removed_m3);
        self.ledger.removed_kg += removed_kg;
        self.ledger.in_bucket_kg += removed_kg;
        if self.ledger.in_bucket_kg > self.spill_limit_kg {
            let excess_kg = self.ledger.in_bucket_kg - self.spill_limit_kg;
            let volume = excess_kg / self.soil.density_kg_per_m3;
            // Spill stays in front of the bucket as surcharge (DESIGN §8).
            let placed_m3 = self
                .terrain
                .deposit(new_tip.x - 0.3, new_tip.x + 0.3, volume)
                .map_err(|e| PlantError::Diverged(format!("terrain deposit: {e}")))?;
            let placed_kg = placed_m3 * self.soil.density_kg_per_m3;
            self.ledger.returned_kg += placed_kg;
            self.ledger.in_bucket_kg -= placed_kg;
        }
        self.pour(new_phi, new_tip, dt_s)?;
        self.last_tip = new_tip;
        let (along, across) = self.payload_com;
        self.arm
            .model
            .dynamics
            .set_payload(self.ledger.in_bucket_kg, along, across)
            .map_err(|e| PlantError::Diverged(format!("payload: {e}")))?;

        // Lift and drag are the base's own motion; their utilisations say how near it was.
        let lift_ratio = load.lift_ratio();
        let drag_ratio = load.drag_ratio(self.base.params().track_friction);
        let stall_ratio = arm_step.relief_ratio.iter().fold(0.0f64, |a, r| a.max(*r));
        let o = &mut self.overloads;
        let lifted = o.lift.update(
            self.base.lifted(),
            self.base.lifted() || lift_ratio >= OVERLOAD_RELEASE,
            dt_s,
        );
        let dragged = o.drag.update(
            self.base.sliding(),
            self.base.sliding() || drag_ratio >= OVERLOAD_RELEASE,
            dt_s,
        );
        let stalled = o.stall.update(
            arm_step.stalled.iter().any(|s| *s),
            stall_ratio >= OVERLOAD_RELEASE,
            dt_s,
        );
        o.any.follow(lifted || dragged || stalled, dt_s);

        self.time_s += dt_s;
        self.truth = PlantTruth {
            time_s: self.time_s,
            theta: self.arm.theta(),
            theta_dot: self.arm.theta_dot(),
            tip: Vector3::new(new_tip.x, new_tip.y, new_phi),
            contact_force_n: force,
            contact_moment_nm: obstacle_moment_nm,
            external_force_n: external,
            arm: arm_step,
            bucket_soil_kg: self.ledger.in_bucket_kg,
            spilled_soil_kg: self.ledger.returned_kg,
            dumped_soil_kg: self.ledger.dumped_kg,
            cut_depth_m: depth,
            lift_ratio,
            drag_ratio,
            stall_ratio,
            base_lifted: lifted,
            base_dragged: dragged,
            relief_stalled: stalled,
            base_pitch_rad: self.base.pitch_rad,
            base_pitch_rate_rad_s: self.base.pitch_rate_rad_s,
            base_slide_m: self.base.slide_m,
        };
        Ok(&self.truth)
    }
}

/// The most soil the bucket holds in `soil`, kg: its struck volume of loose soil plus
/// the heap the medium stands in over the mouth (DESIGN §8); more spills. A medium whose
/// capacity is below the efficient band (120 % of rated load) cannot reach it.
pub fn bucket_capacity_kg(params: &MachineParams, soil: &SoilPreset) -> f64 {
    let bucket = &params.bucket;
    (bucket.struck_capacity_m3()
        + bucket.heap_volume_m3(soil.heap_angle_rad(bucket.width_m.min(bucket.mouth_length_m))))
        * soil.loose_density_kg_per_m3()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::soil::SoilPresets;
    use crate::terrain::TerrainGrid;
    use exc_model::TipPose;
    use std::path::Path;

    /// A plant on flat clay with a pipe (r = 0.15 m) whose top is 2 cm under the surface
    /// at x = 7 m, the bucket held with its lip at `tip`.
    fn over_a_pipe(tip: TipPose) -> Plant {
        let mut plant = holding(tip, 0.0);
        let mut terrain = plant.terrain().clone();
        terrain
            .add_obstacle(crate::terrain::Obstacle::Pipe {
                centre_m: Point2::new(7.0, -2.0 - 0.02 - 0.15),
                radius_m: 0.15,
            })
            .unwrap();
        plant.terrain = terrain;
        plant
    }

    #[test]
    fn a_bucket_pushed_back_first_slowly_feels_no_bearing_burst() {
        // The bucket 0.2 m deep in clay, its back shell pushed into the soil: slowly (2 cm/s,
        // just above the 1 cm/s below which the cut frame holds still) the bearing builds
        // with the push (2 mm in 0.1 s of its 3 cm), quickly (10 cm/s for 0.4 s) it reaches
        // the full capacity. It was the full capacity × tanh(v / 1 cm/s) at once: 96 % in the
        // first milliseconds of the slow push.
        let bearing_after = |speed_m_s: f64, seconds: f64| {
            let mut plant = holding(TipPose::new(7.0, -2.2, -2.2), 0.0);
            let theta = plant.arm().theta();
            let kinematics = &plant.arm().model.kinematics;
            let pose = kinematics.forward(&theta);
            let tip = Point2::new(pose.x_m, pose.z_m);
            let blade = kinematics.joint_positions(&theta).bucket_pin_m - tip.coords;
            let line = -blade / blade.norm();
            let back = Vector2::new(-line.y, line.x);
            let (mut largest_step, mut last, mut now) = (0.0f64, 0.0, 0.0);
            plant.step_s = 1e-3;
            for k in 0..(seconds / 1e-3).round() as usize {
                let at = tip + back * speed_m_s * k as f64 * 1e-3;
                let contact = plant.contact_forces(at, back * speed_m_s, 0.0, blade);
                now = contact.bearing_n.norm();
                largest_step = largest_step.max(now - last);
                last = now;
            }
            (now, largest_step)
        };
        let (full, _) = bearing_after(0.1, 0.4);
        let (slow, slow_step) = bearing_after(0.02, 0.1);
        println!("full {full:.0} N, slow after 0.1 s {slow:.0} N, largest step {slow_step:.0} N");
        assert!(full > 50e3, "the shell bears: {full}");
        assert!(slow > 0.0 && slow < 0.1 * full, "{slow} of {full}");
        assert!(slow_step < 0.005 * full, "{slow_step} of {full}");
    }

    #[test]
    fn the_bucket_shell_meets_the_pipe_too_not_only_the_lip() {
        // The heel (30 % of the way from the lip to the pin) 2 cm inside the pipe's top,
        // the lip beside it in the soil: the pipe pushes on the shell, with a moment.
        let probe = holding(TipPose::new(7.0, -1.9, -2.2), 0.0);
        let kinematics = &probe.arm().model.kinematics;
        let theta = probe.arm().theta();
        let pose = kinematics.forward(&theta);
        let blade =
            kinematics.joint_positions(&theta).bucket_pin_m - Vector2::new(pose.x_m, pose.z_m);
        let heel = Point2::new(7.0, -2.04);
        let lip = heel - 0.3 * blade;
        let mut plant = over_a_pipe(TipPose::new(lip.x, lip.y, -2.2));
        assert!(
            plant.terrain().penetration_of(lip).is_none(),
            "the lip is clear"
        );
        let held = plant.arm().theta();
        let t = plant.step(&held, &Vector3::zeros(), 1e-3).unwrap();
        assert!(t.contact_force_n.y > 50e3, "{:?}", t.contact_force_n);
        assert!(
            t.contact_moment_nm.abs() > 0.1 * 50e3,
            "{}",
            t.contact_moment_nm
        );
    }

    #[test]
    fn a_bucket_pressed_on_the_pipe_feels_a_steady_force() {
        // The lip pressed 3 cm into the pipe's top and held there for a second: the
        // contact settles to a steady push, with no sign flip from one step to the next.
        let mut plant = over_a_pipe(TipPose::new(7.0, -2.0, -2.2));
        let model = plant.arm().model.clone();
        let pressed = model
            .kinematics
            .inverse(&TipPose::new(7.0, -2.05, -2.2))
            .unwrap();
        let (mut lo, mut hi, mut jump) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
        let mut last = Vector2::zeros();
        for k in 0..1500 {
            let t = plant.step(&pressed, &Vector3::zeros(), 1e-3).unwrap();
            let f = t.contact_force_n;
            if k >= 1000 {
                lo = lo.min(f.x);
                hi = hi.max(f.x);
                jump = jump.max((f - last).norm());
            }
            last = f;
        }
        println!("horizontal {lo:.0}..{hi:.0} N, largest step {jump:.0} N, last {last:?}");
        assert!(last.y > 50e3, "the pipe carries the push: {last:?}");
        assert!(lo * hi >= 0.0 || hi - lo < 5e3, "no sign flip: {lo}..{hi}");
        assert!(
            jump < 0.05 * last.norm(),
            "steady: {jump} of {}",
            last.norm()
        );
    }

    #[test]
    fn the_load_in_the_bucket_does_not_load_the_wedge() {
        // Sand: an empty and a 2.4 t bucket dragged through the same cut meet the same
        // soil force (the load rests on the bucket, not on the failure surface ahead).
        let contact = |load_kg: f64| {
            let mut plant = holding(TipPose::new(7.0, -2.3, -2.2), load_kg);
            plant.soil = SoilPresets::load(&config("soil.toml"))
                .unwrap()
                .get("sand")
                .unwrap()
                .clone();
            plant.spill_limit_kg = f64::INFINITY;
            let model = plant.arm().model.clone();
            let mut peak = 0.0f64;
            for k in 0..400 {
                // Towards the machine at 0.5 m/s, 0.3 m deep.
                let x = 7.0 - 0.5 * k as f64 * 1e-3;
                let theta = model
                    .kinematics
                    .inverse(&TipPose::new(x, -2.3, -2.2))
                    .unwrap();
                let t = plant.step(&theta, &Vector3::zeros(), 1e-3).unwrap();
                if k > 200 {
                    peak = peak.max(t.contact_force_n.x.abs());
                }
            }
            peak
        };
        let (empty, full) = (contact(0.0), contact(2400.0));
        println!("empty {empty:.0} N, full {full:.0} N");
        assert!(empty > 10e3, "the cut resists: {empty}");
        assert!((full - empty).abs() < 0.05 * empty, "{empty} vs {full}");
    }

    #[test]
    fn an_overload_hovering_at_its_limit_is_one_episode_and_its_time_counts() {
        let mut o = OverloadEpisodes::default();
        let at = |o: &mut OverloadEpisodes, ratio: f64| {
            o.update(ratio >= 1.0, ratio >= OVERLOAD_RELEASE, 1e-3);
        };
        // Up to the limit, then hovering between 92 % and 101 % for 100 steps, then gone.
        at(&mut o, 0.5);
        for k in 0..100 {
            at(&mut o, if k % 2 == 0 { 1.01 } else { 0.92 });
        }
        at(&mut o, 0.89);
        assert_eq!(o.episodes, 1);
        assert!((o.seconds - 0.1).abs() < 1e-9, "{}", o.seconds);
        assert!(!o.on);
        at(&mut o, 1.0);
        assert_eq!(o.episodes, 2, "at the limit again: a new episode");
        let mut all = Overloads::default();
        all.follow([true, true, false], 1e-3);
        all.follow([false, true, false], 1e-3);
        all.follow([false, false, true], 1e-3);
        assert_eq!(all.events(), 3);
        assert!((all.any.seconds - 3e-3).abs() < 1e-12, "the union's time");
        assert_eq!(all.any.episodes, 1);
    }

    fn config(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../config")
            .join(name)
    }

    /// A plant holding `theta` with `load_kg` in the bucket, on flat ground.
    fn holding(tip: TipPose, load_kg: f64) -> Plant {
        let params = MachineParams::load(config("excavator.toml")).unwrap();
        let soils = SoilPresets::load(&config("soil.toml")).unwrap();
        let grid = TerrainGrid {
            x_min_m: 2.0,
            x_max_m: 12.0,
            cell_m: 0.05,
            width_m: params.bucket.width_m,
        };
        let ground = -params.machine.boom_foot_height_m;
        let terrain = Terrain::flat(&grid, ground).unwrap();
        let model = exc_model::ExcavatorModel::new(&params).unwrap();
        let theta = model.kinematics.inverse(&tip).unwrap();
        let mut plant = Plant::new(
            &params,
            soils.get("clay").unwrap(),
            terrain,
            ContactParameters::default(),
            theta,
        )
        .unwrap();
        plant.ledger.removed_kg = load_kg;
        plant.ledger.in_bucket_kg = load_kg;
        plant
    }

    fn hold_for(plant: &mut Plant, seconds: f64) {
        let theta = plant.arm().theta();
        for _ in 0..(seconds / 1e-3).round() as usize {
            plant.step(&theta, &Vector3::zeros(), 1e-3).unwrap();
        }
    }

    #[test]
    fn an_opened_bucket_above_the_rim_pours_into_the_truck_and_a_curled_one_keeps_its_load() {
        // Curled (opening up), 2 m above the ground: nothing leaves.
        let mut curled = holding(TipPose::new(4.0, 0.0, -3.2), 3000.0);
        hold_for(&mut curled, 1.0);
        assert_eq!(curled.ledger().in_bucket_kg, 3000.0);
        // Opened, tip 0.4 m above the rim (ground −2 m, rim 3.2 m above it).
        let mut open = holding(TipPose::new(9.5, 1.6, -0.7), 3000.0);
        hold_for(&mut open, 0.2);
        let poured = 3000.0 - open.ledger().in_bucket_kg;
        let rate = open.spill_limit_kg() / POUR_TIME_S;
        assert!(
            (poured - 0.2 * rate).abs() < 0.01 * rate,
            "{poured} vs {rate}/s"
        );
        hold_for(&mut open, 3.0);
        let ledger = open.ledger();
        assert_eq!(ledger.in_bucket_kg, 0.0);
        assert!((ledger.dumped_kg - 3000.0).abs() < 1e-6, "{ledger:?}");
        assert_eq!(ledger.returned_kg, 0.0);
        assert!((open.truth().dumped_soil_kg - 3000.0).abs() < 1e-6);
    }

    #[test]
    fn poured_below_the_rim_the_soil_lands_on_the_ground_under_the_tip() {
        let mut low = holding(TipPose::new(9.5, -0.5, -0.7), 2000.0);
        let before = low.terrain().volume_m3(-100.0);
        hold_for(&mut low, 3.0);
        let ledger = low.ledger();
        assert_eq!(ledger.dumped_kg, 0.0);
        assert!(ledger.in_bucket_kg < 1e-6, "{ledger:?}");
        let added_m3 = low.terrain().volume_m3(-100.0) - before;
        let density = low.soil.density_kg_per_m3;
        assert!((added_m3 * density - 2000.0).abs() < 1.0, "{added_m3} m³");
        // Under the tip, not elsewhere.
        let x = low.truth().tip.x;
        assert!(low.terrain().height_at_m(x) > -2.0 + 0.01);
        assert_eq!(low.terrain().height_at_m(x + 1.5), -2.0);
    }
}
