//! Safety supervisor logic (DESIGN §10), as components without I/O: the supervisor
//! process (and `exc sim`, headless) feeds them samples and publishes their status.
//!
//! For now one check: [`ForceOverload`], the estimated bucket-tip force against the
//! overload limit, evaluated on every force estimate (so within one control period of the
//! crossing). A halt is **latched** with its reason and time; only [`ForceOverload::reset`]
//! clears it. In [`SupervisorMode::Monitor`] the check records that it would halt (and
//! counts every crossing) but never asks for a stop — experiments compare nominal and
//! modulated cycles that way (DESIGN §9); in [`SupervisorMode::Enforce`] the first
//! crossing is a halt.
//!
//! [`Supervisor`] holds every check of DESIGN §10 — that force check, critical processes
//! dead or silent, stale state, invalid data, joint limits, stop requests — with the
//! enable lease the sensor driver needs before it forwards any actuator command.
//!
//! [`Supervision`] is the supervisor process's logic around it: pids of the critical
//! processes (their deaths come in as events), the planner's reason while the machine
//! waits, stop and reset requests, when leases and statuses go out.
//!
//! What it is not: the process (which feeds it heartbeats, states and estimates from the
//! bus and publishes its status and lease), nor the only emergency stop: on a machine the
//! hardware e-stop stays outside software.

mod supervision;
mod supervisor;

pub use supervision::{STATUS_EVERY, Supervision, SupervisionError};
pub use supervisor::{MachineClock, MachineRange, Supervisor, SupervisorConfig, SupervisorOutput};

use exc_messages::{
    ForceEstimate, HaltReason, Header, Name, SupervisorMode, SupervisorState, SupervisorStatus,
};

/// A supervisor setting that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SupervisorError {
    /// An unknown mode name.
    #[error("supervisor mode `{0}`: expected `monitor` or `enforce`")]
    Mode(String),
    /// A limit outside its range.
    #[error("`{key}` = {value}: {allowed}")]
    Range {
        /// The key.
        key: &'static str,
        /// The value.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
    /// A setting that cannot mean what a supervisor of this machine needs.
    #[error("`{key}`: {detail}")]
    Setting {
        /// The key.
        key: &'static str,
        /// What is wrong and what is allowed.
        detail: String,
    },
}

/// Parses `monitor` / `enforce`.
pub fn parse_mode(text: &str) -> Result<SupervisorMode, SupervisorError> {
    match text {
        "monitor" => Ok(SupervisorMode::Monitor),
        "enforce" => Ok(SupervisorMode::Enforce),
        other => Err(SupervisorError::Mode(other.to_owned())),
    }
}

/// What the check says after a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Carry on.
    Ok,
    /// Enforce mode has latched a halt: the machine must stop.
    Halt,
}

/// The estimated tip force against the overload limit, latched.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceOverload {
    mode: SupervisorMode,
    limit_n: f64,
    above: bool,
    status: SupervisorStatus,
}

impl ForceOverload {
    /// A check with `limit_n` (N, finite, > 0) in `mode`.
    pub fn new(mode: SupervisorMode, limit_n: f64) -> Result<Self, SupervisorError> {
        if !(limit_n.is_finite() && limit_n > 0.0) {
            return Err(SupervisorError::Range {
                key: "supervisor.force_limit_n",
                value: limit_n,
                allowed: "must be finite and > 0 N",
            });
        }
        Ok(Self {
            mode,
            limit_n,
            above: false,
            status: SupervisorStatus {
                header: Header {
                    source: Name::new("supervisor"),
                    ..Default::default()
                },
                mode,
                state: SupervisorState::Enabled,
                ..Default::default()
            },
        })
    }

    /// The limit (N).
    pub fn limit_n(&self) -> f64 {
        self.limit_n
    }

    /// Judges one estimate. An invalid estimate is not judged here (the controller holds
    /// on invalid data; the invalid-data check belongs to the supervisor process).
    pub fn check(&mut self, estimate: &ForceEstimate) -> Verdict {
        let s = &mut self.status;
        s.header.seq += 1;
        s.header.stamp_ns = estimate.header.stamp_ns;
        if !estimate.valid {
            return self.verdict();
        }
        let force = estimate.force_norm_n;
        let s = &mut self.status;
        s.max_force_n = s.max_force_n.max(force);
        let above = force > self.limit_n;
        if above && !self.above {
            s.would_halt_count += 1;
            if s.halt_reason == HaltReason::None {
                s.halt_reason = HaltReason::ForceOverload;
                s.halt_detail = Name::new(&format!(
                    "{:.1} kN > {:.0} kN",
                    force / 1e3,
                    self.limit_n / 1e3
                ));
                s.halted_at_ns = estimate.header.stamp_ns;
                if self.mode == SupervisorMode::Enforce {
                    s.state = SupervisorState::Halted;
                }
            }
        }
        self.above = above;
        self.verdict()
    }

    fn verdict(&self) -> Verdict {
        if self.status.state == SupervisorState::Halted {
            Verdict::Halt
        } else {
            Verdict::Ok
        }
    }

    /// Whether a halt is latched (enforce) or would have been (monitor), and why.
    pub fn halt_reason(&self) -> Option<HaltReason> {
        (self.status.halt_reason != HaltReason::None).then_some(self.status.halt_reason)
    }

    /// The status message as the supervisor publishes it.
    pub fn status(&self) -> &SupervisorStatus {
        &self.status
    }

    /// Clears a latched halt (`exc reset`); the counts are kept.
    pub fn reset(&mut self) {
        let s = &mut self.status;
        s.halt_reason = HaltReason::None;
        s.halt_detail = Name::EMPTY;
        s.halted_at_ns = 0;
        s.state = SupervisorState::Enabled;
        self.above = false;
    }
}

/// The name used in JSON and logs for a halt reason (`force_overload`, …).
pub fn reason_name(reason: HaltReason) -> &'static str {
    match reason {
        HaltReason::None => "none",
        HaltReason::ForceOverload => "force_overload",
        HaltReason::ProcessDead => "process_dead",
        HaltReason::ProcessSilent => "process_silent",
        HaltReason::StaleState => "stale_state",
        HaltReason::InvalidData => "invalid_data",
        HaltReason::JointLimit => "joint_limit",
        HaltReason::Requested => "requested",
        HaltReason::SupervisorOverrun => "supervisor_overrun",
        HaltReason::UnknownProcess => "unknown_process",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(stamp_ns: u64, force_n: f64) -> ForceEstimate {
        ForceEstimate {
            header: Header {
                stamp_ns,
                ..Default::default()
            },
            valid: true,
            force_norm_n: force_n,
            ..Default::default()
        }
    }

    #[test]
    fn enforce_halts_on_the_first_sample_above_and_latches() {
        let mut check = ForceOverload::new(SupervisorMode::Enforce, 300e3).unwrap();
        assert_eq!(check.check(&estimate(1_000_000, 299e3)), Verdict::Ok);
        assert_eq!(check.check(&estimate(2_000_000, 301e3)), Verdict::Halt);
        assert_eq!(check.status().halted_at_ns, 2_000_000);
        assert_eq!(
            check.check(&estimate(3_000_000, 10e3)),
            Verdict::Halt,
            "latched"
        );
        assert_eq!(check.halt_reason(), Some(HaltReason::ForceOverload));
        assert_eq!(check.status().state, SupervisorState::Halted);
        assert!(check.status().halt_detail.as_str().contains("301.0 kN"));
        check.reset();
        assert_eq!(check.check(&estimate(4_000_000, 10e3)), Verdict::Ok);
    }

    #[test]
    fn monitor_records_every_crossing_and_never_halts() {
        let mut check = ForceOverload::new(SupervisorMode::Monitor, 100e3).unwrap();
        for (k, f) in [50e3, 150e3, 160e3, 90e3, 120e3, 80e3]
            .into_iter()
            .enumerate()
        {
            assert_eq!(check.check(&estimate(k as u64, f)), Verdict::Ok);
        }
        assert_eq!(check.status().would_halt_count, 2);
        assert_eq!(check.status().halted_at_ns, 1, "first crossing");
        assert_eq!(check.halt_reason(), Some(HaltReason::ForceOverload));
        assert_eq!(check.status().max_force_n, 160e3);
    }

    #[test]
    fn invalid_estimates_and_bad_settings() {
        let mut check = ForceOverload::new(SupervisorMode::Enforce, 100e3).unwrap();
        let mut e = estimate(1, 500e3);
        e.valid = false;
        assert_eq!(check.check(&e), Verdict::Ok);
        assert!(ForceOverload::new(SupervisorMode::Enforce, f64::NAN).is_err());
        assert!(parse_mode("enforce").is_ok());
        assert!(parse_mode("off").unwrap_err().to_string().contains("off"));
    }
}
