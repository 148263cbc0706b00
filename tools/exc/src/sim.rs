//! `exc sim --scenario NAME`: one digging cycle headless, in one process (DESIGN §14).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use serde_json::json;

use exc_headless::{CycleResult, CycleSetup, Mode as CycleMode, StepView, run_cycle};
use exc_messages::{Sample, channels};
use exc_record::McapLog;
use std::io::Write;

use crate::InputError;

/// Where a headless cycle's nominal plan comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PlanSource {
    /// The scenario's taught path (`config/trajectories/`).
    Taught,
    /// The learned planner (`config/planner/`).
    Learned,
}

/// The setup of a cycle with the plan of `source`.
pub fn load_setup(
    config: &std::path::Path,
    scenario: &str,
    sets: &[String],
    source: PlanSource,
    model: &std::path::Path,
) -> anyhow::Result<CycleSetup> {
    match source {
        PlanSource::Taught => CycleSetup::load(config, scenario, sets),
        PlanSource::Learned => CycleSetup::load_learned(config, scenario, sets, model),
    }
    .map_err(input)
}

/// One digging cycle headless, in one process.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario name under `config/scenarios/` (or a path to a scenario TOML).
    #[arg(long)]
    scenario: String,
    /// How the cycle is driven: `open-loop` (the taught tip path through IK and the
    /// servo; the controller runs alongside and reports its estimate, but does not
    /// command), `nominal` (the DMP plan without force feedback), `modulated` (bent by
    /// the expert force pattern) or `modulated-adaptive` (the pattern's medium scale
    /// estimated online in the first part of the cut, `[modulation.adaptive]`).
    #[arg(long, default_value = "modulated")]
    mode: CycleMode,
    /// Seed of sensor noise and terrain roughness (overrides the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Override a scenario key, e.g. `--set soil.preset=sand` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Write the cycle's channels to this MCAP file.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Write the machine's sensor frames (what its CAN bus carries to the sensor driver)
    /// as a `candump -l` log, e.g. for `config/replay.toml`.
    #[arg(long, value_name = "FILE")]
    candump: Option<PathBuf>,
    /// Write the cycle's estimated tip-force profile (ground contact to 0.5 m above
    /// ground, normalised to 6.5 s) as a force-pattern file, e.g. `config/expert/taught-pattern.toml`.
    #[arg(long, value_name = "FILE")]
    pattern_out: Option<PathBuf>,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Where the nominal plan comes from: the scenario's taught path, followed with the
    /// taught cycle's pattern (`taught`), or the learned planner on the terrain features
    /// of the first LiDAR scan, followed with the experts' pattern (`learned`).
    #[arg(long, value_enum, default_value_t = PlanSource::Taught)]
    planner: PlanSource,
    /// The learned planner's model card (with `--planner learned`).
    #[arg(long, default_value = "config/planner/model.toml")]
    model: PathBuf,
    /// The configuration directory.
    #[arg(long, default_value = "config")]
    config: PathBuf,
}

fn input(error: impl std::fmt::Display) -> anyhow::Error {
    InputError(error.to_string()).into()
}

/// One sample of the force profile for `--pattern-out`.
struct ProfileSample {
    t_s: f64,
    estimate_n: f64,
    height_m: f64,
}

pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    let config = &args.config;
    if !config.is_dir() {
        return Err(input(format!(
            "configuration directory {} not found: run from the repository root or pass --config",
            config.display()
        )));
    }
    let mut sets = args.sets.clone();
    if let Some(seed) = args.seed {
        sets.push(format!("seed={seed}"));
    }
    let setup = load_setup(config, &args.scenario, &sets, args.planner, &args.model)?;
    let scenario = setup.sim.scenario.clone();
    let mode = args.mode;

    let mut log = match &args.record {
        Some(path) => Some(create_log(path, &setup, mode, &[])?),
        None => None,
    };
    let mut log_error = None;
    let mut candump = match &args.candump {
        Some(path) => Some(std::io::BufWriter::new(
            std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?,
        )),
        None => None,
    };
    let mut candump_error = None;
    let started = Instant::now();
    let terrain = &setup.sim.scenario.terrain;
    let mut profile: Vec<ProfileSample> = Vec::new();
    let result = run_cycle(&setup, mode, log.is_some(), |view| {
        let t = &view.sim.truth;
        profile.push(ProfileSample {
            t_s: t.header.stamp_ns as f64 * 1e-9,
            estimate_n: if view.control.estimate.valid {
                view.control.estimate.force_norm_n
            } else {
                0.0
            },
            height_m: t.tip.z_m - terrain.ground_z_at_m(t.tip.x_m),
        });
        if let Some(log) = log.as_mut()
            && log_error.is_none()
            && let Err(e) = record_step(log, view)
        {
            log_error = Some(e);
        }
        if let Some(out) = candump.as_mut()
            && candump_error.is_none()
        {
            let batch = &view.sim.frames;
            for frame in batch.frames.as_slice() {
                let line = exc_can::source::candump_line(batch.header.stamp_ns, "can0", frame);
                if let Err(e) = out.write_all(line.as_bytes()) {
                    candump_error = Some(e);
                    break;
                }
            }
        }
    })
    .map_err(|e| match e {
        // No plan is an outcome of the run, not of the flags.
        exc_headless::HeadlessError::NoPlan(_) => anyhow::Error::new(e),
        e => input(e),
    })?;
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;
    if let Some(error) = log_error {
        return Err(anyhow::Error::new(error).context("recording the cycle"));
    }
    if let (Some(out), Some(path)) = (candump, &args.candump) {
        let flushed = match candump_error {
            Some(e) => Err(e),
            None => out.into_inner().map_err(|e| e.into_error()).map(drop),
        };
        flushed.with_context(|| format!("writing {}", path.display()))?;
    }
    if let (Some(log), Some(path)) = (log, &args.record) {
        log.finish(&[])
            .with_context(|| format!("finishing {}", path.display()))?;
    }
    if let Some(path) = &args.pattern_out {
        let text = pattern_file(&setup, mode, &profile)?;
        crate::output::write_bytes(path, text.as_bytes())?;
        eprintln!(
            "wrote the force pattern of this cycle to {}",
            path.display()
        );
    }
    print_report(&args, &scenario, mode, &result, wall_ms);
    Ok(ExitCode::SUCCESS)
}

/// A headless cycle's log at `path`, its metadata naming the machine, scenario, mode,
/// clock, pattern and planner, then `extra`.
pub fn create_log(
    path: &std::path::Path,
    setup: &CycleSetup,
    mode: CycleMode,
    extra: &[(&str, &str)],
) -> Result<McapLog<std::io::BufWriter<std::fs::File>>, exc_record::LogError> {
    let pattern = setup.pattern_path.display().to_string();
    let planner = if setup.learned.is_some() {
        "learned"
    } else {
        "taught"
    };
    let mut metadata = vec![
        ("machine", "sim"),
        ("scenario", setup.sim.scenario.name.as_str()),
        ("mode", mode.name()),
        ("clock", "headless"),
        ("pattern", pattern.as_str()),
        ("planner", planner),
    ];
    metadata.extend_from_slice(extra);
    McapLog::create(path, &metadata)
}

/// One step as the process set's recorder would log it: the sim's CAN frames and ground
/// truth, the decoded state, the controller's command and estimate, the actuator frames
/// and the supervisor's status, stamped with machine time.
pub fn record_step(
    log: &mut McapLog<std::io::BufWriter<std::fs::File>>,
    view: &StepView<'_>,
) -> Result<(), exc_record::LogError> {
    log.write_message(&channels::CAN_FROM_MACHINE, &view.sim.frames)?;
    log.write_message(&channels::SIM_GROUND_TRUTH, &view.sim.truth)?;
    log.write_message(&channels::MACHINE_STATE, view.state)?;
    log.write_message(&channels::FORCE_ESTIMATE, &view.control.estimate)?;
    log.write_message(&channels::JOINT_COMMAND, &view.control.command)?;
    log.write_message(&channels::CAN_TO_MACHINE, view.commands)?;
    if view.sim.truth.step.is_multiple_of(10) {
        log.write_message(&channels::SUPERVISOR_STATUS, view.supervisor)?;
    }
    if let Some((header, points)) = &view.sim.cloud {
        let info = channels::find(channels::POINT_CLOUD_NAME).unwrap_or(&channels::ALL[0]);
        log.write(info, Sample::Cloud(header, points))?;
    }
    Ok(())
}

/// The cycle's estimated force profile as a pattern file: from ground contact (the
/// controller's contact threshold) to the tip 0.5 m above the ground after digging
/// (thesis §3.3), time normalised to 6.5 s, sampled every 50 ms (window means).
fn pattern_file(
    setup: &CycleSetup,
    mode: CycleMode,
    profile: &[ProfileSample],
) -> anyhow::Result<String> {
    let contact = setup.control.modulation.contact_force_n;
    let start = profile
        .iter()
        .position(|p| p.estimate_n > contact)
        .ok_or_else(|| input("the cycle never touched the ground: no force pattern to write"))?;
    let end = profile[start..]
        .iter()
        .position(|p| p.height_m >= 0.5)
        .map_or(profile.len() - 1, |i| start + i);
    let (t0, t1) = (profile[start].t_s, profile[end].t_s);
    if t1 - t0 < 1.0 {
        return Err(input(
            "the digging phase is shorter than 1 s: no force pattern to write",
        ));
    }
    let scenario = &setup.sim.scenario;
    let mut text = format!(
        "# Expert force pattern (DESIGN §6). NOT expert data: the estimated tip force (momentum\n\
         # observer on the sensor frames, as the controller sees it) of one taught cycle in the\n\
         # reference medium, written by `exc sim --scenario {} --mode {} --pattern-out ...`;\n\
         # `exc dataset` replaces it with the mean and spread of expert operators' cycles.\n\
         # Time from ground contact, normalised to 6.5 s.\n\
         description = \"taught cycle, {}, {}, seed {}\"\n\
         source = \"exc sim {}, scenario {}\"\n",
        scenario.name,
        mode.name(),
        scenario.name,
        mode.name(),
        scenario.seed,
        mode.name(),
        scenario.name
    );
    let samples = 130;
    let half_window = 0.5 * (t1 - t0) / samples as f64;
    for k in 0..=samples {
        let t_norm = 6.5 * k as f64 / samples as f64;
        let t = t0 + (t1 - t0) * k as f64 / samples as f64;
        let window: Vec<f64> = profile
            .iter()
            .filter(|p| (p.t_s - t).abs() <= half_window)
            .map(|p| p.estimate_n)
            .collect();
        let mean = window.iter().sum::<f64>() / window.len().max(1) as f64;
        text.push_str(&format!(
            "\n[[sample]]\nt_s = {t_norm:.3}\nmean_n = {mean:.1}\nsd_n = 0.0\n"
        ));
    }
    Ok(text)
}

fn print_report(
    args: &Args,
    scenario: &exc_plant::scenario::Scenario,
    mode: CycleMode,
    result: &CycleResult,
    wall_ms: f64,
) {
    let r = &result.report;
    let value = cycle_json(&scenario.name, mode.name(), scenario.seed, result, wall_ms);
    if args.json {
        println!("{value}");
    } else {
        println!(
            "{} {}: payload {:.2} t ({:.0} % of rated), cycle {:.2} s (after a {:.2} s approach), peak force {:.0} kN, \
             max depth {:.2} m, overloads {} in {:.2} s (lift {}/{:.2} s, drag {}/{:.2} s, \
             stall {}/{:.2} s), {}, \
             force vs pattern {} kN rms, observer {:.1} kN rms, {:.0} ms",
            scenario.name,
            mode.name(),
            r.payload_t,
            r.fill_ratio * 100.0,
            r.cycle_s,
            r.approach_s,
            r.peak_force_n / 1e3,
            r.max_depth_m,
            r.overload_events,
            r.overload_s,
            r.lift_events,
            r.lift_s,
            r.drag_events,
            r.drag_s,
            r.stall_events,
            r.stall_s,
            match result.halt_reason {
                Some(reason) => format!("halt: {reason}"),
                None => "no halt".to_owned(),
            },
            result
                .force_rmse_n
                .map_or("-".to_owned(), |f| format!("{:.1}", f / 1e3)),
            result.observer_rmse_n / 1e3,
            wall_ms
        );
    }
}

/// A cycle's results as `exc sim --json` prints them (DESIGN §14); `exc experiments
/// --campaign` holds one per run.
pub fn cycle_json(
    scenario: &str,
    mode: &str,
    seed: u64,
    result: &CycleResult,
    wall_ms: f64,
) -> serde_json::Value {
    let r = &result.report;
    let mut value = json!({
        "scenario": scenario,
        "mode": mode,
        "seed": seed,
        "payload_t": r.payload_t,
        "fill_ratio": r.fill_ratio,
        "cycle_s": r.cycle_s,
        "approach_s": r.approach_s,
        "longest_overload_s": r.longest_overload_s,
        "peak_lift_ratio": r.peak_lift_ratio,
        "peak_pitch_rad": r.peak_pitch_rad,
        "peak_force_n": r.peak_force_n,
        "overload_events": r.overload_events,
        "lift_events": r.lift_events,
        "drag_events": r.drag_events,
        "stall_events": r.stall_events,
        "overload_s": r.overload_s,
        "lift_s": r.lift_s,
        "drag_s": r.drag_s,
        "stall_s": r.stall_s,
        "in_band": (1.2..=1.5).contains(&r.fill_ratio),
        "halted": result.halted,
        "halt_reason": result.halt_reason,
        "force_rmse_n": result.force_rmse_n,
        "pattern_sd_rms_n": result.pattern_sd_rms_n,
        "strikes": result.strikes,
        "capacity_fill_ratio": result.capacity_fill_ratio,
        "observer_rmse_n": result.observer_rmse_n,
        "max_depth_m": r.max_depth_m,
        "mass_balance_error": r.mass_balance_error,
        "peak_estimate_n": result.peak_estimate_n,
        "peak_external_force_n": result.peak_external_force_n,
        "hold_steps": result.hold_steps,
        "joint_limited_steps": result.joint_limited_steps,
        "wall_ms": wall_ms,
        "pattern_scale": result.pattern_scale,
        "planner": if result.features.is_some() { "learned" } else { "taught" },
        "features": result.features.map(|f| json!({
            "slope_rad": f.slope_rad,
            "max_depth_m": f.max_depth_m,
            "fit_rms_m": f.fit_rms_m,
        })),
    });
    // Past json!'s recursion limit: added on its own.
    value["force_bias_n"] = json!(result.force_bias_n);
    value["swept_fill_ratio"] = json!(result.swept_fill_ratio);
    // The force − pattern error near the machine's limits and clear of them.
    let limits = &result.limits;
    value["force_rmse_clear_n"] = json!(limits.force_rmse_clear_n);
    value["pattern_sd_clear_rms_n"] = json!(limits.pattern_sd_clear_rms_n);
    value["near_limits_share"] = json!(limits.near_limits_share);
    value["near_limits_error_share"] = json!(limits.near_limits_error_share);
    value["longest_over_limit_s"] = json!(r.longest_over_limit_s);
    value
}
