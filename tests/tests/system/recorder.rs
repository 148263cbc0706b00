//! The recorder across processes: every message of a 1 kHz, three-channel publisher ends
//! up in the log, and a recorder killed with SIGKILL leaves a file that `exc recover`
//! turns into a complete one holding everything up to at most a second before the kill.
//! Both files are also read by the Python `mcap` package as an independent check.

#![allow(clippy::unwrap_used)]

use std::time::Duration;

use exc_system_tests::{Proc, binary, eventually, python_read, unique_prefix};

const TOPICS: [&str; 3] = ["/machine_state", "/force_estimate", "/sim/ground_truth"];

fn recorder_following(prefix: &str, out: &std::path::Path) -> Proc {
    let recorder = Proc::start(
        &binary("exc-recorder"),
        &["--out", out.to_str().unwrap(), "--flush-ms", "500"],
        prefix,
    );
    // The recorder writes the MCAP header at once; wait for that before publishing.
    assert!(eventually(Duration::from_secs(10), || out.exists()));
    recorder
}

#[test]
fn every_message_of_three_1khz_channels_is_recorded() {
    let prefix = unique_prefix("rec-all");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("all.mcap");
    let mut recorder = recorder_following(&prefix, &out);
    let count = 5_000; // 5 s at 1 kHz
    let mut publisher = Proc::start(
        &binary("exc-demo-publisher"),
        &["--rate-hz", "1000", "--count", &count.to_string()],
        &prefix,
    );
    let status = publisher
        .wait_for(Duration::from_secs(60))
        .expect("publisher ends");
    assert!(status.success(), "publisher: {status}");
    std::thread::sleep(Duration::from_millis(300));
    recorder.signal(libc::SIGTERM);
    let status = recorder
        .wait_for(Duration::from_secs(10))
        .expect("recorder stops");
    assert!(status.success(), "recorder: {status}");

    let read = exc_record::read_log(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(read.truncated, None, "a cleanly stopped log is complete");
    for topic in TOPICS {
        let seqs: Vec<u64> = read
            .topic(topic)
            .map(|m| m.json["header"]["seq"].as_u64().unwrap())
            .collect();
        assert_eq!(seqs, (0..count).collect::<Vec<_>>(), "{topic}");
    }
    let meta = &read.metadata[exc_record::RECORDER_METADATA];
    assert_eq!(meta["dropped_total"], "0");
    assert_eq!(meta["written.machine_state"], count.to_string());

    if let Some(python) = python_read(&out) {
        for topic in TOPICS {
            let entry = &python["topics"][topic];
            assert_eq!(entry["count"], count, "{topic}");
            assert_eq!(entry["gaps"], 0, "{topic}");
            assert_eq!(entry["first_seq"]["demo-publisher"], 0);
            assert_eq!(entry["encoding"], "json");
        }
        assert_eq!(python["metadata"]["exc.recorder"]["dropped_total"], "0");
    }
}

#[test]
fn a_killed_recorder_leaves_a_recoverable_log() {
    let prefix = unique_prefix("rec-kill");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed.mcap");
    let fixed = dir.path().join("fixed.mcap");
    let mut recorder = recorder_following(&prefix, &out);
    let _publisher = Proc::start(
        &binary("exc-demo-publisher"),
        &["--rate-hz", "1000"],
        &prefix,
    );
    std::thread::sleep(Duration::from_secs(3));
    let killed_at_ns = exc_bus::monotonic_ns();
    recorder.signal(libc::SIGKILL);
    recorder.wait_for(Duration::from_secs(5)).expect("killed");
    exc_system_tests::cleanup_dead_nodes();

    let (status, stdout) = Proc::start_captured(
        &binary("exc"),
        &["recover", out.to_str().unwrap(), fixed.to_str().unwrap()],
        &prefix,
    )
    .output(Duration::from_secs(30));
    assert!(status.success(), "exc recover: {status}");
    assert!(stdout.contains("recovered"), "{stdout}");

    let read = exc_record::read_log(&std::fs::read(&fixed).unwrap()).unwrap();
    assert_eq!(read.truncated, None);
    for topic in TOPICS {
        let stamps: Vec<u64> = read.topic(topic).map(|m| m.log_time_ns).collect();
        let seqs: Vec<u64> = read
            .topic(topic)
            .map(|m| m.json["header"]["seq"].as_u64().unwrap())
            .collect();
        // Complete from the first message on, without holes.
        assert_eq!(seqs, (0..seqs.len() as u64).collect::<Vec<_>>(), "{topic}");
        let last = *stamps.last().expect("messages recovered");
        let lost_ns = killed_at_ns.saturating_sub(last);
        assert!(
            lost_ns <= 1_000_000_000,
            "{topic}: last recovered message {} ms before the kill",
            lost_ns / 1_000_000
        );
    }
    if let Some(python) = python_read(&fixed) {
        for topic in TOPICS {
            assert!(
                python["topics"][topic]["count"].as_u64().unwrap() > 2_000,
                "{topic}"
            );
            assert_eq!(python["topics"][topic]["gaps"], 0);
        }
        assert!(python["metadata"].get("exc.recovery").is_some());
    }
}

#[test]
fn recover_refuses_a_file_that_is_not_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"definitely not mcap").unwrap();
    let out = dir.path().join("out.mcap");
    let (status, _) = Proc::start_captured(
        &binary("exc"),
        &["recover", bad.to_str().unwrap(), out.to_str().unwrap()],
        "unused",
    )
    .output(Duration::from_secs(10));
    assert_eq!(status.code(), Some(2));
}

#[test]
fn recover_with_a_bad_input_leaves_an_existing_output_untouched() {
    // Issue 13: `exc recover bad.mcap precious.mcap` truncated precious.mcap to 0 bytes.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"definitely not mcap").unwrap();
    let precious = dir.path().join("precious.mcap");
    let log = b"\x89MCAP0\r\n a log someone needs".repeat(1000);
    std::fs::write(&precious, &log).unwrap();
    let (status, _) = Proc::start_captured(
        &binary("exc"),
        &["recover", bad.to_str().unwrap(), precious.to_str().unwrap()],
        "unused",
    )
    .output(Duration::from_secs(10));
    assert_eq!(status.code(), Some(2));
    assert_eq!(
        std::fs::read(&precious).unwrap(),
        log,
        "the output is as it was"
    );
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(left.len(), 2, "no partial file beside it: {left:?}");
    // The same file under two names is refused too, before anything is written.
    let alias = format!("{}/./precious.mcap", dir.path().display());
    let (status, _) = Proc::start_captured(
        &binary("exc"),
        &["recover", precious.to_str().unwrap(), &alias],
        "unused",
    )
    .output(Duration::from_secs(10));
    assert_eq!(status.code(), Some(2));
    assert_eq!(std::fs::read(&precious).unwrap(), log);
}

#[test]
fn an_unwritable_log_path_is_a_clear_startup_error() {
    let prefix = unique_prefix("rec-bad");
    let mut recorder = Proc::start(
        &binary("exc-recorder"),
        &["--out", "/nonexistent/dir/x.mcap"],
        &prefix,
    );
    let status = recorder.wait_for(Duration::from_secs(10)).expect("exits");
    assert!(!status.success());
}

#[test]
fn a_recorder_that_falls_behind_counts_what_it_lost() {
    let prefix = unique_prefix("rec-behind");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("behind.mcap");
    let mut recorder = recorder_following(&prefix, &out);
    let count = 4_000u64;
    let mut publisher = Proc::start(
        &binary("exc-demo-publisher"),
        &["--rate-hz", "1000", "--count", &count.to_string()],
        &prefix,
    );
    std::thread::sleep(Duration::from_millis(800));
    // Freeze the recorder for longer than its one-second buffers last.
    recorder.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(2_500));
    recorder.signal(libc::SIGCONT);
    let status = publisher
        .wait_for(Duration::from_secs(60))
        .expect("publisher ends");
    assert!(status.success());
    std::thread::sleep(Duration::from_millis(300));
    recorder.signal(libc::SIGTERM);
    assert!(
        recorder
            .wait_for(Duration::from_secs(10))
            .expect("stops")
            .success()
    );

    let read = exc_record::read_log(&std::fs::read(&out).unwrap()).unwrap();
    let meta = &read.metadata[exc_record::RECORDER_METADATA];
    for (topic, channel) in [
        ("/machine_state", "machine_state"),
        ("/force_estimate", "force_estimate"),
    ] {
        let written = read.topic(topic).count() as u64;
        let dropped: u64 = meta[&format!("dropped.{channel}")].parse().unwrap();
        assert!(dropped > 0, "{topic}: a frozen recorder must report losses");
        assert_eq!(
            written + dropped,
            count,
            "{topic}: written {written} + dropped {dropped}"
        );
        assert_eq!(meta[&format!("written.{channel}")], written.to_string());
    }
    if let Some(python) = python_read(&out) {
        assert!(python["topics"]["/machine_state"]["gaps"].as_u64().unwrap() > 0);
    }
}

/// Bytes of the chunk records of an MCAP file: (offset, body length).
fn chunks_of(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut pos = 8;
    while pos + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if bytes[pos] == 0x06 {
            out.push((pos, len));
        }
        if bytes[pos] == 0x0f {
            break;
        }
        pos += 9 + len;
    }
    out
}

#[test]
fn a_damaged_chunk_is_reported_and_recovery_keeps_everything_else() {
    // Issue 13: a flipped byte passed `exc report` without a word and `exc recover` wrote
    // fresh CRCs over it; a damaged chunk length lost every later chunk.
    let prefix = unique_prefix("rec-damage");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("clean.mcap");
    let mut recorder = recorder_following(&prefix, &out);
    let count = 3_000u64;
    let mut publisher = Proc::start(
        &binary("exc-demo-publisher"),
        &["--rate-hz", "1000", "--count", &count.to_string()],
        &prefix,
    );
    assert!(
        publisher
            .wait_for(Duration::from_secs(60))
            .unwrap()
            .success()
    );
    std::thread::sleep(Duration::from_millis(300));
    recorder.signal(libc::SIGTERM);
    assert!(
        recorder
            .wait_for(Duration::from_secs(10))
            .unwrap()
            .success()
    );
    let clean = std::fs::read(&out).unwrap();
    let chunks = chunks_of(&clean);
    assert!(chunks.len() >= 4, "{} chunks", chunks.len());

    for (what, damage) in [("flipped byte", 0usize), ("chunk length", 1)] {
        let mut bytes = clean.clone();
        let (offset, len) = chunks[if damage == 0 { 2 } else { 0 }];
        if damage == 0 {
            bytes[offset + 9 + len - 40] ^= 0x04;
        } else {
            bytes[offset + 1..offset + 9].copy_from_slice(&(len as u64 * 3).to_le_bytes());
        }
        let damaged = dir.path().join(format!("damaged-{damage}.mcap"));
        std::fs::write(&damaged, &bytes).unwrap();

        let report = dir.path().join(format!("report-{damage}"));
        let output = exc_system_tests::exc(&[
            "report",
            damaged.to_str().unwrap(),
            "--out",
            report.to_str().unwrap(),
        ]);
        assert!(
            output.status.success(),
            "{what}: exc report {}",
            String::from_utf8_lossy(&output.stderr)
        );
        let markdown = std::fs::read_to_string(report.join("report.md")).unwrap();
        assert!(
            markdown.contains("The log is damaged"),
            "{what}: {markdown}"
        );
        let at = offset + damage; // a damaged length is named at its field
        assert!(
            markdown.contains(&format!("bytes {at}..")),
            "{what}: {markdown}"
        );

        let fixed = dir.path().join(format!("fixed-{damage}.mcap"));
        // An existing, world-readable output is replaced by a private one (it stayed 0644).
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::write(&fixed, b"an older recovery").unwrap();
            std::fs::set_permissions(&fixed, std::fs::Permissions::from_mode(0o644)).unwrap();
        }
        let stdout = exc_system_tests::exc_ok(&[
            "recover",
            damaged.to_str().unwrap(),
            fixed.to_str().unwrap(),
        ]);
        assert!(
            stdout.contains("1 damaged stretch(es) dropped"),
            "{what}: {stdout}"
        );
        let mode = std::os::unix::fs::PermissionsExt::mode(
            &std::fs::metadata(&fixed).unwrap().permissions(),
        ) & 0o777;
        assert_eq!(mode, 0o600, "{what}: the recovered log is private");
        let read = exc_record::read_log(&std::fs::read(&fixed).unwrap()).unwrap();
        assert!(read.damage.is_empty() && read.truncated.is_none());
        let states = read.topic("/machine_state").count() as u64;
        if damage == 0 {
            assert!(
                states < count && states > count * 2 / 3,
                "{what}: {states} of {count} states kept, only the damaged chunk lost"
            );
        } else {
            assert_eq!(states, count, "{what}: the chunk is read by its contents");
        }
        if let Some(python) = python_read(&fixed) {
            assert_eq!(python["topics"]["/machine_state"]["count"], states);
        }
    }
    if python_read(&out).is_some() {
        // The independent reader with CRC checks rejects the flipped byte too.
        let script = exc_system_tests::workspace().join("tests/python/read_mcap.py");
        let output = std::process::Command::new("python3")
            .arg(script)
            .arg(dir.path().join("damaged-0.mcap"))
            .output()
            .unwrap();
        assert!(!output.status.success(), "python accepted a damaged chunk");
    }
}
