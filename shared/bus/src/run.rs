//! The process loop: sleep in a WaitSet until data, a deadline or an interval wakes us.

use std::cell::{Cell, OnceCell, RefCell};
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use iceoryx2::prelude::*;

use exc_messages::channels;
use exc_messages::{Heartbeat, Message, ProcessState};

use crate::predict::{ArrivalPredictor, PlannedWake, PredictionStats, PredictiveWait};
use crate::pubsub::{CloudSubscriber, Probe, Publisher, Subscriber, in_turn};
use crate::timer::WakeTimer;
use crate::{Bus, BusError, Clock, DeathWatch, PeriodicTimer, monotonic_ns, shutdown};

/// How often every process publishes its heartbeat.
pub const HEARTBEAT_PERIOD: Duration = Duration::from_millis(100);

/// Longest sleep between checks of the stop flag (a signal sets it; the WaitSet does not
/// return for it).
const STOP_POLL: Duration = Duration::from_millis(50);

/// In lockstep, where the set is the only work (DESIGN §2), a loop may poll: after each
/// wake for data it polls this long (yielding the core between polls) before it blocks,
/// since the next step's input follows within tens of microseconds. A set with nothing
/// to do blocks.
const LOCKSTEP_POLL_NS: u64 = 2_000_000;

/// The environment variable that lets lockstep loops poll: `on` when the set is the
/// machine's only work (`EXC_LOCKSTEP_POLL=on exc run --clock lockstep`), `off` by
/// default: sets side by side (as the tests run them) starve each other when they poll.
pub const LOCKSTEP_POLL_ENV: &str = "EXC_LOCKSTEP_POLL";

/// A polling lockstep loop asks the WaitSet once every this many idle turns (it looks at
/// its queues every turn).
const LOCKSTEP_WAITSET_EVERY: u32 = 16;

/// A polling lockstep loop that blocked looks at its queues after at most this long.
const LOCKSTEP_BLOCKED_LOOK: Duration = Duration::from_millis(5);

/// What the loop's callback wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Keep running.
    Continue,
    /// Leave the loop.
    Stop,
}

impl Flow {
    /// [`Flow::Continue`] for `Ok`; for `Err`, keeps the error in `failure` (for the
    /// process to report after the loop) and stops.
    pub fn stop_on_error<E>(result: Result<(), E>, failure: &mut Option<E>) -> Flow {
        match result {
            Ok(()) => Flow::Continue,
            Err(error) => {
                *failure = Some(error);
                Flow::Stop
            }
        }
    }
}

/// Counters of a loop.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopStats {
    /// Interval ticks handled.
    pub ticks: u64,
    /// Ticks missed because an iteration (or the machine) ran late by a period or more.
    pub overruns: u64,
    /// Deadlines that passed without data.
    pub deadline_misses: u64,
    /// Wake-ups handled (any cause).
    pub wakeups: u64,
    /// The worst lateness behind the overruns and misses (ns): a tick's delay past its
    /// schedule, or the longest silence of an input that missed its deadline.
    pub worst_late_ns: u64,
    /// Inputs found waiting at a timer's wake-up with no wake-up of their own: a lost
    /// notification, taken at once (see [`ProcessLoop::run`]).
    pub found_unwoken: u64,
}

/// Something attached to the loop: data on a subscriber (optionally with a deadline) or an
/// interval. Compare a [`Wake`] against it with [`Wake::is`].
pub struct Trigger<'w, 'a> {
    guard: WaitSetGuard<'w, 'a, ipc::Service>,
    /// For data with a deadline: what the loop knows of its input.
    input: Option<Rc<InputWatch>>,
    /// When its data last woke the loop, for a predictive wait.
    arrival: Arrival,
    /// A look at its data queue, for a polling loop (subscribers only).
    probe: Option<Rc<dyn Probe>>,
}

impl<'w, 'a> Trigger<'w, 'a> {
    fn new(guard: WaitSetGuard<'w, 'a, ipc::Service>, input: Option<Rc<InputWatch>>) -> Self {
        Self {
            guard,
            input,
            arrival: Rc::new(Cell::new(None)),
            probe: None,
        }
    }

    fn probing(mut self, probe: Rc<dyn Probe>) -> Self {
        self.probe = Some(probe);
        self
    }
}

/// A deadline input's state, shared by its [`Trigger`] (which sees the data, in
/// [`Wake::is`]) and the loop (which sees the misses).
struct InputWatch {
    deadline: Duration,
    /// Data arrived once: misses before the first data are the input not started yet.
    seen: Cell<bool>,
    /// When the loop last took data from it (CLOCK_MONOTONIC ns).
    last_data_ns: Cell<u64>,
}

impl InputWatch {
    /// True if data was taken within the deadline before `at_ns`: the WaitSet's deadline
    /// timer restarts only on a wake-up it sees itself, so data found by looking (the sweep
    /// after a timer, a predictive poll) would otherwise end in a miss that never was.
    fn heard_within_deadline(&self, at_ns: u64) -> bool {
        self.seen.get()
            && at_ns.saturating_sub(self.last_data_ns.get()) < self.deadline.as_nanos() as u64
    }
}

/// Why the loop woke up; passed to the callback once per cause.
pub struct Wake {
    /// None for the loop's own cycle tick (and for data found by polling).
    id: Option<WaitSetAttachmentId<ipc::Service>>,
    /// Data a polling loop found in an input's queue: that trigger's arrival cell.
    polled: Option<Arrival>,
    /// When the loop woke for it (CLOCK_MONOTONIC ns).
    at_ns: u64,
}

impl Wake {
    /// True if `trigger` caused this wake-up (data or interval).
    pub fn is(&self, trigger: &Trigger<'_, '_>) -> bool {
        let hit = self
            .id
            .as_ref()
            .is_some_and(|id| id.has_event_from(&trigger.guard))
            || self
                .polled
                .as_ref()
                .is_some_and(|arrival| Rc::ptr_eq(arrival, &trigger.arrival));
        if hit {
            trigger.arrival.set(Some(self.at_ns));
            if let Some(input) = &trigger.input {
                input.seen.set(true);
                input.last_data_ns.set(self.at_ns);
            }
        }
        hit
    }

    /// True if `trigger`'s deadline passed without data.
    pub fn missed_deadline(&self, trigger: &Trigger<'_, '_>) -> bool {
        self.id
            .as_ref()
            .is_some_and(|id| id.has_missed_deadline(&trigger.guard))
            && !trigger
                .input
                .as_ref()
                .is_some_and(|input| input.heard_within_deadline(self.at_ns))
    }

    /// True for the loop's cycle tick (see [`ProcessLoop::with_period`]).
    pub fn is_tick(&self) -> bool {
        self.id.is_none() && self.polled.is_none()
    }
}

struct Tick {
    id: WaitSetAttachmentId<ipc::Service>,
    period: Duration,
}

/// A process's main loop (DESIGN §2: no busy polling; processes sleep in a WaitSet).
///
/// It publishes the process's [`Heartbeat`] every [`HEARTBEAT_PERIOD`], counts overruns of
/// its intervals and missed deadlines, and returns when a stop is requested (SIGINT,
/// SIGTERM) or the callback returns [`Flow::Stop`].
pub struct ProcessLoop<'a> {
    waitset: WaitSet<ipc::Service>,
    heartbeat: RefCell<Publisher<Heartbeat>>,
    clock: &'a dyn Clock,
    ticks: RefCell<Vec<Tick>>,
    /// Deadline attachments and what is known of their input.
    deadlines: RefCell<Vec<(WaitSetAttachmentId<ipc::Service>, Rc<InputWatch>)>>,
    stats: Cell<LoopStats>,
    cycle: Option<PeriodicTimer>,
    /// Lockstep: wall-clock lateness means nothing (machine time waits), so none is
    /// counted.
    machine_paced: bool,
    /// The predictive wait on one input, when asked for ([`ProcessLoop::predict`]).
    prediction: OnceCell<Prediction>,
    /// When the loop last woke for data (CLOCK_MONOTONIC ns): a polling lockstep loop
    /// polls for [`LOCKSTEP_POLL_NS`] after it before it blocks.
    last_event_ns: Cell<u64>,
    /// Lockstep with [`LOCKSTEP_POLL_ENV`] `on`.
    lockstep_polls: bool,
    /// Every data trigger's queue and arrival cell: looked at after each timer's wake-up
    /// (a lost notification), and between turns by a polling lockstep loop.
    probes: RefCell<Vec<(Rc<dyn Probe>, Arrival)>>,
    /// The loop is polling its probed readers, which are on their channels' counts of
    /// polling readers ([`crate::WakeBoard`]).
    queues_polled: Cell<bool>,
    /// The bus's count of wake-ups not sent, reported when the loop ends.
    wakeups_skipped: Arc<AtomicU64>,
}

/// When a trigger's data last woke the loop (CLOCK_MONOTONIC ns), shared by the trigger
/// and what polls for it.
type Arrival = Rc<Cell<Option<u64>>>;

/// A predictive wait's state: the input's schedule, the timer that wakes the loop
/// shortly before the next sample, and the window being polled. Polling looks at the
/// input's queue (shared memory: no syscall, and a sample is there before its wake-up is
/// sent), then asks the WaitSet with a zero timeout, so every other input, tick and
/// deadline is served as always while the loop polls.
struct Prediction {
    arrival: Arrival,
    /// The input's queue, looked at while polling before the WaitSet is asked.
    probe: Option<Rc<dyn Probe>>,
    seen_ns: Cell<Option<u64>>,
    predictor: RefCell<ArrivalPredictor>,
    timer: WakeTimer,
    armed_ns: Cell<Option<u64>>,
    /// The wake being polled for, and when polling began.
    polling: Cell<Option<(PlannedWake, u64)>>,
    stats: Cell<PredictionStats>,
}

impl Prediction {
    /// Before each wait: learns the last arrival, ends a window whose sample came or
    /// whose time is up, and says how long the wait may block (zero while polling).
    fn before_wait(&self, now_ns: u64) -> Result<Duration, BusError> {
        let mut predictor = self.predictor.borrow_mut();
        let arrival = self.arrival.get();
        let fresh = arrival.is_some() && arrival != self.seen_ns.get();
        if let (true, Some(at)) = (fresh, arrival) {
            predictor.observe(at);
            self.seen_ns.set(arrival);
        }
        if let Some((planned, start_ns)) = self.polling.get() {
            let caught = fresh && arrival >= Some(planned.wake_ns);
            if !caught && now_ns < planned.until_ns && !shutdown::requested() {
                return Ok(Duration::ZERO);
            }
            let mut stats = self.stats.get();
            if caught {
                stats.caught += 1;
            } else {
                stats.missed += 1;
            }
            stats.polled_ns += now_ns.saturating_sub(start_ns);
            self.stats.set(stats);
            predictor.polled(planned.arrival_ns);
            self.polling.set(None);
        }
        let Some(planned) = predictor.plan(now_ns) else {
            return Ok(STOP_POLL);
        };
        if now_ns >= planned.wake_ns {
            self.polling.set(Some((planned, now_ns)));
            return Ok(Duration::ZERO);
        }
        if self.armed_ns.get() != Some(planned.wake_ns) {
            self.timer.set_at_ns(planned.wake_ns)?;
            self.armed_ns.set(Some(planned.wake_ns));
        }
        Ok(STOP_POLL)
    }
}

/// Whether [`LOCKSTEP_POLL_ENV`] asks a lockstep loop to poll (and the set's processes
/// to share a [`crate::WakeBoard`]).
pub fn lockstep_polling() -> bool {
    std::env::var(LOCKSTEP_POLL_ENV).is_ok_and(|v| v.trim() == "on")
}

impl<'a> ProcessLoop<'a> {
    /// A loop whose heartbeats go out on `bus`, stamped by `clock`.
    pub fn new(bus: &Bus, clock: &'a dyn Clock) -> Result<Self, BusError> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| BusError::Loop(format!("{e:?}")))?;
        let heartbeat = RefCell::new(bus.publisher(&channels::HEARTBEAT)?);
        let process = Self {
            waitset,
            heartbeat,
            clock,
            ticks: RefCell::new(Vec::new()),
            deadlines: RefCell::new(Vec::new()),
            stats: Cell::new(LoopStats::default()),
            cycle: None,
            machine_paced: clock.is_machine_time(),
            lockstep_polls: clock.is_machine_time() && lockstep_polling(),
            prediction: OnceCell::new(),
            last_event_ns: Cell::new(0),
            probes: RefCell::new(Vec::new()),
            queues_polled: Cell::new(false),
            wakeups_skipped: bus.skipped_counter(),
        };
        process.beat(ProcessState::Starting);
        Ok(process)
    }

    /// Gives the loop a cycle: a tick every `period` on a kernel timer with nanosecond
    /// resolution and a fixed schedule ([`Wake::is_tick`]). Periods that passed while the
    /// process was late are counted as overruns, and the tick is delivered once.
    pub fn with_period(mut self, period: Duration) -> Result<Self, BusError> {
        self.cycle = Some(PeriodicTimer::new(period)?);
        Ok(self)
    }

    /// For a process of a lockstep set (`paced` true; implied by a machine-time clock):
    /// the machine waits for the loop, so ticks and deadlines that pass on the wall clock
    /// are not counted as overruns or misses (they are the pace of the processes, not a
    /// machine moving unobserved).
    pub fn paced_by_machine(mut self, paced: bool) -> Self {
        self.machine_paced = paced;
        self.lockstep_polls = paced && lockstep_polling();
        self
    }

    /// Whether the loop polls between a lockstep set's steps (by default as
    /// [`LOCKSTEP_POLL_ENV`] says, for a loop paced by the machine).
    pub fn polls_in_lockstep(mut self, on: bool) -> Self {
        self.lockstep_polls = on && self.machine_paced;
        self
    }

    fn attach_error(e: impl std::fmt::Debug) -> BusError {
        BusError::Loop(format!("cannot attach to the WaitSet: {e:?}"))
    }

    /// Wakes the loop whenever `subscriber` has data.
    pub fn on_data<'s, T: Message>(
        &'s self,
        subscriber: &'s Subscriber<T>,
    ) -> Result<Trigger<'s, 's>, BusError> {
        let guard = self
            .waitset
            .attach_notification(subscriber.listener())
            .map_err(Self::attach_error)?;
        Ok(self.probed(Trigger::new(guard, None).probing(subscriber.probe())))
    }

    /// `trigger`, its queue noted (see [`Self::probes`](ProcessLoop)).
    fn probed<'w, 's>(&self, trigger: Trigger<'w, 's>) -> Trigger<'w, 's> {
        if let Some(probe) = &trigger.probe {
            self.probes
                .borrow_mut()
                .push((probe.clone(), trigger.arrival.clone()));
        }
        trigger
    }

    /// Wakes the loop whenever a point cloud arrives.
    pub fn on_cloud<'s>(
        &'s self,
        subscriber: &'s CloudSubscriber,
    ) -> Result<Trigger<'s, 's>, BusError> {
        let guard = self
            .waitset
            .attach_notification(subscriber.listener())
            .map_err(Self::attach_error)?;
        Ok(Trigger::new(guard, None))
    }

    /// Wakes the loop when a process that `watch` watches dies ([`DeathWatch::dead`]).
    pub fn on_death<'s>(&'s self, watch: &'s DeathWatch) -> Result<Trigger<'s, 's>, BusError> {
        let guard = self
            .waitset
            .attach_notification(watch)
            .map_err(Self::attach_error)?;
        Ok(Trigger::new(guard, None))
    }

    /// Wakes on data, and also when no data arrived for `deadline` (see
    /// [`Wake::missed_deadline`]).
    pub fn on_data_within<'s, T: Message>(
        &'s self,
        subscriber: &'s Subscriber<T>,
        deadline: Duration,
    ) -> Result<Trigger<'s, 's>, BusError> {
        let guard = self
            .waitset
            .attach_deadline(subscriber.listener(), deadline)
            .map_err(Self::attach_error)?;
        let input = Rc::new(InputWatch {
            deadline,
            seen: Cell::new(false),
            last_data_ns: Cell::new(0),
        });
        let id = WaitSetAttachmentId::from_guard(&guard);
        self.deadlines.borrow_mut().push((id, input.clone()));
        Ok(self.probed(Trigger::new(guard, Some(input)).probing(subscriber.probe())))
    }

    /// Wakes the loop every `period`, for slow housekeeping (flushing, discovery). iceoryx2
    /// rounds these waits up to whole milliseconds, so use [`ProcessLoop::with_period`]
    /// for a cycle of a few milliseconds or less. Housekeeping has no deadline: a late
    /// tick is not an overrun (the cycle's are).
    pub fn every(&self, period: Duration) -> Result<Trigger<'_, 'static>, BusError> {
        let guard = self
            .waitset
            .attach_interval(period)
            .map_err(Self::attach_error)?;
        self.ticks.borrow_mut().push(Tick {
            id: WaitSetAttachmentId::from_guard(&guard),
            period,
        });
        Ok(Trigger::new(guard, None))
    }

    /// Waits predictively on `trigger`'s input (a stream of period `wait.period`): the loop wakes `wait.lead` before each sample is due and polls
    /// for it for at most `wait.window`, then blocks as always. Other inputs wake the
    /// loop as before. Only in realtime: a machine-time loop ignores it (lockstep has no
    /// schedule to predict), and so does `None` (event-driven). One input per loop.
    pub fn predict(
        &self,
        trigger: &Trigger<'_, '_>,
        wait: Option<PredictiveWait>,
    ) -> Result<(), BusError> {
        let Some(wait) = wait.filter(|_| !self.machine_paced) else {
            return Ok(());
        };
        let prediction = Prediction {
            arrival: trigger.arrival.clone(),
            probe: trigger.probe.clone(),
            seen_ns: Cell::new(None),
            predictor: RefCell::new(ArrivalPredictor::new(wait)),
            timer: WakeTimer::new()?,
            armed_ns: Cell::new(None),
            polling: Cell::new(None),
            stats: Cell::new(PredictionStats::default()),
        };
        self.prediction
            .set(prediction)
            .map_err(|_| BusError::Loop("a loop predicts one input only".into()))
    }

    /// What the predictive wait did so far (zeros without one).
    pub fn prediction_stats(&self) -> PredictionStats {
        self.prediction
            .get()
            .map_or_else(PredictionStats::default, |p| p.stats.get())
    }

    /// Counters so far.
    pub fn stats(&self) -> LoopStats {
        self.stats.get()
    }

    fn beat(&self, state: ProcessState) {
        let stats = self.stats.get();
        let period_ns = match &self.cycle {
            Some(timer) => timer.period().as_nanos() as u64,
            None => self
                .ticks
                .borrow()
                .first()
                .map_or(0, |tick| tick.period.as_nanos() as u64),
        };
        let heartbeat = Heartbeat {
            pid: std::process::id(),
            state,
            loop_overruns: stats.overruns,
            deadline_misses: stats.deadline_misses,
            period_ns,
            worst_late_ns: stats.worst_late_ns,
            ..Default::default()
        };
        if let Err(error) = self
            .heartbeat
            .borrow_mut()
            .publish(heartbeat, self.clock.now_ns())
        {
            tracing::warn!(%error, "heartbeat not sent");
        }
    }

    /// Counts a wake-up by `id`; true if it was a timer's (an interval or a missed
    /// deadline), not data.
    fn account(&self, id: &WaitSetAttachmentId<ipc::Service>, at_ns: u64) -> bool {
        let mut stats = self.stats.get();
        stats.wakeups += 1;
        let counted = !self.machine_paced;
        // Only a missed deadline has the deadline attachment's own id (data on it comes as
        // a notification, seen by `Wake::is`). Misses before the input's first data are
        // the input not started yet; while no data comes, a miss fires every deadline.
        for (_, input) in self.deadlines.borrow().iter().filter(|(d, _)| d == id) {
            if !input.seen.get() || !counted || input.heard_within_deadline(at_ns) {
                continue;
            }
            stats.deadline_misses += 1;
            let silence = at_ns.saturating_sub(input.last_data_ns.get());
            stats.worst_late_ns = stats.worst_late_ns.max(silence);
        }
        // Housekeeping intervals (`every`) have no deadline: a late one is no overrun.
        let tick = self.ticks.borrow().iter().any(|tick| tick.id == *id);
        stats.ticks += u64::from(tick);
        self.stats.set(stats);
        tick || self.deadlines.borrow().iter().any(|(d, _)| d == id)
    }

    /// After a timer's wake-up: a wake for every input with data waiting. Its own wake-up
    /// normally follows, but iceoryx2 0.10's event can lose it for good: a notification
    /// racing the listener's own `try_wait` can leave the listener marked notified with
    /// no datagram in its socket, and notifiers send none while it is marked, so that
    /// input would never wake the loop again (seen: a lockstep driver that stopped
    /// hearing the supervisor's leases and stopped every step after it, in about one
    /// fault-matrix set in 150 of a build that consumed wake-ups at every other receive;
    /// a receive that consumes them heals the mark, so consuming at every receive made it
    /// rare, not impossible). Receiving consumes the mark; data whose wake-up is merely on
    /// its way is taken a little early, and that wake-up finds nothing new.
    fn sweep(&self, on_wake: &mut impl FnMut(&Wake) -> Flow) -> Flow {
        for i in 0..self.probes.borrow().len() {
            let waiting = {
                let probes = self.probes.borrow();
                let (probe, arrival) = &probes[i];
                probe.has_data().then(|| arrival.clone())
            };
            let Some(arrival) = waiting else { continue };
            // Found while polling, data needs no wake-up of its own.
            if !self.queues_polled.get() {
                let mut stats = self.stats.get();
                stats.found_unwoken += 1;
                self.stats.set(stats);
            }
            if self.found(arrival, monotonic_ns(), &mut *on_wake) == Flow::Stop {
                return Flow::Stop;
            }
        }
        Flow::Continue
    }

    /// [`Self::run`] for a callback that can fail: the first error stops the loop and is
    /// returned (after the loop's last heartbeat).
    pub fn try_run<E: From<BusError>>(
        &self,
        mut on_wake: impl FnMut(&Wake) -> Result<Flow, E>,
    ) -> Result<LoopStats, E> {
        let mut failure = None;
        let stats = self.run(|wake| match on_wake(wake) {
            Ok(flow) => flow,
            Err(error) => {
                failure = Some(error);
                Flow::Stop
            }
        })?;
        match failure {
            Some(error) => Err(error),
            None => Ok(stats),
        }
    }

    /// The first probed input with data waiting.
    fn waiting(&self) -> Option<(Rc<dyn Probe>, Arrival)> {
        self.probes
            .borrow()
            .iter()
            .find(|(probe, _)| probe.has_data())
            .cloned()
    }

    /// Data a polling loop found waiting: one wake for it, and the loop polls on.
    fn take_polled(
        &self,
        (probe, arrival): (Rc<dyn Probe>, Arrival),
        on_wake: impl FnOnce(&Wake) -> Flow,
    ) -> Flow {
        let at_ns = monotonic_ns();
        let flow = self.found(arrival, at_ns, on_wake);
        // Data the callback left in its queue is no news: it keeps the loop polling only
        // as long as the last data taken does.
        if !probe.has_data() {
            self.last_event_ns.set(at_ns);
        }
        flow
    }

    /// Data found in the queue of the trigger of `arrival` at `at_ns`: one wake for it.
    fn found(&self, arrival: Arrival, at_ns: u64, on_wake: impl FnOnce(&Wake) -> Flow) -> Flow {
        let mut stats = self.stats.get();
        stats.wakeups += 1;
        self.stats.set(stats);
        in_turn(|| {
            on_wake(&Wake {
                id: None,
                polled: Some(arrival),
                at_ns,
            })
        })
    }

    /// Runs until a stop request or [`Flow::Stop`]; calls `on_wake` once per cause.
    pub fn run(&self, mut on_wake: impl FnMut(&Wake) -> Flow) -> Result<LoopStats, BusError> {
        let heartbeat = self
            .waitset
            .attach_interval(HEARTBEAT_PERIOD)
            .map_err(Self::attach_error)?;
        let cycle = match &self.cycle {
            Some(timer) => Some(
                self.waitset
                    .attach_notification(timer)
                    .map_err(Self::attach_error)?,
            ),
            None => None,
        };
        let prediction = match self.prediction.get() {
            Some(p) => Some((
                p,
                self.waitset
                    .attach_notification(&p.timer)
                    .map_err(Self::attach_error)?,
            )),
            None => None,
        };
        self.beat(ProcessState::Running);
        let mut stop = false;
        let mut idle_spins = 0u32;
        // A timer woke the loop in this round: look for inputs that lost their wake-up.
        let timer_woke = Cell::new(false);
        while !stop && !shutdown::requested() {
            let now_ns = monotonic_ns();
            let polls = prediction.is_none()
                && self.lockstep_polls
                && now_ns.saturating_sub(self.last_event_ns.get()) < LOCKSTEP_POLL_NS;
            if polls != self.queues_polled.replace(polls) {
                for (probe, _) in self.probes.borrow().iter() {
                    probe.poll_queue(polls);
                }
                // About to block, its readers off the counts of polling ones: what was
                // sent while they were on them brought no wake-up, so one more look.
                if !polls && let Some(waiting) = self.waiting() {
                    stop = self.take_polled(waiting, &mut on_wake) == Flow::Stop;
                    continue;
                }
            }
            let timeout = match &prediction {
                Some((p, _)) => p.before_wait(now_ns)?,
                None if polls => {
                    // The queues first: data found there is handled without a syscall
                    // (receiving consumes its wake-up, which lockstep needs no deadline
                    // for).
                    if let Some(waiting) = self.waiting() {
                        stop = self.take_polled(waiting, &mut on_wake) == Flow::Stop;
                        continue;
                    }
                    // SAFETY: plain syscall: lets a process with work run first.
                    unsafe { libc::sched_yield() };
                    // The WaitSet (ticks, heartbeats, deaths, inputs without a queue to
                    // look at) every few turns: each asking is a syscall or more.
                    idle_spins = idle_spins.wrapping_add(1);
                    if !self.probes.borrow().is_empty()
                        && !idle_spins.is_multiple_of(LOCKSTEP_WAITSET_EVERY)
                    {
                        continue;
                    }
                    Duration::ZERO
                }
                // A blocked polling loop looks at its queues after a short wait: the
                // readers of a polling process that was killed stay counted as polling,
                // so a sleeping reader of their channels may get no wake-up
                // ([`crate::WakeBoard`]).
                None if self.lockstep_polls => {
                    timer_woke.set(true);
                    LOCKSTEP_BLOCKED_LOOK
                }
                None => STOP_POLL,
            };
            // Polling for the predicted sample: its queue first, which the sample reaches
            // before its wake-up is sent. Found there, it is handled at once with the
            // wake-up left pending: the WaitSet sees it next (its deadline reset, the
            // callback finding nothing new).
            if let Some((p, _)) = &prediction
                && timeout.is_zero()
                && p.polling.get().is_some()
                && let Some(probe) = p.probe.as_ref().filter(|probe| probe.has_data())
            {
                let at_ns = monotonic_ns();
                self.last_event_ns.set(at_ns);
                probe.defer_wakeups(true);
                stop = self.found(p.arrival.clone(), at_ns, &mut on_wake) == Flow::Stop;
                probe.defer_wakeups(false);
                continue;
            }
            self.waitset
                .wait_and_process_once_with_timeout(
                    |id| {
                        let at_ns = monotonic_ns();
                        if let Some((p, guard)) = &prediction
                            && id.has_event_from(guard)
                        {
                            // Its expiry only ends the blocking wait: the loop polls next.
                            p.timer.expired();
                            return CallbackProgression::Continue;
                        }
                        if id.has_event_from(&heartbeat) {
                            self.beat(ProcessState::Running);
                            timer_woke.set(true);
                            return CallbackProgression::Continue;
                        }
                        let wake = match (&cycle, &self.cycle) {
                            (Some(guard), Some(timer)) if id.has_event_from(guard) => {
                                let periods = timer.expirations();
                                if periods == 0 {
                                    return CallbackProgression::Continue;
                                }
                                timer_woke.set(true);
                                let mut stats = self.stats.get();
                                stats.wakeups += 1;
                                stats.ticks += 1;
                                if !self.machine_paced && periods > 1 {
                                    stats.overruns += periods - 1;
                                    // At least this late: the periods that passed unseen.
                                    let late = (periods - 1) * timer.period().as_nanos() as u64;
                                    stats.worst_late_ns = stats.worst_late_ns.max(late);
                                }
                                self.stats.set(stats);
                                Wake {
                                    id: None,
                                    polled: None,
                                    at_ns,
                                }
                            }
                            _ => {
                                // Data (not the loop's own ticks) keeps a lockstep loop polling.
                                self.last_event_ns.set(at_ns);
                                // Polled readers consume wake-ups only now and then; one
                                // the WaitSet reported is taken, or it would be reported
                                // (and keep the loop polling) at every look.
                                if self.queues_polled.get() {
                                    for (probe, _) in self.probes.borrow().iter() {
                                        probe.consume_wakeups();
                                    }
                                }
                                if self.account(&id, at_ns) {
                                    timer_woke.set(true);
                                }
                                Wake {
                                    id: Some(id),
                                    polled: None,
                                    at_ns,
                                }
                            }
                        };
                        if in_turn(|| on_wake(&wake)) == Flow::Stop {
                            stop = true;
                            return CallbackProgression::Stop;
                        }
                        CallbackProgression::Continue
                    },
                    timeout,
                )
                .map_err(|e| BusError::Loop(format!("{e:?}")))?;
            if timer_woke.take() && !stop {
                stop = self.sweep(&mut on_wake) == Flow::Stop;
            }
        }
        self.beat(ProcessState::Stopping);
        let stats = self.stats.get();
        let skipped = self.wakeups_skipped.load(Ordering::Relaxed);
        if skipped > 0 {
            tracing::info!(
                wakeups_skipped = skipped,
                "messages sent without a wake-up: every reader was polling"
            );
        }
        if stats.found_unwoken > 0 {
            tracing::info!(
                found_unwoken = stats.found_unwoken,
                "inputs found waiting at a timer's wake-up, not by their own"
            );
        }
        Ok(stats)
    }
}
