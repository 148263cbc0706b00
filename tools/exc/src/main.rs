//! `exc`: the command line of the exc autonomous digging system (DESIGN §14).
//!
//! One binary, subcommands in the cargo style. Results go to stdout (JSON with `--json`),
//! logs to stderr (`RUST_LOG` sets the detail). Exit codes: 0 success, 1 a run that failed
//! (a critical process died, a write failed), 2 bad input (flags, files, config).

mod bench;
mod campaign;
mod dataset;
mod demos;
mod experiments;
mod export;
mod faults;
mod launch;
mod output;
mod parallel;
mod recover;
mod report;
mod reset;
mod run;
mod sim;
mod topics;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "exc",
    version,
    about = "Autonomous digging control for hydraulic excavators"
)]
struct Cli {
    /// Service prefix of the process set (isolates sets running side by side).
    #[arg(long, global = true, env = exc_messages::channels::PREFIX_ENV)]
    prefix: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job: the process set digs on the simulator; one result line per cycle.
    Run(run::Args),
    /// Start a process set, supervise it, stop it cleanly on Ctrl-C/SIGTERM.
    Launch(launch::Args),
    /// List live services with publisher/subscriber counts and message rates.
    Topics(topics::Args),
    /// Clear the supervisor's latched halt.
    Reset(reset::Args),
    /// One digging cycle headless, in one process.
    Sim(sim::Args),
    /// Simulated operators dig on flat ground and slopes; one MCAP log each.
    Demos(demos::Args),
    /// Operator logs → training set, expert force pattern and operators' table.
    Dataset(dataset::Args),
    /// Train the planner's MLP on a dataset (behaviour cloning).
    Train(train::Args),
    /// Every scenario nominal and modulated with the learned planner, K seeds: the table.
    Experiments(experiments::Args),
    /// The fault matrix on lockstep sets: each fault's detection time, halt reason and
    /// time to the first stop frame against the configured deadlines.
    Faults(faults::Args),
    /// Logs as Parquet tables (cycles, supervisor events, time series), partitioned by
    /// machine: one dataset for DuckDB, Polars or Spark.
    Export(export::Args),
    /// A log as a Markdown report with SVG plots (force vs pattern, tip path, payload).
    Report(report::Args),
    /// Rewrite a truncated or damaged MCAP log (a killed recorder, a full disk, a flipped
    /// byte) into a valid one, keeping every readable message and saying what was dropped.
    Recover(recover::Args),
    /// Measure latency and throughput (DESIGN §12).
    Bench(bench::Args),
    /// Internal: the receiving side of `exc bench ipc`.
    #[command(hide = true)]
    BenchPeer(bench::PeerArgs),
}

/// An error that is the user's input (exit code 2), not a failed run (exit code 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);

fn main() -> ExitCode {
    let cli = Cli::parse();
    exc_bus::logging::init();
    if let Some(prefix) = &cli.prefix {
        if let Err(error) = exc_messages::channels::ServicePrefix::new(prefix) {
            eprintln!("exc: {error}");
            return ExitCode::from(2);
        }
        // Children of `exc launch` and the bus of this process pick it up from here.
        // SAFETY: single-threaded at this point; nothing else reads the environment yet.
        unsafe { std::env::set_var(exc_messages::channels::PREFIX_ENV, prefix) };
    }
    let result = match cli.command {
        Command::Run(args) => run::main(args),
        Command::Launch(args) => launch::main(args),
        Command::Topics(args) => topics::main(args),
        Command::Reset(args) => reset::main(args),
        Command::Recover(args) => recover::main(args),
        Command::Report(args) => report::main(args),
        Command::Sim(args) => sim::main(args),
        Command::Demos(args) => demos::main(args),
        Command::Dataset(args) => dataset::main(args),
        Command::Train(args) => train::main(args),
        Command::Experiments(args) => experiments::main(args),
        Command::Faults(args) => faults::main(args),
        Command::Export(args) => export::main(args),
        Command::Bench(args) => bench::main(args),
        Command::BenchPeer(args) => bench::peer(args),
    };
    let code = match result {
        Ok(code) => code,
        Err(error) => {
            eprintln!("exc: {error:#}");
            if error.downcast_ref::<InputError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    };
    // A command a signal stopped did not finish, whatever it managed: 128 + the signal.
    match (
        exc_bus::shutdown::exit_code(),
        exc_bus::shutdown::signal_name(),
    ) {
        (Some(interrupted), Some(name)) => {
            eprintln!("exc: interrupted by {name}");
            ExitCode::from(interrupted)
        }
        _ => code,
    }
}
