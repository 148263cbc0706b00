//! `exc train --dataset DIR --out FILE.safetensors`: behaviour cloning of the dataset's
//! cycles (DESIGN §7): the MLP from terrain features to the cycle's DMP, trained with a
//! held-out set of terrains; writes the weights and, next to them, the model card
//! (`FILE.toml`) the planner loads. Beside it, on the same cycles, the force-pattern
//! network (issue 14): the experts' force over the cut for the features, which the plan
//! carries to the controller (`FILE-pattern.safetensors`, the card's `[pattern]`).

use std::path::PathBuf;
use std::process::ExitCode;

use serde_json::json;

use exc_dmp::DmpConfig;
use exc_learn::dataset::Sample;
use exc_learn::learned::{TrainPlan, train};
use exc_policy::TrainSettings;

use crate::InputError;

/// Train the planner's MLP on a dataset.
#[derive(clap::Args)]
pub struct Args {
    /// The directory `exc dataset` wrote (its `dataset.json`).
    #[arg(long)]
    dataset: PathBuf,
    /// The weights file; the model card goes next to it with the extension `.toml`.
    #[arg(long, default_value = "config/planner/model.safetensors")]
    out: PathBuf,
    /// Seed of the initial weights.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Full-batch epochs.
    #[arg(long, default_value_t = 3000)]
    epochs: usize,
    /// AdamW step size.
    #[arg(long, default_value_t = 3e-3)]
    learning_rate: f64,
    /// AdamW weight decay.
    #[arg(long, default_value_t = 1e-4)]
    weight_decay: f64,
    /// Noise added to the normalised inputs each epoch (sd; 0 = none). The operators'
    /// terrains are a few points in feature space; without it the network fits them and
    /// bends wildly between (measured: held-out validation loss 6–12 without, 0.65 with 0.5).
    #[arg(long, default_value_t = 0.5)]
    input_noise: f64,
    /// Hidden layer sizes, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "32,32")]
    hidden: Vec<usize>,
    /// Hidden layer sizes of the force-pattern network, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "16,16")]
    pattern_hidden: Vec<usize>,
    /// Train no force-pattern network (plans then carry no pattern).
    #[arg(long)]
    no_pattern: bool,
    /// Terrains held out of training to validate on, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "slope-20")]
    validation_terrains: Vec<String>,
    /// Whose cycles are imitated, comma-separated (the thesis clones its experts).
    #[arg(long, value_delimiter = ',', default_value = "expert")]
    operators: Vec<String>,
    /// The configuration directory (its dmp.toml must be the dataset's).
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(serde::Deserialize)]
struct DatasetFile {
    dmp: DmpHeader,
    samples: Vec<Sample>,
}

#[derive(serde::Deserialize)]
struct DmpHeader {
    tau_s: f64,
    basis: usize,
    alpha_s: f64,
}

/// Runs `exc train`.
pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    if args.epochs == 0 || args.epochs > 1_000_000 {
        return Err(InputError(format!("--epochs {} must be in 1..=1000000", args.epochs)).into());
    }
    if !(args.learning_rate.is_finite() && args.learning_rate > 0.0 && args.learning_rate < 1.0) {
        return Err(InputError(format!(
            "--learning-rate {} must be in (0, 1)",
            args.learning_rate
        ))
        .into());
    }
    if !(args.weight_decay.is_finite() && (0.0..1.0).contains(&args.weight_decay)) {
        return Err(InputError(format!(
            "--weight-decay {} must be in [0, 1)",
            args.weight_decay
        ))
        .into());
    }
    if !(args.input_noise.is_finite() && (0.0..=10.0).contains(&args.input_noise)) {
        return Err(InputError(format!(
            "--input-noise {} must be in [0, 10] (standard deviations of the normalised features)",
            args.input_noise
        ))
        .into());
    }
    if args.hidden.is_empty() || args.hidden.iter().any(|h| !(1..=4096).contains(h)) {
        return Err(InputError(format!("--hidden {:?}: sizes in 1..=4096", args.hidden)).into());
    }
    if args.pattern_hidden.is_empty() || args.pattern_hidden.iter().any(|h| !(1..=4096).contains(h))
    {
        return Err(InputError(format!(
            "--pattern-hidden {:?}: sizes in 1..=4096",
            args.pattern_hidden
        ))
        .into());
    }
    if args.out.extension().is_none_or(|e| e != "safetensors") {
        return Err(
            InputError(format!("--out {}: a .safetensors file", args.out.display())).into(),
        );
    }
    let path = args.dataset.join("dataset.json");
    let bytes = std::fs::read(&path)
        .map_err(|e| InputError(format!("cannot read {}: {e}", path.display())))?;
    let data: DatasetFile = serde_json::from_slice(&bytes).map_err(|e| {
        InputError(format!(
            "{}: not a dataset of `exc dataset`: {e}",
            path.display()
        ))
    })?;
    let dmp =
        DmpConfig::load(&args.config.join("dmp.toml")).map_err(|e| InputError(e.to_string()))?;
    if data.dmp.basis != dmp.basis
        || (data.dmp.tau_s - dmp.tau_s).abs() > 1e-9
        || (data.dmp.alpha_s - dmp.gains.alpha_s).abs() > 1e-9
    {
        return Err(InputError(format!(
            "{} was encoded with τ = {} s, basis = {}, α_s = {}; {}/dmp.toml has τ = {} s, basis = {}, α_s = {}: run `exc dataset` again",
            path.display(),
            data.dmp.tau_s,
            data.dmp.basis,
            data.dmp.alpha_s,
            args.config.display(),
            dmp.tau_s,
            dmp.basis,
            dmp.gains.alpha_s
        ))
        .into());
    }
    let plan = TrainPlan {
        validation_terrains: args.validation_terrains.clone(),
        operators: args.operators.clone(),
        hidden: args.hidden.clone(),
        pattern_hidden: if args.no_pattern {
            Vec::new()
        } else {
            args.pattern_hidden.clone()
        },
        seed: args.seed,
        settings: TrainSettings {
            epochs: args.epochs,
            learning_rate: args.learning_rate,
            weight_decay: args.weight_decay,
            report_every: 50,
            input_noise_sd: args.input_noise,
            noise_seed: args.seed.wrapping_add(1),
        },
    };
    let bar = indicatif::ProgressBar::new(args.epochs as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} epochs  {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut policy = train(&data.samples, &plan, &dmp, |epoch, loss| {
        bar.set_position(epoch as u64);
        bar.set_message(format!("train loss {loss:.4}"));
    })
    .map_err(|e| InputError(e.to_string()))?;
    bar.finish_and_clear();

    let mut sources: Vec<&str> = data
        .samples
        .iter()
        .filter(|s| args.operators.contains(&s.operator))
        .map(|s| s.source.as_str())
        .collect();
    sources.sort();
    sources.dedup();
    policy.card.trained_on = format!(
        "{} cycles of {:?} from {} ({})",
        policy.card.training.train_samples,
        args.operators,
        path.display(),
        sources.join("; ")
    );
    policy.card.weights = args
        .out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    if let Some(p) = policy.card.pattern.as_mut() {
        let stem = args
            .out
            .file_stem()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        p.weights = format!("{stem}-pattern.safetensors");
    }
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| InputError(format!("cannot create {}: {e}", dir.display())))?;
    }
    let card = args.out.with_extension("toml");
    policy.save(&card)?;
    let t = &policy.card.training;
    if args.json {
        println!(
            "{}",
            json!({"model": card, "weights": args.out, "train_samples": t.train_samples,
                   "validation_samples": t.validation_samples, "train_loss": t.train_loss,
                   "validation_loss": t.validation_loss,
                   "validation_path_rmse_m": t.validation_path_rmse_m,
                   "baseline_path_rmse_m": t.baseline_path_rmse_m,
                   "pattern": policy.card.pattern.as_ref().map(|p| json!({
                       "train_rmse_n": p.train_rmse_n,
                       "validation_rmse_n": p.validation_rmse_n,
                       "baseline_validation_rmse_n": p.baseline_validation_rmse_n}))})
        );
    } else {
        println!(
            "trained on {} cycles ({:?}), validated on {} held-out cycles ({:?}) → {} + {}",
            t.train_samples,
            t.train_terrains,
            t.validation_samples,
            t.validation_terrains,
            card.display(),
            args.out.display()
        );
        println!(
            "loss (normalised MSE): train {:.4}, validation {:.4}; held-out tip path RMSE {:.3} m (mean training cycle: {:.3} m)",
            t.train_loss, t.validation_loss, t.validation_path_rmse_m, t.baseline_path_rmse_m
        );
        if let Some(p) = &policy.card.pattern {
            println!(
                "force pattern: train RMSE {:.1} kN; held-out {:.1} kN (the single mean pattern: {:.1} kN) → {}",
                p.train_rmse_n / 1e3,
                p.validation_rmse_n / 1e3,
                p.baseline_validation_rmse_n / 1e3,
                p.weights
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
