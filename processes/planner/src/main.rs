//! The planner process (DESIGN §1): serves the nominal plan — three tip DMPs, the slopes
//! the modulator bends against — of the current cycle. For now the plan is the
//! scenario's taught path imitated as DMPs (the learning issue swaps the source, not the
//! process). The plan is re-offered every 100 ms, so a controller that starts or restarts
//! late still gets it; the controller starts a cycle only on a new cycle number.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{Bus, Flow, ProcessLoop, RealtimeClock, monotonic_ns};
use exc_headless::CycleSetup;
use exc_messages::channels;

/// How often the current plan is offered again.
const REOFFER: Duration = Duration::from_millis(100);

#[derive(Parser)]
#[command(name = "exc-planner", about = "Serves the nominal plan of each cycle")]
struct Args {
    /// The configuration directory.
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// Scenario whose taught path (and depth offset) makes the plan.
    #[arg(long, default_value = "flat-clay")]
    scenario: String,
    /// Override a scenario key (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    exc_bus::logging::run_main(|| plan(&args))
}

fn plan(args: &Args) -> anyhow::Result<()> {
    let setup = CycleSetup::load(&args.config, &args.scenario, &args.sets)
        .context("cannot build the planner")?;
    let nominal = setup.nominal_plan()?;
    let bus = Bus::open("planner")?;
    let mut plans = bus.publisher(&channels::NOMINAL_PLAN)?;
    let clock = RealtimeClock;
    let process = ProcessLoop::new(&bus, &clock)?;
    let reoffer = process.every(REOFFER)?;
    plans.publish(nominal, monotonic_ns())?;
    tracing::info!(scenario = %args.scenario, cycle = nominal.cycle, "plan served");
    let mut failure = None;
    process.run(|wake| {
        if wake.is(&reoffer) {
            let sent = plans.publish(nominal, monotonic_ns()).map(|_| ());
            return Flow::stop_on_error(sent, &mut failure);
        }
        Flow::Continue
    })?;
    match failure {
        Some(error) => Err(error.into()),
        None => Ok(()),
    }
}
