//! The sensor driver's logic as one component (DESIGN §1, §10): sensor frames in, checked
//! machine states out; leases and joint commands in, actuator frames out. The process
//! only moves messages between the bus (or the hardware) and this gate.
//!
//! The gate decides *when* an actuator frame goes out and with which stamp; the
//! [`ActuatorWriter`] decides *what* it says (follow or stop, and why):
//!
//! | event | frame |
//! |---|---|
//! | a joint command | one frame answering it, stamped with the state it answers |
//! | a lease that turns enabled → disabled (a halt) | a stop frame at once |
//! | realtime: no command for longer than a command stays fresh (a dead or frozen controller) | a stop frame every tick |
//! | lockstep: a command whose step no lease covers yet | none yet: it waits for the lease that does, up to `lease_wait_ns` of wall time once the supervisor ever enabled, then a stop frame ([`LeaseLate`](StopReason::LeaseLate)) |
//! | lockstep: a command no lease covers after a wait timed out, until a lease comes again | a stop frame at once (the supervisor is known to be late) |
//!
//! Lease and command ages run on the run's clock (`now_ns`): CLOCK_MONOTONIC in
//! realtime, machine time (the newest state's stamp) in lockstep. Only the lease wait
//! runs on wall time (`wall_ns`): it is about a supervisor process that is late. In
//! lockstep there is no silence stop — machine time does not pass without an answer —
//! and a step the simulator offers again is answered with the state already published
//! for it ([`exc_lockstep::StepAnswers`]); a step from the past is dropped and counted.

use std::path::Path;

use exc_lockstep::{Offered, StepAnswers, StepCounts};
use exc_messages::{CanFrame, CanFrameBatch, EnableLease, JointCommand, MachineState};
use serde::Deserialize;

use crate::{
    ActuatorConfig, ActuatorStats, ActuatorWriter, Dbc, Decision, StateDecoder, StateDecoderConfig,
    StopReason,
};

/// How long, in lockstep, a command waits for a lease covering its step before the step
/// is answered with a stop frame: the supervisor's heartbeat deadline (config/
/// supervisor.toml); a supervisor this late is gone or stuck.
pub const LEASE_WAIT_NS: u64 = 350_000_000;

/// `sensor-driver.toml`: the DBC, the decoder's and the writer's settings.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverConfig {
    /// The DBC file, relative to the configuration directory (default `excavator.dbc`).
    pub dbc: Option<String>,
    /// How sensor frames become a state.
    #[serde(default)]
    pub decoder: StateDecoderConfig,
    /// When actuator frames follow.
    #[serde(default)]
    pub actuator: ActuatorConfig,
}

/// Why the sensor driver cannot be built from its configuration.
#[derive(Debug, thiserror::Error)]
pub enum DriverConfigError {
    /// The file exists but cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// The file does not parse or has unknown keys.
    #[error("{path}: {detail}")]
    Parse {
        /// The file.
        path: String,
        /// The TOML error.
        detail: String,
    },
    /// The DBC is unusable.
    #[error(transparent)]
    Dbc(#[from] crate::DbcError),
    /// A section of the file is out of range for the DBC.
    #[error("{path}: [{section}]: {detail}")]
    Section {
        /// The file.
        path: String,
        /// `decoder` or `actuator`.
        section: &'static str,
        /// What is wrong.
        detail: String,
    },
}

impl DriverConfig {
    /// `dir/sensor-driver.toml` (all defaults when it does not exist) and the DBC it
    /// names, built into a decoder and an actuator writer.
    pub fn load(dir: &Path) -> Result<(StateDecoder, ActuatorWriter), DriverConfigError> {
        let path = dir.join("sensor-driver.toml");
        let shown = path.display().to_string();
        let file: DriverConfig = match std::fs::read_to_string(&path) {
            Ok(text) => toml::from_str(&text).map_err(|e| DriverConfigError::Parse {
                path: shown.clone(),
                detail: e.to_string().trim_end().to_owned(),
            })?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => DriverConfig::default(),
            Err(source) => {
                return Err(DriverConfigError::Read {
                    path: shown,
                    source,
                });
            }
        };
        let dbc = Dbc::load(dir.join(file.dbc.as_deref().unwrap_or("excavator.dbc")))?;
        let section = |section, detail: String| DriverConfigError::Section {
            path: shown.clone(),
            section,
            detail,
        };
        let decoder =
            StateDecoder::new(&dbc, file.decoder).map_err(|e| section("decoder", e.to_string()))?;
        let writer = ActuatorWriter::new(&dbc, file.actuator)
            .map_err(|e| section("actuator", e.to_string()))?;
        Ok((decoder, writer))
    }
}

/// One actuator frame to put on the bus, stamped with the step it belongs to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Send {
    /// The frame.
    pub frame: CanFrame,
    /// The stamp of the state it answers (lockstep: the simulator steps on it).
    pub stamp_ns: u64,
    /// Follow or stop, and why.
    pub decision: Decision,
}

impl Send {
    /// The frame as the simulator's CAN channel carries it.
    pub fn batch(&self) -> CanFrameBatch {
        CanFrameBatch::of("sensor-driver", self.stamp_ns, &[self.frame]).0
    }
}

/// Counters of the gate, beside the writer's per-decision counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GateStats {
    /// States decoded.
    pub states: u64,
    /// Stop frames sent because a lease turned enabled → disabled.
    pub halts: u64,
    /// Stop frames sent because no command came for longer than one stays fresh.
    pub silence_stops: u64,
    /// Lockstep commands that waited for their lease.
    pub lease_waits: u64,
    /// Of those, waits that ended after [`LEASE_WAIT_NS`] with a stop frame.
    pub lease_wait_timeouts: u64,
    /// Lockstep: steps of frames offered once, again, or from the past.
    pub steps: StepCounts,
}

/// The sensor driver's decisions (see the [module](crate::gate) docs).
pub struct DriverGate {
    decoder: StateDecoder,
    writer: ActuatorWriter,
    lockstep: bool,
    lease_wait_ns: u64,
    steps: StepAnswers<MachineState>,
    last_state_ns: u64,
    last_command_ns: u64,
    /// Lockstep: the step whose command waits for a lease, since when (wall time).
    waiting: Option<(u64, u64)>,
    /// The latest lease enables; one ever did (before that, a disabled lease is the
    /// supervisor starting up, not a halt: in lockstep the machine waits for it).
    lease_enabled: bool,
    ever_enabled: bool,
    /// The latest lease's stamp: in lockstep, the newest step the supervisor has judged.
    lease_stamp_ns: u64,
    /// Lockstep: a lease wait timed out and no lease has come since (so the supervisor
    /// once enabled).
    supervisor_late: bool,
    stats: GateStats,
}

impl DriverGate {
    /// A gate around `decoder` and `writer`; `lockstep` for the lockstep clock. `now_ns`
    /// starts the silence timer.
    pub fn new(decoder: StateDecoder, writer: ActuatorWriter, lockstep: bool, now_ns: u64) -> Self {
        Self {
            decoder,
            writer,
            lockstep,
            lease_wait_ns: LEASE_WAIT_NS,
            steps: StepAnswers::new(),
            last_state_ns: 0,
            last_command_ns: now_ns,
            waiting: None,
            lease_enabled: false,
            ever_enabled: false,
            lease_stamp_ns: 0,
            supervisor_late: false,
            stats: GateStats::default(),
        }
    }

    /// [`DriverConfig::load`] of `dir`, built into a gate ([`DriverGate::new`]).
    pub fn from_config(dir: &Path, lockstep: bool, now_ns: u64) -> Result<Self, DriverConfigError> {
        let (decoder, writer) = DriverConfig::load(dir)?;
        Ok(Self::new(decoder, writer, lockstep, now_ns))
    }

    /// One step of sensor frames stamped `stamp_ns`: the state to publish, or `None` for
    /// a lockstep step from the past (dropped, counted).
    pub fn on_frames(&mut self, batch: &CanFrameBatch, stamp_ns: u64) -> Option<MachineState> {
        if self.lockstep {
            match self.steps.offer(stamp_ns) {
                Offered::Again(state) => return Some(state),
                Offered::Past => return None,
                Offered::New => {}
            }
        }
        let state = self.decoder.decode(batch, stamp_ns, self.stats.states);
        self.stats.states += 1;
        if state.valid.joints {
            self.writer.set_measured(state.joint_angle_rad);
        }
        self.writer.set_state_stamp(stamp_ns);
        self.last_state_ns = stamp_ns;
        // Only lockstep offers a step again (realtime decodes every batch).
        if self.lockstep {
            self.steps.answered(stamp_ns, state);
        }
        Some(state)
    }

    /// A lease from the supervisor, received at `now_ns` (run's clock): a halt gets a stop frame at once; a lockstep command waiting for this lease is
    /// answered.
    pub fn on_lease(&mut self, lease: &EnableLease, now_ns: u64) -> Option<Send> {
        let halted = self.lease_enabled && !lease.enabled;
        self.lease_enabled = lease.enabled;
        self.lease_stamp_ns = lease.header.stamp_ns;
        self.ever_enabled |= lease.enabled;
        self.supervisor_late = false;
        self.writer.set_lease(lease, now_ns);
        if halted {
            self.waiting = None;
            self.stats.halts += 1;
            return Some(self.send(now_ns, self.unanswered_stamp(now_ns)));
        }
        let (stamp_ns, _) = self.waiting?;
        if self.lacks_lease(stamp_ns, now_ns) {
            return None;
        }
        self.waiting = None;
        Some(self.send(now_ns, stamp_ns))
    }

    /// A joint command received at `now_ns` (run's clock) and `wall_ns`: its frame, or
    /// `None` while it waits for its lease (lockstep).
    pub fn on_command(
        &mut self,
        command: &JointCommand,
        now_ns: u64,
        wall_ns: u64,
    ) -> Option<Send> {
        self.writer.set_command(command, now_ns);
        self.last_command_ns = now_ns;
        let stamp_ns = command.header.stamp_ns;
        if self.lockstep && self.lacks_lease(stamp_ns, now_ns) {
            if self.supervisor_late {
                self.waiting = None;
                return Some(self.stop(stamp_ns));
            }
            // A step answered again (offered again) keeps its first wait.
            let since = match self.waiting {
                Some((s, since)) if s == stamp_ns => since,
                _ => {
                    self.stats.lease_waits += 1;
                    wall_ns
                }
            };
            self.waiting = Some((stamp_ns, since));
            return None;
        }
        self.waiting = None;
        Some(self.send(now_ns, stamp_ns))
    }

    /// The driver's 1 ms tick at `now_ns` / `wall_ns`: a stop frame for a silent
    /// controller (realtime), or for a lockstep step whose lease is late.
    pub fn on_tick(&mut self, now_ns: u64, wall_ns: u64) -> Option<Send> {
        if !self.lockstep {
            if now_ns.saturating_sub(self.last_command_ns) > self.writer.config().command_max_age_ns
            {
                self.stats.silence_stops += 1;
                return Some(self.send(now_ns, now_ns));
            }
            return None;
        }
        // A supervisor that never enabled is starting (or halted at start): the machine
        // waits for it, without a time limit.
        let (stamp_ns, since) = self.waiting?;
        if !self.ever_enabled || wall_ns.saturating_sub(since) <= self.lease_wait_ns {
            return None;
        }
        self.waiting = None;
        self.stats.lease_wait_timeouts += 1;
        // The step was never judged: stopped, whatever the last lease still allows in
        // machine time (it covers steps the supervisor has not seen).
        self.supervisor_late = true;
        Some(self.stop(stamp_ns))
    }

    /// Lockstep: the step `stamp_ns` may not be answered yet — no usable lease (and the
    /// supervisor has not halted: a halt is answered), or an enabling lease that has not
    /// judged this step.
    fn lacks_lease(&self, stamp_ns: u64, now_ns: u64) -> bool {
        let missing = match self.writer.decide(now_ns) {
            Decision::Stop(StopReason::NoLease | StopReason::LeaseExpired) => true,
            Decision::Stop(StopReason::LeaseDisabled) => !self.ever_enabled,
            _ => false,
        };
        missing || (self.lease_enabled && self.lease_stamp_ns < stamp_ns)
    }

    /// A frame that answers no command (a halt, silence) is stamped now in realtime (the
    /// last state's stamp would put it out of order in the log), and with the step it
    /// belongs to in lockstep (the simulator steps on it).
    fn unanswered_stamp(&self, now_ns: u64) -> u64 {
        if self.lockstep {
            self.last_state_ns
        } else {
            now_ns
        }
    }

    fn stop(&mut self, stamp_ns: u64) -> Send {
        let (frame, decision) = self.writer.stop_frame(StopReason::LeaseLate);
        Send {
            frame,
            stamp_ns,
            decision,
        }
    }

    fn send(&mut self, now_ns: u64, stamp_ns: u64) -> Send {
        let (frame, decision) = self.writer.frame(now_ns);
        Send {
            frame,
            stamp_ns,
            decision,
        }
    }

    /// The gate's counters.
    pub fn stats(&self) -> GateStats {
        GateStats {
            steps: self.steps.counts(),
            ..self.stats
        }
    }

    /// The writer's counters (frames by decision).
    pub fn frames(&self) -> ActuatorStats {
        self.writer.stats()
    }

    /// One line for the log: states, frames by decision, halts, waits, CAN errors.
    pub fn summary(&self) -> String {
        let (stats, frames) = (self.stats(), self.frames());
        format!(
            "{} states ({} steps offered again, {} from the past), {} frames followed, {} \
             stopped ({} halts, {} silence), {} lease waits ({} timed out), CAN errors {:?}",
            stats.states,
            stats.steps.again,
            stats.steps.past,
            frames.followed,
            frames.stopped_total(),
            stats.halts,
            stats.silence_stops,
            stats.lease_waits,
            stats.lease_wait_timeouts,
            self.decoder.can_errors()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exc_messages::Header;

    const MS: u64 = 1_000_000;

    fn config_dir() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
    }

    fn gate(lockstep: bool) -> DriverGate {
        let (decoder, writer) = DriverConfig::load(&config_dir()).unwrap();
        DriverGate::new(decoder, writer, lockstep, 0)
    }

    fn lease(enabled: bool, stamp_ns: u64) -> EnableLease {
        EnableLease {
            header: Header {
                stamp_ns,
                ..Default::default()
            },
            enabled,
            valid_until_ns: stamp_ns + 50 * MS,
        }
    }

    fn command(stamp_ns: u64) -> JointCommand {
        JointCommand {
            header: Header {
                stamp_ns,
                ..Default::default()
            },
            joint_angle_ref_rad: [0.1, -1.0, 0.5],
            ..Default::default()
        }
    }

    #[test]
    fn realtime_commands_follow_only_under_a_fresh_lease() {
        let mut g = gate(false);
        let sent = g.on_command(&command(MS), MS, MS).unwrap();
        assert_eq!(sent.decision, Decision::Stop(StopReason::NoLease));
        assert_eq!(g.on_lease(&lease(true, 2 * MS), 2 * MS), None);
        let sent = g.on_command(&command(3 * MS), 3 * MS, 3 * MS).unwrap();
        assert_eq!((sent.decision, sent.stamp_ns), (Decision::Follow, 3 * MS));
        // The lease lapses: the next command is stopped, whatever it says.
        let sent = g.on_command(&command(60 * MS), 60 * MS, 60 * MS).unwrap();
        assert_eq!(sent.decision, Decision::Stop(StopReason::LeaseExpired));
        let mut held = command(61 * MS);
        held.hold = true;
        g.on_lease(&lease(true, 61 * MS), 61 * MS);
        let sent = g.on_command(&held, 61 * MS, 61 * MS).unwrap();
        assert_eq!(sent.decision, Decision::Stop(StopReason::Hold));
        let mut nan = command(62 * MS);
        nan.joint_angle_ref_rad[1] = f64::NAN;
        let sent = g.on_command(&nan, 62 * MS, 62 * MS).unwrap();
        assert_eq!(sent.decision, Decision::Stop(StopReason::NotFinite));
    }

    #[test]
    fn a_halt_is_answered_at_once_with_a_stop_frame() {
        let mut g = gate(false);
        g.on_lease(&lease(true, MS), MS);
        assert_eq!(
            g.on_command(&command(MS), MS, MS).unwrap().decision,
            Decision::Follow
        );
        let sent = g.on_lease(&lease(false, 2 * MS), 2 * MS).unwrap();
        assert_eq!(sent.decision, Decision::Stop(StopReason::LeaseDisabled));
        assert_eq!(sent.stamp_ns, 2 * MS, "realtime: stamped now");
        // A second disabled lease is no new halt.
        assert_eq!(g.on_lease(&lease(false, 3 * MS), 3 * MS), None);
        assert_eq!(g.stats().halts, 1);
    }

    #[test]
    fn a_silent_controller_gets_stop_frames_in_realtime_only() {
        let mut g = gate(false);
        g.on_lease(&lease(true, MS), MS);
        g.on_command(&command(MS), MS, MS);
        let max_age = g.writer.config().command_max_age_ns;
        assert_eq!(g.on_tick(MS + max_age, MS + max_age), None);
        let late = 2 * MS + max_age;
        let sent = g.on_tick(late, late).unwrap();
        assert_eq!(sent.decision, Decision::Stop(StopReason::StaleCommand));
        assert_eq!(g.stats().silence_stops, 1);
        // Lockstep: machine time waits for the answer, so silence is no reason.
        let mut l = gate(true);
        assert_eq!(l.on_tick(10 * max_age, 10 * max_age), None);
    }

    #[test]
    fn a_stale_command_is_stopped_even_when_it_arrives_late() {
        let mut g = gate(false);
        g.on_lease(&lease(true, 100 * MS), 100 * MS);
        let batch = CanFrameBatch::default();
        g.on_frames(&batch, 100 * MS);
        // A command answering a state 90 ms older than the newest: a frozen controller's
        // backlog.
        let sent = g.on_command(&command(10 * MS), 100 * MS, 100 * MS).unwrap();
        assert_eq!(sent.decision, Decision::Stop(StopReason::StaleCommand));
    }

    #[test]
    fn lockstep_commands_wait_for_the_lease_that_judged_their_step() {
        let mut g = gate(true);
        let batch = CanFrameBatch::default();
        g.on_frames(&batch, 5 * MS);
        // The supervisor is starting: the step waits, however long.
        assert_eq!(g.on_command(&command(5 * MS), 5 * MS, 0), None);
        assert_eq!(g.on_tick(5 * MS, 10_000 * MS), None);
        // A disabled lease from a supervisor that never enabled: still waiting.
        assert_eq!(g.on_lease(&lease(false, 5 * MS), 5 * MS), None);
        // The lease judging step 5 ms answers the waiting command with a follow.
        let sent = g.on_lease(&lease(true, 5 * MS), 5 * MS).unwrap();
        assert_eq!((sent.decision, sent.stamp_ns), (Decision::Follow, 5 * MS));
        // Next step: the lease of the previous one does not cover it.
        g.on_frames(&batch, 6 * MS);
        assert_eq!(g.on_command(&command(6 * MS), 6 * MS, 20_000 * MS), None);
        // Offered again: the wait keeps its start.
        assert_eq!(g.on_command(&command(6 * MS), 6 * MS, 20_100 * MS), None);
        assert_eq!(g.on_tick(6 * MS, 20_000 * MS + LEASE_WAIT_NS), None);
        // Past the wait, the supervisor is late: a stop frame for the step, although
        // the last lease is still valid in machine time (it never judged this step).
        let sent = g.on_tick(6 * MS, 20_001 * MS + LEASE_WAIT_NS).unwrap();
        assert_eq!(sent.stamp_ns, 6 * MS);
        assert_eq!(sent.decision, Decision::Stop(StopReason::LeaseLate));
        let stats = g.stats();
        assert_eq!((stats.lease_waits, stats.lease_wait_timeouts), (2, 1));
        // The supervisor is known to be late: the next unjudged step stops at once.
        g.on_frames(&batch, 7 * MS);
        let sent = g.on_command(&command(7 * MS), 7 * MS, 20_002 * MS + LEASE_WAIT_NS);
        let sent = sent.expect("a stop at once, no second wait");
        assert_eq!(
            (sent.stamp_ns, sent.decision),
            (7 * MS, Decision::Stop(StopReason::LeaseLate))
        );
        // A lease again (a supervisor back) ends that: the next step waits for its own.
        assert_eq!(g.on_lease(&lease(true, 7 * MS), 7 * MS), None);
        g.on_frames(&batch, 8 * MS);
        assert_eq!(g.on_command(&command(8 * MS), 8 * MS, 30_000 * MS), None);
        let sent = g.on_lease(&lease(true, 8 * MS), 8 * MS).unwrap();
        assert_eq!((sent.decision, sent.stamp_ns), (Decision::Follow, 8 * MS));
        assert_eq!(g.frames().lease_late, 2);
    }

    #[test]
    fn a_lockstep_halt_stops_the_current_step() {
        let mut g = gate(true);
        let batch = CanFrameBatch::default();
        g.on_frames(&batch, 5 * MS);
        g.on_lease(&lease(true, 5 * MS), 5 * MS);
        g.on_frames(&batch, 6 * MS);
        assert_eq!(g.on_command(&command(6 * MS), 6 * MS, 0), None);
        let sent = g.on_lease(&lease(false, 6 * MS), 6 * MS).unwrap();
        assert_eq!(sent.decision, Decision::Stop(StopReason::LeaseDisabled));
        assert_eq!(sent.stamp_ns, 6 * MS, "lockstep: stamped with the step");
        // After the halt, commands are answered (with stop frames) without waiting.
        let sent = g.on_command(&command(6 * MS), 6 * MS, 0).unwrap();
        assert_eq!(sent.decision, Decision::Stop(StopReason::LeaseDisabled));
    }

    #[test]
    fn a_lockstep_step_offered_again_gets_the_same_state_and_the_past_none() {
        let mut g = gate(true);
        let batch = CanFrameBatch::default();
        let first = g.on_frames(&batch, 5 * MS).unwrap();
        let again = g.on_frames(&batch, 5 * MS).unwrap();
        assert_eq!(first, again);
        assert_eq!(g.on_frames(&batch, 4 * MS), None);
        let next = g.on_frames(&batch, 6 * MS).unwrap();
        assert_eq!(next.header.seq, first.header.seq + 1);
        let stats = g.stats();
        assert_eq!(
            (stats.states, stats.steps.again, stats.steps.past),
            (2, 1, 1)
        );
        // Realtime decodes every batch.
        let mut r = gate(false);
        r.on_frames(&batch, 5 * MS);
        r.on_frames(&batch, 5 * MS);
        assert_eq!(r.stats().states, 2);
    }

    #[test]
    fn a_bad_configuration_names_the_file_and_the_section() {
        let dir = std::env::temp_dir().join(format!("exc-gate-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(
            config_dir().join("excavator.dbc"),
            dir.join("excavator.dbc"),
        )
        .unwrap();
        std::fs::write(dir.join("sensor-driver.toml"), "[actuator]\nbogus = 1\n").unwrap();
        let error = DriverConfig::load(&dir).err().unwrap().to_string();
        assert!(
            error.contains("sensor-driver.toml") && error.contains("bogus"),
            "{error}"
        );
        std::fs::write(dir.join("sensor-driver.toml"), "dbc = \"missing.dbc\"\n").unwrap();
        let error = DriverConfig::load(&dir).err().unwrap().to_string();
        assert!(error.contains("missing.dbc"), "{error}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
