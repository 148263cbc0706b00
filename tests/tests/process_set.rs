//! The process set digging in lockstep: simulator, sensor driver, controller, planner and
//! supervisor as separate processes over iceoryx2. The bucket follows the plan only while
//! the supervisor's lease is fresh; killing the controller halts the set and the driver
//! sends stop frames.

#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use exc_bus::{Bus, ServicePrefix};
use exc_can::excavator;
use exc_messages::{HaltReason, SupervisorState, channels};
use exc_system_tests::{Proc, binary, taught_plan, unique_prefix, workspace};

/// The fault tests assert detection times in milliseconds: each runs with no other set
/// of this binary beside it (the others may share the machine with each other).
static MACHINE: std::sync::RwLock<()> = std::sync::RwLock::new(());

fn timed() -> std::sync::RwLockWriteGuard<'static, ()> {
    MACHINE
        .write()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn untimed() -> std::sync::RwLockReadGuard<'static, ()> {
    MACHINE
        .read()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

#[test]
fn the_set_digs_in_lockstep_and_halts_when_the_controller_dies() {
    let _alone = timed();
    let prefix = unique_prefix("set");
    let config = workspace().join("config");
    let config = config.to_str().unwrap();
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let truth = bus.subscriber(&channels::SIM_GROUND_TRUTH).unwrap();
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap();
    let to_machine = bus.subscriber(&channels::CAN_TO_MACHINE).unwrap();

    let lockstep = ["--config", config, "--clock", "lockstep"];
    let _supervisor = Proc::start(&binary("exc-supervisor"), &lockstep, &prefix);
    let _planner = Proc::start(
        &binary("exc-planner"),
        &["--config", config, "--taught-plan", taught_plan()],
        &prefix,
    );
    let controller = Proc::start(
        &binary("exc-controller"),
        &[
            "--config",
            config,
            "--clock",
            "lockstep",
            "--taught-pattern",
        ],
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
    while to_machine.receive().unwrap().is_some() {}
    let killed = Instant::now();
    controller.signal(libc::SIGKILL);
    let (halted, detected, safe) = halt_and_stop(&statuses, &to_machine, killed, true);
    let safe = safe.unwrap();
    let deadline = death_deadline();
    assert!(
        detected <= deadline && safe <= deadline,
        "{detected:?}, {safe:?}"
    );
    assert_eq!(halted.halt_reason, HaltReason::ProcessDead);
    assert_eq!(halted.halt_detail.as_str(), "controller");
    println!(
        "kill -9 controller: {:?} ({}) detected after {:.0} ms, stop frame to the machine \
         after {:.0} ms",
        halted.halt_reason,
        halted.halt_detail.as_str(),
        detected.as_secs_f64() * 1e3,
        safe.as_secs_f64() * 1e3
    );
    // The last frame the machine got says stop; without a controller nothing answers the
    // next steps, so in lockstep the machine is not stepped on.
    std::thread::sleep(Duration::from_millis(50));
    let dbc = exc_can::Dbc::load(workspace().join("config/excavator.dbc")).unwrap();
    while let Some(batch) = to_machine.receive().unwrap() {
        assert!(is_stop(&dbc, &batch), "a frame after the halt follows");
    }
}

#[test]
fn the_driver_names_what_it_cannot_open() {
    let _shared = untimed();
    let config = workspace().join("config");
    // Issue 13: a log of CAN FD frames only (or an empty one) replayed as 0 states, exit 0.
    let dir = tempfile::tempdir().unwrap();
    let fd_only = dir.path().join("fd-only.log");
    std::fs::write(&fd_only, "(1700000000.001300) can0 123##1AABBCC\n").unwrap();
    let fd_only = format!("candump:{}", fd_only.display());
    for (source, needle) in [
        ("socketcan:can0", "can0"),
        ("candump:/nonexistent/log.txt", "/nonexistent/log.txt"),
        ("serial:ttyS0", "--source serial:ttyS0"),
        (
            fd_only.as_str(),
            "no classic CAN data frame in 1 lines (1 CAN FD",
        ),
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
    let _shared = untimed();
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

/// Waits, from a fault at `since`, for the supervisor's halt and (with `stop_expected`) the
/// first stop frame to the machine; returns the halt, its detection time and the time to
/// that safe state (wall clock).
fn halt_and_stop(
    statuses: &exc_bus::Subscriber<exc_messages::SupervisorStatus>,
    to_machine: &exc_bus::Subscriber<exc_messages::CanFrameBatch>,
    since: Instant,
    stop_expected: bool,
) -> (exc_messages::SupervisorStatus, Duration, Option<Duration>) {
    let dbc = exc_can::Dbc::load(workspace().join("config/excavator.dbc")).unwrap();
    let (mut halted, mut safe) = (None, None);
    while halted.is_none() || (stop_expected && safe.is_none()) {
        assert!(
            since.elapsed() < Duration::from_secs(10),
            "no halt and stop"
        );
        while let Some(batch) = to_machine.receive().unwrap() {
            if safe.is_none() && is_stop(&dbc, &batch) {
                safe = Some(since.elapsed());
            }
        }
        if halted.is_none()
            && let Some(s) = statuses.latest().unwrap()
            && s.state == SupervisorState::Halted
        {
            halted = Some((s, since.elapsed()));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let (status, detected) = halted.unwrap();
    (status, detected, safe)
}

/// Whether a batch to the machine carries a stop frame.
fn is_stop(dbc: &exc_can::Dbc, batch: &exc_messages::CanFrameBatch) -> bool {
    batch.frames.as_slice().iter().any(|frame| {
        let decoded = dbc.decode(frame).unwrap();
        !excavator::is_enabled(decoded.get(excavator::signal::ENABLE).unwrap())
    })
}

/// Runs the lockstep set with a sensor fault from machine time `fault_s` (`faults.KEY`
/// of the scenario) and returns the halt and the machine time from the fault to the
/// first stop frame sent to the machine (the safe state).
fn halt_with_sim_fault(
    name: &str,
    fault_key: &str,
    fault_s: f64,
) -> (exc_messages::SupervisorStatus, f64) {
    let prefix = unique_prefix(name);
    let config = workspace().join("config");
    let config = config.to_str().unwrap();
    let dbc = exc_can::Dbc::load(workspace().join("config/excavator.dbc")).unwrap();
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap();
    let to_machine = bus.subscriber(&channels::CAN_TO_MACHINE).unwrap();
    let fault = format!("faults.{fault_key}={fault_s}");
    let _procs = start_set_with(&prefix, config, &[], &["--set", &fault]);
    let deadline = Instant::now() + Duration::from_secs(60);
    let (mut halted, mut safe_s) = (None, None);
    while halted.is_none() || safe_s.is_none() {
        assert!(Instant::now() < deadline, "{name}: no halt and stop");
        while let Some(batch) = to_machine.receive().unwrap() {
            let at_s = batch.header.stamp_ns as f64 * 1e-9;
            if safe_s.is_none() && at_s >= fault_s && is_stop(&dbc, &batch) {
                safe_s = Some(at_s - fault_s);
            }
        }
        if let Some(s) = statuses.latest().unwrap()
            && s.state == SupervisorState::Halted
        {
            halted.get_or_insert(s);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let (halted, safe_s) = (halted.unwrap(), safe_s.unwrap());
    // Stop frames keep coming for the steps after.
    std::thread::sleep(Duration::from_millis(50));
    let batch = to_machine.latest().unwrap().expect("frames after the halt");
    assert!(
        is_stop(&dbc, &batch),
        "{name}: a frame after the halt follows"
    );
    println!(
        "{name}: {:?} ({}); safe state (stop frame to the machine) {:.1} ms of machine time \
         after the fault",
        halted.halt_reason,
        halted.halt_detail.as_str(),
        safe_s * 1e3
    );
    (halted, safe_s)
}

#[test]
fn corrupt_pressure_checksums_halt_as_invalid_data() {
    let _alone = timed();
    let (status, safe_s) = halt_with_sim_fault("set-checksum", "checksum_from_s", 0.5);
    assert_eq!(status.halt_reason, HaltReason::InvalidData);
    assert!(
        status.halt_detail.as_str().contains("pressure"),
        "{}",
        status.halt_detail.as_str()
    );
    assert!(safe_s < SENSOR_FAULT_TO_SAFE_S, "{safe_s}");
}

/// Machine time within which a sensor fault ends in stop frames: the decoder's error
/// window and the supervisor's 5 ms invalid-data tolerance are ≈ 20 ms together
/// (measured 16–22 ms); a step or two of the exchange on top.
const SENSOR_FAULT_TO_SAFE_S: f64 = 0.05;

#[test]
fn out_of_sequence_imu_counters_halt_as_invalid_data() {
    let _alone = timed();
    let (status, safe_s) = halt_with_sim_fault("set-counter", "counter_skip_from_s", 0.5);
    assert_eq!(status.halt_reason, HaltReason::InvalidData);
    assert!(
        status.halt_detail.as_str().contains("joint"),
        "{}",
        status.halt_detail.as_str()
    );
    assert!(safe_s < SENSOR_FAULT_TO_SAFE_S, "{safe_s}");
}

#[test]
fn silent_sensors_halt_as_invalid_data() {
    let _alone = timed();
    let (status, safe_s) = halt_with_sim_fault("set-silence", "silence_from_s", 0.5);
    assert_eq!(status.halt_reason, HaltReason::InvalidData);
    assert!(safe_s < SENSOR_FAULT_TO_SAFE_S, "{safe_s}");
}

/// The shipped supervisor's lease (`lease_ns`, 10 ms): the deadline a critical process's
/// death is answered within — noticed (a pidfd event), the set halted and a stop frame on
/// the bus — as fast as a lapsed lease would stop the machine.
fn death_deadline() -> Duration {
    let text = std::fs::read_to_string(workspace().join("config/supervisor.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let lease_ns = table["lease_ns"].as_integer().unwrap();
    Duration::from_nanos(u64::try_from(lease_ns).unwrap())
}

/// Starts the lockstep set, lets it dig, SIGKILLs `victim`, prints and checks the times
/// to the halt and the stop frame, and returns the halt.
fn kill_and_halt(victim: &str) -> exc_messages::SupervisorStatus {
    let prefix = unique_prefix(&format!("kill-{victim}"));
    let config = workspace().join("config");
    let config = config.to_str().unwrap();
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap();
    let truth = bus.subscriber(&channels::SIM_GROUND_TRUTH).unwrap();
    let to_machine = bus.subscriber(&channels::CAN_TO_MACHINE).unwrap();
    let lockstep = ["--config", config, "--clock", "lockstep"];
    let controller = [&lockstep[..], &["--taught-pattern"]].concat();
    let procs = [
        (
            "supervisor",
            Proc::start(&binary("exc-supervisor"), &lockstep, &prefix),
        ),
        (
            "planner",
            Proc::start(
                &binary("exc-planner"),
                &["--config", config, "--taught-plan", taught_plan()],
                &prefix,
            ),
        ),
        (
            "controller",
            Proc::start(&binary("exc-controller"), &controller, &prefix),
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
    while to_machine.receive().unwrap().is_some() {}
    let killed = Instant::now();
    proc.signal(libc::SIGKILL);
    // Without the driver nothing reaches the machine: in lockstep it is not stepped on
    // (a real machine's valve controller stops on the missing commands).
    let driverless = victim == "sensor-driver";
    let (halted, detected, safe) = halt_and_stop(&statuses, &to_machine, killed, !driverless);
    std::thread::sleep(Duration::from_millis(100));
    while let Some(t) = truth.receive().unwrap() {
        step = t.step;
    }
    let safe_text = match safe {
        Some(t) => format!(
            "stop frame to the machine after {:.0} ms",
            t.as_secs_f64() * 1e3
        ),
        None => "no frames: the machine is not stepped".to_owned(),
    };
    println!(
        "kill -9 {victim}: {:?} ({}) detected after {:.0} ms, {safe_text}; machine at step {step}",
        halted.halt_reason,
        halted.halt_detail.as_str(),
        detected.as_secs_f64() * 1e3
    );
    let deadline = death_deadline();
    assert!(
        detected <= deadline,
        "{victim}: detected after {detected:?}"
    );
    if !driverless {
        let safe = safe.unwrap();
        assert!(safe <= deadline, "{victim}: stop frame after {safe:?}");
    }
    halted
}

#[test]
fn killing_the_planner_or_the_driver_halts_the_set() {
    let _alone = timed();
    // Deaths are kernel events (pidfd): each is noticed before any deadline runs out, and
    // named (kill_and_halt asserts the times against the lease).
    for victim in ["planner", "sensor-driver"] {
        let status = kill_and_halt(victim);
        assert_eq!(status.halt_reason, HaltReason::ProcessDead, "{victim}");
        assert_eq!(status.halt_detail.as_str(), victim);
    }
}

/// The lockstep set (supervisor, planner, controller, driver, simulator) on `config`, the
/// planner serving the taught path (these tests are about faults, not about plans; the
/// learned planner's set is `exc run`'s, tests/tests/system/run.rs).
fn start_set(prefix: &str, config: &str) -> Vec<Proc> {
    start_set_with(prefix, config, &[], &[])
}

/// [`start_set`] with extra arguments for the planner and the simulator.
fn start_set_with(prefix: &str, config: &str, planner: &[&str], sim: &[&str]) -> Vec<Proc> {
    let lockstep = ["--config", config, "--clock", "lockstep"];
    let planner_args = [
        &["--config", config, "--taught-plan", taught_plan()][..],
        planner,
    ]
    .concat();
    let controller = [&lockstep[..], &["--taught-pattern"]].concat();
    let sim_args = [&lockstep[..], sim].concat();
    vec![
        Proc::start(&binary("exc-supervisor"), &lockstep, prefix),
        Proc::start(&binary("exc-planner"), &planner_args, prefix),
        Proc::start(&binary("exc-controller"), &controller, prefix),
        Proc::start(&binary("exc-sensor-driver"), &lockstep, prefix),
        Proc::start(&binary("exc-sim"), &sim_args, prefix),
    ]
}

/// A copy of the shipped configuration with `supervisor.toml`'s `from` replaced by `to`.
fn config_with(dir: &std::path::Path, from: &str, to: &str) -> String {
    let shipped = workspace().join("config");
    let copy = dir.join("config");
    copy_dir(&shipped, &copy);
    let path = copy.join("supervisor.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(from), "{from}");
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    copy.to_str().unwrap().to_owned()
}

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn an_estimated_force_over_the_limit_stops_the_machine_at_the_next_step() {
    let _alone = timed();
    // The shipped limit (300 kN) is above this cycle's estimate (≈ 143 kN peak): 100 kN.
    let dir = tempfile::tempdir().unwrap();
    let config = config_with(
        dir.path(),
        "force_limit_n = 300000.0",
        "force_limit_n = 100000.0",
    );
    let prefix = unique_prefix("set-force");
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap();
    let estimates = bus.subscriber(&channels::FORCE_ESTIMATE).unwrap();
    let to_machine = bus.subscriber(&channels::CAN_TO_MACHINE).unwrap();
    let dbc = exc_can::Dbc::load(workspace().join("config/excavator.dbc")).unwrap();
    let _set = start_set(&prefix, &config);
    let deadline = Instant::now() + Duration::from_secs(60);
    let (mut crossed_ns, mut stop_ns, mut halted) = (None, None, None);
    while halted.is_none() || stop_ns.is_none() {
        assert!(Instant::now() < deadline, "no force halt");
        while let Some(e) = estimates.receive().unwrap() {
            if crossed_ns.is_none() && e.valid && e.force_norm_n > 100e3 {
                crossed_ns = Some(e.header.stamp_ns);
            }
        }
        while let Some(batch) = to_machine.receive().unwrap() {
            if let Some(c) = crossed_ns
                && stop_ns.is_none()
                && batch.header.stamp_ns >= c
                && is_stop(&dbc, &batch)
            {
                stop_ns = Some(batch.header.stamp_ns);
            }
        }
        if let Some(s) = statuses.latest().unwrap()
            && s.state == SupervisorState::Halted
        {
            halted.get_or_insert(s);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let halted = halted.unwrap();
    assert_eq!(halted.halt_reason, HaltReason::ForceOverload);
    let (crossed, stop) = (crossed_ns.unwrap(), stop_ns.unwrap());
    // The estimate over the limit answers step k, and so does the first stop frame: in
    // lockstep the driver follows a step only under a lease judged on its estimate.
    let steps = (stop - crossed) / 1_000_000;
    println!(
        "force over the limit: {:?} ({}); stop frame {steps} step(s) after the estimate crossed",
        halted.halt_reason,
        halted.halt_detail.as_str()
    );
    assert_eq!(steps, 0, "{steps} steps");
}

#[test]
fn exc_reset_clears_a_halt_and_the_machine_follows_again() {
    let _shared = untimed();
    let prefix = unique_prefix("set-reset");
    let config = workspace().join("config");
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap();
    let to_machine = bus.subscriber(&channels::CAN_TO_MACHINE).unwrap();
    let states = bus.subscriber(&channels::MACHINE_STATE).unwrap();
    let mut requests = bus.publisher(&channels::SUPERVISOR_REQUEST).unwrap();
    let dbc = exc_can::Dbc::load(workspace().join("config/excavator.dbc")).unwrap();
    let _set = start_set(&prefix, config.to_str().unwrap());
    // The newest status (statuses come every 10 ms; `latest` takes what is waiting).
    let last = std::cell::Cell::new(None);
    let status = || {
        if let Some(s) = statuses.latest().unwrap() {
            last.set(Some(s));
        }
        last.get()
    };
    let state = || status().map(|s: exc_messages::SupervisorStatus| s.state);
    let wait = |what: &str, done: &dyn Fn() -> bool| {
        let deadline = Instant::now() + Duration::from_secs(30);
        while !done() {
            assert!(Instant::now() < deadline, "never {what}");
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    wait("enabled", &|| state() == Some(SupervisorState::Enabled));
    // An operator's stop: halted, stop frames.
    let stop = exc_messages::SupervisorRequest {
        action: exc_messages::SupervisorAction::Stop,
        detail: exc_messages::Name::new("test"),
        ..Default::default()
    };
    while state() != Some(SupervisorState::Halted) {
        requests.publish(stop, 0).unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    let halted = status().unwrap();
    assert_eq!(halted.halt_reason, HaltReason::Requested);
    assert!(halted.halt_detail.as_str().contains("test"));
    // Latched: still halted a while later.
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(state(), Some(SupervisorState::Halted));
    // exc reset clears it; the supervisor re-enables and the machine follows again.
    let output = std::process::Command::new(binary("exc"))
        .args(["reset"])
        .env(channels::PREFIX_ENV, &prefix)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(stdout.starts_with("reset: the supervisor is "), "{stdout}");
    wait("enabled again", &|| {
        state() == Some(SupervisorState::Enabled)
    });
    while to_machine.receive().unwrap().is_some() {}
    let followed = std::cell::Cell::new(None);
    wait("following again", &|| {
        let batch = to_machine.receive().unwrap();
        if let Some(batch) = batch.filter(|b| !is_stop(&dbc, b)) {
            followed.set(Some(batch));
        }
        followed.get().is_some()
    });
    // The controller started over from where the machine stood (issue 13: it followed
    // the plan from wherever its time had run on to during the halt): the first followed
    // reference is at the measured angles.
    let batch = followed.get().unwrap();
    let decoded = dbc.decode(&batch.frames.as_slice()[0]).unwrap();
    let refs = excavator::signal::JOINT_ANGLE_REFS.map(|s| decoded.get(s).unwrap());
    let measured = states.latest().unwrap().unwrap().joint_angle_rad;
    for (r, m) in refs.iter().zip(measured) {
        assert!(
            (r - m).abs() < 0.05,
            "reference {refs:?} vs measured {measured:?}"
        );
    }
    // A second reset has nothing to clear.
    let output = std::process::Command::new(binary("exc"))
        .args(["reset"])
        .env(channels::PREFIX_ENV, &prefix)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&output.stdout).starts_with("not halted"));
}

#[test]
fn a_killed_recorder_stops_nothing_and_its_log_keeps_the_run_up_to_the_kill() {
    let _shared = untimed();
    let prefix = unique_prefix("set-recorder");
    let config = workspace().join("config");
    let dir = tempfile::tempdir().unwrap();
    let (killed_log, fixed) = (
        dir.path().join("killed.mcap"),
        dir.path().join("fixed.mcap"),
    );
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap();
    let truth = bus.subscriber(&channels::SIM_GROUND_TRUTH).unwrap();
    let mut requests = bus.publisher(&channels::SUPERVISOR_REQUEST).unwrap();
    let record = |out: &std::path::Path| {
        let recorder = Proc::start(
            &binary("exc-recorder"),
            &["--out", out.to_str().unwrap(), "--flush-ms", "200"],
            &prefix,
        );
        assert!(exc_system_tests::eventually(
            Duration::from_secs(10),
            || out.exists()
        ));
        recorder
    };
    let recorder = record(&killed_log);
    let _set = start_set(&prefix, config.to_str().unwrap());
    let step_now = |at_least: u64| {
        let deadline = Instant::now() + Duration::from_secs(60);
        let mut step = 0;
        while step < at_least {
            assert!(Instant::now() < deadline, "the machine stopped at {step}");
            while let Some(t) = truth.receive().unwrap() {
                step = t.step;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        step
    };
    let before = step_now(1000);
    recorder.signal(libc::SIGKILL);
    // The recorder is not critical: the set digs on, enabled.
    let after = step_now(before + 1000);
    let status = statuses.latest().unwrap();
    assert!(
        status.is_none_or(|s| s.state == SupervisorState::Enabled),
        "{status:?}"
    );
    println!("kill -9 recorder: no halt; the machine went on from step {before} to {after}");
    let output = std::process::Command::new(binary("exc"))
        .args(["recover"])
        .args([&killed_log, &fixed])
        .output()
        .unwrap();
    assert!(output.status.success(), "{output:?}");
    let read = exc_record::read_log(&std::fs::read(&fixed).unwrap()).unwrap();
    let states = read.topic("/machine_state").count();
    // Flushed every 200 ms: at most that much is lost of the ≥ 1000 steps before the kill.
    assert!(states > 500, "{states} states recovered");
    assert!(read.topic("/supervisor/status").count() > 0);

    // A halt, recorded by a new recorder, is in its log with its reason.
    let mut recorder = record(&dir.path().join("halt.mcap"));
    std::thread::sleep(Duration::from_millis(300));
    let stop = exc_messages::SupervisorRequest {
        action: exc_messages::SupervisorAction::Stop,
        detail: exc_messages::Name::new("test"),
        ..Default::default()
    };
    let deadline = Instant::now() + Duration::from_secs(10);
    while statuses
        .latest()
        .unwrap()
        .is_none_or(|s| s.state != SupervisorState::Halted)
    {
        assert!(Instant::now() < deadline, "no halt");
        requests.publish(stop, 0).unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    recorder.signal(libc::SIGTERM);
    recorder
        .wait_for(Duration::from_secs(10))
        .expect("recorder ends");
    let read = exc_record::read_log(&std::fs::read(dir.path().join("halt.mcap")).unwrap()).unwrap();
    assert_eq!(read.truncated, None);
    let halted = read
        .topic("/supervisor/status")
        .find(|m| m.json["state"] == "halted")
        .expect("the halt is in the log");
    assert_eq!(halted.json["halt_reason"], "requested");
    assert!(
        halted.json["halt_detail"]
            .as_str()
            .unwrap()
            .contains("test")
    );
}

#[test]
fn the_lidar_features_process_fits_every_scan_of_the_simulator() {
    let _shared = untimed();
    let prefix = unique_prefix("lidar");
    let config = workspace().join("config");
    let config = config.to_str().unwrap();
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let features = bus.subscriber(&channels::TERRAIN_FEATURES).unwrap();
    let _features = Proc::start(
        &binary("exc-lidar-features"),
        &["--config", config],
        &prefix,
    );
    // Flat ground, in real time: scans at 10 Hz, the arm holding still.
    let _sim = Proc::start(
        &binary("exc-sim"),
        &["--config", config, "--scenario", "flat-clay"],
        &prefix,
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut seen = Vec::new();
    while seen.len() < 5 {
        assert!(Instant::now() < deadline, "{} features", seen.len());
        while let Some(f) = features.receive().unwrap() {
            seen.push(f);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    for f in &seen {
        assert!(f.valid, "{}", f.invalid_reason.as_str());
        assert!(f.points_used > 500, "{f:?}");
        assert!(f.slope_rad.to_degrees().abs() < 1.0, "{f:?}");
        assert_eq!(f.max_depth_m, 0.0, "{f:?}");
    }
    // One feature per scan, in order.
    let seqs: Vec<u64> = seen.iter().map(|f| f.scan_seq).collect();
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{seqs:?}");
    println!(
        "slope {:.1}°, depth {:.2} m, rms {:.3} m",
        seen[0].slope_rad.to_degrees(),
        seen[0].max_depth_m,
        seen[0].fit_rms_m
    );
}

#[test]
fn the_planner_stops_lowering_the_plan_at_its_depth_limit() {
    let _shared = untimed();
    let prefix = unique_prefix("set-depth");
    let config = workspace().join("config");
    let config = config.to_str().unwrap();
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let plans = bus.subscriber(&channels::NOMINAL_PLAN).unwrap();
    let controller_statuses = bus.subscriber(&channels::CONTROLLER_STATUS).unwrap();
    // The first cut goes ≈ 0.4 m down; the limit is 0.1 m.
    let _set = start_set_with(&prefix, config, &["--max-lowering-m", "0.1"], &[]);
    let deadline = Instant::now() + Duration::from_secs(90);
    let refused = loop {
        assert!(Instant::now() < deadline, "no plan for cycle 1");
        if let Some(plan) = std::iter::from_fn(|| plans.receive().unwrap()).find(|p| p.cycle == 1) {
            break plan;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(!refused.valid);
    assert!(
        refused.invalid_reason.as_str().contains("limit 0.10 m"),
        "{}",
        refused.invalid_reason.as_str()
    );
    // The controller does not start it: it stays done with cycle 0, over the truck.
    std::thread::sleep(Duration::from_millis(300));
    let last = std::iter::from_fn(|| controller_statuses.receive().unwrap())
        .last()
        .unwrap();
    assert_eq!(
        (last.cycle, last.phase),
        (0, exc_messages::CyclePhase::Done)
    );
}

/// The set on the wall clock, as `exc run` starts it by default.
fn start_realtime_set(prefix: &str, config: &str) -> Vec<Proc> {
    let realtime = ["--config", config, "--clock", "realtime"];
    let controller = [&realtime[..], &["--taught-pattern"]].concat();
    let sim = [&realtime[..], &["--scenario", "flat-clay"]].concat();
    vec![
        Proc::start(&binary("exc-supervisor"), &realtime, prefix),
        Proc::start(
            &binary("exc-planner"),
            &["--config", config, "--taught-plan", taught_plan()],
            prefix,
        ),
        Proc::start(&binary("exc-controller"), &controller, prefix),
        Proc::start(&binary("exc-sensor-driver"), &realtime, prefix),
        Proc::start(&binary("exc-sim"), &sim, prefix),
    ]
}

#[test]
fn a_frozen_controllers_backlog_is_not_followed_and_a_frozen_supervisor_says_so() {
    let _alone = timed();
    // Issue 13, findings 4 and 5: after SIGSTOP of the controller for 200 ms the driver
    // followed 197 enabled frames answering states up to 200 ms old; a supervisor
    // stopped for 200 ms halted with "stale_state (200.8 ms old)".
    let prefix = unique_prefix("freeze");
    let config = workspace().join("config");
    let config = config.to_str().unwrap();
    let dbc = exc_can::Dbc::load(workspace().join("config/excavator.dbc")).unwrap();
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap();
    let controller_status = bus.subscriber(&channels::CONTROLLER_STATUS).unwrap();
    let to_machine = bus.subscriber(&channels::CAN_TO_MACHINE).unwrap();
    let procs = start_realtime_set(&prefix, config);
    let (supervisor, controller) = (&procs[0], &procs[2]);
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        assert!(Instant::now() < deadline, "the set did not start digging");
        if let Some(s) = controller_status.latest().unwrap()
            && s.phase == exc_messages::CyclePhase::Digging
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    controller.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(200));
    while to_machine.receive().unwrap().is_some() {}
    let resumed_ns = exc_bus::monotonic_ns();
    controller.signal(libc::SIGCONT);
    let (mut followed, mut stale_followed) = (0, 0);
    let watch = Instant::now();
    while watch.elapsed() < Duration::from_millis(300) {
        while let Some(batch) = to_machine.receive().unwrap() {
            if !is_stop(&dbc, &batch) {
                followed += 1;
                // The frame carries the stamp of the state its command answers.
                if batch.header.stamp_ns + 3_000_000 < resumed_ns {
                    stale_followed += 1;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    println!("after a 200 ms freeze: {followed} frames followed, {stale_followed} on old states");
    assert_eq!(
        stale_followed, 0,
        "frames followed on states from the freeze"
    );
    assert!(
        followed > 50,
        "the machine follows again after the freeze: {followed}"
    );
    let status = statuses.latest().unwrap().unwrap();
    assert_eq!(status.state, SupervisorState::Enabled, "{status:?}");

    supervisor.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(200));
    let resumed = Instant::now();
    supervisor.signal(libc::SIGCONT);
    let (halted, detected, _) = halt_and_stop(&statuses, &to_machine, resumed, true);
    println!(
        "a supervisor stopped for 200 ms: {:?} ({}) after {:.1} ms",
        halted.halt_reason,
        halted.halt_detail.as_str(),
        detected.as_secs_f64() * 1e3
    );
    assert_eq!(halted.halt_reason, HaltReason::SupervisorOverrun);
}

#[test]
fn a_second_writer_with_the_sets_prefix_is_refused_and_the_set_digs_on() {
    let _shared = untimed();
    // Issue 13, finding 6: `EXC_PREFIX=<set> exc-demo-publisher` published 976 forged
    // machine states in a second; the controller used them and nothing halted.
    let prefix = unique_prefix("forge");
    let config = workspace().join("config");
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap();
    let states = bus.subscriber(&channels::MACHINE_STATE).unwrap();
    let _set = start_set(&prefix, config.to_str().unwrap());
    let deadline = Instant::now() + Duration::from_secs(60);
    while statuses
        .latest()
        .unwrap()
        .is_none_or(|s| s.state != SupervisorState::Enabled)
    {
        assert!(Instant::now() < deadline, "the set did not start");
        std::thread::sleep(Duration::from_millis(10));
    }
    let output = std::process::Command::new(binary("exc-demo-publisher"))
        .args(["--rate-hz", "1000", "--count", "1000"])
        .env(channels::PREFIX_ENV, &prefix)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "the forger ran: {stderr}");
    assert!(stderr.contains("already has its writer"), "{stderr}");
    // Every state on the channel is the driver's, and the set is still enabled.
    std::thread::sleep(Duration::from_millis(200));
    let mut count = 0;
    while let Some(state) = states.receive().unwrap() {
        assert_eq!(state.header.source.as_str(), "sensor-driver");
        count += 1;
    }
    assert!(count > 0);
    let status = statuses.latest().unwrap().unwrap();
    assert_eq!(status.state, SupervisorState::Enabled, "{status:?}");
}
