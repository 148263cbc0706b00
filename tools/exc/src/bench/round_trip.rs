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

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use serde::Serialize;

use exc_bus::{Bus, Flow, ProcessLoop, RealtimeClock, ServicePrefix, monotonic_ns, shutdown};

use super::ipc::{LatencyReport, latency_report, pace};
use exc_headless::CycleSetup;
use exc_messages::{Header, MachineState, Validity, channels};

const PERIOD_NS: u64 = 1_000_000;
/// The receiver gives up after this long without a command.
const IDLE: Duration = Duration::from_secs(2);

/// The `loop` part of the bench JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopReport {
    /// State published → command received.
    pub state_to_command: LatencyReport,
    /// Commands later than one period, plus states never answered.
    pub deadline_misses: u64,
    /// States sent.
    pub samples: u64,
}

struct Controller(Child);

impl Drop for Controller {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `seconds` of 1 kHz states through a controller process.
pub fn run(seconds: f64) -> anyhow::Result<LoopReport> {
    shutdown::install()?;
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
    let _controller = Controller(
        Command::new(&controller_exe)
            .args(["--config", "config"])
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
    let receiver_prefix = prefix.clone();
    let receiver = std::thread::spawn(move || -> anyhow::Result<Vec<u64>> {
        let bus = Bus::with_prefix("bench-loop-rx", receiver_prefix)?;
        let commands = bus.subscriber(&channels::JOINT_COMMAND)?;
        let clock = RealtimeClock;
        let process = ProcessLoop::new(&bus, &clock)?;
        let data = process.on_data_within(&commands, IDLE)?;
        let mut latencies = Vec::with_capacity(count as usize);
        let mut failure = None;
        let started = Instant::now();
        process.run(|wake| {
            if wake.is(&data) {
                loop {
                    match commands.receive() {
                        Ok(Some(c)) => {
                            let now = monotonic_ns();
                            latencies.push(now.saturating_sub(c.header.stamp_ns));
                        }
                        Ok(None) => break,
                        Err(e) => {
                            failure = Some(e);
                            return Flow::Stop;
                        }
                    }
                }
            } else if wake.missed_deadline(&data) && started.elapsed() > IDLE {
                return Flow::Stop;
            }
            if latencies.len() as u64 >= count {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })?;
        if let Some(e) = failure {
            return Err(e.into());
        }
        Ok(latencies)
    });
    // Give the receiver time to connect before the first state.
    std::thread::sleep(Duration::from_millis(200));
    pace(count, |_| {
        let now = monotonic_ns();
        Ok(states.publish(state(now), now).map(drop)?)
    })?;
    let mut latencies = receiver
        .join()
        .map_err(|_| anyhow::anyhow!("the receiver thread panicked"))??;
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
    Ok(LoopReport {
        state_to_command: latency,
        deadline_misses: late + lost,
        samples: count,
    })
}

/// The human-readable line.
pub fn print(r: &LoopReport) {
    let l = &r.state_to_command;
    println!(
        "state → command across processes at 1 kHz: p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, \
         max {:.0} µs over {} states; {} lost, {} deadline misses (> 1 ms)",
        l.p50_us, l.p99_us, l.p999_us, l.max_us, r.samples, l.lost, r.deadline_misses
    );
}
