//! The supervisor process's logic around [`Supervisor`]: which process each pid belongs
//! to, the planner's reason while the machine waits, stop and reset requests, when a lease
//! and a status go out. The process only moves messages and pid deaths in and out.

use std::path::Path;

use exc_messages::{
    EnableLease, ForceEstimate, Heartbeat, MachineState, Name, NominalPlan, SupervisorAction,
    SupervisorRequest, SupervisorState, SupervisorStatus,
};

use crate::{
    MachineClock, MachineRange, Supervisor, SupervisorConfig, SupervisorError, parse_mode,
};

/// Ticks between two unchanged statuses (10 ms at the 1 kHz tick).
pub const STATUS_EVERY: u64 = 10;

/// Why the supervisor cannot be built from its configuration.
#[derive(Debug, thiserror::Error)]
pub enum SupervisionError {
    /// A file cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// `supervisor.toml` does not parse.
    #[error("{path}: {detail}")]
    Parse {
        /// The file.
        path: String,
        /// The TOML error.
        detail: String,
    },
    /// The machine's parameters are unusable.
    #[error(transparent)]
    Machine(#[from] exc_model::LoadError),
    /// A setting is out of range.
    #[error("{path}: {source}")]
    Setting {
        /// The file.
        path: String,
        /// What is wrong.
        source: SupervisorError,
    },
}

impl SupervisorConfig {
    /// Reads `path` (normally `config/supervisor.toml`), naming it in any error. Ranges
    /// are checked where the settings are used ([`Supervisor::new`]).
    pub fn load(path: &Path) -> Result<Self, SupervisionError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SupervisionError::Read {
            path: shown.clone(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| SupervisionError::Parse {
            path: shown,
            detail: e.to_string().trim_end().to_owned(),
        })
    }
}

impl MachineRange {
    /// The joint limits and the strongest cylinder's push at relief, from the machine's
    /// parameters.
    pub fn from_params(params: &exc_model::MachineParams) -> Self {
        let limits = exc_model::JointLimits::from_params(params);
        let cylinders = exc_model::Cylinders::from_params(params);
        MachineRange {
            min_rad: limits.min_rad.into(),
            max_rad: limits.max_rad.into(),
            max_force_n: cylinders
                .cylinders
                .iter()
                .map(|c| c.force_limits_n(cylinders.relief_pressure_pa).1)
                .fold(0.0, f64::max),
        }
    }
}

/// The supervisor process's state: the [`Supervisor`] and what the process must track
/// around it. Every method takes the wall-clock time of reception (`now_ns`,
/// CLOCK_MONOTONIC); the supervisor itself decides what runs on machine time.
#[derive(Debug)]
pub struct Supervision {
    supervisor: Supervisor,
    lockstep: bool,
    /// The pid each critical process last reported in its heartbeat.
    pids: Vec<Option<u32>>,
    /// The planner's reason while it has no plan (the machine holds).
    waiting_for: Name,
    last_state: SupervisorState,
    ticks: u64,
}

impl Supervision {
    /// `dir/supervisor.toml` (its mode replaced by `mode` if given) for the machine of
    /// `dir/excavator.toml`, on the lockstep clock if `lockstep`.
    pub fn load(dir: &Path, mode: Option<&str>, lockstep: bool) -> Result<Self, SupervisionError> {
        let path = dir.join("supervisor.toml");
        let shown = path.display().to_string();
        let mut config = SupervisorConfig::load(&path)?;
        let setting = |source| SupervisionError::Setting {
            path: shown.clone(),
            source,
        };
        if let Some(mode) = mode {
            parse_mode(mode).map_err(setting)?;
            config.mode = mode.to_owned();
        }
        let params = exc_model::MachineParams::load(dir.join("excavator.toml"))?;
        let supervisor = Supervisor::new(config, MachineRange::from_params(&params))
            .map_err(setting)?
            .with_clock(if lockstep {
                MachineClock::Lockstep
            } else {
                MachineClock::Realtime
            });
        tracing::info!(critical = ?supervisor.config().critical, mode = ?supervisor.status().mode, "supervising");
        Ok(Self::new(supervisor, lockstep))
    }

    /// Around `supervisor`; `lockstep` publishes a lease after every step's data.
    pub fn new(supervisor: Supervisor, lockstep: bool) -> Self {
        let critical = supervisor.config().critical.len();
        Self {
            supervisor,
            lockstep,
            pids: vec![None; critical],
            waiting_for: Name::EMPTY,
            last_state: SupervisorState::Starting,
            ticks: 0,
        }
    }

    /// The supervisor.
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// The loop woke at `now_ns` (first, on every wake-up).
    pub fn on_wake(&mut self, now_ns: u64) {
        self.supervisor.on_wake(now_ns);
    }

    /// [`Self::on_death`] of each `(index, pid)`.
    pub fn on_deaths(&mut self, dead: &[(u64, u32)], now_ns: u64) {
        for &(index, pid) in dead {
            self.on_death(index, pid, now_ns);
        }
    }

    /// A heartbeat: `Some((index, pid))` when a critical process (`index` in the
    /// config's `critical`) reports a pid not watched yet — the process watches it for
    /// death and reports it with [`Self::on_death`].
    pub fn on_heartbeat(&mut self, heartbeat: &Heartbeat, now_ns: u64) -> Option<(u64, u32)> {
        self.supervisor.on_heartbeat(heartbeat, now_ns);
        let critical = &self.supervisor.config().critical;
        let index = critical
            .iter()
            .position(|c| c == heartbeat.header.source.as_str())?;
        let new = self.pids[index] != Some(heartbeat.pid);
        self.pids[index] = Some(heartbeat.pid);
        new.then_some((index as u64, heartbeat.pid))
    }

    /// The critical process `index` with `pid` died (its pidfd said so). A pid it no
    /// longer reports (it was restarted meanwhile) is not a death of the set's process.
    pub fn on_death(&mut self, index: u64, pid: u32, now_ns: u64) {
        let Ok(index) = usize::try_from(index) else {
            return;
        };
        if self.pids.get(index) != Some(&Some(pid)) {
            return;
        }
        self.pids[index] = None;
        let name = self.supervisor.config().critical[index].clone();
        self.supervisor.on_process_dead(&name, now_ns);
    }

    /// A machine state.
    pub fn on_state(&mut self, state: &MachineState, now_ns: u64) {
        self.supervisor.on_state(state, now_ns);
    }

    /// A force estimate.
    pub fn on_estimate(&mut self, estimate: &ForceEstimate, now_ns: u64) {
        self.supervisor.on_estimate(estimate, now_ns);
    }

    /// Lockstep: after a wake-up with machine data (states and estimates both read,
    /// states first), the lease covering the newest step judged whole — the driver waits
    /// for it. `None` in realtime (leases go out on the tick).
    pub fn lease_after_data(&mut self, now_ns: u64) -> Option<EnableLease> {
        self.lockstep.then(|| self.supervisor.tick(now_ns).lease)
    }

    /// True if both machine queues are read on either wake-up (lockstep).
    pub fn lockstep(&self) -> bool {
        self.lockstep
    }

    /// A stop or reset request. Only a halt is reset (a running set is left alone); who
    /// asked is logged by pid and executable (`executable(pid)`: the process reads it).
    pub fn on_request(
        &mut self,
        request: &SupervisorRequest,
        now_ns: u64,
        executable: impl FnOnce(u32) -> String,
    ) {
        let who = request.header.source.as_str();
        match request.action {
            SupervisorAction::Reset
                if self.supervisor.status().state == SupervisorState::Halted =>
            {
                let was = self.supervisor.status().halt_reason;
                let (pid, exe) = (request.pid, executable(request.pid));
                match self.supervisor.reset(now_ns) {
                    Ok(()) => tracing::warn!(by = who, pid, exe = %exe, cleared = ?was, "reset"),
                    Err(why) => tracing::warn!(by = who, pid, exe = %exe, "reset refused: {why}"),
                }
            }
            SupervisorAction::Stop => {
                let detail = format!("{who}: {}", request.detail.as_str());
                self.supervisor.request_stop(&detail, now_ns);
            }
            SupervisorAction::Reset | SupervisorAction::None => {}
        }
    }

    /// A plan from the planner: an invalid one is why the machine waits, in the status.
    pub fn on_plan(&mut self, plan: &NominalPlan) {
        let why = if plan.valid {
            Name::EMPTY
        } else {
            Name::new(&format!("no plan: {}", plan.invalid_reason.as_str()))
        };
        if why == self.waiting_for {
            return;
        }
        if plan.valid {
            tracing::info!(cycle = plan.cycle, "the planner has a plan");
        } else {
            let reason = plan.invalid_reason.as_str();
            tracing::warn!(
                cycle = plan.cycle,
                reason,
                "the machine waits: the planner has no plan"
            );
        }
        self.waiting_for = why;
    }

    /// The 1 kHz tick: the lease to publish (stamped on its clock), and the status when
    /// it changed or every [`STATUS_EVERY`] ticks.
    pub fn tick(&mut self, now_ns: u64) -> (EnableLease, Option<SupervisorStatus>) {
        let mut out = self.supervisor.tick(now_ns);
        out.status.waiting_for = self.waiting_for;
        self.ticks += 1;
        let state = out.status.state;
        if state == self.last_state && !self.ticks.is_multiple_of(STATUS_EVERY) {
            return (out.lease, None);
        }
        if state != self.last_state {
            if state == SupervisorState::Halted {
                let detail = out.status.halt_detail.as_str();
                tracing::warn!(reason = ?out.status.halt_reason, detail, "halted");
            } else {
                tracing::info!(state = ?state, "supervisor state");
            }
        }
        self.last_state = state;
        (out.lease, Some(out.status))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exc_messages::{Header, ProcessState};

    fn supervision(lockstep: bool) -> Supervision {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        Supervision::load(&dir, Some("enforce"), lockstep).unwrap()
    }

    fn heartbeat(source: &str, pid: u32) -> Heartbeat {
        Heartbeat {
            header: Header {
                source: Name::new(source),
                ..Default::default()
            },
            pid,
            state: ProcessState::Running,
            ..Default::default()
        }
    }

    #[test]
    fn a_critical_pid_is_watched_once_and_its_death_halts() {
        let mut s = supervision(false);
        assert_eq!(
            s.on_heartbeat(&heartbeat("controller", 42), 1),
            Some((1, 42))
        );
        assert_eq!(s.on_heartbeat(&heartbeat("controller", 42), 2), None);
        assert_eq!(
            s.on_heartbeat(&heartbeat("recorder", 7), 2),
            None,
            "not critical"
        );
        // Restarted: the new pid is watched, a death of the old one is not the set's.
        assert_eq!(
            s.on_heartbeat(&heartbeat("controller", 43), 3),
            Some((1, 43))
        );
        s.on_death(1, 42, 4);
        s.tick(5);
        let reason = s.supervisor().status().halt_reason;
        assert_eq!(reason, exc_messages::HaltReason::None);
        s.on_death(1, 43, 6);
        let status = s.supervisor().status();
        assert_eq!(status.halt_reason, exc_messages::HaltReason::ProcessDead);
        assert_eq!(status.halt_detail.as_str(), "controller");
    }

    #[test]
    fn the_status_goes_out_on_change_and_every_ten_ticks() {
        let mut s = supervision(false);
        let sent: Vec<bool> = (1..=25)
            .map(|t| s.tick(t * 1_000_000).1.is_some())
            .collect();
        // Starting throughout: ticks 10 and 20 only.
        let at: Vec<usize> = sent
            .iter()
            .enumerate()
            .filter(|(_, b)| **b)
            .map(|(i, _)| i + 1)
            .collect();
        assert_eq!(at, vec![10, 20]);
        let request = SupervisorRequest {
            header: Header {
                source: Name::new("exc"),
                ..Default::default()
            },
            action: SupervisorAction::Stop,
            detail: Name::new("operator"),
            pid: 0,
        };
        s.on_request(&request, 26_000_000, |_| {
            unreachable!("a stop needs no executable")
        });
        let (lease, status) = s.tick(27_000_000);
        assert!(!lease.enabled);
        let status = status.expect("a change of state is published at once");
        assert_eq!(status.state, SupervisorState::Halted);
        assert_eq!(status.halt_detail.as_str(), "exc: operator");
    }

    #[test]
    fn an_invalid_plan_is_why_the_machine_waits() {
        let mut s = supervision(false);
        let plan = NominalPlan {
            valid: false,
            invalid_reason: Name::new("no LiDAR scan"),
            ..Default::default()
        };
        s.on_plan(&plan);
        let status = s.tick(10_000_000).1;
        assert!(status.is_none());
        let status = (0..9)
            .filter_map(|i| s.tick(11_000_000 + i).1)
            .next()
            .unwrap();
        assert_eq!(status.waiting_for.as_str(), "no plan: no LiDAR scan");
        s.on_plan(&NominalPlan {
            valid: true,
            ..plan
        });
        let status = (0..10)
            .filter_map(|i| s.tick(30_000_000 + i).1)
            .next()
            .unwrap();
        assert_eq!(status.waiting_for, Name::EMPTY);
    }

    #[test]
    fn a_lease_follows_machine_data_in_lockstep_only() {
        assert!(supervision(false).lease_after_data(1).is_none());
        assert!(supervision(true).lease_after_data(1).is_some());
    }

    #[test]
    fn a_bad_mode_or_file_is_named() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let error = Supervision::load(&dir, Some("relaxed"), false)
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("supervisor.toml") && error.contains("relaxed"),
            "{error}"
        );
        let error = Supervision::load(Path::new("/nonexistent"), None, false).unwrap_err();
        assert!(
            error.to_string().contains("/nonexistent/supervisor.toml"),
            "{error}"
        );
    }
}
