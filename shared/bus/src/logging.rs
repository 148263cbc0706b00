//! Logs go to stderr through `tracing` (`RUST_LOG` sets the filter, default `info`);
//! iceoryx2's own log lines are forwarded into the same stream under target `iceoryx2`,
//! at warning level and above unless `IOX2_LOG_LEVEL` says otherwise.

use iceoryx2::prelude::{LogLevel, set_log_level_from_env_or, set_logger};
use std::io::IsTerminal;

use tracing_subscriber::EnvFilter;

struct TracingBridge;

impl iceoryx2_log::Log for TracingBridge {
    fn log(
        &self,
        level: LogLevel,
        origin: std::fmt::Arguments<'_>,
        message: std::fmt::Arguments<'_>,
    ) {
        match level {
            LogLevel::Trace => tracing::trace!(target: "iceoryx2", "{origin}: {message}"),
            LogLevel::Debug => tracing::debug!(target: "iceoryx2", "{origin}: {message}"),
            LogLevel::Info => tracing::info!(target: "iceoryx2", "{origin}: {message}"),
            LogLevel::Warn => tracing::warn!(target: "iceoryx2", "{origin}: {message}"),
            LogLevel::Error | LogLevel::Fatal => {
                tracing::error!(target: "iceoryx2", "{origin}: {message}")
            }
        }
    }
}

static BRIDGE: TracingBridge = TracingBridge;

/// Sets up stderr logging for a process. Safe to call more than once.
pub fn init() {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .try_init();
    set_logger(&BRIDGE);
    set_log_level_from_env_or(LogLevel::Warn);
}

/// A process's `main`: sets up logging, runs `body`, and turns its error into one log
/// line (with the cause chain, `{:#}`) and exit code 1.
pub fn run_main<E: std::fmt::Display>(
    body: impl FnOnce() -> Result<(), E>,
) -> std::process::ExitCode {
    init();
    match body() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            tracing::error!("{error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
