//! `exc experiments --campaign N`: N cases drawn from `config/campaign.toml`
//! (`exc_headless::campaign`), each dug in every mode from the same seed with the learned
//! planner and the supervisor in monitor mode; a table by family and by family × medium,
//! the acceptance lines of issue 14 with their figures, JSON in the shape of DESIGN §14,
//! and SVG plots of payload and overload time per family.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use serde::Serialize;
use serde_json::json;

use exc_headless::campaign::{Campaign, Case, Family};
use exc_headless::{CycleResult, CycleSetup, HeadlessError, Mode, limits, run_cycle};

use crate::InputError;
use crate::sim::{PlanSource, cycle_json, load_setup};

const MODES: [Mode; 3] = [Mode::Nominal, Mode::Modulated, Mode::ModulatedAdaptive];

/// The experts' efficient band of fill ratio (thesis §3.1: 120–150 % of rated load).
pub const BAND: std::ops::RangeInclusive<f64> = 1.2..=1.5;

/// A strike must be over (the true force back under the machine's limits) this soon
/// (issue 14: the hydraulics' response).
pub const STRIKE_S: f64 = 0.15;

/// What `exc experiments --campaign` was asked.
pub struct CampaignArgs<'a> {
    pub cases: u64,
    pub first_seed: u64,
    pub planner: PlanSource,
    pub model: &'a Path,
    pub config: &'a Path,
    pub sets: &'a [String],
    pub out: Option<&'a Path>,
    pub json: bool,
    /// Also dig every case without an obstacle nominally with its plan shifted by
    /// [`REACH_SHIFTS_M`]: whether any depth lands in the band without overload.
    pub reachability: bool,
    /// The slice to run, (I, K): the cases n with n mod K = I − 1.
    pub shard: (u64, u64),
    /// Log every case's cycle in every mode here, as `exc sim --record` does
    /// (`seed-S-MODE.mcap`).
    pub record: Option<&'a Path>,
}

/// The most cases `--record` logs in one run: each cycle's log is ≈ 8 MB.
pub const MAX_RECORDED_CASES: usize = 20;

/// The plan depth shifts (m, positive: deeper) of `--reachability`, besides the plan's own.
pub const REACH_SHIFTS_M: [f64; 4] = [-0.3, -0.15, 0.15, 0.3];

fn input(error: impl std::fmt::Display) -> anyhow::Error {
    InputError(error.to_string()).into()
}

/// One case's run in one mode.
struct Run {
    case: usize,
    mode: Mode,
    result: Result<CycleResult, String>,
    wall_ms: f64,
}

/// A group of runs (a family, or a family × medium) in one mode.
#[derive(Debug, Clone, Serialize)]
pub struct Group {
    pub family: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub medium: Option<String>,
    pub mode: &'static str,
    pub cases: usize,
    pub failed: usize,
    /// Fraction of the cases with fill in the efficient band.
    pub in_band_rate: f64,
    pub payload_t_mean: f64,
    pub fill_ratio_mean: f64,
    /// Overload time summed over the cases, s (any kind).
    pub overload_s_total: f64,
    pub lift_events: u32,
    pub drag_events: u32,
    pub stall_events: u32,
    /// Runs the supervisor would have halted (monitor mode).
    pub would_halts: usize,
    pub cycle_s_mean: f64,
    pub approach_s_mean: f64,
    /// Mean over the cases of RMS(estimate − pattern) and of the pattern's sd, N.
    pub force_rmse_n_mean: f64,
    pub pattern_sd_rms_n_mean: f64,
    /// The longest overload episode of any case, s.
    pub longest_overload_s_max: f64,
}

/// One acceptance line with the figures that decide it.
#[derive(Debug, Clone, Serialize)]
pub struct Line {
    pub line: String,
    pub holds: bool,
    pub figures: String,
}

pub fn main(args: &CampaignArgs<'_>) -> anyhow::Result<ExitCode> {
    if args.cases == 0 || args.cases > 100_000 {
        return Err(input(format!(
            "--campaign {}: must be in 1..=100000 cases",
            args.cases
        )));
    }
    if args.first_seed.checked_add(args.cases).is_none() {
        return Err(input(format!(
            "--first-seed {}: the campaign's seeds would overflow",
            args.first_seed
        )));
    }
    let campaign_path = args.config.join("campaign.toml");
    let campaign = Campaign::load(&campaign_path).map_err(input)?;
    let (shard, shards) = args.shard;
    // Case n of the whole campaign, whichever slice runs it: its draw is its seed's.
    let numbers: Vec<u64> = (0..args.cases)
        .filter(|n| n % shards == shard - 1)
        .collect();
    let cases: Vec<Case> = numbers
        .iter()
        .map(|n| campaign.case(args.first_seed + n))
        .collect();
    if let Some(dir) = args.record {
        if cases.len() > MAX_RECORDED_CASES {
            return Err(input(format!(
                "--record {}: {} cases × {} modes would be {} logs of ≈ 8 MB; record at most \
                 {MAX_RECORDED_CASES} cases (--campaign N --first-seed S picks them)",
                dir.display(),
                cases.len(),
                MODES.len(),
                cases.len() * MODES.len()
            )));
        }
        if dir.exists() && !dir.is_dir() {
            return Err(input(format!(
                "--record {}: not a directory",
                dir.display()
            )));
        }
        std::fs::create_dir_all(dir)
            .map_err(|e| input(format!("--record {}: {e}", dir.display())))?;
    }
    // Every setup is built (and so checked) before anything runs.
    let mut setups = Vec::with_capacity(cases.len());
    for case in &cases {
        setups.push(case_setup(args, &campaign, case, None)?);
    }
    let jobs: Vec<(usize, Mode)> = (0..cases.len())
        .flat_map(|c| MODES.iter().map(move |m| (c, *m)))
        .collect();
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} cycles  {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let started = std::time::Instant::now();
    let runs = crate::parallel::map(&jobs, |&(case, mode)| -> anyhow::Result<Run> {
        let t0 = std::time::Instant::now();
        let result = match args.record {
            None => run(&setups[case], mode),
            Some(dir) => {
                let path = dir.join(format!("seed-{}-{}.mcap", cases[case].seed, mode.name()));
                run_recorded(&setups[case], mode, &path, &cases[case])
                    .with_context(|| format!("recording {}", path.display()))?
            }
        };
        bar.inc(1);
        bar.set_message(format!("{} {}", cases[case].family.name(), mode.name()));
        Ok(Run {
            case,
            mode,
            result,
            wall_ms: t0.elapsed().as_secs_f64() * 1e3,
        })
    });
    bar.finish_and_clear();
    let runs: Vec<Run> = runs.into_iter().collect::<anyhow::Result<_>>()?;
    if let Some(dir) = args.record {
        eprintln!(
            "recorded {} cycles in {} (seed-S-MODE.mcap)",
            runs.len(),
            dir.display()
        );
    }
    let reachable = if args.reachability {
        Some(reachability(args, &campaign, &cases, &runs)?)
    } else {
        None
    };
    let wall_s = started.elapsed().as_secs_f64();
    let by_case = index(&runs);
    let families = groups(&cases, &by_case, false);
    let family_media = groups(&cases, &by_case, true);
    let mut lines = acceptance(&cases, &by_case, &families);
    if let Some(reachable) = &reachable {
        lines.extend(reach_lines(&cases, &by_case, reachable));
    }
    let cases_json: Vec<serde_json::Value> = cases
        .iter()
        .enumerate()
        .map(|(i, case)| {
            let mut value = case_json(numbers[i], case, &by_case[i], &campaign);
            if let Some(reach) = reachable.as_ref().map(|r| r[i]) {
                value["band_reachable"] = json!(reach.in_band);
                value["best_clean_fill_ratio"] = json!(reach.best_clean_fill);
            }
            value
        })
        .collect();
    if let Some(dir) = args.out {
        write_plots(dir, &families)?;
        write_cases(dir, args, &cases_json)?;
    }
    if args.json {
        let value = json!({
            "campaign": campaign_path.display().to_string(),
            "campaign_cases": args.cases,
            "shard": format!("{shard}/{shards}"),
            "first_seed": args.first_seed,
            "planner": match args.planner { PlanSource::Learned => "learned", PlanSource::Taught => "taught" },
            "wall_s": wall_s,
            "cases": cases_json,
            "families": families,
            "family_media": family_media,
            "acceptance": lines,
        });
        println!("{value}");
    } else {
        print_tables(&families, &family_media);
        println!();
        for l in &lines {
            println!(
                "{} {} ({})",
                if l.holds { "holds:" } else { "FAILS:" },
                l.line,
                l.figures
            );
        }
        let slice = if shards > 1 {
            format!(", slice {shard} of {shards}")
        } else {
            String::new()
        };
        println!(
            "\n{} cases × {} modes in {wall_s:.1} s (seeds {}..{}{slice})",
            cases.len(),
            MODES.len(),
            args.first_seed,
            args.first_seed + args.cases - 1
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The cases as Parquet, one row per case and mode (`DIR/cases/`, one file per slice:
/// the files of all slices are the campaign), written beside and renamed when complete.
fn write_cases(
    dir: &Path,
    args: &CampaignArgs<'_>,
    cases: &[serde_json::Value],
) -> anyhow::Result<()> {
    let rows: Vec<serde_json::Value> = cases
        .iter()
        .flat_map(|case| {
            let mut head = case.clone();
            let runs = head
                .as_object_mut()
                .and_then(|o| o.remove("runs"))
                .unwrap_or_default();
            runs.as_object()
                .map(|r| r.values().cloned().collect::<Vec<_>>())
                .unwrap_or_default()
                .into_iter()
                .map(move |mut run| {
                    // The case's draw under `case`, the run's figures at the top.
                    if let Some(o) = run.as_object_mut() {
                        o.insert("case".into(), head.clone());
                    }
                    run
                })
        })
        .collect();
    let folder = dir.join("cases");
    std::fs::create_dir_all(&folder)
        .map_err(|e| input(format!("--out {}: cannot create: {e}", folder.display())))?;
    let (shard, shards) = args.shard;
    let name = format!(
        "campaign-s{}-n{}-shard-{shard}-of-{shards}.parquet",
        args.first_seed, args.cases
    );
    let staged = folder.join(format!(".{name}.{}", std::process::id()));
    let written = crate::export::Table::from_json(&rows).write(&staged, &[("exc.campaign", &name)]);
    match written.and_then(|()| Ok(std::fs::rename(&staged, folder.join(&name))?)) {
        Ok(()) => Ok(()),
        Err(e) => {
            let _ = std::fs::remove_file(&staged);
            Err(e)
        }
    }
}

/// The cycle setup of `case`: the base scenario with the case's draw, then the user's
/// `--set`s (they win), then `extra`; the case's soil, checked.
fn case_setup(
    args: &CampaignArgs<'_>,
    campaign: &Campaign,
    case: &Case,
    extra: Option<String>,
) -> anyhow::Result<CycleSetup> {
    let mut sets = case.scenario_sets(campaign);
    sets.extend(args.sets.iter().cloned());
    sets.extend(extra);
    let mut setup = load_setup(
        args.config,
        &campaign.base_scenario,
        &sets,
        args.planner,
        args.model,
    )
    .map_err(|e| input(format!("case of seed {}: {e:#}", case.seed)))?;
    setup.sim.soil = case.soil(&setup.sim.soil);
    setup
        .sim
        .soil
        .validate()
        .map_err(|e| input(format!("case of seed {}: {e}", case.seed)))?;
    Ok(setup)
}

/// What `--reachability` found for one case without obstacles.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Reach {
    /// A nominal cut at the plan's own depth or one of [`REACH_SHIFTS_M`] lands in the
    /// band without overload.
    in_band: bool,
    /// The most any of those cuts filled without overload (share of rated load); `None`
    /// when every one of them overloaded.
    best_clean_fill: Option<f64>,
}

impl Reach {
    fn add(&mut self, r: &CycleResult) {
        if r.report.overload_s == 0.0 {
            let fill = r.report.fill_ratio;
            self.in_band |= BAND.contains(&fill);
            self.best_clean_fill = Some(self.best_clean_fill.map_or(fill, |b| b.max(fill)));
        }
    }
}

/// Per case: what a nominal cut at the plan's own depth or one of [`REACH_SHIFTS_M`]
/// reaches without overload — what any controller that only moves the cut up or down
/// could reach on this plant (with an obstacle: a cut that passes above it, or short of
/// it, at some depth).
fn reachability(
    args: &CampaignArgs<'_>,
    campaign: &Campaign,
    cases: &[Case],
    runs: &[Run],
) -> anyhow::Result<Vec<Reach>> {
    let mut jobs = Vec::new();
    for (i, case) in cases.iter().enumerate() {
        for shift in REACH_SHIFTS_M {
            // The planner's ground `shift` lower than the case's: the plan cuts deeper.
            let bias = format!(
                "planner.features_bias.max_depth_m={}",
                -(case.plan_depth_error_m + shift)
            );
            jobs.push((i, case_setup(args, campaign, case, Some(bias))?));
        }
    }
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    let shifted: Vec<(usize, Option<CycleResult>)> = crate::parallel::map(&jobs, |(i, setup)| {
        let result = run(setup, Mode::Nominal).ok();
        bar.inc(1);
        (*i, result)
    });
    bar.finish_and_clear();
    let mut reach = vec![Reach::default(); cases.len()];
    let own = runs
        .iter()
        .filter(|r| r.mode == Mode::Nominal)
        .filter_map(|r| r.result.as_ref().ok().map(|result| (r.case, result)));
    for (i, result) in own.chain(
        shifted
            .iter()
            .filter_map(|(i, r)| r.as_ref().map(|r| (*i, r))),
    ) {
        reach[i].add(result);
    }
    Ok(reach)
}

/// The band lines among the cases without obstacles where the band is reachable, and the
/// strikes' fill among the struck cases where a cut at some depth fills the bucket.
fn reach_lines(cases: &[Case], by_case: &[CaseRuns<'_>], reach: &[Reach]) -> Vec<Line> {
    let strikes = strike_fill_lines(cases, by_case, reach);
    let mut lines = Vec::new();
    let reach: Vec<Option<Reach>> = cases
        .iter()
        .zip(reach)
        .map(|(case, r)| (case.family != Family::Obstacle).then_some(*r))
        .collect();
    let reachable: Vec<Option<bool>> = reach.iter().map(|r| r.map(|r| r.in_band)).collect();
    let members: Vec<usize> = (0..cases.len())
        .filter(|&i| reachable[i] == Some(true))
        .collect();
    let judged = reachable.iter().filter(|r| r.is_some()).count();
    let rate = |mode: Mode| {
        members
            .iter()
            .filter(|&&i| {
                ok(&by_case[i], mode).is_some_and(|r| BAND.contains(&r.report.fill_ratio))
            })
            .count() as f64
            / members.len().max(1) as f64
    };
    // The physical ceiling per medium: the most a clean nominal cut at any depth filled.
    let mut best: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    let mut never_clean = 0;
    for (case, r) in cases.iter().zip(&reach) {
        match r.map(|r| r.best_clean_fill) {
            Some(Some(fill)) => best.entry(case.medium.as_str()).or_default().push(fill),
            Some(None) => never_clean += 1,
            None => {}
        }
    }
    let ceiling = best
        .iter_mut()
        .map(|(medium, fills)| {
            fills.sort_by(f64::total_cmp);
            format!("{medium} {:.2}", fills[fills.len() / 2])
        })
        .collect::<Vec<_>>()
        .join(", ");
    lines.extend(
        [Mode::Modulated, Mode::ModulatedAdaptive]
        .iter()
        .map(|&mode| Line {
            line: format!(
                "{}: fill in the band in ≥ 85 % of the cases without obstacles where a nominal cut at some depth (the plan's, ±0.15, ±0.3 m) reaches it without overload",
                mode.name()
            ),
            holds: !members.is_empty() && rate(mode) >= 0.85,
            figures: format!(
                "{:.0} % of {} cases (reachable: {} of {} without obstacles); nominal {:.0} %; the most a nominal cut at those depths fills without overload, median by medium: {ceiling} ({never_clean} cases overload at every depth)",
                100.0 * rate(mode),
                members.len(),
                members.len(),
                judged,
                100.0 * rate(Mode::Nominal)
            ),
        }),
    );
    lines.extend(strikes);
    lines
}

/// The obstacle cases nominal overloaded on: what the strike lines judge.
fn struck_cases(cases: &[Case], by_case: &[CaseRuns<'_>]) -> Vec<usize> {
    (0..cases.len())
        .filter(|&i| {
            cases[i].family == Family::Obstacle
                && ok(&by_case[i], Mode::Nominal).is_some_and(|n| n.report.overload_events > 0)
        })
        .collect()
}

/// The strike line's "the cut goes on (fill ≥ 100 %)" among the struck cases where a
/// nominal cut at some depth fills the bucket to its rated load without overload.
fn strike_fill_lines(cases: &[Case], by_case: &[CaseRuns<'_>], reach: &[Reach]) -> Vec<Line> {
    let struck = struck_cases(cases, by_case);
    let members: Vec<usize> = struck
        .iter()
        .copied()
        .filter(|&i| reach[i].best_clean_fill.is_some_and(|f| f >= 1.0))
        .collect();
    let filled = |mode: Mode, among: &[usize]| {
        among
            .iter()
            .filter(|&&i| ok(&by_case[i], mode).is_some_and(|r| r.report.fill_ratio >= 1.0))
            .count()
    };
    [Mode::Modulated, Mode::ModulatedAdaptive]
        .iter()
        .map(|&mode| Line {
            line: format!(
                "{}: after a strike the cut goes on (fill ≥ 100 %) where a nominal cut at some depth (the plan's, ±0.15, ±0.3 m) fills ≥ 100 % without overload",
                mode.name()
            ),
            holds: !members.is_empty() && filled(mode, &members) == members.len(),
            figures: format!(
                "{} of the {} struck cases where one does ({} struck in all, {} of them filled ≥ 100 %)",
                filled(mode, &members),
                members.len(),
                struck.len(),
                filled(mode, &struck)
            ),
        })
        .collect()
}

fn run(setup: &CycleSetup, mode: Mode) -> Result<CycleResult, String> {
    outcome(run_cycle(setup, mode, false, |_| {}))
}

fn outcome(result: Result<CycleResult, HeadlessError>) -> Result<CycleResult, String> {
    match result {
        Ok(r) => Ok(r),
        Err(e @ (HeadlessError::NoPlan(_) | HeadlessError::Plant(_))) => Err(e.to_string()),
        Err(e) => Err(format!("setup: {e}")),
    }
}

/// [`run`], every step logged at `path` as `exc sim --record` logs it but for the LiDAR's
/// scans (the plan is made from the first, before the cycle; they would be a third of the
/// log). Err: the log could not be written; the cycle's own outcome is inside.
fn run_recorded(
    setup: &CycleSetup,
    mode: Mode,
    path: &Path,
    case: &Case,
) -> anyhow::Result<Result<CycleResult, String>> {
    let seed = case.seed.to_string();
    let mut log = crate::sim::create_log(
        path,
        setup,
        mode,
        &[("campaign_seed", &seed), ("family", case.family.name())],
    )?;
    let mut log_error = None;
    let result = run_cycle(setup, mode, false, |view| {
        if log_error.is_none()
            && let Err(e) = crate::sim::record_step(&mut log, view)
        {
            log_error = Some(e);
        }
    });
    if let Some(e) = log_error {
        return Err(e.into());
    }
    log.finish(&[])?;
    Ok(outcome(result))
}

/// The three modes' runs of each case, in case order.
type CaseRuns<'a> = BTreeMap<&'static str, &'a Run>;

fn index(runs: &[Run]) -> Vec<CaseRuns<'_>> {
    let cases = runs.iter().map(|r| r.case + 1).max().unwrap_or(0);
    let mut by_case = vec![CaseRuns::new(); cases];
    for r in runs {
        by_case[r.case].insert(r.mode.name(), r);
    }
    by_case
}

fn case_json(i: u64, case: &Case, runs: &CaseRuns<'_>, campaign: &Campaign) -> serde_json::Value {
    let runs: serde_json::Map<String, serde_json::Value> = runs
        .iter()
        .map(|(mode, run)| {
            let value = match &run.result {
                Ok(result) => cycle_json(
                    &campaign.base_scenario,
                    mode,
                    case.seed,
                    result,
                    run.wall_ms,
                ),
                Err(error) => json!({ "mode": mode, "seed": case.seed, "error": error }),
            };
            ((*mode).to_owned(), value)
        })
        .collect();
    json!({
        "case": i,
        "seed": case.seed,
        "family": case.family.name(),
        "medium": case.medium,
        "obstacle": case.obstacle.as_ref().map(|o| o.kind.clone()),
        "params": case,
        "runs": runs,
    })
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

fn ok<'a>(runs: &CaseRuns<'a>, mode: Mode) -> Option<&'a CycleResult> {
    runs.get(mode.name()).and_then(|r| r.result.as_ref().ok())
}

fn groups(cases: &[Case], by_case: &[CaseRuns<'_>], by_medium: bool) -> Vec<Group> {
    let mut keys: Vec<(Family, Option<String>)> = cases
        .iter()
        .map(|c| (c.family, by_medium.then(|| c.medium.clone())))
        .collect();
    keys.sort();
    keys.dedup();
    let mut out = Vec::new();
    for (family, medium) in keys {
        let members: Vec<usize> = cases
            .iter()
            .enumerate()
            .filter(|(_, c)| c.family == family && medium.as_ref().is_none_or(|m| *m == c.medium))
            .map(|(i, _)| i)
            .collect();
        for mode in MODES {
            let results: Vec<&CycleResult> = members
                .iter()
                .filter_map(|&i| ok(&by_case[i], mode))
                .collect();
            let r = || results.iter().map(|r| &r.report);
            out.push(Group {
                family: family.name(),
                medium: medium.clone(),
                mode: mode.name(),
                cases: members.len(),
                failed: members.len() - results.len(),
                in_band_rate: r().filter(|r| BAND.contains(&r.fill_ratio)).count() as f64
                    / members.len().max(1) as f64,
                payload_t_mean: mean(r().map(|r| r.payload_t)),
                fill_ratio_mean: mean(r().map(|r| r.fill_ratio)),
                overload_s_total: r().map(|r| r.overload_s).sum(),
                lift_events: r().map(|r| r.lift_events).sum(),
                drag_events: r().map(|r| r.drag_events).sum(),
                stall_events: r().map(|r| r.stall_events).sum(),
                would_halts: results.iter().filter(|r| r.halted).count(),
                cycle_s_mean: mean(r().map(|r| r.cycle_s)),
                approach_s_mean: mean(r().map(|r| r.approach_s)),
                force_rmse_n_mean: mean(results.iter().filter_map(|r| r.force_rmse_n)),
                pattern_sd_rms_n_mean: mean(results.iter().filter_map(|r| r.pattern_sd_rms_n)),
                longest_overload_s_max: r().map(|r| r.longest_overload_s).fold(0.0, f64::max),
            });
        }
    }
    out
}

/// The acceptance lines of issue 14, for modulated and for modulated-adaptive.
fn acceptance(cases: &[Case], by_case: &[CaseRuns<'_>], families: &[Group]) -> Vec<Line> {
    let mut lines = Vec::new();
    let no_obstacle: Vec<usize> = (0..cases.len())
        .filter(|&i| cases[i].family != Family::Obstacle)
        .collect();
    let failed_note = |mode: Mode, members: &[usize]| {
        let failed = members
            .iter()
            .filter(|&&i| {
                ok(&by_case[i], mode).is_none() || ok(&by_case[i], Mode::Nominal).is_none()
            })
            .count();
        if failed > 0 {
            format!("; {failed} cases without a result")
        } else {
            String::new()
        }
    };
    let in_band = |mode: Mode, i: usize| {
        ok(&by_case[i], mode).is_some_and(|r| BAND.contains(&r.report.fill_ratio))
    };
    let rate = |mode: Mode, members: &[usize]| {
        members.iter().filter(|&&i| in_band(mode, i)).count() as f64 / members.len().max(1) as f64
    };
    for mode in [Mode::Modulated, Mode::ModulatedAdaptive] {
        let name = mode.name();
        // 1. The efficient band.
        let r = rate(mode, &no_obstacle);
        lines.push(Line {
            line: format!("{name}: fill in the efficient band (120–150 %) in ≥ 85 % of the cases without obstacles"),
            holds: !no_obstacle.is_empty() && r >= 0.85,
            figures: format!(
                "{:.0} % of {} cases; nominal {:.0} %{}",
                100.0 * r,
                no_obstacle.len(),
                100.0 * rate(Mode::Nominal, &no_obstacle),
                failed_note(mode, &no_obstacle)
            ),
        });
        // The same among the cases whose bucket can hold the band at all (the heap a
        // light, cohesionless soil stands in caps the payload below 120 %).
        let reachable: Vec<usize> = no_obstacle
            .iter()
            .copied()
            .filter(|&i| {
                ok(&by_case[i], Mode::Nominal)
                    .is_some_and(|r| r.capacity_fill_ratio >= *BAND.start())
            })
            .collect();
        let r = rate(mode, &reachable);
        lines.push(Line {
            line: format!("{name}: the same, among those cases whose bucket can hold 120 % of rated load in their soil"),
            holds: !reachable.is_empty() && r >= 0.85,
            figures: format!(
                "{:.0} % of {} cases ({} cannot: capacity below the band); nominal {:.0} %",
                100.0 * r,
                reachable.len(),
                no_obstacle.len() - reachable.len(),
                100.0 * rate(Mode::Nominal, &reachable)
            ),
        });
        // 2. Overload time.
        let total = |m: &str| {
            families
                .iter()
                .filter(|g| g.mode == m)
                .map(|g| g.overload_s_total)
                .sum::<f64>()
        };
        let (mine, nominal) = (total(name), total("nominal"));
        let above: Vec<String> = families
            .iter()
            .filter(|g| g.mode == name)
            .filter_map(|g| {
                let n = families
                    .iter()
                    .find(|n| n.mode == "nominal" && n.family == g.family)?;
                (g.overload_s_total > n.overload_s_total + 1e-9).then(|| {
                    format!(
                        "{} {:.2} s vs {:.2} s",
                        g.family, g.overload_s_total, n.overload_s_total
                    )
                })
            })
            .collect();
        lines.push(Line {
            line: format!(
                "{name}: total overload time ≤ 25 % of nominal's, and in no family above nominal's"
            ),
            holds: mine <= 0.25 * nominal && above.is_empty(),
            figures: format!(
                "{mine:.2} s vs {nominal:.2} s ({:.0} %); families above nominal: {}",
                if nominal > 0.0 {
                    100.0 * mine / nominal
                } else {
                    f64::NAN
                },
                if above.is_empty() {
                    "none".to_owned()
                } else {
                    above.join(", ")
                }
            ),
        });
        // 3. Digs more where nominal is below the band; keeps ≥ 95 % where nominal is in
        // the band without overload.
        let pairs = |pick: &dyn Fn(&CycleResult) -> bool| -> Vec<(f64, f64)> {
            (0..cases.len())
                .filter_map(|i| {
                    let n = ok(&by_case[i], Mode::Nominal)?;
                    let m = ok(&by_case[i], mode)?;
                    pick(n).then_some((n.report.payload_t, m.report.payload_t))
                })
                .collect()
        };
        let below = pairs(&|n| n.report.fill_ratio < *BAND.start());
        let (n_sum, m_sum) = below
            .iter()
            .fold((0.0, 0.0), |(a, b), (n, m)| (a + n, b + m));
        let more = below.iter().filter(|(n, m)| m > n).count();
        lines.push(Line {
            line: format!("{name}: where nominal is below the band, it digs more"),
            holds: !below.is_empty() && m_sum > n_sum,
            figures: format!(
                "{} cases: {:.2} t vs {:.2} t mean, more in {more} of them",
                below.len(),
                m_sum / below.len().max(1) as f64,
                n_sum / below.len().max(1) as f64
            ),
        });
        let good = pairs(&|n| BAND.contains(&n.report.fill_ratio) && n.report.overload_s == 0.0);
        let (n_sum, m_sum) = good
            .iter()
            .fold((0.0, 0.0), |(a, b), (n, m)| (a + n, b + m));
        let kept = good.iter().filter(|(n, m)| *m >= 0.95 * n).count();
        let worst = good
            .iter()
            .map(|(n, m)| m / n)
            .fold(f64::INFINITY, f64::min);
        lines.push(Line {
            line: format!("{name}: where nominal is in band without overload, payload ≥ 95 % of it"),
            holds: !good.is_empty() && m_sum >= 0.95 * n_sum,
            figures: format!(
                "{} cases: {:.0} % of nominal's payload in sum, ≥ 95 % in {kept} of them, worst {:.0} %",
                good.len(),
                if n_sum > 0.0 { 100.0 * m_sum / n_sum } else { f64::NAN },
                100.0 * worst
            ),
        });
        // 4. The force follows the pattern on the in-band cases.
        let in_band: Vec<&CycleResult> = (0..cases.len())
            .filter_map(|i| ok(&by_case[i], mode))
            .filter(|m| BAND.contains(&m.report.fill_ratio) && m.force_rmse_n.is_some())
            .collect();
        let follow: Vec<(f64, f64)> = in_band
            .iter()
            .filter_map(|m| Some((m.force_rmse_n?, m.pattern_sd_rms_n?)))
            .collect();
        let within = follow.iter().filter(|(e, sd)| e <= sd).count();
        let rmse = mean(follow.iter().map(|f| f.0));
        let sd = mean(follow.iter().map(|f| f.1));
        // Where the error is: near the machine's limits or clear of them (the figures of
        // the same in-band cases; the line is judged on the whole dig).
        let clear: Vec<(f64, f64)> = in_band
            .iter()
            .filter_map(|m| {
                Some((
                    m.limits.force_rmse_clear_n?,
                    m.limits.pattern_sd_clear_rms_n?,
                ))
            })
            .collect();
        lines.push(Line {
            line: format!("{name}: the force follows the pattern: RMS(estimate − pattern) within the pattern's sd on the in-band cases"),
            holds: !follow.is_empty() && rmse <= sd,
            figures: format!(
                "{} cases: RMS {:.1} kN vs sd {:.1} kN (means), within in {within} of them; clear of the machine's limits (true load under {:.0} % of lift, drag and relief for {:.0} ms either side: {:.0} % of the dig) RMS {:.1} vs sd {:.1} kN, the rest carrying {:.0} % of the squared error",
                follow.len(),
                rmse / 1e3,
                sd / 1e3,
                100.0 * limits::NEAR_LIMIT_UTILISATION,
                1e3 * limits::NEAR_LIMIT_WINDOW_S,
                100.0 * (1.0 - mean(in_band.iter().map(|m| m.limits.near_limits_share))),
                mean(clear.iter().map(|c| c.0)) / 1e3,
                mean(clear.iter().map(|c| c.1)) / 1e3,
                100.0 * mean(in_band.iter().map(|m| m.limits.near_limits_error_share)),
            ),
        });
        // 5. Strikes: obstacle cases where nominal overloaded.
        let struck = struck_cases(cases, by_case);
        let results: Vec<&CycleResult> = struck
            .iter()
            .filter_map(|&i| ok(&by_case[i], mode))
            .collect();
        // The line's clock is the true force's: from crossing a limit to back under it.
        // A lift's episode lasts until the base is down again; that is reported beside
        // it, and how far the base tipped is the line's "no tipping".
        let quick = results
            .iter()
            .filter(|r| r.report.longest_over_limit_s <= STRIKE_S)
            .count();
        let tipped = results.iter().filter(|r| r.report.lift_events > 0).count();
        let filled = results
            .iter()
            .filter(|r| r.report.fill_ratio >= 1.0)
            .count();
        let longest = results
            .iter()
            .map(|r| r.report.longest_over_limit_s)
            .fold(0.0, f64::max);
        let longest_episode = results
            .iter()
            .map(|r| r.report.longest_overload_s)
            .fold(0.0, f64::max);
        let pitch = results
            .iter()
            .map(|r| r.report.peak_pitch_rad)
            .fold(0.0, f64::max);
        lines.push(Line {
            line: format!(
                "{name}: obstacle strikes end within {:.0} ms, no tipping, and the cut goes on (fill ≥ 100 %)",
                STRIKE_S * 1e3
            ),
            holds: !results.is_empty()
                && results.len() == struck.len()
                && quick == results.len()
                && tipped == 0
                && filled == results.len(),
            figures: format!(
                "{} struck cases (nominal overloaded): the true load back under the limits within {:.0} ms in {quick}, longest {:.0} ms (longest episode until the base is down again {:.0} ms); the base lifted in {tipped} (largest pitch {:.2}°); filled ≥ 100 % in {filled}",
                struck.len(),
                STRIKE_S * 1e3,
                longest * 1e3,
                longest_episode * 1e3,
                pitch.to_degrees()
            ),
        });
        // 6. No halt without obstacles.
        let halts = no_obstacle
            .iter()
            .filter(|&&i| ok(&by_case[i], mode).is_some_and(|r| r.halted))
            .count();
        let nominal_halts = no_obstacle
            .iter()
            .filter(|&&i| ok(&by_case[i], Mode::Nominal).is_some_and(|r| r.halted))
            .count();
        lines.push(Line {
            line: format!("{name}: no enforce-mode halt in the families without obstacles"),
            holds: halts == 0 && !no_obstacle.is_empty(),
            figures: format!(
                "{halts} of {} cases would have halted; nominal {nominal_halts}",
                no_obstacle.len()
            ),
        });
    }
    lines
}

fn print_tables(families: &[Group], family_media: &[Group]) {
    for (title, groups) in [("family", families), ("family × medium", family_media)] {
        println!("\nBy {title}:\n");
        println!(
            "| family | medium | mode | cases | in band | payload t | fill % | overload s (total) | episodes lift/drag/stall | would-halts | longest overload ms | cycle s (approach s) | force − pattern / sd kN |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        for g in groups {
            let failed = if g.failed > 0 {
                format!(" ({} failed)", g.failed)
            } else {
                String::new()
            };
            println!(
                "| {} | {} | {} | {}{failed} | {:.0} % | {:.2} | {:.0} | {:.2} | {}/{}/{} | {} | {:.0} | {:.2} ({:.2}) | {:.1} / {:.1} |",
                g.family,
                g.medium.as_deref().unwrap_or("all"),
                g.mode,
                g.cases,
                100.0 * g.in_band_rate,
                g.payload_t_mean,
                100.0 * g.fill_ratio_mean,
                g.overload_s_total,
                g.lift_events,
                g.drag_events,
                g.stall_events,
                g.would_halts,
                1e3 * g.longest_overload_s_max,
                g.cycle_s_mean,
                g.approach_s_mean,
                g.force_rmse_n_mean / 1e3,
                g.pattern_sd_rms_n_mean / 1e3,
            );
        }
    }
}

fn write_plots(dir: &Path, families: &[Group]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .map_err(|e| input(format!("--out {}: cannot create: {e}", dir.display())))?;
    let names: Vec<String> = Family::ALL
        .iter()
        .map(|f| f.name().to_owned())
        .filter(|n| families.iter().any(|g| g.family == n))
        .collect();
    let series = |value: fn(&Group) -> f64| -> Vec<(&'static str, Vec<f64>)> {
        MODES
            .iter()
            .map(|m| {
                let values = names
                    .iter()
                    .map(|f| {
                        families
                            .iter()
                            .find(|g| g.family == f && g.mode == m.name())
                            .map_or(f64::NAN, value)
                    })
                    .collect();
                (m.name(), values)
            })
            .collect()
    };
    let plots = [
        exc_report::grouped_bars(
            "campaign-payload.svg",
            "Payload per family (mean over the cases)",
            "t",
            &names,
            &series(|g| g.payload_t_mean),
        ),
        exc_report::grouped_bars(
            "campaign-overload.svg",
            "Overload time per family (sum over the cases)",
            "s",
            &names,
            &series(|g| g.overload_s_total),
        ),
        exc_report::grouped_bars(
            "campaign-in-band.svg",
            "Cases with fill in the efficient band (120–150 %)",
            "%",
            &names,
            &series(|g| 100.0 * g.in_band_rate),
        ),
    ];
    for plot in plots {
        let plot = plot?;
        let path: PathBuf = dir.join(plot.file);
        crate::output::write_bytes(&path, plot.svg.as_bytes())?;
    }
    Ok(())
}
