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

/// A few campaign cases (the CI smoke run of `exc experiments --campaign`): every case
/// carries its drawn parameters and every mode's metrics (DESIGN §14), the families their
/// aggregates, the acceptance lines their figures; a case is the same world, with the
/// same results, whichever campaign it is drawn in; the plots are written.
#[test]
fn a_small_campaign_reports_every_case_and_a_case_is_its_seed() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("plots");
    let out_arg = out.to_str().unwrap();
    let campaign = |n: &str, first: &str, extra: &[&str]| -> serde_json::Value {
        let mut args = vec![
            "experiments",
            "--campaign",
            n,
            "--first-seed",
            first,
            "--json",
        ];
        args.extend(extra);
        serde_json::from_str(exc_system_tests::exc_ok(&args).trim()).unwrap()
    };
    let value = campaign("4", "41", &["--out", out_arg]);
    let cases = value["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 4);
    for (i, case) in cases.iter().enumerate() {
        assert_eq!(case["case"], i);
        assert_eq!(case["seed"], 41 + i as u64);
        let family = case["family"].as_str().unwrap();
        assert!(
            ["flat", "slope", "biased", "obstacle"].contains(&family),
            "{case}"
        );
        assert_eq!(case["obstacle"].is_null(), family != "obstacle", "{case}");
        for key in [
            "cohesion_pa",
            "internal_friction_deg",
            "density_kg_per_m3",
            "slope_deg",
            "roughness_m",
            "plan_depth_error_m",
        ] {
            assert!(case["params"][key].is_number(), "{key}: {case}");
        }
        for mode in ["nominal", "modulated", "modulated-adaptive"] {
            let run = &case["runs"][mode];
            assert!(run.get("error").is_none(), "{mode}: {run}");
            for key in exc_system_tests::CYCLE_METRICS.iter().chain(&[
                "overload_s",
                "in_band",
                "approach_s",
                "longest_overload_s",
                "longest_over_limit_s",
                "force_rmse_clear_n",
                "near_limits_share",
            ]) {
                assert!(run.get(*key).is_some(), "{key} missing: {run}");
            }
            // The dig's error splits into the part near the machine's limits and the rest.
            let near = run["near_limits_share"].as_f64().unwrap();
            let share = run["near_limits_error_share"].as_f64().unwrap();
            assert!(
                (0.0..=1.0).contains(&near) && (0.0..=1.0).contains(&share),
                "{run}"
            );
            if near == 0.0 {
                assert_eq!(run["force_rmse_clear_n"], run["force_rmse_n"], "{run}");
            }
            // The dig's own time, the move to the plan's start apart.
            let (cycle, approach) = (
                run["cycle_s"].as_f64().unwrap(),
                run["approach_s"].as_f64().unwrap(),
            );
            assert!(cycle > 3.0 && cycle < 14.0, "{run}");
            assert!((0.0..5.0).contains(&approach), "{run}");
        }
    }
    let families = value["families"].as_array().unwrap();
    assert!(!families.is_empty());
    for key in [
        "in_band_rate",
        "payload_t_mean",
        "overload_s_total",
        "lift_events",
        "would_halts",
        "cycle_s_mean",
    ] {
        assert!(families[0].get(key).is_some(), "{key}: {}", families[0]);
    }
    let lines = value["acceptance"].as_array().unwrap();
    assert!(lines.len() >= 8, "{lines:?}");
    for line in lines {
        assert!(line["line"].is_string() && line["holds"].is_boolean());
        assert!(!line["figures"].as_str().unwrap().is_empty());
    }
    for plot in ["campaign-payload.svg", "campaign-overload.svg"] {
        let svg = std::fs::read_to_string(out.join(plot)).unwrap();
        assert!(svg.starts_with("<svg"), "{plot}");
    }
    // Case 2 of the campaign from 41 is case 0 of the campaign from 43: same draw, same
    // world, same cycle.
    // Recorded: the same figures, and each mode's cycle in a log of its own.
    let logs = dir.path().join("logs");
    let again = campaign(
        "1",
        "43",
        &["--reachability", "--record", logs.to_str().unwrap()],
    );
    let (a, b) = (&cases[2], &again["cases"][0]);
    assert_eq!(a["params"], b["params"]);
    for mode in ["nominal", "modulated"] {
        assert_eq!(a["runs"][mode]["payload_t"], b["runs"][mode]["payload_t"]);
        assert_eq!(a["runs"][mode]["overload_s"], b["runs"][mode]["overload_s"]);
    }
    for mode in ["nominal", "modulated-adaptive"] {
        let log = logs.join(format!("seed-43-{mode}.mcap"));
        assert!(std::fs::metadata(&log).unwrap().len() > 0, "{log:?}");
    }
    let (mut estimates, mut truths, mut followed) = (0, 0, false);
    let bytes = std::fs::read(logs.join("seed-43-modulated.mcap")).unwrap();
    let log = exc_record::visit_log(&bytes, |topic, _, data| match topic {
        "/force_estimate" => {
            estimates += 1;
            // Every 100th estimate read: the pattern it followed is there.
            if estimates % 100 == 0 && !followed {
                let json: serde_json::Value = serde_json::from_slice(data).unwrap();
                followed = json["pattern_force_n"].as_f64().unwrap() > 0.0;
            }
        }
        "/sim/ground_truth" => truths += 1,
        _ => {}
    })
    .unwrap();
    assert_eq!(log.truncated, None);
    let recorder = &log.metadata["exc.recorder"];
    assert_eq!(recorder["campaign_seed"], "43");
    assert_eq!(recorder["mode"], "modulated");
    // Every step of the cycle: its estimate beside its truth, the pattern it followed.
    assert_eq!(estimates, truths);
    assert!(estimates > 3000, "{estimates}");
    assert!(followed);
    // `--reachability` (case 43 has no obstacle): the nominal cut at the plan's depth is
    // one of those it digs, so the best clean fill is at least its fill when it is clean,
    // and the reach lines say the ceiling per medium.
    let nominal = &b["runs"]["nominal"];
    assert!(b["obstacle"].is_null(), "{b}");
    assert!(b["band_reachable"].is_boolean(), "{b}");
    let best = &b["best_clean_fill_ratio"];
    if nominal["overload_s"].as_f64() == Some(0.0) {
        assert!(best.as_f64().unwrap() >= nominal["fill_ratio"].as_f64().unwrap());
    } else {
        assert!(best.is_null() || best.as_f64().unwrap() > 0.0, "{best}");
    }
    let lines_with = |words: &str| -> Vec<&serde_json::Value> {
        again["acceptance"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|l| l["line"].as_str().unwrap().contains(words))
            .collect()
    };
    let reach_lines = lines_with("some depth (the plan's, ±0.15, ±0.3 m) reaches it");
    assert_eq!(reach_lines.len(), 2, "{reach_lines:?}");
    // The strikes' fill judged where a cut at some depth fills the bucket (a case without
    // obstacles is no strike: none struck in this one-case campaign).
    let strike_lines = lines_with("after a strike the cut goes on");
    assert_eq!(strike_lines.len(), 2, "{strike_lines:?}");
    for line in strike_lines {
        assert_eq!(line["holds"], false, "{line}");
        assert!(
            line["figures"]
                .as_str()
                .unwrap()
                .contains("0 struck in all"),
            "{line}"
        );
    }
    let medium = b["medium"].as_str().unwrap();
    let figures = reach_lines[0]["figures"].as_str().unwrap();
    assert!(
        best.is_null() || figures.contains(&format!("{medium} {:.2}", best.as_f64().unwrap())),
        "{figures}"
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
        (vec!["experiments", "--campaign", "0"], "--campaign"),
        (
            vec!["experiments", "--campaign", "3", "--seeds", "2"],
            "--seeds",
        ),
        (vec!["experiments", "--out", "/tmp/x"], "--campaign"),
        (vec!["experiments", "--record", "/tmp/x"], "--campaign"),
        (
            vec!["experiments", "--campaign", "21", "--record", "/tmp/x"],
            "at most 20 cases",
        ),
        (
            vec!["experiments", "--campaign", "1", "--record", "Cargo.toml"],
            "not a directory",
        ),
    ] {
        exc_refused(&args, needle);
    }
}

#[test]
fn the_slices_of_a_campaign_are_the_campaign_case_by_case_and_one_parquet_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap().to_owned();
    let run = |shard: Option<&str>| -> serde_json::Value {
        let mut args = vec![
            "experiments",
            "--campaign",
            "5",
            "--first-seed",
            "7",
            "--json",
        ];
        args.extend(["--out", out.as_str()]);
        if let Some(s) = shard {
            args.extend(["--shard", s]);
        }
        serde_json::from_str(exc_system_tests::exc_ok(&args).trim()).unwrap()
    };
    // The cases without their wall times (the only thing a run does not repeat).
    let cases = |value: &serde_json::Value| -> Vec<serde_json::Value> {
        let mut cases = value["cases"].as_array().unwrap().clone();
        for case in &mut cases {
            for run in case["runs"].as_object_mut().unwrap().values_mut() {
                run.as_object_mut().unwrap().remove("wall_ms");
            }
        }
        cases
    };
    let whole = cases(&run(None));
    let mut sliced: Vec<serde_json::Value> = ["1/3", "2/3", "3/3"]
        .iter()
        .flat_map(|s| {
            let value = run(Some(s));
            assert_eq!(value["shard"], *s);
            cases(&value)
        })
        .collect();
    sliced.sort_by_key(|c| c["case"].as_u64().unwrap());
    assert_eq!(sliced.len(), 5);
    assert_eq!(sliced, whole, "the slices' cases are the campaign's");
    exc_system_tests::exc_refused(&["experiments", "--campaign", "5", "--shard", "4/3"], "I/K");

    // Each slice wrote its cases as Parquet beside the whole's: the slices are one
    // dataset with every case of the campaign in every mode.
    let files: Vec<String> = std::fs::read_dir(dir.path().join("cases"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(files.len(), 4, "{files:?}");
    if exc_system_tests::python_has("duckdb") {
        let query = format!(
            "import duckdb, json; print(json.dumps(duckdb.sql(\"SELECT count(*), count(DISTINCT seed), \
             round(sum(payload_t), 6) FROM read_parquet('{out}/cases/*-of-3.parquet')\").fetchall()))"
        );
        let output = std::process::Command::new("python3")
            .args(["-c", &query])
            .output()
            .unwrap();
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        let counts: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
        let payload: f64 = whole
            .iter()
            .flat_map(|c| c["runs"].as_object().unwrap().values())
            .map(|r| r["payload_t"].as_f64().unwrap())
            .sum();
        assert_eq!(counts[0][0], 15, "{counts}");
        assert_eq!(counts[0][1], 5, "{counts}");
        assert!(
            (counts[0][2].as_f64().unwrap() - payload).abs() < 1e-5,
            "{counts} vs {payload}"
        );
    }
}
