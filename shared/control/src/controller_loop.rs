//! The controller process's logic around [`Controller`]: which plan starts a cycle, which
//! machine state is answered (and how, in lockstep), when the status goes out. The process
//! only moves the messages.
//!
//! * A plan starts a cycle only under a new cycle number: the planner re-offers its plan,
//!   and the cycle in progress is not restarted by it; a refused plan is refused once.
//! * Realtime: every state handed in is answered (the process hands in only the newest
//!   of a backlog).
//! * Lockstep: each step is answered once; a step offered again gets the same command
//!   again ([`exc_lockstep::StepAnswers`]), a step from the past nothing. A step that
//!   finds the controller without a plan (or done with its cycle) is kept unanswered
//!   until the next plan arrives, so each cycle starts at the same step whatever the
//!   planner's timing.
//! * The status (cycle, phase) goes out on every change and every [`STATUS_EVERY`] steps.

use exc_lockstep::{Offered, StepAnswers};
use exc_messages::{
    ControllerStatus, CyclePhase, ForceEstimate, JointCommand, MachineState, Name, NominalPlan,
    SupervisorState,
};

use crate::Controller;

/// Steps between two unchanged statuses (100 ms at 1 kHz).
pub const STATUS_EVERY: u32 = 100;

/// What to publish after an input, all stamped with `stamp_ns` (the state answered), in
/// this order: status, estimate, command.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LoopOutput {
    /// The stamp of the machine state these answer.
    pub stamp_ns: u64,
    /// The controller's status, when due.
    pub status: Option<ControllerStatus>,
    /// The force estimate of a step.
    pub estimate: Option<ForceEstimate>,
    /// The joint command of a step (or the same one again for a step offered again).
    pub command: Option<JointCommand>,
}

/// The controller process's state (see the [module](crate::controller_loop) docs).
pub struct ControllerLoop {
    controller: Controller,
    lockstep: bool,
    steps: StepAnswers<JointCommand>,
    /// Lockstep: a step waiting for a plan.
    unplanned: Option<MachineState>,
    refused_cycle: Option<u64>,
    last_status: Option<(u64, CyclePhase)>,
    since_status: u32,
    last_hold: Name,
}

impl ControllerLoop {
    /// Around `controller`, on the lockstep clock if `lockstep`.
    pub fn new(controller: Controller, lockstep: bool) -> Self {
        Self {
            controller,
            lockstep,
            steps: StepAnswers::new(),
            unplanned: None,
            refused_cycle: None,
            last_status: None,
            since_status: 0,
            last_hold: Name::EMPTY,
        }
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// Realtime: `skipped` states of one wake-up were past and not answered. A state or
    /// two behind is scheduling; five or more is worth a line.
    pub fn skipped(&self, skipped: u64) {
        if !self.lockstep && skipped >= 5 {
            tracing::warn!(skipped, "woke up behind: answering only the newest state");
        }
    }

    /// The supervisor's state: a cleared halt drops the plan (the controller starts over
    /// from where the machine stands) and forgets a refused cycle.
    pub fn on_supervisor(&mut self, state: SupervisorState) {
        if self.controller.on_supervisor(state) {
            tracing::warn!("the halt was cleared: starting over from where the machine stands");
            self.refused_cycle = None;
        }
    }

    /// A plan: a new cycle starts on it; in lockstep a step kept waiting for it is
    /// answered now.
    pub fn on_plan(&mut self, plan: &NominalPlan) -> LoopOutput {
        let known = self.controller.plan_cycle() == Some(plan.cycle);
        if !known && self.refused_cycle != Some(plan.cycle) {
            match self.controller.set_plan(plan) {
                Ok(()) => tracing::info!(cycle = plan.cycle, "plan accepted"),
                Err(e) => {
                    tracing::warn!(cycle = plan.cycle, "{e}");
                    self.refused_cycle = Some(plan.cycle);
                }
            }
        }
        if self.controller.awaits_plan() {
            return LoopOutput::default();
        }
        match self.unplanned.take() {
            Some(state) => self.answer(&state),
            None => LoopOutput::default(),
        }
    }

    /// A machine state: its command, or (lockstep) nothing while it waits for a plan.
    pub fn on_state(&mut self, state: &MachineState) -> LoopOutput {
        let stamp_ns = state.header.stamp_ns;
        if !self.lockstep {
            return self.answer(state);
        }
        match self.steps.offer(stamp_ns) {
            Offered::Again(command) => LoopOutput {
                stamp_ns,
                command: Some(command),
                ..Default::default()
            },
            Offered::Past => LoopOutput::default(),
            // The machine waits for the cycle's plan rather than stepping on holds (or
            // over the truck), so every run starts each cycle at the same step.
            Offered::New if self.controller.awaits_plan() => {
                if self.unplanned.is_none() {
                    tracing::info!(phase = ?self.controller.phase(), "waiting for a plan");
                }
                self.unplanned = Some(*state);
                LoopOutput {
                    stamp_ns,
                    status: self.status(stamp_ns),
                    ..Default::default()
                }
            }
            Offered::New => self.answer(state),
        }
    }

    fn answer(&mut self, state: &MachineState) -> LoopOutput {
        let stamp_ns = state.header.stamp_ns;
        let out = self.controller.step(state);
        let status = self.status(stamp_ns);
        // A hold says why, once per change of reason.
        let reason = if out.command.hold {
            out.command.hold_reason
        } else {
            Name::EMPTY
        };
        if out.command.hold && reason != self.last_hold {
            tracing::warn!(reason = reason.as_str(), "holding");
        }
        self.last_hold = reason;
        self.steps.answered(stamp_ns, out.command);
        LoopOutput {
            stamp_ns,
            status,
            estimate: Some(out.estimate),
            command: Some(out.command),
        }
    }

    /// The status, on a change of cycle or phase and every [`STATUS_EVERY`] steps.
    fn status(&mut self, stamp_ns: u64) -> Option<ControllerStatus> {
        let c = &self.controller;
        let now = (c.plan_cycle().unwrap_or(0), c.phase());
        self.since_status += 1;
        if self.last_status == Some(now) && self.since_status < STATUS_EVERY {
            return None;
        }
        if self.last_status.map(|(_, p)| p) != Some(now.1) {
            tracing::info!(cycle = now.0, phase = ?now.1, "phase");
        }
        self.last_status = Some(now);
        self.since_status = 0;
        let mut status = ControllerStatus {
            cycle: now.0,
            phase: now.1,
            plan_elapsed_s: c.plan_elapsed_s().unwrap_or(0.0),
            holds: c.stats().holds,
            swept_fill_ratio: c.swept_fill_ratio().unwrap_or(0.0),
            ..Default::default()
        };
        status.header.stamp_ns = stamp_ns;
        Some(status)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ControlMode;
    use crate::controller::tests::{controller, state_at_rest};

    #[test]
    fn lockstep_waits_for_the_plan_then_answers_each_step_once() {
        let (c, plan) = controller(ControlMode::Nominal);
        let mut l = ControllerLoop::new(c, true);
        // No plan: the step is kept, only a status (the first is always due) goes out.
        let out = l.on_state(&state_at_rest(1, [0.0; 3]));
        assert!(out.command.is_none() && out.estimate.is_none());
        assert_eq!(out.status.unwrap().phase, l.controller().phase());
        // Offered again while waiting: still waiting, no command.
        assert!(l.on_state(&state_at_rest(1, [0.0; 3])).command.is_none());
        // The plan answers the waiting step, stamped with it.
        let out = l.on_plan(&plan);
        let command = out.command.expect("the waiting step is answered");
        assert_eq!(
            (out.stamp_ns, command.header.stamp_ns),
            (1_000_000, 1_000_000)
        );
        assert!(out.estimate.is_some());
        // The step offered again gets the same command, and the controller does not step.
        let steps = l.controller().stats().steps;
        let again = l.on_state(&state_at_rest(1, [0.0; 3]));
        assert_eq!(again.command, Some(command));
        assert!(again.estimate.is_none());
        assert_eq!(l.controller().stats().steps, steps);
        // A step from the past gets nothing.
        let out = l.on_state(&state_at_rest(2, [0.0; 3]));
        assert!(out.command.is_some());
        assert_eq!(
            l.on_state(&state_at_rest(1, [0.0; 3])),
            LoopOutput::default()
        );
        assert_eq!(l.controller().stats().steps, steps + 1);
    }

    #[test]
    fn a_reoffered_plan_does_not_restart_its_cycle_and_a_refused_one_is_refused_once() {
        let (c, plan) = controller(ControlMode::Nominal);
        let mut l = ControllerLoop::new(c, false);
        l.on_plan(&plan);
        for seq in 1..=500 {
            l.on_state(&state_at_rest(seq, [0.0; 3]));
        }
        let elapsed = l.controller().plan_elapsed_s().unwrap();
        assert!(elapsed > 0.0);
        l.on_plan(&plan);
        assert_eq!(
            l.controller().plan_elapsed_s(),
            Some(elapsed),
            "not restarted"
        );
        // A plan the controller cannot use (no basis weights) is refused, and its cycle
        // number is not tried again.
        let bad = NominalPlan {
            cycle: plan.cycle + 1,
            valid: false,
            ..plan
        };
        l.on_plan(&bad);
        assert_eq!(l.refused_cycle, Some(plan.cycle + 1));
        assert_eq!(
            l.controller().plan_cycle(),
            None,
            "refused: the controller holds"
        );
        // A cleared halt forgets the refusal (the planner's next offer is tried again).
        l.on_supervisor(SupervisorState::Enabled);
        l.on_supervisor(SupervisorState::Halted);
        l.on_supervisor(SupervisorState::Starting);
        assert_eq!(l.refused_cycle, None);
    }

    #[test]
    fn the_status_goes_out_on_a_change_and_every_hundred_steps() {
        let (c, plan) = controller(ControlMode::Nominal);
        let mut l = ControllerLoop::new(c, false);
        l.on_plan(&plan);
        let sent: Vec<u64> = (1..=250)
            .filter(|&seq| l.on_state(&state_at_rest(seq, [0.0; 3])).status.is_some())
            .collect();
        // The first step (a new phase), then every 100 steps while the phase holds.
        assert_eq!(sent[0], 1);
        assert!(
            sent.windows(2)
                .all(|w| w[1] - w[0] <= u64::from(STATUS_EVERY)),
            "{sent:?}"
        );
        assert!(sent.len() >= 3, "{sent:?}");
    }

    #[test]
    fn realtime_answers_every_state_handed_in() {
        let (c, plan) = controller(ControlMode::Nominal);
        let mut l = ControllerLoop::new(c, false);
        // Without a plan the controller holds, but it answers.
        let out = l.on_state(&state_at_rest(1, [0.0; 3]));
        assert!(out.command.unwrap().hold);
        l.on_plan(&plan);
        let a = l.on_state(&state_at_rest(2, [0.0; 3]));
        let b = l.on_state(&state_at_rest(2, [0.0; 3]));
        assert!(a.command.is_some() && b.command.is_some());
        assert_eq!(l.controller().stats().steps, 3);
    }
}
