//! `exc run`: the process set digs a cycle on the simulator and reports it (DESIGN §14).

#![allow(clippy::unwrap_used)]

use exc_system_tests::{exc, exc_ok, exc_refused, workspace};

/// `exc <args>`'s JSON lines; it must succeed.
fn exc_json(args: &[&str]) -> Vec<serde_json::Value> {
    exc_ok(args)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

#[test]
fn exc_run_digs_one_cycle_in_lockstep_and_reports_it_as_json() {
    let lines = exc_json(&[
        "run",
        "--clock",
        "lockstep",
        "--planner",
        "taught",
        "--json",
    ]);
    let stdout = format!("{lines:?}");
    assert_eq!(lines.len(), 2, "{stdout}");
    let cycle = &lines[0];
    for key in [
        "cycle",
        "scenario",
        "mode",
        "payload_t",
        "fill_ratio",
        "cycle_s",
        "peak_force_n",
        "overload_events",
        "halted",
        "halt_reason",
        "force_rmse_n",
        "observer_rmse_n",
        "max_depth_m",
    ] {
        assert!(cycle.get(key).is_some(), "missing {key}: {cycle}");
    }
    // The controller's own weighing of its cut, near the weighed fill.
    let swept = cycle["swept_fill_ratio"].as_f64().unwrap();
    let weighed = cycle["fill_ratio"].as_f64().unwrap();
    assert!(
        (swept - weighed).abs() < 0.2 * weighed,
        "{swept} vs {weighed}"
    );
    assert_eq!(cycle["cycle"], 1);
    assert_eq!(cycle["halted"], false);
    // The same cycle as `exc sim --scenario flat-clay --mode modulated` digs ≈ 3.9 t.
    let payload = cycle["payload_t"].as_f64().unwrap();
    assert!(payload > 3.0 && payload < 4.8, "{payload}");
    let summary = &lines[1];
    assert_eq!(summary["summary"], true);
    assert_eq!(summary["cycles"], 1);
    assert_same_cycle(cycle, "flat-clay", "modulated");
}

/// The process set in lockstep digs exactly the cycle of the headless loop (DESIGN §1:
/// same components, same frames, nothing depends on scheduling): every number `exc sim`
/// reports for it is reproduced to rounding.
fn assert_same_cycle(run: &serde_json::Value, scenario: &str, mode: &str) {
    let sim = &exc_json(&["sim", "--scenario", scenario, "--mode", mode, "--json"])[0];
    for key in [
        "payload_t",
        "cycle_s",
        "peak_force_n",
        "force_rmse_n",
        "observer_rmse_n",
        "max_depth_m",
    ] {
        let (a, b) = (run[key].as_f64().unwrap(), sim[key].as_f64().unwrap());
        assert!(
            (a - b).abs() <= 1e-9 * b.abs().max(1.0),
            "{scenario} {mode} {key}: exc run {a} vs exc sim {b}"
        );
    }
    for key in [
        "overload_events",
        "lift_events",
        "drag_events",
        "stall_events",
        "halted",
    ] {
        assert_eq!(run[key], sim[key], "{scenario} {mode} {key}");
    }
}

/// Also the polling lockstep loop's (`EXC_LOCKSTEP_POLL=on`: data taken from the queues
/// as it lands, the WaitSet asked every few turns, wake-ups sent only to readers that may
/// sleep): nothing depends on how a loop waits, and the set's wake-up board is gone after
/// the run.
#[test]
fn lockstep_overloads_are_those_of_the_headless_loop() {
    // The set's own iceoryx2 root (closed to others, as the bus requires), to look in after.
    let root = tempfile::tempdir().unwrap();
    std::fs::set_permissions(
        root.path(),
        std::os::unix::fs::PermissionsExt::from_mode(0o700),
    )
    .unwrap();
    let root_text = root.path().to_str().unwrap();
    let polling = [
        (exc_bus::LOCKSTEP_POLL_ENV, "on"),
        (exc_bus::ROOT_ENV, root_text),
    ];
    let args = [
        "run",
        "--clock",
        "lockstep",
        "--planner",
        "taught",
        "--scenario",
        "wrong-terrain",
        "--mode",
        "nominal",
        "--json",
    ];
    let out = exc_system_tests::exc_with_env(&args, &polling);
    assert!(
        out.status.success(),
        "{}",
        exc_system_tests::failure(&args, &out)
    );
    // The sim's frames and truth, the driver's states…: sent without a wake-up while
    // their readers polled.
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr
            .lines()
            .any(|l| l.starts_with("[sim]") && l.contains("wakeups_skipped=")),
        "the sim skipped no wake-up:\n{stderr}"
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    // (buried-pipe nominal, the old case, now halts on the estimated force in exc run's
    // enforce mode since the plant's base tips and slides: wrong-terrain overloads
    // without a halt.)
    assert!(
        lines[0]["overload_events"].as_u64().unwrap() > 0,
        "{}",
        lines[0]
    );
    assert_same_cycle(&lines[0], "wrong-terrain", "nominal");
    let left: Vec<_> = std::fs::read_dir(root.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".wake"))
        .collect();
    assert!(
        left.is_empty(),
        "wake-up boards left after the run: {left:?}"
    );
}

#[test]
fn exc_run_refuses_a_cycle_count_it_cannot_dig() {
    for cycles in ["0", "11", "three"] {
        exc_refused(&["run", "--cycles", cycles], "--cycles");
    }
}

#[test]
fn exc_run_digs_a_trench_cycle_after_cycle_and_pours_each_load_into_the_truck() {
    // The run the report test reads too (recorded; the recording changes nothing here).
    let lines: Vec<serde_json::Value> = crate::two_cycles()
        .stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(lines.len(), 3, "{lines:?}");
    let (one, two, summary) = (&lines[0], &lines[1], &lines[2]);
    let f = |v: &serde_json::Value, key: &str| v[key].as_f64().unwrap();
    for (n, cycle) in [(1, one), (2, two)] {
        assert_eq!(cycle["cycle"], n);
        assert_eq!(cycle["finished"], true, "{cycle}");
        assert_eq!(cycle["halted"], false, "{cycle}");
        // What was weighed went into the truck, none of it on the ground.
        let (payload, dumped) = (f(cycle, "payload_t"), f(cycle, "dumped_t"));
        assert!(payload > 2.0, "cycle {n} digs: {cycle}");
        assert!((dumped - payload).abs() < 0.01 * payload, "{cycle}");
        // Dig, raise, pour and return take longer than the dig.
        assert!(
            f(cycle, "total_cycle_s") > f(cycle, "cycle_s") + 5.0,
            "{cycle}"
        );
    }
    // The second cut starts from the first one's floor (the planner saw it with the
    // LiDAR): the trench gets deeper by about a cut.
    let (d1, d2) = (f(one, "max_depth_m"), f(two, "max_depth_m"));
    assert!(d2 > d1 + 0.25, "{d1} then {d2}");
    assert_eq!(summary["cycles"], 2);
    let total = f(summary, "total_payload_t");
    assert!((total - f(one, "payload_t") - f(two, "payload_t")).abs() < 1e-9);
    assert!(f(summary, "m3_per_h") > 0.0);
}

#[test]
fn the_learned_planner_digs_a_slope_it_was_not_trained_on_with_at_most_a_brief_lift() {
    // The shipped model's card: 20° slopes were held out of its training.
    let card = std::fs::read_to_string(workspace().join("config/planner/model.toml")).unwrap();
    let card: toml::Value = toml::from_str(&card).unwrap();
    let training = &card["training"];
    let trained: Vec<&str> = training["train_terrains"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    assert!(!trained.contains(&"slope-20"), "{trained:?}");
    // A uniform 20° face from 4.5 m, the start posture above it.
    let lines = exc_json(&[
        "run",
        "--clock",
        "lockstep",
        "--scenario",
        "slope-clay",
        "--set",
        "terrain.slope_deg=20",
        "--set",
        "terrain.slope_start_x_m=4.5",
        "--json",
    ]);
    let cycle = &lines[0];
    println!("{cycle}");
    assert_eq!(cycle["halted"], false, "{cycle}");
    // At most a brief lift with the full bucket at reach: 55 ms at this commit (the base
    // holds ≈ 800 kN·m forward, of which the loaded attachment takes ≈ 530).
    assert_eq!(cycle["drag_events"], 0, "{cycle}");
    assert_eq!(cycle["stall_events"], 0, "{cycle}");
    assert!(cycle["overload_s"].as_f64().unwrap() < 0.1, "{cycle}");
    let payload = cycle["payload_t"].as_f64().unwrap();
    assert!(payload > 2.5, "{payload}");
}

#[test]
fn without_valid_terrain_features_there_is_no_plan_and_the_run_says_why() {
    // LiDAR returns 1 m noisy: no line and Gaussian fits the strip within 10 cm, the
    // features are invalid, the planner plans nothing.
    let output = exc(&[
        "run",
        "--clock",
        "lockstep",
        "--set",
        "sensors.lidar_noise_m=1.0",
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("the planner has no plan for cycle 1: features: residual"),
        "{stderr}"
    );
    // The controller held: it never started a cycle; the supervisor says why it waits
    // (in its log, and in `/supervisor/status` `waiting_for`).
    assert!(stderr.contains("plan refused"), "{stderr}");
    assert!(
        stderr.contains("the machine waits: the planner has no plan"),
        "{stderr}"
    );
}

/// `exc run` from `dir` (a copy of the repository's config) with `args`, stopped with
/// `signal` after `after` if it has not ended: (exit code, stdout, stderr).
fn run_in(
    dir: &std::path::Path,
    args: &[&str],
    signal: Option<(i32, std::time::Duration)>,
) -> (Option<i32>, String, String) {
    let child = std::process::Command::new(exc_system_tests::binary("exc"))
        .arg("run")
        .args(args)
        .current_dir(dir)
        .env(
            exc_messages::channels::PREFIX_ENV,
            exc_system_tests::unique_prefix("run-exit"),
        )
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    if let Some((signal, after)) = signal {
        std::thread::sleep(after);
        // SAFETY: signalling our own child.
        unsafe { libc::kill(child.id() as i32, signal) };
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn config_copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let status = std::process::Command::new("cp")
        .arg("-r")
        .arg(workspace().join("config"))
        .arg(dir.path())
        .status()
        .unwrap();
    assert!(status.success());
    dir
}

#[test]
fn exc_run_exit_codes_say_what_happened() {
    // Issue 13, finding 8: SIGTERM printed "0 of 3 cycles" and exited 0; a bad
    // soil.toml or excavator.toml exited 1; a set that did not start still printed
    // "cycle 1 … payload 0.00 t".
    // Lockstep: a realtime set beside the other system tests' campaigns can halt on stale
    // states before the signal comes; the exit codes are the same either way.
    let dir = config_copy();
    let (code, stdout, stderr) = run_in(
        dir.path(),
        &["--cycles", "3", "--clock", "lockstep"],
        Some((libc::SIGTERM, std::time::Duration::from_secs(3))),
    );
    assert_eq!(code, Some(143), "{stdout}{stderr}");
    assert!(stdout.contains("INTERRUPTED by SIGTERM"), "{stdout}");
    assert!(stderr.contains("interrupted by SIGTERM"), "{stderr}");
    let (code, _, _) = run_in(
        dir.path(),
        &["--cycles", "3", "--clock", "lockstep"],
        Some((libc::SIGINT, std::time::Duration::from_secs(2))),
    );
    assert_eq!(code, Some(130));

    for file in ["soil.toml", "excavator.toml"] {
        let dir = config_copy();
        let path = dir.path().join("config").join(file);
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, format!("{text}\nnot toml = [\n")).unwrap();
        let (code, stdout, stderr) = run_in(dir.path(), &["--clock", "lockstep"], None);
        assert_eq!(code, Some(2), "{file}: {stdout}{stderr}");
        assert!(stderr.contains(file), "{file}: {stderr}");
        assert!(!stdout.contains("cycle 1"), "{stdout}");
    }

    // A critical process that exits at start: exit 1, and no cycle that never ran.
    let dir = config_copy();
    let set = dir.path().join("config/sim.toml");
    let text = std::fs::read_to_string(&set).unwrap();
    let broken = text.replacen(
        "args = [\"--config\", \"config\", \"--mode\", \"modulated\"",
        "args = [\"--no-such-flag\", \"--config\", \"config\", \"--mode\", \"modulated\"",
        1,
    );
    assert_ne!(broken, text);
    std::fs::write(&set, broken).unwrap();
    let (code, stdout, stderr) = run_in(dir.path(), &["--clock", "lockstep"], None);
    assert_eq!(code, Some(1), "{stdout}{stderr}");
    assert!(
        !stdout.contains("cycle 1"),
        "a cycle that never ran: {stdout}"
    );
    assert!(stdout.contains("summary: 0 of 1 cycles"), "{stdout}");
}
