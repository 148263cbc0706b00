//! The standing bad-input suite (issue 13): every numeric setting of the shipped
//! configuration corrupted in turn (a string, NaN, ±1e300, u64::MAX), and every numeric
//! command-line flag at its extremes. Nothing panics; a command refuses with exit code 2
//! naming the file or the flag, a process exits non-zero naming its file. (MCAP damage is
//! the other part: `shared/record/tests/damage.rs`.)

#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use exc_system_tests::{binary, unique_prefix, workspace};

/// The values every numeric setting is corrupted to, one at a time.
const CORRUPTIONS: [&str; 5] = ["\"oops\"", "nan", "1e300", "-1e300", "18446744073709551615"];

/// `key = <number>` lines of a TOML text: (line index, text before the value, after it).
fn numeric_lines(text: &str) -> Vec<(usize, String, String)> {
    let mut seen: std::collections::HashMap<String, usize> = Default::default();
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let Some((key, rest)) = line.split_once('=') else {
            continue;
        };
        let key = key.trim();
        if key.is_empty()
            || key.starts_with('#')
            || !key
                .chars()
                .all(|c| c.is_alphanumeric() || "_.-".contains(c))
        {
            continue;
        }
        let rest = rest.trim_start();
        let end = rest
            .find(|c: char| c.is_whitespace() || c == '#')
            .unwrap_or(rest.len());
        let value = &rest[..end];
        let numeric = !value.is_empty()
            && value.starts_with(|c: char| c.is_ascii_digit() || c == '-')
            && value.parse::<f64>().is_ok();
        // A key repeated in an array of tables (a pattern's samples) is tried twice, not
        // 131 times: the same code reads them all.
        let count = seen.entry(key.to_owned()).or_default();
        *count += 1;
        if !numeric || *count > 2 {
            continue;
        }
        let at = line.len() - rest.len();
        out.push((i, line[..at].to_owned(), rest[end..].to_owned()));
    }
    out
}

fn copy_config(to: &Path) {
    let status = Command::new("cp")
        .arg("-r")
        .arg(workspace().join("config"))
        .arg(to)
        .status()
        .unwrap();
    assert!(status.success());
}

/// Runs `command` for at most `limit`: (exit code, stderr), `None` if it was still
/// running (and was killed).
fn run_for(command: &mut Command, limit: Duration) -> Option<(i32, String)> {
    let mut child = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut stderr = String::new();
            std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
            return Some((status.code().unwrap_or(-1), stderr));
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn every_corrupted_setting_is_refused_naming_its_file() {
    let dir = tempfile::tempdir().unwrap();
    copy_config(dir.path());
    let config = dir.path().join("config");
    let model = config.join("planner/model.toml");
    let sim = |learned: bool| {
        let mut c = Command::new(binary("exc"));
        c.current_dir(dir.path())
            .env(exc_messages::channels::PREFIX_ENV, unique_prefix("bad-cfg"))
            .args(["sim", "--scenario", "flat-clay", "--config"])
            .arg(&config);
        if learned {
            c.args(["--planner", "learned", "--model"]).arg(&model);
        }
        c
    };
    let campaign = || {
        let mut c = Command::new(binary("exc"));
        c.current_dir(dir.path())
            .env(exc_messages::channels::PREFIX_ENV, unique_prefix("bad-cfg"))
            .args(["experiments", "--campaign", "1", "--config"])
            .arg(&config)
            .arg("--model")
            .arg(&model);
        c
    };
    let process = |name: &str| {
        let mut c = Command::new(binary(name));
        c.env(exc_messages::channels::PREFIX_ENV, unique_prefix("bad-cfg"))
            .arg("--config")
            .arg(&config);
        c
    };
    // (file, how it is read, whether it is read by a command (exit 2) or a process)
    type Reader<'a> = Box<dyn Fn() -> Command + 'a>;
    let files: Vec<(&str, Reader, bool)> = vec![
        ("excavator.toml", Box::new(|| sim(false)), true),
        ("soil.toml", Box::new(|| sim(false)), true),
        ("control.toml", Box::new(|| sim(false)), true),
        ("dmp.toml", Box::new(|| sim(false)), true),
        ("scenarios/flat-clay.toml", Box::new(|| sim(false)), true),
        ("expert/taught-pattern.toml", Box::new(|| sim(false)), true),
        ("expert/pattern.toml", Box::new(|| sim(true)), true),
        ("lidar-features.toml", Box::new(|| sim(true)), true),
        ("planner/model.toml", Box::new(|| sim(true)), true),
        ("campaign.toml", Box::new(campaign), true),
        (
            "supervisor.toml",
            Box::new(|| process("exc-supervisor")),
            false,
        ),
        (
            "sensor-driver.toml",
            Box::new(|| process("exc-sensor-driver")),
            false,
        ),
    ];
    let start = Instant::now();
    let (mut cases, mut failures) = (0, Vec::new());
    for (file, reader, command) in &files {
        let path = config.join(file);
        let shipped = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = shipped.lines().collect();
        let name = Path::new(file).file_name().unwrap().to_str().unwrap();
        let mut corrupted: Vec<(String, String)> = Vec::new();
        let numeric = numeric_lines(&shipped);
        for (i, before, after) in &numeric {
            for value in CORRUPTIONS {
                // Any u64 is a seed.
                if before.trim_start().starts_with("seed") && value == CORRUPTIONS[4] {
                    continue;
                }
                let mut text = lines.clone();
                let line = format!("{before}{value}{after}");
                text[*i] = &line;
                corrupted.push((format!("{file}:{} = {value}", i + 1), text.join("\n")));
            }
        }
        // An unknown key, and the file cut off inside its first value (a full disk).
        corrupted.push((
            format!("{file}: unknown key"),
            format!("no_such_key = 1\n{shipped}"),
        ));
        if let Some((i, before, _)) = numeric.first() {
            let mut text = lines[..*i].join("\n");
            text.push('\n');
            text.push_str(before);
            corrupted.push((format!("{file}: cut off at line {}", i + 1), text));
        }
        for (what, text) in corrupted {
            cases += 1;
            std::fs::write(&path, text).unwrap();
            match run_for(&mut reader(), Duration::from_secs(20)) {
                None => failures.push(format!("{what}: accepted (still running)")),
                Some((code, stderr)) => {
                    let refused = if *command { code == 2 } else { code != 0 };
                    if !refused || !stderr.contains(name) || stderr.contains("panicked") {
                        let last = stderr.lines().last().unwrap_or_default();
                        failures.push(format!("{what}: exit {code}: {last}"));
                    }
                }
            }
        }
        std::fs::write(&path, &shipped).unwrap();
    }
    println!(
        "{cases} corrupted configurations, {} not refused, in {:.1} s",
        failures.len(),
        start.elapsed().as_secs_f64()
    );
    assert!(cases > 300, "{cases}");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn every_numeric_flag_at_its_extremes_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let model = format!("{out}/model.safetensors");
    let demos = format!("{out}/demos");
    // (arguments before the flag, the flag, values that must be refused)
    let cases: Vec<(Vec<&str>, &str, Vec<&str>)> = vec![
        (
            vec!["run"],
            "--cycles",
            vec!["0", "-1", "NaN", "1e300", "18446744073709551615"],
        ),
        (
            vec!["launch", "config/demo.toml"],
            "--seconds",
            vec!["0", "-1", "NaN", "inf", "1e300", "1e19"],
        ),
        (
            vec!["topics"],
            "--seconds",
            vec!["-1", "NaN", "inf", "1e300"],
        ),
        (
            vec!["reset"],
            "--timeout",
            vec!["0", "-1", "NaN", "inf", "1e300"],
        ),
        (
            vec!["experiments"],
            "--campaign",
            vec!["0", "-1", "NaN", "1e300", "100001", "18446744073709551616"],
        ),
        (
            vec!["experiments", "--campaign", "2"],
            "--first-seed",
            vec!["-1", "NaN", "18446744073709551615"],
        ),
        (
            vec!["sim"],
            "--seed",
            vec!["-1", "NaN", "1e300", "18446744073709551616"],
        ),
        (
            vec!["sim"],
            "--set",
            vec![
                "terrain.roughness_m=NaN",
                "terrain.roughness_m=1e300",
                "terrain.roughness_m=-1",
                "soil.cohesion_pa=inf",
            ],
        ),
        (
            vec!["demos", "--out", &demos],
            "--cycles",
            vec!["0", "-1", "NaN", "1e300", "18446744073709551615"],
        ),
        (vec!["demos", "--out", &demos], "--seed", vec!["-1", "NaN"]),
        (
            vec!["demos", "--out", &demos],
            "--max-passes",
            vec!["0", "-1", "NaN", "18446744073709551615"],
        ),
        (
            vec!["train", "--dataset", out, "--out", &model],
            "--epochs",
            vec!["0", "-1", "NaN", "18446744073709551615"],
        ),
        (
            vec!["train", "--dataset", out, "--out", &model],
            "--learning-rate",
            vec!["0", "-1", "NaN", "inf", "1e300"],
        ),
        (
            vec!["train", "--dataset", out, "--out", &model],
            "--weight-decay",
            vec!["-1", "NaN", "inf", "1e300"],
        ),
        (
            vec!["train", "--dataset", out, "--out", &model],
            "--input-noise",
            vec!["-1", "NaN", "inf", "1e300"],
        ),
        (
            vec!["train", "--dataset", out, "--out", &model],
            "--hidden",
            vec!["0", "-1", "18446744073709551615"],
        ),
        (
            vec!["experiments"],
            "--seeds",
            vec!["0", "-1", "NaN", "18446744073709551615"],
        ),
        (
            vec!["experiments"],
            "--first-seed",
            vec!["-1", "NaN", "1e300"],
        ),
        (
            vec!["experiments"],
            "--roughness-m",
            vec!["-1", "NaN", "inf", "1e300"],
        ),
        (
            vec!["bench"],
            "--seconds",
            vec!["0", "-1", "NaN", "inf", "1e300"],
        ),
        (
            vec!["bench", "loop"],
            "--predictive-wait",
            vec!["60", "x/250", "-1/250", "300/200", "60/900", "60/0"],
        ),
    ];
    let (mut count, mut failures) = (0, Vec::new());
    for (before, flag, values) in cases {
        for value in values {
            count += 1;
            let arg = format!("{flag}={value}");
            let mut command = Command::new(binary("exc"));
            command
                .current_dir(workspace())
                .env(
                    exc_messages::channels::PREFIX_ENV,
                    unique_prefix("bad-flag"),
                )
                .args(&before)
                .arg(&arg);
            let what = format!("exc {} {arg}", before.join(" "));
            match run_for(&mut command, Duration::from_secs(20)) {
                None => failures.push(format!("{what}: accepted (still running)")),
                Some((code, stderr)) => {
                    // The flag, or the key of a --set, is named.
                    let named = flag.trim_start_matches('-');
                    let key = value.split('=').next().unwrap_or_default();
                    let names = stderr.contains(named) || (flag == "--set" && stderr.contains(key));
                    if code != 2 || !names || stderr.contains("panicked") {
                        let last = stderr.lines().last().unwrap_or_default();
                        failures.push(format!("{what}: exit {code}: {last}"));
                    }
                }
            }
        }
    }
    println!(
        "{count} flags at their extremes, {} not refused",
        failures.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
