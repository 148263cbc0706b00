//! One digging cycle headless: a scenario's terrain and soil, the machine at the taught
//! path's start, the path replayed through inverse kinematics as actuator CAN frames into
//! the simulator (exactly what a lockstep process set exchanges), and the cycle's metrics
//! (DESIGN §9) measured on the plant's truth.

use exc_can::excavator;
use exc_can::{ActuatorCodec, Dbc, FrameEncoder};
use exc_messages::{CanFrame, CanFrameBatch};
use exc_model::MachineParams;
use nalgebra::{Point2, Vector3};

use crate::PlantError;
use crate::scenario::Scenario;
use crate::simulator::{SimConfig, SimOutput, Simulator};
use crate::terrain::{Obstacle, Roughness, Terrain, TerrainGrid};
use crate::trajectory::Trajectory;

/// Machine time step (DESIGN §8: ≥ 1 kHz).
pub const STEP_S: f64 = 1e-3;
pub use crate::weighing::WEIGH_HEIGHT_M;
use crate::weighing::Weighing;

/// The metrics of one cycle, named as everywhere else (DESIGN §9, §14).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct CycleReport {
    /// Soil in the bucket when weighed, tonnes.
    pub payload_t: f64,
    /// Payload over the bucket's rated (100 %) load.
    pub fill_ratio: f64,
    /// The dig's own time: from the plan's start (the end of the move to it) to the
    /// weighing point, as the thesis's 6.5 s cycle is counted.
    pub cycle_s: f64,
    /// The move from where the arm was to the plan's start, before `cycle_s` (0 when the
    /// cycle starts at the plan's start, as a replayed taught path does).
    pub approach_s: f64,
    /// Largest true contact force on the bucket.
    pub peak_force_n: f64,
    /// Lift + drag + relief-stall episodes.
    pub overload_events: u32,
    /// Lift episodes.
    pub lift_events: u32,
    /// Drag episodes.
    pub drag_events: u32,
    /// Relief-stall episodes.
    pub stall_events: u32,
    /// Time with any overload on (lift, drag or stall), s.
    pub overload_s: f64,
    /// Time the base was lifting, s.
    pub lift_s: f64,
    /// Time the base was dragged, s.
    pub drag_s: f64,
    /// Time a cylinder was stalled at relief, s.
    pub stall_s: f64,
    /// The longest single overload episode (any kind), s: how long the machine stayed
    /// past a limit before the force came back under it.
    pub longest_overload_s: f64,
    /// The longest stretch with the true load past a limit (tipping moment over the
    /// base's holding moment, horizontal force over track friction, or a cylinder stalled
    /// at relief), s: how long the force took to come back under the machine's limit.
    /// Shorter than `longest_overload_s` after a lift, whose episode lasts until the base
    /// is back on the ground (how far it tipped is `peak_pitch_rad`).
    pub longest_over_limit_s: f64,
    /// The largest base-lift utilisation (tipping moment over holding moment; 1 = the
    /// base lifts), over the cycle.
    pub peak_lift_ratio: f64,
    /// The largest base pitch off the ground (either way), rad: how far a lift tipped it.
    pub peak_pitch_rad: f64,
    /// Deepest point of the tip below the original surface.
    pub max_depth_m: f64,
    /// |soil taken from the terrain − payload − spill| relative to the soil moved.
    pub mass_balance_error: f64,
}

/// The scenario's terrain with its obstacle.
pub fn build_terrain(scenario: &Scenario, width_m: f64) -> Result<Terrain, PlantError> {
    let spec = &scenario.terrain;
    let grid = TerrainGrid {
        x_min_m: spec.x_min_m,
        x_max_m: spec.x_max_m,
        cell_m: spec.cell_m,
        width_m,
    };
    let roughness = (spec.roughness_m > 0.0).then_some(Roughness {
        rms_m: spec.roughness_m,
        correlation_length_m: 0.3,
        seed: scenario.seed,
    });
    let mut terrain = Terrain::sloped(
        &grid,
        spec.ground_z_m,
        spec.slope_start_x_m,
        spec.slope_deg.to_radians(),
        roughness.as_ref(),
    )
    .map_err(|e| PlantError::Config(format!("terrain: {e}")))?;
    let o = &scenario.obstacle;
    let surface = terrain.height_at_m(o.x_m);
    let obstacle = match o.kind.as_str() {
        "pipe" => Some(Obstacle::Pipe {
            centre_m: Point2::new(o.x_m, surface - o.depth_m - o.radius_m),
            radius_m: o.radius_m,
        }),
        "boulder" => Some(Obstacle::Boulder {
            min_m: Point2::new(o.x_m - o.length_m / 2.0, surface - o.depth_m - o.height_m),
            max_m: Point2::new(o.x_m + o.length_m / 2.0, surface - o.depth_m),
        }),
        _ => None,
    };
    if let Some(obstacle) = obstacle {
        terrain
            .add_obstacle(obstacle)
            .map_err(|e| PlantError::Config(format!("obstacle: {e}")))?;
    }
    Ok(terrain)
}

/// Joint references along `trajectory`, checked for reachability before anything runs.
pub struct Replay {
    angles: Vec<Vector3<f64>>,
}

impl Replay {
    /// Solves the inverse kinematics of the whole path at the step rate; an unreachable
    /// point is an error naming the time and the reason.
    pub fn new(params: &MachineParams, trajectory: &Trajectory) -> Result<Self, PlantError> {
        let model = exc_model::ExcavatorModel::new(params)
            .map_err(|e| PlantError::Config(e.to_string()))?;
        let steps = (trajectory.duration_s() / STEP_S).round() as usize;
        let mut angles = Vec::with_capacity(steps + 1);
        for k in 0..=steps {
            let t = k as f64 * STEP_S;
            let p = trajectory.at(t);
            let pose = exc_model::TipPose {
                x_m: p.x_m,
                z_m: p.z_m,
                phi_rad: p.phi_rad,
            };
            let theta = model.kinematics.inverse(&pose).map_err(|e| {
                PlantError::Config(format!(
                    "trajectory unreachable at t = {t:.3} s (x = {:.2} m, z = {:.2} m, φ = {:.2} rad): {e}",
                    p.x_m, p.z_m, p.phi_rad
                ))
            })?;
            angles.push(theta);
        }
        Ok(Self { angles })
    }

    /// Steps in the path.
    pub fn len(&self) -> usize {
        self.angles.len()
    }

    /// True for an empty path.
    pub fn is_empty(&self) -> bool {
        self.angles.is_empty()
    }

    /// Joint angles at the start of the path.
    pub fn start(&self) -> Vector3<f64> {
        self.angles.first().copied().unwrap_or_else(Vector3::zeros)
    }

    /// Steps from the start to the end of the path.
    pub fn steps(&self) -> usize {
        self.angles.len().saturating_sub(1)
    }

    /// Angle and rate reference for step `k` (from t_k to t_k+1): where to be at its end
    /// and how fast to get there.
    pub fn target(&self, k: usize) -> (Vector3<f64>, Vector3<f64>) {
        let last = self.angles.len().saturating_sub(1);
        let a = self.angles[k.min(last)];
        let b = self.angles[(k + 1).min(last)];
        (b, (b - a) / STEP_S)
    }
}

/// Measures a cycle's metrics (DESIGN §9) on the plant's truth, step by step: the
/// payload when the tip is first [`WEIGH_HEIGHT_M`] above the ground after digging,
/// overloads, peak force, depth and the mass balance. Shared by every way of driving a
/// cycle, so that open-loop and closed-loop numbers mean the same.
#[derive(Debug, Clone)]
pub struct CycleMeter {
    original: crate::terrain::Terrain,
    datum_m: f64,
    volume_before_m3: f64,
    report: CycleReport,
    /// Payload (kg) and time (s) at the weighing.
    weighing: Weighing<(f64, f64)>,
    dig_start_s: Option<f64>,
    /// The true load's current stretch past a limit, s, and the time of the last step.
    over_limit_s: f64,
    last_time_s: f64,
}

impl CycleMeter {
    /// Starts measuring on the simulator's current terrain.
    pub fn new(sim: &Simulator) -> Self {
        let original = sim.plant().terrain().clone();
        let datum_m = original.x_min_m().min(0.0) - 100.0;
        let volume_before_m3 = original.volume_m3(datum_m);
        Self {
            original,
            datum_m,
            volume_before_m3,
            report: CycleReport::default(),
            weighing: Weighing::new(),
            dig_start_s: None,
            over_limit_s: 0.0,
            last_time_s: sim.plant().truth().time_s,
        }
    }

    /// The plan starts now (the move to its start is over): `cycle_s` counts from here,
    /// what came before is `approach_s`. The first call counts; without one the cycle
    /// counts from the meter's start.
    pub fn dig_starts(&mut self, sim: &Simulator) {
        if self.dig_start_s.is_none() {
            self.dig_start_s = Some(sim.plant().truth().time_s);
        }
    }

    /// Takes the step just made; returns true once the payload has been weighed.
    pub fn after_step(&mut self, sim: &Simulator) -> bool {
        let truth = sim.plant().truth();
        let report = &mut self.report;
        report.peak_force_n = report.peak_force_n.max(truth.contact_force_n.norm());
        let depth = self.original.height_at_m(truth.tip.x) - truth.tip.y;
        report.max_depth_m = report.max_depth_m.max(depth);
        report.peak_lift_ratio = report.peak_lift_ratio.max(truth.lift_ratio);
        report.peak_pitch_rad = report.peak_pitch_rad.max(truth.base_pitch_rad.abs());
        let over_limit = truth.lift_ratio >= 1.0
            || truth.drag_ratio >= 1.0
            || truth.arm.stalled.iter().any(|s| *s);
        let dt_s = truth.time_s - self.last_time_s;
        self.last_time_s = truth.time_s;
        self.over_limit_s = if over_limit {
            self.over_limit_s + dt_s
        } else {
            0.0
        };
        report.longest_over_limit_s = report.longest_over_limit_s.max(self.over_limit_s);
        let height = truth.tip.y - sim.plant().terrain().height_at_m(truth.tip.x);
        self.weighing.sample(truth.cut_depth_m > 0.0, height, || {
            (truth.bucket_soil_kg, truth.time_s)
        })
    }

    /// The cycle's report (payload at the weighing point, or what is in the bucket at
    /// the end if the tip never rose that far).
    pub fn finish(&self, sim: &Simulator, rated_load_kg: f64) -> CycleReport {
        let plant = sim.plant();
        let mut report = self.report;
        let (payload_kg, cycle_s) = self
            .weighing
            .weighed()
            .unwrap_or((plant.ledger().in_bucket_kg, plant.truth().time_s));
        report.payload_t = payload_kg / 1000.0;
        report.fill_ratio = payload_kg / rated_load_kg;
        let approach_s = self.dig_start_s.unwrap_or(0.0).min(cycle_s);
        report.approach_s = approach_s;
        report.cycle_s = cycle_s - approach_s;
        let o = &plant.overloads;
        report.lift_events = o.lift.episodes;
        report.drag_events = o.drag.episodes;
        report.stall_events = o.stall.episodes;
        report.overload_events = o.events();
        report.overload_s = o.any.seconds;
        report.lift_s = o.lift.seconds;
        report.drag_s = o.drag.seconds;
        report.stall_s = o.stall.seconds;
        report.longest_overload_s = o.any.longest_s;
        let ledger = plant.ledger();
        let moved_kg = (self.volume_before_m3 - plant.terrain().volume_m3(self.datum_m))
            * sim.soil_density_kg_per_m3();
        report.mass_balance_error =
            (moved_kg - ledger.in_bucket_kg - ledger.dumped_kg).abs() / ledger.removed_kg.max(1.0);
        report
    }
}

/// Runs one open-loop cycle the way the process set would see it: the taught path is
/// replayed as actuator CAN frames into the [`Simulator`], which answers with sensor frames
/// (and LiDAR scans when `with_lidar`); `observe` sees every step's output.
pub fn run_open_loop(
    config: &SimConfig,
    trajectory: &Trajectory,
    with_lidar: bool,
    mut observe: impl FnMut(&SimOutput),
) -> Result<CycleReport, PlantError> {
    let trajectory = trajectory.shifted(0.0, config.scenario.trajectory.depth_offset_m);
    let replay = Replay::new(&config.machine, &trajectory)?;
    let mut config = config.clone();
    config.start = replay.start();
    let dbc = config.dbc.clone();
    let rated_load_kg = config.machine.bucket.rated_load_kg;
    let mut sim = if with_lidar {
        Simulator::new(config)?
    } else {
        Simulator::without_lidar(config)?
    };
    let mut meter = CycleMeter::new(&sim);
    observe(sim.output());
    let commands = CommandEncoder::new(&dbc)?;
    let mut batch = CanFrameBatch::default();
    for k in 0..replay.steps() {
        let (angle_ref, _) = replay.target(k);
        let frame = commands.follow(&angle_ref, k)?;
        batch.frames.clear();
        batch
            .frames
            .push(frame)
            .map_err(|e| PlantError::Config(format!("command batch: {e}")))?;
        sim.apply_commands(&batch);
        observe(sim.step()?);
        meter.after_step(&sim);
    }
    Ok(meter.finish(&sim, rated_load_kg))
}

/// Builds actuator command frames from joint angle references, the DBC's signals
/// resolved once (a headless cycle sends one every millisecond).
#[derive(Debug, Clone)]
pub struct CommandEncoder {
    encoder: FrameEncoder<4>,
}

impl CommandEncoder {
    /// The encoder of `dbc`'s `ActuatorCommand`.
    pub fn new(dbc: &Dbc) -> Result<Self, PlantError> {
        let encoder = ActuatorCodec::new(dbc)
            .and_then(|codec| codec.frame_encoder(dbc))
            .map_err(|e| PlantError::Config(format!("actuator command: {e}")))?;
        Ok(Self { encoder })
    }

    /// The frame that follows `angle_ref` (rad), rolling counter `counter` mod 16.
    pub fn follow(&self, angle_ref: &Vector3<f64>, counter: usize) -> Result<CanFrame, PlantError> {
        self.frame(angle_ref, excavator::ENABLE_FOLLOW, counter)
    }

    /// The frame with an explicit `Enable` value (follow or a stop).
    pub fn frame(
        &self,
        angle_ref: &Vector3<f64>,
        enable: f64,
        counter: usize,
    ) -> Result<CanFrame, PlantError> {
        self.encoder
            .encode(
                [angle_ref[0], angle_ref[1], angle_ref[2], enable],
                (counter % 16) as u8,
            )
            .map_err(|e| PlantError::Config(format!("actuator command: {e}")))
    }
}

/// The actuator command frame for joint angle references (enable = follow); for one
/// frame now and then (a loop builds a [`CommandEncoder`] once).
pub fn command_frame(
    dbc: &Dbc,
    angle_ref: &Vector3<f64>,
    counter: usize,
) -> Result<CanFrame, PlantError> {
    CommandEncoder::new(dbc)?.follow(angle_ref, counter)
}
