//! `exc report` and `exc export`: a recorded run becomes a Markdown report with SVG plots
//! whose numbers are the run's, and Parquet tables in which DuckDB finds the report's
//! cycles; a truncated log is reported up to its end and says so, and refused by the
//! export, which writes nothing; a file that is not a log is refused naming it.

#![allow(clippy::unwrap_used)]

use exc_system_tests::{exc_ok, exc_refused};

/// The cycle rows of a report: (most in bucket t, to the truck t).
fn cycle_rows(markdown: &str) -> Vec<(f64, f64)> {
    markdown
        .lines()
        .skip_while(|l| !l.starts_with("| cycle |"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (cells[4].parse().unwrap(), cells[5].parse().unwrap())
        })
        .collect()
}

#[test]
fn a_recorded_run_becomes_a_report_with_its_own_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let run = crate::two_cycles();
    let (log, stdout) = (&run.log, &run.stdout);
    let cycles: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|v: &serde_json::Value| v.get("payload_t").is_some() && v.get("cycle").is_some())
        .collect();
    assert_eq!(cycles.len(), 2, "{stdout}");

    let out = dir.path().join("report");
    exc_ok(&[
        "report",
        log.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let markdown = std::fs::read_to_string(out.join("report.md")).unwrap();
    println!("{markdown}");
    for plot in ["force.svg", "path.svg", "payload.svg"] {
        let svg = std::fs::read_to_string(out.join(plot)).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
            "{plot}"
        );
        assert!(markdown.contains(&format!("]({plot})")), "{plot} not shown");
    }
    let rows = cycle_rows(&markdown);
    assert_eq!(rows.len(), 2, "{markdown}");
    for (row, cycle) in rows.iter().zip(&cycles) {
        let payload = cycle["payload_t"].as_f64().unwrap();
        let dumped = cycle["dumped_t"].as_f64().unwrap();
        // The most soil in the bucket is at least what was weighed, and what reached the
        // truck is what the run reported.
        assert!(
            row.0 >= payload - 0.01 && row.0 < payload + 0.3,
            "{row:?} vs {payload}"
        );
        assert!((row.1 - dumped).abs() < 0.05, "{row:?} vs {dumped}");
    }
    assert!(markdown.contains("supervisor enabled"), "{markdown}");

    // The same log exported as Parquet: DuckDB finds the report's cycles in it.
    let dataset = dir.path().join("dataset");
    let said = exc_ok(&[
        "export",
        log.to_str().unwrap(),
        "--out",
        dataset.to_str().unwrap(),
    ]);
    println!("{said}");
    assert!(said.contains("2 cycle(s)"), "{said}");
    if let Some(exported) = exc_system_tests::duckdb_rows(&dataset, "cycles") {
        assert_eq!(exported.len(), 2, "{exported:?}");
        for (row, cycle) in rows.iter().zip(&exported) {
            // exc run's recorder files the simulated machine as `sim`.
            assert_eq!(cycle["machine"], "sim");
            assert_eq!(cycle["run"], "run");
            let most = cycle["payload_t"].as_f64().unwrap();
            let dumped = cycle["dumped_t"].as_f64().unwrap();
            assert!(
                (most - row.0).abs() < 0.005,
                "{most} vs the report's {}",
                row.0
            );
            assert!(
                (dumped - row.1).abs() < 0.005,
                "{dumped} vs the report's {}",
                row.1
            );
            assert!(cycle["fill_ratio"].as_f64().unwrap() > 0.5, "{cycle}");
            assert_eq!(cycle["halted"], false, "{cycle}");
            // The plan the cycle followed, and the terrain fit it was made from: seen
            // before the cut began, and the slope the plan says it is for.
            assert_eq!(cycle["plan_valid"], true, "{cycle}");
            assert!(cycle["plan_tau_s"].as_f64().unwrap() > 1.0, "{cycle}");
            assert!(
                cycle["plan_pattern_peak_n"].as_f64().unwrap() > 50e3,
                "{cycle}"
            );
            assert_eq!(cycle["features_valid"], true, "{cycle}");
            let seen = cycle["features_t_s"].as_f64().unwrap();
            assert!(seen <= cycle["start_s"].as_f64().unwrap() + 1e-9, "{cycle}");
            let slope = |k: &str| cycle[k].as_f64().unwrap();
            assert!(
                (slope("plan_terrain_slope_rad") - slope("features_slope_rad")).abs() < 1e-12,
                "{cycle}"
            );
        }
        // The second cut was planned for the trench the first one left.
        let depth = |c: &serde_json::Value| c["features_max_depth_m"].as_f64().unwrap();
        assert!(
            depth(&exported[1]) < depth(&exported[0]) - 0.2,
            "{exported:?}"
        );
        let events = exc_system_tests::duckdb_rows(&dataset, "events").unwrap();
        assert!(
            events.iter().any(|e| e["text"]
                .as_str()
                .unwrap_or("")
                .contains("supervisor enabled")),
            "{events:?}"
        );
        let series = exc_system_tests::duckdb_rows(&dataset, "series").unwrap();
        let estimated = series.iter().filter(|s| s["estimate_n"].is_f64()).count();
        assert!(estimated > 1000, "{estimated} estimate samples");
        assert!(
            series
                .iter()
                .any(|s| s["true_force_n"].as_f64().unwrap_or(0.0) > 10e3)
        );
    }

    // A recorder killed mid-run leaves a cut file: the report covers what is there.
    let bytes = std::fs::read(log).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let cut_out = dir.path().join("cut");
    exc_ok(&[
        "report",
        cut.to_str().unwrap(),
        "--out",
        cut_out.to_str().unwrap(),
    ]);
    let markdown = std::fs::read_to_string(cut_out.join("report.md")).unwrap();
    assert!(markdown.contains("The log is truncated"), "{markdown}");
    assert!(cut_out.join("force.svg").exists());
    // An export is all or nothing: a cut log among good ones is refused, naming it, and
    // nothing is written.
    let refused = dir.path().join("refused");
    exc_refused(
        &[
            "export",
            log.to_str().unwrap(),
            cut.to_str().unwrap(),
            "--out",
            refused.to_str().unwrap(),
        ],
        cut.to_str().unwrap(),
    );
    assert!(!refused.exists(), "an export that failed wrote something");
}

#[test]
fn a_file_that_is_not_a_log_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let bogus = dir.path().join("notes.mcap");
    std::fs::write(&bogus, "these are not the logs you are looking for").unwrap();
    let dataset = dir.path().join("dataset");
    for file in [bogus.to_str().unwrap(), "no/such/file.mcap"] {
        exc_refused(
            &["report", file, "--out", dir.path().to_str().unwrap()],
            file,
        );
        exc_refused(&["export", file, "--out", dataset.to_str().unwrap()], file);
    }
    assert!(!dir.path().join("report.md").exists());
    assert!(!dataset.exists());
}
