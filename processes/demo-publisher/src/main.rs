//! A test publisher for the foundation: publishes synthetic (not simulated) machine
//! state, force estimate and ground truth at 1 kHz on the contract's channels, so the
//! launcher, the recorder and `exc topics` can be exercised before the plant exists.
//! The values are smooth sinusoids; nothing here models an excavator.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;

use exc_bus::{Bus, Clock, Flow, ProcessLoop, RealtimeClock};
use exc_messages::{ForceEstimate, MachineState, SimGroundTruth, TipWrench, Validity, channels};

#[derive(Parser)]
/// Synthetic 1 kHz test publisher
#[command(name = "exc-demo-publisher")]
struct Args {
    /// Messages per second on each channel (1-5000).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=5000))]
    rate_hz: u64,
    /// Stop after this many messages per channel (default: run until stopped).
    #[arg(long)]
    count: Option<u64>,
}

fn main() -> ExitCode {
    exc_bus::logging::run_main(|| publish(&Args::parse()))
}

fn publish(args: &Args) -> anyhow::Result<()> {
    let bus = Bus::open("demo-publisher")?;
    let clock = RealtimeClock;
    let mut state_out = bus.publisher(&channels::MACHINE_STATE)?;
    let mut force_out = bus.publisher(&channels::FORCE_ESTIMATE)?;
    let mut truth_out = bus.publisher(&channels::SIM_GROUND_TRUTH)?;
    let process = ProcessLoop::new(&bus, &clock)?
        .with_period(Duration::from_nanos(1_000_000_000 / args.rate_hz))?;
    let mut sent = 0u64;
    let stats = process.try_run(|wake| -> anyhow::Result<Flow> {
        if wake.is_tick() {
            let stamp_ns = clock.now_ns();
            let (state, force, truth) = sample(stamp_ns);
            state_out.publish(state, stamp_ns)?;
            force_out.publish(force, stamp_ns)?;
            truth_out.publish(truth, stamp_ns)?;
            sent += 1;
        }
        let done = args.count.is_some_and(|count| sent >= count);
        Ok(if done { Flow::Stop } else { Flow::Continue })
    })?;
    tracing::info!(sent, overruns = stats.overruns, "demo publisher stopped");
    Ok(())
}

/// Smooth synthetic signals at time `stamp_ns`.
fn sample(stamp_ns: u64) -> (MachineState, ForceEstimate, SimGroundTruth) {
    let t = stamp_ns as f64 * 1e-9;
    let phase = 2.0 * std::f64::consts::PI * t / 6.5;
    let angles = [
        0.4 + 0.2 * phase.sin(),
        -1.6 + 0.3 * phase.cos(),
        -0.8 + 0.5 * phase.sin(),
    ];
    let rates = [0.2 * phase.cos(), -0.3 * phase.sin(), 0.5 * phase.cos()]
        .map(|r| r * 2.0 * std::f64::consts::PI / 6.5);
    let state = MachineState {
        joint_angle_rad: angles,
        joint_rate_rad_s: rates,
        head_pressure_pa: [12e6, 8e6, 6e6],
        rod_pressure_pa: [3e6, 4e6, 2e6],
        valid: Validity::ALL,
        ..Default::default()
    };
    let wrench = TipWrench {
        force_x_n: -40e3 * phase.sin().max(0.0),
        force_z_n: 20e3 * phase.sin().max(0.0),
        moment_nm: 0.0,
    };
    let force = ForceEstimate {
        valid: true,
        tip: wrench,
        force_norm_n: wrench.force_norm_n(),
        ..Default::default()
    };
    let truth = SimGroundTruth {
        joint_angle_rad: angles,
        joint_rate_rad_s: rates,
        contact: wrench,
        external: wrench,
        ..Default::default()
    };
    (state, force, truth)
}
