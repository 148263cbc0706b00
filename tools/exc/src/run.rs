//! `exc run`: the main job (DESIGN §14) — the process set digs on the simulator, and this
//! command watches the plant's truth and the supervisor to report each cycle.
//!
//! The set (default `config/sim.toml`) is started as `exc launch` starts it, under a fresh
//! service prefix, with the run's `--scenario`, `--clock` and `--record` given to the
//! processes that take them. Each cycle's numbers come from the channels, as a log reader
//! would compute them ([`meter`]), and its line is printed when the controller reports it
//! done. The run exits 0 when every cycle finished, 1 with the reason when the supervisor
//! halted, 2 on bad input.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use serde_json::json;

use exc_bus::{Bus, ClockMode, ServicePrefix};
use exc_messages::{HaltReason, SupervisorState, channels};

use crate::InputError;
use crate::launch;

mod meter;
use meter::{CycleNumbers, RunMeter};

/// Most cycles one run digs: ten cuts of ≈ 0.45 m make a 4.5 m trench, within the
/// machine's ≈ 7 m digging depth (config/excavator.toml).
const MAX_CYCLES: u32 = 10;

/// The process set digs N cycles.
#[derive(clap::Args)]
pub struct Args {
    /// The process set.
    #[arg(long, default_value = "config/sim.toml")]
    config: PathBuf,
    /// Cycles to dig: each starts where its plan says, digs, pours into the truck.
    #[arg(long, default_value_t = 1)]
    cycles: u32,
    /// `realtime` (the simulator at 1 kHz) or `lockstep` (as fast as the set exchanges).
    #[arg(long, default_value = "realtime")]
    clock: ClockMode,
    /// `modulated` (force-pattern modulation), `modulated-adaptive` (with the medium's
    /// scale estimated in each cut) or `nominal` (the plan alone).
    #[arg(long, default_value = "modulated", value_parser = ["modulated", "modulated-adaptive", "nominal"])]
    mode: String,
    /// Scenario under `config/scenarios/`.
    #[arg(long, default_value = "flat-clay")]
    scenario: String,
    /// Override a scenario key for the simulator, e.g. `--set terrain.slope_deg=20`
    /// (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// `learned` (the shipped model turns the LiDAR's terrain features into each plan;
    /// the controller follows the experts' force pattern) or `taught` (the scenario's
    /// taught path and its own pattern, as `exc sim` runs it).
    #[arg(long, default_value = "learned", value_parser = ["learned", "taught"])]
    planner: String,
    /// Record every channel to this MCAP file.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Do not ask for real-time scheduling (SCHED_FIFO and locked memory, which the 1 kHz
    /// processes ask for in realtime when permitted; see the README). Sets EXC_RT=off.
    #[arg(long)]
    no_rt: bool,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Also serve the set's channels live over the Foxglove WebSocket protocol on
    /// HOST:PORT (default 127.0.0.1:8765; loopback unless you name another address).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = launch::LIVE_VIEW_DEFAULT)]
    foxglove: Option<String>,
}

/// How long the planner may have no plan for the next cycle before the run gives up.
const NO_PLAN_GRACE: std::time::Duration = std::time::Duration::from_secs(5);

/// Sets `flag value` in `args`, replacing a value already given.
fn set_flag(args: &mut Vec<String>, flag: &str, value: &str) {
    match args.iter().position(|a| a == flag) {
        Some(i) if i + 1 < args.len() => args[i + 1] = value.to_owned(),
        _ => {
            args.push(flag.to_owned());
            args.push(value.to_owned());
        }
    }
}

pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    if args.cycles == 0 || args.cycles > MAX_CYCLES {
        return Err(InputError(format!(
            "--cycles {}: must be in 1..={MAX_CYCLES} (each digs the trench deeper by about \
             the cut's depth)",
            args.cycles
        ))
        .into());
    }
    launch::status_to_stderr();
    if args.no_rt {
        // SAFETY: single-threaded here; the children inherit it.
        unsafe { std::env::set_var(exc_bus::realtime::RT_ENV, "off") };
    }
    let mut set = launch::load(&args.config)?;
    if let Some(addr) = &args.foxglove {
        set.add_live_view(addr)?;
    }
    let config_dir = PathBuf::from("config");
    let setup = exc_headless::CycleSetup::load(&config_dir, &args.scenario, &args.sets)
        .map_err(|e| InputError(e.to_string()))?;
    let scenario = &setup.sim.scenario;
    let clock = match args.clock {
        ClockMode::Realtime => "realtime",
        ClockMode::Lockstep => "lockstep",
    };
    let record = args.record.as_ref().map(|p| p.display().to_string());
    let plan_dir = tempfile::tempdir().context("cannot make a directory for the taught plan")?;
    let taught_plan = plan_dir.path().join("taught-plan.json");
    if args.planner == "taught" {
        setup.write_taught_plan(&taught_plan)?;
    }
    set.adapt(|binary, process_args| match binary {
        "exc-sim" => {
            set_flag(process_args, "--clock", clock);
            set_flag(process_args, "--scenario", &args.scenario);
            for set in &args.sets {
                process_args.push("--set".into());
                process_args.push(set.clone());
            }
            true
        }
        "exc-planner" => {
            // The scenario reaches the planner as flags and a plan file: it does not link
            // the simulator.
            let [ground, ground_m, slope, slope_deg] = setup.planner_bias_args();
            set_flag(process_args, &ground, &ground_m);
            set_flag(process_args, &slope, &slope_deg);
            if args.planner == "taught" {
                set_flag(
                    process_args,
                    "--taught-plan",
                    &taught_plan.display().to_string(),
                );
            }
            true
        }
        "exc-controller" | "exc-sensor-driver" | "exc-supervisor" => {
            set_flag(process_args, "--clock", clock);
            if binary == "exc-controller" {
                set_flag(process_args, "--soil", &scenario.soil.preset);
                set_flag(process_args, "--mode", &args.mode);
                if args.planner == "taught" && !process_args.iter().any(|a| a == "--taught-pattern")
                {
                    process_args.push("--taught-pattern".into());
                }
            }
            true
        }
        "exc-recorder" => match &record {
            Some(path) => {
                set_flag(process_args, "--out", path);
                for (key, value) in [
                    ("scenario", args.scenario.as_str()),
                    ("mode", args.mode.as_str()),
                    ("planner", args.planner.as_str()),
                    ("clock", clock),
                ] {
                    process_args.push("--meta".into());
                    process_args.push(format!("{key}={value}"));
                }
                true
            }
            None => false,
        },
        _ => true,
    });

    // The prefix given (`--prefix`, EXC_PREFIX), else one of this run's own.
    let prefix_text = std::env::var(channels::PREFIX_ENV)
        .unwrap_or_else(|_| format!("run-{}", std::process::id()));
    let prefix = ServicePrefix::new(&prefix_text).map_err(|e| InputError(e.to_string()))?;
    let bus = Bus::with_prefix("exc-run", prefix).context("cannot open the bus")?;
    let heartbeats = bus.subscriber(&channels::HEARTBEAT)?;
    let truth = bus.subscriber(&channels::SIM_GROUND_TRUTH)?;
    let estimates = bus.subscriber(&channels::FORCE_ESTIMATE)?;
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS)?;
    let beats = bus.subscriber(&channels::HEARTBEAT)?;

    let controller_statuses = bus.subscriber(&channels::CONTROLLER_STATUS)?;
    let plans = bus.subscriber(&channels::NOMINAL_PLAN)?;
    // The planner's reason when it has no plan for the cycle the run waits on.
    let mut no_plan: Option<String> = None;
    let mut invalid_since: Option<(Instant, String)> = None;
    // A cycle whose tip never rises 0.5 m above the ground (a plan made for other ground)
    // is weighed when the plan and its overtime are over, as `exc sim` does.
    let weigh_by_steps = ((exc_dmp::CYCLE_TAU_S + exc_headless::OVERTIME_S) / 1e-3).round() as u64;
    let mut meter = RunMeter::new(scenario.terrain.clone(), weigh_by_steps);
    // Machine time against wall time, from the first ground truth to the last.
    let mut pace: Option<((Instant, u64), (Instant, u64))> = None;
    let wanted = args.cycles as usize;
    let started = Instant::now();
    let mut halt: Option<(HaltReason, String)> = None;
    // Per process: overruns and misses, and the worst lateness behind them (ns).
    let mut misses: HashMap<String, (u64, u64)> = HashMap::new();
    let mut printed = 0;
    let rated_kg = exc_model::MachineParams::load(config_dir.join("excavator.toml"))
        .map_err(|e| InputError(e.to_string()))?
        .bucket
        .rated_load_kg;
    let soils = exc_plant::soil::SoilPresets::load(&config_dir.join("soil.toml"))
        .map_err(|e| InputError(e.to_string()))?;
    let density = soils
        .get(&scenario.soil.preset)
        .map_err(|e| InputError(e.to_string()))?
        .density_kg_per_m3;
    let report = Report {
        scenario: &scenario.name,
        seed: scenario.seed,
        mode: &args.mode,
        clock,
        rated_kg,
        json: args.json,
    };
    let mut watch = || -> anyhow::Result<Option<ExitCode>> {
        // Statuses first: a cycle's `Done` splits the truth that follows it.
        while let Some(s) = controller_statuses.receive()? {
            meter.on_status(&s);
        }
        while let Some(t) = truth.receive()? {
            meter.on_truth(&t);
            let now = (Instant::now(), t.step);
            pace = Some((pace.map_or(now, |(first, _)| first), now));
        }
        while let Some(e) = estimates.receive()? {
            meter.on_estimate(&e);
        }
        while let Some(h) = beats.receive()? {
            misses.insert(
                h.header.source.as_str().to_owned(),
                (h.deadline_misses + h.loop_overruns, h.worst_late_ns),
            );
        }
        // Each cycle's line as soon as it is done.
        let finished = meter.finished();
        for numbers in finished.iter().take(wanted).skip(printed) {
            report.cycle(numbers, None);
            printed += 1;
        }
        // A cycle the planner cannot plan will never come.
        // (The learned planner has none until the LiDAR's first valid features: a plan
        // that stays invalid for NO_PLAN_GRACE ends the run with its reason.)
        while let Some(p) = plans.receive()? {
            if p.valid {
                invalid_since = None;
            } else if printed < wanted {
                let why = format!(
                    "the planner has no plan for cycle {}: {}",
                    printed + 1,
                    p.invalid_reason.as_str()
                );
                let since = invalid_since.take().map_or_else(Instant::now, |(t, _)| t);
                invalid_since = Some((since, why));
            }
        }
        if let Some((since, why)) = &invalid_since
            && since.elapsed() > NO_PLAN_GRACE
        {
            no_plan = Some(why.clone());
            return Ok(Some(ExitCode::FAILURE));
        }
        if let Some(s) = statuses.latest()?
            && s.state == SupervisorState::Halted
        {
            halt = Some((s.halt_reason, s.halt_detail.as_str().to_owned()));
            return Ok(Some(ExitCode::FAILURE));
        }
        Ok((printed >= wanted).then_some(ExitCode::SUCCESS))
    };
    let code = launch::supervise_with(&set, &bus, &heartbeats, None, &mut watch)?;
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;

    let mut cycles = meter.finished();
    cycles.truncate(wanted);
    if let Some(why) = &no_plan {
        tracing::error!("{why}");
    }
    // A run that stopped early reports the cycle it was in (not one never planned, nor
    // one that never ran: a set that did not start, a run interrupted between cycles).
    let current = meter.current();
    if cycles.len() < wanted && no_plan.is_none() && current.total_cycle_s > 0.0 {
        report.cycle(&current, halt.as_ref());
    }
    let interrupted = exc_bus::shutdown::signal_name();
    // (+ 0.0: an empty sum is −0.0, printed "-0.00 t")
    let total_kg: f64 = cycles.iter().map(|c| c.payload_kg).sum::<f64>() + 0.0;
    let total_s: f64 = cycles.iter().map(|c| c.total_cycle_s).sum();
    let m3_per_h = if total_s > 0.0 {
        total_kg / density / total_s * 3600.0
    } else {
        0.0
    };
    let deadline_misses: u64 = misses.values().map(|(n, _)| n).sum();
    // Which processes missed, and by how much (lockstep processes count none: the
    // machine waits for them).
    let mut late: Vec<_> = misses.iter().filter(|(_, (n, _))| *n > 0).collect();
    late.sort_by_key(|(name, (n, _))| (std::cmp::Reverse(*n), name.as_str()));
    let about: Vec<String> = late
        .iter()
        .map(|(name, (n, worst_ns))| {
            format!("{name}: {n}, worst {:.1} ms late", *worst_ns as f64 * 1e-6)
        })
        .collect();
    let about = if about.is_empty() {
        String::new()
    } else {
        format!(" ({})", about.join("; "))
    };
    let halted = halt.as_ref().is_some_and(|(r, _)| *r != HaltReason::None);
    let (machine_s, speed) = pace.map_or((0.0, 0.0), |((t0, s0), (t1, s1))| {
        let machine_s = s1.saturating_sub(s0) as f64 * 1e-3;
        (
            machine_s,
            machine_s / t1.duration_since(t0).as_secs_f64().max(1e-9),
        )
    });
    if args.json {
        println!(
            "{}",
            json!({
                "summary": true,
                "cycles": cycles.len(),
                "total_payload_t": total_kg / 1000.0,
                "total_dumped_t": cycles.iter().map(|c| c.dumped_kg).sum::<f64>() / 1000.0,
                "m3_per_h": m3_per_h,
                "deadline_misses": deadline_misses,
                "misses_by_process": misses
                    .iter()
                    .map(|(name, (n, worst_ns))| (name.clone(), json!({"misses": n, "worst_late_ns": worst_ns})))
                    .collect::<serde_json::Map<_, _>>(),
                "halted": halted,
                "interrupted": interrupted,
                "wall_ms": wall_ms,
                "machine_s": machine_s,
                "speed_over_real_time": speed,
            })
        );
    } else {
        println!(
            "summary: {} of {wanted} cycles, {:.2} t, {:.0} m³/h, {machine_s:.1} s of machine time at {speed:.1}× real time, {deadline_misses} deadline misses{about}{}{}",
            cycles.len(),
            total_kg / 1000.0,
            m3_per_h,
            match &halt {
                Some((reason, detail)) if *reason != HaltReason::None => format!(
                    ", HALTED: {} ({detail})",
                    exc_supervisor::reason_name(*reason)
                ),
                _ => String::new(),
            },
            interrupted.map_or_else(String::new, |s| format!(", INTERRUPTED by {s}"))
        );
    }
    // Fewer cycles than asked is not a success, however the set ended.
    if cycles.len() < wanted && code == ExitCode::SUCCESS {
        return Ok(ExitCode::FAILURE);
    }
    Ok(code)
}

/// How a run prints its cycles.
struct Report<'a> {
    scenario: &'a str,
    seed: u64,
    mode: &'a str,
    clock: &'a str,
    rated_kg: f64,
    json: bool,
}

impl Report<'_> {
    /// One cycle's line (JSON: the fields of `exc sim` plus `cycle`, DESIGN §14).
    fn cycle(&self, c: &CycleNumbers, halt: Option<&(HaltReason, String)>) {
        let [lift, drag, stall] = c.episodes;
        let [lift_s, drag_s, stall_s] = c.overload_kind_s;
        let reason = halt
            .filter(|(r, _)| *r != HaltReason::None)
            .map(|(r, _)| exc_supervisor::reason_name(*r));
        if self.json {
            println!(
                "{}",
                json!({
                    "cycle": c.cycle,
                    "scenario": self.scenario,
                    "mode": self.mode,
                    "seed": self.seed,
                    "payload_t": c.payload_kg / 1000.0,
                    "fill_ratio": c.payload_kg / self.rated_kg,
                    "cycle_s": c.cycle_s,
                    "total_cycle_s": c.total_cycle_s,
                    "dumped_t": c.dumped_kg / 1000.0,
                    "peak_force_n": c.peak_force_n,
                    "overload_events": lift + drag + stall,
                    "lift_events": lift,
                    "drag_events": drag,
                    "stall_events": stall,
                    "overload_s": c.overload_s,
                    "lift_s": lift_s,
                    "drag_s": drag_s,
                    "stall_s": stall_s,
                    "in_band": (1.2..=1.5).contains(&(c.payload_kg / self.rated_kg)),
                    "halted": reason.is_some(),
                    "halt_reason": reason,
                    "force_rmse_n": c.force_rmse_n,
                    "observer_rmse_n": c.observer_rmse_n,
                    "swept_fill_ratio": c.swept_fill_ratio,
                    "max_depth_m": c.max_depth_m,
                    "mass_balance_error": null,
                    "finished": c.finished,
                })
            );
        } else {
            println!(
                "cycle {} ({}, {}): payload {:.2} t ({:.0} % of rated) at {:.2} s, {:.2} t to \
                 the truck, cycle {:.1} s, peak force {:.0} kN, overloads {} in {:.2} s \
                 (lift {lift}/{lift_s:.2} s, drag {drag}/{drag_s:.2} s, stall {stall}/{stall_s:.2} s), trench {:.2} m deep{}",
                c.cycle,
                self.scenario,
                self.clock,
                c.payload_kg / 1000.0,
                100.0 * c.payload_kg / self.rated_kg,
                c.cycle_s,
                c.dumped_kg / 1000.0,
                c.total_cycle_s,
                c.peak_force_n / 1e3,
                lift + drag + stall,
                c.overload_s,
                c.max_depth_m,
                match halt {
                    Some((HaltReason::None, why)) => format!(", {why}"),
                    Some((reason, detail)) => format!(
                        ", HALTED: {} ({detail})",
                        exc_supervisor::reason_name(*reason)
                    ),
                    None if !c.finished => ", unfinished".to_owned(),
                    None => String::new(),
                }
            );
        }
    }
}
