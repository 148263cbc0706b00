//! The run's clock (DESIGN §2: two clocks, one code path).

use std::cell::Cell;
use std::str::FromStr;

/// Source of message stamps. Only processes hold one; components get stamps passed in.
pub trait Clock {
    /// Current time of the run, in nanoseconds.
    fn now_ns(&self) -> u64;

    /// True if this is machine time (lockstep): the machine waits for the processes, so
    /// wall-clock lateness is no miss ([`crate::ProcessLoop`] counts none).
    fn is_machine_time(&self) -> bool {
        false
    }
}

/// Wall-clock time: CLOCK_MONOTONIC, which every process on the machine shares, so stamps
/// from different processes compare directly.
#[derive(Debug, Clone, Copy, Default)]
pub struct RealtimeClock;

impl Clock for RealtimeClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }
}

/// Simulated time: it is whatever the latest simulator step said, and it only moves
/// forward. A lockstep process sets it from the stamp of the input that drives it.
#[derive(Debug, Default)]
pub struct LockstepClock {
    now_ns: Cell<u64>,
}

impl LockstepClock {
    /// A clock at time zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves the clock to `stamp_ns`; an older stamp leaves it where it is.
    pub fn advance_to(&self, stamp_ns: u64) {
        if stamp_ns > self.now_ns.get() {
            self.now_ns.set(stamp_ns);
        }
    }
}

impl Clock for LockstepClock {
    fn now_ns(&self) -> u64 {
        self.now_ns.get()
    }

    fn is_machine_time(&self) -> bool {
        true
    }
}

/// A process's clock for the run's [`ClockMode`]: CLOCK_MONOTONIC in realtime, the
/// simulator's steps in lockstep. What every process main picks from its `--clock`.
#[derive(Debug, Default)]
pub struct RunClock {
    mode: ClockMode,
    lockstep: LockstepClock,
}

impl RunClock {
    /// The clock of `mode`, at time zero in lockstep.
    pub fn new(mode: ClockMode) -> Self {
        Self {
            mode,
            lockstep: LockstepClock::new(),
        }
    }

    /// The clock of `mode` for this process, which asks for real-time scheduling on the
    /// realtime clock ([`crate::realtime::request`]); a bad scheduling setting is an error.
    pub fn start(mode: ClockMode) -> Result<Self, crate::BusError> {
        crate::realtime::request(mode == ClockMode::Realtime)
            .map_err(crate::BusError::Scheduling)?;
        Ok(Self::new(mode))
    }

    /// True in lockstep.
    pub fn is_lockstep(&self) -> bool {
        self.mode == ClockMode::Lockstep
    }

    /// The mode.
    pub fn mode(&self) -> ClockMode {
        self.mode
    }

    /// In lockstep, moves machine time to `stamp_ns` (never back); nothing in realtime.
    pub fn advance_to(&self, stamp_ns: u64) {
        if self.is_lockstep() {
            self.lockstep.advance_to(stamp_ns);
        }
    }
}

impl Clock for RunClock {
    fn now_ns(&self) -> u64 {
        match self.mode {
            ClockMode::Realtime => monotonic_ns(),
            ClockMode::Lockstep => self.lockstep.now_ns(),
        }
    }

    fn is_machine_time(&self) -> bool {
        self.is_lockstep()
    }
}

/// Which clock a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ClockMode {
    /// The simulator (or the machine) paces at 1 kHz of wall-clock time.
    #[default]
    Realtime,
    /// The simulator steps when the controller's command for the step has arrived.
    Lockstep,
}

impl FromStr for ClockMode {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text {
            "realtime" => Ok(Self::Realtime),
            "lockstep" => Ok(Self::Lockstep),
            other => Err(format!(
                "unknown clock {other:?}: expected \"realtime\" or \"lockstep\""
            )),
        }
    }
}

/// CLOCK_MONOTONIC in nanoseconds.
pub fn monotonic_ns() -> u64 {
    let mut now = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `now` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut now) };
    now.tv_sec as u64 * 1_000_000_000 + now.tv_nsec as u64
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute, so lateness does not
/// accumulate over a periodic loop). Returns at once if the deadline has passed.
pub fn sleep_until_ns(deadline_ns: u64) {
    let deadline = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `deadline` is a valid timespec; the remainder pointer may be null with
        // TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &deadline,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lockstep_clock_only_moves_forward() {
        let clock = LockstepClock::new();
        assert_eq!(clock.now_ns(), 0);
        clock.advance_to(5_000_000);
        clock.advance_to(4_000_000);
        assert_eq!(clock.now_ns(), 5_000_000);
    }

    #[test]
    fn realtime_clock_is_monotonic_and_sleep_reaches_deadline() {
        let a = RealtimeClock.now_ns();
        let deadline = a + 2_000_000;
        sleep_until_ns(deadline);
        let b = RealtimeClock.now_ns();
        assert!(b >= deadline, "woke {} ns early", deadline - b);
    }

    #[test]
    fn clock_mode_parses_and_names_bad_input() {
        assert_eq!("lockstep".parse::<ClockMode>(), Ok(ClockMode::Lockstep));
        let error = "fast".parse::<ClockMode>().unwrap_err();
        assert!(error.contains("\"fast\""), "{error}");
    }
}

#[cfg(test)]
mod run_clock_tests {
    use super::*;

    #[test]
    fn a_run_clock_follows_its_mode() {
        let lockstep = RunClock::new(ClockMode::Lockstep);
        lockstep.advance_to(5_000);
        lockstep.advance_to(4_000);
        assert_eq!(lockstep.now_ns(), 5_000);
        let realtime = RunClock::new(ClockMode::Realtime);
        realtime.advance_to(5_000);
        assert!(realtime.now_ns() > 5_000, "CLOCK_MONOTONIC, not the stamp");
        assert!(!realtime.is_lockstep() && lockstep.is_lockstep());
    }
}
