//! The terrain fit on scans of the simulated LiDAR (the plant's model of the sensor, with
//! its range noise and dropouts): flat ground, slopes and a dug trench are recovered, and
//! clouds that cannot be trusted are invalid with the reason.

#![allow(clippy::unwrap_used)]

use exc_messages::LidarPoint;
use exc_plant::lidar::{LidarParams, scan};
use exc_plant::terrain::{Terrain, TerrainGrid};
use exc_terrain::{FeatureConfig, extract};
use nalgebra::Point2;
use rand::SeedableRng;

fn config() -> FeatureConfig {
    let text = include_str!("../../../config/lidar-features.toml");
    let config: FeatureConfig = toml::from_str(text).unwrap();
    config.validate().unwrap();
    config
}

fn grid() -> TerrainGrid {
    TerrainGrid {
        x_min_m: 2.0,
        x_max_m: 13.0,
        cell_m: 0.01,
        width_m: 1.8,
    }
}

/// One scan at the LiDAR's noise (1 cm) and dropout (2 %), boom at 0.4 rad.
fn scanned(terrain: &Terrain, seed: u64) -> Vec<LidarPoint> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    scan(terrain, 0.4, &LidarParams::default(), &mut rng)
        .unwrap()
        .1
}

#[test]
fn flat_ground_has_no_slope_and_no_dip() {
    let terrain = Terrain::flat(&grid(), -2.0).unwrap();
    for seed in 1..=5 {
        let f = extract(&scanned(&terrain, seed), seed, &config());
        assert!(f.valid, "{}", f.invalid_reason.as_str());
        assert!(f.slope_rad.to_degrees().abs() < 1.0, "{f:?}");
        assert_eq!(f.max_depth_m, 0.0, "{f:?}");
        assert!(f.fit_rms_m < 0.02, "{f:?}");
        assert!(f.points_used > 500);
    }
}

#[test]
fn a_slope_is_recovered_within_a_degree() {
    for degrees in [-15.0f64, 10.0, 20.0, 30.0] {
        let terrain = Terrain::sloped(&grid(), -2.0, 3.0, degrees.to_radians(), None).unwrap();
        let f = extract(&scanned(&terrain, 7), 7, &config());
        assert!(f.valid, "{degrees}°: {}", f.invalid_reason.as_str());
        let error = f.slope_rad.to_degrees() - degrees;
        assert!(
            error.abs() < 1.0,
            "{degrees}°: fitted {:.2}°",
            f.slope_rad.to_degrees()
        );
    }
}

#[test]
fn a_slope_whose_foot_is_inside_the_strip_is_fitted_beyond_the_foot() {
    // Flat to 6 m, then 30° (slope-clay): the whole strip is a knee no line fits.
    let terrain = Terrain::sloped(&grid(), -2.0, 6.0, 30f64.to_radians(), None).unwrap();
    let f = extract(&scanned(&terrain, 5), 5, &config());
    assert!(f.valid, "{}", f.invalid_reason.as_str());
    let error = f.slope_rad.to_degrees() - 30.0;
    assert!(error.abs() < 1.0, "fitted {:.2}°", f.slope_rad.to_degrees());
    // The line is the face's own: at 8 m it is the ground.
    let z8 = f.line_slope * 8.0 + f.line_offset_m;
    let truth = -2.0 + 2.0 * 30f64.to_radians().tan();
    assert!((z8 - truth).abs() < 0.03, "{z8} vs {truth}");
    // The profile the features carry is the ground itself, the knee included: flat
    // before the foot, where the fitted line is 0.5 m below it at 5 m.
    let p = &f.profile;
    assert!(
        p.z_m.len() >= 20 && p.step_m <= 0.25,
        "{} cells of {} m",
        p.z_m.len(),
        p.step_m
    );
    for x in [5.0, 5.5, 6.5, 7.0, 8.0, 9.0] {
        let ground = -2.0 + (x - 6.0f64).max(0.0) * 30f64.to_radians().tan();
        let z = p.z_at(x).unwrap();
        assert!((z - ground).abs() < 0.05, "at {x} m: {z} vs {ground}");
    }
    let line5 = f.line_slope * 5.0 + f.line_offset_m;
    assert!(p.z_at(5.0).unwrap() - line5 > 0.4);
}

#[test]
fn a_trench_is_found_with_its_depth_within_two_centimetres() {
    for (depth, centre, sigma) in [(0.4, 7.0, 0.6), (0.8, 6.0, 0.9), (0.25, 8.0, 0.5)] {
        let points: Vec<Point2<f64>> = (0..=1100)
            .map(|k| {
                let x = 2.0 + 0.01 * k as f64;
                let u: f64 = (x - centre) / sigma;
                Point2::new(x, -2.0 - depth * (-0.5 * u * u).exp())
            })
            .collect();
        let terrain = Terrain::from_points(&grid(), &points).unwrap();
        let f = extract(&scanned(&terrain, 3), 3, &config());
        assert!(f.valid, "{depth} m: {}", f.invalid_reason.as_str());
        assert!(
            (f.max_depth_m + depth).abs() < 0.02,
            "{depth} m deep: fitted {:.3} m",
            f.max_depth_m
        );
        assert!((f.gaussian_center_m - centre).abs() < 0.1, "{f:?}");
        assert!(f.slope_rad.to_degrees().abs() < 1.0, "{f:?}");
    }
}

#[test]
fn a_dug_trench_s_floor_behind_its_near_wall_is_marked_unseen() {
    // The third cut of `exc run`: flat to 5.3 m, a steep near wall down to a floor 1 m
    // deep from 5.9 m to 7.5 m, the far wall back up to the surface at 8.5 m.
    let ground = |x: f64| {
        if x < 5.3 {
            -2.0
        } else if x < 5.9 {
            -2.0 - (x - 5.3) / 0.6
        } else if x < 7.5 {
            -3.0
        } else if x < 8.5 {
            -3.0 + (x - 7.5)
        } else {
            -2.0
        }
    };
    let points: Vec<Point2<f64>> = (0..=1100)
        .map(|k| {
            let x = 2.0 + 0.01 * k as f64;
            Point2::new(x, ground(x))
        })
        .collect();
    let terrain = Terrain::from_points(&grid(), &points).unwrap();
    let p = extract(&scanned(&terrain, 4), 4, &config()).profile;
    let cells = p.z_m.as_slice();
    assert_eq!(p.observed.len(), cells.len());
    let x_of = |k: usize| p.x0_m + k as f64 * p.step_m;
    let unseen: Vec<f64> = (0..cells.len())
        .filter(|&k| !p.observed(k))
        .map(x_of)
        .collect();
    // The cab looks down the far wall and onto most of the floor, not into the near
    // wall's shadow.
    assert!(
        !unseen.is_empty() && unseen.iter().all(|x| (5.3..7.0).contains(x)),
        "unseen at {unseen:?}"
    );
    for (k, &z) in cells.iter().enumerate() {
        let (x, truth) = (x_of(k), ground(x_of(k)));
        if p.observed(k) {
            assert!((z - truth).abs() < 0.1, "seen at {x} m: {z} vs {truth}");
        } else {
            // Interpolated across the hole: the corner cut, above the ground.
            assert!(z > truth - 0.02, "unseen at {x} m: {z} vs {truth}");
        }
    }
    assert!(
        unseen.iter().any(|&x| p.z_at(x).unwrap() - ground(x) > 0.2),
        "the hole's interpolation is well above the floor somewhere"
    );
}

#[test]
fn clouds_that_cannot_be_trusted_are_invalid_with_the_reason() {
    let terrain = Terrain::flat(&grid(), -2.0).unwrap();
    let good = scanned(&terrain, 1);
    let nan = LidarPoint {
        x_m: f32::NAN,
        y_m: 0.0,
        z_m: f32::NAN,
        intensity: 0.5,
    };
    let cases: Vec<(&str, Vec<LidarPoint>)> = vec![
        ("empty", Vec::new()),
        ("NaN only", vec![nan; 5000]),
        ("too sparse", good.iter().step_by(200).copied().collect()),
        (
            "outside the strip",
            good.iter().map(|p| LidarPoint { y_m: 3.0, ..*p }).collect(),
        ),
    ];
    for (name, cloud) in cases {
        let f = extract(&cloud, 1, &config());
        assert!(!f.valid, "{name}: {f:?}");
        assert!(
            f.invalid_reason.as_str().contains("cells"),
            "{name}: {}",
            f.invalid_reason.as_str()
        );
    }
    // Points scattered a metre up and down: not this model's ground.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let noisy: Vec<LidarPoint> = good
        .iter()
        .map(|p| LidarPoint {
            z_m: p.z_m + (rand::RngExt::random::<f32>(&mut rng) - 0.5) * 2.0,
            ..*p
        })
        .collect();
    let f = extract(&noisy, 1, &config());
    assert!(!f.valid, "{f:?}");
    assert!(
        f.invalid_reason.as_str().contains("residual"),
        "{}",
        f.invalid_reason.as_str()
    );
}

#[test]
fn bad_settings_name_their_key() {
    let mut c = config();
    c.cell_m = 0.0;
    assert!(c.validate().unwrap_err().to_string().contains("cell_m"));
    let mut c = config();
    c.sigma_range_m = [1.0, 0.5];
    assert!(
        c.validate()
            .unwrap_err()
            .to_string()
            .contains("sigma_range_m")
    );
    let text = include_str!("../../../config/lidar-features.toml").replace("cell_m", "cell");
    let e = toml::from_str::<FeatureConfig>(&text)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cell"), "{e}");
}
