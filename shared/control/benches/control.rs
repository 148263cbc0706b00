//! Criterion benches of the 1 kHz control path, component by component: the momentum
//! observer, the modulator, the three tip DMPs, the inverse kinematics, and the whole
//! controller step (which is all of them plus the state checks).
//!
//! `cargo bench -p exc-control`; `exc bench step` reports the controller step's median.

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use exc_control::{ControlConfig, ControlMode, Controller, plan};
use exc_dmp::{Coupling, DmpConfig};
use exc_messages::{Header, MachineState, Validity};
use exc_model::{ExcavatorModel, MachineParams};
use exc_modulator::{ForcePattern, Modulator};
use exc_observer::{MomentumObserver, ObserverInput};

fn config_dir() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config"))
}

fn state(k: u64) -> MachineState {
    let wobble = (k as f64 * 1e-3).sin() * 1e-3;
    MachineState {
        header: Header {
            seq: k,
            stamp_ns: k * 1_000_000,
            ..Default::default()
        },
        joint_angle_rad: [0.35 + wobble, -1.4, -0.5],
        joint_rate_rad_s: [0.01, -0.1, -0.2],
        head_pressure_pa: [12e6, 8e6, 6e6],
        rod_pressure_pa: [0.5e6, 0.5e6, 0.5e6],
        valid: Validity::ALL,
        ..Default::default()
    }
}

fn benches(c: &mut Criterion) {
    let dir = config_dir();
    let params = MachineParams::load(dir.join("excavator.toml")).expect("excavator.toml");
    let model = ExcavatorModel::new(&params).expect("model");
    let control = ControlConfig::load(&dir.join("control.toml")).expect("control.toml");
    let dmp = DmpConfig::load(&dir.join("dmp.toml")).expect("dmp.toml");
    let pattern = ForcePattern::load(&dir.join(&control.modulation.pattern)).expect("pattern file");

    let mut observer = MomentumObserver::new(&model, &control.observer).expect("observer");
    let mut k = 0u64;
    c.bench_function("observer_step", |b| {
        b.iter(|| {
            k += 1;
            let s = state(k);
            observer
                .step(black_box(&ObserverInput {
                    joint_angle_rad: s.joint_angle_rad,
                    joint_rate_rad_s: s.joint_rate_rad_s,
                    head_pressure_pa: s.head_pressure_pa,
                    rod_pressure_pa: s.rod_pressure_pa,
                }))
                .expect("finite")
        })
    });

    let modulator =
        Modulator::new(pattern.clone(), 1.0, control.modulation.f_margin_n).expect("modulator");
    let mut t = 0.0;
    c.bench_function("modulator_step", |b| {
        b.iter(|| {
            t = (t + 1e-3) % 6.5;
            modulator.step(black_box(t), black_box(101e3), 0.0, 0.0)
        })
    });

    let times: Vec<f64> = (0..=6500).map(|k| k as f64 * 1e-3).collect();
    let poses: Vec<[f64; 3]> = times
        .iter()
        .map(|t| {
            let p = t / 6.5;
            [
                8.5 - 4.0 * p,
                -2.0 - 0.4 * (std::f64::consts::PI * p).sin(),
                -1.4 - 0.6 * p,
            ]
        })
        .collect();
    let nominal =
        plan::imitate_plan(&times, &poses, &dmp, 0.0, Header::default(), 0).expect("plan");
    let tip = plan::tip_dmp_of(&nominal, &dmp).expect("dmp");
    let mut states = tip.start_state();
    c.bench_function("tip_dmp_step", |b| {
        b.iter(|| {
            if states[0].s < 0.02 {
                states = tip.start_state();
            }
            tip.step(
                &mut states,
                1e-3,
                [
                    Coupling::new(0.3, 0.0),
                    Coupling::new(0.5, 1.0),
                    Coupling::NONE,
                ],
            )
        })
    });

    let pose = model
        .kinematics
        .forward(&nalgebra::Vector3::new(0.35, -1.4, -0.5));
    c.bench_function("inverse_kinematics", |b| {
        b.iter(|| model.kinematics.inverse_ignoring_limits(black_box(&pose)))
    });

    let medium = control
        .medium("clay", exc_control::PatternKind::Experts)
        .expect("clay");
    let mut controller = Controller::new(
        &params,
        &control,
        dmp,
        pattern,
        medium,
        ControlMode::Modulated,
    )
    .expect("controller");
    controller.set_plan(&nominal).expect("plan");
    let mut k = 0u64;
    c.bench_function("controller_step", |b| {
        b.iter(|| {
            k += 1;
            if k.is_multiple_of(6000) {
                controller.set_plan(&nominal).expect("plan");
            }
            controller.step(black_box(&state(k)))
        })
    });
}

#[allow(missing_docs)] // criterion_group! generates an undocumented function.
mod group {
    use super::*;
    criterion_group!(control, benches);
}
use group::control;
criterion_main!(control);
