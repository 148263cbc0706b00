//! Behaviour cloning (thesis §3.2): the dataset's cycles as model inputs (terrain
//! features) and outputs (DMP parameters), training with a held-out set of terrains, and
//! the way back from the model's output to a nominal plan on the ground the LiDAR sees —
//! the planner's path and the evaluation's.

use exc_dmp::DmpConfig;
use exc_policy::{
    CycleParameters, DmpCard, Mlp, ModelCard, Normalisation, PatternCard, Policy, TrainSettings,
    TrainingCard, matrix,
};

use crate::LearnError;
use crate::dataset::{NORMALISED_S, Sample};
pub use exc_planning::path::{input_of_features, path_of, plan_of, surface_of};

/// The model's inputs for a sample (see [`exc_policy::INPUTS`]).
pub fn input_of(sample: &Sample) -> Vec<f64> {
    vec![sample.features.slope_rad, sample.features.max_depth_m]
}

/// A sample's cycle as the model's output.
pub fn parameters_of(sample: &Sample) -> CycleParameters {
    let [x, z, phi] = &sample.dmp;
    CycleParameters {
        start_x_m: x.start,
        start_height_m: z.start - sample.features.surface.z_at(x.start),
        start_phi_rad: phi.start,
        goal_minus_start: [x.goal - x.start, z.goal - z.start, phi.goal - phi.start],
        forcing: [x, z, phi].map(|d| {
            let a = exc_dmp::amplitude(d.start, d.goal);
            d.weights.iter().map(|w| w * a).collect()
        }),
    }
}

/// RMS distance (m) between two tip paths' (x, z) positions.
pub fn path_rmse_m(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let n = a.len().min(b.len()).max(1);
    let sum: f64 = a
        .iter()
        .zip(b)
        .map(|(p, q)| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2))
        .sum();
    (sum / n as f64).sqrt()
}

/// What to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainPlan {
    /// Samples of these terrains are held out for validation.
    pub validation_terrains: Vec<String>,
    /// Only these operators' cycles are imitated (the thesis clones its experts).
    pub operators: Vec<String>,
    /// Hidden layer sizes.
    pub hidden: Vec<usize>,
    /// Hidden layer sizes of the force-pattern network trained beside it (issue 14);
    /// empty: none.
    pub pattern_hidden: Vec<usize>,
    /// Seed of the initial weights.
    pub seed: u64,
    /// Optimiser settings.
    pub settings: TrainSettings,
}

/// Trains the model on `samples` (see [`TrainPlan`]); `progress(epoch, train loss)`.
pub fn train(
    samples: &[Sample],
    plan: &TrainPlan,
    dmp: &DmpConfig,
    mut progress: impl FnMut(usize, f64),
) -> Result<Policy, LearnError> {
    let model_error = |e: exc_policy::PolicyError| LearnError::Input(e.to_string());
    let mine: Vec<&Sample> = samples
        .iter()
        .filter(|s| plan.operators.contains(&s.operator))
        .collect();
    let (validation, training): (Vec<&Sample>, Vec<&Sample>) = mine
        .iter()
        .partition(|s| plan.validation_terrains.contains(&s.terrain));
    if training.len() < 10 {
        return Err(LearnError::Input(format!(
            "{} training cycles of {:?} outside the validation terrains {:?}: at least 10 needed",
            training.len(),
            plan.operators,
            plan.validation_terrains
        )));
    }
    if validation.is_empty() {
        return Err(LearnError::Input(format!(
            "no cycles of {:?} on the validation terrains {:?}",
            plan.operators, plan.validation_terrains
        )));
    }
    if let Some(bad) = mine
        .iter()
        .find(|s| s.dmp.iter().any(|d| d.weights.len() != dmp.basis))
    {
        return Err(LearnError::Input(format!(
            "a cycle of {} has {} weights per dimension; config/dmp.toml says basis = {}",
            bad.file,
            bad.dmp[0].weights.len(),
            dmp.basis
        )));
    }
    let inputs = |set: &[&Sample]| set.iter().map(|s| input_of(s)).collect::<Vec<_>>();
    let outputs = |set: &[&Sample]| {
        set.iter()
            .map(|s| parameters_of(s).to_vector())
            .collect::<Vec<_>>()
    };
    let (train_x, train_y) = (inputs(&training), outputs(&training));
    let (val_x, val_y) = (inputs(&validation), outputs(&validation));
    let input_norm = Normalisation::of(&train_x).map_err(model_error)?;
    let output_norm = Normalisation::of(&train_y).map_err(model_error)?;
    let norm =
        |rows: &[Vec<f64>], n: &Normalisation| rows.iter().map(|r| n.apply(r)).collect::<Vec<_>>();
    let (n_in, n_out) = (train_x[0].len(), train_y[0].len());
    let tx = matrix(&norm(&train_x, &input_norm), n_in).map_err(model_error)?;
    let ty = matrix(&norm(&train_y, &output_norm), n_out).map_err(model_error)?;
    let vx = matrix(&norm(&val_x, &input_norm), n_in).map_err(model_error)?;
    let vy = matrix(&norm(&val_y, &output_norm), n_out).map_err(model_error)?;

    let mut sizes = vec![n_in];
    sizes.extend(&plan.hidden);
    sizes.push(n_out);
    let mut mlp = Mlp::new(&sizes, plan.seed).map_err(model_error)?;
    let train_loss = mlp
        .train(&tx, &ty, &plan.settings, &mut progress)
        .map_err(model_error)?;
    let validation_loss = mlp.loss(&vx, &vy).map_err(model_error)?;

    let mut terrains: Vec<String> = training.iter().map(|s| s.terrain.clone()).collect();
    terrains.sort();
    terrains.dedup();
    let card = ModelCard {
        description: format!(
            "MLP {sizes:?} (tanh): terrain features (slope, max depth) → the digging cycle's DMP \
             (start on the ground, goal − start, {} weights per dimension), behaviour-cloned from \
             {:?} cycles",
            dmp.basis, plan.operators
        ),
        trained_on: String::new(),
        weights: String::new(),
        layers: sizes,
        inputs: exc_policy::INPUTS.iter().map(|s| s.to_string()).collect(),
        input: input_norm,
        output: output_norm.clone(),
        dmp: DmpCard {
            tau_s: dmp.tau_s,
            basis: dmp.basis,
            alpha_s: dmp.gains.alpha_s,
        },
        training: TrainingCard {
            seed: plan.seed,
            epochs: plan.settings.epochs,
            learning_rate: plan.settings.learning_rate,
            train_terrains: terrains,
            validation_terrains: plan.validation_terrains.clone(),
            train_samples: training.len(),
            validation_samples: validation.len(),
            train_loss,
            validation_loss,
            validation_path_rmse_m: 0.0,
            baseline_path_rmse_m: 0.0,
        },
        pattern: None,
    };
    let mut policy = Policy::new(card, mlp).map_err(model_error)?;

    // The held-out cycles against the paths the model plans for their terrain, and
    // against the mean training cycle put on the same ground.
    let mean = CycleParameters::from_vector(&output_norm.mean, dmp.basis).map_err(model_error)?;
    let (mut model_sq, mut baseline_sq) = (0.0, 0.0);
    for s in &validation {
        let planned = policy.predict(&input_of(s)).map_err(model_error)?;
        let surface = s.features.surface;
        model_sq += path_rmse_m(&path_of(&planned, &surface, dmp)?, &s.path).powi(2);
        baseline_sq += path_rmse_m(&path_of(&mean, &surface, dmp)?, &s.path).powi(2);
    }
    let n = validation.len() as f64;
    policy.card.training.validation_path_rmse_m = (model_sq / n).sqrt();
    policy.card.training.baseline_path_rmse_m = (baseline_sq / n).sqrt();
    if plan.pattern_hidden.is_empty() {
        return Ok(policy);
    }
    let input = policy.card.input.clone();
    let (card, mlp) = train_pattern(&training, &validation, &input, plan)?;
    policy.with_pattern(card, mlp).map_err(model_error)
}

/// The force-pattern network (issue 14): the same features → each cycle's estimated tip
/// force over the normalised cut, trained on the same cycles as the trajectory, with the
/// same optimiser settings (a seed of its own); the spread is the training cycles' RMS
/// residual at each sample.
fn train_pattern(
    training: &[&Sample],
    validation: &[&Sample],
    input_norm: &Normalisation,
    plan: &TrainPlan,
) -> Result<(PatternCard, Mlp), LearnError> {
    let model_error = |e: exc_policy::PolicyError| LearnError::Input(format!("pattern: {e}"));
    let samples = training[0].force_n.len();
    if !(2..=exc_policy::PATTERN_MAX_SAMPLES).contains(&samples) {
        return Err(LearnError::Input(format!(
            "{samples} force samples per cycle: 2..={} for a pattern",
            exc_policy::PATTERN_MAX_SAMPLES
        )));
    }
    if let Some(bad) = training
        .iter()
        .chain(validation)
        .find(|s| s.force_n.len() != samples || s.force_n.iter().any(|f| !f.is_finite()))
    {
        return Err(LearnError::Input(format!(
            "a cycle of {} has {} force samples (or a non-finite one); the others {samples}",
            bad.file,
            bad.force_n.len()
        )));
    }
    let forces = |set: &[&Sample]| set.iter().map(|s| s.force_n.clone()).collect::<Vec<_>>();
    let inputs = |set: &[&Sample]| {
        set.iter()
            .map(|s| input_norm.apply(&input_of(s)))
            .collect::<Vec<_>>()
    };
    let train_y = forces(training);
    let output = Normalisation::of(&train_y).map_err(model_error)?;
    let normalised: Vec<Vec<f64>> = train_y.iter().map(|r| output.apply(r)).collect();
    let n_in = input_norm.mean.len();
    let tx = matrix(&inputs(training), n_in).map_err(model_error)?;
    let ty = matrix(&normalised, samples).map_err(model_error)?;
    let mut sizes = vec![n_in];
    sizes.extend(&plan.pattern_hidden);
    sizes.push(samples);
    let seed = plan.seed.wrapping_add(1000);
    let mut mlp = Mlp::new(&sizes, seed).map_err(model_error)?;
    let settings = TrainSettings {
        noise_seed: plan.settings.noise_seed.wrapping_add(1000),
        ..plan.settings
    };
    let train_loss = mlp
        .train(&tx, &ty, &settings, |_, _| {})
        .map_err(model_error)?;
    let predict = |s: &Sample| -> Result<Vec<f64>, LearnError> {
        let out = mlp
            .predict(&input_norm.apply(&input_of(s)))
            .map_err(model_error)?;
        Ok(output
            .invert(&out)
            .into_iter()
            .map(|f| f.max(0.0))
            .collect())
    };
    // Residuals: per sample over the training cycles (the spread), and overall.
    let mut sq = vec![0.0; samples];
    for s in training {
        for (k, (p, f)) in predict(s)?.iter().zip(&s.force_n).enumerate() {
            sq[k] += (p - f).powi(2);
        }
    }
    let n = training.len() as f64;
    let sd_n: Vec<f64> = sq.iter().map(|v| (v / n).sqrt()).collect();
    let rms = |sum: f64, count: usize| (sum / (count * samples).max(1) as f64).sqrt();
    let train_rmse_n = rms(sq.iter().sum(), training.len());
    let (mut val_sq, mut base_sq) = (0.0, 0.0);
    for s in validation {
        for ((p, f), m) in predict(s)?.iter().zip(&s.force_n).zip(&output.mean) {
            val_sq += (p - f).powi(2);
            base_sq += (m - f).powi(2);
        }
    }
    let card = PatternCard {
        description: format!(
            "MLP {sizes:?} (tanh): terrain features → the experts' estimated tip force at {samples} \
             times over the normalised {NORMALISED_S} s cut from ground contact, trained with the \
             trajectory on the same cycles; sd_n: their RMS residual per sample"
        ),
        weights: String::new(),
        layers: sizes,
        step_s: NORMALISED_S / (samples - 1) as f64,
        output,
        sd_n,
        seed,
        train_loss,
        train_rmse_n,
        validation_rmse_n: rms(val_sq, validation.len()),
        baseline_validation_rmse_n: rms(base_sq, validation.len()),
    };
    Ok((card, mlp))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::dataset::PROFILE_SAMPLES;
    use crate::dataset::{DmpDim, SampleFeatures};
    use crate::operator::{CycleIntent, DigPath, Ground};
    use exc_messages::Header;
    use exc_policy::Surface;
    use exc_policy::TrainSettings;

    /// A cycle of the operator model on ground of `slope_deg` (from 4.5 m), normalised and
    /// encoded as the dataset encodes it, with exact features.
    pub(crate) fn sample_of_cut(
        dmp: &DmpConfig,
        intent: CycleIntent,
        slope_deg: f64,
        terrain: &str,
    ) -> Sample {
        let rise = slope_deg.to_radians().tan();
        let z: Vec<f64> = (0..300)
            .map(|k| -2.0 + (k as f64 * 0.05 - 4.5).max(0.0) * rise)
            .collect();
        let intent = CycleIntent {
            dig_s: 6.5,
            ..intent
        };
        let path = DigPath::new(intent, Ground::new(0.0, 0.05, z));
        let times: Vec<f64> = (0..=6500).map(|k| k as f64 * 1e-3).collect();
        let poses: Vec<[f64; 3]> = times
            .iter()
            .map(|t| {
                let p = path.pose(path.contact_s() + t, 0.0);
                [p.x_m, p.z_m, p.phi_rad]
            })
            .collect();
        let plan = exc_control::plan::imitate_plan(&times, &poses, dmp, 0.0, Header::default(), 0)
            .unwrap();
        // The line through the slope face (the features of a scan from 4.5 m on).
        let surface = Surface {
            line_slope: rise,
            line_offset_m: -2.0 - 4.5 * rise,
            amplitude_m: 0.0,
            center_m: 7.0,
            sigma_m: 1.0,
        };
        Sample {
            file: "test".into(),
            operator: "expert".into(),
            terrain: terrain.into(),
            source: "test".into(),
            start_s: 0.0,
            cycle_s: 6.5,
            payload_t: None,
            features: SampleFeatures {
                slope_rad: rise.atan(),
                max_depth_m: 0.0,
                line_offset_m: surface.line_offset_m,
                fit_rms_m: 0.0,
                surface,
            },
            start_joint_rad: [0.0; 3],
            dmp: plan.dims.map(|d| DmpDim {
                start: d.start,
                goal: d.goal,
                weights: d.weights.as_slice().to_vec(),
            }),
            path: (0..PROFILE_SAMPLES).map(|k| poses[k * 50]).collect(),
            force_n: vec![0.0; PROFILE_SAMPLES],
        }
    }

    fn flat_cut() -> CycleIntent {
        CycleIntent {
            entry_x_m: 8.4,
            depth_m: 0.45,
            length_m: 3.3,
            dig_s: 6.5,
        }
    }

    fn dmp() -> DmpConfig {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dmp.toml");
        DmpConfig::load(&path).unwrap()
    }

    #[test]
    fn a_cycle_encoded_as_model_outputs_plans_the_path_it_came_from() {
        let dmp = dmp();
        let sample = sample_of_cut(&dmp, flat_cut(), 0.0, "flat");
        let params = parameters_of(&sample);
        assert!(
            params.start_height_m.abs() < 1e-9,
            "{}",
            params.start_height_m
        );
        let back = CycleParameters::from_vector(&params.to_vector(), dmp.basis).unwrap();
        let path = path_of(&back, &sample.features.surface, &dmp).unwrap();
        let rmse = path_rmse_m(&path, &sample.path);
        // 30 basis functions over the template's kinks: a few centimetres.
        assert!(rmse < 0.06, "{rmse}");
        // The same cycle on ground 1 m higher is the same cut 1 m higher.
        let mut higher = sample.features.surface;
        higher.line_offset_m += 1.0;
        let lifted = path_of(&back, &higher, &dmp).unwrap();
        assert!(
            lifted
                .iter()
                .zip(&path)
                .all(|(a, b)| (a[1] - b[1] - 1.0).abs() < 1e-9)
        );
        let plan = plan_of(&back, &higher, 0.0, &dmp, Header::default(), 3).unwrap();
        assert!(plan.valid && plan.cycle == 3 && (plan.dims[1].start - (-1.0)).abs() < 1e-9);
    }

    /// The demonstrations' terrains: slope (degrees) and name.
    const TERRAINS: [(f64, &str); 4] = [
        (0.0, "flat"),
        (10.0, "slope-10"),
        (20.0, "slope-20"),
        (30.0, "slope-30"),
    ];

    #[test]
    fn training_interpolates_a_held_out_slope_better_than_the_mean_cycle() {
        use rand::SeedableRng;
        let dmp = dmp();
        let habits = crate::operator::OperatorClass::Expert.habits();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut samples = Vec::new();
        for (slope, name) in TERRAINS {
            for _ in 0..8 {
                let intent = CycleIntent::draw(&habits, &mut rng);
                samples.push(sample_of_cut(&dmp, intent, slope, name));
            }
        }
        let plan = TrainPlan {
            validation_terrains: vec!["slope-20".into()],
            operators: vec!["expert".into()],
            hidden: vec![32, 32],
            pattern_hidden: Vec::new(),
            seed: 1,
            settings: TrainSettings {
                epochs: 1500,
                learning_rate: 3e-3,
                weight_decay: 1e-4,
                report_every: 1,
                input_noise_sd: 0.5,
                noise_seed: 2,
            },
        };
        let mut losses = Vec::new();
        let policy = train(&samples, &plan, &dmp, |_, loss| losses.push(loss)).unwrap();
        let t = &policy.card.training;
        println!(
            "train {:.3} → {:.3}, validation {:.3}; held-out path RMSE {:.3} m, mean cycle {:.3} m",
            losses[0],
            t.train_loss,
            t.validation_loss,
            t.validation_path_rmse_m,
            t.baseline_path_rmse_m
        );
        assert_eq!((t.train_samples, t.validation_samples), (24, 8));
        assert!(t.train_loss < losses[0], "training lowers the loss");
        // Stated bounds: well below the mean's loss (≈ 1), and the planned paths on the
        // held-out slope within 0.25 m and a fifth better than the mean cycle's (the drawn
        // entries, depths and lengths alone spread the cycles by ≈ 0.14 m).
        assert!(t.validation_loss < 0.6, "{}", t.validation_loss);
        assert!(t.validation_path_rmse_m < 0.25, "{t:?}");
        assert!(
            t.validation_path_rmse_m < 0.8 * t.baseline_path_rmse_m,
            "{t:?}"
        );
    }

    #[test]
    fn the_learned_pattern_reproduces_the_experts_mean_pattern_of_each_terrain() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let dmp = dmp();
        let habits = crate::operator::OperatorClass::Expert.habits();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        // Each terrain its own force over the cut (a flat cut pulls hardest), each cycle
        // that shape scaled by a spread of 10 kN at its peak.
        let spread = Normal::new(0.0, 10e3).unwrap();
        let shape =
            |k: usize| (std::f64::consts::PI * k as f64 / (PROFILE_SAMPLES - 1) as f64).sin();
        let peak = |slope: f64| 140e3 - 2e3 * slope;
        let mut samples = Vec::new();
        for (slope, name) in TERRAINS {
            for _ in 0..10 {
                let mut s = sample_of_cut(&dmp, CycleIntent::draw(&habits, &mut rng), slope, name);
                let amplitude = peak(slope) + spread.sample(&mut rng);
                s.force_n = (0..PROFILE_SAMPLES).map(|k| amplitude * shape(k)).collect();
                samples.push(s);
            }
        }
        let plan = TrainPlan {
            validation_terrains: vec!["slope-20".into()],
            operators: vec!["expert".into()],
            hidden: vec![8],
            pattern_hidden: vec![16],
            seed: 1,
            settings: TrainSettings {
                epochs: 1500,
                learning_rate: 3e-3,
                weight_decay: 1e-4,
                report_every: 100,
                input_noise_sd: 0.5,
                noise_seed: 2,
            },
        };
        let policy = train(&samples, &plan, &dmp, |_, _| {}).unwrap();
        let card = policy.card.pattern.clone().unwrap();
        println!(
            "pattern: train RMSE {:.1} kN, held-out {:.1} kN (single mean pattern {:.1} kN)",
            card.train_rmse_n / 1e3,
            card.validation_rmse_n / 1e3,
            card.baseline_validation_rmse_n / 1e3
        );
        // On each training terrain the predicted pattern is the experts' mean pattern
        // there: within 6 kN RMS of it (that mean of 10 cycles is itself uncertain by
        // 10/√10 ≈ 3 kN at the peak, and the training's input noise smooths between
        // terrains), where adjacent terrains' means lie 14 kN RMS apart.
        for name in ["flat", "slope-10", "slope-30"] {
            let mine: Vec<&Sample> = samples.iter().filter(|s| s.terrain == name).collect();
            let experts = crate::dataset::force_pattern(&mine);
            let predicted = policy.predict_pattern(&input_of(mine[0])).unwrap().unwrap();
            assert_eq!(predicted.len(), experts.len());
            let rms = (predicted
                .iter()
                .zip(&experts)
                .map(|(p, e)| {
                    assert!((p.0 - e.0).abs() < 1e-9, "sampled at the experts' times");
                    (p.1 - e.1).powi(2)
                })
                .sum::<f64>()
                / experts.len() as f64)
                .sqrt();
            assert!(
                rms < 6e3,
                "{name}: {rms:.0} N from the experts' mean pattern"
            );
        }
        // Between terrains it interpolates better than one mean over all, and its spread
        // at the peak is the cycles' own (10 kN drawn), not the terrains' differences.
        assert!(
            card.validation_rmse_n < 0.7 * card.baseline_validation_rmse_n,
            "{card:?}"
        );
        let peak_sd = card.sd_n[PROFILE_SAMPLES / 2];
        assert!((6e3..14e3).contains(&peak_sd), "{peak_sd}");
    }
}
