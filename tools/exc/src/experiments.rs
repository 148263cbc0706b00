//! `exc experiments`: every scenario of `config/scenarios/` in nominal, modulated and
//! modulated-adaptive mode with the learned planner, K seeds each, headless (DESIGN §9, thesis Tables 4.1–4.4 in
//! kind): a table of payload, fill ratio, peak force, overloads and halts beside the
//! thesis's payloads, and the acceptance lines of DESIGN §9 with the figures that decide
//! them. The supervisor runs in `monitor` mode, as in the thesis's comparisons.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use serde::Serialize;

use exc_headless::{CycleResult, HeadlessError, Mode, run_cycle};

use crate::InputError;
use crate::sim::{PlanSource, load_setup};

/// Every scenario in nominal, modulated and modulated-adaptive mode, K seeds each.
#[derive(clap::Args)]
pub struct Args {
    /// Seeds per scenario and mode (sensor noise and terrain roughness).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// The first seed; the runs use seeds first..first+K.
    #[arg(long, default_value_t = 1)]
    first_seed: u64,
    /// Scenarios (names under `config/scenarios/`); default: all of them.
    #[arg(long, value_delimiter = ',')]
    scenarios: Vec<String>,
    /// Seeded roughness added to every scenario's ground (m RMS; 0: smooth ground).
    /// Estimate: a few centimetres, the scale of a dozer-levelled site.
    #[arg(long, default_value_t = 0.02)]
    roughness_m: f64,
    /// Where the nominal plans come from.
    #[arg(long, value_enum, default_value_t = PlanSource::Learned)]
    planner: PlanSource,
    /// The learned planner's model card.
    #[arg(long, default_value = "config/planner/model.toml")]
    model: PathBuf,
    /// Override a scenario key in every run (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Print JSON on stdout: `rows` (DESIGN §14: per scenario and mode), every run and the
    /// acceptance lines.
    #[arg(long)]
    json: bool,
    /// The configuration directory.
    #[arg(long, default_value = "config")]
    config: PathBuf,
    /// Instead of the six scenarios: N cases drawn from `config/campaign.toml`, each in
    /// every mode from its own seed, tabled by family (`--first-seed` is the first case's
    /// seed).
    #[arg(long, value_name = "N", conflicts_with_all = ["seeds", "scenarios", "roughness_m"])]
    campaign: Option<u64>,
    /// With `--campaign`: also dig each case without an obstacle nominally with its plan
    /// 0.15 and 0.3 m shallower and deeper, and judge the band among the cases where any
    /// depth reaches it without overload (4 more cycles per case).
    #[arg(long, requires = "campaign")]
    reachability: bool,
    /// With `--campaign`: write the campaign's plots (SVG) and its cases (Parquet, one
    /// row per case and mode, in `DIR/cases/`) into this directory.
    #[arg(long, value_name = "DIR", requires = "campaign")]
    out: Option<PathBuf>,
    /// With `--campaign`: run only the I-th of K slices (1 ≤ I ≤ K; case n is in slice
    /// n mod K + 1), with the same draws as the whole, for a batch scheduler; the slices'
    /// cases together are the campaign's.
    #[arg(long, value_name = "I/K", requires = "campaign", value_parser = parse_shard)]
    shard: Option<(u64, u64)>,
    /// With `--campaign`: log each case's cycle in each mode into this directory, as
    /// `exc sim --record` does but without the LiDAR's scans (`seed-S-MODE.mcap`, ≈ 8 MB
    /// each; at most 20 cases), for `exc report`, `exc export` or Foxglove. The figures
    /// are those of the same campaign unrecorded.
    #[arg(long, value_name = "DIR", requires = "campaign")]
    record: Option<PathBuf>,
}

/// `I/K` with 1 ≤ I ≤ K ≤ 100000.
fn parse_shard(text: &str) -> Result<(u64, u64), String> {
    let parsed = text
        .split_once('/')
        .and_then(|(i, k)| Some((i.trim().parse::<u64>().ok()?, k.trim().parse::<u64>().ok()?)));
    match parsed {
        Some((i, k)) if (1..=k).contains(&i) && k <= 100_000 => Ok((i, k)),
        _ => Err(format!(
            "{text:?}: expected I/K with 1 ≤ I ≤ K ≤ 100000, e.g. 3/8"
        )),
    }
}

/// The thesis's payloads (t), nominal → modulated, Tables 4.1–4.4 as DESIGN §9 quotes
/// them (Vortex simulation; absolute tonnes depend on the soil model).
const THESIS_PAYLOAD_T: [(&str, f64, f64); 6] = [
    ("flat-clay", 1.937, 2.058),
    ("flat-gravel", 1.709, 1.732),
    ("slope-clay", 1.952, 2.233),
    ("slope-gravel", 1.706, 1.888),
    ("wrong-terrain", 1.977, 2.025),
    ("buried-pipe", 1.869, 1.985),
];

/// The four basic terrains of the fill-ratio acceptance line.
const BASIC: [&str; 4] = ["flat-clay", "flat-gravel", "slope-clay", "slope-gravel"];

const MODES: [Mode; 3] = [Mode::Nominal, Mode::Modulated, Mode::ModulatedAdaptive];

/// One cycle of the table.
#[derive(Debug, Clone, Serialize)]
struct Run {
    scenario: String,
    mode: &'static str,
    seed: u64,
    /// The cycle's results; absent when it could not run.
    #[serde(flatten)]
    result: Option<CycleResult>,
    /// Why there is no result (the planner had no plan, the plant diverged).
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
}

/// A scenario and mode over its seeds.
#[derive(Debug, Clone, Serialize)]
struct Row {
    scenario: String,
    mode: &'static str,
    runs: usize,
    /// Runs that gave no result (no plan), with the first reason.
    failed: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    failure: Option<String>,
    payload_t_mean: f64,
    payload_t_sd: f64,
    fill_ratio_mean: f64,
    peak_force_n_mean: f64,
    peak_force_n_max: f64,
    /// Overload events summed over the runs, and per run.
    overload_events_total: u32,
    overload_events_mean: f64,
    lift_events: u32,
    drag_events: u32,
    stall_events: u32,
    /// Time in overload per run (any kind, and lift / drag / stall), s.
    overload_s_mean: f64,
    lift_s_mean: f64,
    drag_s_mean: f64,
    stall_s_mean: f64,
    /// Runs the supervisor halted (or, in monitor mode, would have).
    halted_count: usize,
    force_rmse_n_mean: Option<f64>,
    observer_rmse_n_mean: f64,
    /// The pattern's medium scale (the preset's; the online estimate when adaptive).
    pattern_scale_mean: f64,
    thesis_payload_t: Option<f64>,
}

/// One acceptance line of DESIGN §9 / the experiments issue.
#[derive(Debug, Clone, Serialize)]
struct Acceptance {
    claim: String,
    holds: bool,
    figures: String,
}

fn input(error: impl std::fmt::Display) -> anyhow::Error {
    InputError(error.to_string()).into()
}

pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    if let Some(cases) = args.campaign {
        return crate::campaign::main(&crate::campaign::CampaignArgs {
            cases,
            first_seed: args.first_seed,
            planner: args.planner,
            model: &args.model,
            config: &args.config,
            sets: &args.sets,
            out: args.out.as_deref(),
            json: args.json,
            reachability: args.reachability,
            shard: args.shard.unwrap_or((1, 1)),
            record: args.record.as_deref(),
        });
    }
    if args.seeds == 0 || args.seeds > 1000 {
        return Err(input(format!(
            "--seeds {}: must be in 1..=1000",
            args.seeds
        )));
    }
    if !(args.roughness_m.is_finite() && (0.0..=0.2).contains(&args.roughness_m)) {
        return Err(input(format!(
            "--roughness-m {}: must be in [0, 0.2] m",
            args.roughness_m
        )));
    }
    let scenarios = if args.scenarios.is_empty() {
        scenario_names(&args.config)?
    } else {
        args.scenarios.clone()
    };
    // Every setup is loaded (and so checked) before anything runs.
    let mut jobs = Vec::new();
    for scenario in &scenarios {
        for mode in MODES {
            for seed in args.first_seed..args.first_seed + args.seeds {
                let mut sets = args.sets.clone();
                sets.push(format!("seed={seed}"));
                sets.push(format!("terrain.roughness_m={}", args.roughness_m));
                let setup = load_setup(&args.config, scenario, &sets, args.planner, &args.model)
                    .map_err(|e| input(format!("{scenario}: {e:#}")))?;
                jobs.push((scenario.clone(), mode, seed, setup));
            }
        }
    }
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} cycles  {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let runs: Vec<Run> = crate::parallel::map(&jobs, |(scenario, mode, seed, setup)| {
        let outcome = run_cycle(setup, *mode, false, |_| {});
        bar.inc(1);
        bar.set_message(format!("{scenario} {}", mode.name()));
        let (result, error) = match outcome {
            Ok(r) => (Some(r), None),
            Err(e @ (HeadlessError::NoPlan(_) | HeadlessError::Plant(_))) => {
                (None, Some(e.to_string()))
            }
            Err(e) => (None, Some(format!("setup: {e}"))),
        };
        Run {
            scenario: scenario.clone(),
            mode: mode.name(),
            seed: *seed,
            result,
            error,
        }
    });
    bar.finish_and_clear();
    let rows: Vec<Row> = scenarios
        .iter()
        .flat_map(|s| MODES.iter().map(move |m| (s, m)))
        .map(|(s, m)| row(s, m.name(), &runs))
        .collect();
    let acceptance = acceptance(&rows);
    if args.json {
        let value = serde_json::json!({
            "planner": match args.planner { PlanSource::Learned => "learned", PlanSource::Taught => "taught" },
            "seeds": args.seeds,
            "roughness_m": args.roughness_m,
            "runs": runs,
            "rows": rows,
            "acceptance": acceptance,
        });
        println!("{value}");
    } else {
        print_table(&rows, &acceptance);
    }
    Ok(ExitCode::SUCCESS)
}

/// The scenario files' names, sorted.
fn scenario_names(config: &Path) -> anyhow::Result<Vec<String>> {
    let dir = config.join("scenarios");
    let entries = std::fs::read_dir(&dir)
        .map_err(|e| input(format!("cannot list {}: {e}", dir.display())))?;
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let path = e.path();
            (path.extension()? == "toml").then(|| path.file_stem()?.to_str().map(str::to_owned))?
        })
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(input(format!("no scenario files in {}", dir.display())));
    }
    Ok(names)
}

fn mean(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = values.collect();
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len().max(2) - 1) as f64;
    (m, var.sqrt())
}

fn row(scenario: &str, mode: &'static str, runs: &[Run]) -> Row {
    let mine: Vec<&Run> = runs
        .iter()
        .filter(|r| r.scenario == scenario && r.mode == mode)
        .collect();
    let ok: Vec<&CycleResult> = mine.iter().filter_map(|r| r.result.as_ref()).collect();
    let (payload_mean, payload_sd) = mean(ok.iter().map(|r| r.report.payload_t));
    let rmse: Vec<f64> = ok.iter().filter_map(|r| r.force_rmse_n).collect();
    let thesis = THESIS_PAYLOAD_T
        .iter()
        .find(|(name, _, _)| *name == scenario)
        .and_then(|(_, nominal, modulated)| match mode {
            "nominal" => Some(*nominal),
            "modulated" => Some(*modulated),
            _ => None,
        });
    Row {
        scenario: scenario.to_owned(),
        mode,
        runs: mine.len(),
        failed: mine.len() - ok.len(),
        failure: mine.iter().find_map(|r| r.error.clone()),
        payload_t_mean: payload_mean,
        payload_t_sd: payload_sd,
        fill_ratio_mean: mean(ok.iter().map(|r| r.report.fill_ratio)).0,
        peak_force_n_mean: mean(ok.iter().map(|r| r.report.peak_force_n)).0,
        peak_force_n_max: ok
            .iter()
            .map(|r| r.report.peak_force_n)
            .fold(f64::NAN, f64::max),
        overload_events_total: ok.iter().map(|r| r.report.overload_events).sum(),
        overload_events_mean: mean(ok.iter().map(|r| f64::from(r.report.overload_events))).0,
        lift_events: ok.iter().map(|r| r.report.lift_events).sum(),
        drag_events: ok.iter().map(|r| r.report.drag_events).sum(),
        stall_events: ok.iter().map(|r| r.report.stall_events).sum(),
        overload_s_mean: mean(ok.iter().map(|r| r.report.overload_s)).0,
        lift_s_mean: mean(ok.iter().map(|r| r.report.lift_s)).0,
        drag_s_mean: mean(ok.iter().map(|r| r.report.drag_s)).0,
        stall_s_mean: mean(ok.iter().map(|r| r.report.stall_s)).0,
        halted_count: ok.iter().filter(|r| r.halted).count(),
        force_rmse_n_mean: (!rmse.is_empty()).then(|| mean(rmse.into_iter()).0),
        observer_rmse_n_mean: mean(ok.iter().map(|r| r.observer_rmse_n)).0,
        pattern_scale_mean: mean(ok.iter().map(|r| r.pattern_scale)).0,
        thesis_payload_t: thesis,
    }
}

/// The acceptance lines for the scenarios in `rows` (a line whose scenarios are absent
/// is left out; a scenario without results fails its lines).
fn acceptance(rows: &[Row]) -> Vec<Acceptance> {
    let find = |s: &str, m: &str| rows.iter().find(|r| r.scenario == s && r.mode == m);
    let complete = |r: &Row| r.failed == 0 && r.runs > 0;
    let mut lines = Vec::new();
    for nominal in rows.iter().filter(|r| r.mode == "nominal") {
        let Some(modulated) = find(&nominal.scenario, "modulated") else {
            continue;
        };
        lines.push(Acceptance {
            claim: format!("{}: modulated payload ≥ nominal", nominal.scenario),
            holds: complete(nominal)
                && complete(modulated)
                && modulated.payload_t_mean >= nominal.payload_t_mean,
            figures: format!(
                "{:.2} t vs {:.2} t{}",
                modulated.payload_t_mean,
                nominal.payload_t_mean,
                failures(&[nominal, modulated])
            ),
        });
    }
    for scenario in ["wrong-terrain", "buried-pipe"] {
        let (Some(nominal), Some(modulated)) =
            (find(scenario, "nominal"), find(scenario, "modulated"))
        else {
            continue;
        };
        lines.push(Acceptance {
            claim: format!(
                "{scenario}: nominal overloads; modulated has 0 overload events and no halt"
            ),
            holds: complete(nominal)
                && complete(modulated)
                && nominal.overload_events_total > 0
                && modulated.overload_events_total == 0
                && modulated.halted_count == 0,
            figures: format!(
                "nominal {} events, modulated {} events and {} halts{}",
                nominal.overload_events_total,
                modulated.overload_events_total,
                modulated.halted_count,
                failures(&[nominal, modulated])
            ),
        });
    }
    for modulated in rows.iter().filter(|r| r.mode == "modulated") {
        let Some(adaptive) = find(&modulated.scenario, "modulated-adaptive") else {
            continue;
        };
        lines.push(Acceptance {
            claim: format!(
                "{}: adaptive payload ≥ hand-tuned modulated, with 0 overloads",
                modulated.scenario
            ),
            holds: complete(modulated)
                && complete(adaptive)
                && adaptive.payload_t_mean >= modulated.payload_t_mean
                && adaptive.overload_events_total == 0,
            figures: format!(
                "{:.2} t vs {:.2} t, {} events (scale {:.2}){}",
                adaptive.payload_t_mean,
                modulated.payload_t_mean,
                adaptive.overload_events_total,
                adaptive.pattern_scale_mean,
                failures(&[modulated, adaptive])
            ),
        });
    }
    for scenario in BASIC {
        let Some(modulated) = find(scenario, "modulated") else {
            continue;
        };
        lines.push(Acceptance {
            claim: format!("{scenario}: modulated fill ratio within 120–150 %"),
            holds: complete(modulated) && (1.2..=1.5).contains(&modulated.fill_ratio_mean),
            figures: format!(
                "{:.0} %{}",
                100.0 * modulated.fill_ratio_mean,
                failures(&[modulated])
            ),
        });
    }
    lines
}

fn failures(rows: &[&Row]) -> String {
    let failed: Vec<String> = rows
        .iter()
        .filter(|r| r.failed > 0)
        .map(|r| {
            format!(
                "; {} {} of {} {} runs: {}",
                r.failed,
                if r.failed == 1 { "run" } else { "runs" },
                r.runs,
                r.mode,
                r.failure.as_deref().unwrap_or("no result")
            )
        })
        .collect();
    failed.concat()
}

fn print_table(rows: &[Row], acceptance: &[Acceptance]) {
    println!(
        "| scenario | mode | payload t | thesis t | fill % | peak force kN (max) | overloads (lift/drag/stall) | overload s (lift/drag/stall) | halts | pattern scale | force vs pattern kN | observer kN |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let thesis = r
            .thesis_payload_t
            .map_or("-".to_owned(), |t| format!("{t:.3}"));
        if r.failed == r.runs {
            println!(
                "| {} | {} | no result: {} | {thesis} | | | | | | | | |",
                r.scenario,
                r.mode,
                r.failure.as_deref().unwrap_or("-")
            );
            continue;
        }
        let failed = if r.failed > 0 {
            format!(" ({} of {} runs failed)", r.failed, r.runs)
        } else {
            String::new()
        };
        println!(
            "| {} | {} | {:.2} ± {:.2}{failed} | {thesis} | {:.0} | {:.0} ({:.0}) | {} ({}/{}/{}) | {:.2} ({:.2}/{:.2}/{:.2}) | {} | {:.2} | {} | {:.1} |",
            r.scenario,
            r.mode,
            r.payload_t_mean,
            r.payload_t_sd,
            100.0 * r.fill_ratio_mean,
            r.peak_force_n_mean / 1e3,
            r.peak_force_n_max / 1e3,
            r.overload_events_total,
            r.lift_events,
            r.drag_events,
            r.stall_events,
            r.overload_s_mean,
            r.lift_s_mean,
            r.drag_s_mean,
            r.stall_s_mean,
            r.halted_count,
            r.pattern_scale_mean,
            r.force_rmse_n_mean
                .map_or("-".to_owned(), |f| format!("{:.1}", f / 1e3)),
            r.observer_rmse_n_mean / 1e3,
        );
    }
    println!();
    for a in acceptance {
        println!(
            "{} {} ({})",
            if a.holds { "holds:" } else { "FAILS:" },
            a.claim,
            a.figures
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(scenario: &str, mode: &'static str, payload_t: f64, events: u32) -> Row {
        Row {
            scenario: scenario.into(),
            mode,
            runs: 3,
            failed: 0,
            failure: None,
            payload_t_mean: payload_t,
            payload_t_sd: 0.0,
            fill_ratio_mean: payload_t / 3.0,
            peak_force_n_mean: 2e5,
            peak_force_n_max: 2e5,
            overload_events_total: events,
            overload_events_mean: f64::from(events) / 3.0,
            lift_events: 0,
            drag_events: events,
            stall_events: 0,
            overload_s_mean: 0.0,
            lift_s_mean: 0.0,
            drag_s_mean: 0.0,
            stall_s_mean: 0.0,
            halted_count: 0,
            force_rmse_n_mean: None,
            observer_rmse_n_mean: 0.0,
            pattern_scale_mean: 1.0,
            thesis_payload_t: None,
        }
    }

    #[test]
    fn acceptance_lines_decide_on_the_figures_and_fail_without_results() {
        let rows = vec![
            row("wrong-terrain", "nominal", 3.0, 12),
            row("wrong-terrain", "modulated", 3.5, 0),
        ];
        let lines = acceptance(&rows);
        assert_eq!(lines.len(), 2, "{lines:?}");
        assert!(lines.iter().all(|l| l.holds), "{lines:?}");

        let mut worse = rows.clone();
        worse[1].overload_events_total = 1;
        worse[1].payload_t_mean = 2.9;
        assert!(acceptance(&worse).iter().all(|l| !l.holds));

        // A scenario whose runs had no plan fails its lines and says why.
        let mut missing = rows;
        missing[1].failed = 3;
        missing[1].failure = Some("no plan: features: residual 0.17 > 0.10 m".into());
        let lines = acceptance(&missing);
        assert!(lines.iter().all(|l| !l.holds));
        assert!(lines[0].figures.contains("no plan"), "{}", lines[0].figures);
    }
}
