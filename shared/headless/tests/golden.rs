//! The six scenarios' cycles, number for number: a change that is meant not to change a
//! result (a faster plant, a refactor) must leave every one of them identical to the last
//! bit. The numbers are in `tests/golden/six-scenarios.json`; after a change that is
//! meant to change results, regenerate them with `EXC_BLESS=1 cargo test -p exc-headless
//! --test golden` and say why in the commit.

use std::path::PathBuf;

use exc_headless::{CycleSetup, Mode, run_cycle};

use exc_plant::scenario::SHIPPED as SCENARIOS;

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn the_six_scenarios_give_the_recorded_numbers_to_the_last_bit() {
    let config = dir().join("../../config");
    let mut now = serde_json::Map::new();
    for scenario in SCENARIOS {
        let setup = CycleSetup::load(&config, scenario, &[]).unwrap();
        for mode in [Mode::OpenLoop, Mode::Nominal, Mode::Modulated] {
            let result = run_cycle(&setup, mode, false, |_| {}).unwrap();
            let key = format!("{scenario} {}", mode.name());
            now.insert(key, serde_json::to_value(&result).unwrap());
        }
    }
    // Compared as text: the JSON's shortest round-trip decimals are the f64s themselves
    // (serde_json's parser may be an ulp off, its printer is exact).
    let text = serde_json::to_string_pretty(&now).unwrap() + "\n";
    let path = dir().join("tests/golden/six-scenarios.json");
    if std::env::var_os("EXC_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, text).unwrap();
        return;
    }
    let recorded = std::fs::read_to_string(&path).unwrap();
    let mut case = "";
    let changed: Vec<String> = recorded
        .lines()
        .zip(text.lines())
        .filter_map(|(was, is)| {
            if is.ends_with(": {") {
                case = is;
            }
            (was != is).then(|| format!("{case} {} → {}", was.trim(), is.trim()))
        })
        .collect();
    assert_eq!(
        recorded.lines().count(),
        text.lines().count(),
        "cases or fields changed"
    );
    assert!(
        changed.is_empty(),
        "{} changed:\n{}",
        changed.len(),
        changed.join("\n")
    );
}
