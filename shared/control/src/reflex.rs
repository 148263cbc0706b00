//! The strike reflex (issue 14): at 1 kHz, ahead of the DMP coupling, the machine's
//! utilisation of its limits — base lift and base drag from the estimated tip force,
//! relief stall from the measured cylinder pressures — is predicted a hydraulic response
//! ahead from its rate; past the trigger (or with the force far above the pattern's spread
//! and rising) the tip reference retracts along the working surface's normal at once, and
//! the retraction is kept, so that the rest of the plan runs above what was struck. The
//! modulator's coupling bends the plan within the pattern's band; the reflex is for what
//! the band cannot absorb (a pipe, a boulder, a plan far too deep); the supervisor's halt
//! stays the backstop behind both.
//!
//! [`MachineLimits`] estimates the utilisations as the plant measures them (base.rs and
//! machine.rs there), from the controller's own inputs: an estimate, not the truth.

use exc_model::{ArmDynamics, Cylinders, Joint, MachineParams};
use nalgebra::{Vector2, Vector3};

use crate::config::ReflexConfig;

/// How near the machine is to each of its limits (1 = at the limit).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Utilisation {
    /// Tipping moment over the base's holding moment (the larger of forward and back).
    pub lift: f64,
    /// Horizontal tip force over what track friction holds.
    pub drag: f64,
    /// The largest cylinder force over its relief force.
    pub stall: f64,
}

impl Utilisation {
    /// The nearest limit.
    pub fn max(&self) -> f64 {
        self.lift.max(self.drag).max(self.stall)
    }
}

/// The machine's limits as the controller can estimate them.
#[derive(Debug, Clone)]
pub struct MachineLimits {
    base_mass_kg: f64,
    operating_mass_kg: f64,
    base_com_m: Vector2<f64>,
    front_edge_m: Vector2<f64>,
    rear_edge_m: Vector2<f64>,
    gravity_mps2: f64,
    track_friction: f64,
    cylinders: Cylinders,
}

impl MachineLimits {
    /// From the machine's parameters and the tracks' friction coefficient.
    pub fn new(params: &MachineParams, cylinders: Cylinders, track_friction: f64) -> Self {
        let ground_z = -params.machine.boom_foot_height_m;
        Self {
            base_mass_kg: params.base_mass_kg(),
            operating_mass_kg: params.machine.operating_mass_kg,
            base_com_m: Vector2::new(params.base.com_x_m, params.base.com_z_m),
            front_edge_m: Vector2::new(params.base.front_idler_x_m, ground_z),
            rear_edge_m: Vector2::new(params.base.rear_sprocket_x_m, ground_z),
            gravity_mps2: params.dynamics.gravity_mps2,
            track_friction,
            cylinders,
        }
    }

    /// The utilisations in posture `theta` with the tip at `tip_m` loaded by `force_n`
    /// (the soil's force on the bucket, the carried soil's weight included, machine
    /// frame) and the cylinders at the measured pressures.
    pub fn utilisation(
        &self,
        dynamics: &ArmDynamics,
        theta: &Vector3<f64>,
        tip_m: Vector2<f64>,
        force_n: Vector2<f64>,
        head_pressure_pa: &[f64; 3],
        rod_pressure_pa: &[f64; 3],
    ) -> Utilisation {
        let g = self.gravity_mps2;
        let links = dynamics.links();
        let coms = dynamics.link_com_positions_m(theta);
        let moment_about = |edge: Vector2<f64>| {
            let of = |p: Vector2<f64>, f: Vector2<f64>| {
                let r = p - edge;
                r.x * f.y - r.y * f.x
            };
            let base = of(self.base_com_m, Vector2::new(0.0, -self.base_mass_kg * g));
            let arm: f64 = (0..3)
                .map(|i| of(coms[i], Vector2::new(0.0, -links[i].mass_kg * g)))
                .sum();
            (base, base + arm + of(tip_m, force_n))
        };
        let (front_base, front) = moment_about(self.front_edge_m);
        let (rear_base, rear) = moment_about(self.rear_edge_m);
        let forward = 1.0 - front / front_base;
        let backward = 1.0 - rear / rear_base;
        let normal = (self.operating_mass_kg * g - force_n.y).max(1.0);
        let drag = force_n.x.abs() / (self.track_friction * normal);
        let stall = Joint::ALL
            .iter()
            .enumerate()
            .map(|(j, joint)| {
                let c = self.cylinders.cylinder(*joint);
                let force = c.force_n(head_pressure_pa[j], rod_pressure_pa[j]);
                let (pull, push) = c.force_limits_n(self.cylinders.relief_pressure_pa);
                if force >= 0.0 {
                    force / push
                } else {
                    force / pull
                }
            })
            .fold(0.0, f64::max);
        Utilisation {
            lift: forward.max(backward),
            drag,
            stall,
        }
    }
}

/// What the reflex sees each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReflexInput {
    /// The machine's utilisation of its limits now.
    pub utilisation: Utilisation,
    /// The estimated tip force (norm), N.
    pub force_n: f64,
    /// The pattern's mean and sd now (scaled as followed), N; 0 outside the pattern.
    pub pattern_n: f64,
    /// The pattern's sd, N.
    pub pattern_sd_n: f64,
}

/// What the reflex did this step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ReflexOutput {
    /// Retracting this step.
    pub active: bool,
    /// The retraction so far along the surface normal, m (kept for the rest of the cut).
    pub offset_m: f64,
    /// The utilisation predicted a response ahead.
    pub predicted: f64,
}

/// The reflex of one cut: call [`StrikeReflex::step`] every control step of the plan,
/// [`StrikeReflex::reset`] at a new plan.
#[derive(Debug, Clone)]
pub struct StrikeReflex {
    config: ReflexConfig,
    last: Option<(f64, f64)>,
    rate_per_s: f64,
    offset_m: f64,
    active_steps: u64,
    strikes: u64,
    was_active: bool,
}

impl StrikeReflex {
    /// A reflex with `config` (checked by [`crate::ControlConfig`]).
    pub fn new(config: ReflexConfig) -> Self {
        Self {
            config,
            last: None,
            rate_per_s: 0.0,
            offset_m: 0.0,
            active_steps: 0,
            strikes: 0,
            was_active: false,
        }
    }

    /// A new cut: no retraction, no history.
    pub fn reset(&mut self) {
        self.last = None;
        self.rate_per_s = 0.0;
        self.offset_m = 0.0;
        self.was_active = false;
    }

    /// Strikes so far (each onset of a retraction).
    pub fn strikes(&self) -> u64 {
        self.strikes
    }

    /// Steps spent retracting so far.
    pub fn active_steps(&self) -> u64 {
        self.active_steps
    }

    /// One control step of `dt_s`.
    pub fn step(&mut self, input: &ReflexInput, dt_s: f64) -> ReflexOutput {
        let c = &self.config;
        if !c.enabled {
            return ReflexOutput::default();
        }
        let w = &input.utilisation;
        let u = if c.watch_stall {
            w.max()
        } else {
            w.lift.max(w.drag)
        };
        if !u.is_finite() || !input.force_n.is_finite() {
            // Nothing to judge by: keep what was retracted, do not move.
            return ReflexOutput {
                active: false,
                offset_m: self.offset_m,
                predicted: f64::NAN,
            };
        }
        // The utilisation's rate, low-passed (the pressures and the estimate are noisy).
        if let Some((last_u, _)) = self.last {
            let raw = (u - last_u) / dt_s;
            let a = (dt_s * 2.0 * std::f64::consts::PI * c.rate_filter_hz).min(1.0);
            self.rate_per_s += a * (raw - self.rate_per_s);
        }
        let last_force = self.last.map_or(input.force_n, |(_, f)| f);
        self.last = Some((u, input.force_n));
        let predicted = u + self.rate_per_s.max(0.0) * c.lead_s;
        let far_above_pattern = input.pattern_n > 0.0
            && input.force_n
                > input.pattern_n
                    + c.pattern_sd_factor * input.pattern_sd_n.max(c.pattern_sd_floor_n)
            && input.force_n > last_force;
        // Once on, it retracts until the utilisation is back below the release level.
        let active =
            predicted >= c.trigger || far_above_pattern || (self.was_active && u >= c.release);
        if active {
            let mut step = c.retract_speed_m_s * dt_s;
            if !self.was_active {
                self.strikes += 1;
                // At the onset the reference jumps: the servo's flow follows the position
                // error, and a strike loads faster than a ramp would open the valve.
                step += c.onset_step_m;
            }
            self.active_steps += 1;
            self.offset_m = (self.offset_m + step).min(c.max_retract_m);
        } else if u < c.release {
            // Well clear of the limits the plan's own depth comes back, slowly.
            self.offset_m = (self.offset_m - c.restore_speed_m_s * dt_s).max(0.0);
        }
        self.was_active = active;
        ReflexOutput {
            active,
            offset_m: self.offset_m,
            predicted,
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn config() -> ReflexConfig {
        ReflexConfig {
            enabled: true,
            trigger: 0.8,
            release: 0.6,
            lead_s: 0.1,
            rate_filter_hz: 20.0,
            pattern_sd_factor: 5.0,
            pattern_sd_floor_n: 10e3,
            watch_stall: true,
            retract_speed_m_s: 0.5,
            max_retract_m: 0.4,
            restore_speed_m_s: 0.0,
            onset_step_m: 0.0,
            track_friction: 0.55,
            reaim_below_deg: 90.0,
        }
    }

    fn input(u: f64) -> ReflexInput {
        ReflexInput {
            utilisation: Utilisation {
                lift: 0.2,
                drag: u,
                stall: 0.1,
            },
            force_n: 100e3,
            pattern_n: 100e3,
            pattern_sd_n: 20e3,
        }
    }

    #[test]
    fn it_retracts_in_the_step_the_ceiling_is_reached_and_keeps_the_retraction() {
        let mut reflex = StrikeReflex::new(config());
        let dt = 1e-3;
        // Steady below the trigger: nothing.
        for _ in 0..500 {
            let out = reflex.step(&input(0.5), dt);
            assert!(!out.active && out.offset_m == 0.0, "{out:?}");
        }
        // At the ceiling: retracting in that very step.
        let out = reflex.step(&input(0.85), dt);
        assert!(out.active, "{out:?}");
        assert!((out.offset_m - 0.5e-3).abs() < 1e-12, "{out:?}");
        assert_eq!(reflex.strikes(), 1);
        // While above the release it goes on; below it stops, the offset kept.
        for _ in 0..99 {
            assert!(reflex.step(&input(0.7), dt).active);
        }
        let out = reflex.step(&input(0.3), dt);
        assert!(!out.active);
        assert!((out.offset_m - 0.05).abs() < 1e-9, "{out:?}");
        assert_eq!(reflex.step(&input(0.3), dt).offset_m, out.offset_m);
        // A new cut starts from nothing.
        reflex.reset();
        assert_eq!(reflex.step(&input(0.3), dt).offset_m, 0.0);
    }

    #[test]
    fn a_fast_rise_fires_before_the_limit_and_a_slow_one_does_not() {
        let dt = 1e-3;
        // 0.5 → 0.75 in 50 ms (5 /s): predicted 0.1 s ahead it crosses 0.8 early.
        let mut fast = StrikeReflex::new(config());
        let mut fired_at = None;
        for k in 0..=50 {
            let u = 0.5 + 5.0 * k as f64 * dt;
            if fast.step(&input(u), dt).active && fired_at.is_none() {
                fired_at = Some(u);
            }
        }
        let at = fired_at.expect("the fast rise fires");
        assert!(at < 0.8, "fired at {at}");
        // The same level reached slowly (0.1 /s) does not fire below the trigger.
        let mut slow = StrikeReflex::new(config());
        for k in 0..=2500 {
            let u = 0.5 + 0.1 * k as f64 * dt;
            assert!(!slow.step(&input(u), dt).active, "u = {u}");
        }
    }

    #[test]
    fn a_force_far_above_the_patterns_spread_and_rising_fires() {
        let mut reflex = StrikeReflex::new(config());
        let dt = 1e-3;
        let mut x = input(0.3);
        reflex.step(&x, dt);
        x.force_n = 100e3 + 5.5 * 20e3;
        assert!(reflex.step(&x, dt).active);
        // Far above but falling: already being relieved, no new retraction.
        let mut y = input(0.3);
        let mut fresh = StrikeReflex::new(config());
        y.force_n = 260e3;
        fresh.step(&y, dt);
        y.force_n = 250e3;
        assert!(!fresh.step(&y, dt).active);
    }

    #[test]
    fn off_or_blind_it_does_nothing() {
        let mut off = StrikeReflex::new(ReflexConfig {
            enabled: false,
            ..config()
        });
        assert_eq!(off.step(&input(2.0), 1e-3), ReflexOutput::default());
        let mut blind = StrikeReflex::new(config());
        let mut nan = input(0.5);
        nan.utilisation.drag = f64::NAN;
        assert!(!blind.step(&nan, 1e-3).active);
    }

    #[test]
    fn the_estimated_utilisation_of_a_machine_at_rest_matches_its_geometry() {
        let params = MachineParams::embedded_default().unwrap();
        let model = exc_model::ExcavatorModel::new(&params).unwrap();
        let limits = MachineLimits::new(&params, model.cylinders, 0.55);
        let theta = Vector3::new(0.35, -1.4, -0.5);
        let pose = model.kinematics.forward(&theta);
        let tip = Vector2::new(pose.x_m, pose.z_m);
        let none = limits.utilisation(
            &model.dynamics,
            &theta,
            tip,
            Vector2::zeros(),
            &[0.0; 3],
            &[0.0; 3],
        );
        assert!(none.drag == 0.0 && none.stall == 0.0, "{none:?}");
        assert!(none.lift > 0.0 && none.lift < 0.8, "{none:?}");
        // A downward push at the tip (the soil pushing the bucket down) tips it forward:
        // the force that lifts the base is its remaining moment over the reach.
        let reach = tip.x - params.base.front_idler_x_m;
        let holding = params.base_mass_kg()
            * params.dynamics.gravity_mps2
            * (params.base.front_idler_x_m - params.base.com_x_m);
        let f = (1.0 - none.lift) * holding / reach;
        let at = limits.utilisation(
            &model.dynamics,
            &theta,
            tip,
            Vector2::new(0.0, -f),
            &[0.0; 3],
            &[0.0; 3],
        );
        assert!((at.lift - 1.0).abs() < 1e-9, "{at:?}");
        // A horizontal pull of μ·weight is at the sliding limit.
        let w = params.machine.operating_mass_kg * params.dynamics.gravity_mps2;
        let pull = limits.utilisation(
            &model.dynamics,
            &theta,
            tip,
            Vector2::new(-0.55 * w, 0.0),
            &[0.0; 3],
            &[0.0; 3],
        );
        assert!((pull.drag - 1.0).abs() < 1e-9, "{pull:?}");
        // The bucket cylinder at relief on its head side is at its stall limit.
        let relief = params.hydraulics.relief_pressure_pa;
        let stall = limits.utilisation(
            &model.dynamics,
            &theta,
            tip,
            Vector2::zeros(),
            &[0.0, 0.0, relief],
            &[0.0; 3],
        );
        assert!((stall.stall - 1.0).abs() < 1e-9, "{stall:?}");
    }
}
