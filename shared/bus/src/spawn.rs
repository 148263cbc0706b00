//! Children that hold only their own bus.
//!
//! iceoryx2 0.10 opens its files and sockets without `O_CLOEXEC`, so a process started by
//! one that has a [`Bus`](crate::Bus) open inherits every descriptor of it: the parent's
//! node monitor, its ports' shared memory, its listeners' sockets. A child then keeps those
//! alive after the parent is gone (a dead launcher's listener socket still takes
//! datagrams, its shared memory stays mapped). Every place that starts a process of the
//! set goes through [`without_inherited_fds`].

use std::os::unix::process::CommandExt;
use std::process::Command;

/// Makes `command`'s child close, at its `exec`, every descriptor above stdin, stdout and
/// stderr (which `Command` sets up before this runs).
pub fn without_inherited_fds(command: &mut Command) -> &mut Command {
    // SAFETY: the closure only makes raw syscalls (close_range, getrlimit, fcntl), all
    // async-signal-safe, and allocates nothing.
    unsafe {
        command.pre_exec(|| {
            // Marks them close-on-exec rather than closing them: std's own pipe that reports
            // a failed exec back to the parent must stay open until the exec.
            if libc::close_range(
                3,
                libc::c_uint::MAX,
                libc::CLOSE_RANGE_CLOEXEC as libc::c_int,
            ) == 0
            {
                return Ok(());
            }
            // Kernels before 5.11: each descriptor up to the limit in turn.
            let mut limit = libc::rlimit {
                rlim_cur: 0,
                rlim_max: 0,
            };
            let last = if libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) == 0 {
                limit.rlim_cur.min(65_536) as libc::c_int
            } else {
                1024
            };
            for fd in 3..last {
                let flags = libc::fcntl(fd, libc::F_GETFD);
                if flags >= 0 {
                    libc::fcntl(fd, libc::F_SETFD, flags | libc::FD_CLOEXEC);
                }
            }
            Ok(())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whether a child `sh` still holds `fd` (started through the helper if `isolate`).
    fn child_holds(fd: libc::c_int, isolate: bool) -> bool {
        let mut command = Command::new("sh");
        command.args(["-c", &format!("[ -e /proc/self/fd/{fd} ]")]);
        if isolate {
            without_inherited_fds(&mut command);
        }
        command.status().expect("sh runs").success()
    }

    #[test]
    fn a_child_does_not_inherit_a_descriptor_opened_without_cloexec() {
        // SAFETY: dup of our own stderr; closed below.
        let fd = unsafe { libc::dup(2) };
        assert!(fd > 2);
        let plain = child_holds(fd, false);
        let isolated = child_holds(fd, true);
        // SAFETY: the descriptor dup'ed above.
        unsafe { libc::close(fd) };
        assert!(
            plain,
            "without the helper the child holds fd {fd} (the test's premise)"
        );
        assert!(!isolated, "with it the child does not");
    }

    #[test]
    fn a_child_keeps_its_standard_streams() {
        let output =
            without_inherited_fds(Command::new("sh").args(["-c", "echo out; echo err >&2"]))
                .output()
                .expect("sh runs");
        assert_eq!(output.stdout, b"out\n");
        assert_eq!(output.stderr, b"err\n");
    }

    #[test]
    fn a_missing_program_is_still_reported_as_such() {
        let error = without_inherited_fds(&mut Command::new("/nonexistent/exc-no-such-binary"))
            .spawn()
            .expect_err("there is no such program");
        assert_eq!(error.kind(), std::io::ErrorKind::NotFound);
    }
}
