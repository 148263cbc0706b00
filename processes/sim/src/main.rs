//! The simulator process (DESIGN §1.7): the plant of `exc-plant` standing in for the
//! machine. It publishes what the machine's buses would carry — sensor CAN frames on the
//! shared-memory CAN channel, LiDAR point clouds — plus the plant's ground truth, and takes
//! actuator CAN frames back.
//!
//! Two clocks, one code path (DESIGN §2): `realtime` steps every millisecond of wall time;
//! `lockstep` steps on the command answering the last step (`exc_bus::lockstep`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{Bus, Clock, ClockMode, Flow, ProcessLoop, RunClock};
use exc_lockstep::{Answer, REOFFER_PERIOD, StepOffer};
use exc_messages::channels;
use exc_plant::simulator::{SimOutput, Simulator};

#[derive(Parser)]
/// The plant simulator as a process
#[command(name = "exc-sim")]
struct Args {
    /// Scenario name under `<config>/scenarios/` (or a path).
    #[arg(long, default_value = "flat-clay")]
    scenario: String,
    /// Override a scenario key (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// `realtime` (1 kHz wall clock) or `lockstep` (step on each command).
    #[arg(long, default_value = "realtime")]
    clock: ClockMode,
    /// The configuration directory.
    #[arg(long, default_value = "config")]
    config: PathBuf,
}

fn main() -> ExitCode {
    exc_bus::logging::run_main(|| simulate(&Args::parse()))
}

fn simulate(args: &Args) -> anyhow::Result<()> {
    let mut sim = Simulator::from_config(&args.config, &args.scenario, &args.sets)
        .context("cannot build the simulator")?;
    let bus = Bus::open("sim")?;
    let mut frames_out = bus.publisher(&channels::CAN_FROM_MACHINE)?;
    let mut truth_out = bus.publisher(&channels::SIM_GROUND_TRUTH)?;
    let mut cloud_out = bus.cloud_publisher()?;
    let commands = bus.subscriber(&channels::CAN_TO_MACHINE)?;
    tracing::info!(scenario = %args.scenario, clock = ?args.clock, "simulating");

    let mut publish = |out: &SimOutput, stamp_ns: u64| -> anyhow::Result<()> {
        frames_out.publish(out.frames, stamp_ns)?;
        truth_out.publish(out.truth, stamp_ns)?;
        if let Some((header, points)) = &out.cloud {
            cloud_out.publish(*header, points, stamp_ns)?;
        }
        Ok(())
    };
    let clock = RunClock::start(args.clock)?;
    let stepped = clock.is_lockstep();
    let mut process = ProcessLoop::new(&bus, &clock)?;
    if !stepped {
        process = process.with_period(Duration::from_millis(1))?;
    }
    // Lockstep steps on each answer; realtime takes the commands in at its tick.
    let on_command = stepped.then(|| process.on_data(&commands)).transpose()?;
    let reoffer = process.every(REOFFER_PERIOD)?;
    let mut offer = StepOffer::new();
    process.try_run(|wake| -> anyhow::Result<Flow> {
        if wake.is_tick() || on_command.as_ref().is_some_and(|t| wake.is(t)) {
            while let Some(batch) = commands.receive()? {
                let answer = offer.on_answer(batch.header.stamp_ns, sim.stamp_ns());
                // Lockstep: a late answer's commands are past (only a stop still holds).
                sim.apply_answer(&batch, stepped && answer == Answer::Stale);
                if stepped && answer == Answer::Current {
                    let out = sim.step()?;
                    let stamp_ns = out.truth.header.stamp_ns;
                    clock.advance_to(stamp_ns);
                    publish(out, stamp_ns)?;
                }
            }
        }
        if wake.is_tick() {
            publish(sim.step()?, clock.now_ns())?;
        }
        if stepped && wake.is(&reoffer) && offer.on_tick() {
            publish(sim.output(), sim.stamp_ns())?;
        }
        Ok(Flow::Continue)
    })?;
    tracing::info!(
        steps = sim.steps(),
        reoffers = offer.reoffers(),
        command_timeouts = sim.command_timeouts(),
        "simulator stopped"
    );
    Ok(())
}
