//! `exc run`: the process set digs a cycle on the simulator and reports it (DESIGN §14).

#![allow(clippy::unwrap_used)]

use exc_system_tests::{binary, unique_prefix, workspace};

#[test]
fn exc_run_digs_one_cycle_in_lockstep_and_reports_it_as_json() {
    let prefix = unique_prefix("run");
    // From the repository root, as the README runs it (config/sim.toml, config/).
    let output = std::process::Command::new(binary("exc"))
        .args(["run", "--clock", "lockstep", "--json"])
        .current_dir(workspace())
        .env(exc_messages::channels::PREFIX_ENV, &prefix)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(
        output.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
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
    assert_eq!(cycle["cycle"], 1);
    assert_eq!(cycle["halted"], false);
    // The same cycle as `exc sim --scenario flat-clay --mode modulated` digs ≈ 3.9 t.
    let payload = cycle["payload_t"].as_f64().unwrap();
    assert!(payload > 3.0 && payload < 4.8, "{payload}");
    let summary = &lines[1];
    assert_eq!(summary["summary"], true);
    assert_eq!(summary["cycles"], 1);
}

#[test]
fn exc_run_refuses_more_cycles_than_the_plant_can_dig() {
    let output = std::process::Command::new(binary("exc"))
        .args(["run", "--cycles", "3"])
        .current_dir(workspace())
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("--cycles 3"));
}
