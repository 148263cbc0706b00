//! Whole headless cycles on the shipped configuration.

use std::path::PathBuf;

use exc_headless::{CycleSetup, Mode, run_cycle};

fn config_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config"))
}

const SCENARIOS: [&str; 6] = [
    "flat-clay",
    "flat-gravel",
    "slope-clay",
    "slope-gravel",
    "wrong-terrain",
    "buried-pipe",
];

#[test]
fn every_scenario_runs_closed_loop_with_bounded_forces_and_exact_mass_balance() {
    for scenario in SCENARIOS {
        let setup = CycleSetup::load(&config_dir(), scenario, &[]).unwrap();
        for mode in [Mode::Nominal, Mode::Modulated] {
            let r = run_cycle(&setup, mode, false, |_| {}).unwrap();
            let label = format!("{scenario} {}", mode.name());
            println!(
                "{label}: payload {:.2} t, overloads {} (lift {}, drag {}, stall {}), peak {:.0} kN, \
                 depth {:.2} m, observer rms {:.1} kN, halt {:?}",
                r.report.payload_t,
                r.report.overload_events,
                r.report.lift_events,
                r.report.drag_events,
                r.report.stall_events,
                r.report.peak_force_n / 1e3,
                r.report.max_depth_m,
                r.observer_rmse_n / 1e3,
                r.halt_reason
            );
            assert!(r.report.payload_t > 0.5, "{label}: digs");
            // A bounded plant: a 38 t machine at relief cannot meet MN-scale soil forces
            // (an FEE near its no-wedge singularity or an end stop feeding energy did).
            assert!(
                r.report.peak_force_n < 2.0e6,
                "{label}: {}",
                r.report.peak_force_n
            );
            assert!(
                r.report.max_depth_m < 1.5,
                "{label}: {}",
                r.report.max_depth_m
            );
            assert!(r.report.mass_balance_error < 1e-6, "{label}");
            assert!(
                r.force_rmse_n.is_some(),
                "{label}: the pattern's clock started"
            );
        }
    }
}

#[test]
fn the_observer_tracks_the_true_external_load_of_a_nominal_cycle() {
    let setup = CycleSetup::load(&config_dir(), "flat-clay", &[]).unwrap();
    let r = run_cycle(&setup, Mode::Nominal, false, |_| {}).unwrap();
    let relative = r.observer_rmse_n / r.peak_external_force_n;
    println!(
        "flat-clay nominal: observer rms {:.1} kN over a peak true load of {:.0} kN ({:.1} %)",
        r.observer_rmse_n / 1e3,
        r.peak_external_force_n / 1e3,
        100.0 * relative
    );
    assert!(relative <= 0.05, "{:.1} %", 100.0 * relative);
    assert_eq!(r.report.overload_events, 0);
    assert!(!r.halted);
}

#[test]
fn a_bad_configuration_is_refused_at_start_naming_the_key() {
    let e = CycleSetup::load(&config_dir(), "flat-clay", &["supervisor.mode=off".into()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("supervisor.mode"), "{e}");
    let e = CycleSetup::load(&config_dir(), "flat-clay", &["soil.preset=sand".into()]);
    assert!(e.is_ok(), "sand has a pattern scale");
}
