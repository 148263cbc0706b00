//! `exc demos --out DIR`: simulated operators dig on flat ground and slopes; one MCAP log
//! per operator and terrain, in the recorder's layout (DESIGN §7). The logs stand in for
//! real operator logs: `exc dataset` reads either.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use serde_json::json;

use exc_control::ControlConfig;
use exc_learn::LearnError;
use exc_learn::dataset::mean_sd;
use exc_learn::demo::{DemoCycle, DemoSettings, run_demos};
use exc_learn::operator::OperatorClass;
use exc_messages::{Sample, channels};
use exc_plant::simulator::SimConfig;
use exc_record::McapLog;

use crate::InputError;

/// Simulated operators dig; one MCAP log per operator and terrain.
#[derive(clap::Args)]
pub struct Args {
    /// Where the logs go (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Operator classes, comma-separated: expert, semi, novice.
    #[arg(long, value_delimiter = ',', default_value = "expert,semi,novice")]
    operators: Vec<String>,
    /// Terrains, comma-separated: `flat` or `slope-DEG` (rising away from the machine).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "flat,slope-10,slope-20,slope-30"
    )]
    terrains: Vec<String>,
    /// Cycles per operator and terrain (the thesis has 40–50).
    #[arg(long, default_value_t = 45)]
    cycles: usize,
    /// Seed of the operators' draws, the ground and the sensors.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Most cycles at one spot before the machine moves to fresh ground (drawn 1..=this
    /// per spot): later cuts start in the trench the earlier ones left.
    #[arg(long, default_value_t = 3)]
    max_passes: usize,
    /// Base scenario (soil, sensors) under `config/scenarios/`.
    #[arg(long, default_value = "flat-clay")]
    scenario: String,
    /// The configuration directory.
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Recorded rates: the decoded state at the machine's 1 kHz, the truth at 100 Hz and a
/// LiDAR scan every 0.5 s (every fifth of the simulator's 10 Hz): enough for the dataset,
/// and ≈ 0.3 MB per machine second instead of ≈ 1.
const TRUTH_EVERY: u64 = 10;
const CLOUD_EVERY_STEPS: u64 = 500;

/// Where the slopes of the demos begin (m): near the LiDAR profile's near end (3 m,
/// config/lidar-features.toml), so that the scanned strip is mostly the slope face, and
/// far enough out that a 30° face stays in reach at the entry point.
const SLOPE_START_X_M: f64 = 4.5;

fn slope_of(terrain: &str) -> Result<f64, InputError> {
    if terrain == "flat" {
        return Ok(0.0);
    }
    terrain
        .strip_prefix("slope-")
        .and_then(|d| d.parse::<f64>().ok())
        .filter(|d| d.is_finite() && (0.0..=40.0).contains(d))
        .ok_or_else(|| {
            InputError(format!(
                "unknown terrain '{terrain}': `flat` or `slope-DEG` with DEG in 0..=40"
            ))
        })
}

struct Job {
    class: OperatorClass,
    terrain: String,
    slope_deg: f64,
    seed: u64,
}

struct Done {
    class: OperatorClass,
    terrain: String,
    file: PathBuf,
    bytes: u64,
    cycles: Vec<DemoCycle>,
}

fn run_job(args: &Args, job: &Job) -> anyhow::Result<Done> {
    let mut sets = vec![
        format!("terrain.slope_deg={}", job.slope_deg),
        format!("seed={}", job.seed),
    ];
    if job.slope_deg != 0.0 {
        // A slope face over the whole scanned strip (from the profile's near end,
        // config/lidar-features.toml), so that the terrain is what its features say.
        sets.push(format!("terrain.slope_start_x_m={SLOPE_START_X_M}"));
    }
    let config = SimConfig::load(&args.config, &args.scenario, &sets)
        .map_err(|e| InputError(e.to_string()))?;
    let control = ControlConfig::load(&args.config.join("control.toml"))
        .map_err(|e| InputError(e.to_string()))?;
    let file = args
        .out
        .join(format!("{}-{}.mcap", job.class.name(), job.terrain));
    let seed = job.seed.to_string();
    let slope = job.slope_deg.to_string();
    let mut log = McapLog::create(
        &file,
        &[
            ("machine", "sim"),
            ("source", "exc demos: a simulated operator, not a real log"),
            ("operator", job.class.name()),
            ("terrain", job.terrain.as_str()),
            ("slope_deg", slope.as_str()),
            ("soil", config.scenario.soil.preset.as_str()),
            ("seed", seed.as_str()),
            ("clock", "headless"),
        ],
    )?;
    let settings = DemoSettings {
        class: job.class,
        cycles: args.cycles,
        seed: job.seed,
        max_passes: args.max_passes,
    };
    let cloud_info = channels::find(channels::POINT_CLOUD_NAME).unwrap_or(&channels::ALL[0]);
    let cycles = run_demos(&config, &control.transfer, &settings, |output, state| {
        let write = |log: &mut McapLog<_>| -> Result<(), exc_record::LogError> {
            log.write_message(&channels::MACHINE_STATE, state)?;
            if output.truth.step.is_multiple_of(TRUTH_EVERY) {
                log.write_message(&channels::SIM_GROUND_TRUTH, &output.truth)?;
            }
            if let Some((header, points)) = &output.cloud
                && output.truth.step.is_multiple_of(CLOUD_EVERY_STEPS)
            {
                log.write(cloud_info, Sample::Cloud(header, points))?;
            }
            Ok(())
        };
        write(&mut log).map_err(|e| LearnError::Input(format!("writing {}: {e}", file.display())))
    });
    let bytes = log.bytes_written();
    // What was recorded stays readable even when the session failed part-way.
    let finished = log.finish(&[]);
    let cycles = cycles.map_err(|e| match e {
        LearnError::Input(text) => {
            anyhow::Error::new(InputError(format!("{}: {text}", file.display())))
        }
        other => anyhow::Error::new(other).context(file.display().to_string()),
    })?;
    finished.with_context(|| format!("finishing {}", file.display()))?;
    Ok(Done {
        class: job.class,
        terrain: job.terrain.clone(),
        file,
        bytes,
        cycles,
    })
}

/// Dig time (contact → weighing) and payload of the cycles that were weighed.
fn truth_table(done: &[&Done]) -> (usize, (f64, f64), (f64, f64), u32) {
    let weighed: Vec<&DemoCycle> = done
        .iter()
        .flat_map(|d| d.cycles.iter())
        .filter(|c| c.contact_ns.is_some() && c.weighed_ns.is_some())
        .collect();
    let times: Vec<f64> = weighed
        .iter()
        .filter_map(|c| Some((c.weighed_ns? - c.contact_ns?) as f64 * 1e-9))
        .collect();
    let payloads: Vec<f64> = weighed.iter().map(|c| c.payload_kg / 1000.0).collect();
    let overloads = done
        .iter()
        .flat_map(|d| d.cycles.iter())
        .map(|c| c.overload_events)
        .sum();
    (
        weighed.len(),
        mean_sd(&times),
        mean_sd(&payloads),
        overloads,
    )
}

/// Runs `exc demos`.
pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    if args.cycles == 0 || args.cycles > 1000 {
        return Err(InputError(format!("--cycles {} must be in 1..=1000", args.cycles)).into());
    }
    if !(1..=3).contains(&args.max_passes) {
        return Err(InputError(format!(
            "--max-passes {} must be 1, 2 or 3",
            args.max_passes
        ))
        .into());
    }
    let classes = args
        .operators
        .iter()
        .map(|o| OperatorClass::parse(o.trim()).map_err(InputError))
        .collect::<Result<Vec<_>, _>>()?;
    let mut jobs = Vec::new();
    for (c, class) in classes.iter().enumerate() {
        for (t, terrain) in args.terrains.iter().enumerate() {
            let terrain = terrain.trim().to_owned();
            jobs.push(Job {
                class: *class,
                slope_deg: slope_of(&terrain)?,
                terrain,
                seed: args
                    .seed
                    .wrapping_mul(1000)
                    .wrapping_add((c * 100 + t) as u64),
            });
        }
    }
    std::fs::create_dir_all(&args.out)
        .map_err(|e| InputError(format!("cannot create {}: {e}", args.out.display())))?;
    check_base(&args.config, &args.scenario)?;

    let started = Instant::now();
    let results = crate::parallel::map(&jobs, |job| {
        let result = run_job(&args, job);
        if let Ok(done) = &result {
            for c in &done.cycles {
                tracing::debug!(
                    "{} {} cycle {} pass {}: {:?} payload {:.2} t, lift {:.2} m, overloads {}, dig {:?} s",
                    done.class.name(),
                    done.terrain,
                    c.index,
                    c.pass,
                    c.intent,
                    c.payload_kg / 1e3,
                    c.max_lift_m,
                    c.overload_events,
                    c.weighed_ns
                        .zip(c.contact_ns)
                        .map(|(w, t)| (w - t) as f64 * 1e-9)
                );
            }
            tracing::info!(
                "{}: {} cycles, {:.0} MB",
                done.file.display(),
                done.cycles.len(),
                done.bytes as f64 / 1e6
            );
        }
        result
    });
    let mut done = Vec::new();
    for result in results {
        done.push(result?);
    }
    done.sort_by(|a, b| (a.class, &a.terrain).cmp(&(b.class, &b.terrain)));
    let wall_s = started.elapsed().as_secs_f64();

    let mut rows = Vec::new();
    for class in &classes {
        let mine: Vec<&Done> = done.iter().filter(|d| d.class == *class).collect();
        let (n, (t, t_sd), (p, p_sd), overloads) = truth_table(&mine);
        rows.push(json!({
            "operator": class.name(), "cycles": n, "dig_s_mean": t, "dig_s_sd": t_sd,
            "payload_t_mean": p, "payload_t_sd": p_sd, "overload_events": overloads,
        }));
    }
    let bytes: u64 = done.iter().map(|d| d.bytes).sum();
    if args.json {
        println!(
            "{}",
            json!({"out": args.out, "files": done.len(), "bytes": bytes, "wall_s": wall_s, "operators": rows})
        );
    } else {
        println!(
            "{} logs in {} ({:.0} MB, {:.0} s); the plant's truth of what they dug:",
            done.len(),
            args.out.display(),
            bytes as f64 / 1e6,
            wall_s
        );
        println!("operator  cycles  dig time s (mean ± sd)  payload t (mean ± sd)  overloads");
        for row in &rows {
            println!(
                "{:<8}  {:>6}  {:>10.2} ± {:<10.2}  {:>9.2} ± {:<9.2}  {:>9}",
                row["operator"].as_str().unwrap_or(""),
                row["cycles"],
                row["dig_s_mean"].as_f64().unwrap_or(f64::NAN),
                row["dig_s_sd"].as_f64().unwrap_or(f64::NAN),
                row["payload_t_mean"].as_f64().unwrap_or(f64::NAN),
                row["payload_t_sd"].as_f64().unwrap_or(f64::NAN),
                row["overload_events"],
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The base scenario loads (so a typo fails before any thread starts).
fn check_base(config: &Path, scenario: &str) -> Result<(), InputError> {
    SimConfig::load(config, scenario, &[])
        .map(|_| ())
        .map_err(|e| InputError(e.to_string()))
}
