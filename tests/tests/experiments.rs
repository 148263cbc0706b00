//! `exc experiments`: the smoke run of CI (one scenario, one seed) — the JSON carries every
//! metric of DESIGN §9 for each run, the summary and the acceptance lines — and bad flags
//! are refused naming them. The full table is a command (README "Results"), not a test.

#![allow(clippy::unwrap_used)]

use exc_system_tests::{exc, exc_refused};

#[test]
fn one_scenario_one_seed_reports_every_metric_with_the_learned_planner() {
    let output = exc(&[
        "experiments",
        "--scenarios",
        "flat-clay",
        "--seeds",
        "1",
        "--json",
    ]);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let value: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(value["planner"], "learned");
    let runs = value["runs"].as_array().unwrap();
    let modes: Vec<&str> = runs.iter().map(|r| r["mode"].as_str().unwrap()).collect();
    assert_eq!(
        modes,
        ["nominal", "modulated", "modulated-adaptive"],
        "{value}"
    );
    for run in runs {
        assert_eq!(run["scenario"], "flat-clay");
        assert!(run.get("error").is_none(), "{run}");
        for key in exc_system_tests::CYCLE_METRICS {
            assert!(run.get(key).is_some(), "{key} missing: {run}");
        }
        // The learned planner planned from fitted flat ground.
        let slope = run["features"]["slope_rad"].as_f64().unwrap();
        assert!(slope.abs() < 0.05, "{run}");
        let payload = run["payload_t"].as_f64().unwrap();
        assert!(payload > 2.0, "{run}");
        assert_eq!(run["halted"], false, "{run}");
    }
    // DESIGN §14's rows.
    let summary = value["rows"].as_array().unwrap();
    assert_eq!(summary.len(), 3);
    for row in summary {
        for key in [
            "scenario",
            "mode",
            "payload_t_mean",
            "payload_t_sd",
            "overload_events_mean",
            "halted_count",
            "thesis_payload_t",
        ] {
            assert!(row.get(key).is_some(), "{key} missing: {row}");
        }
    }
    assert_eq!(summary[0]["thesis_payload_t"], 1.937);
    let nominal = runs[0]["payload_t"].as_f64().unwrap();
    assert!((summary[0]["payload_t_mean"].as_f64().unwrap() - nominal).abs() < 1e-12);
    let claims: Vec<&str> = value["acceptance"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["claim"].as_str().unwrap())
        .collect();
    assert!(
        claims.contains(&"flat-clay: modulated payload ≥ nominal"),
        "{claims:?}"
    );
}

#[test]
fn bad_flags_are_refused_naming_them() {
    for (args, needle) in [
        (vec!["experiments", "--seeds", "0"], "--seeds"),
        (vec!["experiments", "--scenarios", "moon-dust"], "moon-dust"),
        (vec!["experiments", "--roughness-m", "0.5"], "--roughness-m"),
        (
            vec!["experiments", "--model", "no/such/model.toml"],
            "model.toml",
        ),
    ] {
        exc_refused(&args, needle);
    }
}
