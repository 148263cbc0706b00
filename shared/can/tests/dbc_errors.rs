//! DBC files the codec must refuse, and how it says so.

use exc_can::{Dbc, DbcError};

/// A valid one-message DBC with `signals` in place of the signal lines.
fn with_signals(signals: &str) -> String {
    format!("VERSION \"\"\n\nBS_:\n\nBU_: A B\n\nBO_ 2365526144 Test: 8 A\n{signals}\n")
}

const COUNTER_AND_CHECKSUM: &str =
    " SG_ Counter : 48|4@1+ (1,0) [0|15] \"\" B\n SG_ Checksum : 56|8@1+ (1,0) [0|255] \"\" B";

fn invalid_detail(text: &str) -> String {
    match Dbc::parse(text, "test.dbc") {
        Err(DbcError::Invalid {
            source_name,
            message,
            detail,
        }) => {
            assert_eq!(source_name, "test.dbc");
            assert_eq!(message, "Test");
            detail
        }
        other => panic!("expected a layout error, got {other:?}"),
    }
}

#[test]
fn the_baseline_is_valid() {
    let text = with_signals(&format!(
        " SG_ Value : 0|16@1+ (1,0) [0|0] \"\" B\n{COUNTER_AND_CHECKSUM}"
    ));
    let dbc = Dbc::parse(&text, "test.dbc").expect("valid");
    assert_eq!(dbc.messages()[0].signals().len(), 3);
}

#[test]
fn syntax_error_names_source_line_and_column() {
    // Line 7 has a signal without its bit position.
    let text = "VERSION \"\"\n\nBS_:\n\nBU_: A\nBO_ 100 Broken: 8 A\n SG_ Value : |16@1+ (1,0) [0|0] \"\" A\n";
    let error = Dbc::parse(text, "config/broken.dbc").expect_err("malformed");
    match &error {
        DbcError::Parse {
            source_name, line, ..
        } => {
            assert_eq!(source_name, "config/broken.dbc");
            assert_eq!(*line, Some(7), "{error}");
        }
        other => panic!("{other:?}"),
    }
    let shown = error.to_string();
    assert!(shown.starts_with("config/broken.dbc:7:"), "{shown}");
}

#[test]
fn garbage_names_the_source() {
    let error = Dbc::parse("this is not a DBC file", "garbage.dbc").expect_err("malformed");
    assert!(error.to_string().starts_with("garbage.dbc:1:"), "{error}");
}

#[test]
fn load_errors_name_the_file() {
    let missing = std::env::temp_dir().join("exc-can-no-such-file.dbc");
    let error = Dbc::load(&missing).expect_err("absent");
    assert!(matches!(error, DbcError::Io { .. }));
    assert!(
        error.to_string().contains("exc-can-no-such-file.dbc"),
        "{error}"
    );

    let path = std::env::temp_dir().join(format!("exc-can-bad-{}.dbc", std::process::id()));
    std::fs::write(&path, "VERSION \"\"\nBO_ x\n").expect("temp file");
    let error = Dbc::load(&path);
    std::fs::remove_file(&path).expect("cleanup");
    let error = error.expect_err("malformed");
    assert!(
        error
            .to_string()
            .starts_with(&format!("{}:2:", path.display())),
        "{error}"
    );
}

#[test]
fn overlapping_signals() {
    let detail = invalid_detail(&with_signals(&format!(
        " SG_ A1 : 0|16@1+ (1,0) [0|0] \"\" B\n SG_ A2 : 8|16@1+ (1,0) [0|0] \"\" B\n{COUNTER_AND_CHECKSUM}"
    )));
    assert!(
        detail.contains("A2") && detail.contains("overlaps A1"),
        "{detail}"
    );
    // Motorola 16 bits from bit 7 is bytes 0..1; an Intel byte at 8 overlaps it.
    let detail = invalid_detail(&with_signals(&format!(
        " SG_ M : 7|16@0+ (1,0) [0|0] \"\" B\n SG_ I : 8|8@1+ (1,0) [0|0] \"\" B\n{COUNTER_AND_CHECKSUM}"
    )));
    assert!(detail.contains("overlaps M"), "{detail}");
}

#[test]
fn signals_that_do_not_fit() {
    let detail = invalid_detail(&with_signals(&format!(
        " SG_ Wide : 0|65@1+ (1,0) [0|0] \"\" B\n{COUNTER_AND_CHECKSUM}"
    )));
    assert!(
        detail.contains("Wide") && detail.contains("1..=64"),
        "{detail}"
    );
    let detail = invalid_detail(&with_signals(
        " SG_ Late : 60|8@1+ (1,0) [0|0] \"\" B\n SG_ Counter : 48|4@1+ (1,0) [0|15] \"\" B\n SG_ Checksum : 40|8@1+ (1,0) [0|255] \"\" B",
    ));
    assert!(
        detail.contains("Late") && detail.contains("do not fit"),
        "{detail}"
    );
    // Motorola from bit 56 (LSB of the last byte) down 2 bits leaves the frame.
    let detail = invalid_detail(&with_signals(&format!(
        " SG_ Tail : 32|2@0+ (1,0) [0|0] \"\" B\n SG_ M : 56|2@0+ (1,0) [0|0] \"\" B\n{COUNTER_AND_CHECKSUM}"
    )));
    assert!(detail.contains("signal M"), "{detail}");
}

#[test]
fn counter_and_checksum_are_required() {
    let detail = invalid_detail(&with_signals(
        " SG_ Value : 0|16@1+ (1,0) [0|0] \"\" B\n SG_ Checksum : 56|8@1+ (1,0) [0|255] \"\" B",
    ));
    assert!(detail.contains("Counter"), "{detail}");
    let detail = invalid_detail(&with_signals(
        " SG_ Value : 0|16@1+ (1,0) [0|0] \"\" B\n SG_ Counter : 48|4@1+ (1,0) [0|15] \"\" B",
    ));
    assert!(detail.contains("Checksum"), "{detail}");
    // A checksum straddling two bytes.
    let detail = invalid_detail(&with_signals(
        " SG_ Counter : 48|4@1+ (1,0) [0|15] \"\" B\n SG_ Checksum : 52|8@1+ (1,0) [0|255] \"\" B",
    ));
    assert!(detail.contains("Checksum must be"), "{detail}");
    // A scaled counter.
    let detail = invalid_detail(&with_signals(
        " SG_ Counter : 48|4@1+ (2,0) [0|30] \"\" B\n SG_ Checksum : 56|8@1+ (1,0) [0|255] \"\" B",
    ));
    assert!(detail.contains("Counter must be"), "{detail}");
    // A counter whose range leaves out values it will carry.
    let detail = invalid_detail(&with_signals(
        " SG_ Counter : 48|4@1+ (1,0) [0|14] \"\" B\n SG_ Checksum : 56|8@1+ (1,0) [0|255] \"\" B",
    ));
    assert!(detail.contains("Counter must be"), "{detail}");
}

#[test]
fn ranges_the_bits_cannot_hold() {
    let detail = invalid_detail(&with_signals(&format!(
        " SG_ Pressure : 0|16@1+ (1000,0) [0|70000000] \"Pa\" B\n{COUNTER_AND_CHECKSUM}"
    )));
    assert!(
        detail.contains("Pressure") && detail.contains("0..=65535"),
        "{detail}"
    );
    let detail = invalid_detail(&with_signals(&format!(
        " SG_ Zero : 0|16@1+ (0,0) [0|1] \"\" B\n{COUNTER_AND_CHECKSUM}"
    )));
    assert!(detail.contains("Zero"), "{detail}");
}

#[test]
fn unsupported_features() {
    let detail = invalid_detail(&with_signals(&format!(
        " SG_ Mux M : 0|8@1+ (1,0) [0|0] \"\" B\n SG_ Val m1 : 8|8@1+ (1,0) [0|0] \"\" B\n{COUNTER_AND_CHECKSUM}"
    )));
    assert!(detail.contains("multiplexed"), "{detail}");
    let text = format!(
        "{}\nSIG_VALTYPE_ 2365526144 Value : 1;\n",
        with_signals(&format!(
            " SG_ Value : 0|32@1- (1,0) [0|0] \"\" B\n{COUNTER_AND_CHECKSUM}"
        ))
    );
    let detail = invalid_detail(&text);
    assert!(detail.contains("IEEE float"), "{detail}");
    let text = with_signals(COUNTER_AND_CHECKSUM)
        .replace("BO_ 2365526144 Test: 8", "BO_ 2365526144 Test: 64");
    let detail = invalid_detail(&text);
    assert!(detail.contains("classic CAN"), "{detail}");
}

#[test]
fn duplicate_names_and_ids() {
    let detail = invalid_detail(&with_signals(&format!(
        " SG_ Value : 0|8@1+ (1,0) [0|0] \"\" B\n SG_ Value : 8|8@1+ (1,0) [0|0] \"\" B\n{COUNTER_AND_CHECKSUM}"
    )));
    assert!(
        detail.contains("Value") && detail.contains("twice"),
        "{detail}"
    );

    let second = format!("BO_ 2365526144 Other: 8 A\n{COUNTER_AND_CHECKSUM}\n");
    let text = format!("{}\n{second}", with_signals(COUNTER_AND_CHECKSUM));
    match Dbc::parse(&text, "test.dbc") {
        Err(DbcError::Invalid { detail, .. }) => {
            assert!(detail.contains("same identifier"), "{detail}")
        }
        other => panic!("{other:?}"),
    }
    let second = format!("BO_ 2365526145 Test: 8 A\n{COUNTER_AND_CHECKSUM}\n");
    let text = format!("{}\n{second}", with_signals(COUNTER_AND_CHECKSUM));
    match Dbc::parse(&text, "test.dbc") {
        Err(DbcError::Invalid { detail, .. }) => {
            assert!(detail.contains("two messages"), "{detail}")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn standard_ids_fit_eleven_bits() {
    let text = with_signals(COUNTER_AND_CHECKSUM).replace("BO_ 2365526144", "BO_ 2048");
    let detail = invalid_detail(&text);
    assert!(detail.contains("11 bits"), "{detail}");
    let text = with_signals(COUNTER_AND_CHECKSUM).replace("BO_ 2365526144", "BO_ 2047");
    let dbc = Dbc::parse(&text, "test.dbc").expect("valid standard id");
    assert!(!dbc.messages()[0].is_extended());
}

#[test]
fn a_message_defined_twice_is_named_as_such() {
    // Issue 13: a duplicated message was reported as "no rolling-counter signal named
    // Counter" (the signals went to one copy, the checks ran on the other).
    let valid = with_signals(&format!(
        " SG_ Value : 0|16@1+ (1,0) [0|0] \"\" B\n{COUNTER_AND_CHECKSUM}"
    ));
    let header_first = valid.replace(
        "BO_ 2365526144 Test: 8 A\n",
        "BO_ 2365526144 Test: 8 A\n\nBO_ 2365526144 Test: 8 A\n",
    );
    let detail = invalid_detail(&header_first);
    assert!(detail.contains("defined twice"), "{detail}");
    let whole_copy = format!(
        "{valid}\nBO_ 2365526144 Test: 8 A\n SG_ Value : 0|16@1+ (1,0) [0|0] \"\" B\n{COUNTER_AND_CHECKSUM}\n"
    );
    let detail = invalid_detail(&whole_copy);
    assert!(detail.contains("defined twice"), "{detail}");
}
