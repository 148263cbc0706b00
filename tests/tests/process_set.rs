//! The process set digging in lockstep: simulator, sensor driver, controller, planner and
//! supervisor as separate processes over iceoryx2. The bucket follows the plan only while
//! the supervisor's lease is fresh; killing the controller halts the set and the driver
//! sends stop frames.

#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use exc_bus::{Bus, ServicePrefix};
use exc_can::excavator;
use exc_messages::{HaltReason, SupervisorState, channels};
use exc_system_tests::{Proc, binary, unique_prefix, workspace};

#[test]
fn the_set_digs_in_lockstep_and_halts_when_the_controller_dies() {
    let prefix = unique_prefix("set");
    let config = workspace().join("config");
    let config = config.to_str().unwrap();
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let truth = bus.subscriber(&channels::SIM_GROUND_TRUTH).unwrap();
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap();
    let to_machine = bus.subscriber(&channels::CAN_TO_MACHINE).unwrap();

    let lockstep = ["--config", config, "--clock", "lockstep"];
    let _supervisor = Proc::start(&binary("exc-supervisor"), &lockstep, &prefix);
    let _planner = Proc::start(&binary("exc-planner"), &["--config", config], &prefix);
    let controller = Proc::start(
        &binary("exc-controller"),
        &["--config", config, "--clock", "lockstep"],
        &prefix,
    );
    let _driver = Proc::start(
        &binary("exc-sensor-driver"),
        &["--config", config, "--clock", "lockstep"],
        &prefix,
    );
    let _sim = Proc::start(
        &binary("exc-sim"),
        &[
            "--config",
            config,
            "--clock",
            "lockstep",
            "--scenario",
            "flat-clay",
        ],
        &prefix,
    );

    // Dig until the tip has travelled 1 m toward the machine (the plan drags from 8.5 m).
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut start_x = None;
    let mut steps = 0u64;
    let mut first_step: Option<(u64, Instant)> = None;
    loop {
        assert!(
            Instant::now() < deadline,
            "the set did not dig ({steps} steps)"
        );
        let mut moved = false;
        while let Some(t) = truth.receive().unwrap() {
            steps = t.step;
            first_step.get_or_insert((t.step, Instant::now()));
            let x0 = *start_x.get_or_insert(t.tip.x_m);
            moved |= x0 - t.tip.x_m > 1.0;
        }
        if moved {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let status = statuses.latest().unwrap().unwrap();
    assert_eq!(status.state, SupervisorState::Enabled);
    let (step0, t0) = first_step.unwrap();
    let speed = (steps - step0) as f64 * 1e-3 / t0.elapsed().as_secs_f64();
    println!("dug 1 m in {steps} lockstep steps, {speed:.1}x real time across five processes");

    // Kill the controller: the supervisor halts (silent or dead), the lease stops, and the
    // driver's frames say stop.
    let killed = Instant::now();
    controller.signal(libc::SIGKILL);
    let halted = loop {
        assert!(
            killed.elapsed() < Duration::from_secs(10),
            "no halt after the kill"
        );
        if let Some(s) = statuses.latest().unwrap()
            && s.state == SupervisorState::Halted
        {
            break s;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let detected = killed.elapsed();
    assert!(
        matches!(
            halted.halt_reason,
            HaltReason::ProcessDead | HaltReason::ProcessSilent | HaltReason::StaleState
        ),
        "{:?}",
        halted.halt_reason
    );
    println!(
        "controller killed: {:?} ({}) after {:.0} ms",
        halted.halt_reason,
        halted.halt_detail.as_str(),
        detected.as_secs_f64() * 1e3
    );
    // The driver's frames now say stop (no lease, no command).
    std::thread::sleep(Duration::from_millis(50));
    let dbc = exc_can::Dbc::load(workspace().join("config/excavator.dbc")).unwrap();
    let batch = to_machine
        .latest()
        .unwrap()
        .expect("stop frames keep coming");
    let frame = batch.frames.as_slice()[0];
    let decoded = dbc.decode(&frame).unwrap();
    let enable = decoded.get(excavator::signal::ENABLE).unwrap();
    assert!(!excavator::is_enabled(enable), "enable = {enable}");
}

#[test]
fn the_driver_names_what_it_cannot_open() {
    let config = workspace().join("config");
    for (source, needle) in [
        ("socketcan:can0", "can0"),
        ("candump:/nonexistent/log.txt", "/nonexistent/log.txt"),
        ("serial:ttyS0", "--source serial:ttyS0"),
    ] {
        let output = std::process::Command::new(binary("exc-sensor-driver"))
            .args(["--config", config.to_str().unwrap(), "--source", source])
            .env(channels::PREFIX_ENV, unique_prefix("driver-open"))
            .output()
            .unwrap();
        assert_eq!(output.status.code(), Some(1), "{source}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(needle), "{source}: {stderr}");
    }
}

#[test]
fn the_driver_replays_a_candump_log_into_machine_state() {
    use exc_plant::simulator::{SimConfig, Simulator};
    // 300 ms of the simulator's sensor frames as a candump log.
    let config = SimConfig::load(&workspace().join("config"), "flat-clay", &[]).unwrap();
    let start = config.start;
    let mut sim = Simulator::new(config).unwrap();
    sim.set_lidar(false);
    let mut log = String::new();
    for k in 0..300u64 {
        let out = sim.step().unwrap().clone();
        for frame in out.frames.frames.as_slice() {
            let data: String = frame.data[..frame.len as usize]
                .iter()
                .map(|b| format!("{b:02X}"))
                .collect();
            log.push_str(&format!(
                "(1700000000.{:06}) can0 {:08X}#{data}\n",
                k * 1000,
                frame.id
            ));
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("machine.log");
    std::fs::write(&path, log).unwrap();

    let prefix = unique_prefix("driver-replay");
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let states = bus.subscriber(&channels::MACHINE_STATE).unwrap();
    let source = format!("candump:{}", path.display());
    let config = workspace().join("config");
    let mut driver = Proc::start(
        &binary("exc-sensor-driver"),
        &["--config", config.to_str().unwrap(), "--source", &source],
        &prefix,
    );
    // Read while the driver runs: its samples live in its own shared memory.
    let mut valid = 0;
    let mut last = None;
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        assert!(Instant::now() < deadline, "the replay never ended");
        while let Some(s) = states.receive().unwrap() {
            if s.valid.joints && s.valid.pressures {
                valid += 1;
            }
            last = Some(s);
        }
        if let Some(status) = driver.wait_for(Duration::from_millis(1)) {
            break status;
        }
    };
    assert!(status.success(), "{status:?}");
    assert!(valid >= 250, "{valid} valid states of 300");
    let last = last.unwrap();
    // The arm stays near its start posture in 0.3 s with no commands.
    for j in 0..3 {
        assert!(
            (last.joint_angle_rad[j] - start[j]).abs() < 0.05,
            "joint {j}: {} vs {}",
            last.joint_angle_rad[j],
            start[j]
        );
    }
}

/// Runs the lockstep set with `sim_sets` given to the simulator and returns the halt.
fn halt_with_sim_fault(name: &str, sim_sets: &[&str]) -> (exc_messages::SupervisorStatus, f64) {
    let prefix = unique_prefix(name);
    let config = workspace().join("config");
    let config = config.to_str().unwrap();
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap();
    let truth = bus.subscriber(&channels::SIM_GROUND_TRUTH).unwrap();
    let to_machine = bus.subscriber(&channels::CAN_TO_MACHINE).unwrap();
    let mut sim_args = vec!["--config", config, "--clock", "lockstep"];
    for set in sim_sets {
        sim_args.extend(["--set", set]);
    }
    let lockstep = ["--config", config, "--clock", "lockstep"];
    let _procs = [
        Proc::start(&binary("exc-supervisor"), &lockstep, &prefix),
        Proc::start(&binary("exc-planner"), &["--config", config], &prefix),
        Proc::start(
            &binary("exc-controller"),
            &["--config", config, "--clock", "lockstep"],
            &prefix,
        ),
        Proc::start(
            &binary("exc-sensor-driver"),
            &["--config", config, "--clock", "lockstep"],
            &prefix,
        ),
        Proc::start(&binary("exc-sim"), &sim_args, &prefix),
    ];
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut machine_s = 0.0;
    let halted = loop {
        assert!(Instant::now() < deadline, "{name}: no halt");
        while let Some(t) = truth.receive().unwrap() {
            machine_s = t.header.stamp_ns as f64 * 1e-9;
        }
        if let Some(s) = statuses.latest().unwrap()
            && s.state == SupervisorState::Halted
        {
            break s;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    std::thread::sleep(Duration::from_millis(50));
    let dbc = exc_can::Dbc::load(workspace().join("config/excavator.dbc")).unwrap();
    let batch = to_machine.latest().unwrap().expect("frames after the halt");
    let decoded = dbc.decode(&batch.frames.as_slice()[0]).unwrap();
    let enable = decoded.get(excavator::signal::ENABLE).unwrap();
    assert!(!excavator::is_enabled(enable), "{name}: enable = {enable}");
    println!(
        "{name}: {:?} ({}), machine time ≈ {machine_s:.3} s at the halt",
        halted.halt_reason,
        halted.halt_detail.as_str()
    );
    (halted, machine_s)
}

#[test]
fn corrupt_pressure_checksums_halt_as_invalid_data() {
    let (status, _) = halt_with_sim_fault("set-checksum", &["faults.checksum_from_s=0.5"]);
    assert_eq!(status.halt_reason, HaltReason::InvalidData);
    assert!(
        status.halt_detail.as_str().contains("pressure"),
        "{}",
        status.halt_detail.as_str()
    );
}

#[test]
fn silent_sensors_halt_as_invalid_data() {
    let (status, _) = halt_with_sim_fault("set-silence", &["faults.silence_from_s=0.5"]);
    assert_eq!(status.halt_reason, HaltReason::InvalidData);
}

/// Starts the lockstep set, lets it dig, SIGKILLs `victim`, and returns the halt and the
/// detection time.
fn kill_and_halt(victim: &str) -> (exc_messages::SupervisorStatus, Duration, u64) {
    let prefix = unique_prefix(&format!("kill-{victim}"));
    let config = workspace().join("config");
    let config = config.to_str().unwrap();
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap();
    let truth = bus.subscriber(&channels::SIM_GROUND_TRUTH).unwrap();
    let lockstep = ["--config", config, "--clock", "lockstep"];
    let procs = [
        (
            "supervisor",
            Proc::start(&binary("exc-supervisor"), &lockstep, &prefix),
        ),
        (
            "planner",
            Proc::start(&binary("exc-planner"), &["--config", config], &prefix),
        ),
        (
            "controller",
            Proc::start(&binary("exc-controller"), &lockstep, &prefix),
        ),
        (
            "sensor-driver",
            Proc::start(&binary("exc-sensor-driver"), &lockstep, &prefix),
        ),
        ("sim", Proc::start(&binary("exc-sim"), &lockstep, &prefix)),
    ];
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut step = 0;
    while step < 500 {
        assert!(Instant::now() < deadline, "{victim}: the set did not run");
        while let Some(t) = truth.receive().unwrap() {
            step = t.step;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let (_, proc) = procs.iter().find(|(n, _)| *n == victim).unwrap();
    let killed = Instant::now();
    proc.signal(libc::SIGKILL);
    let halted = loop {
        assert!(
            killed.elapsed() < Duration::from_secs(10),
            "{victim}: no halt"
        );
        if let Some(s) = statuses.latest().unwrap()
            && s.state == SupervisorState::Halted
        {
            break s;
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let detected = killed.elapsed();
    // Safe state: the machine no longer follows — in lockstep it is not stepped on.
    std::thread::sleep(Duration::from_millis(100));
    while let Some(t) = truth.receive().unwrap() {
        step = t.step;
    }
    println!(
        "kill -9 {victim}: {:?} ({}) after {:.0} ms, machine at step {step}",
        halted.halt_reason,
        halted.halt_detail.as_str(),
        detected.as_secs_f64() * 1e3
    );
    (halted, detected, step)
}

#[test]
fn killing_the_planner_or_the_driver_halts_the_set() {
    let (status, detected, _) = kill_and_halt("planner");
    assert_eq!(status.halt_reason, HaltReason::ProcessDead);
    assert_eq!(status.halt_detail.as_str(), "planner");
    // The pid check runs every 100 ms.
    assert!(detected < Duration::from_millis(500), "{detected:?}");
    // Without the driver the state stream stops: the 20 ms stale-state deadline usually
    // fires before the next pid check.
    let (status, detected, _) = kill_and_halt("sensor-driver");
    assert!(
        matches!(
            status.halt_reason,
            HaltReason::StaleState | HaltReason::ProcessDead
        ),
        "{:?}",
        status.halt_reason
    );
    assert!(detected < Duration::from_millis(500), "{detected:?}");
}
