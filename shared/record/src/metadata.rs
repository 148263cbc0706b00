//! A log's identity in its metadata: which machine it is of, and what else the run says.

/// The machine a log is of: `explicit` (a flag, or `EXC_MACHINE_ID`), else the host name,
/// else `unknown`. `exc export` files logs by it.
pub fn machine_id(explicit: Option<&str>) -> String {
    if let Some(id) = explicit.filter(|id| !id.is_empty()) {
        return id.to_owned();
    }
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname NUL-terminates within it or
    // truncates, and the last byte stays 0.
    let ok = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len() - 1) } == 0;
    let end = buf.iter().position(|b| *b == 0).unwrap_or(0);
    if ok && end > 0 {
        String::from_utf8_lossy(&buf[..end]).into_owned()
    } else {
        "unknown".to_owned()
    }
}

/// What a recorder says of its log: the machine, the service prefix, when it started
/// (Unix and monotonic time), its clock; then `extra` (`--meta`), which overrides.
pub fn recorder_metadata(
    machine: Option<&str>,
    prefix: &str,
    monotonic_ns: u64,
    extra: &[(String, String)],
) -> Vec<(String, String)> {
    let unix_s = std::time::UNIX_EPOCH
        .elapsed()
        .unwrap_or_default()
        .as_secs_f64();
    let mut metadata: Vec<(String, String)> = [
        ("machine", machine_id(machine)),
        ("prefix", prefix.to_owned()),
        ("started_unix_s", format!("{unix_s:.3}")),
        ("started_monotonic_ns", monotonic_ns.to_string()),
        ("clock", "realtime".to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    for (key, value) in extra {
        metadata.retain(|(k, _)| k != key);
        metadata.push((key.clone(), value.clone()));
    }
    metadata
}

/// `metadata` as the `(key, value)` pairs [`crate::McapLog::create`] takes.
pub fn pairs(metadata: &[(String, String)]) -> Vec<(&str, &str)> {
    metadata
        .iter()
        .map(|(k, v)| (k.as_str(), v.as_str()))
        .collect()
}

/// `KEY=VALUE` of a `--meta` flag.
pub fn parse_meta(text: &str) -> Result<(String, String), String> {
    match text.split_once('=') {
        Some((key, value)) if !key.is_empty() => Ok((key.to_owned(), value.to_owned())),
        _ => Err(format!("{text:?}: expected KEY=VALUE")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_machine_is_the_one_named_else_this_host() {
        assert_eq!(machine_id(Some("excavator-07")), "excavator-07");
        let host = machine_id(None);
        assert!(!host.is_empty());
        assert_eq!(machine_id(Some("")), host);
    }

    #[test]
    fn extra_metadata_overrides_the_recorders_own() {
        let extra = [
            ("clock".to_owned(), "lockstep".to_owned()),
            ("mode".to_owned(), "nominal".to_owned()),
        ];
        let m = recorder_metadata(Some("sim"), "exc", 42, &extra);
        let get = |k: &str| {
            m.iter()
                .filter(|(key, _)| key == k)
                .map(|(_, v)| v.as_str())
                .collect::<Vec<_>>()
        };
        assert_eq!(get("clock"), ["lockstep"]);
        assert_eq!(get("mode"), ["nominal"]);
        assert_eq!(get("machine"), ["sim"]);
        assert_eq!(get("started_monotonic_ns"), ["42"]);
    }

    #[test]
    fn meta_flags_are_key_value_pairs() {
        assert_eq!(
            parse_meta("mode=nominal"),
            Ok(("mode".into(), "nominal".into()))
        );
        assert_eq!(parse_meta("note=a=b"), Ok(("note".into(), "a=b".into())));
        assert!(parse_meta("=x").is_err() && parse_meta("novalue").is_err());
    }
}
