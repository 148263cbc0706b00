//! A simulated operator digging cycle after cycle on the plant (`exc demos`): approach,
//! dig (with their reactions to the load), lift out, carry to the truck, pour, return.
//! After one to `max_passes` cycles at a spot the machine moves on to fresh ground (the
//! plant's terrain is replaced while the bucket is over the truck), so the logs hold
//! both untouched ground and cuts into a trench.
//!
//! The operator commands the machine as the process set does: joint references in
//! actuator CAN frames, at 1 kHz. Every step is handed to the caller with the decoded
//! state, for recording.

use exc_can::{StateDecoder, StateDecoderConfig};
use exc_control::TransferConfig;
use exc_messages::{CanFrameBatch, MachineState};
use exc_model::{ExcavatorModel, JointLimits, TipPose};
use exc_plant::open_loop::{CommandEncoder, STEP_S, build_terrain};
use exc_plant::simulator::{SimConfig, SimOutput, Simulator};
use exc_plant::terrain::Terrain;
use exc_plant::weighing::Weighing;
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::LearnError;
use crate::dataset::DUG_M;
use crate::operator::{CycleIntent, DigPath, Ground, OperatorClass, Reaction};

/// What to demonstrate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoSettings {
    /// Who digs.
    pub class: OperatorClass,
    /// How many cycles.
    pub cycles: usize,
    /// Seeds the operator's draws and the fresh ground's roughness.
    pub seed: u64,
    /// Most cycles at one spot before moving on (1 = always fresh ground).
    pub max_passes: usize,
}

/// Carrying to the truck and back, as the operators do it (s; estimates: a brisk manual
/// transfer, quicker than the autonomous one of config/control.toml).
const RAISE_S: f64 = 2.5;
const OPEN_S: f64 = 1.5;
const RETURN_S: f64 = 2.5;
/// The operator pours until the bucket looks empty (kg) or at most this long (s).
const EMPTY_KG: f64 = 20.0;
const MAX_POUR_S: f64 = 4.0;
/// The longest an operator waits, curled, for a lagging bucket to clear the truck's rim
/// before opening it (s; estimate).
const MAX_CLEAR_S: f64 = 3.0;

/// One demonstrated cycle as the plant's truth saw it (the reference the segmentation of
/// the logs is checked against).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoCycle {
    /// 0-based cycle number in the session.
    pub index: usize,
    /// 1 on fresh ground, 2 for the second cut at a spot, …
    pub pass: usize,
    /// What the operator meant.
    pub intent: CycleIntent,
    /// The true tip first reached the ground the operator saw (machine time, ns).
    pub contact_ns: Option<u64>,
    /// The true tip was 0.5 m above that ground after digging.
    pub weighed_ns: Option<u64>,
    /// Soil in the bucket at the weighing (kg).
    pub payload_kg: f64,
    /// Largest lift the operator gave the path (m; negative: lowered).
    pub max_lift_m: f64,
    /// Overload episodes (lift, drag, stall) during the cycle.
    pub overload_events: u32,
}

fn ground_of(terrain: &Terrain) -> Ground {
    Ground::new(
        terrain.cell_centre_x_m(0),
        terrain.cell_m(),
        terrain.heights_m().to_vec(),
    )
}

fn minimum_jerk(from: &Vector3<f64>, to: &Vector3<f64>, t_s: f64, duration_s: f64) -> Vector3<f64> {
    let u = (t_s / duration_s).clamp(0.0, 1.0);
    from + (to - from) * (u * u * u * (10.0 - 15.0 * u + 6.0 * u * u))
}

/// Runs the session; `observe` sees every step's output and the decoded state, in order.
pub fn run_demos(
    config: &SimConfig,
    transfer: &TransferConfig,
    settings: &DemoSettings,
    mut observe: impl FnMut(&SimOutput, &MachineState) -> Result<(), LearnError>,
) -> Result<Vec<DemoCycle>, LearnError> {
    if settings.max_passes == 0 {
        return Err(LearnError::Input("max_passes must be at least 1".into()));
    }
    let model =
        ExcavatorModel::new(&config.machine).map_err(|e| LearnError::Input(e.to_string()))?;
    let habits = settings.class.habits();
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let width = config.machine.bucket.width_m;
    let fresh_ground = |spot: u64| -> Result<Terrain, LearnError> {
        let mut scenario = config.scenario.clone();
        scenario.seed = settings.seed.wrapping_mul(7919).wrapping_add(spot);
        Ok(build_terrain(&scenario, width)?)
    };
    let limits = JointLimits::from_params(&config.machine);
    // An operator curls the bucket to its stop when the pose asks for more: the wrist
    // goes where they meant, the bucket joint stays at its limit.
    let ik = |pose: &TipPose, what: &str| {
        let within = |theta: &Vector3<f64>| {
            (0..2).all(|i| (limits.min_rad[i]..=limits.max_rad[i]).contains(&theta[i]))
        };
        match model.kinematics.inverse(pose) {
            Ok(theta) => return Ok(theta),
            Err(_) => {
                if let Ok(theta) = model.kinematics.inverse_ignoring_limits(pose)
                    && within(&theta)
                {
                    return Ok(limits.clamp(&theta));
                }
            }
        }
        model.kinematics.inverse(pose).map_err(|e| {
            LearnError::Input(format!(
                "{what}: the operator's tip pose (x = {:.2} m, z = {:.2} m, φ = {:.2} rad) is out of reach: {e}",
                pose.x_m, pose.z_m, pose.phi_rad
            ))
        })
    };

    // An operator does not aim beyond the machine's reach: on high ground the entry moves
    // in (10 cm at a time) until the whole path can be reached.
    let reachable = |mut intent: CycleIntent, ground: Ground| -> DigPath {
        for _ in 0..20 {
            let path = DigPath::new(intent, ground.clone());
            let steps = (path.duration_s() / 0.05).ceil() as usize;
            if (0..=steps).all(|k| ik(&path.pose(k as f64 * 0.05, 0.0), "").is_ok()) {
                return path;
            }
            intent.entry_x_m -= 0.1;
        }
        DigPath::new(intent, ground)
    };

    let mut spot = 0u64;
    let first_terrain = fresh_ground(spot)?;
    let mut path = reachable(
        CycleIntent::draw(&habits, &mut rng),
        ground_of(&first_terrain),
    );
    let mut config = config.clone();
    config.start = ik(&path.pose(0.0, 0.0), "cycle 0 start")?;
    let dbc = config.dbc.clone();
    let encoder = CommandEncoder::new(&dbc)?;
    // The truck's rim in the machine frame (the plant pours into the truck above it).
    let rim_z_m = exc_plant::world::TRUCK_RIM_HEIGHT_M - config.machine.machine.boom_foot_height_m;
    let mut sim = Simulator::new(config)?;
    sim.replace_terrain(first_terrain)?;
    let mut decoder = StateDecoder::new(&dbc, StateDecoderConfig::default())
        .map_err(|e| LearnError::Input(e.to_string()))?;
    let dump = ik(&transfer.dump_tip.pose(), "the dump pose")?;
    let carry = Vector3::new(dump[0], dump[1], transfer.carry_bucket_rad);

    let mut step = 0u64;
    // One machine step under the reference `angles`.
    let mut advance =
        |sim: &mut Simulator,
         angles: &Vector3<f64>,
         observe: &mut dyn FnMut(&SimOutput, &MachineState) -> Result<(), LearnError>|
         -> Result<(), LearnError> {
            let output = sim.output();
            let state = decoder.decode(&output.frames, sim.stamp_ns(), step);
            observe(output, &state)?;
            let mut batch = CanFrameBatch::default();
            batch
                .frames
                .push(encoder.follow(angles, step as usize)?)
                .map_err(|e| LearnError::Input(format!("command batch: {e}")))?;
            sim.apply_commands(&batch);
            sim.step()?;
            step += 1;
            Ok(())
        };

    let mut cycles = Vec::with_capacity(settings.cycles);
    let mut passes_here = 0usize;
    let mut passes_at_spot = rng.random_range(1..=settings.max_passes);
    for index in 0..settings.cycles {
        passes_here += 1;
        let events_before = sim.plant().overloads.events();
        let mut reaction = Reaction::new(habits);
        let mut record = DemoCycle {
            index,
            pass: passes_here,
            intent: *path.intent(),
            contact_ns: None,
            weighed_ns: None,
            payload_kg: 0.0,
            max_lift_m: 0.0,
            overload_events: 0,
        };
        let steps = (path.duration_s() / STEP_S).round() as usize;
        let mut weighing = Weighing::new();
        for k in 0..=steps {
            let t = k as f64 * STEP_S;
            let truth = sim.plant().truth();
            let height = truth.tip.y - path.ground().z_at(truth.tip.x);
            if record.contact_ns.is_none() && height <= 0.0 {
                record.contact_ns = Some(sim.stamp_ns());
            }
            let digs = record.contact_ns.is_some() && height <= -DUG_M;
            weighing.sample(digs, height, || (sim.stamp_ns(), truth.bucket_soil_kg));
            let u = (t - path.contact_s()) / path.intent().dig_s;
            let lift = reaction.step(truth.contact_force_n.norm(), u, STEP_S);
            record.max_lift_m = if lift.abs() > record.max_lift_m.abs() {
                lift
            } else {
                record.max_lift_m
            };
            let angles = ik(&path.pose(t, lift), &format!("cycle {index} at {t:.3} s"))?;
            advance(&mut sim, &angles, &mut observe)?;
        }
        if let Some((stamp_ns, payload_kg)) = weighing.weighed() {
            (record.weighed_ns, record.payload_kg) = (Some(stamp_ns), payload_kg);
        }
        let events_after = sim.plant().overloads.events();
        record.overload_events = events_after - events_before;
        cycles.push(record);

        // To the truck, pour, and back to the next cycle's approach.
        let from = sim.plant().truth().theta;
        for k in 0..(RAISE_S / STEP_S).round() as usize {
            let angles = minimum_jerk(&from, &carry, k as f64 * STEP_S, RAISE_S);
            advance(&mut sim, &angles, &mut observe)?;
        }
        // An operator opens the bucket over the truck, not on the way: a bucket that lags
        // its raise (pulled out through a slope's face) is held curled until it is clear.
        let mut held_s = 0.0;
        while held_s < MAX_CLEAR_S && sim.plant().truth().tip.y < rim_z_m {
            advance(&mut sim, &carry, &mut observe)?;
            held_s += STEP_S;
        }
        for k in 0..(OPEN_S / STEP_S).round() as usize {
            let angles = minimum_jerk(&carry, &dump, k as f64 * STEP_S, OPEN_S);
            advance(&mut sim, &angles, &mut observe)?;
        }
        let mut poured_s = 0.0;
        while sim.plant().truth().bucket_soil_kg > EMPTY_KG && poured_s < MAX_POUR_S {
            advance(&mut sim, &dump, &mut observe)?;
            poured_s += STEP_S;
        }
        if index + 1 == settings.cycles {
            break;
        }
        if passes_here >= passes_at_spot {
            spot += 1;
            sim.replace_terrain(fresh_ground(spot)?)?;
            passes_here = 0;
            passes_at_spot = rng.random_range(1..=settings.max_passes);
        }
        path = reachable(
            CycleIntent::draw(&habits, &mut rng),
            ground_of(sim.plant().terrain()),
        );
        let from = sim.plant().truth().theta;
        let to = ik(&path.pose(0.0, 0.0), &format!("cycle {} start", index + 1))?;
        for k in 0..(RETURN_S / STEP_S).round() as usize {
            let angles = minimum_jerk(&from, &to, k as f64 * STEP_S, RETURN_S);
            advance(&mut sim, &angles, &mut observe)?;
        }
    }
    Ok(cycles)
}
