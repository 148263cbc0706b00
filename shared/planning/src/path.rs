//! From the model's output to a nominal plan on the ground the LiDAR sees (thesis §3.2):
//! the planner's path and the offline evaluation's.

use exc_dmp::{Dmp, DmpConfig};
use exc_messages::{Header, NominalPlan, TerrainFeatures};
use exc_policy::{CycleParameters, Surface};

use crate::{NORMALISED_S, PROFILE_SAMPLES, PlanningError};

/// The fitted ground of a feature message.
pub fn surface_of(features: &TerrainFeatures) -> Surface {
    Surface {
        line_slope: features.line_slope,
        line_offset_m: features.line_offset_m,
        amplitude_m: features.gaussian_amplitude_m,
        center_m: features.gaussian_center_m,
        sigma_m: features.gaussian_sigma_m,
    }
}

/// The model's inputs for live features.
pub fn input_of_features(features: &TerrainFeatures) -> Vec<f64> {
    vec![features.slope_rad, features.max_depth_m]
}

/// The three DMPs of `params` on `surface`.
fn dmps_of(
    params: &CycleParameters,
    surface: &Surface,
    dmp: &DmpConfig,
) -> Result<[Dmp; 3], PlanningError> {
    let start = [
        params.start_x_m,
        surface.z_at(params.start_x_m) + params.start_height_m,
        params.start_phi_rad,
    ];
    let make = |d: usize| {
        // Weights from forcing amplitudes (the DMP's amplitude a is g − y0 or its floor).
        let goal = start[d] + params.goal_minus_start[d];
        let a = exc_dmp::amplitude(start[d], goal);
        let weights: Vec<f64> = params.forcing[d].iter().map(|f| f / a).collect();
        Dmp::from_parameters(start[d], goal, &weights, dmp.tau_s, dmp.gains)
            .map_err(|e| PlanningError::Model(format!("the model's DMP {d}: {e}")))
    };
    Ok([make(0)?, make(1)?, make(2)?])
}

/// The nominal path of `params` on `surface`: (x, z, φ) every 50 ms over the cycle.
pub fn path_of(
    params: &CycleParameters,
    surface: &Surface,
    dmp: &DmpConfig,
) -> Result<Vec<[f64; 3]>, PlanningError> {
    Ok(rollout_of(&dmps_of(params, surface, dmp)?, dmp))
}

/// The path of three DMPs: (x, z, φ) every 50 ms over the cycle.
fn rollout_of(dmps: &[Dmp; 3], dmp: &DmpConfig) -> Vec<[f64; 3]> {
    let step = NORMALISED_S / (PROFILE_SAMPLES - 1) as f64;
    // Integrated at 1 kHz (the controller's rate), kept every 50 ms.
    let every = (step / 1e-3).round() as usize;
    let rollouts: Vec<Vec<(f64, f64)>> = dmps.iter().map(|d| d.rollout(1e-3, dmp.tau_s)).collect();
    (0..PROFILE_SAMPLES)
        .map(|k| {
            let i = (k * every).min(rollouts[0].len() - 1);
            [rollouts[0][i].1, rollouts[1][i].1, rollouts[2][i].1]
        })
        .collect()
}

/// The plan message of `params` on `surface` with the terrain's `slope_rad`.
pub fn plan_of(
    params: &CycleParameters,
    surface: &Surface,
    slope_rad: f64,
    dmp: &DmpConfig,
    header: Header,
    cycle: u64,
) -> Result<NominalPlan, PlanningError> {
    let dmps = dmps_of(params, surface, dmp)?;
    exc_control::plan::plan_message(
        &dmps,
        &rollout_of(&dmps, dmp),
        dmp,
        slope_rad,
        header,
        cycle,
    )
    .map_err(|e| PlanningError::Model(format!("plan: {e}")))
}
