//! The iceoryx2 layer of exc: what every process uses to talk to the others.
//!
//! * [`Bus`] — one iceoryx2 node per process, with signal handling left to us
//!   ([`shutdown`]), dead-node cleanup at start, and every service opened with the same
//!   explicit settings (subscriber buffers sized to one second of the channel's rate, so a
//!   stalled reader loses nothing for a second and then *counts* what it lost).
//! * [`Publisher`] / [`Subscriber`] — typed ports for the contract's [`Channel`]s; the
//!   publisher stamps the [`Header`] and wakes listeners through a companion event service,
//!   the subscriber counts sequence gaps per source.
//! * [`ProcessLoop`] — a WaitSet loop (notification, deadline, interval) that sleeps until
//!   something happens, counts overruns and missed deadlines, publishes the process's
//!   heartbeat and stops on SIGINT/SIGTERM. No unbounded polling: a bounded predictive
//!   wait on one 1 kHz input when asked for ([`PredictiveWait`], [`ArrivalPredictor`]),
//!   and, opt-in, polling between the steps of a lockstep set that is the machine's only work
//!   ([`LOCKSTEP_POLL_ENV`]). Its cycle period runs on a kernel timer
//!   ([`PeriodicTimer`]), because iceoryx2 intervals have millisecond resolution.
//! * [`WakeBoard`] — in a polling lockstep set, per channel, how many readers poll: a
//!   publisher skips the wake-up while all of them do.
//! * [`DeathWatch`] — critical processes' deaths as a WaitSet event (pidfd).
//! * [`without_inherited_fds`] — children start without their parent's iceoryx2 files.
//! * [`Clock`] — `realtime` (CLOCK_MONOTONIC, shared by every process on the machine) or
//!   `lockstep` (time is what the simulator's step says it is). Components never read a
//!   clock; processes pass them stamps.
//!
//! It holds no control logic: the components live in their own crates and never import
//! this one (DESIGN §2).
//!
//! ```no_run
//! use exc_bus::{Bus, Flow, ProcessLoop, RealtimeClock};
//! use exc_messages::{channels, MachineState};
//! # fn main() -> Result<(), exc_bus::BusError> {
//! let bus = Bus::open("example")?;
//! let clock = RealtimeClock;
//! let mut publisher = bus.publisher(&channels::MACHINE_STATE)?;
//! let process = ProcessLoop::new(&bus, &clock)?.with_period(std::time::Duration::from_millis(1))?;
//! process.run(|wake| {
//!     if wake.is_tick() {
//!         let _ = publisher.publish(MachineState::default(), clock_now(&clock));
//!     }
//!     Flow::Continue
//! })?;
//! # Ok(()) }
//! # fn clock_now(c: &dyn exc_bus::Clock) -> u64 { c.now_ns() }
//! ```

mod any;
mod clock;
mod death;
mod error;
pub mod logging;
mod node;
mod predict;
mod pubsub;
pub mod realtime;
mod run;
pub mod shutdown;
mod spawn;
mod timer;
mod wake;

pub use any::{AnySubscriber, LiveService, drain_all};
pub use clock::{
    Clock, ClockMode, LockstepClock, RealtimeClock, RunClock, monotonic_ns, sleep_until_ns,
};
pub use death::{DeathWatch, executable};
pub use error::BusError;
pub use node::{Bus, PROCESS_NAME_ENV, ROOT_ENV, Replay};
pub use predict::{ArrivalPredictor, PlannedWake, PredictionStats, PredictiveWait};
pub use pubsub::{CloudPublisher, CloudSubscriber, Publisher, SeqTracker, Subscriber};
pub use run::{Flow, LOCKSTEP_POLL_ENV, LoopStats, ProcessLoop, Trigger, Wake, lockstep_polling};
pub use spawn::without_inherited_fds;
pub use timer::{PeriodicTimer, WakeTimer};
pub use wake::{WakeBoard, WakeCount};

pub use exc_messages::channels::{Channel, ServicePrefix};
pub use exc_messages::{ErasedMessage, Header, Message, Sample};
