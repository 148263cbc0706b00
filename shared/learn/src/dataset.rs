//! From operator logs to training samples (thesis §3.2–3.3): read the channels a log
//! needs, segment its digging cycles, and turn each into what the planner learns from —
//! the terrain features seen before the cycle, the tip path normalised to 6.5 s and
//! encoded as DMPs — and what the modulator follows: the estimated tip force over the
//! normalised cycle.
//!
//! Segmentation (thesis §3.2): a cycle starts when the bucket tip (forward kinematics of
//! the decoded joint angles) reaches the ground as the last LiDAR scan before it shows
//! the ground, and ends when, after digging, the tip is 0.5 m above that same ground.
//! The force is the momentum observer's estimate, run offline on the logged states as the
//! controller runs it online, so a real machine's log needs nothing a simulator adds.

use std::collections::BTreeMap;

use exc_control::ControlConfig;
use exc_dmp::DmpConfig;
use exc_messages::{Header, LidarPoint, MachineState, SimGroundTruth, channels};
use exc_model::ExcavatorModel;
use exc_observer::{MomentumObserver, ObserverInput};
use exc_terrain::FeatureConfig;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use exc_plant::weighing::Weighing;

pub use exc_planning::{NORMALISED_S, PROFILE_SAMPLES};
/// After ground contact the tip counts as having dug once this far below the ground (m).
pub const DUG_M: f64 = 0.05;
/// A cycle ends at its weighing (DESIGN §9): the tip this far above the scanned ground
/// after digging (m).
pub use exc_plant::weighing::WEIGH_HEIGHT_M as END_HEIGHT_M;
/// A cycle shorter than this is a graze, longer a stop: neither is segmented (s).
pub const CYCLE_RANGE_S: (f64, f64) = (2.0, 20.0);
/// Largest gap between two decoded states before a log is refused (s; the machine sends
/// them at 1 kHz).
pub const MAX_STATE_GAP_S: f64 = 0.05;
/// Largest gap between two LiDAR scans (s; a scanner runs at 10 Hz, `exc demos` logs 2).
pub const MAX_SCAN_GAP_S: f64 = 2.0;

/// The channels of a log that the dataset needs, decoded.
#[derive(Debug, Clone, Default)]
pub struct LogSeries {
    /// `/machine_state`, in order.
    pub states: Vec<MachineState>,
    /// `/lidar/points`: stamp and points (machine frame).
    pub scans: Vec<(u64, Vec<LidarPoint>)>,
    /// `/sim/ground_truth` when the log has it (simulated logs): stamp and bucket soil (kg).
    pub truth: Vec<(u64, f64)>,
    /// The writer's header metadata (operator, terrain, …) as the channels carry it.
    pub metadata: BTreeMap<String, String>,
    /// Why the log ended early, if it did (what was read before is used).
    pub truncated: Option<String>,
    /// The stretches of the log that could not be read (skipped).
    pub damage: Vec<exc_record::Damage>,
}

fn ns_to_s(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// Reads the channels of `bytes` (an MCAP log) that the dataset needs; a log without
/// them, with undecodable messages or with gaps is refused, naming the channel and time.
pub fn read_series(bytes: &[u8]) -> Result<LogSeries, LearnError> {
    let state_topic = exc_record::topic_of(channels::MACHINE_STATE.name);
    let cloud_topic = exc_record::topic_of(channels::POINT_CLOUD_NAME);
    let truth_topic = exc_record::topic_of(channels::SIM_GROUND_TRUTH.name);
    let mut series = LogSeries::default();
    let mut bad: Option<String> = None;
    let summary = exc_record::visit_log(bytes, |topic, log_time, data| {
        if bad.is_some() {
            return;
        }
        let at = || format!("at t = {:.3} s", ns_to_s(log_time));
        if topic == state_topic {
            match serde_json::from_slice::<MachineState>(data) {
                Ok(state) => series.states.push(state),
                Err(e) => {
                    bad = Some(format!(
                        "channel {topic}: undecodable message {}: {e}",
                        at()
                    ))
                }
            }
        } else if topic == cloud_topic {
            let points = serde_json::from_slice::<serde_json::Value>(data)
                .ok()
                .and_then(|json| exc_record::decode_cloud(&json));
            match points {
                Some(points) => series.scans.push((log_time, points)),
                None => bad = Some(format!("channel {topic}: undecodable point cloud {}", at())),
            }
        } else if topic == truth_topic {
            match serde_json::from_slice::<SimGroundTruth>(data) {
                Ok(truth) => series
                    .truth
                    .push((truth.header.stamp_ns, truth.bucket_soil_kg)),
                Err(e) => {
                    bad = Some(format!(
                        "channel {topic}: undecodable message {}: {e}",
                        at()
                    ))
                }
            }
        }
    })
    .map_err(|e| LearnError::Input(e.to_string()))?;
    if let Some(bad) = bad {
        return Err(LearnError::Input(bad));
    }
    series.truncated = summary.truncated;
    series.damage = summary.damage;
    series.metadata = summary
        .channel_metadata
        .get(&state_topic)
        .cloned()
        .unwrap_or_default();
    if series.states.is_empty() {
        return Err(LearnError::Input(format!(
            "no messages on channel {state_topic}"
        )));
    }
    if series.scans.is_empty() {
        return Err(LearnError::Input(format!(
            "no messages on channel {cloud_topic}"
        )));
    }
    let stamps = series.states.iter().map(|s| s.header.stamp_ns);
    check_gaps(&state_topic, stamps, MAX_STATE_GAP_S)?;
    check_gaps(
        &cloud_topic,
        series.scans.iter().map(|s| s.0),
        MAX_SCAN_GAP_S,
    )?;
    Ok(series)
}

fn check_gaps(
    topic: &str,
    stamps: impl Iterator<Item = u64>,
    max_s: f64,
) -> Result<(), LearnError> {
    let mut last: Option<u64> = None;
    for stamp in stamps {
        if let Some(before) = last {
            if stamp < before {
                return Err(LearnError::Input(format!(
                    "channel {topic}: time goes back at t = {:.3} s (from {:.3} s)",
                    ns_to_s(stamp),
                    ns_to_s(before)
                )));
            }
            let gap = ns_to_s(stamp - before);
            if gap > max_s {
                return Err(LearnError::Input(format!(
                    "channel {topic}: a gap of {gap:.3} s at t = {:.3} s (at most {max_s} s)",
                    ns_to_s(before)
                )));
            }
        }
        last = Some(stamp);
    }
    Ok(())
}

/// How far past a profile's ends its end height is used (m).
pub const HOLD_BEYOND_M: f64 = 1.0;

/// A ground profile from one scan: (x, z) cell medians, x increasing.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundProfile(Vec<(f64, f64)>);

impl GroundProfile {
    /// The profile of `points` with the feature extractor's strip and cells.
    pub fn of_scan(points: &[LidarPoint], config: &FeatureConfig) -> Self {
        let (mut cells, _) = exc_terrain::profile(points, config);
        cells.sort_by(|a, b| a.0.total_cmp(&b.0));
        Self(cells)
    }

    /// The ground height at `x_m`: interpolated across holes (cells the scanner could not
    /// see, e.g. a trench floor behind its wall), held for [`HOLD_BEYOND_M`] past the
    /// ends, None farther out.
    pub fn z_at(&self, x_m: f64) -> Option<f64> {
        let cells = &self.0;
        let (first, last) = (cells.first()?, cells.last()?);
        if x_m <= first.0 {
            return (first.0 - x_m <= HOLD_BEYOND_M).then_some(first.1);
        }
        if x_m >= last.0 {
            return (x_m - last.0 <= HOLD_BEYOND_M).then_some(last.1);
        }
        let i = cells
            .partition_point(|c| c.0 < x_m)
            .clamp(1, cells.len() - 1);
        let (a, b) = (cells[i - 1], cells[i]);
        Some(a.1 + (b.1 - a.1) * (x_m - a.0) / (b.0 - a.0))
    }
}

/// One segmented cycle: indices into the series' states and the scan it was judged on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// First state at or below the ground.
    pub start: usize,
    /// First state 0.5 m above it after digging.
    pub end: usize,
    /// The last scan before `start`.
    pub scan: usize,
}

/// The cycles of a log and what could not be made one.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Segmentation {
    /// The cycles, in order.
    pub cycles: Vec<Segment>,
    /// Contacts that did not make a cycle: time (s) and why.
    pub skipped: Vec<(f64, String)>,
}

/// Profile cells of the segmentation's ground (m).
pub const SEGMENT_CELL_M: f64 = 0.02;

/// Half width of the tip's smoothing window (states: ±10 ms at 1 kHz).
pub const SMOOTH_HALF_WINDOW: usize = 10;

/// Each point replaced by the mean of the points within `half` of it (fewer at the ends).
fn centred_mean(points: &[(f64, f64)], half: usize) -> Vec<(f64, f64)> {
    let mut prefix = Vec::with_capacity(points.len() + 1);
    prefix.push((0.0, 0.0));
    for (i, p) in points.iter().enumerate() {
        let (x, z) = prefix[i];
        prefix.push((x + p.0, z + p.1));
    }
    (0..points.len())
        .map(|i| {
            let (lo, hi) = (i.saturating_sub(half), (i + half + 1).min(points.len()));
            let n = (hi - lo) as f64;
            (
                (prefix[hi].0 - prefix[lo].0) / n,
                (prefix[hi].1 - prefix[lo].1) / n,
            )
        })
        .collect()
}

/// Finds the digging cycles of `series` (see the module's description).
pub fn segment(
    series: &LogSeries,
    model: &ExcavatorModel,
    features: &FeatureConfig,
) -> Segmentation {
    // Finer cells than the feature fit's: a cell straddling a trench's edge reads the
    // ground low by up to half its drop, which shifts contact and end by ~10 ms per cm.
    let fine = FeatureConfig {
        cell_m: SEGMENT_CELL_M.min(features.cell_m),
        ..*features
    };
    let profiles: Vec<GroundProfile> = series
        .scans
        .iter()
        .map(|(_, points)| GroundProfile::of_scan(points, &fine))
        .collect();
    // The tip from the decoded joint angles, smoothed by a centred moving average (the
    // log is read offline): IMU noise would otherwise cross a threshold early.
    let raw: Vec<(f64, f64)> = series
        .states
        .iter()
        .map(|s| {
            let tip = model.kinematics.forward(&s.joint_angle_rad.into());
            (tip.x_m, tip.z_m)
        })
        .collect();
    let tips = centred_mean(&raw, SMOOTH_HALF_WINDOW);
    let mut out = Segmentation::default();
    let mut scan = None::<usize>;
    // (start index, scan index, its weighing)
    let mut open: Option<(usize, usize, Weighing<()>)> = None;
    for (i, state) in series.states.iter().enumerate() {
        let stamp = state.header.stamp_ns;
        // The newest scan at or before this state (only used to start a cycle).
        let mut next = scan.map_or(0, |s| s + 1);
        while next < series.scans.len() && series.scans[next].0 <= stamp {
            scan = Some(next);
            next += 1;
        }
        let (tip_x, tip_z) = tips[i];
        let t = ns_to_s(stamp);
        match open {
            None => {
                let Some(s) = scan else { continue };
                if profiles[s].z_at(tip_x).is_some_and(|z| tip_z <= z) {
                    open = Some((i, s, Weighing::new()));
                }
            }
            Some((start, s, mut weighing)) => {
                let t0 = ns_to_s(series.states[start].header.stamp_ns);
                let Some(ground) = profiles[s].z_at(tip_x) else {
                    out.skipped
                        .push((t0, "the tip left the scanned ground".into()));
                    open = None;
                    continue;
                };
                let height = tip_z - ground;
                let weighed = weighing.sample(height <= -DUG_M, height, || ());
                if t - t0 > CYCLE_RANGE_S.1 {
                    out.skipped.push((
                        t0,
                        format!("no end within {} s of ground contact", CYCLE_RANGE_S.1),
                    ));
                    open = None;
                } else if weighed {
                    if t - t0 < CYCLE_RANGE_S.0 {
                        out.skipped.push((
                            t0,
                            format!("{:.2} s from contact to the end: a graze", t - t0),
                        ));
                    } else {
                        out.cycles.push(Segment {
                            start,
                            end: i,
                            scan: s,
                        });
                    }
                    open = None;
                } else if !weighing.has_dug() && height > END_HEIGHT_M {
                    // Touched and left without digging.
                    open = None;
                } else {
                    open = Some((start, s, weighing));
                }
            }
        }
    }
    if let Some((start, _, _)) = open {
        out.skipped.push((
            ns_to_s(series.states[start].header.stamp_ns),
            "the log ends inside the cycle".into(),
        ));
    }
    out
}

/// One DMP dimension of a sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DmpDim {
    /// Start y0.
    pub start: f64,
    /// Goal g.
    pub goal: f64,
    /// Basis weights.
    pub weights: Vec<f64>,
}

/// The terrain features a sample was seen with (exc-terrain's fit of the scan before it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SampleFeatures {
    /// Slope of the working surface (rad).
    pub slope_rad: f64,
    /// Deepest point below the fitted line (m, ≤ 0).
    pub max_depth_m: f64,
    /// Fitted line offset b (m).
    pub line_offset_m: f64,
    /// Fit residual (m).
    pub fit_rms_m: f64,
    /// The fitted ground (line and Gaussian).
    pub surface: exc_policy::Surface,
}

/// One cycle of the dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// The log it came from.
    pub file: String,
    /// Operator class from the log's metadata (`unknown` without).
    pub operator: String,
    /// Terrain name from the log's metadata (`unknown` without).
    pub terrain: String,
    /// What made the log, from its metadata (`exc demos` says it is simulated).
    pub source: String,
    /// Ground contact (s, log time).
    pub start_s: f64,
    /// Contact → 0.5 m above the ground (s).
    pub cycle_s: f64,
    /// Soil in the bucket at the end (t), when the log has the simulator's truth.
    pub payload_t: Option<f64>,
    /// The terrain features before the cycle.
    pub features: SampleFeatures,
    /// Joint angles at contact (rad).
    pub start_joint_rad: [f64; 3],
    /// The cycle as three tip DMPs (x, z, φ) at τ = 6.5 s.
    pub dmp: [DmpDim; 3],
    /// The tip path (x, z, φ) normalised to 6.5 s, every 50 ms.
    pub path: Vec<[f64; 3]>,
    /// The estimated tip force (N) normalised likewise (window means).
    pub force_n: Vec<f64>,
}

/// What turning a log into samples needs.
pub struct Encoder<'a> {
    /// The machine.
    pub model: &'a ExcavatorModel,
    /// Controller settings (the observer's).
    pub control: &'a ControlConfig,
    /// DMP settings (τ, basis, gains) the planner and controller use.
    pub dmp: &'a DmpConfig,
    /// The LiDAR feature extractor's settings.
    pub features: &'a FeatureConfig,
}

/// `values` at `t` (times increasing), linearly interpolated.
fn interpolate(times: &[f64], values: &[[f64; 3]], t: f64) -> [f64; 3] {
    let i = times.partition_point(|x| *x < t).clamp(1, times.len() - 1);
    let (t0, t1) = (times[i - 1], times[i]);
    let w = if t1 > t0 {
        ((t - t0) / (t1 - t0)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (a, b) = (values[i - 1], values[i]);
    [0, 1, 2].map(|d| a[d] + (b[d] - a[d]) * w)
}

impl Encoder<'_> {
    /// The estimated tip force at every state (0 where the state was invalid).
    pub fn forces(&self, series: &LogSeries) -> Result<Vec<f64>, LearnError> {
        let mut observer = MomentumObserver::new(self.model, &self.control.observer)
            .map_err(|e| LearnError::Input(format!("observer: {e}")))?;
        let mut restart = false;
        Ok(series
            .states
            .iter()
            .map(|state| {
                if !(state.valid.joints && state.valid.pressures) {
                    restart = true;
                    return 0.0;
                }
                if restart {
                    observer.reset();
                    restart = false;
                }
                let input = ObserverInput {
                    joint_angle_rad: state.joint_angle_rad,
                    joint_rate_rad_s: state.joint_rate_rad_s,
                    head_pressure_pa: state.head_pressure_pa,
                    rod_pressure_pa: state.rod_pressure_pa,
                };
                match observer.step(&input) {
                    Ok(e) => e.force_norm_n,
                    Err(_) => {
                        restart = true;
                        0.0
                    }
                }
            })
            .collect())
    }

    /// The samples of `series` (file name `file`); cycles that cannot be encoded are
    /// added to `skipped` with the reason.
    pub fn samples(
        &self,
        file: &str,
        series: &LogSeries,
        segmentation: &Segmentation,
        skipped: &mut Vec<(f64, String)>,
    ) -> Result<Vec<Sample>, LearnError> {
        let forces = self.forces(series)?;
        let meta = |key: &str| {
            series
                .metadata
                .get(key)
                .cloned()
                .unwrap_or_else(|| "unknown".into())
        };
        let mut samples = Vec::new();
        for seg in &segmentation.cycles {
            let states = &series.states[seg.start..=seg.end];
            let t0 = ns_to_s(states[0].header.stamp_ns);
            let cycle_s = ns_to_s(states[states.len() - 1].header.stamp_ns) - t0;
            if states
                .iter()
                .any(|s| !(s.valid.joints && s.valid.pressures))
            {
                skipped.push((t0, "invalid sensor data inside the cycle".into()));
                continue;
            }
            let features =
                exc_terrain::extract(&series.scans[seg.scan].1, seg.scan as u64, self.features);
            if !features.valid {
                skipped.push((
                    t0,
                    format!(
                        "no valid terrain features before it: {}",
                        features.invalid_reason.as_str()
                    ),
                ));
                continue;
            }
            let scale = NORMALISED_S / cycle_s;
            let times: Vec<f64> = states
                .iter()
                .map(|s| (ns_to_s(s.header.stamp_ns) - t0) * scale)
                .collect();
            let poses: Vec<[f64; 3]> = states
                .iter()
                .map(|s| {
                    let p = self.model.kinematics.forward(&s.joint_angle_rad.into());
                    [p.x_m, p.z_m, p.phi_rad]
                })
                .collect();
            let plan = match exc_control::plan::imitate_plan(
                &times,
                &poses,
                self.dmp,
                features.slope_rad,
                Header::default(),
                0,
            ) {
                Ok(plan) => plan,
                Err(e) => {
                    skipped.push((t0, format!("DMP encoding failed: {e}")));
                    continue;
                }
            };
            let step = NORMALISED_S / (PROFILE_SAMPLES - 1) as f64;
            let path: Vec<[f64; 3]> = (0..PROFILE_SAMPLES)
                .map(|k| interpolate(&times, &poses, k as f64 * step))
                .collect();
            let cycle_forces = &forces[seg.start..=seg.end];
            let force_n: Vec<f64> = (0..PROFILE_SAMPLES)
                .map(|k| {
                    let (lo, hi) = (k as f64 * step - step / 2.0, k as f64 * step + step / 2.0);
                    let window: Vec<f64> = times
                        .iter()
                        .zip(cycle_forces)
                        .filter(|(t, _)| (lo..hi).contains(*t))
                        .map(|(_, f)| *f)
                        .collect();
                    window.iter().sum::<f64>() / window.len().max(1) as f64
                })
                .collect();
            let end_ns = states[states.len() - 1].header.stamp_ns;
            let payload_t = nearest_truth(&series.truth, end_ns).map(|kg| kg / 1000.0);
            samples.push(Sample {
                file: file.to_owned(),
                operator: meta("operator"),
                terrain: meta("terrain"),
                source: meta("source"),
                start_s: t0,
                cycle_s,
                payload_t,
                features: SampleFeatures {
                    slope_rad: features.slope_rad,
                    max_depth_m: features.max_depth_m,
                    line_offset_m: features.line_offset_m,
                    fit_rms_m: features.fit_rms_m,
                    surface: crate::learned::surface_of(&features),
                },
                start_joint_rad: states[0].joint_angle_rad,
                dmp: plan.dims.map(|d| DmpDim {
                    start: d.start,
                    goal: d.goal,
                    weights: d.weights.as_slice().to_vec(),
                }),
                path,
                force_n,
            });
        }
        Ok(samples)
    }
}

/// The truth's bucket soil nearest `stamp_ns` (within 20 ms).
fn nearest_truth(truth: &[(u64, f64)], stamp_ns: u64) -> Option<f64> {
    let i = truth.partition_point(|t| t.0 < stamp_ns);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|k| truth.get(k))
        .min_by_key(|t| t.0.abs_diff(stamp_ns))
        .filter(|t| t.0.abs_diff(stamp_ns) <= 20_000_000)
        .map(|t| t.1)
}

/// Mean and standard deviation of `values` (sample sd; 0 for one value).
pub fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n.max(2) - 1) as f64;
    (mean, var.sqrt())
}

/// The force pattern of `samples`: mean and sd at each normalised time (s).
pub fn force_pattern(samples: &[&Sample]) -> Vec<(f64, f64, f64)> {
    let step = NORMALISED_S / (PROFILE_SAMPLES - 1) as f64;
    (0..PROFILE_SAMPLES)
        .map(|k| {
            let values: Vec<f64> = samples.iter().map(|s| s.force_n[k]).collect();
            let (mean, sd) = mean_sd(&values);
            (k as f64 * step, mean, sd)
        })
        .collect()
}

/// The force pattern of `samples` per terrain (the logs' terrain metadata), each keyed by
/// the mean slope its cycles' features measured: (terrain, slope, cycles, pattern), in
/// slope order — what `config/expert/patterns.toml` holds.
pub fn terrain_patterns(samples: &[&Sample]) -> Vec<TerrainPattern> {
    let mut by: BTreeMap<&str, Vec<&Sample>> = BTreeMap::new();
    for s in samples {
        by.entry(s.terrain.as_str()).or_default().push(s);
    }
    let mut out: Vec<TerrainPattern> = by
        .into_iter()
        .map(|(terrain, mine)| TerrainPattern {
            terrain: terrain.to_owned(),
            slope_rad: mine.iter().map(|s| s.features.slope_rad).sum::<f64>() / mine.len() as f64,
            cycles: mine.len(),
            pattern: force_pattern(&mine),
        })
        .collect();
    out.sort_by(|a, b| a.slope_rad.total_cmp(&b.slope_rad));
    out
}

/// One terrain's pattern.
#[derive(Debug, Clone, PartialEq)]
pub struct TerrainPattern {
    /// The terrain's name (log metadata).
    pub terrain: String,
    /// The mean slope of its cycles' features (rad).
    pub slope_rad: f64,
    /// Cycles it is the mean of.
    pub cycles: usize,
    /// (t, mean, sd) over the normalised cycle.
    pub pattern: Vec<(f64, f64, f64)>,
}

/// The pattern-set file (`config/expert/patterns.toml`'s format) of `terrains`.
pub fn pattern_set_toml(terrains: &[TerrainPattern], description: &str, source: &str) -> String {
    let mut text = format!(
        "# Expert force patterns by terrain (DESIGN §6, thesis §3.3; issue 14), written by\n\
         # `exc dataset`: for each terrain of the demonstrations, the mean and spread of the\n\
         # estimated tip force over the experts' cycles on it (contact to 0.5 m above the\n\
         # ground, normalised to 6.5 s), keyed by the mean slope its cycles' features\n\
         # measured. The controller follows the one of each plan's terrain slope.\n\
         description = \"{}\"\n\
         source = \"{}\"\n",
        description.replace('"', "'"),
        source.replace('"', "'")
    );
    for t in terrains {
        text.push_str(&format!(
            "\n[[terrain]]\nname = \"{}\"\nslope_rad = {:.5}\ncycles = {}\n",
            t.terrain.replace('"', "'"),
            t.slope_rad,
            t.cycles
        ));
        for (time, mean, sd) in &t.pattern {
            text.push_str(&format!(
                "\n[[terrain.sample]]\nt_s = {time:.3}\nmean_n = {:.1}\nsd_n = {:.1}\n",
                mean.max(0.0),
                sd.max(0.0)
            ));
        }
    }
    text
}

/// One row of the operators' table (thesis Table 3.2).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OperatorRow {
    /// Operator class.
    pub operator: String,
    /// Cycles.
    pub cycles: usize,
    /// Contact → 0.5 m above ground (s).
    pub cycle_s_mean: f64,
    /// Its sd.
    pub cycle_s_sd: f64,
    /// Payload (t), over the cycles that have it.
    pub payload_t_mean: Option<f64>,
    /// Its sd.
    pub payload_t_sd: Option<f64>,
    /// Peak estimated force (N), mean over cycles.
    pub peak_force_n_mean: f64,
}

/// The operators' table of `samples`, one row per operator class in name order.
pub fn operator_table(samples: &[Sample]) -> Vec<OperatorRow> {
    let mut by: BTreeMap<&str, Vec<&Sample>> = BTreeMap::new();
    for s in samples {
        by.entry(s.operator.as_str()).or_default().push(s);
    }
    by.into_iter()
        .map(|(operator, mine)| {
            let times: Vec<f64> = mine.iter().map(|s| s.cycle_s).collect();
            let payloads: Vec<f64> = mine.iter().filter_map(|s| s.payload_t).collect();
            let peaks: Vec<f64> = mine
                .iter()
                .map(|s| s.force_n.iter().copied().fold(0.0, f64::max))
                .collect();
            let (t, t_sd) = mean_sd(&times);
            let (p, p_sd) = mean_sd(&payloads);
            OperatorRow {
                operator: operator.to_owned(),
                cycles: mine.len(),
                cycle_s_mean: t,
                cycle_s_sd: t_sd,
                payload_t_mean: (!payloads.is_empty()).then_some(p),
                payload_t_sd: (!payloads.is_empty()).then_some(p_sd),
                peak_force_n_mean: mean_sd(&peaks).0,
            }
        })
        .collect()
}

/// The pattern file (`config/expert/pattern.toml`'s format) of `pattern`.
pub fn pattern_toml(pattern: &[(f64, f64, f64)], description: &str, source: &str) -> String {
    let mut text = format!(
        "# Expert force pattern (DESIGN §6, thesis §3.3), written by `exc dataset`: the mean\n\
         # and spread of the estimated tip force (momentum observer on the logged states) over\n\
         # the experts' cycles, from ground contact to the tip 0.5 m above the ground,\n\
         # normalised to 6.5 s.\n\
         description = \"{}\"\n\
         source = \"{}\"\n",
        description.replace('"', "'"),
        source.replace('"', "'")
    );
    for (t, mean, sd) in pattern {
        text.push_str(&format!(
            "\n[[sample]]\nt_s = {t:.3}\nmean_n = {:.1}\nsd_n = {:.1}\n",
            mean.max(0.0),
            sd.max(0.0)
        ));
    }
    text
}
