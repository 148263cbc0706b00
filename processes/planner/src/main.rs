//! The planner process (DESIGN §1): serves the nominal plan — three tip DMPs, the slopes
//! the modulator bends against — of each cycle.
//!
//! * Learned (the default): the model of `--model` (an MLP trained by `exc train` on
//!   operator cycles, exc-policy) turns the latest valid LiDAR terrain features into the
//!   cycle's DMP, placed on the ground the features describe. Without valid features there
//!   is no plan: an invalid plan says why, the controller holds, and when valid features
//!   arrive the plan follows (under a new cycle number: the controller refuses a cycle
//!   once).
//! * `--taught`: the scenario's taught path as DMPs. Cycle 0 is the path as it is; each
//!   next one is moved by how much the ground under its footprint has gone down since the
//!   first LiDAR scan (`exc_control::plan::surface_z_m`).
//!
//! Either way the next cycle's plan is made when the controller reports a cycle `Done`;
//! a plan whose start is more than `--max-lowering-m` below the first ground seen is
//! invalid. The current plan is re-offered every 100 ms, so a controller that starts or
//! restarts late still gets it; the controller starts a cycle only on a new cycle number.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{Bus, Flow, ProcessLoop, RealtimeClock, Replay, monotonic_ns};
use exc_control::plan::{shifted_up, surface_z_m};
use exc_headless::CycleSetup;
use exc_learn::planner::{FeatureBias, LearnedPlanner};
use exc_messages::{CyclePhase, Name, NominalPlan, channels};
use exc_policy::Policy;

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
    /// The learned planner's model card (weights next to it, `exc train`).
    #[arg(long, default_value = "config/planner/model.toml")]
    model: PathBuf,
    /// Serve the scenario's taught path instead of the learned plan.
    #[arg(long)]
    taught: bool,
}

/// The learned planner: the model, the DMP settings and what the LiDAR has shown.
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
    let mut learned = if args.taught {
        None
    } else {
        let policy = Policy::load(&args.model)
            .with_context(|| format!("cannot load the planner's model {}", args.model.display()))?;
        policy
            .check_dmp(setup.dmp.tau_s, setup.dmp.basis, setup.dmp.gains.alpha_s)
            .with_context(|| format!("{} does not fit config/dmp.toml", args.model.display()))?;
        tracing::info!(model = %args.model.display(), trained_on = %policy.card.trained_on, "learned planner");
        let bias = &setup.sim.scenario.planner.features_bias;
        Some(LearnedPlanner::new(
            policy,
            setup.dmp,
            FeatureBias {
                ground_m: bias.max_depth_m,
                slope_rad: bias.slope_deg.to_radians(),
            },
            args.max_lowering_m,
        ))
    };
    let footprint = (taught.dims[0].start, taught.dims[0].goal);
    let bus = Bus::open("planner")?;
    let mut plans = bus.publisher(&channels::NOMINAL_PLAN)?;
    let statuses = bus.subscriber(&channels::CONTROLLER_STATUS)?;
    let features = bus.subscriber(&channels::TERRAIN_FEATURES)?;
    let clouds = bus.cloud_subscriber(Replay::None)?;
    let clock = RealtimeClock;
    let process = ProcessLoop::new(&bus, &clock)?;
    let reoffer = process.every(REOFFER)?;
    let on_status = process.on_data(&statuses)?;
    let on_features = process.on_data(&features)?;
    let on_cloud = process.on_cloud(&clouds)?;
    let mut current = match &learned {
        Some(l) => l.plan(0, &taught),
        None => taught,
    };
    plans.publish(current, monotonic_ns())?;
    log_plan(&current);
    // Taught plans: the ground under the footprint at the first scan, and at the latest.
    let (mut first_z, mut latest_z) = (None::<f64>, None::<f64>);
    let mut failure = None;
    process.run(|wake| {
        let result = (|| -> anyhow::Result<()> {
            // Scans and features first: the ones taken before a `Done` are in by then.
            if wake.is(&on_cloud) {
                // Drained either way; only taught plans use the footprint's height.
                let taught_mode = learned.is_none();
                while clouds.receive_with(|_, points| {
                    if !taught_mode {
                        return;
                    }
                    let xz = points.iter().map(|p| (f64::from(p.x_m), f64::from(p.z_m)));
                    if let Some(z) = surface_z_m(xz, footprint.0, footprint.1) {
                        first_z.get_or_insert(z);
                        latest_z = Some(z);
                    }
                })? {}
            }
            if wake.is(&on_features) {
                while let Some(f) = features.receive()? {
                    if let Some(l) = learned.as_mut() {
                        l.observe(&f);
                    }
                }
                // A plan that could not be made is made as soon as it can.
                if let Some(l) = &learned
                    && !current.valid
                {
                    let next = l.plan(current.cycle + 1, &current);
                    if next.valid {
                        current = next;
                        plans.publish(current, monotonic_ns())?;
                        log_plan(&current);
                    } else if next.invalid_reason != current.invalid_reason {
                        // Still none, for another reason: say the new one.
                        current.invalid_reason = next.invalid_reason;
                        plans.publish(current, monotonic_ns())?;
                        log_plan(&current);
                    }
                }
            }
            if wake.is(&on_status) {
                while let Some(s) = statuses.receive()? {
                    if s.phase == CyclePhase::Done && s.cycle == current.cycle && current.valid {
                        current = match &learned {
                            Some(l) => l.plan(current.cycle + 1, &current),
                            None => next_plan(
                                &taught,
                                current.cycle + 1,
                                (first_z, latest_z),
                                args.max_lowering_m,
                            ),
                        };
                        plans.publish(current, monotonic_ns())?;
                        log_plan(&current);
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

fn log_plan(plan: &NominalPlan) {
    if plan.valid {
        tracing::info!(
            cycle = plan.cycle,
            start_x_m = format!("{:.2}", plan.dims[0].start),
            start_z_m = format!("{:.2}", plan.dims[1].start),
            terrain_slope_deg = format!("{:.1}", plan.terrain_slope_rad.to_degrees()),
            "plan served"
        );
    } else {
        tracing::warn!(
            cycle = plan.cycle,
            reason = plan.invalid_reason.as_str(),
            "no plan"
        );
    }
}
