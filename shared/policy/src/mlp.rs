//! A small fully connected network on candle (CPU, f32): tanh hidden layers, a linear
//! output, trained full-batch with AdamW on the mean squared error; weights initialised
//! from a seed so that training is reproducible.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};

use crate::PolicyError;

fn candle(e: candle_core::Error) -> PolicyError {
    PolicyError::Model(e.to_string())
}

/// The network: `layers[i]` = (weights in × out, bias 1 × out).
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<(Var, Var)>,
}

/// Rows of equal length as a tensor.
pub fn matrix(rows: &[Vec<f64>], cols: usize) -> Result<Tensor, PolicyError> {
    if let Some((i, row)) = rows.iter().enumerate().find(|(_, r)| r.len() != cols) {
        return Err(PolicyError::Shape(format!(
            "row {i} has {} values, expected {cols}",
            row.len()
        )));
    }
    let data: Vec<f32> = rows.iter().flatten().map(|v| *v as f32).collect();
    Tensor::from_vec(data, (rows.len(), cols), &Device::Cpu).map_err(candle)
}

impl Mlp {
    /// Layer sizes `sizes` (input, hidden…, output), Xavier-uniform weights from `seed`,
    /// zero biases.
    pub fn new(sizes: &[usize], seed: u64) -> Result<Self, PolicyError> {
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(PolicyError::Shape(format!("layer sizes {sizes:?}")));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut layers = Vec::new();
        for pair in sizes.windows(2) {
            let (fan_in, fan_out) = (pair[0], pair[1]);
            let limit = (6.0 / (fan_in + fan_out) as f64).sqrt();
            let uniform =
                Uniform::new(-limit, limit).map_err(|e| PolicyError::Model(e.to_string()))?;
            let w: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| uniform.sample(&mut rng) as f32)
                .collect();
            let w = Tensor::from_vec(w, (fan_in, fan_out), &Device::Cpu).map_err(candle)?;
            let b = Tensor::zeros((1, fan_out), DType::F32, &Device::Cpu).map_err(candle)?;
            layers.push((
                Var::from_tensor(&w).map_err(candle)?,
                Var::from_tensor(&b).map_err(candle)?,
            ));
        }
        Ok(Self { layers })
    }

    /// Layer sizes (input, hidden…, output).
    pub fn sizes(&self) -> Vec<usize> {
        let mut sizes: Vec<usize> = self.layers.iter().map(|(w, _)| w.dims()[0]).collect();
        if let Some((w, _)) = self.layers.last() {
            sizes.push(w.dims()[1]);
        }
        sizes
    }

    /// The network's output for the rows of `x`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        let mut h = x.clone();
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = h
                .matmul(w.as_tensor())
                .and_then(|t| t.broadcast_add(b.as_tensor()))
                .map_err(candle)?;
            if i + 1 < self.layers.len() {
                h = h.tanh().map_err(candle)?;
            }
        }
        Ok(h)
    }

    /// Mean squared error of the output on `x` against `y`.
    pub fn loss(&self, x: &Tensor, y: &Tensor) -> Result<f64, PolicyError> {
        let loss = mse(&self.forward(x)?, y)?;
        Ok(loss.to_scalar::<f32>().map_err(candle)? as f64)
    }

    /// One output row for one input row.
    pub fn predict(&self, input: &[f64]) -> Result<Vec<f64>, PolicyError> {
        let x = matrix(&[input.to_vec()], input.len())?;
        let y = self.forward(&x)?;
        let rows = y.to_vec2::<f32>().map_err(candle)?;
        Ok(rows
            .into_iter()
            .next()
            .unwrap_or_default()
            .into_iter()
            .map(f64::from)
            .collect())
    }

    /// Trains on (`x`, `y`) for `epochs` full-batch AdamW steps; `progress(epoch, train
    /// loss)` is called every `every` epochs and at the end.
    pub fn train(
        &mut self,
        x: &Tensor,
        y: &Tensor,
        settings: &TrainSettings,
        mut progress: impl FnMut(usize, f64),
    ) -> Result<f64, PolicyError> {
        let vars: Vec<Var> = self
            .layers
            .iter()
            .flat_map(|(w, b)| [w.clone(), b.clone()])
            .collect();
        let mut optimiser = AdamW::new(
            vars,
            ParamsAdamW {
                lr: settings.learning_rate,
                weight_decay: settings.weight_decay,
                ..Default::default()
            },
        )
        .map_err(candle)?;
        let mut last = f64::NAN;
        let mut rng = ChaCha8Rng::seed_from_u64(settings.noise_seed);
        let noise = Normal::new(0.0, settings.input_noise_sd.max(0.0))
            .map_err(|e| PolicyError::Model(e.to_string()))?;
        for epoch in 1..=settings.epochs {
            // Jittered inputs (a smoothness prior: the mapping between the terrains seen
            // must not bend more than the noise allows).
            let input = if settings.input_noise_sd > 0.0 {
                let jitter: Vec<f32> = (0..x.elem_count())
                    .map(|_| noise.sample(&mut rng) as f32)
                    .collect();
                let jitter = Tensor::from_vec(jitter, x.dims(), &Device::Cpu).map_err(candle)?;
                x.add(&jitter).map_err(candle)?
            } else {
                x.clone()
            };
            let loss = mse(&self.forward(&input)?, y)?;
            optimiser.backward_step(&loss).map_err(candle)?;
            if epoch % settings.report_every.max(1) == 0 || epoch == settings.epochs {
                last = loss.to_scalar::<f32>().map_err(candle)? as f64;
                if !last.is_finite() {
                    return Err(PolicyError::Model(format!(
                        "training diverged at epoch {epoch}"
                    )));
                }
                progress(epoch, last);
            }
        }
        Ok(last)
    }

    /// Writes the weights as safetensors (`layer{i}.weight`, `layer{i}.bias`).
    pub fn save(&self, path: &Path) -> Result<(), PolicyError> {
        let mut tensors = HashMap::new();
        for (i, (w, b)) in self.layers.iter().enumerate() {
            tensors.insert(format!("layer{i}.weight"), w.as_tensor().clone());
            tensors.insert(format!("layer{i}.bias"), b.as_tensor().clone());
        }
        crate::write_whole(path, |tmp| {
            candle_core::safetensors::save(&tensors, tmp)
                .map_err(|e| PolicyError::Model(format!("writing {}: {e}", path.display())))
        })
    }

    /// Reads weights written by [`Mlp::save`], checked against the layer `sizes`.
    pub fn load(path: &Path, sizes: &[usize]) -> Result<Self, PolicyError> {
        let mut tensors = candle_core::safetensors::load(path, &Device::Cpu)
            .map_err(|e| PolicyError::Model(format!("reading {}: {e}", path.display())))?;
        let mut layers = Vec::new();
        for (i, pair) in sizes.windows(2).enumerate() {
            let mut take = |name: String, shape: (usize, usize)| -> Result<Var, PolicyError> {
                let t = tensors.remove(&name).ok_or_else(|| {
                    PolicyError::Shape(format!("{}: no tensor {name}", path.display()))
                })?;
                if t.dims() != [shape.0, shape.1] {
                    return Err(PolicyError::Shape(format!(
                        "{}: {name} is {:?}, the model card says {:?}",
                        path.display(),
                        t.dims(),
                        [shape.0, shape.1]
                    )));
                }
                let t = t.to_dtype(DType::F32).map_err(candle)?;
                Var::from_tensor(&t).map_err(candle)
            };
            let w = take(format!("layer{i}.weight"), (pair[0], pair[1]))?;
            let b = take(format!("layer{i}.bias"), (1, pair[1]))?;
            layers.push((w, b));
        }
        if let Some(extra) = tensors.keys().next() {
            return Err(PolicyError::Shape(format!(
                "{}: tensor {extra} is not in the model card's {} layers",
                path.display(),
                sizes.len() - 1
            )));
        }
        Ok(Self { layers })
    }
}

fn mse(prediction: &Tensor, y: &Tensor) -> Result<Tensor, PolicyError> {
    prediction
        .sub(y)
        .and_then(|d| d.sqr())
        .and_then(|d| d.mean_all())
        .map_err(candle)
}

/// How to train.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainSettings {
    /// Full-batch steps.
    pub epochs: usize,
    /// AdamW step size.
    pub learning_rate: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// Progress every this many epochs.
    pub report_every: usize,
    /// Standard deviation of the noise added to the (normalised) inputs each epoch.
    pub input_noise_sd: f64,
    /// Seeds that noise.
    pub noise_seed: u64,
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn line_data() -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        let x: Vec<Vec<f64>> = (0..50).map(|i| vec![i as f64 / 25.0 - 1.0]).collect();
        let y: Vec<Vec<f64>> = x
            .iter()
            .map(|v| vec![0.8 * v[0] - 0.3, v[0] * v[0]])
            .collect();
        (x, y)
    }

    fn settings(epochs: usize) -> TrainSettings {
        TrainSettings {
            epochs,
            learning_rate: 1e-2,
            weight_decay: 0.0,
            report_every: 100,
            input_noise_sd: 0.0,
            noise_seed: 0,
        }
    }

    #[test]
    fn training_fits_a_smooth_function_and_is_reproducible() {
        let (x, y) = line_data();
        let (tx, ty) = (matrix(&x, 1).unwrap(), matrix(&y, 2).unwrap());
        let mut a = Mlp::new(&[1, 16, 2], 3).unwrap();
        let before = a.loss(&tx, &ty).unwrap();
        let after = a.train(&tx, &ty, &settings(800), |_, _| {}).unwrap();
        assert!(after < 0.01 * before.max(0.1), "{before} → {after}");
        let mut b = Mlp::new(&[1, 16, 2], 3).unwrap();
        let again = b.train(&tx, &ty, &settings(800), |_, _| {}).unwrap();
        assert_eq!(after, again, "same seed, same data: same loss");
    }

    #[test]
    fn saved_weights_load_back_and_a_wrong_shape_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        let net = Mlp::new(&[2, 8, 3], 1).unwrap();
        net.save(&path).unwrap();
        let back = Mlp::load(&path, &[2, 8, 3]).unwrap();
        assert_eq!(
            net.predict(&[0.3, -0.2]).unwrap(),
            back.predict(&[0.3, -0.2]).unwrap()
        );
        let err = Mlp::load(&path, &[2, 9, 3]).unwrap_err().to_string();
        assert!(
            err.contains("layer0.weight") && err.contains("[2, 9]"),
            "{err}"
        );
        let err = Mlp::load(&path, &[2, 8, 3, 1]).unwrap_err().to_string();
        assert!(err.contains("no tensor layer2.weight"), "{err}");
        std::fs::write(&path, b"not safetensors").unwrap();
        assert!(Mlp::load(&path, &[2, 8, 3]).is_err());
    }
}
