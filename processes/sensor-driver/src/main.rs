//! The sensor driver process (DESIGN §1): a thin shell around `exc_can`'s `StateDecoder`
//! and `ActuatorWriter`.
//!
//! * In: the machine's CAN frames from one of three sources — `sim` (the simulator's
//!   shared-memory CAN channel), `candump:FILE` (a candump log replayed at 1 kHz) or
//!   `socketcan:IFACE` (the real machine; this machine's kernel has no SocketCAN, so it
//!   fails to open here, naming the interface).
//! * Out: one checked `MachineState` per step of frames, stamped with the step's time.
//! * Actuator frames: it is their only writer. Each joint command is answered with one
//!   actuator frame, which follows the command only under a fresh enable lease from the
//!   supervisor (and a fresh, finite, non-hold command); otherwise it is a stop frame. A
//!   1 ms tick also sends a stop frame whenever no command came for longer than a command
//!   stays fresh, so a dead controller leaves the machine stopped, not on its last
//!   reference.
//!
//! Lease and command ages are measured on the run's clock from the earlier of stamp and
//! reception: CLOCK_MONOTONIC in realtime, machine time (the newest state stamp) in
//! lockstep; a command answering a state more than its maximum age older than the newest
//! state is not followed either. The frames sent to the
//! simulator carry the stamp of the state they answer (the lockstep simulator steps on
//! it). In lockstep the machine waits for the loop, so a command that finds no lease
//! covering its step (or the supervisor still starting) waits for the supervisor's next
//! lease (up to [`LEASE_WAIT`] of wall time, then it is answered with a stop frame), and
//! there is no silence stop: machine
//! time does not pass without an answer. A step the simulator offers again is answered
//! from the state already published for it.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use serde::Deserialize;

use exc_bus::{Bus, Clock, ClockMode, Flow, LockstepClock, ProcessLoop, RealtimeClock};
use exc_can::{
    ActuatorConfig, ActuatorWriter, Batch, CandumpReplay, Dbc, Decision, FrameSource, ReplayConfig,
    SocketCanSource, StateDecoder, StateDecoderConfig, StopReason,
};
use exc_messages::{CanFrameBatch, Header, MachineState, Name, channels};

/// How long, in lockstep, a command waits for a lease covering its step before the step
/// is answered with a stop frame: the supervisor's heartbeat deadline (config/
/// supervisor.toml); a supervisor this late is gone or stuck.
const LEASE_WAIT: Duration = Duration::from_millis(350);

#[derive(Parser)]
#[command(
    name = "exc-sensor-driver",
    about = "CAN frames to machine state; actuator frames under the lease"
)]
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
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct DriverFile {
    dbc: Option<String>,
    #[serde(default)]
    decoder: StateDecoderConfig,
    #[serde(default)]
    actuator: ActuatorConfig,
}

/// The frame backends other than the simulator's channel.
enum Hardware {
    /// A candump log, replayed at 1 kHz.
    Replay(Box<CandumpReplay<std::io::BufReader<std::fs::File>>>),
    /// The machine's bus.
    Socket(SocketCanSource),
}

impl Hardware {
    fn source(&mut self) -> &mut dyn FrameSource {
        match self {
            Hardware::Replay(replay) => replay.as_mut(),
            Hardware::Socket(socket) => socket,
        }
    }
}

enum Source {
    Sim,
    Candump(PathBuf),
    SocketCan(String),
}

fn parse_source(text: &str) -> anyhow::Result<Source> {
    match text.split_once(':') {
        None if text == "sim" => Ok(Source::Sim),
        Some(("candump", path)) if !path.is_empty() => Ok(Source::Candump(PathBuf::from(path))),
        Some(("socketcan", iface)) if !iface.is_empty() => Ok(Source::SocketCan(iface.into())),
        _ => anyhow::bail!("--source {text}: expected sim, candump:FILE or socketcan:IFACE"),
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    exc_bus::logging::run_main(|| drive(&args))
}

struct Parts {
    decoder: StateDecoder,
    writer: ActuatorWriter,
}

fn load(args: &Args) -> anyhow::Result<Parts> {
    let path = args.config.join("sensor-driver.toml");
    let file: DriverFile = match std::fs::read_to_string(&path) {
        Ok(text) => toml::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e.to_string().trim_end()))?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => DriverFile::default(),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let dbc_path = args
        .config
        .join(file.dbc.as_deref().unwrap_or("excavator.dbc"));
    let dbc = Dbc::load(&dbc_path)?;
    let decoder = StateDecoder::new(&dbc, file.decoder)
        .with_context(|| format!("{}: [decoder]", path.display()))?;
    let writer = ActuatorWriter::new(&dbc, file.actuator)
        .with_context(|| format!("{}: [actuator]", path.display()))?;
    Ok(Parts { decoder, writer })
}

fn drive(args: &Args) -> anyhow::Result<()> {
    let source = parse_source(&args.source)?;
    let Parts {
        mut decoder,
        writer,
    } = load(args).context("cannot build the sensor driver")?;
    // Open the hardware before the bus: a missing interface is the first error reported.
    let hardware: Option<Hardware> = match &source {
        Source::Sim => None,
        Source::Candump(path) => Some(Hardware::Replay(Box::new(CandumpReplay::open(
            path,
            ReplayConfig::default(),
        )?))),
        Source::SocketCan(iface) => Some(Hardware::Socket(SocketCanSource::open(iface)?)),
    };
    let bus = Bus::open("sensor-driver")?;
    let mut states = bus.publisher(&channels::MACHINE_STATE)?;
    let to_machine = bus.publisher(&channels::CAN_TO_MACHINE)?;
    let from_machine = bus.subscriber(&channels::CAN_FROM_MACHINE)?;
    let commands = bus.subscriber(&channels::JOINT_COMMAND)?;
    let leases = bus.subscriber(&channels::ENABLE_LEASE)?;

    let realtime = RealtimeClock;
    let lockstep = LockstepClock::new();
    let clock: &dyn Clock = match args.clock {
        ClockMode::Realtime => &realtime,
        ClockMode::Lockstep => &lockstep,
    };
    exc_bus::realtime::request(args.clock == ClockMode::Realtime).map_err(anyhow::Error::msg)?;
    let process = ProcessLoop::new(&bus, clock)?.with_period(Duration::from_millis(1))?;
    let silence_ns = writer.config().command_max_age_ns;
    let mut out = Output {
        writer,
        to_machine,
        hardware,
    };
    let on_frames = process.on_data(&from_machine)?;
    let on_command = process.on_data(&commands)?;
    let on_lease = process.on_data(&leases)?;
    tracing::info!(source = %args.source, clock = ?args.clock, "driving");

    let mut seq = 0u64;
    let lockstep_run = args.clock == ClockMode::Lockstep;
    let mut last_state_stamp = 0u64;
    let mut last_state: Option<MachineState> = None;
    let mut last_command_ns = clock.now_ns();
    // Lockstep: the step (its stamp) whose command waits for a lease, since when.
    let mut waiting: Option<(u64, Instant)> = None;
    // The latest lease enables; one ever did (before that, a disabled lease is the
    // supervisor starting up, not a halt: in lockstep the machine waits for it).
    let (mut lease_enabled, mut ever_enabled) = (false, false);
    // The latest lease's stamp: in lockstep, the newest step the supervisor has judged.
    let mut lease_stamp_ns = 0u64;
    let lease_missing = |d: Decision, ever_enabled: bool| match d {
        Decision::Stop(StopReason::NoLease | StopReason::LeaseExpired) => true,
        Decision::Stop(StopReason::LeaseDisabled) => !ever_enabled,
        _ => false,
    };
    // A frame that answers no command (a halt, silence) is stamped now in realtime (the
    // last state's stamp would put it out of order in the log), and with the step it
    // belongs to in lockstep (the simulator steps on it).
    let unanswered_stamp = |last_state_ns: u64| {
        if lockstep_run {
            last_state_ns
        } else {
            clock.now_ns()
        }
    };
    let mut frames = Vec::new();
    // The commands of one wake-up, kept between wake-ups (no allocation at 1 kHz).
    let mut backlog: Vec<exc_messages::JointCommand> = Vec::with_capacity(64);
    let mut failure = None;
    let mut ended = false;
    process.run(|wake| {
        let result = (|| -> anyhow::Result<()> {
            // Decodes and publishes a step's frames, or publishes `again` (a step offered
            // again) as it was.
            let mut publish_state = |batch: &CanFrameBatch,
                                     stamp_ns: u64,
                                     again: Option<MachineState>|
             -> anyhow::Result<MachineState> {
                let state = match again {
                    Some(state) => state,
                    None => {
                        seq += 1;
                        decoder.decode(batch, stamp_ns, seq - 1)
                    }
                };
                states.publish(state, stamp_ns)?;
                Ok(state)
            };
            if wake.is(&on_lease) {
                let mut halted = false;
                while let Some(lease) = leases.receive()? {
                    halted |= lease_enabled && !lease.enabled;
                    lease_enabled = lease.enabled;
                    lease_stamp_ns = lease.header.stamp_ns;
                    ever_enabled |= lease.enabled;
                    out.writer.set_lease(&lease, clock.now_ns());
                }
                // A halt is answered at once: the current step gets a stop frame.
                if halted {
                    waiting = None;
                    out.send(clock, unanswered_stamp(last_state_stamp))?;
                }
                if let Some((stamp_ns, _)) = waiting
                    && !lease_missing(out.writer.decide(clock.now_ns()), ever_enabled)
                    && !(lease_enabled && lease_stamp_ns < stamp_ns)
                {
                    waiting = None;
                    out.send(clock, stamp_ns)?;
                }
            }
            if wake.is(&on_frames) {
                while let Some(batch) = from_machine.receive()? {
                    let stamp_ns = batch.header.stamp_ns;
                    if lockstep_run {
                        if let Some(state) = last_state.filter(|_| stamp_ns == last_state_stamp) {
                            // The simulator offers a step again: same state, same stamp.
                            publish_state(&batch, stamp_ns, Some(state))?;
                            continue;
                        }
                        lockstep.advance_to(stamp_ns);
                    }
                    let state = publish_state(&batch, stamp_ns, None)?;
                    if state.valid.joints {
                        out.writer.set_measured(state.joint_angle_rad);
                    }
                    out.writer.set_state_stamp(stamp_ns);
                    last_state_stamp = stamp_ns;
                    last_state = Some(state);
                }
            }
            if wake.is(&on_command) {
                // In realtime a backlog (a driver that was not scheduled) is answered by
                // its newest command alone; in lockstep every step is answered.
                backlog.clear();
                if lockstep_run {
                    while let Some(command) = commands.receive()? {
                        backlog.push(command);
                    }
                } else {
                    backlog.extend(commands.latest()?);
                }
                for command in backlog.drain(..) {
                    let now = clock.now_ns();
                    out.writer.set_command(&command, now);
                    last_command_ns = now;
                    // In lockstep a step is followed only under a lease judged on it.
                    let stamp_ns = command.header.stamp_ns;
                    let unjudged = lease_enabled && lease_stamp_ns < stamp_ns;
                    if lockstep_run
                        && (lease_missing(out.writer.decide(now), ever_enabled) || unjudged)
                    {
                        // A step answered again (offered again) keeps its first wait.
                        let since = waiting
                            .filter(|(s, _)| *s == stamp_ns)
                            .map_or_else(Instant::now, |(_, t)| t);
                        waiting = Some((stamp_ns, since));
                        continue;
                    }
                    waiting = None;
                    out.send(clock, command.header.stamp_ns)?;
                }
            }
            if wake.is_tick() {
                if let Some(source) = out.hardware.as_mut() {
                    match source.source().next_batch(&mut frames)? {
                        Batch::Ended => {
                            ended = true;
                            return Ok(());
                        }
                        Batch::Frames { .. } => {
                            let mut batch = CanFrameBatch::default();
                            for frame in &frames {
                                if batch.frames.push(*frame).is_err() {
                                    tracing::warn!(
                                        "more frames in one step than a batch holds; rest dropped"
                                    );
                                    break;
                                }
                            }
                            let stamp_ns = clock.now_ns();
                            let state = publish_state(&batch, stamp_ns, None)?;
                            if state.valid.joints {
                                out.writer.set_measured(state.joint_angle_rad);
                            }
                            out.writer.set_state_stamp(stamp_ns);
                            last_state_stamp = stamp_ns;
                        }
                    }
                }
                // No command for longer than a command stays fresh: the machine gets stop
                // frames, not silence. (Never in lockstep: machine time waits for commands.)
                if clock.now_ns().saturating_sub(last_command_ns) > silence_ns {
                    out.send(clock, unanswered_stamp(last_state_stamp))?;
                }
                // A supervisor that never enabled is starting (or halted at start): the
                // machine waits for it, without a time limit.
                if let Some((stamp_ns, since)) = waiting
                    && ever_enabled
                    && since.elapsed() > LEASE_WAIT
                {
                    waiting = None;
                    out.send(clock, stamp_ns)?;
                }
            }
            Ok(())
        })();
        if ended {
            return Flow::Stop;
        }
        Flow::stop_on_error(result, &mut failure)
    })?;
    let stats = out.writer.stats();
    tracing::info!(
        states = seq,
        followed = stats.followed,
        stopped = stats.stopped_total(),
        can_errors = ?decoder.can_errors(),
        "sensor driver stopped"
    );
    match failure {
        Some(error) => Err(error),
        None => Ok(()),
    }
}

/// Where actuator frames go: the writer that decides them and the simulator's channel or
/// the hardware.
struct Output {
    writer: ActuatorWriter,
    to_machine: exc_bus::Publisher<CanFrameBatch>,
    hardware: Option<Hardware>,
}

impl Output {
    /// One actuator frame as the writer decides it, to the simulator's channel (stamped
    /// with the state it answers) or the hardware.
    fn send(&mut self, clock: &dyn Clock, stamp_ns: u64) -> anyhow::Result<()> {
        let (frame, _decision) = self.writer.frame(clock.now_ns());
        match &mut self.hardware {
            None => {
                let mut batch = CanFrameBatch {
                    header: Header {
                        stamp_ns,
                        source: Name::new("sensor-driver"),
                        ..Default::default()
                    },
                    ..Default::default()
                };
                batch
                    .frames
                    .push(frame)
                    .map_err(|e| anyhow::anyhow!("actuator batch: {e}"))?;
                self.to_machine.publish(batch, stamp_ns)?;
            }
            Some(Hardware::Socket(socket)) => socket.send(&frame)?,
            // A replay has no machine to command.
            Some(Hardware::Replay(_)) => {}
        }
        Ok(())
    }
}
