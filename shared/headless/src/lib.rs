//! One digging cycle in one process (`exc sim`, and later `exc experiments`): the
//! simulator, the sensor decoder, the controller and the supervisor's force-overload
//! check, exchanging exactly what the process set exchanges over iceoryx2 — sensor CAN
//! frames → `MachineState` → controller → joint references → actuator CAN frames — but
//! called in turn, one millisecond of machine time per step, as fast as the CPU goes.
//!
//! The controller never sees the plant's truth: it gets the decoded sensor frames. The
//! truth is used for the metrics only (DESIGN §9): payload when the tip is 0.5 m above
//! the ground after digging, overloads, depth, and the observer's error against the whole
//! external load on the bucket.
//!
//! The nominal plan is the scenario's taught path ([`CycleSetup::load`], `exc sim`) or the
//! learned planner's, made from the terrain features of the simulator's first LiDAR scan
//! ([`CycleSetup::load_learned`], `exc experiments`): the controller first moves the
//! bucket from the start posture to the plan's start, as in `exc run`.
//!
//! What it is not: no bus, no clocks, no processes (that is `exc run`).

pub mod campaign;
pub mod limits;

use std::path::{Path, PathBuf};

use exc_can::{StateDecoder, StateDecoderConfig};
use exc_control::{ControlConfig, ControlMode, ControlOutput, Controller, PatternKind, plan};
use exc_dmp::DmpConfig;
use exc_learn::planner::{FeatureBias, LearnedPlanner};
use exc_messages::{
    CanFrameBatch, CyclePhase, Header, MachineState, Name, NominalPlan, SupervisorStatus,
    TerrainFeatures,
};
use exc_modulator::{ForcePattern, Patterns};
use exc_plant::open_loop::{CommandEncoder, CycleMeter, CycleReport, Replay, STEP_S};
use exc_plant::simulator::{SimConfig, SimOutput, Simulator};
use exc_plant::trajectory::Trajectory;
use exc_supervisor::{ForceOverload, Verdict, parse_mode, reason_name};
use exc_terrain::FeatureConfig;

/// How the cycle is driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The taught path replayed through IK; the controller runs alongside (its estimate
    /// and pattern are reported) but does not command.
    OpenLoop,
    /// The controller follows the nominal plan without force feedback.
    Nominal,
    /// The controller bends the plan by the force pattern.
    Modulated,
    /// As `Modulated`, the pattern's medium scale estimated online during the cut.
    ModulatedAdaptive,
}

impl Mode {
    /// Every mode.
    pub const ALL: [Mode; 4] = [
        Mode::OpenLoop,
        Mode::Nominal,
        Mode::Modulated,
        Mode::ModulatedAdaptive,
    ];

    /// `open-loop`, or the controller's mode's name (`nominal`, `modulated`,
    /// `modulated-adaptive`).
    pub fn name(self) -> &'static str {
        self.control_mode().map_or("open-loop", ControlMode::name)
    }

    /// The controller's mode of a closed-loop cycle (the one enum the controller has).
    pub fn control_mode(self) -> Option<ControlMode> {
        match self {
            Mode::OpenLoop => None,
            Mode::Nominal => Some(ControlMode::Nominal),
            Mode::Modulated => Some(ControlMode::Modulated),
            Mode::ModulatedAdaptive => Some(ControlMode::ModulatedAdaptive),
        }
    }
}

impl std::str::FromStr for Mode {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == text)
            .ok_or_else(|| {
                format!(
                    "mode {text:?}: expected open-loop, nominal, modulated or modulated-adaptive"
                )
            })
    }
}

/// A cycle that cannot be set up or run.
#[derive(Debug, thiserror::Error)]
pub enum HeadlessError {
    /// A configuration file or value.
    #[error("{0}")]
    Config(String),
    /// The plant failed (a divergence).
    #[error("plant: {0}")]
    Plant(#[from] exc_plant::PlantError),
    /// The learned planner made no plan (the reason is the planner's).
    #[error("no plan: {0}")]
    NoPlan(String),
}

fn config_error(e: impl std::fmt::Display) -> HeadlessError {
    HeadlessError::Config(e.to_string())
}

/// Closed-loop cycles run at most this long past the plan's τ before they are ended.
pub const OVERTIME_S: f64 = 6.0;

/// Everything a cycle is built from, read from the configuration directory.
#[derive(Debug, Clone)]
pub struct CycleSetup {
    /// The simulator (machine, scenario with its `--set`s, soil, DBC, start posture).
    pub sim: SimConfig,
    /// `config/control.toml`.
    pub control: ControlConfig,
    /// `config/dmp.toml`.
    pub dmp: DmpConfig,
    /// The expert force pattern(s) the controller follows.
    pub pattern: Patterns,
    /// The taught path of the scenario, with the scenario's depth offset applied.
    pub trajectory: Trajectory,
    /// Where the pattern was read from.
    pub pattern_path: PathBuf,
    /// The learned planner, when the plan is its and not the taught path's.
    pub learned: Option<LearnedSource>,
    /// The estimated tip force that halts (N): the supervisor's own,
    /// `config/supervisor.toml` `force_limit_n`, as in the process set.
    pub force_limit_n: f64,
}

/// The learned planner of a cycle and the feature extraction it is fed by.
#[derive(Debug, Clone)]
pub struct LearnedSource {
    /// The planner, with the scenario's feature bias.
    pub planner: LearnedPlanner,
    /// `config/lidar-features.toml`.
    pub features: FeatureConfig,
}

impl CycleSetup {
    /// Reads the scenario (with `sets`), the machine, soil, DBC, controller, DMP and
    /// pattern files under `config_dir`; every error names its file and key.
    pub fn load(config_dir: &Path, scenario: &str, sets: &[String]) -> Result<Self, HeadlessError> {
        let sim = SimConfig::load(config_dir, scenario, sets).map_err(config_error)?;
        let control =
            ControlConfig::load(&config_dir.join("control.toml")).map_err(config_error)?;
        let dmp = DmpConfig::load(&config_dir.join("dmp.toml")).map_err(config_error)?;
        // The taught paths follow the taught cycle's pattern (see control.toml).
        let pattern_path = config_dir.join(&control.modulation.taught_pattern);
        let pattern = Patterns::Single(ForcePattern::load(&pattern_path).map_err(config_error)?);
        let file = &sim.scenario.trajectory.file;
        let path = if file.contains('/') {
            PathBuf::from(file)
        } else {
            config_dir.join("trajectories").join(file)
        };
        let trajectory = Trajectory::load(&path)
            .map_err(config_error)?
            .shifted(0.0, sim.scenario.trajectory.depth_offset_m);
        // Checked here so that a bad mode fails at start, not at the first crossing.
        parse_mode(&sim.scenario.supervisor.mode)
            .map_err(|e| HeadlessError::Config(format!("supervisor.mode: {e}")))?;
        control
            .pattern_scale(&sim.scenario.soil.preset, PatternKind::Taught)
            .map_err(config_error)?;
        let force_limit_n =
            exc_supervisor::SupervisorConfig::load(&config_dir.join("supervisor.toml"))
                .map_err(config_error)?
                .force_limit_n;
        Ok(Self {
            sim,
            control,
            dmp,
            pattern,
            trajectory,
            pattern_path,
            learned: None,
            force_limit_n,
        })
    }

    /// As [`CycleSetup::load`], but the plan is the learned planner's (`model`: a card
    /// written by `exc train`) and the controller follows the experts' pattern
    /// (`modulation.pattern`), as the process set does.
    pub fn load_learned(
        config_dir: &Path,
        scenario: &str,
        sets: &[String],
        model: &Path,
    ) -> Result<Self, HeadlessError> {
        let mut setup = Self::load(config_dir, scenario, sets)?;
        let m = &setup.control.modulation;
        setup.pattern_path = config_dir.join(match m.pattern_source {
            exc_control::PatternSource::Terrain => &m.pattern_set,
            exc_control::PatternSource::Single | exc_control::PatternSource::Plan => &m.pattern,
        });
        setup.pattern = setup
            .control
            .learned_patterns(config_dir)
            .map_err(config_error)?;
        setup
            .control
            .pattern_scale(&setup.sim.scenario.soil.preset, PatternKind::Experts)
            .map_err(config_error)?;
        let policy = exc_policy::Policy::load(model).map_err(config_error)?;
        policy
            .check_dmp(setup.dmp.tau_s, setup.dmp.basis, setup.dmp.gains.alpha_s)
            .map_err(|e| HeadlessError::Config(format!("{}: {e}", model.display())))?;
        let features = FeatureConfig::load(&config_dir.join("lidar-features.toml"))
            .map_err(HeadlessError::Config)?;
        let bias = &setup.sim.scenario.planner.features_bias;
        let bias = FeatureBias {
            ground_m: bias.max_depth_m,
            slope_rad: bias.slope_deg.to_radians(),
        };
        setup.learned = Some(LearnedSource {
            planner: LearnedPlanner::new(policy, setup.dmp, bias, f64::INFINITY),
            features,
        });
        Ok(setup)
    }

    /// Which pattern the controller follows: the experts' with the learned planner, the
    /// taught cycle's on the taught path.
    pub fn pattern_kind(&self) -> PatternKind {
        match self.learned {
            Some(_) => PatternKind::Experts,
            None => PatternKind::Taught,
        }
    }

    /// The nominal plan for now: the scenario's taught path imitated as DMPs, told the
    /// terrain's slope as the scenario (plus its feature bias) gives it — the stand-in for
    /// the LiDAR features until the learned planner exists.
    pub fn nominal_plan(&self) -> Result<NominalPlan, HeadlessError> {
        let steps = (self.trajectory.duration_s() / STEP_S).round() as usize;
        let times: Vec<f64> = (0..=steps).map(|k| k as f64 * STEP_S).collect();
        let poses: Vec<[f64; 3]> = times
            .iter()
            .map(|t| {
                let p = self.trajectory.at(*t);
                [p.x_m, p.z_m, p.phi_rad]
            })
            .collect();
        let scenario = &self.sim.scenario;
        let slope =
            (scenario.terrain.slope_deg + scenario.planner.features_bias.slope_deg).to_radians();
        let header = Header {
            source: Name::new("planner"),
            ..Default::default()
        };
        plan::imitate_plan(&times, &poses, &self.dmp, slope, header, 0).map_err(config_error)
    }

    /// Writes [`CycleSetup::nominal_plan`] to `path` as the JSON the planner process
    /// serves with `--taught-plan` (the process does not link the simulator, so the
    /// scenario's taught path reaches it as a plan file).
    pub fn write_taught_plan(&self, path: &Path) -> Result<(), HeadlessError> {
        let json = serde_json::to_string(&self.nominal_plan()?).map_err(config_error)?;
        std::fs::write(path, json)
            .map_err(|e| HeadlessError::Config(format!("cannot write {}: {e}", path.display())))
    }

    /// The planner process's flags for the scenario's feature bias (experiments).
    pub fn planner_bias_args(&self) -> [String; 4] {
        let bias = &self.sim.scenario.planner.features_bias;
        [
            "--bias-ground-m".into(),
            bias.max_depth_m.to_string(),
            "--bias-slope-deg".into(),
            bias.slope_deg.to_string(),
        ]
    }
}

/// One step as a recorder would log it.
pub struct StepView<'a> {
    /// What the simulator produced (sensor frames, truth, LiDAR scan).
    pub sim: &'a SimOutput,
    /// The decoded state the controller saw.
    pub state: &'a MachineState,
    /// What the controller made of it.
    pub control: &'a ControlOutput,
    /// The actuator frames sent to the machine after it.
    pub commands: &'a CanFrameBatch,
    /// The supervisor's status after it.
    pub supervisor: &'a SupervisorStatus,
}

/// A cycle's results: the plant's metrics and the controller's.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CycleResult {
    /// Metrics measured on the plant (DESIGN §9).
    #[serde(flatten)]
    pub report: CycleReport,
    /// The supervisor halted (enforce) or would have (monitor).
    pub halted: bool,
    /// Why, as in the JSON (`force_overload`), if it did.
    pub halt_reason: Option<&'static str>,
    /// RMS of the estimated force minus the scaled expert pattern over the digging phase
    /// (the valid estimates whose pattern force is above zero).
    pub force_rmse_n: Option<f64>,
    /// The controller's own estimate of the fill it swept (× rated load), at the weighing.
    pub swept_fill_ratio: Option<f64>,
    /// Mean of the same difference (signed): below zero the cut pushed less than the
    /// pattern on average.
    pub force_bias_n: Option<f64>,
    /// RMS of the pattern's own spread (its sd, scaled as the pattern) over the same
    /// samples: what `force_rmse_n` is judged against.
    pub pattern_sd_rms_n: Option<f64>,
    /// The same error split by where the machine was: near its limits or clear of them.
    #[serde(flatten)]
    pub limits: limits::LimitShares,
    /// RMS of the estimated minus the true external tip force (vector) over the cycle.
    pub observer_rmse_n: f64,
    /// Largest true external load on the bucket (contact plus carried soil).
    pub peak_external_force_n: f64,
    /// Largest estimated tip force.
    pub peak_estimate_n: f64,
    /// Controller steps that held.
    pub hold_steps: u64,
    /// Steps whose reference was clamped into the joint limits.
    pub joint_limited_steps: u64,
    /// Plans started where the approach touched the ground, before the plan's own start.
    pub contact_starts: u64,
    /// Strikes the controller's reflex retracted from.
    pub strikes: u64,
    /// Times the estimate crossed the force limit.
    pub would_halt_count: u32,
    /// The most soil the bucket holds in this cycle's soil over its rated load (the fill
    /// ratio no cut can exceed).
    pub capacity_fill_ratio: f64,
    /// The pattern's medium scale the cut ended with (the preset's, or the online
    /// estimate in `modulated-adaptive`).
    pub pattern_scale: f64,
    /// The terrain features the learned planner planned from (as it was told them).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub features: Option<TerrainFeatures>,
}

/// Runs one cycle of `mode` (with LiDAR scans in the step views when `with_lidar`);
/// `observe` sees every step.
pub fn run_cycle(
    setup: &CycleSetup,
    mode: Mode,
    with_lidar: bool,
    mut observe: impl FnMut(&StepView<'_>),
) -> Result<CycleResult, HeadlessError> {
    let scenario = &setup.sim.scenario;
    // Open loop: the controller runs alongside, unmodulated, and does not command.
    let control_mode = mode.control_mode().unwrap_or(ControlMode::Nominal);
    let medium = setup
        .control
        .medium(&scenario.soil.preset, setup.pattern_kind())
        .map_err(config_error)?;
    // Open loop replays the taught path whatever the controller says: its plan's clock
    // must run at real time, not wait for a bucket it does not command.
    let mut control = setup.control.clone();
    if mode == Mode::OpenLoop {
        control.tracking.phase_stop_per_m2 = 0.0;
    }
    let mut controller = Controller::new(
        &setup.sim.machine,
        &control,
        setup.dmp,
        setup.pattern.clone(),
        medium,
        control_mode,
    )
    .map_err(config_error)?;
    let supervisor_mode = parse_mode(&scenario.supervisor.mode)
        .map_err(|e| HeadlessError::Config(format!("supervisor.mode: {e}")))?;
    let mut supervisor =
        ForceOverload::new(supervisor_mode, setup.force_limit_n).map_err(config_error)?;
    let dbc = setup.sim.dbc.clone();
    let encoder = CommandEncoder::new(&dbc)?;
    let mut decoder =
        StateDecoder::new(&dbc, StateDecoderConfig::default()).map_err(config_error)?;
    let replay = Replay::new(&setup.sim.machine, &setup.trajectory)?;
    let rated_load_kg = setup.sim.machine.bucket.rated_load_kg;

    let mut sim = Simulator::new(setup.sim.clone())?;
    let (plan, features) = match &setup.learned {
        None => (setup.nominal_plan()?, None),
        Some(learned) => {
            let (plan, features) = learned_plan(&sim, learned)?;
            (plan, Some(features))
        }
    };
    controller.set_plan(&plan).map_err(config_error)?;
    sim.set_lidar(with_lidar);
    let mut meter = CycleMeter::new(&sim);

    // A learned plan starts elsewhere: the move there comes first.
    let positioning_s = match &setup.learned {
        None => 0.0,
        Some(_) => setup.control.transfer.return_s + 1.0,
    };
    let max_steps = match mode {
        Mode::OpenLoop => replay.steps(),
        _ => ((positioning_s + setup.dmp.tau_s + OVERTIME_S) / STEP_S).round() as usize,
    };
    let mut result_force_sq = (0.0, 0usize);
    let mut result_force_sum = 0.0;
    let mut pattern_sd_sq = 0.0;
    let mut limit_split = limits::LimitSplit::default();
    let mut observer_sq = (0.0, 0usize);
    let (mut peak_external, mut peak_estimate) = (0.0f64, 0.0f64);
    let mut commands = CanFrameBatch::default();
    for k in 0..max_steps {
        let output = sim.output();
        let stamp_ns = sim.stamp_ns();
        let state = decoder.decode(&output.frames, stamp_ns, k as u64);
        let control = controller.step(&state);
        if matches!(
            control.phase,
            CyclePhase::Approach | CyclePhase::Digging | CyclePhase::Finishing
        ) {
            meter.dig_starts(&sim);
        }
        let verdict = supervisor.check(&control.estimate);

        let truth = &output.truth;
        let (ex, ez) = (truth.external.force_x_n, truth.external.force_z_n);
        peak_external = peak_external.max(ex.hypot(ez));
        if control.estimate.valid {
            peak_estimate = peak_estimate.max(control.estimate.force_norm_n);
            let e = control.estimate.tip;
            observer_sq.0 += (e.force_x_n - ex).powi(2) + (e.force_z_n - ez).powi(2);
            observer_sq.1 += 1;
        }
        // Where the pattern is defined, as anything reading the force-estimate channel
        // sees it (`exc run`, log analysis).
        if control.estimate.valid && control.estimate.pattern_force_n > 0.0 {
            let err = control.estimate.force_norm_n - control.estimate.pattern_force_n;
            result_force_sq.0 += err * err;
            result_force_sum += err;
            result_force_sq.1 += 1;
            pattern_sd_sq += control.estimate.pattern_sd_n.powi(2);
            let utilisation = truth
                .lift_ratio
                .max(truth.drag_ratio)
                .max(truth.stall_ratio);
            limit_split.push(err, control.estimate.pattern_sd_n, utilisation);
        }

        commands.frames.clear();
        commands.header = Header {
            seq: k as u64,
            stamp_ns,
            source: Name::new("headless"),
        };
        let frame = match mode {
            Mode::OpenLoop => encoder.follow(&replay.target(k).0, k)?,
            _ if verdict == Verdict::Halt || control.command.hold => encoder.frame(
                &nalgebra::Vector3::from(control.command.joint_angle_ref_rad),
                exc_can::excavator::ENABLE_STOP,
                k,
            )?,
            _ => encoder.follow(
                &nalgebra::Vector3::from(control.command.joint_angle_ref_rad),
                k,
            )?,
        };
        commands
            .frames
            .push(frame)
            .map_err(|e| HeadlessError::Config(format!("command batch: {e}")))?;
        // The view borrows this step's output; the commands reach the machine after it.
        observe(&StepView {
            sim: output,
            state: &state,
            control: &control,
            commands: &commands,
            supervisor: supervisor.status(),
        });
        sim.apply_commands(&commands);
        sim.step()?;

        // The cycle ends at the weighing: 0.5 m above the ground after digging, reached at
        // the latest while the load is raised for the truck after the plan's end.
        let weighed = meter.after_step(&sim);
        if weighed && mode != Mode::OpenLoop {
            break;
        }
        if verdict == Verdict::Halt && sim.plant().truth().theta_dot.norm() < 1e-3 {
            break;
        }
    }
    let report = meter.finish(&sim, rated_load_kg);
    let pattern_scale = controller
        .adapted_scale()
        .unwrap_or(controller.modulator().scale());
    let rms = |(sum, n): (f64, usize)| (n > 0).then(|| (sum / n as f64).sqrt());
    let stats = controller.stats();
    Ok(CycleResult {
        report,
        halted: supervisor.halt_reason().is_some(),
        halt_reason: supervisor.halt_reason().map(reason_name),
        force_rmse_n: rms(result_force_sq),
        swept_fill_ratio: controller.swept_fill_ratio(),
        force_bias_n: (result_force_sq.1 > 0).then(|| result_force_sum / result_force_sq.1 as f64),
        pattern_sd_rms_n: rms((pattern_sd_sq, result_force_sq.1)),
        limits: limit_split.finish(STEP_S),
        observer_rmse_n: rms(observer_sq).unwrap_or(0.0),
        peak_external_force_n: peak_external,
        peak_estimate_n: peak_estimate,
        hold_steps: stats.holds,
        joint_limited_steps: stats.joint_limited,
        contact_starts: stats.contact_starts,
        strikes: stats.strikes,
        would_halt_count: supervisor.status().would_halt_count,
        capacity_fill_ratio: exc_plant::world::bucket_capacity_kg(
            &setup.sim.machine,
            &setup.sim.soil,
        ) / rated_load_kg,
        pattern_scale,
        features,
    })
}

/// The learned planner's plan from the simulator's current LiDAR scan.
fn learned_plan(
    sim: &Simulator,
    learned: &LearnedSource,
) -> Result<(NominalPlan, TerrainFeatures), HeadlessError> {
    let Some((header, points)) = &sim.output().cloud else {
        return Err(HeadlessError::NoPlan("no LiDAR scan at the start".into()));
    };
    let features = exc_terrain::extract(points, header.header.seq, &learned.features);
    let mut planner = learned.planner.clone();
    planner.observe(&features);
    let plan = planner.plan(0, &NominalPlan::default());
    if !plan.valid {
        return Err(HeadlessError::NoPlan(
            plan.invalid_reason.as_str().to_string(),
        ));
    }
    Ok((plan, planner.latest().copied().unwrap_or(features)))
}
