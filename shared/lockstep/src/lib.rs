//! The lockstep step protocol (DESIGN §2), as plain state machines that do no I/O, so
//! the components on the loop's path (the sensor driver's gate, the controller's) and the
//! process mains share one implementation, tested without a process.
//!
//! In `--clock lockstep` the simulator publishes step *k* (stamped with its machine time)
//! and steps to *k + 1* only when the actuator command answering *k* is back. Everyone on
//! the path (sensor driver, controller, supervisor) answers each step once, stamped with
//! the step it answers. Two things make this robust to a process that starts late or is
//! restarted:
//!
//! * a step that got no answer within [`StepOffer`]'s period is **offered again**, same
//!   stamp ([`StepOffer`], the simulator's side);
//! * a participant offered a step it already answered **answers again from what it
//!   published**, instead of stepping its own state twice; a step older than the newest it
//!   saw is from the past and is counted and ignored ([`StepAnswers`], every other side).

/// How long the simulator waits for a step's answer before it offers the step again.
pub const REOFFER_PERIOD: std::time::Duration = std::time::Duration::from_millis(100);

/// What a participant does with one offered step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offered<A> {
    /// A step it has not answered: compute the answer, then [`StepAnswers::answered`].
    New,
    /// The step it answered last, offered again: publish this answer again.
    Again(A),
    /// Older than the newest step seen: a duplicate from the past, ignored.
    Past,
}

/// Counters of a participant's offered steps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepCounts {
    /// Steps answered for the first time.
    pub new: u64,
    /// Steps offered again and answered from the last answer.
    pub again: u64,
    /// Steps older than the newest seen, ignored.
    pub past: u64,
}

/// A participant's side of the protocol: deduplicates offered steps by stamp and keeps
/// the last answer to publish again.
#[derive(Debug, Clone)]
pub struct StepAnswers<A> {
    last: Option<(u64, A)>,
    newest_ns: Option<u64>,
    counts: StepCounts,
}

impl<A> Default for StepAnswers<A> {
    fn default() -> Self {
        Self {
            last: None,
            newest_ns: None,
            counts: StepCounts::default(),
        }
    }
}

impl<A: Copy> StepAnswers<A> {
    /// No step seen yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// What to do with the step stamped `stamp_ns`. A step newer than every other becomes
    /// the newest (even before it is answered: a participant may keep it waiting).
    pub fn offer(&mut self, stamp_ns: u64) -> Offered<A> {
        if let Some((stamp, answer)) = self.last
            && stamp == stamp_ns
        {
            self.counts.again += 1;
            return Offered::Again(answer);
        }
        if self.newest_ns.is_some_and(|newest| stamp_ns < newest) {
            self.counts.past += 1;
            return Offered::Past;
        }
        self.newest_ns = Some(stamp_ns);
        Offered::New
    }

    /// Records the answer to the step stamped `stamp_ns` (the one [`Self::offer`] said is
    /// new).
    pub fn answered(&mut self, stamp_ns: u64, answer: A) {
        self.counts.new += 1;
        self.last = Some((stamp_ns, answer));
    }

    /// The last step answered and its answer.
    pub fn last(&self) -> Option<&(u64, A)> {
        self.last.as_ref()
    }

    /// The newest step offered (answered or not).
    pub fn newest_ns(&self) -> Option<u64> {
        self.newest_ns
    }

    /// The counters so far.
    pub fn counts(&self) -> StepCounts {
        self.counts
    }
}

/// What the simulator does with an answer (an actuator command) that arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// It answers the current step: step the machine and publish the next one.
    Current,
    /// It answers an earlier step (a re-offer answered twice, a late process): the
    /// machine does not step on it, and of its frames only a stop still applies (its
    /// commands are past: taking them would make a run depend on when a re-offer came).
    Stale,
}

/// The simulator's side: which answers step the machine, and when to offer the current
/// step again. Driven by a re-offer interval (the simulator's `every(period)`): a step
/// that got no answer during one whole interval is offered again on the next tick.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepOffer {
    answered_since_tick: bool,
    reoffers: u64,
    stale: u64,
}

impl StepOffer {
    /// Ready for the first step.
    pub fn new() -> Self {
        Self {
            answered_since_tick: true,
            ..Self::default()
        }
    }

    /// An answer stamped `answer_ns` while the current step is stamped `current_ns`.
    pub fn on_answer(&mut self, answer_ns: u64, current_ns: u64) -> Answer {
        if answer_ns >= current_ns {
            self.answered_since_tick = true;
            Answer::Current
        } else {
            self.stale += 1;
            Answer::Stale
        }
    }

    /// The re-offer interval ticked: true if the current step must be published again
    /// (nothing answered since the previous tick).
    pub fn on_tick(&mut self) -> bool {
        if std::mem::take(&mut self.answered_since_tick) {
            return false;
        }
        self.reoffers += 1;
        true
    }

    /// Steps offered again so far.
    pub fn reoffers(&self) -> u64 {
        self.reoffers
    }

    /// Answers to earlier steps so far.
    pub fn stale(&self) -> u64 {
        self.stale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_is_answered_once_and_again_from_its_answer() {
        let mut steps = StepAnswers::<char>::new();
        assert_eq!(steps.offer(1_000), Offered::New);
        steps.answered(1_000, 'a');
        // Offered again (the simulator re-offers): the same answer, no second step.
        assert_eq!(steps.offer(1_000), Offered::Again('a'));
        assert_eq!(steps.offer(2_000), Offered::New);
        steps.answered(2_000, 'b');
        assert_eq!(steps.offer(2_000), Offered::Again('b'));
        assert_eq!(
            steps.counts(),
            StepCounts {
                new: 2,
                again: 2,
                past: 0
            }
        );
    }

    #[test]
    fn a_step_from_the_past_is_ignored_and_counted() {
        let mut steps = StepAnswers::<u8>::new();
        assert_eq!(steps.offer(5_000), Offered::New);
        steps.answered(5_000, 5);
        assert_eq!(steps.offer(4_000), Offered::Past);
        assert_eq!(steps.offer(5_000), Offered::Again(5));
        assert_eq!(steps.counts().past, 1);
        assert_eq!(steps.last(), Some(&(5_000, 5)));
    }

    #[test]
    fn a_step_kept_waiting_is_still_new_when_offered_again() {
        // The controller keeps a step without a plan unanswered; offered again, it is
        // still the step to answer (not a duplicate, not the past).
        let mut steps = StepAnswers::<u8>::new();
        assert_eq!(steps.offer(1_000), Offered::New);
        assert_eq!(steps.offer(1_000), Offered::New);
        assert_eq!(steps.newest_ns(), Some(1_000));
        assert_eq!(steps.offer(999), Offered::Past);
        steps.answered(1_000, 1);
        assert_eq!(steps.counts().new, 1);
    }

    #[test]
    fn the_simulator_steps_on_current_answers_and_reoffers_unanswered_steps() {
        let mut offer = StepOffer::new();
        // The first tick after the start (or an answer) only clears the flag.
        assert!(!offer.on_tick());
        assert!(
            offer.on_tick(),
            "a whole interval without an answer: offer again"
        );
        assert!(offer.on_tick());
        assert_eq!(offer.reoffers(), 2);
        assert_eq!(offer.on_answer(3_000, 3_000), Answer::Current);
        assert!(!offer.on_tick());
        // An answer to an earlier step does not step the machine and does not count as
        // an answer to the current one.
        assert_eq!(offer.on_answer(2_000, 3_000), Answer::Stale);
        assert!(offer.on_tick());
        assert_eq!(offer.stale(), 1);
    }
}
