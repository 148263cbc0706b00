//! The learned planner's model (thesis §3.2, DESIGN §7): an MLP from the LiDAR terrain
//! features to the next digging cycle as DMP parameters — where the tip meets the
//! ground, the bucket angle there, the goal relative to the start and the basis weights
//! of x, z and φ — trained by behaviour cloning on operator cycles.
//!
//! A model is two files: the weights (safetensors) and a TOML card next to them with the
//! layer sizes, the input and output normalisation, the feature definitions, the DMP
//! settings the weights belong to and how it was trained. Loading checks that they
//! agree, and [`Policy::check_dmp`] that the planner's DMP settings are the same.
//!
//! A model may carry a second, smaller network trained with it on the same cycles (issue
//! 14): the force pattern the plan is to be dug with — the experts' tip force over the
//! normalised cut for the terrain the features describe — and their spread around it.
//! Its weights are a file of their own, named by the card's `[pattern]` section.

pub mod mlp;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use mlp::{Mlp, TrainSettings, matrix};

/// Why a model cannot be made, loaded or used.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// Sizes that do not match (the text says which).
    #[error("{0}")]
    Shape(String),
    /// The model card (file and reason).
    #[error("{0}")]
    Card(String),
    /// candle failed.
    #[error("model: {0}")]
    Model(String),
}

/// The features the model reads, in order (exc-terrain's fit of the digging strip).
pub const INPUTS: [&str; 2] = ["slope_rad", "max_depth_m"];

/// The ground the features describe: z = a x + b + A exp(−(x − μ)² / 2σ²).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Surface {
    /// Line slope a.
    pub line_slope: f64,
    /// Line offset b (m).
    pub line_offset_m: f64,
    /// Gaussian amplitude A (m).
    pub amplitude_m: f64,
    /// Gaussian centre μ (m).
    pub center_m: f64,
    /// Gaussian width σ (m).
    pub sigma_m: f64,
}

impl Surface {
    /// The fitted ground height at `x_m`.
    pub fn z_at(&self, x_m: f64) -> f64 {
        let u = (x_m - self.center_m) / self.sigma_m;
        self.line_slope * x_m + self.line_offset_m + self.amplitude_m * (-0.5 * u * u).exp()
    }
}

/// One cycle as the model outputs it (denormalised).
#[derive(Debug, Clone, PartialEq)]
pub struct CycleParameters {
    /// Where the tip meets the ground, forward of the boom foot (m).
    pub start_x_m: f64,
    /// The start's height above the fitted ground there (m; ≈ 0: the cycle starts at
    /// contact).
    pub start_height_m: f64,
    /// Bucket angle φ at the start (rad).
    pub start_phi_rad: f64,
    /// Goal − start of x (m), z (m) and φ (rad).
    pub goal_minus_start: [f64; 3],
    /// The forcing amplitudes of x, z and φ: each basis weight times its dimension's
    /// amplitude a = g − y0 (or the DMP's floor; the forcing term is ψ̄(s)·w·s·a). Learned instead of the
    /// weights themselves, which grow without bound where a dimension hardly moves
    /// (z on a gentle slope) and would swamp the loss.
    pub forcing: [Vec<f64>; 3],
}

impl CycleParameters {
    /// Output values: 6 + 3 × basis.
    pub fn len(basis: usize) -> usize {
        6 + 3 * basis
    }

    /// As the model's output vector.
    pub fn to_vector(&self) -> Vec<f64> {
        let mut v = vec![self.start_x_m, self.start_height_m, self.start_phi_rad];
        v.extend(self.goal_minus_start);
        for f in &self.forcing {
            v.extend(f);
        }
        v
    }

    /// From an output vector of `basis` weights per dimension.
    pub fn from_vector(v: &[f64], basis: usize) -> Result<Self, PolicyError> {
        if v.len() != Self::len(basis) {
            return Err(PolicyError::Shape(format!(
                "an output of {} values, expected 6 + 3 × {basis}",
                v.len()
            )));
        }
        let w = |d: usize| v[6 + d * basis..6 + (d + 1) * basis].to_vec();
        Ok(Self {
            start_x_m: v[0],
            start_height_m: v[1],
            start_phi_rad: v[2],
            goal_minus_start: [v[3], v[4], v[5]],
            forcing: [w(0), w(1), w(2)],
        })
    }
}

/// Mean and standard deviation per column.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    /// Column means.
    pub mean: Vec<f64>,
    /// Column standard deviations (a constant column gets 1).
    pub sd: Vec<f64>,
}

impl Normalisation {
    /// Of the rows (all of one length, at least one).
    pub fn of(rows: &[Vec<f64>]) -> Result<Self, PolicyError> {
        let cols = rows
            .first()
            .map(|r| r.len())
            .ok_or_else(|| PolicyError::Shape("no rows to normalise".into()))?;
        let n = rows.len() as f64;
        let mean: Vec<f64> = (0..cols)
            .map(|c| rows.iter().map(|r| r[c]).sum::<f64>() / n)
            .collect();
        let sd = (0..cols)
            .map(|c| {
                let var = rows.iter().map(|r| (r[c] - mean[c]).powi(2)).sum::<f64>() / n;
                if var.sqrt() > 1e-9 { var.sqrt() } else { 1.0 }
            })
            .collect();
        Ok(Self { mean, sd })
    }

    /// `row` normalised.
    pub fn apply(&self, row: &[f64]) -> Vec<f64> {
        row.iter()
            .zip(self.mean.iter().zip(&self.sd))
            .map(|(v, (m, s))| (v - m) / s)
            .collect()
    }

    /// `row` back from normalised.
    pub fn invert(&self, row: &[f64]) -> Vec<f64> {
        row.iter()
            .zip(self.mean.iter().zip(&self.sd))
            .map(|(v, (m, s))| v * s + m)
            .collect()
    }

    fn check(&self, what: &str, len: usize) -> Result<(), String> {
        if self.mean.len() != len || self.sd.len() != len {
            return Err(format!(
                "{what} normalisation has {} means and {} sds; the network has {len} {what}s",
                self.mean.len(),
                self.sd.len()
            ));
        }
        if let Some(i) = (0..len)
            .find(|&i| !(self.mean[i].is_finite() && self.sd[i].is_finite() && self.sd[i] > 0.0))
        {
            return Err(format!(
                "{what} normalisation column {i}: mean {} sd {} (finite, sd > 0)",
                self.mean[i], self.sd[i]
            ));
        }
        Ok(())
    }
}

/// The DMP settings the weights were fitted with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpCard {
    /// τ (s).
    pub tau_s: f64,
    /// Basis functions per dimension.
    pub basis: usize,
    /// Canonical decay α_s.
    pub alpha_s: f64,
}

/// How the model was trained and how well it did.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingCard {
    /// Seed of the initial weights.
    pub seed: u64,
    /// Full-batch AdamW epochs.
    pub epochs: usize,
    /// Step size.
    pub learning_rate: f64,
    /// Terrains the model was trained on.
    pub train_terrains: Vec<String>,
    /// Held-out terrains it was validated on.
    pub validation_terrains: Vec<String>,
    /// Training cycles.
    pub train_samples: usize,
    /// Validation cycles.
    pub validation_samples: usize,
    /// Final training loss (MSE of the normalised outputs).
    pub train_loss: f64,
    /// Validation loss (same units; 1 ≈ predicting the training mean).
    pub validation_loss: f64,
    /// RMS tip-position error (m) of the planned path against the held-out cycles.
    pub validation_path_rmse_m: f64,
    /// The same for the mean training cycle, the baseline that ignores the terrain.
    pub baseline_path_rmse_m: f64,
}

/// The force-pattern network of a model (issue 14): the same inputs (normalised as the
/// card's `input`) → the experts' estimated tip force at `samples` times `step_s` apart
/// over the normalised cut from ground contact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatternCard {
    /// What the network is.
    pub description: String,
    /// Its weights file, relative to the card.
    pub weights: String,
    /// Layer sizes: inputs, hidden…, one output per pattern sample.
    pub layers: Vec<usize>,
    /// Time between pattern samples (s).
    pub step_s: f64,
    /// Output normalisation (N per sample).
    pub output: Normalisation,
    /// The experts' spread around the prediction at each sample (N): the RMS residual of
    /// the training cycles' force.
    pub sd_n: Vec<f64>,
    /// Seed of the initial weights.
    pub seed: u64,
    /// Final training loss (MSE of the normalised outputs).
    pub train_loss: f64,
    /// RMS (N) over the training cycles and samples of prediction − the cycle's force.
    pub train_rmse_n: f64,
    /// The same on the held-out terrains.
    pub validation_rmse_n: f64,
    /// The same for the single mean pattern of the training cycles (the thesis's), the
    /// baseline that ignores the terrain.
    pub baseline_validation_rmse_n: f64,
}

/// The TOML card next to the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelCard {
    /// What the model is.
    pub description: String,
    /// What data it was trained on (said plainly: simulated or real operators).
    pub trained_on: String,
    /// The weights file, relative to the card.
    pub weights: String,
    /// Layer sizes: inputs, hidden…, outputs.
    pub layers: Vec<usize>,
    /// Input names, in order (see [`INPUTS`]).
    pub inputs: Vec<String>,
    /// Input normalisation.
    pub input: Normalisation,
    /// Output normalisation (layout: [`CycleParameters::to_vector`]).
    pub output: Normalisation,
    /// The DMP settings.
    pub dmp: DmpCard,
    /// Training record.
    pub training: TrainingCard,
    /// The force-pattern network, when the model has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pattern: Option<PatternCard>,
}

/// A loaded model.
#[derive(Debug, Clone)]
pub struct Policy {
    /// Its card.
    pub card: ModelCard,
    mlp: Mlp,
    pattern: Option<Mlp>,
}

/// A force pattern as the model predicts it: (time after contact s, mean N, sd N).
pub type PredictedPattern = Vec<(f64, f64, f64)>;

/// The most pattern samples a model may predict (exc-messages `PATTERN_MAX_SAMPLES`: a
/// plan carries them).
pub const PATTERN_MAX_SAMPLES: usize = 256;

impl Policy {
    /// A policy of a trained network and its card.
    pub fn new(card: ModelCard, mlp: Mlp) -> Result<Self, PolicyError> {
        Self::check_card(&card).map_err(PolicyError::Card)?;
        if mlp.sizes() != card.layers {
            return Err(PolicyError::Shape(format!(
                "the network's layers {:?} are not the card's {:?}",
                mlp.sizes(),
                card.layers
            )));
        }
        if card.pattern.is_some() {
            return Err(PolicyError::Card(
                "the card has a [pattern] section but no pattern network was given".into(),
            ));
        }
        Ok(Self {
            card,
            mlp,
            pattern: None,
        })
    }

    /// The same model with the force-pattern network `mlp` described by `card`.
    pub fn with_pattern(mut self, card: PatternCard, mlp: Mlp) -> Result<Self, PolicyError> {
        check_pattern_card(&card, self.card.layers[0]).map_err(PolicyError::Card)?;
        if mlp.sizes() != card.layers {
            return Err(PolicyError::Shape(format!(
                "the pattern network's layers {:?} are not the card's {:?}",
                mlp.sizes(),
                card.layers
            )));
        }
        self.card.pattern = Some(card);
        self.pattern = Some(mlp);
        Ok(self)
    }

    fn check_card(card: &ModelCard) -> Result<(), String> {
        let (Some(first), Some(last)) = (card.layers.first(), card.layers.last()) else {
            return Err("no layers".into());
        };
        // The training record is only a record, but a card that holds NaN or a negative
        // loss was not written by `exc train`.
        let t = &card.training;
        for (key, value) in [
            ("training.learning_rate", t.learning_rate),
            ("training.train_loss", t.train_loss),
            ("training.validation_loss", t.validation_loss),
            ("training.validation_path_rmse_m", t.validation_path_rmse_m),
            ("training.baseline_path_rmse_m", t.baseline_path_rmse_m),
        ] {
            if !(value.is_finite() && (0.0..1e6).contains(&value)) {
                return Err(format!("`{key}` = {value}: must be finite, in [0, 1e6)"));
            }
        }
        for (key, value) in [
            ("training.epochs", t.epochs),
            ("training.train_samples", t.train_samples),
            ("training.validation_samples", t.validation_samples),
        ] {
            if value > 1_000_000_000 {
                return Err(format!(
                    "`{key}` = {value}: more than exc train ever records"
                ));
            }
        }
        // A plan carries at most 64 basis weights per dimension (exc-messages
        // `DMP_MAX_BASIS`); the output size is computed from it.
        if !(2..=64).contains(&card.dmp.basis) {
            return Err(format!(
                "`dmp.basis` = {}: must be in 2..=64 (config/dmp.toml's range)",
                card.dmp.basis
            ));
        }
        if card.layers.iter().any(|&n| n == 0 || n > 1 << 16) {
            return Err(format!("layers {:?}: sizes in 1..=65536", card.layers));
        }
        if card.layers.len() < 2 {
            return Err(format!(
                "layers {:?}: needs inputs and outputs",
                card.layers
            ));
        }
        if card.inputs != INPUTS {
            return Err(format!(
                "inputs {:?}: this planner computes {:?}",
                card.inputs, INPUTS
            ));
        }
        if *first != INPUTS.len() {
            return Err(format!(
                "{first} inputs in `layers`, {} features",
                INPUTS.len()
            ));
        }
        if *last != CycleParameters::len(card.dmp.basis) {
            return Err(format!(
                "{last} outputs in `layers`; dmp.basis = {} needs 6 + 3 × basis = {}",
                card.dmp.basis,
                CycleParameters::len(card.dmp.basis)
            ));
        }
        card.input.check("input", *first)?;
        card.output.check("output", *last)?;
        if let Some(p) = &card.pattern {
            check_pattern_card(p, *first).map_err(|e| format!("[pattern]: {e}"))?;
        }
        Ok(())
    }

    /// Reads the card at `path` and the weights it names, checking that they agree.
    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| PolicyError::Card(format!("cannot read {origin}: {e}")))?;
        let card: ModelCard =
            toml::from_str(&text).map_err(|e| PolicyError::Card(format!("{origin}: {e}")))?;
        Self::check_card(&card).map_err(|e| PolicyError::Card(format!("{origin}: {e}")))?;
        let weights = weights_path(path, &card.weights);
        let mlp = Mlp::load(&weights, &card.layers)?;
        let pattern = match &card.pattern {
            Some(p) => Some(Mlp::load(&weights_path(path, &p.weights), &p.layers)?),
            None => None,
        };
        Ok(Self { card, mlp, pattern })
    }

    /// Writes the card to `path` and the weights next to it, as the card names them.
    pub fn save(&self, path: &Path) -> Result<(), PolicyError> {
        self.mlp.save(&weights_path(path, &self.card.weights))?;
        if let (Some(card), Some(mlp)) = (&self.card.pattern, &self.pattern) {
            if card.weights == self.card.weights {
                return Err(PolicyError::Card(format!(
                    "the pattern network's weights file `{}` is the trajectory's",
                    card.weights
                )));
            }
            mlp.save(&weights_path(path, &card.weights))?;
        }
        let text = toml::to_string(&self.card).map_err(|e| PolicyError::Card(e.to_string()))?;
        let header = "# The learned planner's model card (exc train): layer sizes, normalisation,\n\
                      # the DMP settings and the training record. The weights are in the\n\
                      # safetensors file named below.\n";
        write_whole(path, |tmp| {
            std::fs::write(tmp, format!("{header}{text}"))
                .map_err(|e| PolicyError::Card(format!("writing {}: {e}", path.display())))
        })
    }

    /// The planner's DMP settings must be the ones the weights were fitted with.
    pub fn check_dmp(&self, tau_s: f64, basis: usize, alpha_s: f64) -> Result<(), PolicyError> {
        let d = &self.card.dmp;
        // (Written so that NaN on either side is a mismatch.)
        let same = |a: f64, b: f64| (a - b).abs() <= 1e-9;
        if !same(d.tau_s, tau_s) || d.basis != basis || !same(d.alpha_s, alpha_s) {
            return Err(PolicyError::Card(format!(
                "the model was trained for τ = {} s, basis = {}, α_s = {}; config/dmp.toml has τ = {tau_s} s, basis = {basis}, α_s = {alpha_s}",
                d.tau_s, d.basis, d.alpha_s
            )));
        }
        Ok(())
    }

    /// The cycle for the features `input` (in [`INPUTS`] order).
    pub fn predict(&self, input: &[f64]) -> Result<CycleParameters, PolicyError> {
        if input.len() != INPUTS.len() || input.iter().any(|v| !v.is_finite()) {
            return Err(PolicyError::Shape(format!(
                "features {input:?}: {} finite values expected",
                INPUTS.len()
            )));
        }
        let out = self.mlp.predict(&self.card.input.apply(input))?;
        CycleParameters::from_vector(&self.card.output.invert(&out), self.card.dmp.basis)
    }

    /// The force pattern for the features `input`, when the model has a pattern network:
    /// the predicted mean (never below 0: a force magnitude) and the experts' spread.
    pub fn predict_pattern(&self, input: &[f64]) -> Result<Option<PredictedPattern>, PolicyError> {
        let (Some(card), Some(mlp)) = (&self.card.pattern, &self.pattern) else {
            return Ok(None);
        };
        if input.len() != INPUTS.len() || input.iter().any(|v| !v.is_finite()) {
            return Err(PolicyError::Shape(format!(
                "features {input:?}: {} finite values expected",
                INPUTS.len()
            )));
        }
        let mean = card
            .output
            .invert(&mlp.predict(&self.card.input.apply(input))?);
        Ok(Some(
            mean.iter()
                .zip(&card.sd_n)
                .enumerate()
                .map(|(k, (m, sd))| (k as f64 * card.step_s, m.max(0.0), *sd))
                .collect(),
        ))
    }
}

fn check_pattern_card(card: &PatternCard, inputs: usize) -> Result<(), String> {
    let (Some(first), Some(last)) = (card.layers.first(), card.layers.last()) else {
        return Err("no layers".into());
    };
    if card.layers.len() < 2 || card.layers.iter().any(|&n| n == 0 || n > 1 << 16) {
        return Err(format!(
            "layers {:?}: inputs and outputs, sizes in 1..=65536",
            card.layers
        ));
    }
    if *first != inputs {
        return Err(format!(
            "{first} inputs; the trajectory network has {inputs}"
        ));
    }
    if !(2..=PATTERN_MAX_SAMPLES).contains(last) {
        return Err(format!(
            "{last} pattern samples: 2..={PATTERN_MAX_SAMPLES} (a plan carries at most {PATTERN_MAX_SAMPLES})"
        ));
    }
    if !(card.step_s.is_finite() && card.step_s > 0.0 && card.step_s * (*last - 1) as f64 <= 100.0)
    {
        return Err(format!(
            "`step_s` = {}: positive, the pattern at most 100 s long (config/dmp.toml's τ range)",
            card.step_s
        ));
    }
    card.output.check("output", *last)?;
    if card.sd_n.len() != *last || card.sd_n.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(format!(
            "`sd_n`: {} values, finite and ≥ 0, one per output ({last})",
            card.sd_n.len()
        ));
    }
    // A record, but one `exc train` could have written: a normalised loss below 1e6 (as
    // the trajectory's), forces below 10 MN (exc-modulator's largest pattern force).
    for (key, value, below) in [
        ("train_loss", card.train_loss, 1e6),
        ("train_rmse_n", card.train_rmse_n, 1e7),
        ("validation_rmse_n", card.validation_rmse_n, 1e7),
        (
            "baseline_validation_rmse_n",
            card.baseline_validation_rmse_n,
            1e7,
        ),
    ] {
        if !(value.is_finite() && (0.0..below).contains(&value)) {
            return Err(format!(
                "`{key}` = {value}: must be finite, in [0, {below:e})"
            ));
        }
    }
    if let Some(v) = card.sd_n.iter().find(|v| **v >= 1e7) {
        return Err(format!("`sd_n` holds {v}: a spread below 10 MN"));
    }
    Ok(())
}

fn weights_path(card: &Path, weights: &str) -> PathBuf {
    card.parent().unwrap_or(Path::new(".")).join(weights)
}

/// Writes `path` whole or not at all: `write` fills a temporary file beside it, which is
/// renamed over `path` only when complete (a failed or interrupted training leaves an
/// existing model as it was).
pub(crate) fn write_whole(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), PolicyError>,
) -> Result<(), PolicyError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.partial", std::process::id()));
    let result = write(&tmp).and_then(|()| {
        std::fs::rename(&tmp, path).map_err(|e| {
            PolicyError::Card(format!(
                "cannot move the new {} into place: {e}",
                path.display()
            ))
        })
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn card(basis: usize) -> ModelCard {
        let outputs = CycleParameters::len(basis);
        ModelCard {
            description: "test".into(),
            trained_on: "nothing".into(),
            weights: "w.safetensors".into(),
            layers: vec![2, 4, outputs],
            inputs: INPUTS.iter().map(|s| s.to_string()).collect(),
            input: Normalisation {
                mean: vec![0.0; 2],
                sd: vec![1.0; 2],
            },
            output: Normalisation {
                mean: vec![0.5; outputs],
                sd: vec![2.0; outputs],
            },
            dmp: DmpCard {
                tau_s: 6.5,
                basis,
                alpha_s: 4.6,
            },
            training: TrainingCard::default(),
            pattern: None,
        }
    }

    fn pattern_card(samples: usize) -> PatternCard {
        PatternCard {
            description: "test".into(),
            weights: "p.safetensors".into(),
            layers: vec![2, 3, samples],
            step_s: 0.5,
            output: Normalisation {
                mean: vec![50e3; samples],
                sd: vec![10e3; samples],
            },
            sd_n: vec![15e3; samples],
            seed: 2,
            train_loss: 0.1,
            train_rmse_n: 1.0,
            validation_rmse_n: 2.0,
            baseline_validation_rmse_n: 3.0,
        }
    }

    #[test]
    fn a_pattern_network_is_saved_loaded_and_checked_with_its_model() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.toml");
        let plain = Policy::new(card(3), Mlp::new(&[2, 4, 15], 9).unwrap()).unwrap();
        assert_eq!(plain.predict_pattern(&[0.2, -0.1]).unwrap(), None);
        let policy = plain
            .with_pattern(pattern_card(5), Mlp::new(&[2, 3, 5], 4).unwrap())
            .unwrap();
        policy.save(&path).unwrap();
        let back = Policy::load(&path).unwrap();
        let (a, b) = (
            policy.predict_pattern(&[0.2, -0.1]).unwrap().unwrap(),
            back.predict_pattern(&[0.2, -0.1]).unwrap().unwrap(),
        );
        assert_eq!(a, b);
        assert_eq!(a.len(), 5);
        assert_eq!(a[4].0, 2.0);
        assert!(a.iter().all(|(_, m, sd)| *m >= 0.0 && *sd == 15e3));
        assert!(policy.predict_pattern(&[f64::NAN, 0.0]).is_err());
        // A spread per sample that does not match the outputs is refused at load.
        let text = std::fs::read_to_string(&path).unwrap();
        let bad = text.replacen("sd_n = [15000.0, ", "sd_n = [", 1);
        assert_ne!(bad, text);
        std::fs::write(&path, bad).unwrap();
        let err = Policy::load(&path).unwrap_err().to_string();
        assert!(err.contains("[pattern]") && err.contains("sd_n"), "{err}");
        // More samples than a plan carries.
        let mut big = pattern_card(PATTERN_MAX_SAMPLES + 1);
        big.layers = vec![2, 3, PATTERN_MAX_SAMPLES + 1];
        let plain = Policy::new(card(3), Mlp::new(&[2, 4, 15], 9).unwrap()).unwrap();
        assert!(
            plain
                .with_pattern(big, Mlp::new(&[2, 3, PATTERN_MAX_SAMPLES + 1], 4).unwrap())
                .is_err()
        );
    }

    #[test]
    fn a_saved_model_loads_and_predicts_the_same() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.toml");
        let policy = Policy::new(card(3), Mlp::new(&[2, 4, 15], 9).unwrap()).unwrap();
        policy.save(&path).unwrap();
        let back = Policy::load(&path).unwrap();
        let (a, b) = (
            policy.predict(&[0.2, -0.1]).unwrap(),
            back.predict(&[0.2, -0.1]).unwrap(),
        );
        assert_eq!(a, b);
        assert_eq!(a.forcing[2].len(), 3);
        assert!(back.check_dmp(6.5, 3, 4.6).is_ok());
        assert!(
            back.check_dmp(6.5, 30, 4.6)
                .unwrap_err()
                .to_string()
                .contains("basis = 30")
        );
        assert!(policy.predict(&[f64::NAN, 0.0]).is_err());
    }

    #[test]
    fn a_card_that_does_not_match_its_weights_is_refused_at_load() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.toml");
        Policy::new(card(3), Mlp::new(&[2, 4, 15], 9).unwrap())
            .unwrap()
            .save(&path)
            .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        // A hidden layer of another size than the weights.
        std::fs::write(
            &path,
            text.replace("layers = [2, 4, 15]", "layers = [2, 5, 15]"),
        )
        .unwrap();
        let err = Policy::load(&path).unwrap_err().to_string();
        assert!(err.contains("layer0.weight"), "{err}");
        // A normalisation of the wrong length.
        let mut bad = card(3);
        bad.output.sd.pop();
        assert!(
            Policy::new(bad, Mlp::new(&[2, 4, 15], 9).unwrap())
                .unwrap_err()
                .to_string()
                .contains("output normalisation")
        );
        // Outputs that do not fit the basis.
        let mut bad = card(3);
        bad.dmp.basis = 4;
        assert!(Policy::new(bad, Mlp::new(&[2, 4, 15], 9).unwrap()).is_err());
        // A zero sd.
        let mut bad = card(3);
        bad.input.sd[1] = 0.0;
        assert!(Policy::new(bad, Mlp::new(&[2, 4, 15], 9).unwrap()).is_err());
    }

    #[test]
    fn parameters_round_trip_through_the_output_vector() {
        let p = CycleParameters {
            start_x_m: 8.4,
            start_height_m: 0.01,
            start_phi_rad: -1.5,
            goal_minus_start: [-3.0, 0.5, -1.9],
            forcing: [vec![1.0, 2.0], vec![3.0, 4.0], vec![5.0, 6.0]],
        };
        assert_eq!(CycleParameters::from_vector(&p.to_vector(), 2).unwrap(), p);
        assert!(CycleParameters::from_vector(&p.to_vector(), 3).is_err());
        let flat = Surface {
            line_slope: 0.0,
            line_offset_m: -2.0,
            amplitude_m: -0.4,
            center_m: 7.0,
            sigma_m: 0.5,
        };
        assert!((flat.z_at(7.0) + 2.4).abs() < 1e-12 && (flat.z_at(20.0) + 2.0).abs() < 1e-9);
    }
}
