//! The whole supervisor as one component: every check of DESIGN §10 on the samples the
//! process hands it, the latched halt, and the enable lease.

use exc_messages::{
    EnableLease, ForceEstimate, HaltReason, Header, Heartbeat, MachineState, Name, ProcessState,
    SupervisorMode, SupervisorState, SupervisorStatus,
};
use serde::Deserialize;

use crate::{ForceOverload, SupervisorError, Verdict, parse_mode};

/// The supervisor's settings (the `[supervisor]` table of a process set's config).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// `enforce` (halts stop the machine) or `monitor` (halts are recorded only).
    pub mode: String,
    /// Estimated tip force above which it halts (N).
    pub force_limit_n: f64,
    /// Machine state older than this is stale (ns).
    pub state_deadline_ns: u64,
    /// A critical process whose last heartbeat is older than this is silent (ns).
    pub heartbeat_deadline_ns: u64,
    /// The supervisor's own loop not run for longer than this is a halt of its own
    /// (`supervisor_overrun`, ns; in state_deadline_ns..=heartbeat_deadline_ns). A shorter
    /// absence past the state deadline is counted and not blamed on the state: the
    /// leases it did not renew had stopped the machine meanwhile.
    pub overrun_ns: u64,
    /// How long each enable lease is valid (ns, ≤ 10 ms: DESIGN §10).
    pub lease_ns: u64,
    /// Invalid machine state (validity flags down, NaN, out of range) tolerated this long
    /// before it is a halt (ns; 0: the first invalid sample halts).
    pub invalid_tolerance_ns: u64,
    /// How far a measured joint may pass its limit before it is a halt (rad).
    pub joint_limit_margin_rad: f64,
    /// Processes whose death or silence halts (their heartbeat `source` names).
    pub critical: Vec<String>,
    /// Processes that only watch (the live view): their joining, stopping or death never
    /// stops the machine. None of them may be critical.
    #[serde(default)]
    pub viewers: Vec<String>,
}

/// What the machine can do, from its parameters (`config/excavator.toml`): the joint
/// limits `[boom, arm, bucket]` (rad) and the largest force a cylinder group can exert
/// at relief pressure, which bounds any tip force the machine can make (N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MachineRange {
    /// Lower limits.
    pub min_rad: [f64; 3],
    /// Upper limits.
    pub max_rad: [f64; 3],
    /// The strongest cylinder group's push at relief (N).
    pub max_force_n: f64,
}

/// The shortest state deadline: one sample period of the 1 kHz loop.
const MIN_STATE_DEADLINE_NS: u64 = 1_000_000;
/// The longest state deadline: half a second unobserved is ≈ 0.5 m of bucket travel at
/// digging speed (estimate), beyond anything a supervisor may allow.
const MAX_STATE_DEADLINE_NS: u64 = 500_000_000;
/// The longest heartbeat deadline: 50 missed beats.
const MAX_HEARTBEAT_DEADLINE_NS: u64 = 5_000_000_000;
/// The heartbeat period of every process (exc-bus `HEARTBEAT_PERIOD`): a shorter
/// deadline would call every process silent.
const HEARTBEAT_PERIOD_NS: u64 = 100_000_000;

/// What the supervisor publishes after a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorOutput {
    /// The status (state, latched reason, counts).
    pub status: SupervisorStatus,
    /// The lease: enabled until `valid_until_ns`, or an explicit stop.
    pub lease: EnableLease,
}

/// The clock the machine runs on (DESIGN §1), which decides what "late" means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MachineClock {
    /// The machine moves at wall-clock pace: every deadline is wall-clock time.
    #[default]
    Realtime,
    /// The simulated machine steps only when the loop has answered, so it waits for late
    /// processes. Liveness (heartbeats, pids) stays wall-clock; the state deadline
    /// becomes the heartbeat deadline (a stalled state stream is a slow process, not a
    /// machine moving unobserved); the invalid-data tolerance and the enable lease run on
    /// machine time (the state stamps; a lease is stamped with the newest step whose
    /// state and estimate are both judged), so a run's outcome does not depend on how the
    /// operating system schedules the processes.
    Lockstep,
}

#[derive(Debug, Clone, PartialEq)]
struct Watched {
    name: Name,
    last_ns: Option<u64>,
    state: ProcessState,
    dead: bool,
}

/// Every check of DESIGN §10, latched, with the enable lease. No I/O, no clock: the
/// process feeds it samples with the time they were received and ticks it at its rate.
///
/// * Halts on: estimated tip force over the limit (checked on every estimate), a critical
///   process dead or silent past `heartbeat_deadline_ns`, machine state older than
///   `state_deadline_ns`, invalid state for longer than `invalid_tolerance_ns`, a joint
///   past its limit (+ margin), or a stop request.
/// * Starts in `Starting`: no lease until every critical process has reported `Running`
///   and a valid state has arrived; then `Enabled`. A halt latches (`Halted` in enforce
///   mode) until [`Supervisor::reset`]; the first reason stays in the status.
/// * In monitor mode halts are recorded (reason, time, count) and the lease continues.
#[derive(Debug, Clone)]
pub struct Supervisor {
    config: SupervisorConfig,
    mode: SupervisorMode,
    joints: MachineRange,
    force: ForceOverload,
    watched: Vec<Watched>,
    last_state_ns: Option<u64>,
    invalid_since_ns: Option<u64>,
    invalid_why: &'static str,
    status: SupervisorStatus,
    lease_seq: u64,
    clock: MachineClock,
    /// The newest state stamp: machine time.
    machine_ns: u64,
    /// The newest force estimate's stamp (the state it answers).
    estimate_ns: u64,
    /// When the process's loop last woke.
    last_wake_ns: Option<u64>,
    /// Every process heard from before the set was enabled (and within a heartbeat
    /// deadline after): the set's members.
    members: Vec<Name>,
    /// When the set was first enabled.
    enabled_at_ns: Option<u64>,
    /// The newest state's joint rates (rad/s).
    last_rates_rad_s: Option<[f64; 3]>,
    /// Wake-ups later than the state deadline but within the overrun (counted, not halts).
    overruns: u64,
    /// When a halt was last cleared: the set re-enables [`RESET_SETTLE_NS`] after it at
    /// the earliest, so that the controller has heard of it and started over.
    reset_at_ns: Option<u64>,
}

/// How long after a reset the supervisor stays `Starting` (ns): five of its status
/// periods, so that the controller has the news (and drops its plan) before any lease.
pub const RESET_SETTLE_NS: u64 = 50_000_000;

/// Below this rate a joint holds (rad/s; estimate: digging moves the joints at 0.1–0.5
/// rad/s, a held machine's rates are sensor noise of a few mrad/s).
pub const HOLD_RATE_RAD_S: f64 = 0.02;

fn range_error(key: &'static str, value: f64, allowed: &'static str) -> SupervisorError {
    SupervisorError::Range {
        key,
        value,
        allowed,
    }
}

impl Supervisor {
    /// A supervisor with `config` for a machine whose joints range over `joints`.
    pub fn new(config: SupervisorConfig, machine: MachineRange) -> Result<Self, SupervisorError> {
        let mode = parse_mode(&config.mode)?;
        let force = ForceOverload::new(mode, config.force_limit_n)?;
        if config.lease_ns == 0 || config.lease_ns > 10_000_000 {
            return Err(range_error(
                "supervisor.lease_ns",
                config.lease_ns as f64,
                "must be in (0, 10 ms] (DESIGN §10)",
            ));
        }
        let setting = |key, detail: String| Err(SupervisorError::Setting { key, detail });
        let ms = |ns: u64| ns as f64 * 1e-6;
        if !(MIN_STATE_DEADLINE_NS..=MAX_STATE_DEADLINE_NS).contains(&config.state_deadline_ns) {
            return setting(
                "supervisor.state_deadline_ns",
                format!(
                    "{} ns ({:.3} ms) must be in {:.0}..={:.0} ms: one sample period of the 1 kHz \
                     loop at least, and no longer than the machine may move unobserved",
                    config.state_deadline_ns,
                    ms(config.state_deadline_ns),
                    ms(MIN_STATE_DEADLINE_NS),
                    ms(MAX_STATE_DEADLINE_NS)
                ),
            );
        }
        if !(HEARTBEAT_PERIOD_NS + 1..=MAX_HEARTBEAT_DEADLINE_NS)
            .contains(&config.heartbeat_deadline_ns)
        {
            return setting(
                "supervisor.heartbeat_deadline_ns",
                format!(
                    "{} ns must be longer than the heartbeat period ({:.0} ms) and at most {:.0} ms",
                    config.heartbeat_deadline_ns,
                    ms(HEARTBEAT_PERIOD_NS),
                    ms(MAX_HEARTBEAT_DEADLINE_NS)
                ),
            );
        }
        if !(config.state_deadline_ns..=config.heartbeat_deadline_ns).contains(&config.overrun_ns) {
            return setting(
                "supervisor.overrun_ns",
                format!(
                    "{} ns must be between the state deadline ({} ns) and the heartbeat \
                     deadline ({} ns)",
                    config.overrun_ns, config.state_deadline_ns, config.heartbeat_deadline_ns
                ),
            );
        }
        if config.invalid_tolerance_ns > config.state_deadline_ns {
            return setting(
                "supervisor.invalid_tolerance_ns",
                format!(
                    "{} ns is longer than the state deadline ({} ns): invalid data would be \
                     followed longer than a missing state",
                    config.invalid_tolerance_ns, config.state_deadline_ns
                ),
            );
        }
        if !(machine.max_force_n.is_finite() && config.force_limit_n <= machine.max_force_n) {
            return setting(
                "supervisor.force_limit_n",
                format!(
                    "{} N is beyond anything this machine can exert (its strongest cylinder \
                     group pushes {:.0} N at relief, config/excavator.toml): it would never halt",
                    config.force_limit_n, machine.max_force_n
                ),
            );
        }
        if config.critical.is_empty() {
            return setting(
                "supervisor.critical",
                "is empty: the death of the driver or the controller would halt nothing \
                 (name the processes whose loss must stop the machine)"
                    .into(),
            );
        }
        for (i, name) in config.critical.iter().enumerate() {
            if name.is_empty() || Name::new(name).as_str() != name {
                return setting(
                    "supervisor.critical",
                    format!("`{name}` is not a process name (1..=32 bytes)"),
                );
            }
            if config.critical[..i].contains(name) {
                return setting("supervisor.critical", format!("`{name}` is named twice"));
            }
        }
        for (i, name) in config.viewers.iter().enumerate() {
            if name.is_empty() || Name::new(name).as_str() != name {
                return setting(
                    "supervisor.viewers",
                    format!("`{name}` is not a process name (1..=32 bytes)"),
                );
            }
            if config.viewers[..i].contains(name) || config.critical.contains(name) {
                return setting(
                    "supervisor.viewers",
                    format!("`{name}` is named twice, or is also critical"),
                );
            }
        }
        let margin = config.joint_limit_margin_rad;
        if !(margin.is_finite() && (0.0..=0.5).contains(&margin)) {
            return Err(range_error(
                "supervisor.joint_limit_margin_rad",
                margin,
                "must be in [0, 0.5] rad",
            ));
        }
        let watched = config
            .critical
            .iter()
            .map(|name| Watched {
                name: Name::new(name),
                last_ns: None,
                state: ProcessState::Starting,
                dead: false,
            })
            .collect();
        Ok(Self {
            status: SupervisorStatus {
                header: Header {
                    source: Name::new("supervisor"),
                    ..Default::default()
                },
                mode,
                state: SupervisorState::Starting,
                ..Default::default()
            },
            config,
            mode,
            joints: machine,
            force,
            watched,
            last_state_ns: None,
            invalid_since_ns: None,
            invalid_why: "",
            lease_seq: 0,
            clock: MachineClock::Realtime,
            machine_ns: 0,
            estimate_ns: 0,
            last_wake_ns: None,
            members: Vec::new(),
            enabled_at_ns: None,
            last_rates_rad_s: None,
            overruns: 0,
            reset_at_ns: None,
        })
    }

    /// Runs on `clock` (default [`MachineClock::Realtime`]).
    pub fn with_clock(mut self, clock: MachineClock) -> Self {
        self.clock = clock;
        self
    }

    /// How old the newest state may be (wall clock), for this clock.
    fn state_deadline_ns(&self) -> u64 {
        match self.clock {
            MachineClock::Realtime => self.config.state_deadline_ns,
            MachineClock::Lockstep => self.config.heartbeat_deadline_ns,
        }
    }

    /// Wake-ups later than the state deadline that were not yet an overrun halt.
    pub fn late_wakes(&self) -> u64 {
        self.overruns
    }

    /// The configuration it runs with.
    pub fn config(&self) -> &SupervisorConfig {
        &self.config
    }

    /// The current status.
    pub fn status(&self) -> &SupervisorStatus {
        &self.status
    }

    /// A process's heartbeat, received at `now_ns`. A process that reports `Stopping` is
    /// leaving the set (an orderly stop, or its loop ended on an error): the machine must
    /// stop, and the status says who started it (`Requested`, "<name> stopping") rather
    /// than the stale state that follows.
    pub fn on_heartbeat(&mut self, heartbeat: &Heartbeat, now_ns: u64) {
        // A viewer comes and goes as it likes: nothing it does reaches the machine.
        let source = heartbeat.header.source.as_str();
        if self.config.viewers.iter().any(|v| v == source) {
            return;
        }
        if heartbeat.state == ProcessState::Stopping
            && self.status.state != SupervisorState::Starting
        {
            let who = heartbeat.header.source.as_str().to_owned();
            self.trip(HaltReason::Requested, format!("{who} stopping"), now_ns);
        }
        // A process first heard from well after the set was enabled is not of the set
        // (a second process with the set's prefix): the machine stops.
        let source = heartbeat.header.source;
        if !self.members.contains(&source) {
            let late = self
                .enabled_at_ns
                .is_some_and(|t| now_ns.saturating_sub(t) > self.config.heartbeat_deadline_ns);
            if late {
                let detail = format!("{} joined", source.as_str());
                self.trip(HaltReason::UnknownProcess, detail, now_ns);
            }
            self.members.push(source);
        }
        if let Some(w) = self
            .watched
            .iter_mut()
            .find(|w| w.name == heartbeat.header.source)
        {
            w.last_ns = Some(now_ns);
            w.state = heartbeat.state;
        }
    }

    /// The process's loop woke at `now_ns` (called first on every wake-up, before the
    /// samples are fed). A loop that did not run for longer than the state deadline was
    /// itself stopped or starved: every age it measures now is its own lateness, so the
    /// halt says so (`SupervisorOverrun`) rather than blaming the state or heartbeats it
    /// could not read in time. Not while starting (loading is not an overrun).
    pub fn on_wake(&mut self, now_ns: u64) {
        if let Some(last) = self.last_wake_ns {
            let gap_ns = now_ns.saturating_sub(last);
            let running = self.status.state != SupervisorState::Starting;
            // (In lockstep the machine waits for a late loop: nothing below the
            // heartbeat deadline is an overrun there.)
            let overrun_ns = self.config.overrun_ns.max(self.state_deadline_ns());
            if gap_ns > overrun_ns && running {
                let detail = format!("loop stalled {:.1} ms", gap_ns as f64 * 1e-6);
                self.trip(HaltReason::SupervisorOverrun, detail, now_ns);
            } else if gap_ns > self.state_deadline_ns() {
                // Away past the state deadline but not past the overrun: the state's age
                // is the supervisor's own, and is counted from its return.
                self.overruns = self.overruns.saturating_add(1);
                if let Some(t) = self.last_state_ns.as_mut() {
                    *t = (*t).max(now_ns);
                }
            }
        }
        self.last_wake_ns = Some(self.last_wake_ns.map_or(now_ns, |t| t.max(now_ns)));
    }

    /// A critical process found dead (its node listed as dead, or its pid gone).
    pub fn on_process_dead(&mut self, name: &str, now_ns: u64) {
        let name = Name::new(name);
        if let Some(w) = self.watched.iter_mut().find(|w| w.name == name) {
            w.dead = true;
            self.trip(HaltReason::ProcessDead, name.as_str().to_owned(), now_ns);
        }
    }

    /// A machine-state sample, received at `now_ns`.
    pub fn on_state(&mut self, state: &MachineState, now_ns: u64) {
        self.last_state_ns = Some(now_ns);
        self.last_rates_rad_s = Some(state.joint_rate_rad_s);
        self.machine_ns = self.machine_ns.max(state.header.stamp_ns);
        let invalid_ns = match self.clock {
            MachineClock::Realtime => now_ns,
            MachineClock::Lockstep => state.header.stamp_ns,
        };
        match self.invalid_reason(state) {
            Some(why) => {
                let since = *self.invalid_since_ns.get_or_insert(invalid_ns);
                self.invalid_why = why;
                if invalid_ns.saturating_sub(since) >= self.config.invalid_tolerance_ns {
                    self.trip(HaltReason::InvalidData, why.to_owned(), now_ns);
                }
            }
            None => self.invalid_since_ns = None,
        }
        let (lo, hi) = (self.joints.min_rad, self.joints.max_rad);
        let margin = self.config.joint_limit_margin_rad;
        for (j, name) in ["boom", "arm", "bucket"].into_iter().enumerate() {
            let a = state.joint_angle_rad[j];
            if a.is_finite() && (a < lo[j] - margin || a > hi[j] + margin) {
                self.trip(HaltReason::JointLimit, format!("{name} {a:.3} rad"), now_ns);
            }
        }
    }

    /// A force estimate, received at `now_ns`: judged at once.
    pub fn on_estimate(&mut self, estimate: &ForceEstimate, now_ns: u64) {
        self.estimate_ns = self.estimate_ns.max(estimate.header.stamp_ns);
        let before = self.force.status().would_halt_count;
        self.force.check(estimate);
        let f = self.force.status();
        self.status.max_force_n = f.max_force_n;
        if f.would_halt_count > before {
            let detail = format!(
                "{:.1} kN > {:.0} kN",
                estimate.force_norm_n / 1e3,
                self.force.limit_n() / 1e3
            );
            self.trip(HaltReason::ForceOverload, detail, now_ns);
        }
    }

    /// An operator or tool asks for a stop.
    pub fn request_stop(&mut self, detail: &str, now_ns: u64) {
        self.trip(HaltReason::Requested, detail.to_owned(), now_ns);
    }

    /// Clears a latched halt (`exc reset`) if the machine holds still (every measured
    /// joint rate below [`HOLD_RATE_RAD_S`] in the newest state); otherwise says why not
    /// and keeps the halt. Counts and the force maximum are kept. The supervisor goes
    /// back to `Starting` and re-enables once everything is fresh again.
    pub fn reset(&mut self, now_ns: u64) -> Result<(), String> {
        let Some(rates) = self.last_rates_rad_s else {
            return Err("no machine state yet: the machine is not known to hold".into());
        };
        if let Some(rate) = rates
            .iter()
            .find(|r| r.is_nan() || r.abs() >= HOLD_RATE_RAD_S)
        {
            return Err(format!(
                "the machine is still moving (a joint at {rate:.3} rad/s; it must hold, \
                 below {HOLD_RATE_RAD_S} rad/s)"
            ));
        }
        self.clear_halt();
        self.reset_at_ns = Some(now_ns);
        Ok(())
    }

    fn clear_halt(&mut self) {
        let s = &mut self.status;
        s.halt_reason = HaltReason::None;
        s.halt_detail = Name::EMPTY;
        s.halted_at_ns = 0;
        s.state = SupervisorState::Starting;
        self.force.reset();
        self.invalid_since_ns = None;
        for w in &mut self.watched {
            w.dead = false;
        }
    }

    /// Checks the deadlines at `now_ns` and issues this tick's status and lease.
    pub fn tick(&mut self, now_ns: u64) -> SupervisorOutput {
        let running = self.status.state != SupervisorState::Starting;
        // Deadlines only bind once everything has shown up (a process still starting is
        // not silent), but a process that was seen and then stopped is.
        let silent: Option<String> = self.watched.iter().find_map(|w| match w.last_ns {
            Some(last) if now_ns.saturating_sub(last) > self.config.heartbeat_deadline_ns => {
                Some(w.name.as_str().to_owned())
            }
            None if running => Some(w.name.as_str().to_owned()),
            _ => None,
        });
        if let Some(name) = silent {
            self.trip(HaltReason::ProcessSilent, name, now_ns);
        }
        if let Some(last) = self.last_state_ns
            && now_ns.saturating_sub(last) > self.state_deadline_ns()
        {
            let age_ms = now_ns.saturating_sub(last) as f64 * 1e-6;
            self.trip(
                HaltReason::StaleState,
                format!("{age_ms:.1} ms old"),
                now_ns,
            );
        }
        if self.status.state == SupervisorState::Starting
            && self.status.halt_reason == HaltReason::None
            && self.ready(now_ns)
        {
            self.status.state = SupervisorState::Enabled;
            self.enabled_at_ns.get_or_insert(now_ns);
        }
        let enabled = match self.mode {
            SupervisorMode::Enforce => self.status.state == SupervisorState::Enabled,
            SupervisorMode::Monitor => {
                self.status.state != SupervisorState::Starting || self.ready(now_ns)
            }
        };
        self.lease_seq += 1;
        self.status.header.seq = self.lease_seq;
        self.status.header.stamp_ns = now_ns;
        // In lockstep a lease is stamped with the newest step whose state and force
        // estimate have both been judged: the driver follows a step only under a lease
        // stamped at or after it, so each step's own verdict decides it.
        let lease_ns = match self.clock {
            MachineClock::Realtime => now_ns,
            MachineClock::Lockstep => self.machine_ns.min(self.estimate_ns),
        };
        SupervisorOutput {
            status: self.status,
            lease: EnableLease {
                header: Header {
                    seq: self.lease_seq,
                    stamp_ns: lease_ns,
                    source: Name::new("supervisor"),
                },
                valid_until_ns: if enabled {
                    lease_ns + self.config.lease_ns
                } else {
                    0
                },
                enabled,
            },
        }
    }

    /// Every critical process running and heard from in time, a fresh valid state.
    fn ready(&self, now_ns: u64) -> bool {
        let processes = self.watched.iter().all(|w| {
            !w.dead
                && w.state == ProcessState::Running
                && w.last_ns
                    .is_some_and(|t| now_ns.saturating_sub(t) <= self.config.heartbeat_deadline_ns)
        });
        let state = self
            .last_state_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= self.state_deadline_ns())
            && self.invalid_since_ns.is_none();
        let settled = self
            .reset_at_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= RESET_SETTLE_NS);
        processes && state && settled
    }

    fn invalid_reason(&self, state: &MachineState) -> Option<&'static str> {
        if !state.valid.joints {
            return Some("joint sensors invalid");
        }
        if !state.valid.pressures {
            return Some("pressure sensors invalid");
        }
        let values = state
            .joint_angle_rad
            .iter()
            .chain(&state.joint_rate_rad_s)
            .chain(&state.head_pressure_pa)
            .chain(&state.rod_pressure_pa);
        if values.into_iter().any(|v| !v.is_finite()) {
            return Some("state not finite");
        }
        None
    }

    /// Latches the first halt; every trip is counted.
    fn trip(&mut self, reason: HaltReason, detail: String, now_ns: u64) {
        let s = &mut self.status;
        if s.halt_reason == HaltReason::None {
            s.halt_reason = reason;
            s.halt_detail = Name::new(&detail);
            s.halted_at_ns = now_ns;
            s.would_halt_count += 1;
            if self.mode == SupervisorMode::Enforce {
                s.state = SupervisorState::Halted;
            }
        } else if self.mode == SupervisorMode::Monitor && reason != s.halt_reason {
            s.would_halt_count += 1;
        }
    }

    /// Whether enforce mode has halted.
    pub fn verdict(&self) -> Verdict {
        if self.status.state == SupervisorState::Halted {
            Verdict::Halt
        } else {
            Verdict::Ok
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exc_messages::Validity;

    const MS: u64 = 1_000_000;

    fn config(mode: &str) -> SupervisorConfig {
        SupervisorConfig {
            mode: mode.into(),
            force_limit_n: 300e3,
            state_deadline_ns: 20 * MS,
            heartbeat_deadline_ns: 200 * MS,
            overrun_ns: 100 * MS,
            lease_ns: 10 * MS,
            invalid_tolerance_ns: 5 * MS,
            joint_limit_margin_rad: 0.05,
            critical: vec!["controller".into(), "sensor-driver".into()],
            viewers: vec!["foxglove".into()],
        }
    }

    #[test]
    fn a_viewer_joins_late_and_leaves_without_stopping_the_machine() {
        let mut s = running("enforce");
        let late = 10_000 * MS;
        s.on_heartbeat(&heartbeat("foxglove", ProcessState::Running), late);
        s.on_heartbeat(&heartbeat("foxglove", ProcessState::Stopping), late + MS);
        assert_eq!(
            s.status().state,
            SupervisorState::Enabled,
            "{:?}",
            s.status()
        );
        // Anyone else joining late still halts.
        s.on_heartbeat(&heartbeat("intruder", ProcessState::Running), late + 2 * MS);
        assert_eq!(s.status().halt_reason, HaltReason::UnknownProcess);
    }

    fn joints() -> MachineRange {
        MachineRange {
            min_rad: [-0.75, -2.7, -2.2],
            max_rad: [1.05, -0.55, 0.5],
            max_force_n: 1.4e6,
        }
    }

    fn heartbeat(name: &str, state: ProcessState) -> Heartbeat {
        Heartbeat {
            header: Header {
                source: Name::new(name),
                ..Default::default()
            },
            state,
            ..Default::default()
        }
    }

    fn state() -> MachineState {
        MachineState {
            joint_angle_rad: [0.3, -1.4, -0.5],
            valid: Validity::ALL,
            ..Default::default()
        }
    }

    /// A supervisor that has seen everything and is enabled at t = 1 ms.
    fn running(mode: &str) -> Supervisor {
        let mut s = Supervisor::new(config(mode), joints()).unwrap();
        assert!(!s.tick(0).lease.enabled, "no lease before the set is up");
        s.on_heartbeat(&heartbeat("controller", ProcessState::Running), 0);
        assert!(!s.tick(0).lease.enabled, "one critical process missing");
        s.on_heartbeat(&heartbeat("sensor-driver", ProcessState::Running), 0);
        s.on_state(&state(), MS);
        let out = s.tick(MS);
        assert_eq!(out.status.state, SupervisorState::Enabled);
        assert!(out.lease.enabled && out.lease.valid_until_ns == 11 * MS);
        s
    }

    #[test]
    fn in_lockstep_the_lease_runs_on_machine_time_and_a_late_loop_is_not_stale() {
        let mut s = Supervisor::new(config("enforce"), joints())
            .unwrap()
            .with_clock(MachineClock::Lockstep);
        s.on_heartbeat(&heartbeat("controller", ProcessState::Running), 0);
        s.on_heartbeat(&heartbeat("sensor-driver", ProcessState::Running), 0);
        let at = |stamp_ns| MachineState {
            header: Header {
                stamp_ns,
                ..Default::default()
            },
            ..state()
        };
        // Machine time 5 s, wall time 1 ms: the lease covers machine steps, from the newest
        // step whose state and estimate are both in.
        s.on_state(&at(5_000 * MS), MS);
        assert_eq!(s.tick(MS).lease.header.stamp_ns, 0, "no estimate yet");
        let estimate = ForceEstimate {
            header: Header {
                stamp_ns: 5_000 * MS,
                ..Default::default()
            },
            valid: true,
            force_norm_n: 50e3,
            ..Default::default()
        };
        s.on_estimate(&estimate, MS);
        let out = s.tick(MS);
        assert!(out.lease.enabled);
        assert_eq!(out.lease.header.stamp_ns, 5_000 * MS);
        assert_eq!(out.lease.valid_until_ns, 5_010 * MS);
        // The loop stalls 100 ms of wall time (the machine waits): not stale ...
        s.on_heartbeat(&heartbeat("controller", ProcessState::Running), 100 * MS);
        s.on_heartbeat(&heartbeat("sensor-driver", ProcessState::Running), 100 * MS);
        assert!(s.tick(101 * MS).lease.enabled, "a late loop is not a halt");
        // ... and invalid data is tolerated for 5 ms of machine time, however long the
        // wall-clock gap between the samples.
        let mut bad = at(5_001 * MS);
        bad.head_pressure_pa[0] = f64::NAN;
        s.on_state(&bad, 102 * MS);
        bad.header.stamp_ns = 5_005 * MS;
        s.on_state(&bad, 180 * MS);
        assert!(s.tick(180 * MS).lease.enabled, "4 ms of machine time");
        bad.header.stamp_ns = 5_006 * MS;
        s.on_state(&bad, 181 * MS);
        assert_eq!(s.tick(181 * MS).status.halt_reason, HaltReason::InvalidData);
        // A stream stopped past the heartbeat deadline (200 ms here) is stale.
        let mut s = running("enforce").with_clock(MachineClock::Lockstep);
        s.on_heartbeat(&heartbeat("controller", ProcessState::Running), 150 * MS);
        s.on_heartbeat(&heartbeat("sensor-driver", ProcessState::Running), 150 * MS);
        assert!(s.tick(150 * MS).lease.enabled);
        assert_eq!(s.tick(202 * MS).status.halt_reason, HaltReason::StaleState);
    }

    #[test]
    fn a_reset_clears_a_halt_only_while_the_machine_holds() {
        // Issue 13: `exc reset` re-enabled a machine mid-dig within 0.5 ms.
        let mut s = running("enforce");
        s.request_stop("test", 2 * MS);
        assert_eq!(s.tick(2 * MS).status.state, SupervisorState::Halted);
        let mut moving = state();
        moving.joint_rate_rad_s = [0.0, -0.3, 0.0];
        s.on_state(&moving, 3 * MS);
        let why = s.reset(3 * MS).unwrap_err();
        assert!(
            why.contains("still moving") && why.contains("-0.300"),
            "{why}"
        );
        assert_eq!(s.tick(3 * MS).status.state, SupervisorState::Halted, "kept");
        s.on_state(&state(), 4 * MS);
        s.reset(4 * MS).unwrap();
        assert!(
            !s.tick(4 * MS).lease.enabled,
            "settling: the controller hears first"
        );
        s.on_heartbeat(&heartbeat("controller", ProcessState::Running), 54 * MS);
        s.on_heartbeat(&heartbeat("sensor-driver", ProcessState::Running), 54 * MS);
        s.on_state(&state(), 54 * MS);
        assert!(s.tick(54 * MS).lease.enabled);
    }

    #[test]
    fn a_process_that_joins_the_running_set_halts_it() {
        // Issue 13: a second process with the set's prefix joined a running set unseen.
        let mut s = running("enforce");
        // Within a heartbeat deadline of the start a late member is one (it was starting).
        s.on_heartbeat(&heartbeat("sim", ProcessState::Running), 100 * MS);
        s.on_state(&state(), 150 * MS);
        assert!(s.tick(150 * MS).lease.enabled);
        s.on_heartbeat(&heartbeat("sim", ProcessState::Running), 300 * MS);
        s.on_heartbeat(&heartbeat("controller", ProcessState::Running), 300 * MS);
        s.on_heartbeat(&heartbeat("sensor-driver", ProcessState::Running), 300 * MS);
        s.on_state(&state(), 300 * MS);
        assert!(s.tick(300 * MS).lease.enabled);
        s.on_heartbeat(
            &heartbeat("demo-publisher", ProcessState::Running),
            400 * MS,
        );
        let out = s.tick(400 * MS);
        assert_eq!(out.status.halt_reason, HaltReason::UnknownProcess);
        assert_eq!(out.status.halt_detail.as_str(), "demo-publisher joined");
        assert!(!out.lease.enabled);
    }

    #[test]
    fn a_supervisor_that_did_not_run_halts_on_its_own_overrun() {
        // Issue 13: a supervisor stopped for 200 ms halted with "stale_state (200.8 ms
        // old)", blaming the machine for its own absence.
        let mut s = running("enforce");
        s.on_wake(MS);
        s.on_wake(2 * MS);
        assert!(s.tick(2 * MS).lease.enabled);
        s.on_wake(202 * MS);
        let out = s.tick(202 * MS);
        assert_eq!(out.status.halt_reason, HaltReason::SupervisorOverrun);
        assert!(out.status.halt_detail.as_str().contains("200.0 ms"));
        assert!(!out.lease.enabled);
        // Past the state deadline (20 ms) but within the overrun (100 ms): counted, and
        // the state's age is not blamed for the supervisor's absence.
        let mut s = running("enforce");
        s.on_wake(MS);
        s.on_state(&state(), MS);
        s.on_wake(60 * MS);
        let out = s.tick(60 * MS);
        assert!(out.lease.enabled, "{:?}", out.status.halt_reason);
        assert_eq!(s.late_wakes(), 1);
    }

    #[test]
    fn each_fault_halts_with_its_reason_and_latches() {
        type Fault = fn(&mut Supervisor);
        let cases: [(Fault, HaltReason, &str); 7] = [
            (
                |s| {
                    let e = ForceEstimate {
                        valid: true,
                        force_norm_n: 310e3,
                        ..Default::default()
                    };
                    s.on_estimate(&e, 2 * MS);
                },
                HaltReason::ForceOverload,
                "310.0 kN",
            ),
            (
                |s| s.on_process_dead("controller", 2 * MS),
                HaltReason::ProcessDead,
                "controller",
            ),
            (
                |s| {
                    s.on_heartbeat(&heartbeat("controller", ProcessState::Running), 150 * MS);
                    s.on_state(&state(), 199 * MS);
                    s.tick(201 * MS);
                },
                HaltReason::ProcessSilent,
                "sensor-driver",
            ),
            (
                |s| {
                    let _ = s.tick(22 * MS);
                },
                HaltReason::StaleState,
                "ms old",
            ),
            (
                |s| {
                    let mut bad = state();
                    bad.head_pressure_pa[0] = f64::NAN;
                    s.on_state(&bad, 2 * MS);
                    s.on_state(&bad, 7 * MS);
                },
                HaltReason::InvalidData,
                "not finite",
            ),
            (
                |s| {
                    let mut far = state();
                    far.joint_angle_rad[2] = 0.6;
                    s.on_state(&far, 2 * MS);
                },
                HaltReason::JointLimit,
                "bucket",
            ),
            (
                |s| s.request_stop("exc stop", 2 * MS),
                HaltReason::Requested,
                "exc stop",
            ),
        ];
        for (fault, reason, detail) in cases {
            let mut s = running("enforce");
            fault(&mut s);
            let out = s.tick(s.status().halted_at_ns.max(2 * MS));
            assert_eq!(out.status.halt_reason, reason);
            assert_eq!(out.status.state, SupervisorState::Halted, "{reason:?}");
            assert!(
                out.status.halt_detail.as_str().contains(detail),
                "{reason:?}: {}",
                out.status.halt_detail.as_str()
            );
            assert!(
                !out.lease.enabled && out.lease.valid_until_ns == 0,
                "{reason:?}"
            );
            // Latched: everything fresh again does not re-enable, reset does.
            s.on_heartbeat(&heartbeat("controller", ProcessState::Running), 300 * MS);
            s.on_heartbeat(&heartbeat("sensor-driver", ProcessState::Running), 300 * MS);
            s.on_state(&state(), 300 * MS);
            assert!(!s.tick(300 * MS).lease.enabled, "{reason:?} latched");
            s.reset(300 * MS).unwrap();
            s.on_heartbeat(&heartbeat("controller", ProcessState::Running), 350 * MS);
            s.on_heartbeat(&heartbeat("sensor-driver", ProcessState::Running), 350 * MS);
            s.on_state(&state(), 350 * MS);
            assert!(s.tick(350 * MS).lease.enabled, "{reason:?} reset");
        }
    }

    #[test]
    fn a_process_stopping_stops_the_machine_and_says_who() {
        let mut s = running("enforce");
        s.on_heartbeat(&heartbeat("sim", ProcessState::Stopping), 2 * MS);
        let out = s.tick(30 * MS);
        assert_eq!(out.status.halt_reason, HaltReason::Requested);
        assert_eq!(out.status.halt_detail.as_str(), "sim stopping");
        assert!(!out.lease.enabled);
    }

    #[test]
    fn short_invalid_spells_are_tolerated() {
        let mut s = running("enforce");
        let mut bad = state();
        bad.valid.joints = false;
        s.on_state(&bad, 2 * MS);
        s.on_state(&bad, 5 * MS);
        s.on_state(&state(), 6 * MS);
        s.on_state(&bad, 7 * MS);
        assert_eq!(s.tick(7 * MS).status.state, SupervisorState::Enabled);
    }

    #[test]
    fn monitor_records_and_keeps_the_lease() {
        let mut s = running("monitor");
        let e = ForceEstimate {
            valid: true,
            force_norm_n: 400e3,
            ..Default::default()
        };
        s.on_estimate(&e, 3 * MS);
        let out = s.tick(3 * MS);
        assert_eq!(out.status.halt_reason, HaltReason::ForceOverload);
        assert_eq!(out.status.halted_at_ns, 3 * MS);
        assert_eq!(out.status.state, SupervisorState::Enabled);
        assert!(out.lease.enabled);
        assert_eq!(out.status.max_force_n, 400e3);
    }

    #[test]
    fn bad_settings_are_refused_naming_the_key() {
        let mut c = config("enforce");
        c.lease_ns = 50 * MS;
        let e = Supervisor::new(c, joints()).unwrap_err().to_string();
        assert!(e.contains("lease_ns"), "{e}");
        let e = Supervisor::new(config("sometimes"), joints())
            .unwrap_err()
            .to_string();
        assert!(e.contains("sometimes"), "{e}");
    }

    #[test]
    fn dangerous_settings_are_refused_with_the_reason() {
        // Issue 13: each of these started a supervisor that could never halt on it.
        type Edit = fn(&mut SupervisorConfig);
        let cases: [(Edit, &str, &str); 11] = [
            (
                |c| c.state_deadline_ns = u64::MAX,
                "state_deadline_ns",
                "must be in 1..=500 ms",
            ),
            (
                |c| c.state_deadline_ns = 500_000,
                "state_deadline_ns",
                "one sample period",
            ),
            (
                |c| c.heartbeat_deadline_ns = u64::MAX,
                "heartbeat_deadline_ns",
                "at most",
            ),
            (
                |c| c.heartbeat_deadline_ns = 50 * MS,
                "heartbeat_deadline_ns",
                "heartbeat period",
            ),
            (
                |c| c.invalid_tolerance_ns = u64::MAX,
                "invalid_tolerance_ns",
                "state deadline",
            ),
            (
                |c| c.overrun_ns = 5 * MS,
                "overrun_ns",
                "between the state deadline",
            ),
            (
                |c| c.force_limit_n = 1e300,
                "force_limit_n",
                "1400000 N at relief",
            ),
            (|c| c.force_limit_n = f64::NAN, "force_limit_n", "finite"),
            (|c| c.critical.clear(), "critical", "is empty"),
            (
                |c| c.critical.push("controller".into()),
                "critical",
                "named twice",
            ),
            (
                |c| c.critical.push("x".repeat(40)),
                "critical",
                "not a process name",
            ),
        ];
        for (edit, key, why) in cases {
            let mut c = config("enforce");
            edit(&mut c);
            let e = Supervisor::new(c, joints()).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains(why), "{key}: {e}");
        }
        // The shipped values pass (a deadline at its bounds too).
        let mut c = config("enforce");
        c.state_deadline_ns = 500 * MS;
        c.heartbeat_deadline_ns = 500 * MS;
        c.overrun_ns = 500 * MS;
        c.invalid_tolerance_ns = 500 * MS;
        c.force_limit_n = 1.4e6;
        Supervisor::new(c, joints()).unwrap();
    }
}
