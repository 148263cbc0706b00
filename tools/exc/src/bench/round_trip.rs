//! `exc bench loop`: machine state published → joint command received, across processes
//! at 1 kHz real time, event-driven (DESIGN §12, §14): this process plays the sensor
//! driver, an `exc-controller` child process does the real 1 kHz work (observer,
//! modulator, DMP, IK on every state).
//!
//! How: the controller is started under a fresh service prefix and given the flat-clay
//! plan; once it follows it, `seconds × 1000` machine states are published on absolute
//! 1 ms deadlines, each stamped with CLOCK_MONOTONIC at sending. The controller stamps
//! its command with the state's stamp, so a second thread, sleeping in a WaitSet on the
//! command channel, measures receipt − stamp: two bus hops and one controller step. A
//! command later than one period (1 ms) is a deadline miss, as is a state never answered.
//!
//! Twice in one run: event-driven (the baseline: every hop wakes a sleeping thread), then
//! with the bounded predictive wait (DESIGN §2) on both sides — the controller on its
//! states, the receiver (the driver's part) on the commands. Each mode's CPU is measured
//! beside its latency: the controller process's (from /proc) and the receiving thread's
//! (its CPU clock), as percent of one core over the measured seconds.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use serde::Serialize;

use exc_bus::{
    Bus, Flow, PredictiveWait, ProcessLoop, RealtimeClock, ServicePrefix, monotonic_ns, shutdown,
};

use super::ipc::{LatencyReport, latency_report};
use exc_headless::CycleSetup;
use exc_messages::{Header, MachineState, Validity, channels};

const PERIOD_NS: u64 = 1_000_000;
/// The receiver gives up after this long without a command.
const IDLE: Duration = Duration::from_secs(2);

/// The predictive wait the bench measures unless told another (`--predictive-wait`):
/// wake 60 µs before the sample, poll at most 250 µs. Chosen on this machine: see the
/// README's table.
pub const DEFAULT_PREDICTIVE_WAIT: &str = "60/250";

/// The `loop` part of the bench JSON: event-driven at the top level (DESIGN §14), the
/// predictive wait in `predictive`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopReport {
    /// State published → command received.
    pub state_to_command: LatencyReport,
    /// Commands later than one period, plus states never answered.
    pub deadline_misses: u64,
    /// States sent.
    pub samples: u64,
    /// The controller process's CPU, percent of one core.
    pub cpu_percent: f64,
    /// The receiving thread's CPU, percent of one core.
    pub receiver_cpu_percent: f64,
    /// The same with the predictive wait on both sides.
    pub predictive: Option<PredictiveReport>,
}

/// One mode's figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PredictiveReport {
    /// `LEAD_US/WINDOW_US`.
    pub setting_us: (u64, u64),
    /// State published → command received.
    pub state_to_command: LatencyReport,
    /// Commands later than one period, plus states never answered.
    pub deadline_misses: u64,
    /// The controller process's CPU, percent of one core.
    pub cpu_percent: f64,
    /// The receiving thread's CPU, percent of one core.
    pub receiver_cpu_percent: f64,
    /// Commands the receiver caught by polling, and windows that closed without one.
    pub receiver_caught: u64,
    /// See `receiver_caught`.
    pub receiver_missed: u64,
}

/// One measured mode.
struct Measured {
    report: LatencyReport,
    deadline_misses: u64,
    cpu_percent: f64,
    receiver_cpu_percent: f64,
    polled: exc_bus::PredictionStats,
}

struct Controller(Child);

impl Drop for Controller {
    /// SIGTERM (the controller logs its counters as it stops), SIGKILL after a second.
    fn drop(&mut self) {
        // SAFETY: plain syscall on our own child's pid.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let by = Instant::now() + Duration::from_secs(1);
        while Instant::now() < by {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `seconds` of 1 kHz states through a controller process, event-driven and then
/// with the predictive wait `wait`.
pub fn run(seconds: f64, wait: PredictiveWait) -> anyhow::Result<LoopReport> {
    shutdown::install()?;
    let event = measure(seconds, None)?;
    let predicted = measure(seconds, Some(wait))?;
    Ok(LoopReport {
        state_to_command: event.report,
        deadline_misses: event.deadline_misses,
        samples: (seconds * 1000.0).round().max(1.0) as u64,
        cpu_percent: event.cpu_percent,
        receiver_cpu_percent: event.receiver_cpu_percent,
        predictive: Some(PredictiveReport {
            setting_us: (wait.lead.as_micros() as u64, wait.window.as_micros() as u64),
            state_to_command: predicted.report,
            deadline_misses: predicted.deadline_misses,
            cpu_percent: predicted.cpu_percent,
            receiver_cpu_percent: predicted.receiver_cpu_percent,
            receiver_caught: predicted.polled.caught,
            receiver_missed: predicted.polled.missed,
        }),
    })
}

/// CPU time (user + system) of process `pid` so far (s), from /proc/PID/stat.
fn process_cpu_s(pid: u32) -> anyhow::Result<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .with_context(|| format!("cannot read /proc/{pid}/stat"))?;
    // Fields after the command (which may hold spaces) closed by ')': utime is the 14th
    // field of the line, stime the 15th.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<u64>().ok());
    let (Some(utime), Some(stime)) = (ticks(11), ticks(12)) else {
        bail!("/proc/{pid}/stat has no CPU times");
    };
    // SAFETY: plain sysconf query.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    Ok((utime + stime) as f64 / hz)
}

/// CPU time of the calling thread so far (s).
fn thread_cpu_s() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid, writable timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// One mode: a fresh controller process (with `--predictive-wait` when `predictive`).
fn measure(seconds: f64, predictive: Option<PredictiveWait>) -> anyhow::Result<Measured> {
    let config = Path::new("config");
    if !config.is_dir() {
        return Err(crate::InputError(
            "exc bench loop reads config/: run it from the repository root".into(),
        )
        .into());
    }
    let setup = CycleSetup::load(config, "flat-clay", &[])?;
    let plan = setup.nominal_plan()?;
    let prefix_text = format!("bench-loop-{}-{}", std::process::id(), monotonic_ns());
    let prefix = ServicePrefix::new(&prefix_text)?;
    let exe = std::env::current_exe().context("cannot find the exc binary")?;
    let controller_exe = exe.with_file_name("exc-controller");
    if !controller_exe.is_file() {
        bail!(
            "{} not found: build the workspace (cargo build --release)",
            controller_exe.display()
        );
    }
    let bus = Bus::with_prefix("bench-loop", prefix.clone())?;
    let mut states = bus.publisher(&channels::MACHINE_STATE)?;
    let mut plans = bus.publisher(&channels::NOMINAL_PLAN)?;
    let warm = bus.subscriber(&channels::JOINT_COMMAND)?;
    let mut command = Command::new(&controller_exe);
    command.args(["--config", "config"]);
    if let Some(wait) = predictive {
        command.args(["--predictive-wait", &wait.to_string()]);
    }
    let controller = Controller(
        exc_bus::without_inherited_fds(&mut command)
            .env(channels::PREFIX_ENV, &prefix_text)
            .stdout(Stdio::null())
            .spawn()
            .with_context(|| format!("cannot start {}", controller_exe.display()))?,
    );
    let start = setup.sim.start;
    let state = |stamp_ns: u64| MachineState {
        header: Header {
            stamp_ns,
            ..Default::default()
        },
        joint_angle_rad: start.into(),
        head_pressure_pa: [10e6, 8e6, 5e6],
        rod_pressure_pa: [0.5e6; 3],
        valid: Validity::ALL,
        ..Default::default()
    };
    // Warm up: until the controller follows the plan.
    let ready_by = Instant::now() + Duration::from_secs(20);
    loop {
        if Instant::now() > ready_by {
            bail!("the controller did not answer within 20 s");
        }
        plans.publish(plan, monotonic_ns())?;
        let now = monotonic_ns();
        states.publish(state(now), now)?;
        std::thread::sleep(Duration::from_millis(10));
        if warm.latest()?.is_some_and(|c| !c.hold) {
            break;
        }
    }
    drop(warm);

    let count = (seconds * 1000.0).round().max(1.0) as u64;
    // One thread sends and receives, as the sensor driver does: a 1 ms kernel timer
    // publishes the next state, the commands wake it (or are polled for).
    let commands = bus.subscriber(&channels::JOINT_COMMAND)?;
    let clock = RealtimeClock;
    let process = ProcessLoop::new(&bus, &clock)?.with_period(Duration::from_nanos(PERIOD_NS))?;
    let data = process.on_data(&commands)?;
    process.predict(&data, predictive)?;
    let mut latencies = Vec::with_capacity(count as usize);
    let (mut sent, mut last_sent) = (0u64, Instant::now());
    let cpu_start = (process_cpu_s(controller.0.id())?, thread_cpu_s());
    let wall_start = Instant::now();
    process.try_run(|wake| -> anyhow::Result<Flow> {
        if wake.is(&data) {
            while let Some(c) = commands.receive()? {
                latencies.push(monotonic_ns().saturating_sub(c.header.stamp_ns));
            }
        }
        if wake.is_tick() && sent < count {
            let now = monotonic_ns();
            states.publish(state(now), now)?;
            (sent, last_sent) = (sent + 1, Instant::now());
        }
        let done = latencies.len() as u64 >= count;
        let waited_out = sent == count && last_sent.elapsed() > IDLE;
        Ok(if done || waited_out {
            Flow::Stop
        } else {
            Flow::Continue
        })
    })?;
    if shutdown::requested() {
        bail!("interrupted after {sent} of {count} states");
    }
    let wall_s = wall_start.elapsed().as_secs_f64();
    let controller_cpu_s = process_cpu_s(controller.0.id())? - cpu_start.0;
    let receiver_cpu_s = thread_cpu_s() - cpu_start.1;
    let polled = process.prediction_stats();
    let received = latencies.len() as u64;
    let late = latencies.iter().filter(|&&ns| ns > PERIOD_NS).count() as u64;
    let latency = latency_report(&mut latencies, count).unwrap_or(LatencyReport {
        p50_us: 0.0,
        p99_us: 0.0,
        p999_us: 0.0,
        max_us: 0.0,
        samples: 0,
        lost: count,
    });
    let lost = count.saturating_sub(received);
    Ok(Measured {
        report: latency,
        deadline_misses: late + lost,
        cpu_percent: 100.0 * controller_cpu_s / wall_s,
        receiver_cpu_percent: 100.0 * receiver_cpu_s / wall_s,
        polled,
    })
}

/// The human-readable line.
pub fn print(r: &LoopReport) {
    println!(
        "state → command across processes at 1 kHz, {} states per mode",
        r.samples
    );
    println!(
        "{:<22}{:>8}{:>8}{:>10}{:>8}{:>6}{:>7}{:>11}{:>10}",
        "wait",
        "p50 µs",
        "p99 µs",
        "p99.9 µs",
        "max µs",
        "lost",
        "> 1 ms",
        "ctrl CPU %",
        "rx CPU %"
    );
    let row = |name: &str, l: &LatencyReport, misses: u64, cpu: f64, rx: f64| {
        println!(
            "{name:<22}{:>8.1}{:>8.1}{:>10.1}{:>8.0}{:>6}{:>7}{cpu:>11.1}{rx:>10.1}",
            l.p50_us, l.p99_us, l.p999_us, l.max_us, l.lost, misses
        );
    };
    let event = &r.state_to_command;
    row(
        "event-driven",
        event,
        r.deadline_misses,
        r.cpu_percent,
        r.receiver_cpu_percent,
    );
    if let Some(p) = &r.predictive {
        let name = format!("predictive {}/{} µs", p.setting_us.0, p.setting_us.1);
        row(
            &name,
            &p.state_to_command,
            p.deadline_misses,
            p.cpu_percent,
            p.receiver_cpu_percent,
        );
        println!(
            "  the receiver caught {} commands by polling; {} windows closed without one",
            p.receiver_caught, p.receiver_missed
        );
    }
}
