//! Stop requests: SIGINT, SIGTERM and SIGHUP set one process-wide flag and remember the
//! first signal (so a command can exit 130 / 143 / 129 and say what stopped it).
//! iceoryx2's own signal handling is disabled on every node and WaitSet.
//!
//! The handler only stores two atomics (async-signal-safe); the loops poll
//! [`requested`] at least every 50 ms.

use std::sync::Once;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

use crate::BusError;

static REQUESTED: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);
static INSTALL: Once = Once::new();

extern "C" fn on_signal(signal: libc::c_int) {
    let _ = SIGNAL.compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst);
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Installs the handler once; later calls do nothing.
pub fn install() -> Result<(), BusError> {
    let mut result = Ok(());
    INSTALL.call_once(|| {
        for signal in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            // SAFETY: a zeroed sigaction is valid; the handler only touches atomics, and
            // sigaction is given valid pointers.
            let failed = unsafe {
                let mut action: libc::sigaction = std::mem::zeroed();
                action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
                action.sa_flags = libc::SA_RESTART;
                libc::sigemptyset(&mut action.sa_mask);
                libc::sigaction(signal, &action, std::ptr::null_mut()) != 0
            };
            if failed {
                result = Err(BusError::Signal(format!(
                    "cannot handle signal {signal}: {}",
                    std::io::Error::last_os_error()
                )));
                return;
            }
        }
    });
    result
}

/// True once a stop was requested.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// The first stop signal received (`libc::SIGINT`, …), if a signal asked for the stop.
pub fn signal() -> Option<i32> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        signal => Some(signal),
    }
}

/// The exit code of a command stopped by a signal: 128 + its number (130 for SIGINT,
/// 143 for SIGTERM), as shells report it.
pub fn exit_code() -> Option<u8> {
    signal().and_then(|s| u8::try_from(128 + s).ok())
}

/// The signal's name for messages ("SIGTERM").
pub fn signal_name() -> Option<&'static str> {
    signal().map(|s| match s {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        libc::SIGHUP => "SIGHUP",
        _ => "a signal",
    })
}

/// Requests a stop from inside the process (as a signal would).
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signal_is_remembered_with_its_exit_code() {
        install().unwrap();
        // SAFETY: raising a handled signal in this process.
        unsafe { libc::raise(libc::SIGHUP) };
        assert!(requested());
        assert_eq!(signal(), Some(libc::SIGHUP));
        assert_eq!(exit_code(), Some(129));
        assert_eq!(signal_name(), Some("SIGHUP"));
    }
}
