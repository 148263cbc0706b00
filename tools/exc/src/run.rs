//! `exc run`: the main job (DESIGN §14) — the process set digs on the simulator, and this
//! command watches the plant's truth and the supervisor to report each cycle.
//!
//! The set (default `config/sim.toml`) is started as `exc launch` starts it, under a fresh
//! service prefix, with the run's `--scenario`, `--clock` and `--record` given to the
//! processes that take them. The cycle's numbers come from the channels, as a log reader
//! would compute them: payload when the tip is first 0.5 m above the original ground after
//! touching the soil, peak contact force, lift / drag / stall episodes (counted by the
//! plant's own `EpisodeCounter`), depth below the original ground, the estimate against the pattern
//! and against the truth. The run exits 0 when every cycle finished, 1 with the reason when
//! the supervisor halted, 2 on bad input.

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use serde_json::json;

use exc_bus::{Bus, ClockMode, ServicePrefix};
use exc_messages::{HaltReason, SupervisorState, channels};
use exc_plant::scenario::Scenario;
use exc_plant::world::EpisodeCounter;

use crate::InputError;
use crate::launch;

/// The process set digs N cycles.
#[derive(clap::Args)]
pub struct Args {
    /// The process set.
    #[arg(long, default_value = "config/sim.toml")]
    config: PathBuf,
    /// Cycles to dig (the plant cannot dump its bucket yet: 1).
    #[arg(long, default_value_t = 1)]
    cycles: u32,
    /// `realtime` (the simulator at 1 kHz) or `lockstep` (as fast as the set exchanges).
    #[arg(long, default_value = "realtime")]
    clock: ClockMode,
    /// `modulated` (force-pattern modulation) or `nominal` (the plan alone).
    #[arg(long, default_value = "modulated", value_parser = ["modulated", "nominal"])]
    mode: String,
    /// Scenario under `config/scenarios/`.
    #[arg(long, default_value = "flat-clay")]
    scenario: String,
    /// Record every channel to this MCAP file.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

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

/// How many unpaired samples of each side are kept (4 s at 1 kHz).
const UNPAIRED: usize = 4000;

impl Meter {
    fn pair_truth(&mut self, stamp_ns: u64, force: (f64, f64)) {
        match self.estimated.remove(&stamp_ns) {
            Some(estimate) => self.add_observer_error(estimate, force),
            None => keep(&mut self.external, stamp_ns, force),
        }
    }

    fn pair_estimate(&mut self, stamp_ns: u64, estimate: (f64, f64)) {
        match self.external.remove(&stamp_ns) {
            Some(force) => self.add_observer_error(estimate, force),
            None => keep(&mut self.estimated, stamp_ns, estimate),
        }
    }

    fn add_observer_error(&mut self, (ex, ez): (f64, f64), (x, z): (f64, f64)) {
        self.observer_sq.0 += (ex - x).powi(2) + (ez - z).powi(2);
        self.observer_sq.1 += 1;
    }
}

fn keep(unpaired: &mut BTreeMap<u64, (f64, f64)>, stamp_ns: u64, force: (f64, f64)) {
    unpaired.insert(stamp_ns, force);
    while unpaired.len() > UNPAIRED {
        unpaired.pop_first();
    }
}

/// What one cycle measured, from the channels.
#[derive(Default)]
struct Meter {
    engaged: bool,
    weighed: Option<(f64, f64)>,
    /// The stamp of the ground-truth sample at which the payload was weighed.
    weighed_stamp_ns: Option<u64>,
    peak_force_n: f64,
    max_depth_m: f64,
    episodes: [EpisodeCounter; 3],
    /// True external tip force `(x, z)` (N) by stamp, waiting for its estimate, and
    /// estimates waiting for their truth: the two channels arrive in either order.
    external: BTreeMap<u64, (f64, f64)>,
    estimated: BTreeMap<u64, (f64, f64)>,
    observer_sq: (f64, usize),
    pattern_sq: (f64, usize),
    last_time_s: f64,
    soil_kg: f64,
}

pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    if args.cycles != 1 {
        return Err(InputError(format!(
            "--cycles {}: only 1 cycle can be dug so far (the simulated machine cannot dump \
             its bucket and return yet)",
            args.cycles
        ))
        .into());
    }
    launch::status_to_stderr();
    let mut set = launch::load(&args.config)?;
    let config_dir = PathBuf::from("config");
    let scenario = Scenario::load(&config_dir.join("scenarios"), &args.scenario, &[])
        .map_err(|e| InputError(e.to_string()))?;
    let clock = match args.clock {
        ClockMode::Realtime => "realtime",
        ClockMode::Lockstep => "lockstep",
    };
    let record = args.record.as_ref().map(|p| p.display().to_string());
    set.adapt(|binary, process_args| match binary {
        "exc-sim" => {
            set_flag(process_args, "--clock", clock);
            set_flag(process_args, "--scenario", &args.scenario);
            true
        }
        "exc-planner" => {
            set_flag(process_args, "--scenario", &args.scenario);
            true
        }
        "exc-controller" | "exc-sensor-driver" | "exc-supervisor" => {
            set_flag(process_args, "--clock", clock);
            if binary == "exc-controller" {
                set_flag(process_args, "--soil", &scenario.soil.preset);
                set_flag(process_args, "--mode", &args.mode);
            }
            true
        }
        "exc-recorder" => match &record {
            Some(path) => {
                set_flag(process_args, "--out", path);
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

    let terrain = scenario.terrain.clone();
    // A cycle whose tip never rises 0.5 m above the ground (a plan made for other ground)
    // is weighed when the plan and its overtime are over, as `exc sim` does.
    let end_step = ((exc_dmp::CYCLE_TAU_S + exc_headless::OVERTIME_S) / 1e-3).round() as u64;
    let started = Instant::now();
    let mut meter = Meter::default();
    let mut halt: Option<(HaltReason, String)> = None;
    let mut misses: HashMap<String, u64> = HashMap::new();
    let mut watch = || -> anyhow::Result<Option<ExitCode>> {
        while let Some(t) = truth.receive()? {
            // The cycle ends at its weighing, as in `exc sim`.
            if meter.weighed_stamp_ns.is_some() {
                continue;
            }
            // Machine time from the step count (realtime stamps are CLOCK_MONOTONIC).
            let time_s = t.step as f64 * 1e-3;
            let dt_s = time_s - meter.last_time_s;
            meter.last_time_s = time_s;
            meter.soil_kg = t.bucket_soil_kg;
            let force = t.contact.force_norm_n();
            meter.peak_force_n = meter.peak_force_n.max(force);
            meter.engaged |= force > 0.0;
            let depth = terrain.ground_z_at_m(t.tip.x_m) - t.tip.z_m;
            meter.max_depth_m = meter.max_depth_m.max(depth);
            let stalled = t.cylinder_stalled.iter().any(|s| *s);
            for (edge, on) in
                meter
                    .episodes
                    .iter_mut()
                    .zip([t.base_lifted, t.base_dragged, stalled])
            {
                edge.update(on, dt_s);
            }
            let overtime = t.step >= end_step;
            if meter.weighed.is_none() && (meter.engaged && -depth >= 0.5 || overtime) {
                meter.weighed = Some((t.bucket_soil_kg, time_s));
                meter.weighed_stamp_ns = Some(t.header.stamp_ns);
            }
            meter.pair_truth(
                t.header.stamp_ns,
                (t.external.force_x_n, t.external.force_z_n),
            );
        }
        while let Some(e) = estimates.receive()? {
            // Estimates of the steps before the weighing (the one answering the step that
            // reached it has been published before that step was made).
            let after = meter
                .weighed_stamp_ns
                .is_some_and(|w| e.header.stamp_ns >= w);
            if !e.valid || after {
                continue;
            }
            meter.pair_estimate(e.header.stamp_ns, (e.tip.force_x_n, e.tip.force_z_n));
            if e.pattern_force_n > 0.0 {
                meter.pattern_sq.0 += (e.force_norm_n - e.pattern_force_n).powi(2);
                meter.pattern_sq.1 += 1;
            }
        }
        while let Some(h) = beats.receive()? {
            misses.insert(
                h.header.source.as_str().to_owned(),
                h.deadline_misses + h.loop_overruns,
            );
        }
        if let Some(s) = statuses.latest()?
            && s.state == SupervisorState::Halted
        {
            halt = Some((s.halt_reason, s.halt_detail.as_str().to_owned()));
            return Ok(Some(ExitCode::FAILURE));
        }
        if meter.weighed.is_some() {
            return Ok(Some(ExitCode::SUCCESS));
        }
        Ok(None)
    };
    let code = launch::supervise_with(&set, &prefix_text, &heartbeats, None, &mut watch)?;
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;

    let rated_kg = exc_model::MachineParams::load(config_dir.join("excavator.toml"))?
        .bucket
        .rated_load_kg;
    let (payload_kg, cycle_s) = meter.weighed.unwrap_or((meter.soil_kg, meter.last_time_s));
    let [lift, drag, stall] = meter.episodes.map(|e| e.episodes);
    let rms = |(sum, n): (f64, usize)| (n > 0).then(|| (sum / n as f64).sqrt());
    let halted = halt.as_ref().is_some_and(|(r, _)| *r != HaltReason::None);
    let halt_reason = halt
        .as_ref()
        .filter(|(r, _)| *r != HaltReason::None)
        .map(|(r, _)| exc_supervisor::reason_name(*r));
    let finished = meter.weighed.is_some();
    let cycle = json!({
        "cycle": 1,
        "scenario": scenario.name,
        "mode": args.mode,
        "seed": scenario.seed,
        "payload_t": payload_kg / 1000.0,
        "fill_ratio": payload_kg / rated_kg,
        "cycle_s": cycle_s,
        "peak_force_n": meter.peak_force_n,
        "overload_events": lift + drag + stall,
        "lift_events": lift,
        "drag_events": drag,
        "stall_events": stall,
        "halted": halted,
        "halt_reason": halt_reason,
        "force_rmse_n": rms(meter.pattern_sq),
        "observer_rmse_n": rms(meter.observer_sq),
        "max_depth_m": meter.max_depth_m,
        "mass_balance_error": null,
        "wall_ms": wall_ms,
    });
    let soils = exc_plant::soil::SoilPresets::load(&config_dir.join("soil.toml"))?;
    let density = soils.get(&scenario.soil.preset)?.density_kg_per_m3;
    let m3_per_h = if finished && cycle_s > 0.0 {
        payload_kg / density / cycle_s * 3600.0
    } else {
        0.0
    };
    let deadline_misses: u64 = misses.values().sum();
    let summary = json!({
        "summary": true,
        "cycles": u32::from(finished),
        "total_payload_t": if finished { payload_kg / 1000.0 } else { 0.0 },
        "m3_per_h": m3_per_h,
        "deadline_misses": deadline_misses,
        "halted": halted,
    });
    if args.json {
        println!("{cycle}");
        println!("{summary}");
    } else {
        println!(
            "cycle 1 ({}, {}): payload {:.2} t ({:.0} % of rated), {:.2} s, peak force {:.0} kN, \
             overloads {} (lift {lift}, drag {drag}, stall {stall}), max depth {:.2} m{}",
            scenario.name,
            clock,
            payload_kg / 1000.0,
            100.0 * payload_kg / rated_kg,
            cycle_s,
            meter.peak_force_n / 1e3,
            lift + drag + stall,
            meter.max_depth_m,
            match &halt {
                Some((HaltReason::None, why)) => format!(", {why}"),
                Some((reason, detail)) => format!(
                    ", HALTED: {} ({detail})",
                    exc_supervisor::reason_name(*reason)
                ),
                None => String::new(),
            }
        );
        println!(
            "summary: {} of 1 cycles, {:.2} t, {:.0} m³/h, {deadline_misses} deadline misses",
            u32::from(finished),
            if finished { payload_kg / 1000.0 } else { 0.0 },
            m3_per_h
        );
    }
    Ok(code)
}
