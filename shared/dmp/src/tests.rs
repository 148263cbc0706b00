//! Behaviour of the whole DMP: imitation accuracy, goal convergence, coupling response,
//! refusal of bad input, exact reconstruction from parameters.

use proptest::prelude::*;

use crate::*;

const TAU: f64 = CYCLE_TAU_S;
const DT: f64 = 1e-3;

fn min_jerk(p: f64) -> f64 {
    let p = p.clamp(0.0, 1.0);
    p * p * p * (10.0 - 15.0 * p + 6.0 * p * p)
}

/// A digging-shaped tip path over 6.5 s (machine frame, flat ground at z = −2.0 m):
/// penetrate 0.4 m below the contact point, drag 4 m toward the machine, curl out to
/// 0.5 m above the ground. Time-warped by minimum jerk so it starts and ends at rest.
fn dig(t: f64) -> [f64; 3] {
    let p = min_jerk(t / TAU);
    let x = 8.5 - 3.6 * p - 0.4 * (std::f64::consts::PI * p).sin().powi(2);
    let z = -2.0 + 0.5 * p - 0.4 * 6.75 * p * (1.0 - p) * (1.0 - p);
    let phi = -1.4 - 2.2 * p * p;
    [x, z, phi]
}

fn grid(dt: f64) -> Vec<f64> {
    let n = (TAU / dt).round() as usize;
    (0..=n).map(|k| k as f64 * dt).collect()
}

fn imitate_dig(dim: usize, gains: DmpGains) -> Dmp {
    let times = grid(DT);
    let ys: Vec<f64> = times.iter().map(|&t| dig(t)[dim]).collect();
    Dmp::imitate(&times, &ys, 30, gains).unwrap()
}

fn rmse(dmp: &Dmp, truth: impl Fn(f64) -> f64) -> f64 {
    let path = dmp.rollout(DT, dmp.tau_s());
    let sum: f64 = path.iter().map(|&(t, y)| (y - truth(t)).powi(2)).sum();
    (sum / path.len() as f64).sqrt()
}

/// Coupling closure for `rollout_with`: C(t) with Ċ = (C_k − C_{k−1})/dt, as the
/// controller will compute it; C before the first step is `c_before`.
fn coupling_from(
    c_of_t: impl Fn(f64) -> f64,
    c_before: f64,
    dt: f64,
) -> impl FnMut(f64) -> Coupling {
    let mut previous = c_before;
    move |t| {
        let c = c_of_t(t);
        let c_dot = (c - previous) / dt;
        previous = c;
        Coupling::new(c, c_dot)
    }
}

/// Independent reference: the deviation e = y − y_nominal obeys, because f(s) does not
/// depend on y, the linear system τ ė = v_e + c1 C, τ v̇_e = −α_y β_y e − α_y v_e + c2 Ċ.
/// Integrated here with RK4 at `dt` for a constant C over (t_from, t_to], from (e, v_e).
fn deviation_rk4(gains: DmpGains, c: f64, state: (f64, f64), duration: f64, dt: f64) -> Vec<f64> {
    let rhs = |e: f64, v: f64| {
        (
            (v + gains.c1 * c) / TAU,
            (-gains.alpha_y * gains.beta_y * e - gains.alpha_y * v) / TAU,
        )
    };
    let (mut e, mut v) = state;
    let steps = (duration / dt).round() as usize;
    let mut out = vec![e];
    for _ in 0..steps {
        let (k1e, k1v) = rhs(e, v);
        let (k2e, k2v) = rhs(e + 0.5 * dt * k1e, v + 0.5 * dt * k1v);
        let (k3e, k3v) = rhs(e + 0.5 * dt * k2e, v + 0.5 * dt * k2v);
        let (k4e, k4v) = rhs(e + dt * k3e, v + dt * k3v);
        e += dt / 6.0 * (k1e + 2.0 * k2e + 2.0 * k3e + k4e);
        v += dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        out.push(e);
    }
    out
}

/// Gains with both coupling terms on (α_y = 25 critically damped, c1 = 3.25, c2 = c1·τ),
/// to check the coupling equations; the shipped default has c2 = 0 (config/dmp.toml).
const COUPLED: DmpGains = DmpGains {
    c1: 3.25,
    c2: 21.125,
    ..DmpGains::DEFAULT
};

#[test]
fn imitates_digging_profile_within_1_cm() {
    for gains in [DmpGains::DEFAULT, DmpGains::THESIS] {
        for dim in 0..3 {
            let dmp = imitate_dig(dim, gains);
            let error = rmse(&dmp, |t| dig(t)[dim]);
            assert!(
                error < 0.01,
                "dim {dim}, ζ {}: rmse {error} m",
                gains.damping_ratio()
            );
        }
    }
}

#[test]
fn imitates_min_jerk_with_uneven_sampling_within_1_cm() {
    // 800 samples, dense at the start and sparse at the end (spacing 1.3 ms … 15 ms).
    let times: Vec<f64> = (0..800)
        .map(|k| TAU * (k as f64 / 799.0).powf(1.6))
        .collect();
    let truth = |t: f64| 8.5 - 4.0 * min_jerk(t / TAU);
    let ys: Vec<f64> = times.iter().map(|&t| truth(t)).collect();
    let dmp = Dmp::imitate(&times, &ys, 30, DmpGains::DEFAULT).unwrap();
    let error = rmse(&dmp, truth);
    assert!(error < 0.01, "rmse {error} m");
    // A demonstration need not start at t = 0: τ is its duration.
    let shifted: Vec<f64> = times.iter().map(|t| t + 100.0).collect();
    let later = Dmp::imitate(&shifted, &ys, 30, DmpGains::DEFAULT).unwrap();
    assert!((later.tau_s() - TAU).abs() < 1e-9);
    assert!((rmse(&later, truth) - error).abs() < 1e-6);
}

#[test]
fn reaches_the_goal_with_no_coupling() {
    // Stated tolerance, default gains: within 1 cm of g from τ to 1.5 τ, within 5 mm at
    // 1.5 τ. The thesis gains at τ = 6.5 s have a slow spring (ω_n = 0.73 rad/s) that lags
    // the fading forcing term (time constant τ/α_s = 1.4 s): up to ≈ 4 cm past the goal
    // after τ, within 5 mm only by 3 τ.
    for (gains, window, tail_tolerance) in [
        (DmpGains::DEFAULT, 1.5, 0.01),
        (DmpGains::THESIS, 3.0, 0.05),
    ] {
        for dim in 0..3 {
            let dmp = imitate_dig(dim, gains);
            let path = dmp.rollout(DT, window * TAU);
            let tail = path.iter().filter(|(t, _)| *t >= TAU);
            let worst = tail
                .map(|(_, y)| (y - dmp.goal()).abs())
                .fold(0.0, f64::max);
            let end = (path.last().unwrap().1 - dmp.goal()).abs();
            assert!(
                worst < tail_tolerance && end < 0.005,
                "ζ {}, dim {dim}: worst {worst}, at {window} τ {end}",
                gains.damping_ratio()
            );
        }
    }
    // A new goal from the planner (30 cm further) is reached too: the spring pulls to g
    // whatever the shape, and f fades with s.
    let dmp = imitate_dig(1, DmpGains::DEFAULT);
    let moved = Dmp::from_parameters(
        dmp.start(),
        dmp.goal() + 0.3,
        dmp.weights(),
        TAU,
        DmpGains::DEFAULT,
    )
    .unwrap();
    let end = moved.rollout(DT, 1.5 * TAU).last().unwrap().1;
    assert!(
        (end - moved.goal()).abs() < 0.005,
        "end {end}, goal {}",
        moved.goal()
    );
}

#[test]
fn goal_equal_to_start_uses_the_amplitude_floor() {
    // Out and back: a curl that returns to its start angle (g = y0 exactly).
    let times = grid(DT);
    let truth = |t: f64| -1.4 - 0.6 * (std::f64::consts::PI * min_jerk(t / TAU)).sin();
    let ys: Vec<f64> = times.iter().map(|&t| truth(t)).collect();
    let dmp = Dmp::imitate(&times, &ys, 30, DmpGains::DEFAULT).unwrap();
    assert_eq!(amplitude(dmp.start(), dmp.goal()), AMPLITUDE_FLOOR);
    assert!(dmp.weights().iter().all(|w| w.is_finite() && w.abs() < 1e5));
    let error = rmse(&dmp, truth);
    assert!(error < 0.01, "rmse {error} rad");
    // The rule: g − y0 above the floor (either sign), +floor below it.
    assert_eq!(amplitude(1.0, 1.05), AMPLITUDE_FLOOR);
    assert_eq!(amplitude(1.0, 0.95), AMPLITUDE_FLOOR);
    assert_eq!(amplitude(1.0, 1.5), 0.5);
    assert_eq!(amplitude(1.0, 0.5), -0.5);
}

#[test]
fn constant_coupling_shifts_by_c1_over_beta_y() {
    // Derivation: with f independent of y the deviation is linear; at steady state
    // τ ė = v_e + c1 C = 0 and −α_y β_y e − α_y v_e = 0, so e = c1 C / β_y. Checked here
    // against an independent RK4 integration (0.1 ms) of the deviation system.
    for (gains, expected_shift) in [(COUPLED, 0.52), (DmpGains::THESIS, 0.011_18)] {
        let dmp = imitate_dig(1, gains);
        let duration = 5.0 * TAU;
        let nominal = dmp.rollout(DT, duration);
        let pushed = dmp.rollout_with(DT, duration, |_| Coupling::new(1.0, 0.0));
        let deviation: Vec<f64> = pushed
            .iter()
            .zip(&nominal)
            .map(|(p, n)| p.1 - n.1)
            .collect();
        let reference = deviation_rk4(gains, 1.0, (0.0, 0.0), duration, 1e-4);
        let worst = (0..deviation.len())
            .map(|k| (deviation[k] - reference[10 * k]).abs())
            .fold(0.0, f64::max);
        let shift = *deviation.last().unwrap();
        assert!(
            worst < 0.005 * expected_shift,
            "1 ms Euler vs RK4: {worst} m"
        );
        assert!((shift - gains.steady_shift_per_unit_c()).abs() < 1e-4 * expected_shift);
        assert!(
            (shift - expected_shift).abs() < 1e-3 * expected_shift,
            "shift {shift} m"
        );
        // The initial rate is c1 C / τ: after the first 1 ms step, e = c1/τ · dt.
        assert!((deviation[1] - gains.c1 / TAU * DT).abs() < 1e-3 * gains.c1 / TAU * DT);
        // Linear and signed: C = −2 gives twice the shift, the other way.
        let pulled = dmp.rollout_with(DT, duration, |_| Coupling::new(-2.0, 0.0));
        let back = pulled.last().unwrap().1 - nominal.last().unwrap().1;
        assert!(
            (back + 2.0 * shift).abs() < 1e-9,
            "{back} vs {}",
            -2.0 * shift
        );
    }
}

#[test]
fn shift_within_one_cycle_per_unit_c() {
    // What one cycle of constant C = 1 does at t = τ (the modulator's authority).
    let at_tau = |gains: DmpGains| {
        let dmp = imitate_dig(1, gains);
        let nominal = dmp.rollout(DT, TAU);
        let pushed = dmp.rollout_with(DT, TAU, |_| Coupling::new(1.0, 0.0));
        pushed.last().unwrap().1 - nominal.last().unwrap().1
    };
    let default = at_tau(COUPLED);
    let thesis = at_tau(DmpGains::THESIS);
    // Critically damped at α_y = 25: settled to within 0.1 % of c1/β_y = 0.52 m after one
    // cycle (the shipped default, c1 = 1.625, settles the same way to 0.26 m).
    assert!((default - 0.52).abs() < 1e-3 * 0.52, "default {default}");
    let shipped = at_tau(DmpGains::DEFAULT);
    assert!(
        (shipped - 0.26).abs() < 1e-3 * 0.26,
        "shipped default {shipped}"
    );
    // Thesis: under-damped and slow at τ = 6.5 s: 11 mm steady, about 12 mm at t = τ.
    assert!(thesis > 0.011 && thesis < 0.013, "thesis {thesis}");
}

#[test]
fn tip_shift_follows_the_surface_normal() {
    // Eq. 3.2: C = fb [−sin Δ, cos Δ] with Δ = θ_trj − θ_slope. Positive fb (force above the
    // pattern) moves the tip up along the normal by fb · c1/β_y.
    let gains = DmpGains::DEFAULT;
    let x = imitate_dig(0, gains);
    let z = imitate_dig(1, gains);
    let phi = imitate_dig(2, gains);
    let tip = TipDmp { dims: [x, z, phi] };
    let delta: f64 = 30f64.to_radians();
    let normal = [-delta.sin(), delta.cos()];
    let run = |fb: f64| {
        let mut states = tip.start_state();
        let coupling = [
            Coupling::new(fb * normal[0], 0.0),
            Coupling::new(fb * normal[1], 0.0),
            Coupling::NONE,
        ];
        let mut pose = [0.0; 3];
        for _ in 0..(4.0 * TAU / DT) as usize {
            pose = tip.step(&mut states, DT, coupling);
        }
        pose
    };
    let nominal = run(0.0);
    for fb in [1.0, -0.5] {
        let pose = run(fb);
        let shift = [pose[0] - nominal[0], pose[1] - nominal[1]];
        let along = shift[0] * normal[0] + shift[1] * normal[1];
        let across = shift[0] * normal[1] - shift[1] * normal[0];
        assert!(
            (along - fb * gains.c1 / gains.beta_y).abs() < 1e-3,
            "fb {fb}: along {along}"
        );
        assert!(across.abs() < 1e-6, "fb {fb}: across {across}");
        assert_eq!(pose[2], nominal[2], "φ is not coupled");
    }
}

#[test]
fn a_step_in_coupling_acts_through_c2() {
    // c1 = 0 isolates the acceleration-level term. A step ΔC = 1 at t0 gives one step with
    // Ċ = 1/dt: v jumps by c2/τ, so ẏ jumps by c2/τ², then the spring takes it back to
    // the nominal path (no steady offset from c2).
    let t0 = 2.0;
    let gains = DmpGains { c1: 0.0, ..COUPLED };
    let dmp = imitate_dig(1, gains);
    let duration = t0 + 3.0 * TAU;
    let nominal = dmp.rollout(DT, duration);
    let stepped = dmp.rollout_with(
        DT,
        duration,
        coupling_from(|t| if t >= t0 - 1e-9 { 1.0 } else { 0.0 }, 0.0, DT),
    );
    let deviation: Vec<f64> = stepped
        .iter()
        .zip(&nominal)
        .map(|(p, n)| p.1 - n.1)
        .collect();
    let k0 = (t0 / DT).round() as usize;
    assert!(
        deviation[..=k0].iter().all(|&e| e == 0.0),
        "nothing before the step"
    );
    let kick = (deviation[k0 + 2] - deviation[k0 + 1]) / DT;
    let expected_kick = gains.c2 / (TAU * TAU);
    assert!(
        (kick - expected_kick).abs() < 0.01 * expected_kick,
        "kick {kick} m/s"
    );
    // Transient against the independent integration from v_e(t0+) = c2 ΔC / τ.
    let reference = deviation_rk4(gains, 0.0, (0.0, gains.c2 / TAU), 3.0 * TAU, 1e-4);
    let peak = deviation.iter().fold(0.0, |a: f64, e| a.max(*e));
    let peak_reference = reference.iter().fold(0.0, |a: f64, e| a.max(*e));
    assert!(
        (peak - peak_reference).abs() < 0.01 * peak_reference,
        "peak {peak} vs {peak_reference}"
    );
    // Critically damped: peak = v0/(ω_n e) with v0 = c2/τ², ω_n = √(α_y β_y)/τ ≈ 0.096 m.
    let omega = (gains.alpha_y * gains.beta_y).sqrt() / TAU;
    assert!((peak - expected_kick / (omega * std::f64::consts::E)).abs() < 0.01 * peak);
    assert!(
        deviation.last().unwrap().abs() < 1e-3 * peak,
        "no steady offset"
    );
    // With c1 as well, the step's first reaction is c1/τ + c2/τ².
    let both = imitate_dig(1, COUPLED);
    let stepped = both.rollout_with(
        DT,
        duration,
        coupling_from(|t| if t >= t0 - 1e-9 { 1.0 } else { 0.0 }, 0.0, DT),
    );
    let nominal = both.rollout(DT, duration);
    let rate =
        ((stepped[k0 + 2].1 - nominal[k0 + 2].1) - (stepped[k0 + 1].1 - nominal[k0 + 1].1)) / DT;
    let c1_rate = COUPLED.c1 / TAU;
    assert!(
        (rate - c1_rate - expected_kick).abs() < 0.01 * rate,
        "rate {rate} m/s"
    );
}

#[test]
fn refuses_bad_demonstrations_naming_the_field() {
    let times = grid(0.1); // 66 samples
    let ys: Vec<f64> = times.iter().map(|&t| dig(t)[1]).collect();
    let gains = DmpGains::DEFAULT;
    let expect = |result: Result<Dmp, DmpError>, needle: &str| {
        let message = result.expect_err(needle).to_string();
        assert!(
            message.contains(needle),
            "`{message}` should name `{needle}`"
        );
    };
    expect(
        Dmp::imitate(&times[..29], &ys[..29], 30, gains),
        "29 samples",
    );
    expect(Dmp::imitate(&times[..2], &ys[..2], 2, gains), "at least 3");
    expect(
        Dmp::imitate(&times, &ys[..60], 30, gains),
        "`positions` has 60",
    );
    let mut bad = times.clone();
    bad[7] = f64::NAN;
    expect(Dmp::imitate(&bad, &ys, 30, gains), "times_s[7]");
    let mut bad = ys.clone();
    bad[12] = f64::INFINITY;
    expect(Dmp::imitate(&times, &bad, 30, gains), "positions[12]");
    let mut bad = times.clone();
    bad[20] = bad[19];
    expect(Dmp::imitate(&bad, &ys, 30, gains), "times_s[20]");
    let mut bad = times.clone();
    bad.swap(40, 41);
    expect(Dmp::imitate(&bad, &ys, 30, gains), "times_s[41]");
    expect(Dmp::imitate(&times, &ys, 1, gains), "`basis` = 1");
    expect(Dmp::imitate(&times, &ys, 65, gains), "`basis` = 65");
    let spoiled = DmpGains {
        alpha_s: f64::NAN,
        ..gains
    };
    expect(Dmp::imitate(&times, &ys, 30, spoiled), "gains.alpha_s");
    let spoiled = DmpGains { c2: -1.0, ..gains };
    expect(Dmp::imitate(&times, &ys, 30, spoiled), "gains.c2");
}

#[test]
fn refuses_bad_parameters_naming_the_field() {
    let gains = DmpGains::DEFAULT;
    let w = [0.0; 30];
    let expect = |result: Result<Dmp, DmpError>, needle: &str| {
        let message = result.expect_err(needle).to_string();
        assert!(
            message.contains(needle),
            "`{message}` should name `{needle}`"
        );
    };
    expect(
        Dmp::from_parameters(0.0, 1.0, &[0.0; 65], TAU, gains),
        "`weights` = 65",
    );
    expect(
        Dmp::from_parameters(0.0, 1.0, &[0.0], TAU, gains),
        "`weights` = 1",
    );
    let mut bad = w;
    bad[3] = f64::NAN;
    expect(
        Dmp::from_parameters(0.0, 1.0, &bad, TAU, gains),
        "weights[3]",
    );
    expect(Dmp::from_parameters(0.0, 1.0, &w, 0.0, gains), "tau_s");
    expect(Dmp::from_parameters(0.0, 1.0, &w, f64::NAN, gains), "tau_s");
    expect(Dmp::from_parameters(f64::NAN, 1.0, &w, TAU, gains), "start");
    expect(
        Dmp::from_parameters(0.0, f64::INFINITY, &w, TAU, gains),
        "goal",
    );
    expect(
        Dmp::from_parameters(
            0.0,
            1.0,
            &w,
            TAU,
            DmpGains {
                beta_y: -1.0,
                ..gains
            },
        ),
        "gains.beta_y",
    );
    assert!(Dmp::from_parameters(0.0, 1.0, &[0.0; 64], TAU, gains).is_ok());
}

#[test]
fn from_parameters_reproduces_the_rollout_exactly() {
    for dim in 0..3 {
        let dmp = imitate_dig(dim, DmpGains::DEFAULT);
        let rebuilt = Dmp::from_parameters(
            dmp.start(),
            dmp.goal(),
            dmp.weights(),
            dmp.tau_s(),
            *dmp.gains(),
        )
        .unwrap();
        assert_eq!(rebuilt, dmp);
        assert_eq!(rebuilt.rollout(DT, 1.5 * TAU), dmp.rollout(DT, 1.5 * TAU));
        let push = |t: f64| Coupling::new((t * 0.7).sin(), 0.7 * (t * 0.7).cos());
        assert_eq!(
            rebuilt.rollout_with(DT, TAU, push),
            dmp.rollout_with(DT, TAU, push)
        );
    }
    let dims = [0, 1, 2].map(|d| imitate_dig(d, DmpGains::DEFAULT));
    let params = dims.each_ref().map(|d| DimensionParameters {
        start: d.start(),
        goal: d.goal(),
        weights: d.weights(),
    });
    let tip = TipDmp::from_parameters(params, TAU, DmpGains::DEFAULT).unwrap();
    assert_eq!(tip.dims, dims);
}

#[test]
fn phase_time_and_velocity() {
    let dmp = imitate_dig(0, DmpGains::DEFAULT);
    let mut state = dmp.start_state();
    assert_eq!(
        state,
        DmpState {
            s: 1.0,
            y: dmp.start(),
            v: 0.0
        }
    );
    for _ in 0..3250 {
        dmp.step(&mut state, DT, Coupling::NONE);
    }
    assert!((dmp.elapsed_s(&state) - 3.25).abs() < 1e-9);
    // ẏ at mid-cycle against the demonstration's derivative.
    let demo_velocity = (dig(3.25 + 1e-4)[0] - dig(3.25 - 1e-4)[0]) / 2e-4;
    let velocity = dmp.velocity(&state, Coupling::NONE);
    assert!(
        (velocity - demo_velocity).abs() < 0.02,
        "{velocity} vs {demo_velocity} m/s"
    );
    assert!(
        (dmp.velocity(&state, Coupling::new(1.0, 0.0)) - velocity - dmp.gains().c1 / TAU).abs()
            < 1e-12
    );
    for _ in 3250..6500 {
        dmp.step(&mut state, DT, Coupling::NONE);
    }
    assert!((state.s - 0.01).abs() < 1e-9, "s(τ) = {}", state.s);
    let moving = dmp.start_state_moving(-0.5);
    assert_eq!(moving.v, -0.5 * TAU);
    assert_eq!(dmp.rollout(0.0, 1.0), vec![(0.0, dmp.start())]);
    assert_eq!(dmp.rollout(DT, f64::NAN).len(), 1);
    assert_eq!(dmp.rollout(DT, TAU).len(), 6501);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn imitate_never_panics_and_ok_means_finite(
        steps in prop::collection::vec(prop_oneof![Just(0.0), 1e-4..1.0f64, Just(f64::NAN)], 0..80),
        ys in prop::collection::vec(prop_oneof![-1e3..1e3f64, Just(f64::NAN)], 0..80),
        basis in 0usize..70,
    ) {
        let times: Vec<f64> = steps.iter().scan(0.0, |t, dt| { *t += dt; Some(*t) }).collect();
        let n = times.len().min(ys.len());
        if let Ok(dmp) = Dmp::imitate(&times[..n], &ys[..n], basis, DmpGains::DEFAULT) {
            prop_assert!(dmp.weights().iter().all(|w| w.is_finite()));
            prop_assert!(dmp.rollout(0.01, 1.5 * dmp.tau_s()).iter().all(|(_, y)| y.is_finite()));
        }
    }

    #[test]
    fn stepping_any_valid_parameters_stays_finite(
        weights in prop::collection::vec(-1e4..1e4f64, 2..=64),
        start in -20.0..20.0f64,
        goal in -20.0..20.0f64,
        tau in 0.5..20.0f64,
        c in -1.0..1.0f64,
    ) {
        let dmp = Dmp::from_parameters(start, goal, &weights, tau, DmpGains::DEFAULT).unwrap();
        let path = dmp.rollout_with(0.001, 1.5 * tau, |_| Coupling::new(c, 0.0));
        prop_assert!(path.iter().all(|(_, y)| y.is_finite()));
        let end = path.last().unwrap().1;
        // Far past τ the forcing is gone: y settles at g + c1 C/β_y.
        let settled = dmp.rollout_with(0.001, 6.0 * tau, |_| Coupling::new(c, 0.0)).last().unwrap().1;
        prop_assert!(end.is_finite());
        prop_assert!((settled - goal - c * DmpGains::DEFAULT.steady_shift_per_unit_c()).abs() < 1e-2 * (1.0 + (goal - start).abs()));
    }
}

#[test]
fn windowed_shape_equals_the_full_sum() {
    for dim in 0..3 {
        let dmp = imitate_dig(dim, DmpGains::DEFAULT);
        let scale = dmp.weights().iter().fold(0.0, |a: f64, w| a.max(w.abs()));
        for k in 0..=20_000 {
            // s from 1 down to well past the last centre (0.01), and s = 0.
            let s = (-(k as f64) * 5e-4).exp() * if k == 20_000 { 0.0 } else { 1.0 };
            let (fast, full) = (dmp.shape(s), dmp.shape_full(s));
            assert!(
                (fast - full).abs() <= 1e-10 * scale,
                "s {s}: {fast} vs {full}"
            );
        }
    }
}
