//! The controller process (DESIGN §1): a thin shell around `exc_control::Controller`. It
//! wakes on every machine-state sample, steps the controller, and publishes the joint
//! command and the force estimate stamped with the state's time; it starts a cycle on
//! each plan with a new cycle number (the planner re-offers its plan, and the last one is
//! replayed to a controller that starts or restarts after it was sent). Its status
//! (cycle, phase) goes out on every change and every 100 steps; the planner sends the
//! next plan when it says `Done`.
//!
//! In lockstep the machine waits for plans: a state that finds the controller with no
//! plan, or done with its cycle, is answered only once the next plan has arrived, so
//! each cycle starts at the same step whatever the planner's timing.
//!
//! Event-driven: no period of its own. Its heartbeat carries the input deadline misses
//! (no state within `--state-deadline-ms`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{
    Bus, Clock, ClockMode, Flow, LockstepClock, ProcessLoop, Publisher, RealtimeClock, Replay,
};
use exc_control::{ControlConfig, ControlMode, Controller};
use exc_dmp::DmpConfig;
use exc_messages::{ControllerStatus, CyclePhase, JointCommand, MachineState, channels};
use exc_modulator::{ForcePattern, Patterns};

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Mode {
    /// Follow the plan without force feedback.
    Nominal,
    /// Bend the plan by the expert force pattern.
    Modulated,
    /// Bend it with the pattern's medium scale estimated online in each cut.
    ModulatedAdaptive,
}

#[derive(Parser)]
#[command(name = "exc-controller", about = "The 1 kHz controller as a process")]
struct Args {
    /// The configuration directory (control.toml, dmp.toml, excavator.toml, expert/).
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// With or without force modulation.
    #[arg(long, value_enum, default_value_t = Mode::Modulated)]
    mode: Mode,
    /// The soil preset whose pattern scale applies (`modulation.pattern_scale`).
    #[arg(long, default_value = "clay")]
    soil: String,
    /// `realtime` or `lockstep` (heartbeats follow the state's stamps).
    #[arg(long, default_value = "realtime")]
    clock: ClockMode,
    /// Follow `modulation.taught_pattern` (the taught paths' pattern) instead of the
    /// experts' `modulation.pattern`: for a planner serving taught paths.
    #[arg(long)]
    taught_pattern: bool,
    /// A state later than this counts as a missed input deadline.
    #[arg(long, default_value_t = 5)]
    state_deadline_ms: u64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    exc_bus::logging::run_main(|| run(&args))
}

fn build(args: &Args) -> anyhow::Result<Controller> {
    let dir = &args.config;
    let control = ControlConfig::load(&dir.join("control.toml"))?;
    let dmp = DmpConfig::load(&dir.join("dmp.toml"))?;
    // The taught paths follow the taught cycle's pattern; learned plans the experts'
    // pattern of their terrain (or the single one, as control.toml says).
    let pattern = if args.taught_pattern {
        Patterns::Single(ForcePattern::load(
            &dir.join(&control.modulation.taught_pattern),
        )?)
    } else {
        control.learned_patterns(dir)?
    };
    let params = exc_model::MachineParams::load(dir.join("excavator.toml"))?;
    let scale = control.pattern_scale(&args.soil)?;
    let mode = match args.mode {
        Mode::Nominal => ControlMode::Nominal,
        Mode::Modulated => ControlMode::Modulated,
        Mode::ModulatedAdaptive => ControlMode::ModulatedAdaptive,
    };
    Ok(Controller::new(
        &params, &control, dmp, pattern, scale, mode,
    )?)
}

fn run(args: &Args) -> anyhow::Result<()> {
    let mut controller = build(args).context("cannot build the controller")?;
    let bus = Bus::open("controller")?;
    let states = bus.subscriber(&channels::MACHINE_STATE)?;
    let plans = bus.subscriber_by_name::<exc_messages::NominalPlan>(
        channels::NOMINAL_PLAN.name,
        channels::NOMINAL_PLAN.rate_hz,
        Replay::LastSecond,
    )?;
    let supervisor = bus.subscriber(&channels::SUPERVISOR_STATUS)?;
    let mut commands = bus.publisher(&channels::JOINT_COMMAND)?;
    let mut estimates = bus.publisher(&channels::FORCE_ESTIMATE)?;
    let mut status = StatusOut {
        publisher: bus.publisher(&channels::CONTROLLER_STATUS)?,
        last: None,
        since_last: 0,
    };

    let realtime = RealtimeClock;
    let lockstep = LockstepClock::new();
    let clock: &dyn Clock = match args.clock {
        ClockMode::Realtime => &realtime,
        ClockMode::Lockstep => &lockstep,
    };
    exc_bus::realtime::request(args.clock == ClockMode::Realtime).map_err(anyhow::Error::msg)?;
    let process = ProcessLoop::new(&bus, clock)?;
    let on_state =
        process.on_data_within(&states, Duration::from_millis(args.state_deadline_ms))?;
    let on_plan = process.on_data(&plans)?;
    let on_supervisor = process.on_data(&supervisor)?;
    tracing::info!(mode = ?args.mode, soil = %args.soil, "controlling");
    let mut failure = None;
    let mut last_hold = String::new();
    let lockstep_run = args.clock == ClockMode::Lockstep;
    // Lockstep: the last step answered (stamp, command), and a step waiting for a plan.
    let mut answered: Option<(u64, JointCommand)> = None;
    let mut unplanned: Option<MachineState> = None;
    let mut refused_cycle: Option<u64> = None;
    let mut answer = |state: &MachineState,
                      controller: &mut Controller,
                      commands: &mut Publisher<JointCommand>,
                      status: &mut StatusOut|
     -> anyhow::Result<(u64, JointCommand)> {
        let stamp_ns = state.header.stamp_ns;
        let out = controller.step(state);
        status.offer(controller, stamp_ns)?;
        // A hold says why, once per change of reason.
        let reason = out.command.hold_reason.as_str();
        if out.command.hold && reason != last_hold {
            tracing::warn!(reason, "holding");
        }
        last_hold.clear();
        if out.command.hold {
            last_hold.push_str(reason);
        }
        estimates.publish(out.estimate, stamp_ns)?;
        commands.publish(out.command, stamp_ns)?;
        Ok((stamp_ns, out.command))
    };
    // The states of one wake-up, kept between wake-ups (no allocation at 1 kHz).
    let mut backlog: Vec<MachineState> = Vec::with_capacity(64);
    process.run(|wake| {
        let result = (|| -> anyhow::Result<()> {
            if wake.is(&on_supervisor) {
                while let Some(s) = supervisor.receive()? {
                    if controller.on_supervisor(s.state) {
                        tracing::warn!(
                            "the halt was cleared: starting over from where the machine stands"
                        );
                        refused_cycle = None;
                    }
                }
            }
            if wake.is(&on_plan) {
                while let Some(plan) = plans.receive()? {
                    // The planner re-offers its plan until the next cycle's; the cycle in
                    // progress is not restarted by its own plan, a refused one is refused
                    // once.
                    if controller.plan_cycle() == Some(plan.cycle)
                        || refused_cycle == Some(plan.cycle)
                    {
                        continue;
                    }
                    match controller.set_plan(&plan) {
                        Ok(()) => tracing::info!(cycle = plan.cycle, "plan accepted"),
                        Err(e) => {
                            tracing::warn!(cycle = plan.cycle, "{e}");
                            refused_cycle = Some(plan.cycle);
                        }
                    }
                }
                if !controller.awaits_plan()
                    && let Some(state) = unplanned.take()
                {
                    answered = Some(answer(&state, &mut controller, &mut commands, &mut status)?);
                }
            }
            if wake.is(&on_state) {
                // In realtime a controller that wakes up with a backlog (it was frozen or
                // not scheduled) answers only the newest state: the older ones are past.
                backlog.clear();
                if lockstep_run {
                    while let Some(state) = states.receive()? {
                        backlog.push(state);
                    }
                } else {
                    let before = states.received();
                    backlog.extend(states.latest()?);
                    // A state or two behind is scheduling; more is worth a line.
                    let skipped = (states.received() - before).saturating_sub(1);
                    if skipped >= BEHIND_WARN {
                        tracing::warn!(skipped, "woke up behind: answering only the newest state");
                    }
                }
                for state in backlog.drain(..) {
                    let stamp_ns = state.header.stamp_ns;
                    if lockstep_run {
                        // A step offered again gets the same answer, not a second step.
                        if let Some((stamp, command)) = answered
                            && stamp == stamp_ns
                        {
                            commands.publish(command, stamp_ns)?;
                            continue;
                        }
                        lockstep.advance_to(stamp_ns);
                        // The machine waits for the cycle's plan rather than stepping on
                        // holds (or over the truck), so every run starts each cycle at
                        // the same step.
                        if controller.awaits_plan() {
                            if unplanned.is_none() {
                                tracing::info!(phase = ?controller.phase(), "waiting for a plan");
                            }
                            status.offer(&controller, stamp_ns)?;
                            unplanned = Some(state);
                            continue;
                        }
                    }
                    answered = Some(answer(&state, &mut controller, &mut commands, &mut status)?);
                }
            }
            Ok(())
        })();
        Flow::stop_on_error(result, &mut failure)
    })?;
    match failure {
        Some(error) => Err(error),
        None => {
            let stats = controller.stats();
            tracing::info!(
                steps = stats.steps,
                holds = stats.holds,
                "controller stopped"
            );
            Ok(())
        }
    }
}

/// Publishes the controller's status on each change of cycle or phase and every
/// [`STATUS_EVERY`] steps.
struct StatusOut {
    publisher: Publisher<ControllerStatus>,
    last: Option<(u64, CyclePhase)>,
    since_last: u32,
}

/// States skipped in one wake-up from which a controller that fell behind says so.
const BEHIND_WARN: u64 = 5;

/// Steps between two unchanged statuses (100 ms at 1 kHz).
const STATUS_EVERY: u32 = 100;

impl StatusOut {
    fn offer(&mut self, controller: &Controller, stamp_ns: u64) -> anyhow::Result<()> {
        let now = (controller.plan_cycle().unwrap_or(0), controller.phase());
        self.since_last += 1;
        if self.last == Some(now) && self.since_last < STATUS_EVERY {
            return Ok(());
        }
        if self.last.map(|(_, p)| p) != Some(now.1) {
            tracing::info!(cycle = now.0, phase = ?now.1, "phase");
        }
        self.last = Some(now);
        self.since_last = 0;
        let status = ControllerStatus {
            cycle: now.0,
            phase: now.1,
            plan_elapsed_s: controller.plan_elapsed_s().unwrap_or(0.0),
            holds: controller.stats().holds,
            ..Default::default()
        };
        self.publisher.publish(status, stamp_ns)?;
        Ok(())
    }
}
