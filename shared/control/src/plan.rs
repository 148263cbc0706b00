//! Nominal plans: a demonstrated tip path imitated as three DMPs and packed into the
//! `NominalPlan` message, and the controller's way back from the message to the DMPs.

use exc_dmp::{DimensionParameters, Dmp, DmpConfig, TipDmp};
use exc_messages::{DmpParameters, FixedVec, Header, Name, NominalPlan};

use crate::ControlError;

/// A plan from a demonstration: `times_s` from 0 with the tip poses `[x_m, z_m, phi_rad]`
/// at those times (normally a taught path sampled at 1 kHz), imitated with the DMP
/// settings of `config/dmp.toml`. `terrain_slope_rad` is the working surface's slope the
/// modulator bends against (eq. 3.2); the trajectory's own slope is fitted here.
pub fn imitate_plan(
    times_s: &[f64],
    poses: &[[f64; 3]],
    dmp: &DmpConfig,
    terrain_slope_rad: f64,
    header: Header,
    cycle: u64,
) -> Result<NominalPlan, ControlError> {
    if times_s.len() != poses.len() || poses.len() < 3 {
        return Err(ControlError::Plan(format!(
            "a demonstration needs at least 3 samples and one pose per time ({} times, {} poses)",
            times_s.len(),
            poses.len()
        )));
    }
    if !terrain_slope_rad.is_finite() {
        return Err(ControlError::Plan("terrain slope is not finite".into()));
    }
    let fit = |d: usize| {
        let ys: Vec<f64> = poses.iter().map(|p| p[d]).collect();
        let fitted = Dmp::imitate(times_s, &ys, dmp.basis, dmp.gains)
            .map_err(|e| ControlError::Plan(format!("imitating dimension {d}: {e}")))?;
        // Imitation fits the demonstration's own duration; the plan runs at the configured
        // τ (the normalised cycle).
        Dmp::from_parameters(
            fitted.start(),
            fitted.goal(),
            fitted.weights(),
            dmp.tau_s,
            dmp.gains,
        )
        .map_err(|e| ControlError::Plan(format!("dimension {d}: {e}")))
    };
    plan_message(
        &[fit(0)?, fit(1)?, fit(2)?],
        poses,
        dmp,
        terrain_slope_rad,
        header,
        cycle,
    )
}

/// The plan message of three tip DMPs `[x, z, φ]` (at the configured τ) whose path is
/// `poses`, against the working surface's `terrain_slope_rad`.
pub fn plan_message(
    dmps: &[Dmp; 3],
    poses: &[[f64; 3]],
    dmp: &DmpConfig,
    terrain_slope_rad: f64,
    header: Header,
    cycle: u64,
) -> Result<NominalPlan, ControlError> {
    let mut dims = [DmpParameters::default(); 3];
    for (d, (dim, fitted)) in dims.iter_mut().zip(dmps).enumerate() {
        *dim = DmpParameters {
            start: fitted.start(),
            goal: fitted.goal(),
            weights: FixedVec::from_slice(fitted.weights())
                .map_err(|e| ControlError::Plan(format!("dimension {d} weights: {e}")))?,
        };
    }
    Ok(NominalPlan {
        header,
        cycle,
        valid: true,
        invalid_reason: Name::EMPTY,
        tau_s: dmp.tau_s,
        alpha_s: dmp.gains.alpha_s,
        dims,
        trajectory_slope_rad: trajectory_slope_rad(poses),
        terrain_slope_rad,
        pattern: Default::default(),
        from_features: false,
        features_stamp_ns: 0,
        ground: Default::default(),
    })
}

/// The slope of the digging stroke: the least-squares line z(x) through the middle half of
/// the path (where a taught cut drags through the soil), as an angle rising away from the
/// machine, like the terrain's slope.
pub fn trajectory_slope_rad(poses: &[[f64; 3]]) -> f64 {
    let n = poses.len();
    let middle = &poses[n / 4..(3 * n / 4).max(n / 4 + 1).min(n)];
    let count = middle.len() as f64;
    let (mx, mz) = middle
        .iter()
        .fold((0.0, 0.0), |(x, z), p| (x + p[0] / count, z + p[1] / count));
    let (sxz, sxx) = middle.iter().fold((0.0, 0.0), |(xz, xx), p| {
        (
            xz + (p[0] - mx) * (p[1] - mz),
            xx + (p[0] - mx) * (p[0] - mx),
        )
    });
    if sxx < 1e-12 { 0.0 } else { (sxz / sxx).atan() }
}

/// `plan` moved `dz_m` up (negative: down), for ground that has been dug or filled since
/// it was made. Start and goal move together, so the forcing term, scaled by their
/// difference, is unchanged: the whole path moves rigidly.
pub fn shifted_up(plan: &NominalPlan, dz_m: f64) -> NominalPlan {
    let mut out = *plan;
    out.dims[1].start += dz_m;
    out.dims[1].goal += dz_m;
    out
}

/// Fewest scan points over a footprint for [`surface_z_m`] to answer.
pub const MIN_SURFACE_POINTS: usize = 20;

/// The median height (m) of the scan points `(x, z)` (machine frame) whose x lies in
/// `[x_from_m, x_to_m]`: the ground under a plan's footprint as the LiDAR sees it. None
/// with fewer than [`MIN_SURFACE_POINTS`] finite points there.
pub fn surface_z_m(
    points: impl IntoIterator<Item = (f64, f64)>,
    x_from_m: f64,
    x_to_m: f64,
) -> Option<f64> {
    let (lo, hi) = (x_from_m.min(x_to_m), x_from_m.max(x_to_m));
    let mut z: Vec<f64> = points
        .into_iter()
        .filter(|(x, z)| x.is_finite() && z.is_finite() && (lo..=hi).contains(x))
        .map(|(_, z)| z)
        .collect();
    if z.len() < MIN_SURFACE_POINTS {
        return None;
    }
    let mid = z.len() / 2;
    let (_, median, _) = z.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*median)
}

/// The three DMPs of a plan message, checked: it must be valid, use the controller's τ,
/// α_s and basis size, and carry finite numbers.
pub fn tip_dmp_of(plan: &NominalPlan, dmp: &DmpConfig) -> Result<TipDmp, ControlError> {
    if !plan.valid {
        return Err(ControlError::Plan(format!(
            "plan {} is marked invalid: {}",
            plan.cycle,
            plan.invalid_reason.as_str()
        )));
    }
    if (plan.tau_s - dmp.tau_s).abs() > 1e-9 || (plan.alpha_s - dmp.gains.alpha_s).abs() > 1e-9 {
        return Err(ControlError::Plan(format!(
            "plan {} was made with τ = {} s, α_s = {}; the controller runs τ = {} s, α_s = {} \
             (config/dmp.toml must be the same on both sides)",
            plan.cycle, plan.tau_s, plan.alpha_s, dmp.tau_s, dmp.gains.alpha_s
        )));
    }
    for (d, dim) in plan.dims.iter().enumerate() {
        if dim.weights.len() != dmp.basis {
            return Err(ControlError::Plan(format!(
                "plan {} dimension {d} has {} weights; config/dmp.toml says basis = {}",
                plan.cycle,
                dim.weights.len(),
                dmp.basis
            )));
        }
    }
    if !(plan.trajectory_slope_rad.is_finite() && plan.terrain_slope_rad.is_finite()) {
        return Err(ControlError::Plan(format!(
            "plan {} has a slope that is not finite",
            plan.cycle
        )));
    }
    let param = |d: usize| DimensionParameters {
        start: plan.dims[d].start,
        goal: plan.dims[d].goal,
        weights: plan.dims[d].weights.as_slice(),
    };
    TipDmp::from_parameters([param(0), param(1), param(2)], dmp.tau_s, dmp.gains)
        .map_err(|e| ControlError::Plan(format!("plan {}: {e}", plan.cycle)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo() -> (Vec<f64>, Vec<[f64; 3]>) {
        let times: Vec<f64> = (0..=6500).map(|k| k as f64 * 1e-3).collect();
        let poses = times
            .iter()
            .map(|t| {
                let p = t / 6.5;
                let s = p * p * p * (10.0 - 15.0 * p + 6.0 * p * p);
                [
                    8.5 - 4.0 * s,
                    -2.0 - 0.4 * (std::f64::consts::PI * p).sin().powi(2),
                    -1.4 - 0.6 * s,
                ]
            })
            .collect();
        (times, poses)
    }

    #[test]
    fn plan_round_trips_through_the_message() {
        let (times, poses) = demo();
        let config = DmpConfig::default();
        let plan = imitate_plan(&times, &poses, &config, 0.0, Header::default(), 7).unwrap();
        let tip = tip_dmp_of(&plan, &config).unwrap();
        let mut states = tip.start_state();
        let mut sq = 0.0;
        for (k, pose) in poses.iter().enumerate().skip(1) {
            let y = tip.step(&mut states, 1e-3, [exc_dmp::Coupling::NONE; 3]);
            let _ = k;
            sq += (y[0] - pose[0]).powi(2) + (y[1] - pose[1]).powi(2);
        }
        let rmse = (sq / (poses.len() - 1) as f64).sqrt();
        assert!(rmse < 0.01, "tip path RMSE {rmse} m");
    }

    #[test]
    fn mismatched_plans_are_refused_with_the_reason() {
        let (times, poses) = demo();
        let config = DmpConfig::default();
        let mut plan = imitate_plan(&times, &poses, &config, 0.0, Header::default(), 1).unwrap();
        plan.tau_s = 3.0;
        assert!(
            tip_dmp_of(&plan, &config)
                .unwrap_err()
                .to_string()
                .contains("τ = 3")
        );
        plan.tau_s = config.tau_s;
        plan.valid = false;
        plan.invalid_reason = Name::new("no features");
        assert!(
            tip_dmp_of(&plan, &config)
                .unwrap_err()
                .to_string()
                .contains("no features")
        );
        plan.valid = true;
        plan.dims[1].weights.clear();
        assert!(
            tip_dmp_of(&plan, &config)
                .unwrap_err()
                .to_string()
                .contains("dimension 1")
        );
        assert!(
            imitate_plan(&times[..2], &poses[..2], &config, 0.0, Header::default(), 1).is_err()
        );
    }

    #[test]
    fn a_shifted_plan_follows_the_same_path_lower() {
        let (times, poses) = demo();
        let config = DmpConfig::default();
        let plan = imitate_plan(&times, &poses, &config, 0.0, Header::default(), 1).unwrap();
        let low = shifted_up(&plan, -0.45);
        let (a, b) = (
            tip_dmp_of(&plan, &config).unwrap(),
            tip_dmp_of(&low, &config).unwrap(),
        );
        let (mut sa, mut sb) = (a.start_state(), b.start_state());
        for _ in 0..6500 {
            let ya = a.step(&mut sa, 1e-3, [exc_dmp::Coupling::NONE; 3]);
            let yb = b.step(&mut sb, 1e-3, [exc_dmp::Coupling::NONE; 3]);
            assert!((yb[0] - ya[0]).abs() < 1e-9 && (yb[2] - ya[2]).abs() < 1e-9);
            assert!(
                (yb[1] - ya[1] + 0.45).abs() < 1e-9,
                "{} vs {}",
                yb[1],
                ya[1]
            );
        }
    }

    #[test]
    fn the_surface_is_the_median_of_the_points_over_the_footprint() {
        let mut points: Vec<(f64, f64)> = (0..100).map(|k| (4.0 + 0.05 * k as f64, -2.4)).collect();
        // Outliers and points outside the footprint do not move it.
        points.extend([(6.0, 5.0), (6.1, f64::NAN), (12.0, 0.0), (1.0, -9.0)]);
        assert_eq!(surface_z_m(points.iter().copied(), 8.5, 4.6), Some(-2.4));
        assert_eq!(surface_z_m(points[..10].iter().copied(), 4.0, 9.0), None);
    }

    #[test]
    fn trajectory_slope_follows_the_stroke() {
        let line: Vec<[f64; 3]> = (0..100)
            .map(|k| {
                let x = 9.0 - 0.04 * k as f64;
                [x, 0.5 * x, 0.0]
            })
            .collect();
        assert!((trajectory_slope_rad(&line) - 0.5f64.atan()).abs() < 1e-9);
    }
}
