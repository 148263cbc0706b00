//! Scenarios (DESIGN §9): the world one digging cycle runs in — soil, terrain, obstacle,
//! the taught trajectory, sensor noise — as a TOML file under `config/scenarios/`, every key
//! overridable from the command line with `--set KEY=VALUE`.
//!
//! Loading starts from the defaults below, merges the file on top (a key the defaults do
//! not have is an error naming the file and the key), then each `--set` (an unknown key is
//! an error naming it and listing its siblings), then checks every range.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use toml::Value;

/// A scenario that could not be loaded, with the file, key and allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read {path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// The reason.
        reason: String,
    },
    /// The file is not valid TOML.
    #[error("{origin}: {reason}")]
    Syntax {
        /// File or `--set`.
        origin: String,
        /// The parser's message.
        reason: String,
    },
    /// A key that no scenario has.
    #[error("{origin}: unknown key `{key}`{hint}")]
    UnknownKey {
        /// File or `--set`.
        origin: String,
        /// The dotted key.
        key: String,
        /// The keys that exist at that level.
        hint: String,
    },
    /// A value of the wrong type.
    #[error("{origin}: `{key}` must be {expected}, got {found}")]
    WrongType {
        /// File or `--set`.
        origin: String,
        /// The dotted key.
        key: String,
        /// The type wanted.
        expected: String,
        /// What was given.
        found: String,
    },
    /// `--set` without `=`.
    #[error("--set {0:?}: expected KEY=VALUE")]
    SetSyntax(String),
    /// A value outside its allowed range.
    #[error("{origin}: `{key}` = {value} is outside {range}")]
    OutOfRange {
        /// File or `--set`.
        origin: String,
        /// The dotted key.
        key: String,
        /// The value.
        value: String,
        /// The allowed range, in words.
        range: String,
    },
}

/// Merges `overlay` into `base`, refusing keys `base` does not have.
pub fn merge(
    base: &mut Value,
    overlay: &Value,
    origin: &str,
    path: &str,
) -> Result<(), ScenarioError> {
    let (Value::Table(base_table), Value::Table(overlay_table)) = (&mut *base, overlay) else {
        return set_checked(base, overlay.clone(), origin, path);
    };
    for (key, value) in overlay_table {
        let dotted = if path.is_empty() {
            key.clone()
        } else {
            format!("{path}.{key}")
        };
        match base_table.get_mut(key) {
            Some(existing) => merge(existing, value, origin, &dotted)?,
            None => {
                return Err(ScenarioError::UnknownKey {
                    origin: origin.to_owned(),
                    key: dotted,
                    hint: known_keys(base_table),
                });
            }
        }
    }
    Ok(())
}

fn known_keys(table: &toml::Table) -> String {
    let keys: Vec<&str> = table.keys().map(String::as_str).collect();
    if keys.is_empty() {
        String::new()
    } else {
        format!(" (known here: {})", keys.join(", "))
    }
}

fn type_name(value: &Value) -> &'static str {
    match value {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a number",
        Value::Boolean(_) => "true or false",
        Value::Datetime(_) => "a date",
        Value::Array(_) => "a list",
        Value::Table(_) => "a table",
    }
}

/// Replaces `slot` with `value` if the types agree (an integer may stand for a number).
fn set_checked(
    slot: &mut Value,
    value: Value,
    origin: &str,
    key: &str,
) -> Result<(), ScenarioError> {
    let value = match (&*slot, value) {
        (Value::Float(_), Value::Integer(i)) => Value::Float(i as f64),
        (existing, value) if std::mem::discriminant(existing) == std::mem::discriminant(&value) => {
            value
        }
        (existing, value) => {
            return Err(ScenarioError::WrongType {
                origin: origin.to_owned(),
                key: key.to_owned(),
                expected: type_name(existing).to_owned(),
                found: value.to_string(),
            });
        }
    };
    *slot = value;
    Ok(())
}

/// Applies one `KEY=VALUE` (dotted key; the value is TOML, or a bare string).
pub fn apply_set(base: &mut Value, assignment: &str) -> Result<(), ScenarioError> {
    let (key, raw) = assignment
        .split_once('=')
        .ok_or_else(|| ScenarioError::SetSyntax(assignment.to_owned()))?;
    let key = key.trim();
    let raw = raw.trim();
    let origin = format!("--set {key}");
    let value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut table) => table.remove("v").unwrap_or(Value::String(raw.to_owned())),
        Err(_) => Value::String(raw.to_owned()),
    };
    let mut slot = &mut *base;
    let mut walked = String::new();
    for part in key.split('.') {
        let Value::Table(table) = slot else {
            return Err(ScenarioError::UnknownKey {
                origin,
                key: key.to_owned(),
                hint: format!(" (`{walked}` is a value, not a table)"),
            });
        };
        let hint = known_keys(table);
        if !walked.is_empty() {
            walked.push('.');
        }
        walked.push_str(part);
        slot = match table.get_mut(part) {
            Some(next) => next,
            None => {
                return Err(ScenarioError::UnknownKey {
                    origin,
                    key: key.to_owned(),
                    hint,
                });
            }
        };
    }
    if slot.is_table() {
        return Err(ScenarioError::WrongType {
            origin,
            key: key.to_owned(),
            expected: "one of its keys (it is a table)".into(),
            found: raw.to_owned(),
        });
    }
    set_checked(slot, value, &origin, key)
}

/// Loads `defaults`, then the file, then the `--set` assignments, into `T`.
pub fn load_layered<T: Serialize + for<'de> Deserialize<'de>>(
    defaults: &T,
    file: Option<(&str, &str)>,
    sets: &[String],
) -> Result<T, ScenarioError> {
    let mut value = Value::try_from(defaults).map_err(|e| ScenarioError::Syntax {
        origin: "defaults".into(),
        reason: e.to_string(),
    })?;
    if let Some((origin, text)) = file {
        let overlay: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ScenarioError::Syntax {
                    origin: origin.to_owned(),
                    reason: e.to_string().trim_end().replace('\n', " "),
                })?;
        merge(&mut value, &Value::Table(overlay), origin, "")?;
    }
    for set in sets {
        apply_set(&mut value, set)?;
    }
    value
        .try_into()
        .map_err(|e: toml::de::Error| ScenarioError::Syntax {
            origin: "scenario".into(),
            reason: e.to_string().trim_end().replace('\n', " "),
        })
}

/// Reads a scenario file by name (`flat-clay`) from `dir`, or by path.
pub fn read_scenario_file(
    dir: &Path,
    name_or_path: &str,
) -> Result<(PathBuf, String), ScenarioError> {
    let path = if name_or_path.ends_with(".toml") || name_or_path.contains('/') {
        PathBuf::from(name_or_path)
    } else {
        dir.join(format!("{name_or_path}.toml"))
    };
    let text = std::fs::read_to_string(&path).map_err(|e| {
        let known = std::fs::read_dir(dir)
            .map(|entries| {
                let mut names: Vec<String> = entries
                    .flatten()
                    .filter_map(|e| {
                        e.file_name()
                            .to_str()
                            .and_then(|n| n.strip_suffix(".toml").map(str::to_owned))
                    })
                    .collect();
                names.sort();
                names.join(", ")
            })
            .unwrap_or_default();
        ScenarioError::Read {
            path: path.display().to_string(),
            reason: format!("{e} (scenarios in {}: {known})", dir.display()),
        }
    })?;
    Ok((path, text))
}

/// Checks `lo <= value <= hi` for a named key.
pub fn check_range(
    key: &str,
    value: f64,
    lo: f64,
    hi: f64,
    unit: &str,
) -> Result<(), ScenarioError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(ScenarioError::OutOfRange {
            origin: "scenario".into(),
            key: key.to_owned(),
            value: value.to_string(),
            range: format!("[{lo}, {hi}] {unit}"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Demo {
        name: String,
        soil: Soil,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Soil {
        preset: String,
        depth_m: f64,
        layers: i64,
    }

    fn defaults() -> Demo {
        Demo {
            name: "d".into(),
            soil: Soil {
                preset: "clay".into(),
                depth_m: 0.5,
                layers: 1,
            },
        }
    }

    #[test]
    fn file_and_sets_layer_over_defaults() {
        let file = "name = \"x\"\n[soil]\ndepth_m = 0.3\n";
        let sets = vec!["soil.preset=sand".to_owned(), "soil.depth_m=1".to_owned()];
        let demo = load_layered(&defaults(), Some(("x.toml", file)), &sets).unwrap();
        assert_eq!(demo.name, "x");
        assert_eq!(demo.soil.preset, "sand");
        assert_eq!(demo.soil.depth_m, 1.0);
    }

    #[test]
    fn unknown_keys_are_named_with_their_siblings() {
        let error = load_layered(&defaults(), None, &["soil.presett=sand".to_owned()]).unwrap_err();
        let text = error.to_string();
        assert!(
            text.contains("soil.presett") && text.contains("preset"),
            "{text}"
        );
        let error =
            load_layered(&defaults(), Some(("f.toml", "[soill]\nx = 1\n")), &[]).unwrap_err();
        assert!(error.to_string().contains("f.toml") && error.to_string().contains("soill"));
    }

    #[test]
    fn wrong_types_and_bad_syntax_are_refused() {
        let error = load_layered(&defaults(), None, &["soil.depth_m=deep".to_owned()]).unwrap_err();
        assert!(matches!(error, ScenarioError::WrongType { .. }), "{error}");
        let error = load_layered(&defaults(), None, &["soil.layers=1.5".to_owned()]).unwrap_err();
        assert!(matches!(error, ScenarioError::WrongType { .. }), "{error}");
        let error = load_layered(&defaults(), None, &["soil".to_owned()]).unwrap_err();
        assert!(matches!(error, ScenarioError::SetSyntax(_)));
        let error = load_layered(&defaults(), None, &["soil=3".to_owned()]).unwrap_err();
        assert!(error.to_string().contains("table"), "{error}");
    }

    #[test]
    fn ranges_name_the_key() {
        let error = check_range("soil.depth_m", -1.0, 0.0, 2.0, "m").unwrap_err();
        assert!(
            error.to_string().contains("soil.depth_m") && error.to_string().contains("[0, 2] m")
        );
        assert!(check_range("k", f64::NAN, 0.0, 1.0, "").is_err());
    }
}

/// The six scenarios shipped in `config/scenarios/` (DESIGN §9), in the thesis's order.
pub const SHIPPED: [&str; 6] = [
    "flat-clay",
    "flat-gravel",
    "slope-clay",
    "slope-gravel",
    "wrong-terrain",
    "buried-pipe",
];

/// The digging world of one cycle. Every key has a default; scenario files override some.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name (the file's stem).
    pub name: String,
    /// One line on what the scenario shows.
    pub description: String,
    /// Seed of sensor noise and terrain roughness.
    pub seed: u64,
    /// The medium.
    pub soil: SoilChoice,
    /// The ground in front of the machine.
    pub terrain: TerrainSpec,
    /// Something buried in the ground.
    pub obstacle: ObstacleSpec,
    /// The taught path the open-loop mode replays.
    pub trajectory: TrajectorySpec,
    /// Sensor imperfections.
    pub sensors: SensorSpec,
    /// Bias of the terrain features handed to the planner (wrong-terrain).
    pub planner: PlannerSpec,
    /// The supervisor's force-overload check.
    pub supervisor: SupervisorSpec,
    /// Faults the simulator injects into what it sends (fault-injection tests).
    pub faults: FaultSpec,
}

/// Faults injected into the simulator's sensor frames from a time on (negative: never).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// From this machine time (s), every pressure frame's checksum byte is inverted.
    pub checksum_from_s: f64,
    /// From this machine time (s), no sensor frames are sent at all.
    pub silence_from_s: f64,
    /// From this machine time (s), every joint IMU frame's rolling counter runs at twice
    /// its rate (each frame skips a value, as if every other frame were lost), its
    /// checksum still valid.
    #[serde(default = "never")]
    pub counter_skip_from_s: f64,
}

fn never() -> f64 {
    -1.0
}

/// Which soil preset of `config/soil.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SoilChoice {
    /// `clay`, `gravel` or `sand`.
    pub preset: String,
}

/// Terrain geometry (machine frame: origin at the boom foot pin, x forward, z up).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainSpec {
    /// Ground height below the boom foot pin at the machine (DESIGN §3: ≈ 2 m).
    pub ground_z_m: f64,
    /// Slope of the ground beyond `slope_start_x_m`, rising away from the machine
    /// (0 = flat; the thesis slopes are ≈ 30–35°, DESIGN §9).
    pub slope_deg: f64,
    /// Where the slope begins.
    pub slope_start_x_m: f64,
    /// Start of the simulated strip.
    pub x_min_m: f64,
    /// End of the simulated strip.
    pub x_max_m: f64,
    /// Cell size of the height profile (DESIGN §8: 1–2 cm).
    pub cell_m: f64,
    /// Amplitude of seeded surface roughness.
    pub roughness_m: f64,
}

impl TerrainSpec {
    /// Height of the undug ground at `x_m`: flat, then the slope beyond `slope_start_x_m`
    /// (the profile `Terrain::sloped` builds, without roughness).
    pub fn ground_z_at_m(&self, x_m: f64) -> f64 {
        self.ground_z_m + (x_m - self.slope_start_x_m).max(0.0) * self.slope_deg.to_radians().tan()
    }
}

/// A buried obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// `none`, `pipe` (a circle in the profile) or `boulder` (a box).
    pub kind: String,
    /// Centre of the obstacle along x.
    pub x_m: f64,
    /// Depth of its top below the original surface.
    pub depth_m: f64,
    /// Pipe radius.
    pub radius_m: f64,
    /// Boulder length along x.
    pub length_m: f64,
    /// Boulder height.
    pub height_m: f64,
    /// Contact stiffness of the bedded obstacle (DESIGN §8: 1–10 MN/m; estimate).
    pub stiffness_n_per_m: f64,
}

/// The taught trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySpec {
    /// File under `config/trajectories/` (or a path).
    pub file: String,
    /// Vertical shift of the whole path (negative: deeper).
    pub depth_offset_m: f64,
}

/// Sensor noise and imperfections (one sigma).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// IMU angle noise.
    pub imu_angle_noise_rad: f64,
    /// IMU rate noise.
    pub imu_rate_noise_rad_s: f64,
    /// Constant IMU angle bias magnitude (drawn per joint from the seed).
    pub imu_angle_bias_rad: f64,
    /// Cylinder pressure noise.
    pub pressure_noise_pa: f64,
    /// GNSS position noise.
    pub gnss_noise_m: f64,
    /// LiDAR range noise.
    pub lidar_noise_m: f64,
    /// LiDAR maximum range.
    pub lidar_range_m: f64,
    /// Fraction of LiDAR returns lost.
    pub lidar_dropout: f64,
}

/// How the planner's terrain features are biased (DESIGN §9 wrong-terrain).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerSpec {
    /// Bias added to the features.
    pub features_bias: FeaturesBias,
}

/// Bias added to the terrain features before planning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeaturesBias {
    /// Added to the maximum depth (negative: the plan digs deeper than the ground is).
    pub max_depth_m: f64,
    /// Added to the slope angle.
    pub slope_deg: f64,
}

/// Supervisor settings of a scenario run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorSpec {
    /// `monitor` (record only) or `enforce` (halt). The force limit is the supervisor's
    /// own (`config/supervisor.toml`), for the process set and headless runs alike.
    pub mode: String,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            name: "default".into(),
            description: String::new(),
            seed: 1,
            soil: SoilChoice {
                preset: "clay".into(),
            },
            terrain: TerrainSpec {
                ground_z_m: -2.0,
                slope_deg: 0.0,
                slope_start_x_m: 6.0,
                x_min_m: 2.0,
                x_max_m: 13.0,
                cell_m: 0.01,
                roughness_m: 0.0,
            },
            obstacle: ObstacleSpec {
                kind: "none".into(),
                x_m: 6.5,
                depth_m: 0.35,
                radius_m: 0.15,
                length_m: 0.4,
                height_m: 0.3,
                stiffness_n_per_m: 5.0e6,
            },
            trajectory: TrajectorySpec {
                file: "flat.toml".into(),
                depth_offset_m: 0.0,
            },
            sensors: SensorSpec {
                imu_angle_noise_rad: 2e-4,
                imu_rate_noise_rad_s: 2e-3,
                imu_angle_bias_rad: 5e-4,
                pressure_noise_pa: 5e4,
                gnss_noise_m: 0.01,
                lidar_noise_m: 0.01,
                lidar_range_m: 30.0,
                lidar_dropout: 0.02,
            },
            planner: PlannerSpec {
                features_bias: FeaturesBias {
                    max_depth_m: 0.0,
                    slope_deg: 0.0,
                },
            },
            supervisor: SupervisorSpec {
                mode: "monitor".into(),
            },
            faults: FaultSpec {
                checksum_from_s: -1.0,
                silence_from_s: -1.0,
                counter_skip_from_s: -1.0,
            },
        }
    }
}

impl Scenario {
    /// Loads `name_or_path` (a name under `dir`, or a path) with `--set` overrides, and
    /// checks every range.
    pub fn load(dir: &Path, name_or_path: &str, sets: &[String]) -> Result<Self, ScenarioError> {
        let (path, text) = read_scenario_file(dir, name_or_path)?;
        let origin = path.display().to_string();
        let scenario: Scenario = load_layered(&Scenario::default(), Some((&origin, &text)), sets)?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Checks every value against its allowed range.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let t = &self.terrain;
        check_range("terrain.ground_z_m", t.ground_z_m, -6.0, 0.0, "m")?;
        check_range("terrain.slope_deg", t.slope_deg, -45.0, 45.0, "deg")?;
        check_range("terrain.x_min_m", t.x_min_m, 0.0, 20.0, "m")?;
        check_range(
            "terrain.x_max_m",
            t.x_max_m,
            t.x_min_m + 1.0,
            30.0,
            "m (at least 1 m past x_min_m)",
        )?;
        check_range(
            "terrain.slope_start_x_m",
            t.slope_start_x_m,
            t.x_min_m,
            t.x_max_m,
            "m",
        )?;
        check_range("terrain.cell_m", t.cell_m, 0.002, 0.05, "m")?;
        check_range("terrain.roughness_m", t.roughness_m, 0.0, 0.2, "m")?;
        let o = &self.obstacle;
        match o.kind.as_str() {
            "none" => {}
            "pipe" | "boulder" => {
                check_range(
                    "obstacle.x_m",
                    o.x_m,
                    t.x_min_m,
                    t.x_max_m,
                    "m (inside the terrain)",
                )?;
                check_range(
                    "obstacle.depth_m",
                    o.depth_m,
                    0.0,
                    5.0,
                    "m below the surface",
                )?;
                check_range("obstacle.radius_m", o.radius_m, 0.01, 2.0, "m")?;
                check_range("obstacle.length_m", o.length_m, 0.01, 5.0, "m")?;
                check_range("obstacle.height_m", o.height_m, 0.01, 5.0, "m")?;
                check_range(
                    "obstacle.stiffness_n_per_m",
                    o.stiffness_n_per_m,
                    1e6,
                    1e7,
                    "N/m (DESIGN §8: 1-10 MN/m)",
                )?;
            }
            other => {
                return Err(ScenarioError::OutOfRange {
                    origin: "scenario".into(),
                    key: "obstacle.kind".into(),
                    value: format!("{other:?}"),
                    range: "{none, pipe, boulder}".into(),
                });
            }
        }
        check_range(
            "trajectory.depth_offset_m",
            self.trajectory.depth_offset_m,
            -2.0,
            2.0,
            "m",
        )?;
        let s = &self.sensors;
        check_range(
            "sensors.imu_angle_noise_rad",
            s.imu_angle_noise_rad,
            0.0,
            0.1,
            "rad",
        )?;
        check_range(
            "sensors.imu_rate_noise_rad_s",
            s.imu_rate_noise_rad_s,
            0.0,
            1.0,
            "rad/s",
        )?;
        check_range(
            "sensors.imu_angle_bias_rad",
            s.imu_angle_bias_rad,
            0.0,
            0.1,
            "rad",
        )?;
        check_range(
            "sensors.pressure_noise_pa",
            s.pressure_noise_pa,
            0.0,
            5e6,
            "Pa",
        )?;
        check_range("sensors.gnss_noise_m", s.gnss_noise_m, 0.0, 10.0, "m")?;
        let f = &self.faults;
        check_range("faults.checksum_from_s", f.checksum_from_s, -1.0, 1e6, "s")?;
        check_range("faults.silence_from_s", f.silence_from_s, -1.0, 1e6, "s")?;
        check_range(
            "faults.counter_skip_from_s",
            f.counter_skip_from_s,
            -1.0,
            1e6,
            "s",
        )?;
        check_range("sensors.lidar_noise_m", s.lidar_noise_m, 0.0, 1.0, "m")?;
        check_range("sensors.lidar_range_m", s.lidar_range_m, 1.0, 200.0, "m")?;
        check_range(
            "sensors.lidar_dropout",
            s.lidar_dropout,
            0.0,
            0.9,
            "(fraction)",
        )?;
        check_range(
            "planner.features_bias.max_depth_m",
            self.planner.features_bias.max_depth_m,
            -2.0,
            2.0,
            "m",
        )?;
        check_range(
            "planner.features_bias.slope_deg",
            self.planner.features_bias.slope_deg,
            -45.0,
            45.0,
            "deg",
        )?;
        if !matches!(self.supervisor.mode.as_str(), "monitor" | "enforce") {
            return Err(ScenarioError::OutOfRange {
                origin: "scenario".into(),
                key: "supervisor.mode".into(),
                value: format!("{:?}", self.supervisor.mode),
                range: "{monitor, enforce}".into(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod scenario_tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_overrides_are_checked() {
        Scenario::default().validate().unwrap();
        let s: Scenario = load_layered(
            &Scenario::default(),
            None,
            &["obstacle.kind=pipe".into(), "obstacle.x_m=40".into()],
        )
        .unwrap();
        let error = s.validate().unwrap_err().to_string();
        assert!(
            error.contains("obstacle.x_m") && error.contains("inside the terrain"),
            "{error}"
        );
        let s: Scenario =
            load_layered(&Scenario::default(), None, &["terrain.slope_deg=95".into()]).unwrap();
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .contains("terrain.slope_deg")
        );
    }
}
