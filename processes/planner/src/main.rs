//! The planner process (DESIGN §1): the bus around `exc_planning::PlannerLoop` — each
//! cycle's plan, learned (`--model`) or taught (`--taught-plan`), re-offered every 100 ms
//! for a controller that starts late. It links neither the simulator nor offline learning.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{Bus, Flow, ProcessLoop, RealtimeClock, Replay, monotonic_ns};
use exc_messages::channels;
use exc_planning::{FeatureBias, PlanSource, PlannerLoop};

/// Serves the nominal plan of each cycle
#[derive(Parser)]
#[command(name = "exc-planner")]
struct Args {
    /// The configuration directory (dmp.toml).
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// Deepest a plan goes below the first ground seen (m; estimate: the machine digs ≈ 7.4
    /// m below ground, less a cut, the bucket and a margin); deeper plans are invalid.
    #[arg(long, default_value_t = 5.0)]
    max_lowering_m: f64,
    /// The learned planner's model card (weights next to it, `exc train`).
    #[arg(long, default_value = "config/planner/model.toml")]
    model: PathBuf,
    /// Serve this taught plan (a NominalPlan as JSON, `exc run --planner taught` writes
    /// the scenario's) instead of the learned plan.
    #[arg(long)]
    taught_plan: Option<PathBuf>,
    /// Experiments: added to the fitted ground's height the model is told (m).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    bias_ground_m: f64,
    /// Experiments: added to the slope the model is told (degrees).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    bias_slope_deg: f64,
}

fn main() -> ExitCode {
    exc_bus::logging::run_main(|| plan(&Args::parse()))
}

fn source(args: &Args) -> anyhow::Result<PlanSource> {
    if let Some(path) = &args.taught_plan {
        return Ok(PlanSource::taught(path, args.max_lowering_m)?);
    }
    let bias = FeatureBias {
        ground_m: args.bias_ground_m,
        slope_rad: args.bias_slope_deg.to_radians(),
    };
    Ok(PlanSource::learned(
        &args.config,
        &args.model,
        bias,
        args.max_lowering_m,
    )?)
}

fn plan(args: &Args) -> anyhow::Result<()> {
    let mut planner = PlannerLoop::new(source(args).context("cannot build the planner")?);
    let bus = Bus::open("planner")?;
    let mut plans = bus.publisher(&channels::NOMINAL_PLAN)?;
    let statuses = bus.subscriber(&channels::CONTROLLER_STATUS)?;
    let features = bus.subscriber(&channels::TERRAIN_FEATURES)?;
    let clouds = bus.cloud_subscriber(Replay::None)?;
    let process = ProcessLoop::new(&bus, &RealtimeClock)?;
    let reoffer = process.every(Duration::from_millis(100))?;
    let (on_status, on_features) = (process.on_data(&statuses)?, process.on_data(&features)?);
    let on_cloud = process.on_cloud(&clouds)?;
    plans.publish(*planner.current(), monotonic_ns())?;
    process.try_run(|wake| -> anyhow::Result<Flow> {
        // Scans and features first: the ones taken before a `Done` are in by then.
        while wake.is(&on_cloud) && clouds.receive_with(|_, points| planner.on_cloud(points))? {}
        while wake.is(&on_features)
            && let Some(f) = features.receive()?
        {
            plans.publish_some(planner.on_features(&f), monotonic_ns())?;
        }
        while wake.is(&on_status)
            && let Some(s) = statuses.receive()?
        {
            plans.publish_some(planner.on_status(&s), monotonic_ns())?;
        }
        if wake.is(&reoffer) {
            plans.publish(*planner.current(), monotonic_ns())?;
        }
        Ok(Flow::Continue)
    })?;
    Ok(())
}
