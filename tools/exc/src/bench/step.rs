//! `exc bench step`: the controller's 1 kHz step (state checks, observer, modulator, DMP,
//! IK; DESIGN §12 target ≤ 2 µs here) timed on the machine states of a real headless
//! cycle (flat-clay, modulated), with the observer alone as the baseline of the same run.

use std::path::Path;
use std::time::{Duration, Instant};

use serde::Serialize;

use exc_control::{ControlMode, Controller};
use exc_headless::{CycleSetup, Mode, run_cycle};
use exc_messages::MachineState;
use exc_observer::{MomentumObserver, ObserverInput};

/// The `step` part of the bench JSON.
#[derive(Debug, Serialize)]
pub struct StepReport {
    /// Median of one controller step (ns).
    pub controller_ns_median: f64,
    /// 99th percentile (ns).
    pub controller_ns_p99: f64,
    /// Median of the observer step alone on the same states (ns): the baseline.
    pub observer_ns_median: f64,
    /// Median cost of the timing itself (two `Instant::now`), already subtracted (ns).
    pub timer_ns_median: f64,
    /// Steps timed.
    pub samples: usize,
}

fn median_and_p99(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let at = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    (at(0.5), at(0.99))
}

/// Times controller steps for about `seconds`.
pub fn run(seconds: f64) -> anyhow::Result<StepReport> {
    let config = Path::new("config");
    if !config.is_dir() {
        return Err(crate::InputError(
            "exc bench step reads config/: run it from the repository root".into(),
        )
        .into());
    }
    let setup = CycleSetup::load(config, "flat-clay", &[])?;
    let mut states: Vec<MachineState> = Vec::new();
    run_cycle(&setup, Mode::Modulated, false, |view| {
        states.push(*view.state)
    })?;
    let model = exc_model::ExcavatorModel::new(&setup.sim.machine)?;
    let plan = setup.nominal_plan()?;
    let medium = setup
        .control
        .medium(&setup.sim.scenario.soil.preset, setup.pattern_kind())?;
    let new_controller = || -> anyhow::Result<Controller> {
        let mut c = Controller::new(
            &setup.sim.machine,
            &setup.control,
            setup.dmp,
            setup.pattern.clone(),
            medium,
            ControlMode::Modulated,
        )?;
        c.set_plan(&plan)?;
        Ok(c)
    };

    let mut timer = Vec::new();
    for _ in 0..10_000 {
        let t0 = Instant::now();
        let t1 = Instant::now();
        timer.push((t1 - t0).as_nanos() as f64);
    }
    let (timer_ns, _) = median_and_p99(timer);

    let budget = Duration::from_secs_f64(seconds / 2.0);
    let (mut controller_ns, mut observer_ns) = (Vec::new(), Vec::new());
    let start = Instant::now();
    while start.elapsed() < budget || controller_ns.len() < states.len() {
        let mut controller = new_controller()?;
        for state in &states {
            let t0 = Instant::now();
            std::hint::black_box(controller.step(std::hint::black_box(state)));
            controller_ns.push((t0.elapsed().as_nanos() as f64 - timer_ns).max(0.0));
        }
    }
    let start = Instant::now();
    while start.elapsed() < budget || observer_ns.len() < states.len() {
        let mut observer = MomentumObserver::new(&model, &setup.control.observer)?;
        for s in &states {
            let input = ObserverInput {
                joint_angle_rad: s.joint_angle_rad,
                joint_rate_rad_s: s.joint_rate_rad_s,
                head_pressure_pa: s.head_pressure_pa,
                rod_pressure_pa: s.rod_pressure_pa,
            };
            let t0 = Instant::now();
            let _ = std::hint::black_box(observer.step(std::hint::black_box(&input)));
            observer_ns.push((t0.elapsed().as_nanos() as f64 - timer_ns).max(0.0));
        }
    }
    let samples = controller_ns.len();
    let (controller_ns_median, controller_ns_p99) = median_and_p99(controller_ns);
    let (observer_ns_median, _) = median_and_p99(observer_ns);
    Ok(StepReport {
        controller_ns_median,
        controller_ns_p99,
        observer_ns_median,
        timer_ns_median: timer_ns,
        samples,
    })
}

/// The human-readable line.
pub fn print(r: &StepReport) {
    println!(
        "controller step: median {:.0} ns, p99 {:.0} ns ({} steps); observer alone {:.0} ns; \
         timer overhead {:.0} ns subtracted",
        r.controller_ns_median,
        r.controller_ns_p99,
        r.samples,
        r.observer_ns_median,
        r.timer_ns_median
    );
}
