//! `exc bench sim`: wall time of one headless 6.5 s cycle (DESIGN §12 target ≤ 20 ms),
//! with the arm's dynamics and hydraulics alone (same path, no soil) as the baseline
//! measured in the same run, so the soil and terrain's share is visible.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;

use exc_plant::machine::{HydraulicArm, ServoParams};
use exc_plant::open_loop::{Replay, STEP_S, run_open_loop};
use exc_plant::simulator::SimConfig;
use exc_plant::trajectory::Trajectory;

/// The `sim` part of the bench JSON.
#[derive(Debug, Serialize)]
pub struct SimReport {
    /// Median wall time of one full cycle (flat-clay, open loop).
    pub cycle_ms_median: f64,
    /// 99th percentile of the same.
    pub cycle_ms_p99: f64,
    /// Median wall time of the arm alone along the same path (baseline).
    pub arm_only_ms_median: f64,
    /// Cycles measured.
    pub samples: usize,
    /// Machine time over wall time of the sim process in lockstep with a commander
    /// process (this one) replaying the same path over iceoryx2 (DESIGN §12: ≥ 10×).
    pub lockstep_speedup: f64,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// Runs cycles for about `seconds` (at least 5 of each).
pub fn run(seconds: f64) -> anyhow::Result<SimReport> {
    let config = Path::new("config");
    if !config.is_dir() {
        return Err(crate::InputError(
            "exc bench sim reads config/: run it from the repository root".into(),
        )
        .into());
    }
    let sim_config = SimConfig::load(config, "flat-clay", &[])?;
    let machine = sim_config.machine.clone();
    let trajectory = Trajectory::load(
        &config
            .join("trajectories")
            .join(&sim_config.scenario.trajectory.file),
    )?;
    let replay = Replay::new(&machine, &trajectory)?;

    let budget = Duration::from_secs_f64(seconds);
    let start = Instant::now();
    let (mut cycles, mut arm_only) = (Vec::new(), Vec::new());
    while (start.elapsed() < budget || cycles.len() < 5) && !exc_bus::shutdown::requested() {
        let t = Instant::now();
        run_open_loop(&sim_config, &trajectory, false, |_| {}).context("bench cycle")?;
        cycles.push(t.elapsed().as_secs_f64() * 1e3);

        let t = Instant::now();
        let mut arm = HydraulicArm::new(&machine, ServoParams::default(), replay.start())?;
        let zero = nalgebra::Vector3::zeros();
        for k in 0..replay.steps() {
            let (angle, rate) = replay.target(k);
            arm.step(&angle, &rate, &zero, STEP_S)?;
        }
        arm_only.push(t.elapsed().as_secs_f64() * 1e3);
    }
    cycles.sort_by(f64::total_cmp);
    arm_only.sort_by(f64::total_cmp);
    let lockstep_speedup = lockstep_speedup(&sim_config, &replay)?;
    Ok(SimReport {
        lockstep_speedup,
        cycle_ms_median: percentile(&cycles, 0.5),
        cycle_ms_p99: percentile(&cycles, 0.99),
        arm_only_ms_median: percentile(&arm_only, 0.5),
        samples: cycles.len(),
    })
}

/// Runs `exc-sim --clock lockstep` and answers every sensor batch with the next command of
/// `replay`, waiting on the bus's wake-ups (no busy polling); returns 6.5 s / wall time.
fn lockstep_speedup(config: &SimConfig, replay: &Replay) -> anyhow::Result<f64> {
    use exc_bus::{Bus, Flow, LockstepClock, ProcessLoop, ServicePrefix};
    use exc_messages::{CanFrameBatch, channels};

    let exe = std::env::current_exe()?;
    let sim_binary = exe.with_file_name("exc-sim");
    if !sim_binary.exists() {
        return Err(crate::InputError(format!(
            "{} not found: build the workspace (cargo build --release)",
            sim_binary.display()
        ))
        .into());
    }
    let prefix = format!("bench-sim-{}", std::process::id());
    let bus = Bus::with_prefix("bench-commander", ServicePrefix::new(&prefix)?)?;
    let frames = bus.subscriber(&channels::CAN_FROM_MACHINE)?;
    let mut commands = bus.publisher(&channels::CAN_TO_MACHINE)?;
    let mut child = exc_bus::without_inherited_fds(&mut std::process::Command::new(&sim_binary))
        .args([
            "--clock",
            "lockstep",
            "--scenario",
            "flat-clay",
            "--config",
            "config",
        ])
        .env(exc_messages::channels::PREFIX_ENV, &prefix)
        .env_remove(exc_bus::PROCESS_NAME_ENV)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .with_context(|| format!("cannot start {}", sim_binary.display()))?;
    let clock = LockstepClock::new();
    let process = ProcessLoop::new(&bus, &clock)?;
    let on_frames = process.on_data(&frames)?;
    let steps = replay.steps();
    let mut k = 0usize;
    let mut started: Option<Instant> = None;
    let mut failure = None;
    let give_up = Instant::now() + Duration::from_secs(120);
    process.run(|wake| {
        if Instant::now() > give_up {
            failure = Some(anyhow::anyhow!("lockstep sim did not finish within 120 s"));
            return Flow::Stop;
        }
        if !wake.is(&on_frames) {
            return Flow::Continue;
        }
        let result = (|| -> anyhow::Result<bool> {
            while let Some(batch) = frames.receive()? {
                if batch.header.stamp_ns < (k as u64) * 1_000_000 {
                    continue; // a re-offer of an answered step
                }
                started.get_or_insert_with(Instant::now);
                if k == steps {
                    return Ok(true);
                }
                let (angle, _) = replay.target(k);
                let mut command = CanFrameBatch::default();
                command
                    .frames
                    .push(exc_plant::open_loop::command_frame(&config.dbc, &angle, k)?)
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
                commands.publish(command, batch.header.stamp_ns)?;
                k += 1;
            }
            Ok(false)
        })();
        match result {
            Ok(true) => Flow::Stop,
            Ok(false) => Flow::Continue,
            Err(error) => {
                failure = Some(error);
                Flow::Stop
            }
        }
    })?;
    let wall_s = started.map_or(0.0, |t| t.elapsed().as_secs_f64());
    // SAFETY: the pid of our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let _ = child.wait();
    if let Some(error) = failure {
        return Err(error);
    }
    Ok(steps as f64 * STEP_S / wall_s.max(1e-9))
}

/// A short human summary.
pub fn print(report: &SimReport) {
    println!(
        "headless 6.5 s cycle (flat-clay, open loop): median {:.2} ms, p99 {:.2} ms over {} cycles; \
         arm alone (baseline) {:.2} ms; lockstep sim process {:.1}x real time",
        report.cycle_ms_median,
        report.cycle_ms_p99,
        report.samples,
        report.arm_only_ms_median,
        report.lockstep_speedup
    );
}
