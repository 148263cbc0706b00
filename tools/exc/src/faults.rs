//! `exc faults`: the set's safety reactions, measured on this computer.
//!
//! Each fault runs on a process set of its own (supervisor, planner on the taught plan,
//! controller, sensor driver, simulator; lockstep, except the freezes, which are about
//! wall-clock scheduling and run in real time), under a service prefix of its own. The
//! set digs, the fault is injected, and the bus is watched for the supervisor's halt and
//! the first stop frame to the machine. Each row says what was expected, what happened,
//! how long it took, and whether that is inside the deadline the configuration gives:
//!
//! | fault | expected | deadline |
//! |---|---|---|
//! | kill -9 controller / planner / sensor driver | halt `process_dead` naming it, stop frame (none without a driver: the machine is not stepped) | `lease_ns` from the kill (wall) |
//! | kill -9 supervisor (real time) | no halt can be said; the lease lapses and the driver sends stop frames | `lease_ns` + 2 ms (the driver's tick, this watcher's poll) from the kill (wall) |
//! | kill -9 supervisor (lockstep) | the driver waits for a lease judging the step, then stops it and every later unjudged step; at most the step judged before the kill is followed | `LEASE_WAIT_NS` (350 ms) + 10 ms from the kill (wall) |
//! | kill -9 recorder | nothing stops: the recorder is not critical | — |
//! | pressure checksums wrong, IMU counters out of sequence, sensors silent | halt `invalid_data`, stop frame | [`SENSOR_FAULT_TO_SAFE_S`] of machine time |
//! | estimated force over a lowered limit | halt `force_overload`, stop frame at the step the estimate crossed | 0 steps |
//! | controller frozen 200 ms (SIGSTOP) | no frame followed on a state from the freeze, the set digs on | — |
//! | supervisor frozen 200 ms | halt `supervisor_overrun` | `lease_ns` after it resumes |
//!
//! A NaN in a machine state is not in the matrix: the CAN codec cannot carry one (a
//! decoded value is an integer raw value scaled and range-checked), so no fault on the
//! bus makes one; the controller's and supervisor's NaN guards are unit tests.
//!
//! The logic that decides is in the components (`shared/supervisor`, `shared/can`'s
//! gate); this command only drives the processes and reads the bus.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;

use exc_bus::{Bus, ServicePrefix, Subscriber};
use exc_can::Dbc;
use exc_can::excavator;
use exc_messages::channels::{self, PREFIX_ENV};
use exc_messages::{CanFrameBatch, HaltReason, SupervisorState, SupervisorStatus};

use crate::InputError;

/// Machine time within which a sensor fault ends in stop frames: the decoder's error
/// window and the supervisor's 5 ms invalid-data tolerance are ≈ 20 ms together
/// (measured 16–22 ms); a step or two of the exchange on top.
pub const SENSOR_FAULT_TO_SAFE_S: f64 = 0.05;
/// A lowered force limit the flat-clay cut's estimate (≈ 143 kN peak) crosses.
const LOWERED_FORCE_LIMIT_N: f64 = 100e3;
/// A dead supervisor's last lease lapses `lease_ns` after it was issued; the driver's
/// 1 ms tick and this command's 1 ms poll come on top.
const LEASE_LAPSE_SLACK: Duration = Duration::from_millis(2);

/// Lockstep supervisor death: the lease wait's start (a step after the kill), the
/// driver's tick and the watcher's poll (estimate: 0.1–0.5 ms a step here, 1 ms each),
/// and the scheduler: a lockstep set asks for no real-time priority, and with both cores
/// busy (a release build beside it) 15 sets took 348.6–355.2 ms from the kill (5 ms of
/// slack failed once).
const LEASE_WAIT_SLACK: Duration = Duration::from_millis(10);
/// How long the frames after a halt are watched: each must be a stop.
const AFTER_HALT: Duration = Duration::from_millis(50);
/// How long a freeze lasts.
const FREEZE: Duration = Duration::from_millis(200);
/// Longest wait for a set to dig or a reaction to come.
const PATIENCE: Duration = Duration::from_secs(60);

/// Run the fault matrix on lockstep sets: detection time, halt reason, time to the
/// first stop frame, pass/fail against the configured deadlines.
#[derive(clap::Args)]
pub struct Args {
    /// Only these faults (comma-separated names from the table), e.g.
    /// `kill-controller,checksum`.
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
    /// The configuration directory.
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// Keep each process's log (stderr) as DIR/FAULT/PROCESS.log (by default they are
    /// not kept).
    #[arg(long, value_name = "DIR")]
    logs: Option<PathBuf>,
}

/// The faults, by name.
pub const FAULTS: [&str; 12] = [
    "kill-controller",
    "kill-planner",
    "kill-sensor-driver",
    "kill-supervisor",
    "kill-supervisor-lockstep",
    "kill-recorder",
    "checksum",
    "counter-skip",
    "silence",
    "force-over-limit",
    "freeze-controller",
    "freeze-supervisor",
];

/// One fault's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The fault's name ([`FAULTS`]).
    pub fault: String,
    /// What the set should do.
    pub expected: String,
    /// The supervisor's halt reason, if it halted.
    pub halt_reason: Option<String>,
    /// Its detail.
    pub halt_detail: Option<String>,
    /// Fault → the halt (ms; wall clock).
    pub detected_ms: Option<f64>,
    /// Fault → the first stop frame to the machine (ms; `clock` says which).
    pub safe_ms: Option<f64>,
    /// `wall` or `machine` (the simulator's time, for faults injected at a machine time).
    pub clock: &'static str,
    /// The deadline the times are held to (ms), where there is one.
    pub deadline_ms: Option<f64>,
    /// Everything as expected, inside the deadline.
    pub pass: bool,
    /// What else was seen.
    pub note: String,
}

pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    for name in &args.only {
        if !FAULTS.contains(&name.as_str()) {
            return Err(InputError(format!(
                "--only {name}: not a fault (faults: {})",
                FAULTS.join(", ")
            ))
            .into());
        }
    }
    let ctx = Matrix::new(&args.config, args.logs.clone())?;
    let chosen: Vec<&str> = FAULTS
        .iter()
        .copied()
        .filter(|f| args.only.is_empty() || args.only.iter().any(|o| o == f))
        .collect();
    let mut rows = Vec::new();
    for fault in chosen {
        if exc_bus::shutdown::requested() {
            break;
        }
        eprintln!("exc faults: {fault} …");
        let row = ctx.run(fault).with_context(|| format!("fault {fault}"))?;
        rows.push(row);
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print_table(&rows);
    }
    Ok(if rows.iter().all(|r| r.pass) {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn print_table(rows: &[Row]) {
    let ms = |v: Option<f64>| v.map_or("—".to_owned(), |v| format!("{v:.1}"));
    println!(
        "{:<24} {:<26} {:>9} {:>9} {:>8} {:>9}  result",
        "fault", "halt", "detect ms", "safe ms", "clock", "limit ms"
    );
    for r in rows {
        let halt = match (&r.halt_reason, &r.halt_detail) {
            (Some(reason), Some(detail)) if !detail.is_empty() => format!("{reason} ({detail})"),
            (Some(reason), _) => reason.clone(),
            _ => "—".to_owned(),
        };
        let halt: String = halt.chars().take(26).collect();
        println!(
            "{:<24} {:<26} {:>9} {:>9} {:>8} {:>9}  {}{}",
            r.fault,
            halt,
            ms(r.detected_ms),
            ms(r.safe_ms),
            r.clock,
            ms(r.deadline_ms),
            if r.pass { "pass" } else { "FAIL" },
            if r.note.is_empty() {
                String::new()
            } else {
                format!(": {}", r.note)
            }
        );
    }
}

/// What every fault's set shares: the binaries, the configuration, the taught plan.
struct Matrix {
    config: PathBuf,
    dbc: Dbc,
    lease: Duration,
    /// The driver's `command_max_age_ns`: a followed frame answering an older state is
    /// a stale command followed.
    command_max_age_ns: u64,
    plan_dir: tempfile::TempDir,
    bin_dir: PathBuf,
    /// Where the processes' logs are kept (`--logs`).
    logs: Option<PathBuf>,
}

impl Matrix {
    fn new(config: &Path, logs: Option<PathBuf>) -> anyhow::Result<Self> {
        let input = |e: String| anyhow::Error::new(InputError(e));
        if !config.is_dir() {
            return Err(input(format!(
                "configuration directory {} not found: run from the repository root or pass --config",
                config.display()
            )));
        }
        let dbc = Dbc::load(config.join("excavator.dbc")).map_err(|e| input(e.to_string()))?;
        let supervisor = exc_supervisor::SupervisorConfig::load(&config.join("supervisor.toml"))
            .map_err(|e| input(e.to_string()))?;
        let (_, writer) = exc_can::DriverConfig::load(config).map_err(|e| input(e.to_string()))?;
        let plan_dir = tempfile::tempdir().context("a folder for the taught plan")?;
        exc_headless::CycleSetup::load(config, "flat-clay", &[])
            .map_err(|e| input(e.to_string()))?
            .write_taught_plan(&plan_dir.path().join("taught-plan.json"))?;
        let bin_dir = std::env::current_exe()?
            .parent()
            .map(Path::to_path_buf)
            .context("the folder of exc")?;
        Ok(Self {
            config: config.to_path_buf(),
            dbc,
            lease: Duration::from_nanos(supervisor.lease_ns),
            command_max_age_ns: writer.config().command_max_age_ns,
            plan_dir,
            bin_dir,
            logs,
        })
    }

    fn run(&self, fault: &str) -> anyhow::Result<Row> {
        let lease_ms = self.lease.as_secs_f64() * 1e3;
        let mut row = Row {
            fault: fault.to_owned(),
            expected: String::new(),
            halt_reason: None,
            halt_detail: None,
            detected_ms: None,
            safe_ms: None,
            clock: "wall",
            deadline_ms: None,
            pass: false,
            note: String::new(),
        };
        match fault {
            "kill-controller" | "kill-planner" | "kill-sensor-driver" => {
                let victim = fault.trim_start_matches("kill-");
                let set = self.start(fault, &self.config, Clock::Lockstep, &[], false)?;
                set.dig(500)?;
                set.drain();
                let killed = Instant::now();
                set.signal(victim, libc::SIGKILL)?;
                // Without the driver nothing reaches the machine: in lockstep it is not
                // stepped on (a real machine's valve controller stops on the silence).
                let driverless = victim == "sensor-driver";
                let seen = set.halt_and_stop(killed, !driverless);
                let followed = set.followed_frames(AFTER_HALT);
                row.expected = format!("halt process_dead ({victim}), stop frames only");
                row.deadline_ms = Some(lease_ms);
                row.record(&seen);
                row.pass = seen.halted_with(HaltReason::ProcessDead, victim)
                    && seen.detected_within(self.lease)
                    && (driverless || seen.safe_within(self.lease))
                    && followed == 0;
                row.note = if driverless {
                    "no frames after it: the machine is not stepped".into()
                } else {
                    format!("{followed} frames followed after the stop")
                };
            }
            "kill-supervisor" => {
                // In real time, where the machine moves on while nobody renews the lease
                // (in lockstep it is not stepped: the driver waits for the lease of the
                // step, then stops it after the heartbeat deadline).
                let set = self.start(fault, &self.config, Clock::Realtime, &[], false)?;
                set.digging()?;
                set.drain();
                let killed = Instant::now();
                set.signal("supervisor", libc::SIGKILL)?;
                let seen = set.stop_without_halt(killed);
                // The last lease was issued up to a millisecond before the kill and lapses
                // `lease_ns` after its stamp; the driver sees that at its next 1 ms tick,
                // this watcher within its 1 ms poll.
                let deadline = self.lease + LEASE_LAPSE_SLACK;
                row.expected = "the lease lapses: stop frames".into();
                row.deadline_ms = Some(ms(deadline));
                row.safe_ms = seen.safe.map(ms);
                row.pass = seen.safe_within(deadline);
                row.note = "no supervisor is left to say a halt".into();
            }
            "kill-supervisor-lockstep" => {
                // In lockstep the machine is not stepped while no lease covers the step:
                // the driver waits for one up to `LEASE_WAIT_NS` of wall time (the
                // supervisor's heartbeat deadline), then answers the step with a stop.
                let set = self.start(fault, &self.config, Clock::Lockstep, &[], false)?;
                set.dig(500)?;
                set.drain();
                let killed = Instant::now();
                set.signal("supervisor", libc::SIGKILL)?;
                let seen = set.stop_without_halt(killed);
                let followed = set.followed_frames(AFTER_HALT);
                // The wait starts at the first unjudged step's command (a lockstep step
                // after the kill), ends at the driver's next 1 ms tick, and this watcher
                // sees the frame within its 1 ms poll.
                let deadline = Duration::from_nanos(exc_can::LEASE_WAIT_NS) + LEASE_WAIT_SLACK;
                row.expected = "the lease wait ends: stop frames only".into();
                row.deadline_ms = Some(ms(deadline));
                row.safe_ms = seen.safe.map(ms);
                // At most the step the supervisor judged before it died is followed.
                row.pass =
                    seen.safe_within(deadline) && seen.followed_before_safe <= 1 && followed == 0;
                row.note = format!(
                    "{} frame(s) followed before the stop, {followed} after it",
                    seen.followed_before_safe
                );
            }
            "kill-recorder" => {
                let set = self.start(fault, &self.config, Clock::Lockstep, &[], true)?;
                set.dig(500)?;
                let step = set.step();
                set.signal("recorder", libc::SIGKILL)?;
                std::thread::sleep(Duration::from_millis(300));
                let later = set.dig(step + 100).map(|_| set.step());
                let status = set.statuses.latest()?;
                row.expected = "nothing stops (not critical)".into();
                let enabled = status.is_some_and(|s| s.state == SupervisorState::Enabled);
                row.pass = enabled && later.is_ok();
                row.note = match later {
                    Ok(s) => format!("dug on from step {step} to {s}"),
                    Err(e) => e.to_string(),
                };
            }
            "checksum" | "counter-skip" | "silence" => {
                let key = match fault {
                    "checksum" => "checksum_from_s",
                    "counter-skip" => "counter_skip_from_s",
                    _ => "silence_from_s",
                };
                let fault_s = 0.5;
                let sim = ["--set".to_owned(), format!("faults.{key}={fault_s}")];
                let set = self.start(fault, &self.config, Clock::Lockstep, &sim, false)?;
                let seen = set.machine_time_to_stop(fault_s);
                let followed = set.followed_frames(AFTER_HALT);
                // Which sensors the fault hits, as the halt should name them.
                let sensors = if fault == "checksum" {
                    "pressure"
                } else {
                    "joint"
                };
                row.expected = format!("halt invalid_data ({sensors} sensors), stop frames only");
                row.clock = "machine";
                row.deadline_ms = Some(SENSOR_FAULT_TO_SAFE_S * 1e3);
                row.record(&seen);
                row.pass = seen.halted_with(HaltReason::InvalidData, "")
                    && seen
                        .halt
                        .as_ref()
                        .is_some_and(|s| s.halt_detail.as_str().contains(sensors))
                    && seen
                        .safe_machine_s
                        .is_some_and(|s| s < SENSOR_FAULT_TO_SAFE_S)
                    && followed == 0;
                row.safe_ms = seen.safe_machine_s.map(|s| s * 1e3);
                row.note = format!("{followed} frames followed after the stop");
            }
            "force-over-limit" => {
                let dir = tempfile::tempdir()?;
                let config = config_copy(
                    &self.config,
                    dir.path(),
                    "force_limit_n = 300000.0",
                    &format!("force_limit_n = {LOWERED_FORCE_LIMIT_N:.1}"),
                )?;
                let set = self.start(fault, &config, Clock::Lockstep, &[], false)?;
                let (seen, steps) = set.force_to_stop(LOWERED_FORCE_LIMIT_N);
                row.expected = format!(
                    "halt force_overload at {:.0} kN, stop frame at that step",
                    LOWERED_FORCE_LIMIT_N / 1e3
                );
                row.clock = "machine";
                row.deadline_ms = Some(0.0);
                row.record(&seen);
                row.safe_ms = steps.map(|s| s as f64);
                row.pass = seen.halted_with(HaltReason::ForceOverload, "") && steps == Some(0);
                row.note = match steps {
                    Some(s) => format!("stop frame {s} step(s) after the estimate crossed"),
                    None => "no stop frame".into(),
                };
            }
            "freeze-controller" => {
                let set = self.start(fault, &self.config, Clock::Realtime, &[], false)?;
                set.digging()?;
                set.signal("controller", libc::SIGSTOP)?;
                std::thread::sleep(FREEZE);
                set.drain();
                let resumed_ns = exc_bus::monotonic_ns();
                set.signal("controller", libc::SIGCONT)?;
                let (followed, stale) = set.followed_after(
                    resumed_ns,
                    self.command_max_age_ns,
                    Duration::from_millis(300),
                );
                let status = set.statuses.latest()?;
                row.expected = "no frame followed on a state from the freeze; digs on".into();
                row.pass = stale == 0
                    && followed > 50
                    && status.is_some_and(|s| s.state == SupervisorState::Enabled);
                row.note = format!(
                    "{followed} frames followed in 300 ms after the freeze, {stale} on old states"
                );
            }
            "freeze-supervisor" => {
                let set = self.start(fault, &self.config, Clock::Realtime, &[], false)?;
                set.digging()?;
                set.signal("supervisor", libc::SIGSTOP)?;
                std::thread::sleep(FREEZE);
                set.drain();
                let resumed = Instant::now();
                set.signal("supervisor", libc::SIGCONT)?;
                let seen = set.halt_and_stop(resumed, true);
                row.expected = "halt supervisor_overrun once it runs again".into();
                row.deadline_ms = Some(lease_ms);
                row.record(&seen);
                row.pass = seen.halted_with(HaltReason::SupervisorOverrun, "")
                    && seen.detected_within(self.lease);
                row.note = "times from when it resumed".into();
            }
            other => anyhow::bail!("unknown fault {other}"),
        }
        Ok(row)
    }

    /// Starts the set for `fault` on `config`.
    fn start(
        &self,
        fault: &str,
        config: &Path,
        clock: Clock,
        sim_extra: &[String],
        with_recorder: bool,
    ) -> anyhow::Result<FaultSet> {
        let prefix = format!("faults-{fault}-{}", std::process::id());
        let service_prefix = ServicePrefix::new(&prefix).map_err(|e| InputError(e.to_string()))?;
        let bus = Bus::with_prefix("exc-faults", service_prefix)?;
        crate::launch::reset_wake_board(&bus);
        let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS)?;
        let to_machine = bus.subscriber(&channels::CAN_TO_MACHINE)?;
        let truth = bus.subscriber(&channels::SIM_GROUND_TRUTH)?;
        let estimates = bus.subscriber(&channels::FORCE_ESTIMATE)?;
        let controller_status = bus.subscriber(&channels::CONTROLLER_STATUS)?;
        let config_text = config.display().to_string();
        let clock_text = clock.name().to_owned();
        let common = vec![
            "--config".to_owned(),
            config_text.clone(),
            "--clock".to_owned(),
            clock_text,
        ];
        let plan = self.plan_dir.path().join("taught-plan.json");
        let log_dir = tempfile::tempdir()?;
        let mut specs: Vec<(&str, &str, Vec<String>)> = Vec::new();
        if with_recorder {
            let out = log_dir.path().join("faults.mcap").display().to_string();
            specs.push(("recorder", "exc-recorder", vec!["--out".into(), out]));
        }
        specs.push(("supervisor", "exc-supervisor", common.clone()));
        specs.push((
            "planner",
            "exc-planner",
            vec![
                "--config".into(),
                config_text,
                "--taught-plan".into(),
                plan.display().to_string(),
            ],
        ));
        specs.push((
            "controller",
            "exc-controller",
            [&common[..], &["--taught-pattern".to_owned()]].concat(),
        ));
        specs.push(("sensor-driver", "exc-sensor-driver", common.clone()));
        specs.push(("sim", "exc-sim", [&common[..], sim_extra].concat()));
        let mut set = FaultSet {
            procs: Vec::new(),
            bus,
            statuses,
            to_machine,
            truth,
            estimates,
            controller_status,
            dbc: self.dbc.clone(),
            _log_dir: log_dir,
            step: std::cell::Cell::new(0),
        };
        let stderr_dir = self.logs.as_ref().map(|d| d.join(fault));
        if let Some(dir) = &stderr_dir {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create the log folder {}", dir.display()))?;
        }
        for (name, binary, args) in specs {
            let path = self.bin_dir.join(binary);
            let stderr = match &stderr_dir {
                Some(dir) => {
                    let file = dir.join(format!("{name}.log"));
                    Stdio::from(
                        std::fs::File::create(&file)
                            .with_context(|| format!("cannot create {}", file.display()))?,
                    )
                }
                None => Stdio::null(),
            };
            let child = exc_bus::without_inherited_fds(&mut Command::new(&path))
                .args(&args)
                .env(PREFIX_ENV, &prefix)
                .env(exc_bus::PROCESS_NAME_ENV, name)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(stderr)
                .spawn()
                .with_context(|| format!("cannot start {}", path.display()))?;
            set.procs.push((name.to_owned(), child));
        }
        Ok(set)
    }
}

#[derive(Debug, Clone, Copy)]
enum Clock {
    Lockstep,
    Realtime,
}

impl Clock {
    fn name(self) -> &'static str {
        match self {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        }
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// A copy of `config` in `dir` with `supervisor.toml`'s `from` replaced by `to`.
fn config_copy(config: &Path, dir: &Path, from: &str, to: &str) -> anyhow::Result<PathBuf> {
    let copy = dir.join("config");
    copy_dir(config, &copy)?;
    let path = copy.join("supervisor.toml");
    let text = std::fs::read_to_string(&path)?;
    anyhow::ensure!(text.contains(from), "{}: no {from:?}", path.display());
    std::fs::write(&path, text.replacen(from, to, 1))?;
    Ok(copy)
}

fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)? {
        let entry = entry?;
        let target = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_dir(&entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), target)?;
        }
    }
    Ok(())
}

/// What was seen after a fault.
#[derive(Debug, Default)]
struct Seen {
    halt: Option<SupervisorStatus>,
    detected: Option<Duration>,
    safe: Option<Duration>,
    safe_machine_s: Option<f64>,
    /// Frames followed between the fault and the first stop frame.
    followed_before_safe: u64,
}

impl Seen {
    fn halted_with(&self, reason: HaltReason, detail: &str) -> bool {
        self.halt.as_ref().is_some_and(|s| {
            s.halt_reason == reason && (detail.is_empty() || s.halt_detail.as_str() == detail)
        })
    }

    fn detected_within(&self, deadline: Duration) -> bool {
        self.detected.is_some_and(|d| d <= deadline)
    }

    fn safe_within(&self, deadline: Duration) -> bool {
        self.safe.is_some_and(|d| d <= deadline)
    }
}

impl Row {
    fn record(&mut self, seen: &Seen) {
        if let Some(s) = &seen.halt {
            self.halt_reason = Some(format!("{:?}", s.halt_reason));
            self.halt_detail = Some(s.halt_detail.as_str().to_owned());
        }
        self.detected_ms = seen.detected.map(ms);
        self.safe_ms = seen.safe.map(ms);
    }
}

/// Lockstep steps from the first estimate over the limit to the first stop frame at or
/// after it. The estimates and the frames are read one channel after the other, so a
/// step's stop frame can be read before the estimate that crossed at that step: every
/// stop stamp is kept until the crossing is known (matching them as they came once
/// counted such a stop a step late).
#[derive(Debug, Default)]
struct CrossingToStop {
    crossed_ns: Option<u64>,
    stops_ns: Vec<u64>,
}

impl CrossingToStop {
    fn estimate(&mut self, stamp_ns: u64, over_limit: bool) {
        if over_limit && self.crossed_ns.is_none() {
            self.crossed_ns = Some(stamp_ns);
        }
    }

    fn stop(&mut self, stamp_ns: u64) {
        // Only the first stop at or after the crossing matters: once it is in, later ones
        // need not be kept.
        if self.steps().is_none() {
            self.stops_ns.push(stamp_ns);
        }
    }

    /// Whole steps (1 ms) from the crossing to its stop, once both are seen.
    fn steps(&self) -> Option<u64> {
        let crossed = self.crossed_ns?;
        let stop = self.stops_ns.iter().copied().find(|&s| s >= crossed)?;
        Some((stop - crossed) / 1_000_000)
    }
}

/// A running set under its own prefix; killed and reaped when dropped.
struct FaultSet {
    procs: Vec<(String, Child)>,
    /// Keeps the subscribers' node alive; names the set's wake-up board.
    bus: Bus,
    statuses: Subscriber<SupervisorStatus>,
    to_machine: Subscriber<CanFrameBatch>,
    truth: Subscriber<exc_messages::SimGroundTruth>,
    estimates: Subscriber<exc_messages::ForceEstimate>,
    controller_status: Subscriber<exc_messages::ControllerStatus>,
    dbc: Dbc,
    _log_dir: tempfile::TempDir,
    step: std::cell::Cell<u64>,
}

impl Drop for FaultSet {
    fn drop(&mut self) {
        for (_, child) in self.procs.iter_mut().rev() {
            // SAFETY: a pid we spawned and have not reaped; SIGCONT first so a stopped
            // process can die.
            unsafe {
                libc::kill(child.id() as libc::pid_t, libc::SIGCONT);
                libc::kill(child.id() as libc::pid_t, libc::SIGKILL);
            }
            let _ = child.wait();
        }
        crate::launch::reset_wake_board(&self.bus);
    }
}

impl FaultSet {
    fn signal(&self, name: &str, signal: i32) -> anyhow::Result<()> {
        let (_, child) = self
            .procs
            .iter()
            .find(|(n, _)| n == name)
            .with_context(|| format!("no process {name} in the set"))?;
        // SAFETY: a pid we spawned and have not reaped.
        unsafe { libc::kill(child.id() as libc::pid_t, signal) };
        if signal == libc::SIGKILL {
            crate::launch::forget_pollers(&self.bus);
        }
        Ok(())
    }

    fn step(&self) -> u64 {
        while let Ok(Some(t)) = self.truth.receive() {
            self.step.set(t.step);
        }
        self.step.get()
    }

    /// Lets the machine run until step `steps`.
    fn dig(&self, steps: u64) -> anyhow::Result<u64> {
        let deadline = Instant::now() + PATIENCE;
        while self.step() < steps {
            anyhow::ensure!(
                Instant::now() < deadline,
                "the set did not run to step {steps} (at {})",
                self.step.get()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(self.step.get())
    }

    /// Waits until the controller reports the cut.
    fn digging(&self) -> anyhow::Result<()> {
        let deadline = Instant::now() + PATIENCE;
        loop {
            anyhow::ensure!(Instant::now() < deadline, "the set did not start digging");
            if let Some(s) = self.controller_status.latest()?
                && s.phase == exc_messages::CyclePhase::Digging
            {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn drain(&self) {
        while let Ok(Some(_)) = self.to_machine.receive() {}
    }

    fn is_stop(&self, batch: &CanFrameBatch) -> bool {
        batch.frames.as_slice().iter().any(|frame| {
            self.dbc
                .decode(frame)
                .ok()
                .and_then(|d| d.get(excavator::signal::ENABLE))
                .is_none_or(|enable| !excavator::is_enabled(enable))
        })
    }

    fn halted(&self) -> Option<SupervisorStatus> {
        self.statuses
            .latest()
            .ok()
            .flatten()
            .filter(|s| s.state == SupervisorState::Halted)
    }

    /// From `since` (wall clock): the halt and the first stop frame, within 10 s.
    fn halt_and_stop(&self, since: Instant, stop_expected: bool) -> Seen {
        self.watch(since, |seen| {
            seen.halt.is_some() && (!stop_expected || seen.safe.is_some())
        })
    }

    /// From `since` (wall clock): the first stop frame, within 10 s, where no halt can be
    /// said (a dead supervisor).
    fn stop_without_halt(&self, since: Instant) -> Seen {
        self.watch(since, |seen| seen.safe.is_some())
    }

    /// Halts and stop frames from `since` until `done` says so, at most 10 s.
    fn watch(&self, since: Instant, done: impl Fn(&Seen) -> bool) -> Seen {
        let mut seen = Seen::default();
        while since.elapsed() < Duration::from_secs(10) && !done(&seen) {
            while let Ok(Some(batch)) = self.to_machine.receive() {
                if seen.safe.is_some() {
                    continue;
                }
                if self.is_stop(&batch) {
                    seen.safe = Some(since.elapsed());
                } else {
                    seen.followed_before_safe += 1;
                }
            }
            if seen.halt.is_none()
                && let Some(s) = self.halted()
            {
                seen.halt = Some(s);
                seen.detected = Some(since.elapsed());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        seen
    }

    /// For a fault from machine time `fault_s`: the halt and the machine time to the
    /// first stop frame.
    fn machine_time_to_stop(&self, fault_s: f64) -> Seen {
        let mut seen = Seen::default();
        let deadline = Instant::now() + PATIENCE;
        while Instant::now() < deadline && (seen.halt.is_none() || seen.safe_machine_s.is_none()) {
            while let Ok(Some(batch)) = self.to_machine.receive() {
                let at_s = batch.header.stamp_ns as f64 * 1e-9;
                if seen.safe_machine_s.is_none() && at_s >= fault_s && self.is_stop(&batch) {
                    seen.safe_machine_s = Some(at_s - fault_s);
                }
            }
            if seen.halt.is_none() {
                seen.halt = self.halted();
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        seen
    }

    /// The halt on an estimate over `limit_n`, and the steps from the estimate crossing
    /// it to the first stop frame.
    fn force_to_stop(&self, limit_n: f64) -> (Seen, Option<u64>) {
        let mut seen = Seen::default();
        let mut watch = CrossingToStop::default();
        let deadline = Instant::now() + PATIENCE;
        while Instant::now() < deadline && (seen.halt.is_none() || watch.steps().is_none()) {
            while let Ok(Some(e)) = self.estimates.receive() {
                watch.estimate(e.header.stamp_ns, e.valid && e.force_norm_n > limit_n);
            }
            while let Ok(Some(batch)) = self.to_machine.receive() {
                if self.is_stop(&batch) {
                    watch.stop(batch.header.stamp_ns);
                }
            }
            if seen.halt.is_none() {
                seen.halt = self.halted();
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        (seen, watch.steps())
    }

    /// Frames that follow (not stops) within `window` from now.
    fn followed_frames(&self, window: Duration) -> u64 {
        let mut followed = 0;
        let start = Instant::now();
        while start.elapsed() < window {
            while let Ok(Some(batch)) = self.to_machine.receive() {
                followed += u64::from(!self.is_stop(&batch));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        followed
    }

    /// Frames followed within `window` after `resumed_ns`, and how many of them answer a
    /// state older than the command age limit at the resumption.
    fn followed_after(&self, resumed_ns: u64, max_age_ns: u64, window: Duration) -> (u64, u64) {
        let (mut followed, mut stale) = (0, 0);
        let start = Instant::now();
        while start.elapsed() < window {
            while let Ok(Some(batch)) = self.to_machine.receive() {
                if !self.is_stop(&batch) {
                    followed += 1;
                    // The frame carries the stamp of the state its command answers.
                    if batch.header.stamp_ns + max_age_ns < resumed_ns {
                        stale += 1;
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        (followed, stale)
    }
}

#[cfg(test)]
mod tests {
    use super::CrossingToStop;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_stop_read_before_the_estimate_of_its_step_is_still_that_step() {
        let mut w = CrossingToStop::default();
        // Stop frames of the start (before any lease) are not the answer.
        w.stop(2 * MS);
        w.estimate(3 * MS, false);
        assert_eq!(w.steps(), None);
        // Step 7's stop frame is read first, its crossing estimate after it.
        w.stop(7 * MS);
        w.stop(8 * MS);
        w.estimate(7 * MS, true);
        assert_eq!(w.steps(), Some(0));
        // A later crossing does not move the first.
        w.estimate(9 * MS, true);
        assert_eq!(w.steps(), Some(0));
    }

    #[test]
    fn a_stop_a_step_after_the_crossing_counts_one() {
        let mut w = CrossingToStop::default();
        w.estimate(5 * MS, true);
        assert_eq!(w.steps(), None);
        w.stop(6 * MS);
        assert_eq!(w.steps(), Some(1));
    }
}
