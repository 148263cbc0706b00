//! The sensor driver process (DESIGN §1): the bus and the CAN hardware (`--source`,
//! `exc_can::FrameBackend`) around `exc_can::DriverGate`, which decides everything: states
//! from frames, actuator frames only under a fresh lease, stop frames on halts, silence
//! and late leases, lockstep steps answered once.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{Bus, Clock, ClockMode, Flow, PredictiveWait, ProcessLoop, RunClock, monotonic_ns};
use exc_can::{DriverGate, FrameBackend, Polled, Send};
use exc_messages::channels;

#[derive(Parser)]
/// CAN to state; actuator frames under a lease
#[command(name = "exc-sensor-driver")]
struct Args {
    /// The configuration directory (sensor-driver.toml, the DBC).
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// `sim`, `candump:FILE` or `socketcan:IFACE`.
    #[arg(long, default_value = "sim")]
    source: String,
    /// `realtime` or `lockstep` (with the simulator).
    #[arg(long, default_value = "realtime")]
    clock: ClockMode,
    /// Realtime: poll for each 1 kHz command from LEAD µs before it is due, ≤ WINDOW µs.
    #[arg(long, value_name = "LEAD_US/WINDOW_US")]
    predictive_wait: Option<PredictiveWait>,
}

fn main() -> ExitCode {
    exc_bus::logging::run_main(|| drive(&Args::parse()))
}

fn drive(args: &Args) -> anyhow::Result<()> {
    let clock = RunClock::start(args.clock)?;
    let mut gate = DriverGate::from_config(&args.config, clock.is_lockstep(), clock.now_ns())
        .context("cannot build the sensor driver")?;
    // The hardware before the bus: a missing interface is the first error reported.
    let mut backend = FrameBackend::open(&args.source)?;
    let bus = Bus::open("sensor-driver")?;
    let mut states = bus.publisher(&channels::MACHINE_STATE)?;
    let mut to_machine = bus.publisher(&channels::CAN_TO_MACHINE)?;
    let from_machine = bus.subscriber(&channels::CAN_FROM_MACHINE)?;
    let commands = bus.subscriber(&channels::JOINT_COMMAND)?;
    let leases = bus.subscriber(&channels::ENABLE_LEASE)?;
    let process = ProcessLoop::new(&bus, &clock)?.with_period(Duration::from_millis(1))?;
    let (on_frames, on_command) = (process.on_data(&from_machine)?, process.on_data(&commands)?);
    let on_lease = process.on_data(&leases)?;
    process.predict(&on_command, args.predictive_wait)?;
    let mut send = |sent: Option<Send>, backend: &mut FrameBackend| -> anyhow::Result<()> {
        if let Some(sent) = sent
            && !backend.send(&sent.frame)?
        {
            to_machine.publish(sent.batch(), sent.stamp_ns)?;
        }
        Ok(())
    };
    process.try_run(|wake| -> anyhow::Result<Flow> {
        while wake.is(&on_lease)
            && let Some(lease) = leases.receive()?
        {
            send(gate.on_lease(&lease, clock.now_ns()), &mut backend)?;
        }
        while wake.is(&on_frames)
            && let Some(batch) = from_machine.receive()?
        {
            let stamp_ns = batch.header.stamp_ns;
            clock.advance_to(stamp_ns);
            states.publish_some(gate.on_frames(&batch, stamp_ns), stamp_ns)?;
        }
        // In realtime a backlog (the driver was not scheduled) is answered by its newest.
        while wake.is(&on_command)
            && let Some(c) = commands.take(clock.is_lockstep())?
        {
            send(
                gate.on_command(&c, clock.now_ns(), monotonic_ns()),
                &mut backend,
            )?;
        }
        if wake.is_tick() {
            match backend.poll(clock.now_ns())? {
                Polled::Ended => return Ok(Flow::Stop),
                Polled::Batch(b) => {
                    states.publish_some(gate.on_frames(&b, b.header.stamp_ns), b.header.stamp_ns)?
                }
                Polled::Sim => {}
            }
            send(gate.on_tick(clock.now_ns(), monotonic_ns()), &mut backend)?;
        }
        Ok(Flow::Continue)
    })?;
    let dropped = backend.dropped();
    tracing::info!(dropped, "sensor driver stopped: {}", gate.summary());
    Ok(())
}
