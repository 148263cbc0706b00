//! Whole open-loop cycles on the repository's scenarios: the plant conserves soil, a deep
//! cut through the buried pipe overloads while a shallow one does not, and bad input is
//! refused before anything runs.

#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use exc_plant::open_loop::{CycleReport, run_open_loop};
use exc_plant::simulator::SimConfig;
use exc_plant::trajectory::Trajectory;

fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

fn run(name: &str, sets: &[&str]) -> Result<CycleReport, String> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let config = SimConfig::load(&config_dir(), name, &sets).map_err(|e| e.to_string())?;
    let trajectory = Trajectory::load(
        &config_dir()
            .join("trajectories")
            .join(&config.scenario.trajectory.file),
    )
    .unwrap();
    run_open_loop(&config, &trajectory, false, |out| {
        let truth = &out.truth;
        assert!(truth.joint_angle_rad.iter().all(|v| v.is_finite()));
        assert!(truth.contact.force_x_n.is_finite() && truth.contact.force_z_n.is_finite());
    })
    .map_err(|e| e.to_string())
}

#[test]
fn every_scenario_runs_and_conserves_soil() {
    for name in exc_plant::scenario::SHIPPED {
        let report = run(name, &[]).unwrap();
        println!("{name}: {report:?}");
        assert!(
            report.payload_t > 0.5,
            "{name}: digs something ({report:?})"
        );
        assert!(
            report.mass_balance_error < 1e-6,
            "{name}: mass balance {}",
            report.mass_balance_error
        );
        assert!(
            report.max_depth_m > 0.1 && report.max_depth_m < 2.0,
            "{name}"
        );
        assert!(
            report.cycle_s > 3.0 && report.cycle_s <= 6.5 + 1e-9,
            "{name}"
        );
    }
}

#[test]
fn a_deep_cut_through_the_pipe_overloads_and_a_shallow_one_does_not() {
    let deep = run("buried-pipe", &[]).unwrap();
    let shallow = run("buried-pipe", &["trajectory.depth_offset_m=0.2"]).unwrap();
    let no_pipe = run("buried-pipe", &["obstacle.kind=none"]).unwrap();
    println!("deep {deep:?}\nshallow {shallow:?}\nno pipe {no_pipe:?}");
    assert!(
        deep.lift_events + deep.stall_events >= 1,
        "the deep cut lifts or stalls"
    );
    assert!(
        deep.peak_force_n > 300e3,
        "contact spike above the overload level"
    );
    assert_eq!(shallow.overload_events, 0);
    assert_eq!(no_pipe.overload_events, 0);
    assert!(deep.peak_force_n > 2.0 * no_pipe.peak_force_n);
}

#[test]
fn bad_input_is_refused_with_the_key() {
    let error = run("flat-clay", &["soil.densty=3"]).unwrap_err();
    assert!(error.contains("soil.densty"), "{error}");
    let error = run("flat-clay", &["terrain.slope_deg=95"]).unwrap_err();
    assert!(error.contains("terrain.slope_deg"), "{error}");
    let error = run("flat-clay", &["obstacle.kind=pipe", "obstacle.x_m=50"]).unwrap_err();
    assert!(error.contains("obstacle.x_m"), "{error}");
    // A path the arm cannot reach is refused before the cycle starts, naming the time.
    let error = run("flat-clay", &["trajectory.depth_offset_m=-2.0"]).unwrap_err();
    assert!(error.contains("unreachable at t ="), "{error}");
    let error = run("no-such-scenario", &[]).unwrap_err();
    assert!(
        error.contains("flat-clay"),
        "lists the known scenarios: {error}"
    );
}

/// The soil resists at its full FEE level and stays passive: a cut planned 0.4 m too deep
/// (wrong-terrain) overloads the machine but follows its path instead of plunging, and
/// the same path at the right depth does not overload.
#[test]
fn a_too_deep_cut_overloads_without_plunging() {
    let right = run("flat-clay", &[]).unwrap();
    let deep = run("wrong-terrain", &[]).unwrap();
    println!("right {right:?}\ndeep {deep:?}");
    assert_eq!(right.overload_events, 0);
    assert!(
        right.peak_force_n > 100e3,
        "FEE-level resistance at 0.45 m in clay"
    );
    assert!(deep.overload_events >= 1, "drag, lift or stall");
    assert!(
        deep.max_depth_m < 0.85 + 0.1,
        "no plunge below the 0.85 m path: {}",
        deep.max_depth_m
    );
}

#[test]
fn a_machine_whose_commands_stop_stops_after_the_command_timeout() {
    use exc_plant::simulator::{COMMAND_TIMEOUT_STEPS, Simulator};
    let config = SimConfig::load(&config_dir(), "flat-clay", &[]).unwrap();
    let dbc = config.dbc.clone();
    let mut sim = Simulator::new(config).unwrap();
    sim.set_lidar(false);
    let start = nalgebra::Vector3::from(sim.output().truth.joint_angle_rad);
    // Raise the boom 0.3 rad: commanded for 100 ms, then the commands stop.
    let target = start + nalgebra::Vector3::new(0.3, 0.0, 0.0);
    let commands = exc_plant::open_loop::CommandEncoder::new(&dbc).unwrap();
    for k in 0..100 {
        let frame = commands.follow(&target, k).unwrap();
        let mut batch = exc_messages::CanFrameBatch::default();
        batch.frames.push(frame).unwrap();
        sim.apply_commands(&batch);
        sim.step().unwrap();
    }
    let moving = sim.output().truth.joint_angle_rad[0];
    assert!(moving > start[0] + 0.01, "the boom follows while commanded");
    for _ in 0..COMMAND_TIMEOUT_STEPS + 1000 {
        sim.step().unwrap();
    }
    let truth = sim.output().truth;
    assert_eq!(sim.command_timeouts(), 1);
    // Held short of the target, at rest.
    assert!(truth.joint_angle_rad[0] < target[0] - 0.1, "{truth:?}");
    assert!(truth.joint_rate_rad_s[0].abs() < 0.01, "{truth:?}");
}

/// The bucket holds its struck volume plus the heap its medium stands in (DESIGN §8):
/// on the same taught flat cut, sand (cohesionless, 33°) spills at its limit, while clay
/// and gravel (2000 kg/m³ bank both) keep what the path sweeps, below their higher
/// limits; the limits follow the heaps: sticky clay > moist gravel > dry sand.
#[test]
fn clay_gravel_and_sand_fill_as_their_heaps_and_loose_densities_say() {
    let params = exc_model::MachineParams::load(config_dir().join("excavator.toml")).unwrap();
    let soils = exc_plant::soil::SoilPresets::load(&config_dir().join("soil.toml")).unwrap();
    let bucket = params.bucket;
    let limit_kg = |name: &str| {
        let soil = soils.get(name).unwrap();
        let heap = bucket.heap_volume_m3(soil.heap_angle_rad(bucket.width_m));
        (bucket.struck_capacity_m3() + heap) * soil.loose_density_kg_per_m3()
    };
    let rated = bucket.rated_load_kg;
    let (clay, gravel, sand) = (limit_kg("clay"), limit_kg("gravel"), limit_kg("sand"));
    println!(
        "limits: clay {:.0} %, gravel {:.0} %, sand {:.0} % of rated",
        100.0 * clay / rated,
        100.0 * gravel / rated,
        100.0 * sand / rated
    );
    assert!(clay > gravel && gravel > sand);
    assert!(
        clay >= 1.5 * rated,
        "the experts' band is reachable in clay"
    );
    assert!(gravel >= 1.2 * rated, "and in gravel");
    assert!(sand < rated, "dry sand runs off a heap at 33°");
    let payload_kg = |soil: &str| {
        let set = format!("soil.preset={soil}");
        run("flat-clay", &[&set]).unwrap().payload_t * 1000.0
    };
    let sand_payload = payload_kg("sand");
    assert!(
        (sand_payload - sand).abs() < 0.01 * sand,
        "{sand_payload} vs {sand}"
    );
    let (clay_payload, gravel_payload) = (payload_kg("clay"), payload_kg("gravel"));
    println!(
        "payloads: clay {clay_payload:.0}, gravel {gravel_payload:.0}, sand {sand_payload:.0} kg"
    );
    assert!(clay_payload < clay, "clay keeps what the path sweeps");
    assert!(gravel_payload <= gravel * 1.001);
    assert!(gravel_payload > 1.2 * sand_payload);
}
