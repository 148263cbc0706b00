//! A periodic kernel timer (Linux timerfd) that a WaitSet can wait on.
//!
//! iceoryx2's WaitSet intervals ride on epoll's timeout, which Linux takes in whole
//! milliseconds: iceoryx2 rounds every wait *up* to the next millisecond, so a 1 ms
//! interval ticks every ≈ 1.07 ms here (≈ 935 Hz, measured). A timerfd expires on the
//! nanosecond schedule it was given, wakes the same epoll, and reports how many periods
//! passed since it was last read — which is exactly the overrun count.

use std::time::Duration;

use iceoryx2::prelude::{FileDescriptor, FileDescriptorBased, SynchronousMultiplexing};

use crate::BusError;

/// A periodic CLOCK_MONOTONIC timer on a fixed absolute schedule (no drift).
#[derive(Debug)]
pub struct PeriodicTimer {
    fd: FileDescriptor,
    period: Duration,
}

impl FileDescriptorBased for PeriodicTimer {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for PeriodicTimer {}

fn timespec(duration: Duration) -> libc::timespec {
    libc::timespec {
        tv_sec: duration.as_secs() as libc::time_t,
        tv_nsec: duration.subsec_nanos() as libc::c_long,
    }
}

fn timerfd() -> Result<FileDescriptor, BusError> {
    // SAFETY: plain syscall; the result is checked.
    let raw = unsafe {
        libc::timerfd_create(
            libc::CLOCK_MONOTONIC,
            libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
        )
    };
    FileDescriptor::new(raw).ok_or_else(|| {
        BusError::Loop(format!(
            "timerfd_create: {}",
            std::io::Error::last_os_error()
        ))
    })
}

/// Sets `fd`'s timer (`flags` 0: relative, or `TFD_TIMER_ABSTIME`).
fn settime(fd: &FileDescriptor, flags: i32, spec: &libc::itimerspec) -> Result<(), BusError> {
    // SAFETY: `fd` is a timerfd we own; `spec` is valid.
    let rc =
        unsafe { libc::timerfd_settime(fd.native_handle(), flags, spec, std::ptr::null_mut()) };
    if rc != 0 {
        return Err(BusError::Loop(format!(
            "timerfd_settime: {}",
            std::io::Error::last_os_error()
        )));
    }
    Ok(())
}

/// Expirations since the last read of `fd` (0 if none: a spurious wake-up).
fn expirations(fd: &FileDescriptor) -> u64 {
    let mut count = 0u64;
    // SAFETY: reading 8 bytes from our own non-blocking timerfd into a u64.
    let n = unsafe {
        libc::read(
            fd.native_handle(),
            (&mut count as *mut u64).cast(),
            std::mem::size_of::<u64>(),
        )
    };
    if n == std::mem::size_of::<u64>() as isize {
        count
    } else {
        0
    }
}

impl PeriodicTimer {
    /// A timer that first expires one `period` from now, then every `period`.
    pub fn new(period: Duration) -> Result<Self, BusError> {
        if period.is_zero() {
            return Err(BusError::Loop("a timer period must be positive".into()));
        }
        let fd = timerfd()?;
        let spec = libc::itimerspec {
            it_interval: timespec(period),
            it_value: timespec(period),
        };
        settime(&fd, 0, &spec)?;
        Ok(Self { fd, period })
    }

    /// The period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Periods elapsed since the last call (0 if none: a spurious wake-up).
    pub fn expirations(&self) -> u64 {
        expirations(&self.fd)
    }
}

/// A one-shot CLOCK_MONOTONIC timer set to absolute times (the predictive wait's wake).
#[derive(Debug)]
pub struct WakeTimer {
    fd: FileDescriptor,
}

impl FileDescriptorBased for WakeTimer {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for WakeTimer {}

impl WakeTimer {
    /// A timer not set.
    pub fn new() -> Result<Self, BusError> {
        Ok(Self { fd: timerfd()? })
    }

    /// Expires once at CLOCK_MONOTONIC `at_ns` (at once if it has passed), replacing any
    /// earlier setting.
    pub fn set_at_ns(&self, at_ns: u64) -> Result<(), BusError> {
        let spec = libc::itimerspec {
            it_interval: timespec(Duration::ZERO),
            // A zero it_value disarms: the earliest absolute time is 1 ns.
            it_value: timespec(Duration::from_nanos(at_ns.max(1))),
        };
        settime(&self.fd, libc::TFD_TIMER_ABSTIME, &spec)
    }

    /// Consumes an expiry; true if there was one.
    pub fn expired(&self) -> bool {
        expirations(&self.fd) > 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_elapsed_periods() {
        let start = std::time::Instant::now();
        let timer = PeriodicTimer::new(Duration::from_millis(2)).unwrap();
        assert_eq!(timer.expirations(), 0);
        std::thread::sleep(Duration::from_millis(21));
        let n = timer.expirations();
        // However long the sleep really took, every whole period since the start counts.
        let periods = start.elapsed().as_secs_f64() / 2e-3;
        assert!(
            (n as f64 - periods).abs() <= 1.0,
            "{n} expirations in {periods:.2} periods"
        );
        assert!(PeriodicTimer::new(Duration::ZERO).is_err());
    }

    #[test]
    fn a_wake_timer_expires_once_at_its_time() {
        let timer = WakeTimer::new().unwrap();
        assert!(!timer.expired(), "not set");
        timer.set_at_ns(crate::monotonic_ns() + 2_000_000).unwrap();
        assert!(!timer.expired());
        std::thread::sleep(Duration::from_millis(4));
        assert!(timer.expired());
        assert!(!timer.expired(), "one shot");
        timer.set_at_ns(1).unwrap();
        assert!(timer.expired(), "a time in the past expires at once");
    }
}
