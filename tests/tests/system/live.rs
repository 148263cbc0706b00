//! The live view: `exc run --foxglove ADDR` serves the set's channels over the Foxglove
//! WebSocket protocol. An independent client (Python `websockets`, not the SDK) sees the
//! channels advertised with the recorder's schemas, subscribes and decodes messages of a
//! running lockstep set, gets the protocol's error for a malformed message, and keeps
//! receiving while a second client stalls; the set digs its cycles meanwhile.

#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};

use exc_system_tests::{binary, unique_prefix, workspace};

#[test]
fn a_foxglove_client_sees_the_running_set_and_keeps_receiving_while_another_stalls() {
    if !exc_system_tests::python_has("websockets") {
        return;
    }
    let port = exc_system_tests::free_port();
    let addr = format!("127.0.0.1:{port}");
    let run = Command::new(binary("exc"))
        .args([
            "run",
            "--clock",
            "lockstep",
            "--cycles",
            "2",
            "--json",
            "--foxglove",
            &addr,
        ])
        .current_dir(workspace())
        .env(exc_messages::channels::PREFIX_ENV, unique_prefix("live"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let client = Command::new("python3")
        .arg(workspace().join("tests/python/foxglove_client.py"))
        .arg(port.to_string())
        .output()
        .unwrap();
    let run = run.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        client.status.success(),
        "client: {}\nrun: {stderr}",
        String::from_utf8_lossy(&client.stderr)
    );
    assert!(run.status.success(), "{stdout}\n{stderr}");
    let cycles = stdout
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v.get("cycle").is_some() && v.get("payload_t").is_some())
        .count();
    assert_eq!(
        cycles, 2,
        "the set dug its cycles with the viewers on: {stdout}"
    );
    for viewer_halt in ["foxglove stopping", "foxglove joined"] {
        assert!(
            !stderr.contains(viewer_halt),
            "a viewer stopped the machine: {stderr}"
        );
    }

    let seen: serde_json::Value = serde_json::from_slice(&client.stdout).unwrap();
    println!("{seen:#}");
    for (topic, schema) in [
        ("/machine_state", "exc.MachineState"),
        ("/force_estimate", "exc.ForceEstimate"),
        ("/supervisor/status", "exc.SupervisorStatus"),
    ] {
        let channel = &seen["channels"][topic];
        assert_eq!(channel["schemaName"], schema, "{channel}");
        assert_eq!(channel["schemaEncoding"], "jsonschema");
        assert_eq!(channel["encoding"], "json");
        assert!(channel["schema_bytes"].as_u64().unwrap() > 100, "{channel}");
        // At nice 10 the viewer yields to everything else: under a loaded machine (the
        // test suite's other tests) it forwards less than its 50 Hz, but it forwards.
        assert!(
            seen["received"][topic].as_u64().unwrap() >= 3,
            "{topic}: {seen}\nthe viewer's log: {}",
            viewer_log(&stderr)
        );
    }
    // Every channel of the contract is advertised, with the recorder's schema.
    for info in exc_messages::channels::ALL {
        let topic = exc_record::topic_of(info.name);
        assert!(
            seen["channels"][&topic]["schema_bytes"].as_u64() > Some(100),
            "{topic} not advertised: {}",
            seen["channels"]
        );
    }
    // Decoded: the messages are the contract's.
    let state = &seen["samples"]["/machine_state"];
    assert_eq!(
        state["joint_angle_rad"].as_array().unwrap().len(),
        3,
        "{state}"
    );
    assert!(seen["samples"]["/force_estimate"]["force_norm_n"].is_number());
    // A malformed message is answered with the protocol's error status, not a hang-up.
    let status = &seen["after_garbage"];
    assert_eq!(status["level"], 2, "{status}");
    assert!(
        status["message"].as_str().unwrap().contains("Invalid"),
        "{status}"
    );
    // The first client kept receiving while the second stalled.
    assert!(
        seen["received_while_stalled"].as_u64().unwrap() >= 1,
        "{seen}"
    );
}

/// The lines of the set's log about the viewer (its own carry `[foxglove]`).
fn viewer_log(stderr: &str) -> String {
    stderr
        .lines()
        .filter(|l| l.contains("foxglove"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Follows a JSON Schema from `schema` (the root, for `$ref`s) along `field`.
fn field_schema<'a>(
    root: &'a serde_json::Value,
    mut at: &'a serde_json::Value,
    field: &str,
) -> Option<&'a serde_json::Value> {
    // Resolve `{"$ref": "#/$defs/X"}` (and an `allOf`/`anyOf` wrapper around one).
    let resolve = |mut v: &'a serde_json::Value| {
        for _ in 0..8 {
            if let Some(r) = v.get("$ref").and_then(|r| r.as_str()) {
                v = root.pointer(r.trim_start_matches('#'))?;
            } else if let Some(first) = v
                .get("allOf")
                .or_else(|| v.get("anyOf"))
                .and_then(|a| a.as_array()?.iter().find(|x| x.get("$ref").is_some()))
            {
                v = first;
            } else {
                return Some(v);
            }
        }
        None
    };
    at = resolve(at)?;
    resolve(at.get("properties")?.get(field)?)
}

#[test]
fn the_foxglove_layout_shows_only_fields_the_channels_have() {
    let text = std::fs::read_to_string(workspace().join("docs/foxglove/exc-layout.json")).unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut paths = Vec::new();
    fn collect(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(map) => {
                for (k, v) in map {
                    match (k.as_str(), v.as_str()) {
                        ("value" | "topicPath", Some(p)) => out.push(p.to_owned()),
                        _ => collect(v, out),
                    }
                }
            }
            serde_json::Value::Array(a) => a.iter().for_each(|v| collect(v, out)),
            _ => {}
        }
    }
    collect(&layout["configById"], &mut paths);
    assert!(paths.len() >= 6, "{paths:?}");
    for path in &paths {
        let (topic, fields) = path.split_once('.').unwrap_or((path, ""));
        let info = exc_messages::channels::ALL
            .iter()
            .find(|i| exc_record::topic_of(i.name) == topic)
            .unwrap_or_else(|| panic!("{path}: no channel {topic}"));
        let (_, _, schema) = exc_record::live::channel_schema(info);
        let root: serde_json::Value = serde_json::from_slice(&schema).unwrap();
        let mut at = &root;
        for field in fields.split('.').filter(|f| !f.is_empty()) {
            at = field_schema(&root, at, field)
                .unwrap_or_else(|| panic!("{path}: {topic} has no field {field}"));
        }
    }
    // The point cloud's topic is served too.
    assert!(text.contains(&exc_record::topic_of(
        exc_messages::channels::POINT_CLOUD_NAME
    )));
}
