//! The supervisor process (DESIGN §10): a thin shell around `exc_supervisor::Supervisor`.
//! It feeds the component every heartbeat, machine state and force estimate with the
//! wall-clock time it received them, checks every 100 ms that the critical processes'
//! pids (from their heartbeats) still exist, and
//! every millisecond publishes the enable lease (valid for `lease_ns`; the sensor driver
//! forwards actuator commands only under a fresh one) and, every 10 ms and on each change,
//! its status.
//!
//! Liveness (heartbeats, pids) is CLOCK_MONOTONIC in both run clocks: it is about the
//! real processes. In `--clock lockstep` the enable lease and the invalid-data tolerance
//! run on machine time (the state stamps) and a lease follows every state, so the
//! simulated machine's outcome does not depend on scheduling (`MachineClock::Lockstep`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{Bus, ClockMode, Flow, ProcessLoop, RealtimeClock, monotonic_ns};
use exc_messages::{Name, SupervisorAction, SupervisorState, channels};
use exc_supervisor::{MachineClock, MachineRange, Supervisor, SupervisorConfig, parse_mode};

/// How often the critical processes' pids are checked.
const NODE_CHECK: Duration = Duration::from_millis(100);

#[derive(Parser)]
#[command(name = "exc-supervisor", about = "The safety supervisor as a process")]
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
    let args = Args::parse();
    exc_bus::logging::run_main(|| run(&args))
}

fn load(args: &Args) -> anyhow::Result<Supervisor> {
    let path = args.config.join("supervisor.toml");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let mut config: SupervisorConfig = toml::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e.to_string().trim_end()))?;
    if let Some(mode) = &args.mode {
        parse_mode(mode)?;
        config.mode = mode.clone();
    }
    let params = exc_model::MachineParams::load(args.config.join("excavator.toml"))?;
    let limits = exc_model::JointLimits::from_params(&params);
    let cylinders = exc_model::Cylinders::from_params(&params);
    let machine = MachineRange {
        min_rad: limits.min_rad.into(),
        max_rad: limits.max_rad.into(),
        max_force_n: cylinders
            .cylinders
            .iter()
            .map(|c| c.force_limits_n(cylinders.relief_pressure_pa).1)
            .fold(0.0, f64::max),
    };
    let clock = match args.clock {
        ClockMode::Realtime => MachineClock::Realtime,
        ClockMode::Lockstep => MachineClock::Lockstep,
    };
    Ok(Supervisor::new(config, machine)
        .with_context(|| format!("{}", path.display()))?
        .with_clock(clock))
}

fn run(args: &Args) -> anyhow::Result<()> {
    let mut supervisor = load(args).context("cannot build the supervisor")?;
    let critical = supervisor.config().critical.clone();
    let bus = Bus::open("supervisor")?;
    let heartbeats = bus.subscriber(&channels::HEARTBEAT)?;
    let states = bus.subscriber(&channels::MACHINE_STATE)?;
    let estimates = bus.subscriber(&channels::FORCE_ESTIMATE)?;
    let requests = bus.subscriber(&channels::SUPERVISOR_REQUEST)?;
    let plans = bus.subscriber(&channels::NOMINAL_PLAN)?;
    let mut leases = bus.publisher(&channels::ENABLE_LEASE)?;
    let mut statuses = bus.publisher(&channels::SUPERVISOR_STATUS)?;

    let clock = RealtimeClock;
    exc_bus::realtime::request(args.clock == ClockMode::Realtime).map_err(anyhow::Error::msg)?;
    let process = ProcessLoop::new(&bus, &clock)?.with_period(Duration::from_millis(1))?;
    let on_heartbeat = process.on_data(&heartbeats)?;
    let on_state = process.on_data(&states)?;
    let on_estimate = process.on_data(&estimates)?;
    let on_request = process.on_data(&requests)?;
    let on_plan = process.on_data(&plans)?;
    // The planner's reason while it has no plan (the machine holds): reported in the status.
    let mut waiting_for = Name::EMPTY;
    let node_check = process.every(NODE_CHECK)?;
    // The pid each critical process last reported in its heartbeat.
    let mut pids: Vec<Option<u32>> = vec![None; critical.len()];
    let mut ticks = 0u64;
    let mut last_state = SupervisorState::Starting;
    let mut failure = None;
    tracing::info!(critical = ?critical, "supervising");
    process.run(|wake| {
        let result = (|| -> anyhow::Result<()> {
            let now = monotonic_ns();
            supervisor.on_wake(now);
            if wake.is(&on_heartbeat) {
                while let Some(h) = heartbeats.receive()? {
                    if let Some(i) = critical.iter().position(|c| c == h.header.source.as_str()) {
                        pids[i] = Some(h.pid);
                    }
                    supervisor.on_heartbeat(&h, now);
                }
            }
            // In lockstep both queues are read on either wake-up (states first: a step's
            // state is always in before its estimate), then a lease covering the newest
            // step judged whole goes to the driver, which waits for it.
            let lockstep = args.clock == ClockMode::Lockstep;
            let machine_data = wake.is(&on_state) || wake.is(&on_estimate);
            if wake.is(&on_state) || (lockstep && machine_data) {
                while let Some(s) = states.receive()? {
                    supervisor.on_state(&s, now);
                }
            }
            if wake.is(&on_estimate) || (lockstep && machine_data) {
                while let Some(e) = estimates.receive()? {
                    supervisor.on_estimate(&e, now);
                }
            }
            if lockstep && machine_data {
                let lease = supervisor.tick(now).lease;
                leases.publish(lease, lease.header.stamp_ns)?;
            }
            if wake.is(&on_request) {
                while let Some(r) = requests.receive()? {
                    let who = r.header.source.as_str();
                    match r.action {
                        // Only a halt is reset: a running set is left alone.
                        SupervisorAction::Reset
                            if supervisor.status().state == SupervisorState::Halted =>
                        {
                            let was = supervisor.status().halt_reason;
                            // Who asked, by pid and executable, is in the log either way.
                            let exe = executable(r.pid);
                            match supervisor.reset(now) {
                                Ok(()) => tracing::warn!(
                                    by = who,
                                    pid = r.pid,
                                    exe = %exe,
                                    cleared = ?was,
                                    "reset"
                                ),
                                Err(why) => tracing::warn!(
                                    by = who,
                                    pid = r.pid,
                                    exe = %exe,
                                    "reset refused: {why}"
                                ),
                            }
                        }
                        SupervisorAction::Reset => {}
                        SupervisorAction::Stop => {
                            let detail = format!("{who}: {}", r.detail.as_str());
                            supervisor.request_stop(&detail, now);
                        }
                        SupervisorAction::None => {}
                    }
                }
            }
            if wake.is(&on_plan) {
                while let Some(p) = plans.receive()? {
                    let why = if p.valid {
                        Name::EMPTY
                    } else {
                        Name::new(&format!("no plan: {}", p.invalid_reason.as_str()))
                    };
                    if why != waiting_for {
                        if p.valid {
                            tracing::info!(cycle = p.cycle, "the planner has a plan");
                        } else {
                            tracing::warn!(
                                cycle = p.cycle,
                                reason = p.invalid_reason.as_str(),
                                "the machine waits: the planner has no plan"
                            );
                        }
                        waiting_for = why;
                    }
                }
            }
            if wake.is(&node_check) {
                // A critical process whose pid is gone has died, whatever its node left
                // behind (node names are machine-wide; pids are not shared between sets).
                for (name, pid) in critical.iter().zip(pids.iter_mut()) {
                    if let Some(p) = *pid
                        && !alive(p)
                    {
                        supervisor.on_process_dead(name, now);
                        *pid = None;
                    }
                }
            }
            if wake.is_tick() {
                let mut out = supervisor.tick(now);
                out.status.waiting_for = waiting_for;
                // Stamped on the lease's clock (machine time in lockstep).
                leases.publish(out.lease, out.lease.header.stamp_ns)?;
                ticks += 1;
                if out.status.state != last_state || ticks.is_multiple_of(10) {
                    if out.status.state == SupervisorState::Halted && last_state != out.status.state
                    {
                        tracing::warn!(
                            reason = ?out.status.halt_reason,
                            detail = out.status.halt_detail.as_str(),
                            "halted"
                        );
                    } else if out.status.state != last_state {
                        tracing::info!(state = ?out.status.state, "supervisor state");
                    }
                    last_state = out.status.state;
                    statuses.publish(out.status, now)?;
                }
            }
            Ok(())
        })();
        Flow::stop_on_error(result, &mut failure)
    })?;
    tracing::info!(
        late_wakes = supervisor.late_wakes(),
        "supervisor stopped (late wakes: past the state deadline, within the overrun)"
    );
    match failure {
        Some(error) => Err(error),
        None => Ok(()),
    }
}

/// Whether a process with `pid` exists and is not a zombie (killed, not yet reaped by its
/// parent: signal 0 still reaches it, /proc shows state `Z`).
fn alive(pid: u32) -> bool {
    let Ok(raw) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: kill with signal 0 only checks that the process exists and may be signalled.
    let result = unsafe { libc::kill(raw, 0) };
    let exists = result == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM);
    if !exists {
        return false;
    }
    // /proc/PID/stat: "pid (comm) S ..."; comm may hold spaces and parentheses.
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_none_or(|state| state != "Z" && state != "X"),
        Err(_) => false,
    }
}

/// The executable of `pid` (for the log of who reset the machine), or why it is unknown.
fn executable(pid: u32) -> String {
    if pid == 0 {
        return "(no pid given)".into();
    }
    std::fs::read_link(format!("/proc/{pid}/exe")).map_or_else(
        |e| format!("(unknown: {e})"),
        |path| path.display().to_string(),
    )
}
