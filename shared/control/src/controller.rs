//! The controller component: one [`Controller::step`] per machine-state sample.

use exc_dmp::{Coupling, DmpConfig, DmpState, TipDmp};
use exc_messages::{
    CyclePhase, ForceEstimate, Header, JointCommand, MachineState, Name, NominalPlan,
    SupervisorState, TipPose, TipWrench,
};
use exc_model::{ArmDynamics, ExcavatorModel, JointLimits, Kinematics, MachineParams};
use exc_modulator::{ForcePattern, Modulator, ModulatorOutput, Patterns};
use exc_observer::{MomentumObserver, ObserverInput};
use nalgebra::{Vector2, Vector3};

use crate::ControlError;
use crate::config::{ControlConfig, Medium, PatternKind, StateChecks};
use crate::fill::{EdgeTrace, FillReference, SweptFill};
use crate::plan::tip_dmp_of;
use crate::reflex::{MachineLimits, ReflexInput, ReflexOutput, StrikeReflex};
use crate::transfer::{JointMove, MAX_SETTLE_S, Stage, TransferConfig};

/// Whether the modulator's coupling bends the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlMode {
    /// The planner's DMP alone; the modulator still computes (and reports) its feedback.
    Nominal,
    /// The DMP bent by the force-pattern coupling (eq. 2.6, 3.1–3.2).
    Modulated,
    /// As `Modulated`, with the pattern's medium scale estimated during the first part of
    /// each cut (`modulation.adaptive`) instead of the preset's.
    ModulatedAdaptive,
}

impl ControlMode {
    /// Every mode, in the order experiments report them.
    pub const ALL: [ControlMode; 3] = [Self::Nominal, Self::Modulated, Self::ModulatedAdaptive];

    /// The mode's name on command lines and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Nominal => "nominal",
            Self::Modulated => "modulated",
            Self::ModulatedAdaptive => "modulated-adaptive",
        }
    }
}

impl std::fmt::Display for ControlMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for ControlMode {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == text)
            .ok_or_else(|| {
                format!("mode {text:?}: expected nominal, modulated or modulated-adaptive")
            })
    }
}

/// Everything one step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// What the sensor driver forwards to the machine (or, with `hold`, replaces by stop).
    pub command: JointCommand,
    /// The observer's estimate with the pattern and the feedback ratio.
    pub estimate: ForceEstimate,
    /// The modulator's full answer (zero before contact and without a plan).
    pub modulation: ModulatorOutput,
    /// The cycle phase after this step.
    pub phase: CyclePhase,
    /// Time in the normalised pattern (s), while digging.
    pub pattern_time_s: Option<f64>,
    /// The strike reflex this step (zero outside a plan and in nominal mode).
    pub reflex: ReflexOutput,
}

/// Counters over the controller's life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ControlStats {
    /// Steps taken.
    pub steps: u64,
    /// Steps that held instead of following the plan.
    pub holds: u64,
    /// Steps whose reference was clamped into the joint limits.
    pub joint_limited: u64,
    /// Plans started early because the approach touched the ground.
    pub contact_starts: u64,
    /// Strikes the reflex retracted from (each onset).
    pub strikes: u64,
    /// Steps the reflex spent retracting.
    pub reflex_steps: u64,
}

struct ActivePlan {
    cycle: u64,
    dmp: TipDmp,
    states: [DmpState; 3],
    elapsed_s: f64,
    contact_at_s: Option<f64>,
    coupling: [f64; 2],
    /// Sums of the estimate and of the unscaled pattern over the adaptive window (N).
    scale_sums: (f64, f64),
    /// The scale estimated at the window's end (`ModulatedAdaptive`).
    adapted_scale: Option<f64>,
    trajectory_slope_rad: f64,
    terrain_slope_rad: f64,
    /// The bucket has been brought to the plan's start.
    positioned: bool,
    /// The plan's clock has reached its end: the transfer has begun.
    finished: bool,
    /// The strike reflex's retraction so far (m along its path), as a tip offset (x, z),
    /// its direction, and whether it was retracting last step.
    reflex_offset_m: f64,
    reflex_vec: Vector2<f64>,
    reflex_dir: Vector2<f64>,
    reflex_retracting: bool,
    /// The ground the plan was made for (empty for a taught plan).
    ground: exc_messages::GroundProfile,
    /// The soil swept since contact (modulated modes with the fill followed).
    swept: Option<SweptFill>,
    /// How far the fill's integral has moved the path along the surface normal (m, up
    /// positive), and the fill error of this step (share of rated load, behind positive).
    fill_offset_m: f64,
    fill_behind: f64,
}

/// The fill followed besides the force (`crate::fill`), for one medium.
#[derive(Debug, Clone, PartialEq)]
struct FillFollow {
    rate_m_s: f64,
    max_offset_m: f64,
    target_ratio: f64,
    lead_share_floor: f64,
    rise_deadband_ratio: f64,
    /// Width × bank density / rated load: the fill ratio per m² of swept area.
    ratio_per_m2: f64,
    reference: FillReference,
}

impl FillFollow {
    /// The fill error projected to the cut's end (share of rated load, behind positive):
    /// what is due by the plan's `share` of its sweep less what `swept_m2` weighs, over
    /// that share (at least the lead floor); ahead of the target only the excess beyond
    /// the rise deadband counts.
    fn behind(&self, share: f64, swept_m2: f64) -> f64 {
        let due = self.target_ratio * share;
        // (max/min, not clamp: no panic path in the loop, whatever the floor.)
        let behind =
            (due - swept_m2 * self.ratio_per_m2) / share.max(self.lead_share_floor).min(1.0);
        behind.max(0.0) + (behind + self.rise_deadband_ratio).min(0.0)
    }
}

/// State checks → momentum observer → force-pattern modulator → DMP step → inverse
/// kinematics → joint references, at the observer's step (1 kHz). No I/O, no clock: the
/// caller feeds machine-state samples and plans and publishes what comes out.
///
/// It **holds** (a command with `hold` set and the reason, the references frozen where
/// the hold began) when the state is invalid (validity flags, NaN/inf, out of range: such a
/// sample never reaches the observer), when there is no valid plan, or when the plan's
/// pose is out of reach. After a held state sample the observer restarts (its integral
/// must not span a gap); the plan resumes where it stopped.
pub struct Controller {
    kinematics: Kinematics,
    limits: JointLimits,
    checks: StateChecks,
    observer: MomentumObserver,
    observer_restart: bool,
    modulator: Modulator,
    adaptive: crate::config::AdaptiveScale,
    contact_force_n: f64,
    phase_stop_per_m2: f64,
    dmp: DmpConfig,
    mode: ControlMode,
    step_s: f64,
    plan: Option<ActivePlan>,
    hold_at: Option<Vector3<f64>>,
    last_ref: Option<Vector3<f64>>,
    /// The supervisor's last reported state was `Halted`.
    supervisor_halted: bool,
    seq: u64,
    stats: ControlStats,
    transfer: TransferConfig,
    /// Joint angles over the truck, bucket curled (carry) and open (dump).
    carry_rad: Vector3<f64>,
    dump_rad: Vector3<f64>,
    stage: Option<Stage>,
    /// The empty arm's dynamics (link masses where they are, for the base's moments).
    dynamics: ArmDynamics,
    machine_limits: MachineLimits,
    reflex: StrikeReflex,
    /// `reflex.reaim_below_deg`.
    reaim_below_deg: f64,
    /// Where each plan's pattern comes from.
    patterns: Patterns,
    /// The fill followed (none without the medium's density or with the fill off).
    fill: Option<FillFollow>,
    /// Where the edge has been while following plans: the ground the LiDAR could not see
    /// lies no higher (`crate::fill::EdgeTrace`).
    edge_trace: EdgeTrace,
}

/// The strip an [`EdgeTrace`] covers (m forward of the boom foot): the profile's 64
/// quarter-metre cells (exc_messages::GROUND_PROFILE_MAX_CELLS).
const EDGE_TRACE_X_M: (f64, f64) = (0.0, 16.0);

/// The approach to a plan's start ends at ground contact only this close above the start
/// (m): higher up the force is no ground the plan could be meant for (a load swinging,
/// a model error in the air). Estimate: the ground the plan was made for is wrong by
/// decimetres, not metres.
pub const APPROACH_CONTACT_BAND_M: f64 = 1.0;

/// The force pattern `plan` carries, if any: `Err` names what is wrong with a malformed one.
pub fn plan_pattern(plan: &NominalPlan) -> Result<Option<ForcePattern>, String> {
    let p = &plan.pattern;
    if p.mean_n.is_empty() && p.sd_n.is_empty() {
        return Ok(None);
    }
    if p.mean_n.len() != p.sd_n.len() {
        return Err(format!(
            "pattern: {} means and {} sds",
            p.mean_n.len(),
            p.sd_n.len()
        ));
    }
    if !(p.step_s.is_finite() && p.step_s > 0.0) {
        return Err(format!("pattern: step_s = {} (positive)", p.step_s));
    }
    let samples = p
        .mean_n
        .as_slice()
        .iter()
        .zip(p.sd_n.as_slice())
        .enumerate()
        .map(|(k, (mean_n, sd_n))| exc_modulator::PatternSample {
            t_s: k as f64 * p.step_s,
            mean_n: *mean_n,
            sd_n: *sd_n,
        })
        .collect();
    ForcePattern::new(samples, &format!("the plan of cycle {}", plan.cycle))
        .map(Some)
        .map_err(|e| format!("pattern: {e}"))
}

/// The fill followed (modulated modes, `modulation.fill.rate_m_s` > 0; `None` when off),
/// the swept soil weighed at `bank_density_kg_per_m3` (the medium's). Its reference is a
/// plan's, set with the plan.
fn fill_follow(
    config: &crate::config::FillConfig,
    params: &MachineParams,
    bank_density_kg_per_m3: f64,
) -> Result<Option<FillFollow>, ControlError> {
    if !(bank_density_kg_per_m3.is_finite() && (500.0..=5000.0).contains(&bank_density_kg_per_m3)) {
        return Err(ControlError::Config {
            origin: "control.toml".into(),
            reason: format!("bank density {bank_density_kg_per_m3} kg/m³ is outside [500, 5000]"),
        });
    }
    let bucket = &params.bucket;
    Ok((config.rate_m_s > 0.0).then(|| FillFollow {
        rate_m_s: config.rate_m_s,
        max_offset_m: config.max_offset_m,
        target_ratio: config.target_ratio,
        lead_share_floor: config.lead_share_floor,
        rise_deadband_ratio: config.rise_deadband_ratio,
        ratio_per_m2: bucket.width_m * bank_density_kg_per_m3 / bucket.rated_load_kg,
        reference: FillReference::from_path(&[], 0.0),
    }))
}

/// The fill timing of a plan: its nominal tip path, rolled out at 10 ms.
fn plan_fill_reference(
    dmp: &TipDmp,
    terrain_slope_rad: f64,
    ground: &exc_messages::GroundProfile,
) -> FillReference {
    let tau = dmp.dims[0].tau_s();
    let x = dmp.dims[0].rollout(0.01, tau);
    let z = dmp.dims[1].rollout(0.01, tau);
    let path: Vec<(f64, f64, f64)> = x
        .iter()
        .zip(&z)
        .map(|(&(t, x), &(_, z))| (t, x, z))
        .collect();
    FillReference::from_path_on(&path, terrain_slope_rad, ground)
}

fn hold_name(reason: &str) -> Name {
    Name::new(reason)
}

impl Controller {
    /// A controller of the machine `params` describe, following `patterns` (one pattern,
    /// or each plan's terrain's) × the medium's scale, and the fill weighed at its density.
    pub fn new(
        params: &MachineParams,
        config: &ControlConfig,
        dmp: DmpConfig,
        patterns: impl Into<Patterns>,
        medium: Medium,
        mode: ControlMode,
    ) -> Result<Self, ControlError> {
        let pattern_scale = medium.pattern_scale;
        let model = &ExcavatorModel::new(params).map_err(|e| ControlError::Config {
            origin: "excavator.toml".into(),
            reason: e.to_string(),
        })?;
        let observer =
            MomentumObserver::new(model, &config.observer).map_err(|e| ControlError::Config {
                origin: "control.toml".into(),
                reason: format!("observer: {e}"),
            })?;
        // The adaptive mode starts every cut from the pattern's own medium (scale 1).
        let pattern_scale = match mode {
            ControlMode::ModulatedAdaptive => 1.0,
            _ => pattern_scale,
        };
        let patterns = patterns.into();
        let modulator = Modulator::new(
            patterns.for_slope(0.0),
            pattern_scale,
            config.modulation.f_margin_n,
        )
        .and_then(|m| m.with_shaping(config.modulation.deepen_gain, config.modulation.deadband_sd))
        .map_err(|e| ControlError::Config {
            origin: "control.toml".into(),
            reason: e.to_string(),
        })?;
        dmp.validate().map_err(|e| ControlError::Config {
            origin: "dmp.toml".into(),
            reason: e.to_string(),
        })?;
        let transfer = config.transfer;
        let dump_rad = model
            .kinematics
            .inverse(&transfer.dump_tip.pose())
            .map_err(|e| ControlError::Config {
                origin: "control.toml".into(),
                reason: format!("`transfer.dump_tip` cannot be reached: {e}"),
            })?;
        let carry_rad = Vector3::new(dump_rad[0], dump_rad[1], transfer.carry_bucket_rad);
        if model.kinematics.limits.clamp(&carry_rad) != carry_rad {
            return Err(ControlError::Config {
                origin: "control.toml".into(),
                reason: format!(
                    "`transfer.carry_bucket_rad` = {} is outside the bucket's joint limits",
                    transfer.carry_bucket_rad
                ),
            });
        }
        Ok(Self {
            kinematics: model.kinematics,
            limits: model.kinematics.limits,
            checks: config.state,
            observer,
            observer_restart: false,
            modulator,
            adaptive: config.modulation.adaptive,
            contact_force_n: config.modulation.contact_force_n,
            phase_stop_per_m2: config.tracking.phase_stop_per_m2,
            dmp,
            mode,
            step_s: config.observer.step_s,
            plan: None,
            hold_at: None,
            last_ref: None,
            supervisor_halted: false,
            seq: 0,
            stats: ControlStats::default(),
            transfer,
            carry_rad,
            dump_rad,
            stage: None,
            dynamics: model.dynamics,
            machine_limits: MachineLimits::new(
                params,
                model.cylinders,
                config.reflex.track_friction,
            ),
            reflex: StrikeReflex::new(config.reflex),
            reaim_below_deg: config.reflex.reaim_below_deg,
            patterns,
            fill: match medium.bank_density_kg_per_m3 {
                Some(density) => fill_follow(&config.modulation.fill, params, density)?,
                None => None,
            },
            edge_trace: EdgeTrace::new(EDGE_TRACE_X_M.0, EDGE_TRACE_X_M.1),
        })
    }

    /// The fill the current cut has swept so far, × rated load (`None` before contact or
    /// without a medium's density).
    pub fn swept_fill_ratio(&self) -> Option<f64> {
        let fill = self.fill.as_ref()?;
        let swept = self.plan.as_ref()?.swept.as_ref()?;
        Some(swept.area_m2() * fill.ratio_per_m2)
    }

    /// The controller the configuration directory `dir` describes (control.toml,
    /// dmp.toml, excavator.toml and the patterns control.toml names), in `mode`, with
    /// the pattern scale of the soil preset `soil`. `taught_pattern` follows
    /// `modulation.taught_pattern` (the taught paths' pattern) instead of the learned
    /// plans' patterns.
    pub fn from_config(
        dir: &std::path::Path,
        mode: ControlMode,
        soil: &str,
        taught_pattern: bool,
    ) -> Result<Self, ControlError> {
        let config_error = |file: &str, reason: String| ControlError::Config {
            origin: dir.join(file).display().to_string(),
            reason,
        };
        let control = ControlConfig::load(&dir.join("control.toml"))?;
        let dmp = DmpConfig::load(&dir.join("dmp.toml"))
            .map_err(|e| config_error("dmp.toml", e.to_string()))?;
        let patterns = if taught_pattern {
            let path = dir.join(&control.modulation.taught_pattern);
            Patterns::Single(ForcePattern::load(&path).map_err(|e| {
                config_error("control.toml", format!("modulation.taught_pattern: {e}"))
            })?)
        } else {
            control.learned_patterns(dir)?
        };
        let params = MachineParams::load(dir.join("excavator.toml"))
            .map_err(|e| config_error("excavator.toml", e.to_string()))?;
        let kind = if taught_pattern {
            PatternKind::Taught
        } else {
            PatternKind::Experts
        };
        let medium = control.medium(soil, kind)?;
        Self::new(&params, &control, dmp, patterns, medium, mode)
    }

    /// Starts a cycle on `plan` from its beginning: once a transfer in progress has poured,
    /// the bucket returns to the plan's start (unless it is there already) and the plan
    /// begins. An invalid or mismatched plan is refused with the reason; the controller
    /// then holds until a good one arrives.
    pub fn set_plan(&mut self, plan: &NominalPlan) -> Result<(), ControlError> {
        // A return under way was heading for the previous plan's start.
        if matches!(self.stage, Some(Stage::Return { .. })) {
            self.stage = None;
        }
        match tip_dmp_of(plan, &self.dmp) {
            Ok(dmp) => {
                // The pattern the plan carries (checked whatever is followed: a malformed
                // one is a malformed plan), else the configured one.
                let carried = plan_pattern(plan).map_err(ControlError::Plan)?;
                let pattern = match (&self.patterns, carried) {
                    (Patterns::FromPlan(_), Some(p)) => p,
                    (patterns, _) => patterns.for_slope(plan.terrain_slope_rad),
                };
                if self.mode == ControlMode::ModulatedAdaptive {
                    self.modulator
                        .set_scale(1.0)
                        .map_err(|e| ControlError::Plan(e.to_string()))?;
                }
                self.reflex.reset();
                // The plan's ground where the scan saw it, bounded by the edge's own passes
                // where it did not.
                let ground = self.edge_trace.bound(&plan.ground);
                if let Some(fill) = self.fill.as_mut() {
                    fill.reference = plan_fill_reference(&dmp, plan.terrain_slope_rad, &ground);
                }
                self.modulator.set_pattern(pattern);
                self.plan = Some(ActivePlan {
                    cycle: plan.cycle,
                    states: dmp.start_state(),
                    dmp,
                    elapsed_s: 0.0,
                    contact_at_s: None,
                    coupling: [0.0; 2],
                    scale_sums: (0.0, 0.0),
                    adapted_scale: None,
                    trajectory_slope_rad: plan.trajectory_slope_rad,
                    terrain_slope_rad: plan.terrain_slope_rad,
                    positioned: false,
                    finished: false,
                    reflex_offset_m: 0.0,
                    reflex_vec: Vector2::zeros(),
                    reflex_dir: Vector2::new(0.0, 1.0),
                    reflex_retracting: false,
                    ground,
                    swept: None,
                    fill_offset_m: 0.0,
                    fill_behind: 0.0,
                });
                Ok(())
            }
            Err(e) => {
                // A cycle whose plan is over keeps it: its transfer goes on to `Done` and
                // waits there for a plan it can use.
                if !self.plan.as_ref().is_some_and(|p| p.finished) {
                    self.plan = None;
                }
                Err(e)
            }
        }
    }

    /// The supervisor's state, as its status says. When a halt is cleared (`exc reset`:
    /// halted, then anything else) the controller forgets its plan, any transfer under way
    /// and its last reference: the plan's time ran on while the machine held under stop
    /// frames, so following it again would jump. The next plan (the planner re-offers the
    /// cycle's) starts with a return from where the machine stands. True when it did.
    pub fn on_supervisor(&mut self, state: SupervisorState) -> bool {
        let was_halted = std::mem::replace(
            &mut self.supervisor_halted,
            state == SupervisorState::Halted,
        );
        if was_halted && state != SupervisorState::Halted {
            self.plan = None;
            self.stage = None;
            self.last_ref = None;
            return true;
        }
        false
    }

    /// The cycle of the plan being followed.
    pub fn plan_cycle(&self) -> Option<u64> {
        self.plan.as_ref().map(|p| p.cycle)
    }

    /// The phase now (as the next step would start it).
    pub fn phase(&self) -> CyclePhase {
        match (&self.stage, &self.plan) {
            (Some(stage), _) => stage_phase(stage),
            (None, None) => CyclePhase::Idle,
            (None, Some(p)) if p.contact_at_s.is_some() => CyclePhase::Digging,
            (None, Some(_)) => CyclePhase::Approach,
        }
    }

    /// Nothing to do until a new plan arrives: none yet, or the cycle is done.
    pub fn awaits_plan(&self) -> bool {
        match (&self.stage, &self.plan) {
            (_, None) => true,
            (Some(Stage::Done { .. }), Some(p)) => p.finished,
            _ => false,
        }
    }

    /// Time along the plan (s): control steps followed, slowed while the bucket lags.
    pub fn plan_elapsed_s(&self) -> Option<f64> {
        self.plan.as_ref().map(|p| p.elapsed_s)
    }

    /// The counters.
    pub fn stats(&self) -> ControlStats {
        self.stats
    }

    /// The mode.
    pub fn mode(&self) -> ControlMode {
        self.mode
    }

    /// The medium scale estimated for the current cut (`ModulatedAdaptive`, once its
    /// window has passed).
    pub fn adapted_scale(&self) -> Option<f64> {
        self.plan.as_ref().and_then(|p| p.adapted_scale)
    }

    /// The modulator (pattern and scale in use).
    pub fn modulator(&self) -> &Modulator {
        &self.modulator
    }

    /// Replaces the medium scale (e.g. an online estimate); out of range is refused.
    pub fn set_pattern_scale(&mut self, scale: f64) -> Result<(), ControlError> {
        self.modulator
            .set_scale(scale)
            .map_err(|e| ControlError::Plan(e.to_string()))
    }

    /// One control step on one machine-state sample.
    pub fn step(&mut self, state: &MachineState) -> ControlOutput {
        self.stats.steps += 1;
        self.seq += 1;
        let header = Header {
            seq: self.seq,
            stamp_ns: state.header.stamp_ns,
            source: Name::new("controller"),
        };
        if let Err(reason) = self.check(state) {
            self.observer_restart = true;
            return self.hold(state, header, reason, None);
        }
        if self.observer_restart {
            self.observer.reset();
            self.observer_restart = false;
        }
        let input = ObserverInput {
            joint_angle_rad: state.joint_angle_rad,
            joint_rate_rad_s: state.joint_rate_rad_s,
            head_pressure_pa: state.head_pressure_pa,
            rod_pressure_pa: state.rod_pressure_pa,
        };
        let observed = match self.observer.step(&input) {
            Ok(e) => e,
            Err(_) => {
                self.observer_restart = true;
                return self.hold(state, header, "observer refused sample", None);
            }
        };
        let w = observed.tip_wrench;
        let mut estimate = ForceEstimate {
            header,
            valid: true,
            tau_ext_nm: observed.tau_ext_nm.into(),
            tip: TipWrench {
                force_x_n: w[0],
                force_z_n: w[1],
                moment_nm: w[2],
            },
            force_norm_n: observed.force_norm_n,
            near_singular: observed.near_singular,
            pattern_force_n: 0.0,
            pattern_sd_n: 0.0,
            feedback_ratio: 0.0,
        };
        if let Some(out) = self.transfer_step(state, header, estimate) {
            return out;
        }
        let Some(plan) = self.plan.as_mut() else {
            return self.hold(state, header, "no plan", Some(estimate));
        };

        // The pattern's clock starts at ground contact and maps the rest of the plan onto
        // the pattern's normalised duration (a plan that starts at contact maps 1:1).
        let measured = self
            .kinematics
            .forward(&Vector3::from(state.joint_angle_rad));
        let tip = Vector2::new(measured.x_m, measured.z_m);
        self.edge_trace.record(tip);
        if plan.contact_at_s.is_none() && observed.force_norm_n > self.contact_force_n {
            plan.contact_at_s = Some(plan.elapsed_s);
            plan.swept = Some(SweptFill::start_on(
                tip,
                plan.terrain_slope_rad,
                &plan.ground,
            ));
        }
        let tau = plan.dmp.dims[0].tau_s();
        let duration = self.modulator.pattern().duration_s();
        let pattern_time_s = plan
            .contact_at_s
            .map(|t0| (plan.elapsed_s - t0) * duration / (tau - t0).max(1.0));
        let swept_m2 = plan.swept.as_mut().map(|s| s.step(tip));
        let (phase, modulation) = match pattern_time_s {
            None => (CyclePhase::Approach, ModulatorOutput::default()),
            Some(t) if t > duration => (CyclePhase::Finishing, ModulatorOutput::default()),
            Some(t) => {
                if let (Some(fill), Some(area)) = (&self.fill, swept_m2) {
                    let share = fill.reference.share_at(plan.elapsed_s);
                    plan.fill_behind = fill.behind(share, area);
                }
                let out = self.modulator.step(
                    t,
                    observed.force_norm_n,
                    plan.trajectory_slope_rad,
                    plan.terrain_slope_rad,
                );
                (CyclePhase::Digging, out)
            }
        };
        // The adaptive scale: estimated over the window, then fixed for the rest of the cut.
        if self.mode == ControlMode::ModulatedAdaptive
            && plan.adapted_scale.is_none()
            && let Some(t) = pattern_time_s
        {
            if t <= self.adaptive.window_s {
                // The scale is 1 until it is estimated: this step's pattern is the unscaled one.
                plan.scale_sums.0 += observed.force_norm_n;
                plan.scale_sums.1 += modulation.pattern_n;
            } else {
                let [lo, hi] = self.adaptive.scale_range;
                let (force, pattern) = plan.scale_sums;
                let scale = if pattern > 0.0 { force / pattern } else { 1.0 };
                let scale = scale.clamp(lo, hi);
                plan.adapted_scale = Some(scale);
                // In range by the clamp and the config's check of the range.
                let _ = self.modulator.set_scale(scale);
            }
        }
        estimate.pattern_force_n = modulation.pattern_n;
        estimate.pattern_sd_n = modulation.pattern_sd_n;
        estimate.feedback_ratio = modulation.feedback_ratio;
        let c = match self.mode {
            ControlMode::Modulated | ControlMode::ModulatedAdaptive => modulation.coupling,
            ControlMode::Nominal => [0.0; 2],
        };
        // Phase stopping (Ijspeert et al. 2013, §2.3): the plan's clock slows while the
        // bucket lags its reference — a stalled cut waits for the machine instead of the
        // reference running away from it (which would leave the modulator bending a path
        // the bucket is nowhere near).
        // The strike reflex, ahead of the coupling: past the machine's limits the reference
        // retracts along the surface normal at once, whatever the DMP does.
        let reflex = match self.mode {
            ControlMode::Nominal => ReflexOutput::default(),
            ControlMode::Modulated | ControlMode::ModulatedAdaptive => {
                let utilisation = self.machine_limits.utilisation(
                    &self.dynamics,
                    &Vector3::from(state.joint_angle_rad),
                    Vector2::new(measured.x_m, measured.z_m),
                    Vector2::new(w[0], w[1]),
                    &state.head_pressure_pa,
                    &state.rod_pressure_pa,
                );
                self.reflex.step(
                    &ReflexInput {
                        utilisation,
                        force_n: observed.force_norm_n,
                        pattern_n: modulation.pattern_n,
                        pattern_sd_n: modulation.pattern_sd_n,
                    },
                    self.step_s,
                )
            }
        };
        self.stats.strikes = self.reflex.strikes();
        self.stats.reflex_steps = self.reflex.active_steps();
        // The retraction's direction is chosen at its onset: away from what was struck
        // (along the estimated force on the bucket) and off the working surface (along
        // its normal), halfway between — straight up would pull a bucket hooked under a
        // pipe against it and tip the machine (measured: lift ratio 1.3). It is chosen
        // again while the force points steeply down: the retraction has slid the bucket
        // under what it struck.
        let advance = reflex.offset_m - plan.reflex_offset_m;
        if advance > 0.0 {
            let n = Vector2::new(-plan.terrain_slope_rad.sin(), plan.terrain_slope_rad.cos());
            let f = Vector2::new(w[0], w[1]);
            // How steeply the force pushes the bucket into the working surface (90: the
            // shipped "never", no need to ask).
            let hooked = self.reaim_below_deg < 90.0 && {
                let tangent = Vector2::new(n.y, -n.x);
                let below_deg = (-f.dot(&n)).atan2(f.dot(&tangent).abs()).to_degrees();
                below_deg > self.reaim_below_deg
            };
            if !plan.reflex_retracting || hooked {
                let away = if f.norm() > 1.0 { f / f.norm() } else { n };
                let d = n + away;
                plan.reflex_dir = if d.norm() > 1e-6 { d / d.norm() } else { n };
            }
            plan.reflex_vec += plan.reflex_dir * advance;
        } else if advance < 0.0 && plan.reflex_offset_m > 0.0 {
            plan.reflex_vec *= reflex.offset_m / plan.reflex_offset_m;
        }
        plan.reflex_offset_m = reflex.offset_m;
        plan.reflex_retracting = reflex.active;
        // The fill's integral: behind the fill due, the path sinks along the surface
        // normal (ahead, it rises), at a rate × the error; held while the reflex retracts.
        if let Some(fill) = &self.fill
            && phase == CyclePhase::Digging
            && self.mode != ControlMode::Nominal
            && !reflex.active
        {
            let mut rate = -fill.rate_m_s * plan.fill_behind;
            // Once a strike has been retracted from, the machine is at its limits there:
            // the fill no longer deepens the cut (it may still lift it).
            if plan.reflex_offset_m > 0.0 {
                rate = rate.max(0.0);
            }
            plan.fill_offset_m = (plan.fill_offset_m + rate * self.step_s)
                .clamp(-fill.max_offset_m, fill.max_offset_m);
        }
        let up = Vector2::new(-plan.terrain_slope_rad.sin(), plan.terrain_slope_rad.cos());
        let offset = plan.reflex_vec + up * plan.fill_offset_m;
        let normal = [offset.x, offset.y];
        // The lag is to the retracted plan: a retraction is not the bucket falling behind.
        let lag_m = (measured.x_m - plan.states[0].y - normal[0])
            .hypot(measured.z_m - plan.states[1].y - normal[1]);
        let slowdown = 1.0 + self.phase_stop_per_m2 * lag_m * lag_m;
        // The plan waits, the modulation does not: the coupling acts in real time (its
        // velocity term scaled by the slowdown), or a bucket stuck under a force above
        // the pattern would freeze the very path bend that frees it — measured: stalled
        // on the buried pipe for 10 s at fb = 1 before this.
        let c = [c[0] * slowdown, c[1] * slowdown];
        // Step a copy: if the pose is out of reach the plan stays where it was.
        let mut states = plan.states;
        let (mut pose, dt) = if reflex.active {
            // While the reflex retracts the plan waits where it is: going on would drive
            // the bucket further into what it struck.
            ([states[0].y, states[1].y, states[2].y], 0.0)
        } else {
            let dt = self.step_s / slowdown;
            let couplings = [
                Coupling::new(c[0], (c[0] - plan.coupling[0]) / dt),
                Coupling::new(c[1], (c[1] - plan.coupling[1]) / dt),
                Coupling::NONE,
            ];
            (plan.dmp.step(&mut states, dt, couplings), dt)
        };
        pose[0] += normal[0];
        pose[1] += normal[1];
        let tip = exc_model::TipPose {
            x_m: pose[0],
            z_m: pose[1],
            phi_rad: pose[2],
        };
        let theta = match self.kinematics.inverse_ignoring_limits(&tip) {
            Ok(theta) => theta,
            Err(_) => {
                return self.hold(state, header, "plan pose unreachable", Some(estimate));
            }
        };
        let limited = self.limits.clamp(&theta);
        if let Some(plan) = self.plan.as_mut() {
            plan.states = states;
            plan.elapsed_s += dt;
            plan.coupling = c;
        }
        let rate = self
            .last_ref
            .map_or(Vector3::zeros(), |last| (limited - last) / self.step_s);
        // The plan is over: the load goes to the truck, the reference moving on as it was.
        if let Some(plan) = self.plan.as_mut()
            && plan.elapsed_s >= tau
            && !plan.finished
        {
            plan.finished = true;
            self.stage = Some(Stage::Raise(JointMove::leaving_at(
                limited,
                rate,
                self.carry_rad,
                self.transfer.raise_s,
            )));
        }
        if limited != theta {
            self.stats.joint_limited += 1;
        }
        self.last_ref = Some(limited);
        self.hold_at = None;
        let tip_ref = TipPose {
            x_m: pose[0],
            z_m: pose[1],
            phi_rad: pose[2],
        };
        ControlOutput {
            command: following(header, state, limited, rate, tip_ref),
            estimate,
            modulation,
            phase,
            pattern_time_s,
            reflex,
        }
    }

    /// The transfer between cycles, when one is under way (or a new plan's start must be
    /// reached first): this step's output, or `None` when the plan is to be followed.
    fn transfer_step(
        &mut self,
        state: &MachineState,
        header: Header,
        estimate: ForceEstimate,
    ) -> Option<ControlOutput> {
        let dt = self.step_s;
        // A new plan starts where its DMP starts: return there once the pour is over.
        let returning_to = match (&self.stage, &self.plan) {
            (None | Some(Stage::Done { .. }), Some(plan)) if !plan.positioned => Some(
                Vector3::new(plan.states[0].y, plan.states[1].y, plan.states[2].y),
            ),
            _ => None,
        };
        if let Some(start) = returning_to {
            let pose = exc_model::TipPose::new(start[0], start[1], start[2]);
            let Ok(target) = self.kinematics.inverse(&pose) else {
                return Some(self.hold(state, header, "plan start unreachable", Some(estimate)));
            };
            let from = match (&self.stage, self.last_ref) {
                (Some(Stage::Done { at }), _) => *at,
                (_, Some(r)) => r,
                (_, None) => Vector3::from(state.joint_angle_rad),
            };
            if (target - from).amax() <= self.transfer.arrive_tolerance_rad {
                self.stage = None;
                if let Some(plan) = self.plan.as_mut() {
                    plan.positioned = true;
                }
            } else {
                self.stage = Some(Stage::Return {
                    to: JointMove::new(from, target, self.transfer.return_s),
                    waited_s: 0.0,
                });
            }
        }
        let measured = Vector3::from(state.joint_angle_rad);
        let tolerance = self.transfer.arrive_tolerance_rad;
        let arrived = |at: &Vector3<f64>| (measured - at).amax() <= tolerance;
        let (reference, phase) = match self.stage.as_mut()? {
            Stage::Raise(m) => {
                let r = m.step(dt);
                if m.done() {
                    self.stage = Some(Stage::Open(JointMove::new(
                        r,
                        self.dump_rad,
                        self.transfer.open_s,
                    )));
                }
                (r, CyclePhase::Dumping)
            }
            Stage::Open(m) => {
                let r = m.step(dt);
                if m.done() {
                    self.stage = Some(Stage::Pour {
                        at: m.target(),
                        left_s: self.transfer.pour_s,
                        waited_s: 0.0,
                    });
                }
                (r, CyclePhase::Dumping)
            }
            Stage::Pour {
                at,
                left_s,
                waited_s,
            } => {
                // The pour's time runs once the bucket is open (it lags its reference).
                if arrived(at) || *waited_s >= MAX_SETTLE_S {
                    *left_s -= dt;
                } else {
                    *waited_s += dt;
                }
                let at = *at;
                if *left_s <= 0.5 * dt {
                    self.stage = Some(Stage::Done { at });
                }
                (at, CyclePhase::Dumping)
            }
            Stage::Done { at } => (*at, CyclePhase::Done),
            Stage::Return { to, waited_s } => {
                let r = to.step(dt);
                // Ground contact ends the move: the plan starts where the bucket touched,
                // from rest at the reference's pose. A plan whose start lies in the ground
                // (features that put the ground deeper than it is) would otherwise be dug
                // to by a move nothing modulates (measured, learned wrong-terrain: 0.39 m
                // deep at 60 kN before the plan began).
                let contact = estimate.valid && estimate.force_norm_n > self.contact_force_n;
                let tip = contact.then(|| self.kinematics.forward(&r)).filter(|tip| {
                    self.plan
                        .as_ref()
                        .is_some_and(|p| tip.z_m < p.dmp.dims[1].start() + APPROACH_CONTACT_BAND_M)
                });
                if let Some(tip) = tip {
                    self.stage = None;
                    if let Some(plan) = self.plan.as_mut() {
                        plan.positioned = true;
                        for (state, y) in
                            plan.states.iter_mut().zip([tip.x_m, tip.z_m, tip.phi_rad])
                        {
                            state.y = y;
                            state.v = 0.0;
                        }
                    }
                    self.stats.contact_starts += 1;
                } else if to.done() {
                    // The plan starts once the bucket is at its start.
                    if arrived(&r) || *waited_s >= MAX_SETTLE_S {
                        self.stage = None;
                        if let Some(plan) = self.plan.as_mut() {
                            plan.positioned = true;
                        }
                    } else {
                        *waited_s += dt;
                    }
                }
                (r, CyclePhase::Returning)
            }
        };
        Some(self.follow(state, header, estimate, reference, phase))
    }

    /// A command to follow joint `reference` (clamped into the limits), no modulation.
    fn follow(
        &mut self,
        state: &MachineState,
        header: Header,
        estimate: ForceEstimate,
        reference: Vector3<f64>,
        phase: CyclePhase,
    ) -> ControlOutput {
        let limited = self.limits.clamp(&reference);
        let rate = self
            .last_ref
            .map_or(Vector3::zeros(), |last| (limited - last) / self.step_s);
        self.last_ref = Some(limited);
        self.hold_at = None;
        let tip = self.kinematics.forward(&limited);
        let tip_ref = TipPose {
            x_m: tip.x_m,
            z_m: tip.z_m,
            phi_rad: tip.phi_rad,
        };
        ControlOutput {
            command: following(header, state, limited, rate, tip_ref),
            estimate,
            modulation: ModulatorOutput::default(),
            phase,
            pattern_time_s: None,
            reflex: ReflexOutput::default(),
        }
    }

    /// Validity flags, finiteness and plausible ranges; the reason fits a `Name`.
    fn check(&self, state: &MachineState) -> Result<(), &'static str> {
        if !state.valid.joints {
            return Err("joint sensors invalid");
        }
        if !state.valid.pressures {
            return Err("pressure sensors invalid");
        }
        let all = state
            .joint_angle_rad
            .iter()
            .chain(&state.joint_rate_rad_s)
            .chain(&state.head_pressure_pa)
            .chain(&state.rod_pressure_pa);
        if all.clone().any(|v| !v.is_finite()) {
            return Err("state not finite");
        }
        let margin = self.checks.joint_limit_margin_rad;
        for i in 0..3 {
            let a = state.joint_angle_rad[i];
            if a < self.limits.min_rad[i] - margin || a > self.limits.max_rad[i] + margin {
                return Err("joint angle out of range");
            }
            if state.joint_rate_rad_s[i].abs() > self.checks.max_joint_rate_rad_s {
                return Err("joint rate out of range");
            }
        }
        let p_max = self.checks.max_pressure_pa;
        if state
            .head_pressure_pa
            .iter()
            .chain(&state.rod_pressure_pa)
            .any(|p| *p < 0.0 || *p > p_max)
        {
            return Err("pressure out of range");
        }
        Ok(())
    }

    fn hold(
        &mut self,
        state: &MachineState,
        header: Header,
        reason: &str,
        estimate: Option<ForceEstimate>,
    ) -> ControlOutput {
        self.stats.holds += 1;
        // Hold where the last reference was, else where the (finite, in-range) state says
        // the arm is; a state that is neither gives the limits' clamp of zero.
        let measured = Vector3::from(state.joint_angle_rad);
        let at = *self.hold_at.get_or_insert_with(|| match self.last_ref {
            Some(r) => r,
            None if measured.iter().all(|v| v.is_finite()) => self.limits.clamp(&measured),
            None => self.limits.clamp(&Vector3::zeros()),
        });
        let phase = self.phase();
        let tip = self.kinematics.forward(&at);
        ControlOutput {
            command: JointCommand {
                header,
                state_seq: state.header.seq,
                hold: true,
                hold_reason: hold_name(reason),
                joint_angle_ref_rad: at.into(),
                joint_rate_ref_rad_s: [0.0; 3],
                tip_ref: TipPose {
                    x_m: tip.x_m,
                    z_m: tip.z_m,
                    phi_rad: tip.phi_rad,
                },
            },
            estimate: estimate.unwrap_or(ForceEstimate {
                header,
                valid: false,
                ..Default::default()
            }),
            modulation: ModulatorOutput::default(),
            phase,
            pattern_time_s: None,
            reflex: ReflexOutput::default(),
        }
    }
}

/// A command that follows `refs` (rad) at `rate` (rad/s), answering `state`.
fn following(
    header: Header,
    state: &MachineState,
    refs: Vector3<f64>,
    rate: Vector3<f64>,
    tip_ref: TipPose,
) -> JointCommand {
    JointCommand {
        header,
        state_seq: state.header.seq,
        hold: false,
        hold_reason: Name::EMPTY,
        joint_angle_ref_rad: refs.into(),
        joint_rate_ref_rad_s: rate.into(),
        tip_ref,
    }
}

/// The phase a transfer stage reports.
fn stage_phase(stage: &Stage) -> CyclePhase {
    match stage {
        Stage::Raise(_) | Stage::Open(_) | Stage::Pour { .. } => CyclePhase::Dumping,
        Stage::Done { .. } => CyclePhase::Done,
        Stage::Return { .. } => CyclePhase::Returning,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::plan::imitate_plan;
    use exc_messages::Validity;
    use exc_model::ExcavatorModel;
    use exc_modulator::{ForcePattern, PatternSample};

    const CONTROL: &str = include_str!("../../../config/control.toml");

    fn shipped() -> ControlConfig {
        ControlConfig::from_toml_str(CONTROL, "control.toml").unwrap()
    }

    fn params() -> MachineParams {
        MachineParams::embedded_default().unwrap()
    }

    pub(crate) fn controller(mode: ControlMode) -> (Controller, NominalPlan) {
        controller_with(mode, &shipped())
    }

    fn controller_with(mode: ControlMode, config: &ControlConfig) -> (Controller, NominalPlan) {
        let params = MachineParams::embedded_default().unwrap();
        let model = ExcavatorModel::new(&params).unwrap();
        // A flat 50 kN pattern.
        let pattern = ForcePattern::new(
            vec![
                PatternSample {
                    t_s: 0.0,
                    mean_n: 50e3,
                    sd_n: 0.0,
                },
                PatternSample {
                    t_s: 6.5,
                    mean_n: 50e3,
                    sd_n: 0.0,
                },
            ],
            "test",
        )
        .unwrap();
        let dmp = DmpConfig::default();
        let medium = Medium {
            pattern_scale: 1.0,
            bank_density_kg_per_m3: None,
        };
        let c = Controller::new(&params, config, dmp, pattern, medium, mode).unwrap();
        // A horizontal drag 0.3 m below the start posture's tip.
        let start = model.kinematics.forward(&Vector3::new(0.35, -1.4, -0.5));
        let times: Vec<f64> = (0..=6500).map(|k| k as f64 * 1e-3).collect();
        let poses: Vec<[f64; 3]> = times
            .iter()
            .map(|t| [start.x_m - 0.3 * t, start.z_m, start.phi_rad])
            .collect();
        let plan = imitate_plan(&times, &poses, &dmp, 0.0, Header::default(), 1).unwrap();
        (c, plan)
    }

    /// The state of an arm at rest at the start posture, holding itself against gravity
    /// (pressures from the model's holding torque) plus `extra_nm` of external load.
    pub(crate) fn state_at_rest(seq: u64, extra_nm: [f64; 3]) -> MachineState {
        let params = MachineParams::embedded_default().unwrap();
        let model = ExcavatorModel::new(&params).unwrap();
        let theta = Vector3::new(0.35, -1.4, -0.5);
        let tau = model.dynamics.gravity_torque(&theta) - Vector3::from(extra_nm);
        let arms = model.cylinders.moment_arms_m(&theta);
        let (mut head, mut rod) = ([0.5e6; 3], [0.5e6; 3]);
        for (j, joint) in exc_model::Joint::ALL.into_iter().enumerate() {
            let cyl = model.cylinders.cylinder(joint);
            let force = tau[j] / arms[j];
            if force >= 0.0 {
                head[j] = (force + cyl.rod_annulus_area_m2 * rod[j]) / cyl.head_area_m2;
            } else {
                rod[j] = (cyl.head_area_m2 * head[j] - force) / cyl.rod_annulus_area_m2;
            }
        }
        MachineState {
            header: Header {
                seq,
                stamp_ns: seq * 1_000_000,
                ..Default::default()
            },
            joint_angle_rad: theta.into(),
            joint_rate_rad_s: [0.0; 3],
            head_pressure_pa: head,
            rod_pressure_pa: rod,
            valid: Validity::ALL,
            ..Default::default()
        }
    }

    #[test]
    fn a_plan_s_own_pattern_is_followed_when_configured_and_a_malformed_one_refused() {
        let (c, plan) = controller(ControlMode::Modulated);
        let fallback = c.modulator.pattern().clone();
        let params = MachineParams::embedded_default().unwrap();
        let config = ControlConfig::from_toml_str(CONTROL, "control.toml").unwrap();
        let dmp = DmpConfig::default();
        let from_plan = Patterns::FromPlan(fallback.clone());
        let mut c = Controller::new(
            &params,
            &config,
            dmp,
            from_plan,
            Medium {
                pattern_scale: 1.0,
                bank_density_kg_per_m3: None,
            },
            ControlMode::Modulated,
        )
        .unwrap();
        let mut carrying = plan;
        carrying.pattern = exc_messages::PlanPattern {
            step_s: 0.5,
            mean_n: exc_messages::FixedVec::from_slice(&[0.0, 120e3, 120e3]).unwrap(),
            sd_n: exc_messages::FixedVec::from_slice(&[0.0, 15e3, 15e3]).unwrap(),
        };
        c.set_plan(&carrying).unwrap();
        assert_eq!(c.modulator.pattern().at(0.75), (120e3, 15e3));
        // A plan without one: the configured pattern.
        c.set_plan(&plan).unwrap();
        assert_eq!(c.modulator.pattern().at(0.75), fallback.at(0.75));
        // Followed only where configured: the single pattern ignores a carried one.
        let (mut single, _) = controller(ControlMode::Modulated);
        single.set_plan(&carrying).unwrap();
        assert_eq!(single.modulator.pattern().at(0.75), fallback.at(0.75));
        // A malformed one is a malformed plan, whatever is followed.
        let mut bad = carrying;
        bad.pattern.sd_n = exc_messages::FixedVec::from_slice(&[0.0, 1.0]).unwrap();
        let err = single.set_plan(&bad).unwrap_err().to_string();
        assert!(err.contains("3 means and 2 sds"), "{err}");
        bad.pattern.sd_n = carrying.pattern.sd_n;
        bad.pattern.mean_n = exc_messages::FixedVec::from_slice(&[0.0, f64::NAN, 1.0]).unwrap();
        assert!(c.set_plan(&bad).is_err());
        assert_eq!(c.modulator.pattern().at(0.75), fallback.at(0.75), "kept");
    }

    #[test]
    fn a_mode_is_named_and_parsed_back() {
        for mode in ControlMode::ALL {
            assert_eq!(mode.name().parse::<ControlMode>(), Ok(mode));
        }
        let error = "adaptive".parse::<ControlMode>().unwrap_err();
        assert!(error.contains("\"adaptive\"") && error.contains("modulated-adaptive"));
    }

    #[test]
    fn a_cleared_halt_makes_the_controller_start_over_from_where_the_machine_stands() {
        // Issue 13: after `exc reset` the controller followed the plan from wherever its
        // time had run on to during the halt.
        let (mut c, plan) = controller(ControlMode::Nominal);
        c.set_plan(&plan).unwrap();
        for seq in 1..=2000 {
            c.step(&state_at_rest(seq, [0.0; 3]));
        }
        assert!(c.plan_elapsed_s().unwrap() > 1.0);
        assert!(!c.on_supervisor(SupervisorState::Enabled));
        assert!(!c.on_supervisor(SupervisorState::Halted));
        assert_eq!(
            c.plan_cycle(),
            Some(plan.cycle),
            "a halt alone changes nothing"
        );
        assert!(c.on_supervisor(SupervisorState::Starting), "the reset");
        assert!(c.awaits_plan() && c.plan_cycle().is_none());
        // The machine stands 0.1 rad off on the boom: the re-offered plan begins with a
        // return that starts there, not at the old reference.
        let mut moved = state_at_rest(2001, [0.0; 3]);
        moved.joint_angle_rad[0] += 0.1;
        c.set_plan(&plan).unwrap();
        let out = c.step(&moved);
        assert_eq!(c.phase(), CyclePhase::Returning);
        let first = out.command.joint_angle_ref_rad[0];
        assert!((first - moved.joint_angle_rad[0]).abs() < 0.01, "{first}");
        assert!(!c.on_supervisor(SupervisorState::Enabled));
    }

    #[test]
    fn holds_without_a_plan_and_on_bad_state_saying_why() {
        let (mut c, plan) = controller(ControlMode::Nominal);
        let out = c.step(&state_at_rest(1, [0.0; 3]));
        assert!(out.command.hold);
        assert_eq!(out.command.hold_reason.as_str(), "no plan");
        assert!(out.estimate.valid, "the observer runs without a plan");
        c.set_plan(&plan).unwrap();
        assert!(!c.step(&state_at_rest(2, [0.0; 3])).command.hold);

        let mut nan = state_at_rest(3, [0.0; 3]);
        nan.head_pressure_pa[1] = f64::NAN;
        let out = c.step(&nan);
        assert!(out.command.hold && !out.estimate.valid);
        assert_eq!(out.command.hold_reason.as_str(), "state not finite");
        let mut flagged = state_at_rest(4, [0.0; 3]);
        flagged.valid.pressures = false;
        assert_eq!(
            c.step(&flagged).command.hold_reason.as_str(),
            "pressure sensors invalid"
        );
        let mut wild = state_at_rest(5, [0.0; 3]);
        wild.joint_angle_rad[2] = 2.0;
        assert_eq!(
            c.step(&wild).command.hold_reason.as_str(),
            "joint angle out of range"
        );
        let mut fast = state_at_rest(6, [0.0; 3]);
        fast.joint_rate_rad_s[0] = 50.0;
        assert_eq!(
            c.step(&fast).command.hold_reason.as_str(),
            "joint rate out of range"
        );
        // The hold keeps the last reference, not the bad sample's angles.
        let held = c.step(&wild).command.joint_angle_ref_rad;
        assert!((held[2] - (-0.5)).abs() < 0.05, "{held:?}");
        assert_eq!(c.stats().holds, 6);
        // A good sample resumes the plan, with the observer restarted.
        let out = c.step(&state_at_rest(7, [0.0; 3]));
        assert!(!out.command.hold && out.estimate.force_norm_n == 0.0);
    }

    #[test]
    fn a_force_above_the_pattern_bends_the_modulated_path_up_and_not_the_nominal() {
        let mut tips = Vec::new();
        for mode in [ControlMode::Nominal, ControlMode::Modulated] {
            let (mut c, plan) = controller(mode);
            c.set_plan(&plan).unwrap();
            // 600 kN·m on the arm joint: well above the 50 kN pattern + f_margin at the tip.
            let mut last = None;
            for k in 0..800 {
                last = Some(c.step(&state_at_rest(k, [0.0, 6.0e5, 0.0])));
            }
            let out = last.unwrap();
            assert_eq!(out.phase, CyclePhase::Digging, "{mode:?}");
            assert!(
                out.estimate.force_norm_n > 60e3,
                "{}",
                out.estimate.force_norm_n
            );
            assert_eq!(out.modulation.feedback_ratio, 1.0);
            tips.push(out.command.tip_ref.z_m);
        }
        // 0.8 s at fb = 1 lifts the path by a good part of c1/β_y = 0.52 m.
        let lift = tips[1] - tips[0];
        assert!(
            lift > 0.1 && lift < 0.52,
            "modulated − nominal z = {lift} m"
        );
    }

    #[test]
    fn where_the_edge_went_bounds_the_next_plan_s_unseen_ground() {
        use exc_messages::{FixedVec, GroundProfile};
        let (mut c, mut plan) = controller(ControlMode::Nominal);
        let model = ExcavatorModel::new(&params()).unwrap();
        let tip = model.kinematics.forward(&Vector3::new(0.35, -1.4, -0.5));
        // Ground 0.5 m above the resting tip, in 0.25 m cells centred on it; the scan saw
        // every cell but the tip's.
        let cells = 9;
        plan.ground = GroundProfile {
            x0_m: tip.x_m - 1.0,
            step_m: 0.25,
            z_m: FixedVec::from_slice(&vec![tip.z_m + 0.5; cells]).unwrap(),
            observed: FixedVec::from_slice(&(0..cells).map(|k| k != 4).collect::<Vec<_>>())
                .unwrap(),
        };
        c.set_plan(&plan).unwrap();
        let ground = |c: &Controller| c.plan.as_ref().unwrap().ground;
        assert_eq!(ground(&c), plan.ground, "no pass yet: the scan's profile");
        // Following the plan, the edge rests there.
        for seq in 0..50 {
            c.step(&state_at_rest(seq, [0.0; 3]));
        }
        c.set_plan(&plan).unwrap();
        let bounded = ground(&c);
        for (k, (&z, &scanned)) in bounded
            .z_m
            .as_slice()
            .iter()
            .zip(plan.ground.z_m.as_slice())
            .enumerate()
        {
            if k == 4 {
                assert!((z - tip.z_m).abs() < 1e-6, "unseen: down to the edge, {z}");
            } else {
                assert_eq!(z, scanned, "seen cell {k} as scanned");
            }
        }
    }

    #[test]
    fn a_cut_behind_its_fill_sinks_unless_it_struck_and_one_without_a_medium_does_not() {
        // The bucket stands still in contact: it sweeps nothing while the plan's fill
        // comes due, evenly over its 6.5 s (the test plan's drag runs level with its
        // start). The fill's integral sinks the path at rate × (target × t / 6.5) over the
        // lead floor 0.7 (the plan's share swept is below it) — about 4.7 cm over 0.8 s at
        // 0.5 m/s and 135 % — on top of what the force does, the same with and without.
        // With 600 kN·m on the arm the reflex fires: then it does not.
        let sink = |arm_nm: f64| {
            let mut tips = Vec::new();
            let mut strikes = 0;
            for density in [None, Some(2000.0)] {
                let (mut c, plan) = controller(ControlMode::Modulated);
                if let Some(rho) = density {
                    c.fill = fill_follow(&shipped().modulation.fill, &params(), rho).unwrap();
                }
                c.set_plan(&plan).unwrap();
                let mut last = None;
                for k in 0..800 {
                    last = Some(c.step(&state_at_rest(k, [0.0, arm_nm, 0.0])));
                }
                let out = last.unwrap();
                assert_eq!(out.phase, CyclePhase::Digging);
                assert_eq!(
                    c.swept_fill_ratio().map(|f| f < 1e-9),
                    density.map(|_| true)
                );
                strikes = c.stats().strikes;
                tips.push(out.command.tip_ref.z_m);
            }
            (tips[1] - tips[0], strikes)
        };
        let (z, strikes) = sink(3.0e5);
        assert_eq!(strikes, 0);
        assert!((-0.06..-0.03).contains(&z), "with − without fill z = {z} m");
        let (z, strikes) = sink(6.0e5);
        assert!(strikes > 0);
        assert!(
            z.abs() < 1e-3,
            "after a strike: with − without fill z = {z} m"
        );
        let fill = &shipped().modulation.fill;
        assert!(fill_follow(fill, &params(), f64::NAN).is_err());
        assert!(fill_follow(fill, &params(), 50.0).is_err());
    }

    #[test]
    fn a_retraction_that_slides_under_what_it_struck_turns_off_the_normal() {
        // 0.4 s pushed straight back (a strike: the reflex retracts up and away), then
        // 0.4 s pushed steeply down, as under a pipe: the retraction turns sideways
        // instead of driving the bucket up into it. `reaim_below_deg = 90` keeps the
        // onset's direction.
        let model = ExcavatorModel::new(&params()).unwrap();
        let theta = Vector3::new(0.35, -1.4, -0.5);
        let torque = |fx: f64, fz: f64| -> [f64; 3] {
            model
                .kinematics
                .tip_wrench_to_joint_torque(&theta, &Vector3::new(fx, fz, 0.0))
                .into()
        };
        let run = |reaim_below_deg: f64| {
            let mut config = shipped();
            config.reflex.reaim_below_deg = reaim_below_deg;
            let (mut c, plan) = controller_with(ControlMode::Modulated, &config);
            c.set_plan(&plan).unwrap();
            let mut tips = Vec::new();
            for k in 0..800 {
                let load = if k < 400 {
                    torque(250e3, 0.0)
                } else {
                    torque(40e3, -150e3)
                };
                let out = c.step(&state_at_rest(k, load));
                if k == 399 || k == 799 {
                    assert!(out.reflex.active, "retracting at step {k}: {out:?}");
                    tips.push(out.command.tip_ref);
                }
            }
            (tips[0], tips[1])
        };
        let (kept_onset, kept_end) = run(90.0);
        let (turned_onset, turned_end) = run(45.0);
        assert_eq!(
            kept_onset, turned_onset,
            "the same until the force turns down"
        );
        let rise = |a: &TipPose, b: &TipPose| b.z_m - a.z_m;
        let kept = rise(&kept_onset, &kept_end);
        let turned = rise(&turned_onset, &turned_end);
        assert!(
            kept - turned > 0.05,
            "rise under the pipe: onset's direction {kept} m, turned {turned} m"
        );
    }

    #[test]
    fn the_fill_error_is_projected_to_the_cut_s_end_and_a_small_excess_lifts_nothing() {
        let fill = fill_follow(&shipped().modulation.fill, &params(), 2000.0)
            .unwrap()
            .unwrap();
        let (target, floor, dead) = (
            fill.target_ratio,
            fill.lead_share_floor,
            fill.rise_deadband_ratio,
        );
        assert!(dead > 0.0 && floor < 1.0, "the shipped fill has both");
        let area = |ratio: f64| ratio / fill.ratio_per_m2;
        // 80 % of the sweep made, 30 % of the target swept: the shortfall projected.
        let e = fill.behind(0.8, area(0.3 * target));
        assert!((e - 0.5 * target / 0.8).abs() < 1e-9, "{e}");
        // Early in the sweep the projection is over the floor, not the tiny share.
        let e = fill.behind(0.1, area(0.0));
        assert!((e - 0.1 * target / floor).abs() < 1e-9, "{e}");
        // Ahead by less than the deadband: nothing; beyond it, only the excess.
        assert_eq!(fill.behind(1.0, area(target + 0.9 * dead)), 0.0);
        let e = fill.behind(1.0, area(target + dead + 0.2));
        assert!((e + 0.2).abs() < 1e-9, "{e}");
        // Behind, the deadband does not apply.
        let e = fill.behind(1.0, area(target - 0.01));
        assert!((e - 0.01).abs() < 1e-9, "{e}");
    }

    #[test]
    fn the_plan_waits_for_a_bucket_that_lags_it() {
        // The arm stays at the start posture while the plan drags away from it: with phase
        // stopping the plan's clock slows as the lag grows.
        let (mut c, plan) = controller(ControlMode::Nominal);
        c.set_plan(&plan).unwrap();
        for k in 0..3000 {
            c.step(&state_at_rest(k, [0.0; 3]));
        }
        let elapsed = c.plan_elapsed_s().unwrap();
        // Free running would be 3.0 s; at 0.3 m/s the lag passes 0.2 m (half speed) early.
        assert!(
            elapsed > 0.5 && elapsed < 2.0,
            "plan clock {elapsed} s after 3 s"
        );
    }

    #[test]
    fn after_the_plan_the_load_goes_to_the_truck_and_the_next_plan_starts_at_its_start() {
        let mut config = ControlConfig::from_toml_str(CONTROL, "control.toml").unwrap();
        // This synthetic arm's pressures do not follow its motion: its estimate is no
        // ground contact, which would end the return early.
        config.modulation.contact_force_n = 1e12;
        let (mut c, plan) = controller_with(ControlMode::Nominal, &config);
        let params = MachineParams::embedded_default().unwrap();
        let model = ExcavatorModel::new(&params).unwrap();
        let dump = model
            .kinematics
            .inverse(&config.transfer.dump_tip.pose())
            .unwrap();
        c.set_plan(&plan).unwrap();
        // An arm that follows its references exactly.
        let mut state = state_at_rest(0, [0.0; 3]);
        let mut run = |c: &mut Controller, until: CyclePhase, k: &mut u64| {
            let mut changes: Vec<(CyclePhase, u64)> = Vec::new();
            loop {
                assert!(*k < 40_000, "never reached {until:?}: {changes:?}");
                state.header.seq = *k;
                state.header.stamp_ns = *k * 1_000_000;
                let out = c.step(&state);
                assert!(!out.command.hold, "{}", out.command.hold_reason.as_str());
                state.joint_angle_rad = out.command.joint_angle_ref_rad;
                if changes.last().is_none_or(|(p, _)| *p != out.phase) {
                    changes.push((out.phase, *k));
                }
                *k += 1;
                if out.phase == until {
                    return (changes, out);
                }
            }
        };
        let mut k = 0;
        let (changes, done) = run(&mut c, CyclePhase::Done, &mut k);
        let at = |phase| changes.iter().find(|(p, _)| *p == phase).map(|(_, k)| *k);
        // The plan runs its 6.5 s, then raise, open and pour (the arm is there at once).
        let dumping = at(CyclePhase::Dumping).unwrap();
        assert!((6500..6600).contains(&dumping), "{changes:?}");
        let t = config.transfer;
        let transfer_steps = ((t.raise_s + t.open_s + t.pour_s) * 1000.0).round() as u64;
        assert_eq!(
            at(CyclePhase::Done).unwrap() - dumping,
            transfer_steps,
            "{changes:?}"
        );
        let held = Vector3::from(done.command.joint_angle_ref_rad);
        assert!((held - dump).amax() < 1e-12, "{held} vs {dump}");
        // Done is held until the next plan, here 0.5 m deeper.
        let (changes, out) = run(&mut c, CyclePhase::Done, &mut k);
        assert_eq!(changes, vec![(CyclePhase::Done, k - 1)]);
        assert_eq!(Vector3::from(out.command.joint_angle_ref_rad), held);
        let mut next = plan;
        next.cycle = 2;
        next.dims[1].start -= 0.5;
        next.dims[1].goal -= 0.5;
        c.set_plan(&next).unwrap();
        let (changes, out) = run(&mut c, CyclePhase::Approach, &mut k);
        assert_eq!(changes[0].0, CyclePhase::Returning);
        let return_steps = (t.return_s * 1000.0).round() as u64;
        assert_eq!(changes[1].1 - changes[0].1, return_steps, "{changes:?}");
        // The plan begins where its DMP starts.
        let start = model
            .kinematics
            .forward(&Vector3::from(out.command.joint_angle_ref_rad));
        assert!((start.x_m - next.dims[0].start).abs() < 0.01, "{start:?}");
        assert!((start.z_m - next.dims[1].start).abs() < 0.01, "{start:?}");
        assert_eq!(c.plan_cycle(), Some(2));
    }

    #[test]
    fn a_refused_plan_during_the_transfer_leaves_it_to_finish() {
        let (mut c, plan) = controller(ControlMode::Nominal);
        c.set_plan(&plan).unwrap();
        let mut state = state_at_rest(0, [0.0; 3]);
        let mut k = 0u64;
        let mut step = |c: &mut Controller| {
            state.header.seq = k;
            state.header.stamp_ns = k * 1_000_000;
            let out = c.step(&state);
            state.joint_angle_rad = out.command.joint_angle_ref_rad;
            k += 1;
            out
        };
        while step(&mut c).phase != CyclePhase::Dumping {}
        let mut bad = plan;
        bad.cycle = 2;
        bad.valid = false;
        bad.invalid_reason = Name::new("no features");
        assert!(c.set_plan(&bad).is_err());
        assert!(!c.awaits_plan(), "still pouring");
        let mut out = step(&mut c);
        for _ in 0..20_000 {
            if out.phase == CyclePhase::Done {
                break;
            }
            assert!(!out.command.hold, "{}", out.command.hold_reason.as_str());
            out = step(&mut c);
        }
        assert_eq!(out.phase, CyclePhase::Done);
        assert!(c.awaits_plan());
        assert_eq!(c.plan_cycle(), Some(plan.cycle));
    }
}
