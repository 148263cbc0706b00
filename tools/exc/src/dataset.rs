//! `exc dataset DIR... --out DIR`: operator logs (ours or a real machine's) → the
//! training set, the expert force pattern and the operators' table (DESIGN §7).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use serde_json::json;

use exc_control::ControlConfig;
use exc_dmp::DmpConfig;
use exc_learn::dataset::{
    Encoder, Sample, force_pattern, operator_table, pattern_set_toml, pattern_toml, read_series,
    segment, terrain_patterns,
};
use exc_model::{ExcavatorModel, MachineParams};
use exc_terrain::FeatureConfig;

use crate::InputError;

/// Operator logs → training set, expert force pattern, operators' table.
#[derive(clap::Args)]
pub struct Args {
    /// MCAP logs, or directories of them.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Where `dataset.json` and `operators.json` go.
    #[arg(long)]
    out: PathBuf,
    /// The expert force pattern is written here (the controller's default pattern).
    #[arg(long, default_value = "config/expert/pattern.toml")]
    pattern_out: PathBuf,
    /// The experts' patterns by terrain are written here (what learned plans follow).
    #[arg(long, default_value = "config/expert/patterns.toml")]
    pattern_set_out: PathBuf,
    /// Whose cycles make the force pattern (the logs' `operator` metadata).
    #[arg(long, default_value = "expert")]
    pattern_operator: String,
    /// The configuration directory (machine, control, DMP, LiDAR features).
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

fn logs_of(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, InputError> {
    let mut files = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let entries = std::fs::read_dir(input)
                .map_err(|e| InputError(format!("cannot read {}: {e}", input.display())))?;
            let mut found: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
                .collect();
            found.sort();
            if found.is_empty() {
                return Err(InputError(format!("no .mcap logs in {}", input.display())));
            }
            files.extend(found);
        } else if input.is_file() {
            files.push(input.clone());
        } else {
            return Err(InputError(format!("{} does not exist", input.display())));
        }
    }
    Ok(files)
}

fn load<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, InputError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError(format!("cannot read {}: {e}", path.display())))?;
    toml::from_str(&text).map_err(|e| InputError(format!("{}: {e}", path.display())))
}

struct FileResult {
    samples: Vec<Sample>,
    skipped: Vec<(f64, String)>,
    truncated: Option<String>,
    damage: Vec<exc_record::Damage>,
}

/// Runs `exc dataset`.
pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    let files = logs_of(&args.inputs)?;
    let params = MachineParams::load(args.config.join("excavator.toml"))
        .map_err(|e| InputError(e.to_string()))?;
    let model = ExcavatorModel::new(&params).map_err(|e| InputError(e.to_string()))?;
    let control = ControlConfig::load(&args.config.join("control.toml"))
        .map_err(|e| InputError(e.to_string()))?;
    let dmp =
        DmpConfig::load(&args.config.join("dmp.toml")).map_err(|e| InputError(e.to_string()))?;
    let features: FeatureConfig = load(&args.config.join("lidar-features.toml"))?;
    features
        .validate()
        .map_err(|e| InputError(format!("lidar-features.toml: {e}")))?;
    let encoder = Encoder {
        model: &model,
        control: &control,
        dmp: &dmp,
        features: &features,
    };
    std::fs::create_dir_all(&args.out)
        .map_err(|e| InputError(format!("cannot create {}: {e}", args.out.display())))?;

    let per_file = crate::parallel::map(&files, |file| {
        let result = (|| -> Result<FileResult, InputError> {
            let name = file.display().to_string();
            let bytes =
                std::fs::read(file).map_err(|e| InputError(format!("cannot read {name}: {e}")))?;
            let series = read_series(&bytes).map_err(|e| InputError(format!("{name}: {e}")))?;
            let segmentation = segment(&series, &model, &features);
            let mut skipped = segmentation.skipped.clone();
            let samples = encoder
                .samples(&name, &series, &segmentation, &mut skipped)
                .map_err(|e| InputError(format!("{name}: {e}")))?;
            tracing::info!(
                "{name}: {} cycles, {} skipped",
                samples.len(),
                skipped.len()
            );
            Ok(FileResult {
                samples,
                skipped,
                truncated: series.truncated,
                damage: series.damage,
            })
        })();
        (file.clone(), result)
    });
    let mut samples = Vec::new();
    let mut skipped = Vec::new();
    for (file, result) in per_file {
        let result = result?;
        for damage in &result.damage {
            tracing::warn!(
                "{}: damaged ({damage}); that stretch is skipped, the rest used",
                file.display()
            );
        }
        if let Some(why) = &result.truncated {
            tracing::warn!(
                "{}: truncated ({why}); the cycles before it are used",
                file.display()
            );
        }
        for (t, reason) in result.skipped {
            skipped.push(json!({"file": file, "t_s": t, "reason": reason}));
        }
        samples.extend(result.samples);
    }
    if samples.is_empty() {
        return Err(InputError(format!(
            "no digging cycle could be segmented from {} logs ({} contacts skipped)",
            files.len(),
            skipped.len()
        ))
        .into());
    }

    let table = operator_table(&samples);
    let dataset_path = args.out.join("dataset.json");
    let dataset = json!({
        "description": "digging cycles from ground contact to 0.5 m above the ground, normalised to 6.5 s (exc dataset)",
        "dmp": {"tau_s": dmp.tau_s, "basis": dmp.basis, "alpha_s": dmp.gains.alpha_s},
        "logs": files,
        "samples": samples,
        "skipped": skipped,
    });
    crate::output::write_bytes(&dataset_path, &serde_json::to_vec(&dataset)?)?;
    let table_path = args.out.join("operators.json");
    crate::output::write_bytes(
        &table_path,
        &serde_json::to_vec_pretty(&json!({"operators": table}))?,
    )?;

    let experts: Vec<&Sample> = samples
        .iter()
        .filter(|s| s.operator == args.pattern_operator)
        .collect();
    if experts.is_empty() {
        return Err(InputError(format!(
            "no cycles of operator '{}' for the force pattern (the logs have: {})",
            args.pattern_operator,
            table
                .iter()
                .map(|r| r.operator.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ))
        .into());
    }
    let pattern = force_pattern(&experts);
    let text = pattern_toml(
        &pattern,
        &format!(
            "mean of {} {} cycles from {} logs",
            experts.len(),
            args.pattern_operator,
            files.len()
        ),
        "exc dataset",
    );
    // Checked as the controller will read it before it replaces anything.
    exc_modulator::ForcePattern::new(
        pattern
            .iter()
            .map(|(t, m, sd)| exc_modulator::PatternSample {
                t_s: *t,
                mean_n: m.max(0.0),
                sd_n: sd.max(0.0),
            })
            .collect(),
        "exc dataset",
    )
    .map_err(|e| anyhow::anyhow!("the force pattern is unusable: {e}"))?;
    let terrains = terrain_patterns(&experts);
    let set_text = pattern_set_toml(
        &terrains,
        &format!(
            "{} {} cycles from {} logs, by terrain",
            experts.len(),
            args.pattern_operator,
            files.len()
        ),
        "exc dataset",
    );
    // Both checked as the controller will read them before either replaces anything.
    exc_modulator::PatternSet::from_toml_str(
        &set_text,
        &args.pattern_set_out.display().to_string(),
    )
    .map_err(|e| anyhow::anyhow!("the force patterns by terrain are unusable: {e}"))?;
    crate::output::write_bytes(&args.pattern_out, text.as_bytes())?;
    crate::output::write_bytes(&args.pattern_set_out, set_text.as_bytes())?;

    if args.json {
        println!(
            "{}",
            json!({"samples": samples.len(), "skipped": skipped.len(), "dataset": dataset_path,
                   "pattern": args.pattern_out, "pattern_set": args.pattern_set_out,
                   "operators": table})
        );
    } else {
        println!(
            "{} cycles from {} logs ({} contacts skipped) → {}; force pattern of {} {} cycles → {}",
            samples.len(),
            files.len(),
            skipped.len(),
            dataset_path.display(),
            experts.len(),
            args.pattern_operator,
            args.pattern_out.display()
        );
        println!(
            "operator  cycles  cycle time s (mean ± sd)  payload t (mean ± sd)  peak force kN"
        );
        for row in &table {
            let payload = match (row.payload_t_mean, row.payload_t_sd) {
                (Some(m), Some(sd)) => format!("{m:>9.2} ± {sd:<9.2}"),
                _ => format!("{:>21}", "n/a (no truth)"),
            };
            println!(
                "{:<8}  {:>6}  {:>12.2} ± {:<10.2}  {payload}  {:>13.0}",
                row.operator,
                row.cycles,
                row.cycle_s_mean,
                row.cycle_s_sd,
                row.peak_force_n_mean / 1e3
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
