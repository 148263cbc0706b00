//! A log's report (`exc report`, DESIGN §11): an MCAP log of `exc run --record` or `exc
//! sim --record` becomes a short Markdown report with three SVG plots —
//!
//! * `force.svg`: the estimated tip force against the expert pattern's band (mean ± sd,
//!   as the controller followed it) and, when the log has the plant's truth, the true
//!   external load (thesis Fig. 4.2 style);
//! * `path.svg`: the bucket-tip path over the terrain profile the LiDAR saw before the
//!   first cut and after the last;
//! * `payload.svg`: the soil in the bucket per cycle;
//!
//! and the supervisor's events (state changes, would-halts, waits). A truncated log (a
//! killed recorder) is reported up to where it ends, and the report says so.
//!
//! No file I/O: the log comes in as bytes, the report goes out as strings.

use std::collections::BTreeMap;

use exc_messages::{
    ControllerStatus, CyclePhase, ForceEstimate, NominalPlan, SimGroundTruth, SupervisorStatus,
    TerrainFeatures, channels,
};
use exc_terrain::FeatureConfig;
use plotters::prelude::*;

/// Why a log could not be reported.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Not an MCAP log, or nothing in it to report.
    #[error("{0}")]
    Log(String),
    /// A plot could not be drawn.
    #[error("plot {file}: {reason}")]
    Plot {
        /// The plot's file name.
        file: &'static str,
        /// What went wrong.
        reason: String,
    },
}

/// A bucket that held this much soil (kg) and was then emptied into the truck ended a
/// cycle (logs without controller status). Estimate: a third of the rated load.
pub const POUR_MIN_KG: f64 = 1000.0;

/// Series are kept at this period (s): 1 kHz channels are thinned to 100 Hz.
pub const SAMPLE_S: f64 = 0.01;

/// One sample of the force channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcePoint {
    /// Time since the log's first message (s).
    pub t_s: f64,
    /// The observer's estimate |f| (N); NaN when the estimate was invalid.
    pub estimate_n: f64,
    /// The scaled pattern the controller followed (N; 0 outside the digging phase).
    pub pattern_n: f64,
    /// Its spread (N).
    pub pattern_sd_n: f64,
}

/// One sample of the plant's truth (simulator logs only).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthPoint {
    /// Time since the log's first message (s).
    pub t_s: f64,
    /// Bucket tip (m, machine frame).
    pub tip_x_m: f64,
    /// Bucket tip height (m).
    pub tip_z_m: f64,
    /// |true external load on the bucket| (N).
    pub force_n: f64,
    /// Soil in the bucket (kg).
    pub bucket_kg: f64,
    /// Soil poured into the truck so far (kg).
    pub dumped_kg: f64,
}

/// Something the supervisor did or said.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Time since the log's first message (s).
    pub t_s: f64,
    /// What, in words.
    pub text: String,
}

/// The overload episode states of a truth sample (older logs have no `relief_stalled`).
#[derive(serde::Deserialize)]
struct OverloadFlags {
    base_lifted: bool,
    base_dragged: bool,
    #[serde(default)]
    relief_stalled: bool,
}

/// One digging cycle as the log shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleRow {
    /// The controller's cycle number (0 for a log without controller status).
    pub cycle: u64,
    /// When it started and ended (s since the log's start).
    pub span_s: (f64, f64),
    /// Most soil in the bucket during the cycle (t; needs the truth).
    pub max_bucket_t: Option<f64>,
    /// Soil poured into the truck during the cycle (t; needs the truth).
    pub dumped_t: Option<f64>,
    /// Largest estimated tip force (N; none when the log has no estimate).
    pub peak_estimate_n: Option<f64>,
    /// Largest true external load (N; needs the truth).
    pub peak_true_n: Option<f64>,
    /// Lift, drag and stall episodes that began in the cycle, and the time any overload
    /// was on in it (s; both need the truth).
    pub overloads: Option<([u32; 3], f64)>,
}

/// A terrain profile: the scan's time (s since the log's start) and its (x, z) cells.
pub type Profile = (f64, Vec<(f64, f64)>);

/// What a log holds, thinned for plotting.
#[derive(Debug, Clone, Default)]
pub struct Analysis {
    /// Metadata records by name (scenario, mode, recorder statistics, …).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Why reading stopped before the end, if it did.
    pub truncated: Option<String>,
    /// The stretches of the log that could not be read (skipped, everything else read).
    pub damage: Vec<exc_record::Damage>,
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Duration from the first to the last message (s).
    pub duration_s: f64,
    /// The force channel.
    pub force: Vec<ForcePoint>,
    /// The plant's truth, when the log has it.
    pub truth: Vec<TruthPoint>,
    /// Every change of the plant's overload episodes (lift, drag, stall), from every truth
    /// sample (not thinned): when, and the new state.
    pub overload_changes: Vec<(f64, [bool; 3])>,
    /// Terrain profile of the first and the last LiDAR scan.
    pub profiles: Option<(Profile, Profile)>,
    /// Controller status changes: (t, cycle, phase).
    pub phases: Vec<(f64, u64, CyclePhase)>,
    /// The supervisor's events (timed from its first status: in lockstep it stamps them
    /// with its own monotonic clock).
    pub events: Vec<Event>,
    /// Every terrain feature fit (s since the log's start, fit).
    pub features: Vec<(f64, TerrainFeatures)>,
    /// Every plan, in the order logged (the planner stamps plans with its own clock).
    pub plans: Vec<NominalPlan>,
}

/// Reads `bytes` (an MCAP log); `strip` is the LiDAR feature extraction's digging strip
/// (`config/lidar-features.toml`), used for the terrain profiles.
pub fn analyse(bytes: &[u8], strip: &FeatureConfig) -> Result<Analysis, ReportError> {
    let force_topic = exc_record::topic_of(channels::FORCE_ESTIMATE.name);
    let truth_topic = exc_record::topic_of(channels::SIM_GROUND_TRUTH.name);
    let cloud_topic = exc_record::topic_of(channels::POINT_CLOUD_NAME);
    let controller_topic = exc_record::topic_of(channels::CONTROLLER_STATUS.name);
    let supervisor_topic = exc_record::topic_of(channels::SUPERVISOR_STATUS.name);
    let features_topic = exc_record::topic_of(channels::TERRAIN_FEATURES.name);
    let plan_topic = exc_record::topic_of(channels::NOMINAL_PLAN.name);
    let mut a = Analysis::default();
    // Features at their log time, timed once the log's start is known (they do not set
    // it: a fit is not a control-loop sample).
    let mut features: Vec<(u64, TerrainFeatures)> = Vec::new();
    let mut plans: Vec<NominalPlan> = Vec::new();
    let (mut t0, mut t0_supervisor): (Option<u64>, Option<u64>) = (None, None);
    let mut last_ns = 0u64;
    let (mut last_force, mut last_truth) = (None::<u64>, None::<u64>);
    let mut first_cloud: Option<(f64, Vec<exc_messages::LidarPoint>)> = None;
    let mut last_cloud: Option<(f64, Vec<exc_messages::LidarPoint>)> = None;
    let mut last_supervisor: Option<SupervisorStatus> = None;
    let bin = |ns: u64| ns / (SAMPLE_S * 1e9) as u64;
    let summary = exc_record::visit_log(bytes, |topic, log_time, data| {
        *a.counts.entry(topic.to_owned()).or_default() += 1;
        // The control loop's channels share machine time. The supervisor stamps its
        // status with its own monotonic clock in lockstep: its events are timed from its
        // first status. Others (heartbeats, the recorder's status) are only counted.
        if topic == supervisor_topic {
            let start = *t0_supervisor.get_or_insert(log_time);
            let t_s = log_time.saturating_sub(start) as f64 * 1e-9;
            if let Ok(s) = serde_json::from_slice::<SupervisorStatus>(data) {
                if let Some(text) = supervisor_change(last_supervisor.as_ref(), &s) {
                    a.events.push(Event { t_s, text });
                }
                last_supervisor = Some(s);
            }
            return;
        }
        if topic == features_topic {
            if let Ok(f) = serde_json::from_slice::<TerrainFeatures>(data) {
                features.push((log_time, f));
            }
            return;
        }
        if topic == plan_topic {
            if let Ok(p) = serde_json::from_slice::<NominalPlan>(data) {
                plans.push(p);
            }
            return;
        }
        let machine_time = [&force_topic, &truth_topic, &cloud_topic, &controller_topic]
            .iter()
            .any(|t| t.as_str() == topic);
        if !machine_time {
            return;
        }
        let start = *t0.get_or_insert(log_time);
        last_ns = last_ns.max(log_time);
        let t_s = log_time.saturating_sub(start) as f64 * 1e-9;
        if topic == force_topic {
            if last_force == Some(bin(log_time)) {
                return;
            }
            if let Ok(e) = serde_json::from_slice::<ForceEstimate>(data) {
                last_force = Some(bin(log_time));
                a.force.push(ForcePoint {
                    t_s,
                    estimate_n: if e.valid { e.force_norm_n } else { f64::NAN },
                    pattern_n: e.pattern_force_n,
                    pattern_sd_n: e.pattern_sd_n,
                });
            }
        } else if topic == truth_topic {
            // Overload episodes are judged on every sample; the rest is thinned.
            if let Ok(o) = serde_json::from_slice::<OverloadFlags>(data) {
                let state = [o.base_lifted, o.base_dragged, o.relief_stalled];
                if a.overload_changes
                    .last()
                    .map_or(state != [false; 3], |c| c.1 != state)
                {
                    a.overload_changes.push((t_s, state));
                }
            }
            if last_truth == Some(bin(log_time)) {
                return;
            }
            if let Ok(truth) = serde_json::from_slice::<SimGroundTruth>(data) {
                last_truth = Some(bin(log_time));
                a.truth.push(TruthPoint {
                    t_s,
                    tip_x_m: truth.tip.x_m,
                    tip_z_m: truth.tip.z_m,
                    force_n: truth.external.force_x_n.hypot(truth.external.force_z_n),
                    bucket_kg: truth.bucket_soil_kg,
                    dumped_kg: truth.dumped_soil_kg,
                });
            }
        } else if topic == cloud_topic {
            let points = serde_json::from_slice::<serde_json::Value>(data)
                .ok()
                .and_then(|json| exc_record::decode_cloud(&json));
            if let Some(points) = points {
                if first_cloud.is_none() {
                    first_cloud = Some((t_s, points));
                } else {
                    last_cloud = Some((t_s, points));
                }
            }
        } else if topic == controller_topic
            && let Ok(s) = serde_json::from_slice::<ControllerStatus>(data)
            && a.phases
                .last()
                .is_none_or(|&(_, c, p)| (c, p) != (s.cycle, s.phase))
        {
            a.phases.push((t_s, s.cycle, s.phase));
        }
    })
    .map_err(|e| ReportError::Log(e.to_string()))?;
    let Some(start) = t0 else {
        return Err(ReportError::Log("the log has no messages to report".into()));
    };
    a.metadata = summary.metadata;
    a.truncated = summary.truncated;
    a.damage = summary.damage;
    a.duration_s = (last_ns - start) as f64 * 1e-9;
    let since = |ns: u64| ns.saturating_sub(start) as f64 * 1e-9;
    a.features = features.into_iter().map(|(ns, f)| (since(ns), f)).collect();
    a.plans = plans;
    let profile = |(t, points): (f64, Vec<exc_messages::LidarPoint>)| {
        (t, exc_terrain::profile(&points, strip).0)
    };
    a.profiles = match (first_cloud, last_cloud) {
        (Some(first), Some(last)) => Some((profile(first), profile(last))),
        (Some(first), None) => {
            let p = profile(first);
            Some((p.clone(), p))
        }
        _ => None,
    };
    Ok(a)
}

fn supervisor_change(before: Option<&SupervisorStatus>, now: &SupervisorStatus) -> Option<String> {
    let state = |s: &SupervisorStatus| format!("{:?}", s.state).to_lowercase();
    let halted = |s: &SupervisorStatus| {
        let detail = s.halt_detail.as_str();
        format!(
            "halted: {:?}{}",
            s.halt_reason,
            if detail.is_empty() {
                String::new()
            } else {
                format!(" ({detail})")
            }
        )
    };
    let describe = |s: &SupervisorStatus| match s.state {
        exc_messages::SupervisorState::Halted => halted(s),
        _ => state(s),
    };
    let Some(before) = before else {
        return Some(format!("supervisor {} ({:?} mode)", describe(now), now.mode).to_lowercase());
    };
    if before.state != now.state || before.halt_reason != now.halt_reason {
        return Some(format!("supervisor {}", describe(now)));
    }
    if now.would_halt_count > before.would_halt_count {
        return Some(format!(
            "would halt (monitor mode): estimated force over the limit, {} time(s) so far, {:.0} kN peak",
            now.would_halt_count,
            now.max_force_n / 1e3
        ));
    }
    if before.waiting_for != now.waiting_for {
        let why = now.waiting_for.as_str();
        return Some(if why.is_empty() {
            "no longer waiting".to_owned()
        } else {
            format!("the machine waits: {why}")
        });
    }
    None
}

impl Analysis {
    /// The cycles: one per controller cycle number that reached digging, or the whole log
    /// as one when it has no controller status (`exc sim`).
    pub fn cycles(&self) -> Vec<CycleRow> {
        let mut spans: Vec<(u64, f64, f64)> = Vec::new();
        for &(t, cycle, _) in &self.phases {
            match spans.last_mut() {
                Some(last) if last.0 == cycle => last.2 = t,
                _ => {
                    if let Some(last) = spans.last_mut() {
                        last.2 = t;
                    }
                    spans.push((cycle, t, t));
                }
            }
        }
        if let Some(last) = spans.last_mut() {
            last.2 = self.duration_s;
        }
        let digging = |cycle: u64| {
            self.phases
                .iter()
                .any(|&(_, c, p)| c == cycle && p == CyclePhase::Digging)
        };
        if spans.is_empty() {
            spans = self.pours();
        } else {
            spans.retain(|&(cycle, _, _)| digging(cycle));
        }
        spans
            .into_iter()
            .map(|(cycle, from, to)| {
                let inside = |t: f64| t >= from && t <= to;
                let truth: Vec<&TruthPoint> = self.truth.iter().filter(|p| inside(p.t_s)).collect();
                let has_truth = !truth.is_empty();
                let max =
                    |f: &dyn Fn(&TruthPoint) -> f64| truth.iter().map(|p| f(p)).fold(0.0, f64::max);
                CycleRow {
                    cycle,
                    span_s: (from, to),
                    max_bucket_t: has_truth.then(|| max(&|p| p.bucket_kg) / 1e3),
                    dumped_t: match (truth.first(), truth.last()) {
                        (Some(a), Some(b)) => Some((b.dumped_kg - a.dumped_kg) / 1e3),
                        _ => None,
                    },
                    peak_estimate_n: self
                        .force
                        .iter()
                        .filter(|p| inside(p.t_s) && p.estimate_n.is_finite())
                        .map(|p| p.estimate_n)
                        .reduce(f64::max),
                    peak_true_n: has_truth.then(|| max(&|p| p.force_n)),
                    overloads: has_truth.then(|| self.overloads_in(from, to)),
                }
            })
            .collect()
    }

    /// Episodes that began in `from..=to` (per kind) and the time any overload was on.
    fn overloads_in(&self, from: f64, to: f64) -> ([u32; 3], f64) {
        let mut episodes = [0u32; 3];
        let mut on_s = 0.0;
        let mut state = [false; 3];
        let mut since = from;
        for &(t, next) in &self.overload_changes {
            if t > to {
                break;
            }
            if t >= from {
                for k in 0..3 {
                    episodes[k] += u32::from(next[k] && !state[k]);
                }
                if state.iter().any(|s| *s) {
                    on_s += t - since;
                }
                since = t;
            }
            state = next;
        }
        if state.iter().any(|s| *s) {
            on_s += to - since.max(from);
        }
        (episodes, on_s)
    }

    /// Without controller status (an operator's log, `exc sim`): a cycle ends where a
    /// pour has emptied the bucket (it held at least [`POUR_MIN_KG`], then less than a
    /// tenth of that); the whole log is one cycle when there was no pour.
    fn pours(&self) -> Vec<(u64, f64, f64)> {
        let mut spans = Vec::new();
        let (mut from, mut loaded) = (0.0, false);
        for p in &self.truth {
            if p.bucket_kg >= POUR_MIN_KG {
                loaded = true;
            } else if loaded && p.bucket_kg < 0.1 * POUR_MIN_KG && p.dumped_kg > 0.0 {
                spans.push((spans.len() as u64, from, p.t_s));
                (from, loaded) = (p.t_s, false);
            }
        }
        if spans.is_empty() || from < self.duration_s - 1.0 {
            spans.push((spans.len() as u64, from, self.duration_s));
        }
        spans
    }

    /// The plan the controller followed in `cycle`: the last one logged for it.
    pub fn plan_for(&self, cycle: u64) -> Option<&NominalPlan> {
        self.plans.iter().rev().find(|p| p.cycle == cycle)
    }

    /// The terrain fit a plan was made from (s since the log's start, fit), when the log
    /// has it.
    pub fn features_of(&self, plan: &NominalPlan) -> Option<&(f64, TerrainFeatures)> {
        if !plan.from_features {
            return None;
        }
        self.features
            .iter()
            .find(|(_, f)| f.header.stamp_ns == plan.features_stamp_ns)
    }

    /// RMS of the estimate minus the pattern where the pattern is defined (N).
    pub fn force_rmse_n(&self) -> Option<f64> {
        rms(self
            .force
            .iter()
            .filter(|p| p.pattern_n > 0.0 && p.estimate_n.is_finite())
            .map(|p| p.estimate_n - p.pattern_n))
    }

    /// RMS of |estimate| minus |true load| at the same 10 ms samples (N).
    pub fn observer_rmse_n(&self) -> Option<f64> {
        let truth: BTreeMap<u64, f64> = self
            .truth
            .iter()
            .map(|p| ((p.t_s / SAMPLE_S).round() as u64, p.force_n))
            .collect();
        rms(self.force.iter().filter_map(|p| {
            let t = truth.get(&((p.t_s / SAMPLE_S).round() as u64))?;
            p.estimate_n.is_finite().then(|| p.estimate_n - t)
        }))
    }
}

fn rms(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    (n > 0).then(|| (sum / n as f64).sqrt())
}

/// A plot: its file name and SVG text.
#[derive(Debug, Clone, PartialEq)]
pub struct Plot {
    /// File name, e.g. `force.svg`.
    pub file: &'static str,
    /// The SVG document.
    pub svg: String,
}

/// The report: Markdown that refers to the plots by file name, and the plots.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// `report.md`.
    pub markdown: String,
    /// The SVG files it shows.
    pub plots: Vec<Plot>,
}

const SIZE: (u32, u32) = (900, 420);

fn plot_error(file: &'static str) -> impl Fn(String) -> ReportError {
    move |reason| ReportError::Plot { file, reason }
}

/// A padded range over `values` (ignoring NaN), at least `min_span` wide.
fn range(values: impl Iterator<Item = f64>, min_span: f64) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return 0.0..min_span;
    }
    let pad = ((hi - lo) * 0.05).max(min_span * 0.05);
    let (lo, hi) = (lo - pad, hi + pad);
    if hi - lo < min_span {
        let mid = 0.5 * (lo + hi);
        return mid - 0.5 * min_span..mid + 0.5 * min_span;
    }
    lo..hi
}

fn force_plot(a: &Analysis) -> Result<Plot, ReportError> {
    const FILE: &str = "force.svg";
    let err = plot_error(FILE);
    let kn = |n: f64| n / 1e3;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let y_hi = a
            .force
            .iter()
            .flat_map(|p| [p.estimate_n, p.pattern_n + p.pattern_sd_n])
            .chain(a.truth.iter().map(|p| p.force_n))
            .filter(|v| v.is_finite())
            .fold(10e3, f64::max);
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Tip force: estimate, expert pattern (mean ± sd) and truth",
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..a.duration_s.max(1.0), 0.0..kn(y_hi) * 1.05)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("time since the log's start, s")
            .y_desc("force, kN")
            .draw()
            .map_err(|e| err(e.to_string()))?;
        // The band, one polygon per stretch where the pattern is defined.
        let band_style = RGBColor(120, 120, 120).mix(0.25).filled();
        for stretch in a
            .force
            .split(|p| p.pattern_n <= 0.0)
            .filter(|s| s.len() > 1)
        {
            let upper = stretch
                .iter()
                .map(|p| (p.t_s, kn(p.pattern_n + p.pattern_sd_n)));
            let lower = stretch
                .iter()
                .rev()
                .map(|p| (p.t_s, kn((p.pattern_n - p.pattern_sd_n).max(0.0))));
            chart
                .draw_series(std::iter::once(Polygon::new(
                    upper.chain(lower).collect::<Vec<_>>(),
                    band_style,
                )))
                .map_err(|e| err(e.to_string()))?;
            chart
                .draw_series(LineSeries::new(
                    stretch.iter().map(|p| (p.t_s, kn(p.pattern_n))),
                    BLACK.stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?;
        }
        if !a.truth.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    a.truth.iter().map(|p| (p.t_s, kn(p.force_n))),
                    RED.stroke_width(1),
                ))
                .map_err(|e| err(e.to_string()))?
                .label("true external load (plant)")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
        }
        chart
            .draw_series(LineSeries::new(
                a.force
                    .iter()
                    .filter(|p| p.estimate_n.is_finite())
                    .map(|p| (p.t_s, kn(p.estimate_n))),
                BLUE.stroke_width(1),
            ))
            .map_err(|e| err(e.to_string()))?
            .label("estimate (momentum observer)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
        chart
            .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
            .map_err(|e| err(e.to_string()))?
            .label("expert pattern (grey: ± sd)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(Plot { file: FILE, svg })
}

fn path_plot(a: &Analysis) -> Result<Option<Plot>, ReportError> {
    const FILE: &str = "path.svg";
    let err = plot_error(FILE);
    if a.truth.is_empty() && a.profiles.is_none() {
        return Ok(None);
    }
    let empty = Vec::new();
    let (before, after) = match &a.profiles {
        Some(((_, b), (_, l))) => (b, l),
        None => (&empty, &empty),
    };
    let xs = a
        .truth
        .iter()
        .map(|p| p.tip_x_m)
        .chain(before.iter().chain(after).map(|p| p.0));
    let zs = a
        .truth
        .iter()
        .map(|p| p.tip_z_m)
        .chain(before.iter().chain(after).map(|p| p.1));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Bucket-tip path over the terrain (LiDAR profile before and after)",
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(range(xs, 2.0), range(zs, 1.0))
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("x forward of the boom foot, m")
            .y_desc("z, m")
            .draw()
            .map_err(|e| err(e.to_string()))?;
        let brown = RGBColor(140, 90, 40);
        let grey = RGBColor(150, 150, 150);
        if !before.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    before.iter().copied(),
                    grey.stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?
                .label("terrain before (first scan)")
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], grey));
            chart
                .draw_series(LineSeries::new(
                    after.iter().copied(),
                    brown.stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?
                .label("terrain after (last scan)")
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], brown));
        }
        if !a.truth.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    a.truth.iter().map(|p| (p.tip_x_m, p.tip_z_m)),
                    BLUE.stroke_width(1),
                ))
                .map_err(|e| err(e.to_string()))?
                .label("bucket tip")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(Some(Plot { file: FILE, svg }))
}

fn payload_plot(cycles: &[CycleRow]) -> Result<Option<Plot>, ReportError> {
    const FILE: &str = "payload.svg";
    let err = plot_error(FILE);
    let loads: Vec<(usize, f64)> = cycles
        .iter()
        .enumerate()
        .filter_map(|(i, c)| Some((i, c.max_bucket_t?)))
        .collect();
    if loads.is_empty() {
        return Ok(None);
    }
    let top = loads.iter().map(|l| l.1).fold(1.0, f64::max) * 1.15;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (600, 360)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Soil in the bucket per cycle (most during the cycle)",
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..loads.len() as f64, 0.0..top)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("t")
            .draw()
            .map_err(|e| err(e.to_string()))?;
        let fill = RGBColor(140, 90, 40).filled();
        chart
            .draw_series(
                loads.iter().map(|&(i, t)| {
                    Rectangle::new([(i as f64 + 0.2, 0.0), (i as f64 + 0.8, t)], fill)
                }),
            )
            .map_err(|e| err(e.to_string()))?;
        chart
            .draw_series(loads.iter().map(|&(i, t)| {
                Text::new(
                    format!("cycle {}: {t:.2} t", cycles[i].cycle),
                    (i as f64 + 0.2, t + top * 0.03),
                    ("sans-serif", 13),
                )
            }))
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(Some(Plot { file: FILE, svg }))
}

/// A grouped bar chart (the campaign's plots: one group per family, one bar per mode):
/// `series` holds each bar colour's name and one value per group (NaN: no bar).
pub fn grouped_bars(
    file: &'static str,
    title: &str,
    y_desc: &str,
    groups: &[String],
    series: &[(&str, Vec<f64>)],
) -> Result<Plot, ReportError> {
    let err = plot_error(file);
    const COLOURS: [RGBColor; 4] = [
        RGBColor(120, 120, 120),
        RGBColor(40, 100, 180),
        RGBColor(200, 110, 30),
        RGBColor(60, 150, 60),
    ];
    let top = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.5;
    let width = 1.0 / (series.len() as f64 + 1.0);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..groups.len() as f64, 0.0..top)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc(y_desc)
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (s, (name, values)) in series.iter().enumerate() {
            let colour = COLOURS[s % COLOURS.len()];
            let x0 = |g: usize| g as f64 + width * (0.5 + s as f64);
            chart
                .draw_series(
                    values
                        .iter()
                        .enumerate()
                        .filter(|(_, v)| v.is_finite())
                        .map(|(g, &v)| {
                            Rectangle::new([(x0(g), 0.0), (x0(g) + width, v)], colour.filled())
                        }),
                )
                .map_err(|e| err(e.to_string()))?
                .label(*name)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled())
                });
        }
        chart
            .draw_series(groups.iter().enumerate().map(|(g, name)| {
                Text::new(
                    name.clone(),
                    (g as f64 + 0.5 * width, top * 0.8),
                    ("sans-serif", 14),
                )
            }))
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(Plot { file, svg })
}

fn kn_or_dash(n: Option<f64>) -> String {
    n.map_or("–".to_owned(), |n| format!("{:.0}", n / 1e3))
}

/// Plots draw at most this many points per series (a long log's SVG stays small).
pub const MAX_PLOT_POINTS: usize = 2500;

fn thinned<T: Copy>(series: &[T]) -> Vec<T> {
    let stride = series.len().div_ceil(MAX_PLOT_POINTS).max(1);
    series.iter().step_by(stride).copied().collect()
}

/// The report of `a`, titled `title` (the log's file name).
pub fn render(a: &Analysis, title: &str) -> Result<Report, ReportError> {
    let cycles = a.cycles();
    let plotted = Analysis {
        force: thinned(&a.force),
        truth: thinned(&a.truth),
        ..a.clone()
    };
    let mut plots = vec![force_plot(&plotted)?];
    plots.extend(path_plot(&plotted)?);
    plots.extend(payload_plot(&cycles)?);
    let mut md = format!("# Report: {title}\n\n");
    if let Some(why) = &a.truncated {
        md.push_str(&format!(
            "**The log is truncated** (it ends at {:.2} s: {why}); everything below is up to there.\n\n",
            a.duration_s
        ));
    }
    if !a.damage.is_empty() {
        let lost: u64 = a.damage.iter().map(exc_record::Damage::lost_messages).sum();
        md.push_str(&format!(
            "**The log is damaged**: {} stretch(es) could not be read and were skipped \
             ({lost} messages known lost); everything else is reported.\n\n",
            a.damage.len()
        ));
        for damage in &a.damage {
            md.push_str(&format!("- {damage}\n"));
        }
        md.push('\n');
    }
    md.push_str(&format!("{:.2} s of log", a.duration_s));
    // The recorder's own record describes the recorder (its clock is its loop's), not
    // the run.
    let run_records = || {
        a.metadata
            .iter()
            .filter(|(name, _)| name.as_str() != "exc.recorder")
            .map(|(_, m)| m)
    };
    for key in [
        "scenario", "mode", "clock", "planner", "operator", "terrain",
    ] {
        if let Some(value) = run_records().find_map(|m| m.get(key)) {
            md.push_str(&format!(", {key} {value}"));
        }
    }
    md.push_str(".\n\n");
    if let Some(recorder) = a.metadata.get("exc.recorder") {
        let dropped: u64 = recorder
            .iter()
            .filter(|(k, _)| k.starts_with("dropped."))
            .filter_map(|(_, v)| v.parse::<u64>().ok())
            .sum();
        md.push_str(&format!(
            "The recorder dropped {dropped} message(s){}.\n\n",
            if dropped > 0 {
                " (see its `dropped.*` metadata)"
            } else {
                ""
            }
        ));
    }
    if a.truth.is_empty() {
        md.push_str("No plant truth in this log (a real machine's): the true force, the tip path and the payload are not shown.\n\n");
    }
    md.push_str("| cycle | from s | to s | most in bucket t | to the truck t | peak estimate kN | peak true load kN | overloads (lift/drag/stall) | overload s |\n|---|---|---|---|---|---|---|---|---|\n");
    for c in &cycles {
        md.push_str(&format!(
            "| {} | {:.2} | {:.2} | {} | {} | {} | {} | {} | {} |\n",
            c.cycle,
            c.span_s.0,
            c.span_s.1,
            c.max_bucket_t.map_or("–".to_owned(), |t| format!("{t:.2}")),
            c.dumped_t.map_or("–".to_owned(), |t| format!("{t:.2}")),
            kn_or_dash(c.peak_estimate_n),
            kn_or_dash(c.peak_true_n),
            c.overloads.map_or("–".to_owned(), |([l, d, s], _)| format!(
                "{} ({l}/{d}/{s})",
                l + d + s
            )),
            c.overloads
                .map_or("–".to_owned(), |(_, seconds)| format!("{seconds:.2}")),
        ));
    }
    let has_estimate = a.force.iter().any(|p| p.estimate_n.is_finite());
    md.push('\n');
    if !has_estimate {
        md.push_str("No force estimate in this log (an operator's log has none: `exc dataset` computes it).\n\n");
    } else {
        md.push_str(&format!(
            "Estimate vs pattern (where the pattern is defined): {}; estimate vs the true load: {} ({} ms samples).\n\n",
            a.force_rmse_n()
                .map_or("no pattern in the log".to_owned(), |n| format!("{:.1} kN RMS", n / 1e3)),
            a.observer_rmse_n()
                .map_or("no truth in the log".to_owned(), |n| format!("{:.1} kN RMS", n / 1e3)),
            (SAMPLE_S * 1e3) as u32
        ));
    }
    for plot in &plots {
        md.push_str(&format!("![{}]({})\n\n", plot.file, plot.file));
    }
    md.push_str("## Supervisor\n\nTimes from its first status.\n\n");
    if a.events.is_empty() {
        md.push_str("No supervisor status in this log.\n\n");
    } else {
        for e in &a.events {
            md.push_str(&format!("* {:.3} s: {}\n", e.t_s, e.text));
        }
        md.push('\n');
    }
    md.push_str("## Channels\n\n| channel | messages |\n|---|---|\n");
    for (topic, n) in &a.counts {
        md.push_str(&format!("| `{topic}` | {n} |\n"));
    }
    Ok(Report {
        markdown: md,
        plots,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(t_s: f64, bucket_kg: f64, dumped_kg: f64) -> TruthPoint {
        TruthPoint {
            t_s,
            tip_x_m: 7.0,
            tip_z_m: -2.0,
            force_n: 1e5 * bucket_kg / 4000.0,
            bucket_kg,
            dumped_kg,
        }
    }

    #[test]
    fn cycles_follow_the_controller_and_carry_what_the_truth_says() {
        let a = Analysis {
            duration_s: 30.0,
            phases: vec![
                (0.0, 0, CyclePhase::Approach),
                (1.0, 0, CyclePhase::Digging),
                (7.0, 0, CyclePhase::Dumping),
                (12.0, 1, CyclePhase::Returning),
                (15.0, 1, CyclePhase::Digging),
                (22.0, 1, CyclePhase::Dumping),
                // A cycle that never dug (the planner had nothing): not a row.
                (28.0, 2, CyclePhase::Returning),
            ],
            truth: vec![
                truth(2.0, 1000.0, 0.0),
                truth(6.0, 3800.0, 0.0),
                truth(11.0, 0.0, 3800.0),
                truth(20.0, 3100.0, 3800.0),
                truth(27.0, 0.0, 6900.0),
            ],
            ..Default::default()
        };
        let cycles = a.cycles();
        assert_eq!(cycles.len(), 2, "{cycles:?}");
        assert_eq!(cycles[0].cycle, 0);
        assert_eq!(cycles[0].span_s, (0.0, 12.0));
        assert_eq!(cycles[0].max_bucket_t, Some(3.8));
        assert_eq!(cycles[0].dumped_t, Some(3.8));
        assert_eq!(cycles[1].span_s, (12.0, 28.0));
        assert_eq!(cycles[1].max_bucket_t, Some(3.1));
        assert!((cycles[1].dumped_t.unwrap() - 3.1).abs() < 1e-12);
    }

    #[test]
    fn without_controller_status_a_pour_ends_a_cycle() {
        // An operator's log: two loads poured, then the log ends while digging a third.
        let a = Analysis {
            duration_s: 40.0,
            truth: vec![
                truth(1.0, 0.0, 0.0),
                truth(5.0, 3900.0, 0.0),
                truth(10.0, 20.0, 3880.0),
                truth(15.0, 3500.0, 3880.0),
                truth(20.0, 0.0, 7380.0),
                truth(30.0, 2000.0, 7380.0),
            ],
            ..Default::default()
        };
        let cycles = a.cycles();
        let spans: Vec<(f64, f64)> = cycles.iter().map(|c| c.span_s).collect();
        assert_eq!(spans, [(0.0, 10.0), (10.0, 20.0), (20.0, 40.0)]);
        assert_eq!(cycles[0].max_bucket_t, Some(3.9));
        assert!((cycles[1].dumped_t.unwrap() - 3.5).abs() < 1e-12);
        assert_eq!(cycles[0].peak_estimate_n, None);
    }

    #[test]
    fn a_cycle_finds_its_last_plan_and_the_terrain_it_was_made_for() {
        let plan = |cycle, tau_s, features_stamp_ns| NominalPlan {
            cycle,
            valid: true,
            tau_s,
            from_features: features_stamp_ns != 0,
            features_stamp_ns,
            ..Default::default()
        };
        let fit = |stamp_ns, slope_rad| TerrainFeatures {
            header: exc_messages::Header {
                stamp_ns,
                ..Default::default()
            },
            valid: true,
            slope_rad,
            ..Default::default()
        };
        let a = Analysis {
            plans: vec![
                plan(0, 6.0, 400),
                plan(1, 5.0, 10_900),
                plan(1, 5.5, 11_200),
            ],
            features: vec![
                (0.4, fit(400, 0.1)),
                (10.9, fit(10_900, 0.2)),
                (11.2, fit(11_200, 0.3)),
            ],
            ..Default::default()
        };
        assert_eq!(a.plan_for(0).unwrap().tau_s, 6.0);
        // A re-plan for the same cycle replaces the first.
        let p = a.plan_for(1).unwrap();
        assert_eq!(p.tau_s, 5.5);
        assert_eq!(a.features_of(p).unwrap(), &(11.2, fit(11_200, 0.3)));
        assert!(a.plan_for(2).is_none());
        // A taught plan, or a fit the log does not have.
        assert!(a.features_of(&plan(3, 6.0, 0)).is_none());
        assert!(a.features_of(&plan(3, 6.0, 7)).is_none());
    }

    #[test]
    fn supervisor_events_are_changes_not_repeats() {
        let mut s = SupervisorStatus {
            state: exc_messages::SupervisorState::Enabled,
            ..Default::default()
        };
        assert!(supervisor_change(None, &s).unwrap().contains("enabled"));
        assert_eq!(supervisor_change(Some(&s.clone()), &s), None);
        let before = s;
        s.would_halt_count = 1;
        s.max_force_n = 320e3;
        assert!(
            supervisor_change(Some(&before), &s)
                .unwrap()
                .contains("320 kN")
        );
        let before = s;
        s.state = exc_messages::SupervisorState::Halted;
        s.halt_reason = exc_messages::HaltReason::ForceOverload;
        let text = supervisor_change(Some(&before), &s).unwrap();
        assert!(
            text.contains("halted") && text.contains("ForceOverload"),
            "{text}"
        );
    }

    #[test]
    fn an_empty_or_foreign_file_is_refused() {
        let strip = FeatureConfig {
            strip_half_width_m: 0.9,
            x_min_m: 4.5,
            x_max_m: 11.0,
            cell_m: 0.05,
            min_points_per_cell: 2,
            min_cells: 40,
            max_rms_m: 0.1,
            min_dip_m: 0.05,
            sigma_range_m: [0.1, 3.0],
        };
        assert!(analyse(b"", &strip).is_err());
        assert!(analyse(b"not an mcap log at all", &strip).is_err());
    }
}
