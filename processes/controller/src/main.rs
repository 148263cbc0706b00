//! The controller process (DESIGN §1): the bus around `exc_control::ControllerLoop` (which
//! plan starts a cycle, which state is answered, when the status goes out). Event-driven:
//! no period; its heartbeat counts states later than `--state-deadline-ms`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{Bus, ClockMode, Flow, PredictiveWait, ProcessLoop, Replay, RunClock};
use exc_control::{ControlMode, Controller, ControllerLoop, LoopOutput};
use exc_messages::channels;

/// The 1 kHz controller as a process
#[derive(Parser)]
#[command(name = "exc-controller")]
struct Args {
    /// The configuration directory (control.toml, dmp.toml, excavator.toml, expert/).
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// `nominal`, `modulated` (the expert force pattern) or `modulated-adaptive`.
    #[arg(long, default_value = "modulated")]
    mode: ControlMode,
    /// The soil preset whose pattern scale applies (`modulation.pattern_scale`).
    #[arg(long, default_value = "clay")]
    soil: String,
    /// `realtime` or `lockstep` (heartbeats follow the state's stamps).
    #[arg(long, default_value = "realtime")]
    clock: ClockMode,
    /// Follow `modulation.taught_pattern` (the taught paths' pattern): for a planner
    /// serving taught paths.
    #[arg(long)]
    taught_pattern: bool,
    /// A state later than this counts as a missed input deadline.
    #[arg(long, default_value_t = 5)]
    state_deadline_ms: u64,
    /// Realtime: wake LEAD µs before each 1 kHz state is due and poll for it for at most
    /// WINDOW µs (`exc bench loop` measures the cost); event-driven when absent.
    #[arg(long, value_name = "LEAD_US/WINDOW_US")]
    predictive_wait: Option<PredictiveWait>,
}

fn main() -> ExitCode {
    exc_bus::logging::run_main(|| run(&Args::parse()))
}

fn run(args: &Args) -> anyhow::Result<()> {
    let controller =
        Controller::from_config(&args.config, args.mode, &args.soil, args.taught_pattern)
            .context("cannot build the controller")?;
    let clock = RunClock::start(args.clock)?;
    let mut control = ControllerLoop::new(controller, clock.is_lockstep());
    let bus = Bus::open("controller")?;
    let states = bus.subscriber(&channels::MACHINE_STATE)?;
    let plans = bus.subscriber_replayed(&channels::NOMINAL_PLAN, Replay::LastSecond)?;
    let supervisor = bus.subscriber(&channels::SUPERVISOR_STATUS)?;
    let mut commands = bus.publisher(&channels::JOINT_COMMAND)?;
    let mut estimates = bus.publisher(&channels::FORCE_ESTIMATE)?;
    let mut statuses = bus.publisher(&channels::CONTROLLER_STATUS)?;
    // The command first: the driver waits for it; the rest is for observers.
    let mut publish = |out: LoopOutput| -> anyhow::Result<()> {
        commands.publish_some(out.command, out.stamp_ns)?;
        estimates.publish_some(out.estimate, out.stamp_ns)?;
        Ok(statuses.publish_some(out.status, out.stamp_ns)?)
    };
    let process = ProcessLoop::new(&bus, &clock)?;
    let on_state =
        process.on_data_within(&states, Duration::from_millis(args.state_deadline_ms))?;
    let (on_plan, on_supervisor) = (process.on_data(&plans)?, process.on_data(&supervisor)?);
    process.predict(&on_state, args.predictive_wait)?;
    tracing::info!(mode = %args.mode, soil = %args.soil, "controlling");
    process.try_run(|wake| -> anyhow::Result<Flow> {
        if wake.is(&on_supervisor) {
            supervisor.drain(|s| control.on_supervisor(s.state))?;
        }
        while wake.is(&on_plan)
            && let Some(plan) = plans.receive()?
        {
            publish(control.on_plan(&plan))?;
        }
        // Realtime: a backlog (frozen, not scheduled) is past; only the newest is answered.
        let before = states.received();
        while wake.is(&on_state)
            && let Some(state) = states.take(clock.is_lockstep())?
        {
            clock.advance_to(state.header.stamp_ns);
            publish(control.on_state(&state))?;
        }
        control.skipped((states.received() - before).saturating_sub(1));
        Ok(Flow::Continue)
    })?;
    let (stats, polled) = (control.controller().stats(), process.prediction_stats());
    tracing::info!(stats.steps, stats.holds, ?polled, "controller stopped");
    Ok(())
}
