//! The simulator process (DESIGN §1.7): the plant of `exc-plant` standing in for the
//! machine. It publishes what the machine's buses would carry — sensor CAN frames on the
//! shared-memory CAN channel, LiDAR point clouds — plus the plant's ground truth, and takes
//! actuator CAN frames back.
//!
//! Two clocks, one code path (DESIGN §2): `realtime` steps every millisecond of wall
//! time; `lockstep` steps when the actuator command answering the last published step has
//! arrived, so a cycle runs as fast as the processes can exchange messages.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{Bus, Clock, ClockMode, Flow, LockstepClock, ProcessLoop, RealtimeClock};
use exc_messages::channels;
use exc_plant::simulator::{SimOutput, Simulator};

/// How long a lockstep step waits for its command before it is published again.
const REOFFER_PERIOD: Duration = Duration::from_millis(100);

#[derive(Parser)]
#[command(name = "exc-sim", about = "The plant simulator as a process")]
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
    let args = Args::parse();
    exc_bus::logging::run_main(|| simulate(&args))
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
    let mut failure = None;
    match args.clock {
        ClockMode::Realtime => {
            let clock = RealtimeClock;
            exc_bus::realtime::request(true).map_err(anyhow::Error::msg)?;
            let process = ProcessLoop::new(&bus, &clock)?.with_period(Duration::from_millis(1))?;
            process.run(|wake| {
                if !wake.is_tick() {
                    return Flow::Continue;
                }
                let result = (|| -> anyhow::Result<()> {
                    while let Some(batch) = commands.receive()? {
                        sim.apply_commands(&batch);
                    }
                    let out = sim.step()?;
                    publish(out, clock.now_ns())
                })();
                Flow::stop_on_error(result, &mut failure)
            })?;
        }
        ClockMode::Lockstep => {
            let clock = LockstepClock::new();
            let process = ProcessLoop::new(&bus, &clock)?;
            let on_command = process.on_data(&commands)?;
            // A step that got no answer is offered again, so a controller that connects
            // (or restarts) after it was sent still gets it. Commands answer a step by its
            // stamp, which a re-offer keeps.
            let reoffer = process.every(REOFFER_PERIOD)?;
            let mut answered = true;
            process.run(|wake| {
                if wake.is(&reoffer) {
                    if answered {
                        answered = false;
                        return Flow::Continue;
                    }
                    return Flow::stop_on_error(
                        publish(sim.output(), sim.stamp_ns()),
                        &mut failure,
                    );
                }
                if !wake.is(&on_command) {
                    return Flow::Continue;
                }
                let result = (|| -> anyhow::Result<()> {
                    while let Some(batch) = commands.receive()? {
                        let answers_now = batch.header.stamp_ns >= sim.stamp_ns();
                        sim.apply_commands(&batch);
                        if answers_now {
                            answered = true;
                            let out = sim.step()?;
                            let stamp_ns = out.truth.header.stamp_ns;
                            clock.advance_to(stamp_ns);
                            publish(out, stamp_ns)?;
                        }
                    }
                    Ok(())
                })();
                Flow::stop_on_error(result, &mut failure)
            })?;
        }
    }
    match failure {
        Some(error) => Err(error),
        None => {
            tracing::info!(
                steps = sim.steps(),
                command_timeouts = sim.command_timeouts(),
                "simulator stopped"
            );
            Ok(())
        }
    }
}
