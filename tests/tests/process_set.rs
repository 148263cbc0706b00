//! The process set as separate processes over iceoryx2: the fault matrix (`exc faults`:
//! kill -9 of each process, sensor faults, force over the limit, freezes, each answered
//! within its deadline), the driver's sources, `exc reset`, the recorder's log after a
//! kill, the LiDAR features, the planner's depth limit, a second writer refused, a
//! recorded realtime run, and a realtime run with a stalled live viewer (real time wants
//! the machine to itself).

#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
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

/// `exc faults`: every fault of the matrix on a set of its own, each reaction inside
/// the deadline the configuration gives (the command says which; its module docs hold
/// the table).
#[test]
fn every_fault_of_the_matrix_is_answered_within_its_deadline() {
    let _alone = timed();
    let out = exc_system_tests::exc(&["faults", "--json"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<serde_json::Value> = serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("{e}: {stdout}\n{}", String::from_utf8_lossy(&out.stderr)));
    let by_name = |name: &str| {
        rows.iter()
            .find(|r| r["fault"] == name)
            .unwrap_or_else(|| panic!("no row {name}: {stdout}"))
    };
    for row in &rows {
        println!(
            "{}: halt {} ({}), detected {} ms, safe {} ms ({} clock), limit {} ms: {}",
            row["fault"],
            row["halt_reason"],
            row["halt_detail"],
            row["detected_ms"],
            row["safe_ms"],
            row["clock"],
            row["deadline_ms"],
            row["note"]
        );
    }
    assert_eq!(rows.len(), 12, "{stdout}");
    for victim in ["controller", "planner", "sensor-driver"] {
        let row = by_name(&format!("kill-{victim}"));
        assert_eq!(row["halt_reason"], "ProcessDead", "{row}");
        assert_eq!(row["halt_detail"], victim, "{row}");
    }
    for fault in ["checksum", "counter-skip", "silence"] {
        assert_eq!(by_name(fault)["halt_reason"], "InvalidData");
    }
    assert_eq!(by_name("force-over-limit")["halt_reason"], "ForceOverload");
    assert_eq!(
        by_name("freeze-supervisor")["halt_reason"],
        "SupervisorOverrun"
    );
    assert!(by_name("kill-supervisor")["safe_ms"].as_f64().is_some());
    // Lockstep: the driver waits for the dead supervisor's lease, then stops the step;
    // before the fix it followed the unjudged steps the last lease still covered (9 of
    // them, the first stop after 3.5 s).
    let lockstep = by_name("kill-supervisor-lockstep");
    assert!(lockstep["safe_ms"].as_f64().unwrap() < 400.0, "{lockstep}");
    let failed: Vec<&serde_json::Value> = rows.iter().filter(|r| r["pass"] != true).collect();
    assert!(failed.is_empty(), "{failed:#?}");
    assert!(out.status.success(), "exit code says pass");
}

#[test]
fn exc_faults_refuses_a_fault_it_does_not_know() {
    exc_system_tests::exc_refused(&["faults", "--only", "kill-everything"], "not a fault");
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

/// Whether a batch to the machine carries a stop frame.
fn is_stop(dbc: &exc_can::Dbc, batch: &exc_messages::CanFrameBatch) -> bool {
    batch.frames.as_slice().iter().any(|frame| {
        let decoded = dbc.decode(frame).unwrap();
        !excavator::is_enabled(decoded.get(excavator::signal::ENABLE).unwrap())
    })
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

#[test]
fn a_recorded_realtime_run_has_no_false_gaps_and_a_private_log() {
    // Issue 13, finding 9: the driver's stop frames carried the last state's stamp (0
    // before the first), and the independent reader found 371 "gaps" on
    // /can/to_machine in a clean run; a log recorded over an existing 0644 file stayed
    // 0644. It runs in real time: here, alone, not beside the system tests' campaigns.
    // The run is stopped with a Ctrl-C in its cut, as an operator stops one: the log of
    // an interrupted run must be as whole as a finished one's.
    let _alone = timed();
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.mcap");
    std::fs::write(&log, b"yesterday's log").unwrap();
    std::fs::set_permissions(&log, std::fs::Permissions::from_mode(0o644)).unwrap();
    let args = [
        "run",
        "--planner",
        "taught",
        "--record",
        log.to_str().unwrap(),
    ];
    let run = Command::new(binary("exc"))
        .args(args)
        .current_dir(workspace())
        .env(channels::PREFIX_ENV, unique_prefix("recorded"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Six seconds take the set through its start and its first plan into the cut (the
    // cycle takes ≈ 18 s).
    std::thread::sleep(Duration::from_secs(6));
    // SAFETY: signalling a child of this test, which has not been waited for yet.
    unsafe { libc::kill(run.id() as i32, libc::SIGINT) };
    let out = run.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    // What is checked here is the log, which a halted run writes as well. A realtime set
    // on this 2-core VM halts on a stale state when the VM holds its processes back for
    // over 20 ms (seen in CI 14 s into this run; reproduced here with a second set
    // running beside it: "21.2 ms old") — the supervisor doing its job, not the log's.
    if stdout.contains("HALTED: stale_state") {
        println!("the run halted on a stale state; its log is checked all the same");
    } else {
        assert_eq!(
            out.status.code(),
            Some(130),
            "interrupted by SIGINT: {}",
            exc_system_tests::failure(&args, &out)
        );
        assert!(stdout.contains("INTERRUPTED by SIGINT"), "{stdout}");
    }
    let mode = std::fs::metadata(&log).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);
    let read = exc_record::read_log(&std::fs::read(&log).unwrap()).unwrap();
    assert!(read.damage.is_empty() && read.truncated.is_none());
    // Stop frames before the first state are stamped with the time they were sent.
    let first = read
        .topic("/can/to_machine")
        .next()
        .expect("frames to the machine");
    assert!(first.log_time_ns > 0, "a frame stamped 0");
    // Every gap the independent reader finds is a loss the recorder counted (a recorder
    // that falls behind on a loaded machine drops and says so); none is an artefact of
    // the stamps.
    let recorder = &read.metadata[exc_record::RECORDER_METADATA];
    if let Some(python) = exc_system_tests::python_read(&log) {
        for (topic, entry) in python["topics"].as_object().unwrap() {
            let channel = topic.trim_start_matches('/');
            let dropped: u64 = recorder
                .get(&format!("dropped.{channel}"))
                .map_or(0, |d| d.parse().unwrap());
            let gaps = entry["gaps"].as_u64().unwrap();
            assert!(
                gaps <= dropped,
                "{topic}: {gaps} gaps, {dropped} dropped: {entry}"
            );
        }
    }
}

/// The summary line of `exc run --json`: cycles dug, halted, what interrupted it, and the
/// deadline misses of each process.
fn run_summary(
    stdout: &[u8],
) -> (
    u64,
    bool,
    Option<String>,
    std::collections::BTreeMap<String, u64>,
) {
    let text = String::from_utf8_lossy(stdout);
    let summary: serde_json::Value = text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["summary"] == true)
        .unwrap_or_else(|| panic!("no summary in {text}"));
    let misses = summary["misses_by_process"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(name, m)| (name.clone(), m["misses"].as_u64().unwrap()))
        .collect();
    (
        summary["cycles"].as_u64().unwrap(),
        summary["halted"].as_bool().unwrap(),
        summary["interrupted"].as_str().map(str::to_owned),
        misses,
    )
}

#[test]
fn a_stalled_foxglove_viewer_does_not_slow_the_loop() {
    // Issue 16: a client that subscribes to everything and reads nothing must not cost
    // the 1 kHz loop its deadlines. A realtime cycle with a stalled viewer, here, alone,
    // until the server's queue for the viewer is full and 4 s more (start, plan, cut),
    // then a Ctrl-C: each loop's misses within 1 % of its steps, or (on a machine noisier
    // than that) within 1 % of the same length of run's without a viewer.
    if !exc_system_tests::python_has("websockets") {
        return;
    }
    let _alone = timed();
    // After the stall has reached the server, this long more; the kernel's socket buffers
    // take seconds of the live view before the server's queue for the client fills (7.5 s
    // were not enough on a slow CI run), so the window starts there.
    const SECONDS: f64 = 4.0;
    const BACKED_UP: Duration = Duration::from_secs(60);
    let start = |extra: &[&str]| {
        Command::new(binary("exc"))
            .args(["run", "--cycles", "1", "--json"])
            .args(extra)
            .current_dir(workspace())
            .env(channels::PREFIX_ENV, unique_prefix("stall"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    // Runs until `ready` says so (at once without it), SECONDS more and at least
    // `at_least` in all, then a Ctrl-C: the run's output and how long it ran.
    let stop = |mut run: std::process::Child,
                ready: Option<&dyn Fn(&str) -> bool>,
                at_least: Duration|
     -> (std::process::Output, Duration) {
        use std::io::BufRead;
        let started = Instant::now();
        let log = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let reader = {
            let (log, stderr) = (log.clone(), run.stderr.take().unwrap());
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(stderr)
                    .lines()
                    .map_while(Result::ok)
                {
                    let mut log = log.lock().unwrap();
                    log.push_str(&line);
                    log.push('\n');
                }
            })
        };
        if let Some(ready) = ready {
            while !ready(&log.lock().unwrap()) && started.elapsed() < BACKED_UP {
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        std::thread::sleep(Duration::from_secs_f64(SECONDS));
        std::thread::sleep(at_least.saturating_sub(started.elapsed()));
        // SAFETY: signalling a child of this test, which has not been waited for yet.
        unsafe { libc::kill(run.id() as i32, libc::SIGINT) };
        let mut out = run.wait_with_output().unwrap();
        let ran_for = started.elapsed();
        reader.join().unwrap();
        out.stderr = std::mem::take(&mut *log.lock().unwrap()).into_bytes();
        (out, ran_for)
    };
    // 1 % of the one-millisecond steps of a run that long; this machine's noise is a few
    // misses per loop in 8 s (0–2 measured with a stalled viewer; 12–98 for the whole set
    // over a whole 18 s cycle, with or without one): a viewer that held the loop back
    // would cost far more than 1 % of its steps.
    let budget = |ran_for: Duration| (ran_for.as_secs_f64() * 10.0).ceil() as u64;
    // Err(stderr) when a run did not go on until the Ctrl-C.
    let ran = |out: &std::process::Output| -> Result<_, String> {
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        let (_, halted, interrupted, misses) = run_summary(&out.stdout);
        if out.status.code() != Some(130) || halted || interrupted.as_deref() != Some("SIGINT") {
            return Err(stderr);
        }
        Ok((misses, stderr))
    };
    let backed_up = |log: &str| log.contains("outbox for client") && log.contains("full");
    // The run with a stalled viewer: Err(stderr) when it did not go on until the Ctrl-C.
    let viewed = || -> Result<_, String> {
        let port = exc_system_tests::free_port();
        let viewed = start(&["--foxglove", &format!("127.0.0.1:{port}")]);
        /// The stalled viewer goes when the test does, passed or not.
        struct Stalled(std::process::Child);
        impl Drop for Stalled {
            fn drop(&mut self) {
                let _ = self.0.kill();
                let _ = self.0.wait();
            }
        }
        let _stalled = Stalled(
            Command::new("python3")
                .arg(workspace().join("tests/python/foxglove_client.py"))
                .args([&port.to_string(), "--stall", "120"])
                .stdout(Stdio::null())
                .spawn()
                .unwrap(),
        );
        let (out, ran_for) = stop(viewed, Some(&backed_up), Duration::ZERO);
        let (misses, stderr) = ran(&out)?;
        // The stall reached the server: the SDK's queue for the client filled.
        assert!(backed_up(&stderr), "the viewer never backed up: {stderr}");
        Ok((misses, ran_for))
    };
    // The same run without a viewer, as long as the viewed one.
    let baseline = |ran_for: Duration| {
        let (out, ran_for) = stop(start(&[]), None, ran_for);
        ran(&out).map(|(misses, _)| (misses, ran_for))
    };
    // A realtime set on this 2-core VM halts on a stale state when the VM holds its
    // processes back for over 20 ms (seen once in CI: "woke up behind" 5 → 21 states,
    // then StaleState 22.1 ms, 14 s into the run with the viewer) — the supervisor doing
    // its job. Such a run is measured once more; a viewer that itself halted the set
    // would halt it again.
    type Measured = (std::collections::BTreeMap<String, u64>, Duration);
    let measure = |f: &dyn Fn() -> Result<Measured, String>| match f() {
        Ok(measured) => measured,
        Err(stderr) if stderr.contains("halted reason=StaleState") => {
            println!("a run halted on a stale state; measured again");
            f().unwrap_or_else(|stderr| panic!("again: {stderr}"))
        }
        Err(stderr) => panic!("{stderr}"),
    };
    // Within the budget outright, the viewer cost the loop nothing that matters. Beyond
    // it (a loaded machine), the same run without a viewer says what the machine's own
    // noise is: the viewer may add at most the budget to it. This VM's noise comes in
    // bursts (inside this binary one pair missed 317 steps with the viewer and 48 without,
    // where the same viewed run alone missed 0–2), so a pair that disagrees is measured
    // once more: a viewer that held the loop back would do it in both pairs.
    let mut excess = Vec::new();
    for attempt in 1..=2 {
        let (with, ran_for) = measure(&viewed);
        let allowed = budget(ran_for);
        for (process, after) in &with {
            println!(
                "{process}: {after} misses with a stalled viewer in {ran_for:?} (budget {allowed})"
            );
        }
        if with.values().all(|&after| after <= allowed) {
            return;
        }
        let (without, _) = measure(&|| baseline(ran_for));
        // The live view's own process has no counterpart without a viewer.
        excess.clear();
        for (process, &after) in with.iter().filter(|(p, _)| p.as_str() != "foxglove") {
            let before = without[process];
            println!("{process}: {before} misses without a viewer, {after} with a stalled one");
            if after > before + allowed {
                excess.push(format!(
                    "{process}: {before} misses without a viewer, {after} with a stalled one \
                     (budget {allowed}, pair {attempt})"
                ));
            }
        }
        if excess.is_empty() {
            return;
        }
    }
    panic!("{}", excess.join("\n"));
}
