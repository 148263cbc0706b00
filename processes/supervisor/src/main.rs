//! The supervisor process (DESIGN §10): the bus around `exc_supervisor::Supervision`,
//! fed every input with its wall-clock reception time (liveness is about the real
//! processes, in both clocks); the critical pids' deaths come as kernel events (pidfd,
//! `exc_bus::DeathWatch`). Every millisecond: the enable lease, and the status when due.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{
    Bus, ClockMode, DeathWatch, Flow, ProcessLoop, RealtimeClock, RunClock, monotonic_ns,
};
use exc_messages::channels;
use exc_supervisor::Supervision;

/// The safety supervisor as a process
#[derive(Parser)]
#[command(name = "exc-supervisor")]
struct Args {
    /// The configuration directory (supervisor.toml, excavator.toml).
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// Override the mode of supervisor.toml (`enforce` or `monitor`).
    #[arg(long)]
    mode: Option<String>,
    /// `realtime` or `lockstep` (the simulator steps when the loop has answered).
    #[arg(long, default_value = "realtime")]
    clock: ClockMode,
}

fn main() -> ExitCode {
    exc_bus::logging::run_main(|| run(&Args::parse()))
}

fn run(args: &Args) -> anyhow::Result<()> {
    let lockstep = RunClock::start(args.clock)?.is_lockstep();
    let mut sup = Supervision::load(&args.config, args.mode.as_deref(), lockstep)
        .context("cannot build the supervisor")?;
    let bus = Bus::open("supervisor")?;
    let heartbeats = bus.subscriber(&channels::HEARTBEAT)?;
    let states = bus.subscriber(&channels::MACHINE_STATE)?;
    let estimates = bus.subscriber(&channels::FORCE_ESTIMATE)?;
    let requests = bus.subscriber(&channels::SUPERVISOR_REQUEST)?;
    let plans = bus.subscriber(&channels::NOMINAL_PLAN)?;
    let mut leases = bus.publisher(&channels::ENABLE_LEASE)?;
    let mut statuses = bus.publisher(&channels::SUPERVISOR_STATUS)?;
    let process = ProcessLoop::new(&bus, &RealtimeClock)?.with_period(Duration::from_millis(1))?;
    let process = process.paced_by_machine(lockstep);
    let deaths = DeathWatch::new()?;
    let (on_heartbeat, on_death) = (process.on_data(&heartbeats)?, process.on_death(&deaths)?);
    let (on_state, on_estimate) = (process.on_data(&states)?, process.on_data(&estimates)?);
    let (on_request, on_plan) = (process.on_data(&requests)?, process.on_data(&plans)?);
    process.try_run(|wake| -> anyhow::Result<Flow> {
        let now = monotonic_ns();
        sup.on_wake(now);
        while wake.is(&on_heartbeat)
            && let Some(h) = heartbeats.receive()?
        {
            if let Some((index, pid)) = sup.on_heartbeat(&h, now) {
                deaths.watch(index, pid)?;
            }
        }
        if wake.is(&on_death) {
            sup.on_deaths(&deaths.dead(), now);
        }
        // Lockstep: both queues on either wake-up (a step's state is in before its
        // estimate), then the lease covering the newest step judged whole.
        let data = wake.is(&on_state) || wake.is(&on_estimate);
        if wake.is(&on_state) || sup.lockstep() && data {
            states.drain(|s| sup.on_state(&s, now))?;
        }
        if wake.is(&on_estimate) || sup.lockstep() && data {
            estimates.drain(|e| sup.on_estimate(&e, now))?;
        }
        if data && let Some(lease) = sup.lease_after_data(now) {
            leases.publish(lease, lease.header.stamp_ns)?;
        }
        if wake.is(&on_request) {
            requests.drain(|r| sup.on_request(&r, now, exc_bus::executable))?;
        }
        if wake.is(&on_plan) {
            plans.drain(|p| sup.on_plan(&p))?;
        }
        if wake.is_tick() {
            let (lease, status) = sup.tick(now);
            leases.publish(lease, lease.header.stamp_ns)?;
            status.map(|s| statuses.publish(s, now)).transpose()?;
        }
        Ok(Flow::Continue)
    })?;
    // Late wakes: past the state deadline, within the overrun.
    tracing::info!(
        late_wakes = sup.supervisor().late_wakes(),
        "supervisor stopped"
    );
    Ok(())
}
