//! The simulator component: the plant, its sensors and its LiDAR stepped once per
//! millisecond, speaking CAN frames and point clouds — what the sim process puts on the
//! bus and what `exc sim --record` logs. No I/O and no clock: the process paces it.

use std::path::Path;

use exc_can::excavator;
use exc_can::{ActuatorCodec, Dbc};
use exc_messages::{
    CanFrameBatch, GnssFix, GnssPose, Header, LidarPoint, Name, PointCloudHeader, SimGroundTruth,
    TipPose, TipWrench,
};
use exc_model::MachineParams;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::PlantError;
use crate::lidar::{LidarParams, scan_from};
use crate::open_loop::{STEP_S, build_terrain};
use crate::scenario::Scenario;
use crate::sensors::{SensorInput, SensorModel};
use crate::soil::SoilPresets;
use crate::terrain::ContactParameters;
use crate::trajectory::Trajectory;
use crate::world::Plant;

/// LiDAR scans every this many steps (10 Hz; DESIGN §7's scan rate is an estimate).
pub const LIDAR_PERIOD_STEPS: u64 = 100;
/// Steps without an actuator command after which the machine's valve controller stops
/// following and holds (estimate: a CAN command timeout of a few tens of periods, as
/// J1939 ECUs use; 50 ms at 1 kHz).
pub const COMMAND_TIMEOUT_STEPS: u64 = 50;

/// Time constant of the valve controller's reference-rate filter, s (estimate: about the
/// valves' own 30 ms response, `ServoParams::response_s`). The machine's valve controller
/// takes joint-angle references from the bus, quantised to 1e-4 rad (config/excavator.dbc);
/// differencing them step by step gives 0.1 rad/s per count at 1 kHz — a slow boom ramp of
/// 0.015 rad/s then arrives as one 0.1 rad/s spike every ≈ 7 ms, which drove the cylinders
/// to relief and back every few milliseconds. Low-passed at 30 ms the same ramp's
/// feed-forward ripples by ≈ ±0.002 rad/s.
pub const REFERENCE_RATE_FILTER_S: f64 = 0.03;

/// Everything a simulator is built from.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// The machine.
    pub machine: MachineParams,
    /// The scenario (soil choice, terrain, obstacle, sensors, seed).
    pub scenario: Scenario,
    /// Its soil preset.
    pub soil: crate::soil::SoilPreset,
    /// The DBC the sensors speak.
    pub dbc: Dbc,
    /// Where the arm starts: the scenario's taught path at t = 0.
    pub start: Vector3<f64>,
}

impl SimConfig {
    /// Reads `excavator.toml`, `soil.toml`, `excavator.dbc`, the scenario (with `--set`
    /// overrides) and its trajectory from `config_dir`.
    pub fn load(config_dir: &Path, scenario: &str, sets: &[String]) -> Result<Self, PlantError> {
        let scenario = Scenario::load(&config_dir.join("scenarios"), scenario, sets)
            .map_err(|e| PlantError::Config(e.to_string()))?;
        let machine = MachineParams::load(config_dir.join("excavator.toml"))
            .map_err(|e| PlantError::Config(e.to_string()))?;
        let soils = SoilPresets::load(&config_dir.join("soil.toml"))
            .map_err(|e| PlantError::Config(e.to_string()))?;
        let soil = soils
            .get(&scenario.soil.preset)
            .map_err(|e| PlantError::Config(format!("soil.preset: {e}")))?
            .clone();
        let dbc = Dbc::load(config_dir.join("excavator.dbc"))
            .map_err(|e| PlantError::Config(e.to_string()))?;
        excavator::check_contract(&dbc).map_err(|e| PlantError::Config(e.to_string()))?;
        let trajectory = Trajectory::load(
            &config_dir
                .join("trajectories")
                .join(&scenario.trajectory.file),
        )
        .map_err(|e| PlantError::Config(e.to_string()))?
        .shifted(0.0, scenario.trajectory.depth_offset_m);
        let model = exc_model::ExcavatorModel::new(&machine)
            .map_err(|e| PlantError::Config(e.to_string()))?;
        let p = trajectory.at(0.0);
        let start = model
            .kinematics
            .inverse(&exc_model::TipPose {
                x_m: p.x_m,
                z_m: p.z_m,
                phi_rad: p.phi_rad,
            })
            .map_err(|e| PlantError::Config(format!("trajectory start unreachable: {e}")))?;
        Ok(Self {
            machine,
            scenario,
            soil,
            dbc,
            start,
        })
    }
}

/// One step's output.
#[derive(Debug, Clone)]
pub struct SimOutput {
    /// Sensor frames of this step.
    pub frames: CanFrameBatch,
    /// The plant's truth.
    pub truth: SimGroundTruth,
    /// A LiDAR scan, every [`LIDAR_PERIOD_STEPS`].
    pub cloud: Option<(PointCloudHeader, Vec<LidarPoint>)>,
}

/// The plant with its sensors.
pub struct Simulator {
    plant: Plant,
    sensors: SensorModel,
    lidar: LidarParams,
    lidar_rng: ChaCha8Rng,
    dbc: Dbc,
    /// The `ActuatorCommand`'s signals in `dbc`.
    commands: ActuatorCodec,
    step: u64,
    reference: Vector3<f64>,
    /// The reference's rate as the last two commands give it (rad/s, unfiltered).
    command_rate: Vector3<f64>,
    /// The feed-forward the valves follow: `command_rate` low-passed at
    /// [`REFERENCE_RATE_FILTER_S`].
    rate: Vector3<f64>,
    enabled: bool,
    /// The step of the last accepted actuator command.
    last_command_step: u64,
    /// Times the valves stopped on missing commands.
    command_timeouts: u64,
    lidar_on: bool,
    soil_density_kg_per_m3: f64,
    faults: crate::scenario::FaultSpec,
    /// `sim`, the name the outputs carry.
    source: Name,
    last: SimOutput,
}

impl Simulator {
    /// A simulator at rest at `config.start`, its LiDAR on (its output holds a scan).
    pub fn new(config: SimConfig) -> Result<Self, PlantError> {
        Self::build(config, true)
    }

    /// [`Self::new`] with the LiDAR off from the start: no scan is made, not even the
    /// first (a headless metrics run that does not plan from a scan needs none).
    pub fn without_lidar(config: SimConfig) -> Result<Self, PlantError> {
        Self::build(config, false)
    }

    fn build(config: SimConfig, lidar_on: bool) -> Result<Self, PlantError> {
        let terrain = build_terrain(&config.scenario, config.machine.bucket.width_m)?;
        let contact = ContactParameters {
            stiffness_n_per_m: config.scenario.obstacle.stiffness_n_per_m,
            ..ContactParameters::default()
        };
        let plant = Plant::new(
            &config.machine,
            &config.soil,
            terrain,
            contact,
            config.start,
        )?;
        let sensors = SensorModel::new(&config.dbc, &config.scenario.sensors, config.scenario.seed)
            .map_err(|e| PlantError::Config(format!("sensors: {e}")))?;
        let lidar = LidarParams::from_spec(&config.scenario.sensors);
        let commands = ActuatorCodec::new(&config.dbc)
            .map_err(|e| PlantError::Config(format!("actuator command: {e}")))?;
        let mut sim = Self {
            plant,
            sensors,
            lidar,
            lidar_rng: ChaCha8Rng::seed_from_u64(config.scenario.seed ^ 0x11DA_5CA7),
            dbc: config.dbc,
            commands,
            step: 0,
            reference: config.start,
            command_rate: Vector3::zeros(),
            rate: Vector3::zeros(),
            enabled: false,
            last_command_step: 0,
            command_timeouts: 0,
            lidar_on,
            soil_density_kg_per_m3: config.soil.density_kg_per_m3,
            faults: config.scenario.faults.clone(),
            source: Name::new("sim"),
            last: SimOutput {
                frames: CanFrameBatch::default(),
                truth: SimGroundTruth::default(),
                cloud: None,
            },
        };
        sim.observe()?;
        Ok(sim)
    }

    /// Reads config files and builds the simulator.
    pub fn from_config(
        config_dir: &Path,
        scenario: &str,
        sets: &[String],
    ) -> Result<Self, PlantError> {
        Self::new(SimConfig::load(config_dir, scenario, sets)?)
    }

    /// Turns the LiDAR on or off (headless metrics runs need no scans).
    pub fn set_lidar(&mut self, on: bool) {
        self.lidar_on = on;
    }

    /// Bank density of the scenario's soil.
    pub fn soil_density_kg_per_m3(&self) -> f64 {
        self.soil_density_kg_per_m3
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Machine time of the current state.
    pub fn stamp_ns(&self) -> u64 {
        self.step * 1_000_000
    }

    /// The current state's output (what the last step produced).
    pub fn output(&self) -> &SimOutput {
        &self.last
    }

    /// The plant (truth, terrain, ledger).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The plant onto fresh ground (see [`Plant::replace_terrain`]).
    pub fn replace_terrain(&mut self, terrain: crate::terrain::Terrain) -> Result<(), PlantError> {
        self.plant.replace_terrain(terrain)
    }

    /// Times the machine stopped because actuator commands stopped coming for longer than
    /// [`COMMAND_TIMEOUT_STEPS`].
    pub fn command_timeouts(&self) -> u64 {
        self.command_timeouts
    }

    /// Takes the actuator command frames of a batch: the newest `ActuatorCommand` that
    /// passes its checks sets the references; `Enable` other than follow holds the arm
    /// where it is. Returns how many command frames were accepted.
    pub fn apply_commands(&mut self, batch: &CanFrameBatch) -> usize {
        let mut accepted = 0;
        for frame in batch.frames.as_slice() {
            let Ok(decoded) = self.dbc.decode(frame) else {
                continue;
            };
            let Some(([a, b, c], enable)) = self.commands.decode(&decoded) else {
                continue;
            };
            accepted += 1;
            // Over the steps since the last command (a late command after a gap is not a
            // burst of speed).
            let elapsed_s = self.step.saturating_sub(self.last_command_step).max(1) as f64 * STEP_S;
            self.last_command_step = self.step;
            if excavator::is_enabled(enable) {
                let next = Vector3::new(a, b, c);
                if self.enabled {
                    self.command_rate = (next - self.reference) / elapsed_s;
                } else {
                    self.command_rate = Vector3::zeros();
                    self.rate = Vector3::zeros();
                }
                self.reference = next;
                self.enabled = true;
            } else {
                self.hold();
            }
        }
        accepted
    }

    /// Takes an answer's frames: [`Self::apply_commands`], or if `late`, an answer to a
    /// step the machine has stepped past (lockstep: such as the second answer to a
    /// re-offered step), [`Self::apply_late_commands`].
    pub fn apply_answer(&mut self, batch: &CanFrameBatch, late: bool) -> usize {
        if late {
            self.apply_late_commands(batch)
        } else {
            self.apply_commands(batch)
        }
    }

    /// Takes a late answer's frames (an answer to a step the machine has stepped past): a
    /// stop in it still holds the arm, but its commands are past. Taken, one would set the
    /// reference back a step and, with it, the next command's feed-forward rate, and a
    /// lockstep run would depend on when a re-offer happened. Returns how many stop frames
    /// held the arm.
    pub fn apply_late_commands(&mut self, batch: &CanFrameBatch) -> usize {
        let mut stops = 0;
        for frame in batch.frames.as_slice() {
            let decoded = self.dbc.decode(frame).ok();
            let Some((_, enable)) = decoded.and_then(|d| self.commands.decode(&d)) else {
                continue;
            };
            if !excavator::is_enabled(enable) {
                self.hold();
                stops += 1;
            }
        }
        stops
    }

    /// One millisecond of machine time.
    pub fn step(&mut self) -> Result<&SimOutput, PlantError> {
        // The machine's valve controller stops on missing commands, as on a CAN bus whose
        // master went quiet: it holds where the arm is.
        if self.enabled && self.step.saturating_sub(self.last_command_step) > COMMAND_TIMEOUT_STEPS
        {
            self.hold();
            self.command_timeouts += 1;
        }
        if self.enabled {
            let alpha = 1.0 - (-STEP_S / REFERENCE_RATE_FILTER_S).exp();
            self.rate += (self.command_rate - self.rate) * alpha;
        }
        self.plant.step(&self.reference, &self.rate, STEP_S)?;
        self.step += 1;
        self.observe()?;
        Ok(&self.last)
    }

    /// Stops following: the valves hold the arm where it is.
    fn hold(&mut self) {
        self.enabled = false;
        self.reference = self.plant.truth().theta;
        self.command_rate = Vector3::zeros();
        self.rate = Vector3::zeros();
    }

    /// The scenario's injected faults (`faults.*`), on step `step`'s sensor frames.
    fn inject_faults(
        f: &crate::scenario::FaultSpec,
        dbc: &Dbc,
        step: u64,
        frames: &mut CanFrameBatch,
        time_s: f64,
    ) {
        if f.silence_from_s >= 0.0 && time_s >= f.silence_from_s {
            frames.frames.clear();
            return;
        }
        if f.counter_skip_from_s >= 0.0 && time_s >= f.counter_skip_from_s {
            for frame in frames.frames.as_mut_slice() {
                let Ok(decoded) = dbc.decode(frame) else {
                    continue;
                };
                let message = decoded.message();
                if !excavator::IMU_LINKS.contains(&message.name()) {
                    continue;
                }
                // Re-encoded with the counter advanced by the step again (two per frame): a
                // valid frame out of sequence.
                let (counter, checksum) = (message.counter_signal(), message.checksum_signal());
                let values: Vec<(&str, f64)> = decoded
                    .iter()
                    .filter(|(s, _)| s.name() != counter.name() && s.name() != checksum.name())
                    .map(|(s, v)| (s.name(), v))
                    .collect();
                let skipped = decoded.counter().wrapping_add(step as u8);
                if let Ok(out) = dbc.encode(decoded.handle(), &values, skipped) {
                    *frame = out;
                }
            }
        }
        if f.checksum_from_s >= 0.0 && time_s >= f.checksum_from_s {
            for frame in frames.frames.as_mut_slice() {
                if let Some((_, message)) = dbc.find_id(frame.id, frame.extended)
                    && excavator::PRESSURES.contains(&message.name())
                {
                    frame.data[message.checksum_byte()] ^= 0xFF;
                }
            }
        }
    }

    /// The current state's output into `self.last` (built in place: it is most of a
    /// kilobyte, made every millisecond).
    fn observe(&mut self) -> Result<(), PlantError> {
        let truth = *self.plant.truth();
        let header = Header {
            seq: self.step,
            stamp_ns: self.stamp_ns(),
            source: self.source,
        };
        let arm = &truth.arm;
        let input = SensorInput {
            joint_angle_rad: truth.theta.into(),
            joint_rate_rad_s: truth.theta_dot.into(),
            swing_angle_rad: 0.0,
            swing_rate_rad_s: 0.0,
            // The IMUs and the GNSS antennas are on the machine: they see its pitch.
            base_pitch_rate_rad_s: truth.base_pitch_rate_rad_s,
            head_pressure_pa: arm.head_pressure_pa.into(),
            rod_pressure_pa: arm.rod_pressure_pa.into(),
            gnss: GnssPose {
                pitch_rad: truth.base_pitch_rad,
                fix: GnssFix::Fixed,
                ..Default::default()
            },
        };
        let frames = &mut self.last.frames;
        self.sensors
            .frames_into(self.step, &input, frames)
            .map_err(|e| {
                PlantError::Diverged(format!("sensor encoding at step {}: {e}", self.step))
            })?;
        frames.header = header;
        Self::inject_faults(&self.faults, &self.dbc, self.step, frames, truth.time_s);
        self.last.truth = SimGroundTruth {
            header,
            step: self.step,
            joint_angle_rad: truth.theta.into(),
            joint_rate_rad_s: truth.theta_dot.into(),
            tip: TipPose {
                x_m: truth.tip.x,
                z_m: truth.tip.y,
                phi_rad: truth.tip.z,
            },
            contact: TipWrench {
                force_x_n: truth.contact_force_n.x,
                force_z_n: truth.contact_force_n.y,
                moment_nm: truth.contact_moment_nm,
            },
            external: TipWrench {
                force_x_n: truth.external_force_n.x,
                force_z_n: truth.external_force_n.y,
                moment_nm: 0.0,
            },
            cylinder_force_n: arm.cylinder_force_n.into(),
            bucket_soil_kg: truth.bucket_soil_kg,
            spilled_soil_kg: truth.spilled_soil_kg,
            dumped_soil_kg: truth.dumped_soil_kg,
            ground_z_m: self.plant.terrain().height_at_m(truth.tip.x),
            base_lifted: truth.base_lifted,
            base_dragged: truth.base_dragged,
            cylinder_stalled: arm.stalled,
            relief_stalled: truth.relief_stalled,
            lift_ratio: truth.lift_ratio,
            drag_ratio: truth.drag_ratio,
            stall_ratio: truth.stall_ratio,
            base_pitch_rad: truth.base_pitch_rad,
            base_slide_m: truth.base_slide_m,
        };
        let cloud = if self.lidar_on && self.step.is_multiple_of(LIDAR_PERIOD_STEPS) {
            let mut points = Vec::new();
            let pose = scan_from(
                self.plant.terrain(),
                &self.plant.machine_pose(),
                truth.theta[0],
                &self.lidar,
                &mut self.lidar_rng,
                &mut points,
            )
            .map_err(|e| PlantError::Diverged(format!("lidar at step {}: {e}", self.step)))?;
            Some((pose.header(header), points))
        } else {
            None
        };
        self.last.cloud = cloud;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::open_loop::command_frame;

    fn free_air_sim() -> Simulator {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let mut config = SimConfig::load(&dir, "flat-clay", &[]).unwrap();
        // Boom raised, arm and bucket half way: the bucket 2 m clear of the ground.
        config.start = Vector3::new(0.5, -1.2, -1.6);
        let mut sim = Simulator::new(config).unwrap();
        sim.set_lidar(false);
        let tip = sim.plant().truth().tip;
        assert!(tip.y > sim.plant().terrain().height_at_m(tip.x) + 1.0);
        sim
    }

    /// One step following `reference` (one actuator command frame, counter `k`).
    fn command_step<'a>(
        sim: &'a mut Simulator,
        dbc: &Dbc,
        reference: &Vector3<f64>,
        k: usize,
    ) -> &'a SimOutput {
        let mut batch = CanFrameBatch::default();
        batch
            .frames
            .push(command_frame(dbc, reference, k).unwrap())
            .unwrap();
        sim.apply_commands(&batch);
        sim.step().unwrap()
    }

    /// Steps `sim` through `references` (one command frame per step); returns the largest
    /// relief utilisation, the steps at relief and the largest boom-force change in a step.
    fn drive(
        sim: &mut Simulator,
        references: impl Iterator<Item = Vector3<f64>>,
    ) -> (f64, usize, f64) {
        let dbc = sim.dbc.clone();
        let (mut worst, mut at_relief, mut jump) = (0.0f64, 0usize, 0.0f64);
        let mut last_force = sim.plant().truth().arm.cylinder_force_n[0];
        for (k, reference) in references.enumerate() {
            command_step(sim, &dbc, &reference, k);
            let arm = sim.plant().truth().arm;
            // The first 0.2 s take up the gravity load from rest.
            if k > 200 {
                worst = worst.max(arm.relief_ratio.iter().fold(0.0, |a, r| a.max(*r)));
                at_relief += usize::from(arm.saturated.iter().any(|s| *s));
                jump = jump.max((arm.cylinder_force_n[0] - last_force).abs());
            }
            last_force = arm.cylinder_force_n[0];
        }
        (worst, at_relief, jump)
    }

    fn batch_of(frame: exc_messages::CanFrame) -> CanFrameBatch {
        let mut batch = CanFrameBatch::default();
        batch.frames.push(frame).unwrap();
        batch
    }

    /// Lockstep answers step k − 1 again after step k (a re-offer answered twice):
    /// taken as a command it set the reference back a step and doubled the next step's
    /// feed-forward rate, so a run depended on when a re-offer happened.
    #[test]
    fn a_late_answer_to_a_past_step_leaves_the_run_as_it_was() {
        let (mut plain, mut late) = (free_air_sim(), free_air_sim());
        let mut taken = free_air_sim();
        let encoder = crate::open_loop::CommandEncoder::new(&plain.dbc).unwrap();
        let start = plain.plant().truth().theta;
        let reference = |k: usize| start + Vector3::new(0.1, -0.1, 0.2) * (k as f64 * STEP_S);
        for k in 0..400 {
            let answer = batch_of(encoder.follow(&reference(k), k).unwrap());
            for sim in [&mut plain, &mut late, &mut taken] {
                sim.apply_commands(&answer);
                sim.step().unwrap();
            }
            if k % 50 == 7 {
                // Step k − 1's answer once more, after the machine stepped on step k's.
                let again = batch_of(encoder.follow(&reference(k - 1), k - 1).unwrap());
                assert_eq!(late.apply_late_commands(&again), 0);
                taken.apply_commands(&again);
            }
        }
        assert_eq!(late.plant().truth(), plain.plant().truth());
        assert_eq!(late.output().frames, plain.output().frames);
        // The test can tell: taking the late answer as a command changes the run.
        assert_ne!(taken.plant().truth(), plain.plant().truth());
    }

    #[test]
    fn a_late_stop_still_holds_the_arm() {
        let mut sim = free_air_sim();
        let encoder = crate::open_loop::CommandEncoder::new(&sim.dbc).unwrap();
        let start = sim.plant().truth().theta;
        for k in 0..100 {
            let reference = start + Vector3::new(0.2, 0.0, 0.0) * (k as f64 * STEP_S);
            sim.apply_commands(&batch_of(encoder.follow(&reference, k).unwrap()));
            sim.step().unwrap();
        }
        let stop = encoder.frame(&start, excavator::ENABLE_STOP, 100).unwrap();
        assert_eq!(sim.apply_late_commands(&batch_of(stop)), 1);
        let held = sim.plant().truth().theta;
        for _ in 0..200 {
            sim.step().unwrap();
        }
        let moved = (sim.plant().truth().theta - held).norm();
        assert!(moved < 0.01, "the arm moved {moved} rad after the stop");
    }

    #[test]
    fn a_simulator_built_without_lidar_steps_as_one_whose_lidar_was_turned_off() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let config = SimConfig::load(&dir, "flat-clay", &[]).unwrap();
        let mut off = Simulator::new(config.clone()).unwrap();
        assert!(
            off.output().cloud.is_some(),
            "a new simulator starts with a scan"
        );
        off.set_lidar(false);
        let mut without = Simulator::without_lidar(config).unwrap();
        assert!(
            without.output().cloud.is_none(),
            "no scan, not even the first"
        );
        let dbc = off.dbc.clone();
        let start = off.plant().truth().theta;
        for k in 0..300 {
            // Into the ground: the soil's forces and the sensors' noise in play.
            let reference = start + Vector3::new(-0.002, 0.001, 0.0) * k as f64;
            let a = command_step(&mut off, &dbc, &reference, k);
            let (frames, truth) = (a.frames, a.truth);
            let b = command_step(&mut without, &dbc, &reference, k);
            assert_eq!((b.frames, b.truth), (frames, truth), "step {k}");
            assert!(b.cloud.is_none());
        }
    }

    #[test]
    fn a_slow_boom_ramp_in_free_air_never_reaches_relief() {
        // 0.015 rad/s is one 1e-4 rad count of the DBC every ≈ 7 ms: differenced per
        // millisecond it was a 0.1 rad/s spike each count (boom force −90 kN ↔ 1.1 MN).
        let mut sim = free_air_sim();
        let start = sim.plant().truth().theta;
        let ramp = (0..3000).map(|k| start + Vector3::new(0.015 * k as f64 * STEP_S, 0.0, 0.0));
        let (worst, at_relief, jump) = drive(&mut sim, ramp);
        assert_eq!(at_relief, 0, "steps at relief");
        assert!(worst < 0.5, "largest relief utilisation {worst:.2}");
        assert!(
            jump < 50e3,
            "boom force changed by {:.0} kN in one step",
            jump / 1e3
        );
        let moved = sim.plant().truth().theta[0] - start[0];
        assert!(
            (moved - 0.045).abs() < 0.01,
            "the boom followed: {moved:.3} rad"
        );
    }

    #[test]
    fn a_held_reference_is_held_without_relief() {
        let mut sim = free_air_sim();
        let start = sim.plant().truth().theta;
        let (worst, at_relief, jump) = drive(&mut sim, std::iter::repeat_n(start, 2000));
        assert_eq!(at_relief, 0);
        assert!(worst < 0.5, "{worst:.2}");
        assert!(jump < 20e3, "{:.0} kN", jump / 1e3);
    }

    #[test]
    fn pressing_the_bucket_on_a_boulder_lifts_the_front_and_the_gnss_sees_it() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let sets = [
            "obstacle.kind=boulder",
            "obstacle.x_m=6.5",
            "obstacle.depth_m=0.05",
            "obstacle.length_m=1.0",
            "obstacle.height_m=0.5",
        ]
        .map(String::from);
        let mut config = SimConfig::load(&dir, "flat-clay", &sets).unwrap();
        let model = exc_model::ExcavatorModel::new(&config.machine).unwrap();
        let above = exc_model::TipPose::new(6.5, -1.9, -1.8);
        config.start = model.kinematics.inverse(&above).unwrap();
        let mut sim = Simulator::new(config).unwrap();
        sim.set_lidar(false);
        let dbc = sim.dbc.clone();
        let start = sim.plant().truth().theta;
        let (mut pitch, mut gnss_pitch) = (0.0f64, 0.0f64);
        for k in 0..2000 {
            // The boom down at 0.2 rad/s: the bucket onto the boulder, and on.
            let reference = start - Vector3::new(0.2 * k as f64 * STEP_S, 0.0, 0.0);
            let out = command_step(&mut sim, &dbc, &reference, k);
            pitch = pitch.max(out.truth.base_pitch_rad);
            for frame in out.frames.frames.as_slice() {
                if let Ok(d) = dbc.decode(frame)
                    && d.message().name() == excavator::GNSS_ATTITUDE
                {
                    gnss_pitch = gnss_pitch.max(d.get(exc_can::excavator::signal::PITCH).unwrap());
                }
            }
        }
        let plant = sim.plant();
        assert!(pitch > 0.005, "the front lifted by {pitch} rad");
        assert!(plant.overloads.lift.episodes >= 1 && plant.overloads.lift.seconds > 0.05);
        // The GNSS reports it (within its ≈ 14 mrad noise at the default 1 cm).
        assert!(
            gnss_pitch > 0.5 * pitch,
            "GNSS pitch {gnss_pitch} vs {pitch}"
        );
    }
}
