//! The planner process (DESIGN §1): serves the nominal plan — three tip DMPs, the slopes
//! the modulator bends against — of each cycle. For now the plan is the scenario's taught
//! path imitated as DMPs (the learning issue swaps the source, not the process).
//!
//! * Cycle 0 is the taught plan as it is. When the controller reports a cycle `Done`,
//!   the next cycle's plan is the taught one moved by how much the ground under its
//!   footprint has gone down (or up) since the first LiDAR scan: the median height of
//!   the scan points there (`exc_control::plan::surface_z_m`). Without a usable scan, or
//!   deeper than `--max-lowering-m`, the next plan is marked invalid with the reason, and
//!   the controller does not start it.
//! * The current plan is re-offered every 100 ms, so a controller that starts or
//!   restarts late still gets it; the controller starts a cycle only on a new cycle
//!   number.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{Bus, Flow, ProcessLoop, RealtimeClock, Replay, monotonic_ns};
use exc_control::plan::{shifted_up, surface_z_m};
use exc_headless::CycleSetup;
use exc_messages::{CyclePhase, Name, NominalPlan, channels};

/// How often the current plan is offered again.
const REOFFER: Duration = Duration::from_millis(100);

#[derive(Parser)]
#[command(name = "exc-planner", about = "Serves the nominal plan of each cycle")]
struct Args {
    /// The configuration directory.
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// Scenario whose taught path (and depth offset) makes the plan.
    #[arg(long, default_value = "flat-clay")]
    scenario: String,
    /// Override a scenario key (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Deepest the taught plan is lowered (m): below, the next plan is invalid and the
    /// machine stays over the truck. Estimate: the machine digs ≈ 7.4 m below ground
    /// (config/excavator.toml), less a cut, the bucket and a margin.
    #[arg(long, default_value_t = 5.0)]
    max_lowering_m: f64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    exc_bus::logging::run_main(|| plan(&args))
}

/// The plan of `cycle`: the taught one moved by the ground's change under its footprint
/// since the first scan, or an invalid plan saying why there is none.
fn next_plan(
    taught: &NominalPlan,
    cycle: u64,
    (first, now): (Option<f64>, Option<f64>),
    max_lowering_m: f64,
) -> NominalPlan {
    match (first, now) {
        (Some(first), Some(now)) if first - now > max_lowering_m => NominalPlan {
            cycle,
            valid: false,
            invalid_reason: Name::new(&format!(
                "{:.2} m down, limit {max_lowering_m:.2} m",
                first - now
            )),
            ..*taught
        },
        (Some(first), Some(now)) => NominalPlan {
            cycle,
            ..shifted_up(taught, now - first)
        },
        _ => NominalPlan {
            cycle,
            valid: false,
            invalid_reason: Name::new("no LiDAR scan of the ground under the plan"),
            ..*taught
        },
    }
}

fn plan(args: &Args) -> anyhow::Result<()> {
    if !(args.max_lowering_m.is_finite() && args.max_lowering_m >= 0.0) {
        anyhow::bail!(
            "--max-lowering-m {}: must be finite and ≥ 0",
            args.max_lowering_m
        );
    }
    let setup = CycleSetup::load(&args.config, &args.scenario, &args.sets)
        .context("cannot build the planner")?;
    let taught = setup.nominal_plan()?;
    let footprint = (taught.dims[0].start, taught.dims[0].goal);
    let bus = Bus::open("planner")?;
    let mut plans = bus.publisher(&channels::NOMINAL_PLAN)?;
    let statuses = bus.subscriber(&channels::CONTROLLER_STATUS)?;
    let clouds = bus.cloud_subscriber(Replay::None)?;
    let clock = RealtimeClock;
    let process = ProcessLoop::new(&bus, &clock)?;
    let reoffer = process.every(REOFFER)?;
    let on_status = process.on_data(&statuses)?;
    let on_cloud = process.on_cloud(&clouds)?;
    let mut current = taught;
    plans.publish(current, monotonic_ns())?;
    tracing::info!(scenario = %args.scenario, cycle = current.cycle, "plan served");
    // The ground under the footprint: at the first scan, and at the latest.
    let (mut first_z, mut latest_z) = (None::<f64>, None::<f64>);
    let mut failure = None;
    process.run(|wake| {
        let result = (|| -> anyhow::Result<()> {
            // Scans first: the one taken before a `Done` status is in by then.
            if wake.is(&on_cloud) {
                while clouds.receive_with(|_, points| {
                    let xz = points.iter().map(|p| (f64::from(p.x_m), f64::from(p.z_m)));
                    if let Some(z) = surface_z_m(xz, footprint.0, footprint.1) {
                        first_z.get_or_insert(z);
                        latest_z = Some(z);
                    }
                })? {}
            }
            if wake.is(&on_status) {
                while let Some(s) = statuses.receive()? {
                    if s.phase == CyclePhase::Done && s.cycle == current.cycle {
                        current = next_plan(
                            &taught,
                            current.cycle + 1,
                            (first_z, latest_z),
                            args.max_lowering_m,
                        );
                        plans.publish(current, monotonic_ns())?;
                        match (first_z, latest_z) {
                            _ if !current.valid => tracing::warn!(
                                cycle = current.cycle,
                                reason = current.invalid_reason.as_str(),
                                "no plan"
                            ),
                            (Some(a), Some(b)) => tracing::info!(
                                cycle = current.cycle,
                                moved_m = format!("{:+.3}", b - a),
                                "plan served"
                            ),
                            _ => tracing::warn!(
                                cycle = current.cycle,
                                "no usable LiDAR scan: the plan is invalid"
                            ),
                        }
                    }
                }
            }
            if wake.is(&reoffer) {
                plans.publish(current, monotonic_ns())?;
            }
            Ok(())
        })();
        Flow::stop_on_error(result, &mut failure)
    })?;
    match failure {
        Some(error) => Err(error),
        None => Ok(()),
    }
}
