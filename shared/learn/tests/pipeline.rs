//! The demonstration → log → dataset pipeline in process: a simulated operator's log,
//! written in the recorder's layout, is segmented back into the cycles the plant's truth
//! saw, and a log without the channels or with a gap is refused with the channel and time.

#![allow(clippy::unwrap_used)]

use std::io::Cursor;
use std::path::PathBuf;

use exc_control::ControlConfig;
use exc_dmp::DmpConfig;
use exc_learn::dataset::{Encoder, read_series, segment};
use exc_learn::demo::{DemoSettings, run_demos};
use exc_learn::operator::OperatorClass;
use exc_messages::{Sample, channels};
use exc_model::ExcavatorModel;
use exc_plant::simulator::SimConfig;
use exc_record::McapLog;
use exc_terrain::FeatureConfig;

fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

struct Demo {
    bytes: Vec<u8>,
    cycles: Vec<exc_learn::demo::DemoCycle>,
}

/// `cycles` of an expert on a slope (at most `max_passes` per spot), logged like `exc
/// demos` logs them; `keep(step)` says which states are written (all, for a good log).
fn demo_log(slope_deg: f64, cycles: usize, max_passes: usize, keep: impl Fn(u64) -> bool) -> Demo {
    let sets = [
        format!("terrain.slope_deg={slope_deg}"),
        "terrain.slope_start_x_m=4.5".to_string(),
    ];
    let config = SimConfig::load(&config_dir(), "flat-clay", &sets).unwrap();
    let control = ControlConfig::load(&config_dir().join("control.toml")).unwrap();
    let mut log = McapLog::new(
        Cursor::new(Vec::new()),
        &[("operator", "expert"), ("terrain", "test")],
    )
    .unwrap();
    let cloud = channels::find(channels::POINT_CLOUD_NAME).unwrap();
    let settings = DemoSettings {
        class: OperatorClass::Expert,
        cycles,
        seed: 5,
        max_passes,
    };
    let cycles = run_demos(&config, &control.transfer, &settings, |output, state| {
        let step = output.truth.step;
        if keep(step) {
            log.write_message(&channels::MACHINE_STATE, state).unwrap();
        }
        if step % 10 == 0 {
            log.write_message(&channels::SIM_GROUND_TRUTH, &output.truth)
                .unwrap();
        }
        if let Some((header, points)) = &output.cloud
            && step % 500 == 0
        {
            log.write(cloud, Sample::Cloud(header, points)).unwrap();
        }
        Ok(())
    })
    .unwrap();
    Demo {
        bytes: log.finish(&[]).unwrap().into_inner(),
        cycles,
    }
}

fn features() -> FeatureConfig {
    let text = std::fs::read_to_string(config_dir().join("lidar-features.toml")).unwrap();
    toml::from_str(&text).unwrap()
}

/// The shipped machine, controller, DMP and LiDAR-feature settings the dataset uses.
struct Setup {
    model: ExcavatorModel,
    control: ControlConfig,
    dmp: DmpConfig,
    features: FeatureConfig,
}

impl Setup {
    fn load() -> Self {
        let params = exc_model::MachineParams::load(config_dir().join("excavator.toml")).unwrap();
        Self {
            model: ExcavatorModel::new(&params).unwrap(),
            control: ControlConfig::load(&config_dir().join("control.toml")).unwrap(),
            dmp: DmpConfig::load(&config_dir().join("dmp.toml")).unwrap(),
            features: features(),
        }
    }

    fn encoder(&self) -> Encoder<'_> {
        Encoder {
            model: &self.model,
            control: &self.control,
            dmp: &self.dmp,
            features: &self.features,
        }
    }
}

#[test]
fn segmentation_finds_every_demonstrated_cycle_within_25_ms() {
    // Fresh ground every cycle. (A second cut into a trench can start at its dug edge
    // while the tip moves slowly: there the LiDAR's ground, ≈ 1 cm low, puts contact
    // ≈ 20 ms late — measured 22 ms, see the notes of issue 6.)
    let demo = demo_log(15.0, 4, 1, |_| true);
    let series = read_series(&demo.bytes).unwrap();
    let setup = Setup::load();
    let found = segment(&series, &setup.model, &setup.features);
    assert_eq!(
        found.cycles.len(),
        demo.cycles.len(),
        "skipped: {:?}",
        found.skipped
    );
    for (seg, truth) in found.cycles.iter().zip(&demo.cycles) {
        let start = series.states[seg.start].header.stamp_ns;
        let end = series.states[seg.end].header.stamp_ns;
        let (t0, t1) = (truth.contact_ns.unwrap(), truth.weighed_ns.unwrap());
        let (d0, d1) = (
            start.abs_diff(t0) as f64 * 1e-6,
            end.abs_diff(t1) as f64 * 1e-6,
        );
        println!(
            "cycle {} pass {}: contact off by {d0:.0} ms ({}), end by {d1:.0} ms ({})",
            truth.index,
            truth.pass,
            start > t0,
            end > t1
        );
        // 25 ms: on the plant of issue 12 (weaker lip, heaped fill) one fresh-ground contact
        // was measured 22 ms late — the LiDAR's ground ≈ 1 cm low at a slower approach, as
        // in the trench case above; the base did not move in this session.
        assert!(
            d0 <= 25.0 && d1 <= 25.0,
            "cycle {}: {d0} ms, {d1} ms",
            truth.index
        );
    }

    // Encoded: the features see the slope, the path is normalised, the force is there.
    let encoder = setup.encoder();
    let mut skipped = Vec::new();
    let samples = encoder
        .samples("test", &series, &found, &mut skipped)
        .unwrap();
    assert_eq!(samples.len(), 4, "{skipped:?}");
    for s in &samples {
        assert_eq!(s.operator, "expert");
        let slope_deg = s.features.slope_rad.to_degrees();
        assert!((slope_deg - 15.0).abs() < 2.0, "slope {slope_deg}°");
        assert!(s.force_n.iter().copied().fold(0.0, f64::max) > 50e3);
        assert!(s.payload_t.is_some_and(|t| t > 1.0));
    }
}

#[test]
fn a_log_with_a_gap_or_without_a_channel_is_refused_naming_it() {
    // States missing from 2.0 s to 2.2 s of machine time.
    let demo = demo_log(0.0, 1, 1, |step| !(2000..2200).contains(&step));
    let err = read_series(&demo.bytes).unwrap_err().to_string();
    assert!(
        err.contains("/machine_state") && err.contains("gap") && err.contains("t = 1.999"),
        "{err}"
    );

    let mut log = McapLog::new(Cursor::new(Vec::new()), &[]).unwrap();
    log.write_message(
        &channels::MACHINE_STATE,
        &exc_messages::MachineState::default(),
    )
    .unwrap();
    let bytes = log.finish(&[]).unwrap().into_inner();
    let err = read_series(&bytes).unwrap_err().to_string();
    assert!(err.contains("/lidar/points"), "{err}");
    assert!(read_series(b"not a log").is_err());
}

#[test]
fn the_shipped_model_plans_held_out_expert_cycles_within_a_stated_path_error() {
    // Expert cycles on a 20° slope: a terrain the shipped model was not trained on.
    let card = std::fs::read_to_string(config_dir().join("planner/model.toml")).unwrap();
    assert!(
        card.contains("validation_terrains = [\"slope-20\"]"),
        "{card}"
    );
    let policy = exc_policy::Policy::load(&config_dir().join("planner/model.toml")).unwrap();
    let demo = demo_log(20.0, 3, 1, |_| true);
    let series = read_series(&demo.bytes).unwrap();
    let setup = Setup::load();
    let found = segment(&series, &setup.model, &setup.features);
    let encoder = setup.encoder();
    let samples = encoder
        .samples("held-out", &series, &found, &mut Vec::new())
        .unwrap();
    assert_eq!(samples.len(), 3);
    for s in &samples {
        let planned = policy.predict(&exc_learn::learned::input_of(s)).unwrap();
        let path = exc_learn::learned::path_of(&planned, &s.features.surface, &setup.dmp).unwrap();
        let rmse = exc_learn::learned::path_rmse_m(&path, &s.path);
        println!(
            "held-out cycle at {:.1} s: planned tip path RMSE {rmse:.3} m",
            s.start_s
        );
        // Stated bound: 0.30 m (the experts' own cycle-to-cycle spread is ≈ 0.14 m on
        // fresh ground; `exc train` measured 0.24 m over its 42 held-out cycles, fresh and
        // in trenches, against 0.39 m for the mean training cycle).
        assert!(rmse < 0.30, "{rmse}");
    }
}
