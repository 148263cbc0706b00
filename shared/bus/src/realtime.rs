//! Real-time scheduling for the 1 kHz processes (controller, sensor driver, supervisor,
//! simulator) when the operating system permits it: `SCHED_FIFO` at a fixed priority and
//! all memory locked, so that other work on the computer does not delay the loop (an
//! ordinary process waits behind every CPU hog; a FIFO one preempts them).
//!
//! Chosen by [`RT_ENV`]: `fifo:PRIORITY` (1..=99; the default is `fifo:40`) or `off`.
//! It needs `CAP_SYS_NICE` (or an `rtprio` limit, `ulimit -r`) and, for the lock, a
//! `memlock` limit of at least 1 GiB or none (`ulimit -l`); without them the process runs as an ordinary one
//! and says so once. Only in realtime: in lockstep the set is the only work and its
//! results do not depend on scheduling.

/// The environment variable that chooses real-time scheduling (`exc run --no-rt` sets it
/// to `off` for its processes).
pub const RT_ENV: &str = "EXC_RT";

/// The FIFO priority asked for by default: above ordinary work, below the kernel's own
/// threaded interrupts (50) so that CAN and timer interrupts are not delayed.
pub const DEFAULT_PRIORITY: i32 = 40;

/// What was asked for and what was granted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Scheduling {
    /// Real-time scheduling was not asked for (`EXC_RT=off`, or lockstep).
    Off,
    /// `SCHED_FIFO` at this priority, and whether memory is locked.
    Fifo {
        /// The priority granted.
        priority: i32,
        /// Whether `mlockall` succeeded.
        memory_locked: bool,
    },
    /// Asked for but refused: the process runs as an ordinary one.
    Refused(String),
}

/// The setting in `text` (the value of [`RT_ENV`]): `Ok(None)` for off.
pub fn parse(text: &str) -> Result<Option<i32>, String> {
    match text.trim() {
        "off" | "0" | "" => Ok(None),
        other => {
            let priority = other
                .strip_prefix("fifo:")
                .and_then(|p| p.parse::<i32>().ok())
                .filter(|p| (1..=99).contains(p))
                .ok_or_else(|| format!("{RT_ENV}={other}: expected off or fifo:1..=99"))?;
            Ok(Some(priority))
        }
    }
}

/// Asks for real-time scheduling as [`RT_ENV`] says (default `fifo:40`), for a process
/// on the realtime clock; logs the outcome and returns it. A bad setting is an error.
pub fn request(realtime_clock: bool) -> Result<Scheduling, String> {
    if !realtime_clock {
        return Ok(Scheduling::Off);
    }
    let setting = std::env::var(RT_ENV).unwrap_or_else(|_| format!("fifo:{DEFAULT_PRIORITY}"));
    let Some(priority) = parse(&setting)? else {
        return Ok(Scheduling::Off);
    };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pid 0 is this process; `param` is a valid sched_param.
    let result = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    let outcome = if result != 0 {
        Scheduling::Refused(format!(
            "SCHED_FIFO {priority}: {} (needs CAP_SYS_NICE or an rtprio limit)",
            std::io::Error::last_os_error()
        ))
    } else {
        // Future allocations fail once a locked process passes its memlock limit: lock
        // only without a limit that could be reached (or one of a gigabyte and more).
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: `limit` is a valid rlimit to fill.
        let known = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut limit) } == 0;
        let roomy = known && (limit.rlim_cur == libc::RLIM_INFINITY || limit.rlim_cur >= 1 << 30);
        // SAFETY: mlockall has no memory-safety preconditions.
        let locked = roomy && unsafe { libc::mlockall(libc::MCL_CURRENT) } == 0;
        Scheduling::Fifo {
            priority,
            memory_locked: locked,
        }
    };
    match &outcome {
        Scheduling::Fifo {
            priority,
            memory_locked,
        } => tracing::info!(priority, memory_locked, "real-time scheduling (SCHED_FIFO)"),
        Scheduling::Refused(why) => {
            tracing::warn!("no real-time scheduling, running as an ordinary process: {why}")
        }
        Scheduling::Off => {}
    }
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_parse_and_bad_ones_are_refused() {
        assert_eq!(parse("off"), Ok(None));
        assert_eq!(parse("fifo:40"), Ok(Some(40)));
        for bad in ["fifo:0", "fifo:100", "fifo:x", "rr:10", "on"] {
            assert!(parse(bad).unwrap_err().contains(RT_ENV), "{bad}");
        }
        assert_eq!(request(false), Ok(Scheduling::Off));
    }
}
