//! The simulator process on the bus: in realtime it paces one step per millisecond; in
//! lockstep it advances exactly one step per actuator command and lands on the same state
//! as the same simulator stepped in-process with the same commands.

#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use exc_bus::{Bus, ServicePrefix};
use exc_can::excavator::{self, signal};
use exc_messages::{CanFrame, CanFrameBatch, channels};
use exc_plant::open_loop::Replay;
use exc_plant::simulator::{SimConfig, Simulator};
use exc_plant::trajectory::Trajectory;
use exc_system_tests::{Proc, binary, unique_prefix, workspace};

fn config_dir() -> std::path::PathBuf {
    workspace().join("config")
}

fn command_frame(config: &SimConfig, reference: [f64; 3], counter: u8) -> CanFrame {
    let values = [
        (signal::BOOM_ANGLE_REF, reference[0]),
        (signal::ARM_ANGLE_REF, reference[1]),
        (signal::BUCKET_ANGLE_REF, reference[2]),
        (signal::ENABLE, excavator::ENABLE_FOLLOW),
    ];
    config
        .dbc
        .encode(excavator::ACTUATOR_COMMAND, &values, counter)
        .unwrap()
}

fn references(config: &SimConfig) -> Replay {
    let trajectory = Trajectory::load(&config_dir().join("trajectories/flat.toml")).unwrap();
    Replay::new(&config.machine, &trajectory).unwrap()
}

#[test]
fn lockstep_steps_once_per_command_and_matches_the_in_process_simulator() {
    let prefix = unique_prefix("sim-lockstep");
    let config_path = config_dir();
    let mut sim = Proc::start(
        &binary("exc-sim"),
        &[
            "--clock",
            "lockstep",
            "--scenario",
            "flat-clay",
            "--config",
            config_path.to_str().unwrap(),
        ],
        &prefix,
    );
    let bus = Bus::with_prefix("test-commander", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let frames = bus.subscriber(&channels::CAN_FROM_MACHINE).unwrap();
    let truth = bus.subscriber(&channels::SIM_GROUND_TRUTH).unwrap();
    let mut commands = bus.publisher(&channels::CAN_TO_MACHINE).unwrap();

    let config = SimConfig::load(&config_dir(), "flat-clay", &[]).unwrap();
    let replay = references(&config);
    let mut local = Simulator::new(config.clone()).unwrap();
    let steps = 1500;
    let mut last_truth = None;
    let start = Instant::now();
    let mut k = 0;
    // The commander: answer every sensor batch with the command for that step. Before the
    // first batch arrives (the sim may still be starting) nothing is sent.
    while k < steps {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "lockstep stalled at step {k}"
        );
        let Some(batch) = frames.receive().unwrap() else {
            std::thread::sleep(Duration::from_micros(100));
            continue;
        };
        if batch.header.stamp_ns < k as u64 * 1_000_000 {
            continue; // a re-offer of a step already answered
        }
        assert_eq!(
            batch.header.stamp_ns,
            k as u64 * 1_000_000,
            "one step per command, none skipped"
        );
        let (reference, _) = replay.target(k);
        let mut command = CanFrameBatch::default();
        command
            .frames
            .push(command_frame(&config, reference.into(), (k % 16) as u8))
            .unwrap();
        commands.publish(command, batch.header.stamp_ns).unwrap();
        local.apply_commands(&command);
        local.step().unwrap();
        k += 1;
    }
    // Wait for the last step's truth.
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        if let Some(t) = truth.latest().unwrap() {
            last_truth = Some(t);
            if t.step == steps as u64 {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let remote = last_truth.expect("truth arrives");
    assert_eq!(remote.step, steps as u64);
    let mine = local.output().truth;
    assert_eq!(
        remote.joint_angle_rad, mine.joint_angle_rad,
        "same state bit for bit"
    );
    assert_eq!(remote.bucket_soil_kg, mine.bucket_soil_kg);
    assert!(
        mine.bucket_soil_kg > 100.0,
        "the cut has begun by {steps} ms"
    );
    sim.signal(libc::SIGTERM);
    assert!(
        sim.wait_for(Duration::from_secs(5))
            .expect("stops")
            .success()
    );
}

#[test]
fn realtime_paces_a_step_per_millisecond_with_clouds_at_10_hz() {
    let prefix = unique_prefix("sim-realtime");
    let config_path = config_dir();
    let mut sim = Proc::start(
        &binary("exc-sim"),
        &[
            "--scenario",
            "flat-clay",
            "--config",
            config_path.to_str().unwrap(),
        ],
        &prefix,
    );
    let bus = Bus::with_prefix("test-listener", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let frames = bus.subscriber(&channels::CAN_FROM_MACHINE).unwrap();
    let clouds = bus.cloud_subscriber(exc_bus::Replay::None).unwrap();
    let mut batches = Vec::new();
    let mut cloud_points = Vec::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(2) {
        while let Some(batch) = frames.receive().unwrap() {
            batches.push((batch.header.seq, batch.header.stamp_ns, batch.frames.len()));
        }
        while clouds
            .receive_with(|_, points| cloud_points.push(points.len()))
            .unwrap()
        {}
        std::thread::sleep(Duration::from_millis(5));
    }
    sim.signal(libc::SIGTERM);
    assert!(
        sim.wait_for(Duration::from_secs(5))
            .expect("stops")
            .success()
    );
    assert!(batches.len() > 500, "{} batches", batches.len());
    // The median step (consecutive steps only): VM pauses and a loaded machine stretch a
    // few steps, not the median; a millisecond-rounded timer would stretch every step by
    // ≈ 7 %.
    let mut steps_ms: Vec<f64> = batches
        .windows(2)
        .filter(|w| w[1].0 == w[0].0 + 1)
        .map(|w| (w[1].1 - w[0].1) as f64 / 1e6)
        .collect();
    assert!(steps_ms.len() > 250, "{} consecutive steps", steps_ms.len());
    steps_ms.sort_by(f64::total_cmp);
    let per_step_ms = steps_ms[steps_ms.len() / 2];
    assert!(
        (0.98..1.03).contains(&per_step_ms),
        "{per_step_ms} ms per step (median)"
    );
    assert!(
        batches.iter().all(|b| b.2 >= 7),
        "every step carries the 7 sensor frames"
    );
    assert!(
        cloud_points.len() >= 10,
        "{} clouds in 2 s",
        cloud_points.len()
    );
    assert!(cloud_points.iter().all(|n| *n > 100), "{cloud_points:?}");
}

#[test]
fn exc_sim_prints_the_cycle_json_and_records_what_the_process_set_would() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("cycle.mcap");
    let config_path = config_dir();
    let (status, stdout) = Proc::start_captured(
        &binary("exc"),
        &[
            "sim",
            "--scenario",
            "flat-clay",
            "--mode",
            "nominal",
            "--config",
            config_path.to_str().unwrap(),
            "--record",
            log.to_str().unwrap(),
            "--json",
        ],
        "unused",
    )
    .output(Duration::from_secs(120));
    assert!(status.success(), "{stdout}");
    let json: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let more = [
        "scenario",
        "mode",
        "seed",
        "halt_reason",
        "mass_balance_error",
        "wall_ms",
    ];
    for key in exc_system_tests::CYCLE_METRICS.iter().chain(&more) {
        assert!(json.get(key).is_some(), "missing {key}: {json}");
    }
    assert_eq!(json["scenario"], "flat-clay");
    assert_eq!(json["mode"], "nominal");
    assert!(json["payload_t"].as_f64().unwrap() > 1.0);
    // The controller's numbers are filled in closed loop.
    assert!(json["force_rmse_n"].as_f64().unwrap() > 0.0, "{json}");
    assert!(json["observer_rmse_n"].as_f64().unwrap() > 0.0, "{json}");
    assert!(json["mass_balance_error"].as_f64().unwrap() < 1e-6);

    let read = exc_record::read_log(&std::fs::read(&log).unwrap()).unwrap();
    assert_eq!(read.truncated, None);
    // One sample per step on every 1 kHz channel, from the start to the weighing point.
    let steps = read.topic("/can/from_machine").count();
    assert!(steps > 6000, "{steps} steps");
    for topic in [
        "/sim/ground_truth",
        "/machine_state",
        "/force_estimate",
        "/joint_command",
        "/can/to_machine",
    ] {
        assert_eq!(read.topic(topic).count(), steps, "{topic}");
    }
    assert!(read.topic("/lidar/points").count() >= 65);
    if let Some(python) = exc_system_tests::python_read(&log) {
        assert_eq!(
            python["topics"]["/lidar/points"]["schema"],
            "foxglove.PointCloud"
        );
    }
}

#[test]
fn exc_sim_refuses_unknown_keys_and_unreachable_paths_with_exit_code_2() {
    let config_path = config_dir();
    for (set, needle) in [
        ("soil.presett=sand", "soil.presett"),
        ("trajectory.depth_offset_m=-2.0", "unreachable"),
        ("soil.preset=peat", "peat"),
    ] {
        let output = std::process::Command::new(binary("exc"))
            .args([
                "sim",
                "--scenario",
                "flat-clay",
                "--config",
                config_path.to_str().unwrap(),
                "--set",
                set,
            ])
            .output()
            .unwrap();
        assert_eq!(output.status.code(), Some(2), "{set}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(needle), "{set}: {stderr}");
    }
}
