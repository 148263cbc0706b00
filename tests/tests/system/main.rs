//! The exc process set from outside: its processes, the `exc` command and its files, as a
//! user runs them. One test binary (each file a module) so the workspace links these once
//! and the tests of every file share one pool of test threads. The fault matrix, whose
//! detection times are asserted in milliseconds, is its own binary (`process_set.rs`):
//! it runs alone, not beside campaigns and training.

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
