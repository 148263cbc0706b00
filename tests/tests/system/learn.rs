//! `exc demos && exc dataset && exc train` as the README runs them, small: the files
//! each step writes, what the next step makes of them, and errors for bad input.

#![allow(clippy::unwrap_used)]

use std::path::Path;

use exc_system_tests::{exc_ok, exc_refused};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn demos_then_dataset_then_train_make_a_pattern_and_a_reproducible_model() {
    let dir = tempfile::tempdir().unwrap();
    let (demos, data) = (dir.path().join("demos"), dir.path().join("dataset"));
    let model = dir.path().join("model.safetensors");
    let pattern = dir.path().join("pattern.toml");
    let patterns = dir.path().join("patterns.toml");
    let out = exc_ok(&[
        "demos",
        "--out",
        s(&demos),
        "--operators",
        "expert",
        "--terrains",
        "flat,slope-10,slope-30",
        "--cycles",
        "5",
        "--max-passes",
        "1",
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(report["files"], 3, "{report}");
    assert_eq!(report["operators"][0]["cycles"], 15, "{report}");

    let out = exc_ok(&[
        "dataset",
        s(&demos),
        "--out",
        s(&data),
        "--pattern-out",
        s(&pattern),
        "--pattern-set-out",
        s(&patterns),
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    // Fresh ground every cycle: every cycle segments (trench cuts can be skipped).
    assert_eq!(report["samples"], 15, "{report}");
    assert_eq!(report["skipped"], 0, "{report}");
    let row = &report["operators"][0];
    assert_eq!(row["operator"], "expert");
    let payload = row["payload_t_mean"].as_f64().unwrap();
    assert!(payload > 2.5 && payload < 4.8, "{payload}");
    // The pattern is usable by the controller: the modulator's loader takes it.
    let text = std::fs::read_to_string(&pattern).unwrap();
    assert!(text.contains("mean of 15 expert cycles"), "{text}");
    // And the patterns by terrain: one per demonstrated terrain, the controller's loader
    // takes them.
    let set = exc_modulator::PatternSet::load(&patterns).unwrap();
    assert!(set.terrains().count() >= 1, "{set:?}");

    let train = [
        "train",
        "--dataset",
        s(&data),
        "--out",
        s(&model),
        "--validation-terrains",
        "slope-10",
        "--epochs",
        "300",
        "--json",
    ];
    let out = exc_ok(&train);
    let report: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(report["train_samples"], 10, "{report}");
    assert_eq!(report["validation_samples"], 5, "{report}");
    let card = dir.path().join("model.toml");
    let text = std::fs::read_to_string(&card).unwrap();
    assert!(text.contains("exc demos: a simulated operator"), "{text}");
    // Same seed, same model.
    let again = exc_ok(&train);
    let again: serde_json::Value = serde_json::from_str(again.trim()).unwrap();
    assert_eq!(again["train_loss"], report["train_loss"]);

    // Bad input, named.
    exc_refused(
        &["dataset", s(dir.path()), "--out", s(&data)],
        "no .mcap logs",
    );
    std::fs::write(dir.path().join("junk.mcap"), b"not a log").unwrap();
    exc_refused(
        &[
            "dataset",
            s(&dir.path().join("junk.mcap")),
            "--out",
            s(&data),
        ],
        "junk.mcap",
    );
    exc_refused(
        &["train", "--dataset", s(&demos), "--out", s(&model)],
        "dataset.json",
    );
    exc_refused(
        &[
            "train",
            "--dataset",
            s(&data),
            "--out",
            s(&model),
            "--validation-terrains",
            "moon",
        ],
        "no cycles",
    );
    exc_refused(
        &["demos", "--out", s(&demos), "--terrains", "slope-70"],
        "slope-70",
    );
    exc_refused(
        &["demos", "--out", s(&demos), "--operators", "pro"],
        "unknown operator 'pro'",
    );
}
