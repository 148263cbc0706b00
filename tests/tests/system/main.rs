//! The exc process set from outside: its processes, the `exc` command and its files, as a
//! user runs them. One test binary (each file a module) so the workspace links these once
//! and the tests of every file share one pool of test threads. The fault matrix, whose
//! detection times are asserted in milliseconds, is its own binary (`process_set.rs`):
//! it runs alone, not beside campaigns and training.

#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::sync::OnceLock;

mod bad_input;
mod controller;
mod experiments;
mod launcher;
mod learn;
mod live;
mod recorder;
mod report;
mod run;
mod sim;
mod supervisor;

/// One recorded two-cycle lockstep run of the default set, shared by the tests that read
/// it: the trench test its JSON lines, the report test its log (one such run is ≈ 15 s
/// of a debug build on two cores). Run by the first test that asks; a run that fails
/// fails each test that asks for it.
pub(crate) struct TwoCycles {
    /// `exc run --json`'s stdout: a line per cycle, then the summary.
    pub stdout: String,
    /// The recorded log (in cargo's temporary folder for tests, overwritten each run).
    pub log: PathBuf,
}

pub(crate) fn two_cycles() -> &'static TwoCycles {
    static RUN: OnceLock<TwoCycles> = OnceLock::new();
    RUN.get_or_init(|| {
        // `run.mcap`: an export names the run after its log's file.
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("system-two-cycles");
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("run.mcap");
        let _ = std::fs::remove_file(&log);
        let stdout = exc_system_tests::exc_ok(&[
            "run",
            "--clock",
            "lockstep",
            "--cycles",
            "2",
            "--json",
            "--record",
            log.to_str().unwrap(),
        ]);
        TwoCycles { stdout, log }
    })
}
