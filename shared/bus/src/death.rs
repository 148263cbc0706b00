//! Process death as an event (Linux pidfd): the supervisor learns that a critical process
//! died when the kernel says so, not at its next poll of the pids.
//!
//! A pidfd becomes readable when its process exits (a zombie not yet reaped by its parent
//! counts as exited). The pidfds of the watched processes sit in one epoll set of their
//! own, and that epoll fd — itself readable while any of them is — is what the
//! [`ProcessLoop`](crate::ProcessLoop) waits on ([`ProcessLoop::on_death`](crate::ProcessLoop::on_death)). So processes can be added while the loop runs, and one
//! attachment serves them all.

use std::cell::RefCell;

use iceoryx2::prelude::{FileDescriptor, FileDescriptorBased, SynchronousMultiplexing};

use crate::BusError;

/// The processes being watched for death.
#[derive(Debug)]
pub struct DeathWatch {
    epoll: FileDescriptor,
    /// Watched (key, pid, pidfd). The key is the caller's (e.g. the index of a critical
    /// process); it is the epoll event's data. No pidfd: the process was gone already.
    watched: RefCell<Vec<(u64, u32, Option<FileDescriptor>)>>,
}

impl FileDescriptorBased for DeathWatch {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.epoll
    }
}

impl SynchronousMultiplexing for DeathWatch {}

fn os_error(what: &str) -> BusError {
    BusError::Loop(format!("{what}: {}", std::io::Error::last_os_error()))
}

impl DeathWatch {
    /// An empty watch.
    pub fn new() -> Result<Self, BusError> {
        // SAFETY: plain syscall; the result is checked.
        let raw = unsafe { libc::epoll_create1(libc::EPOLL_CLOEXEC) };
        let epoll = FileDescriptor::new(raw).ok_or_else(|| os_error("epoll_create1"))?;
        Ok(Self {
            epoll,
            watched: RefCell::new(Vec::new()),
        })
    }

    /// Watches `pid` under `key`, replacing what `key` watched before. A pid that is
    /// already gone is reported by the next [`Self::dead`].
    pub fn watch(&self, key: u64, pid: u32) -> Result<(), BusError> {
        if self
            .watched
            .borrow()
            .iter()
            .any(|&(k, p, _)| k == key && p == pid)
        {
            return Ok(());
        }
        self.forget(key);
        let raw_pid = libc::pid_t::try_from(pid)
            .map_err(|_| BusError::Loop(format!("pid {pid} out of range")))?;
        // SAFETY: pidfd_open(pid, 0) takes two integers and returns a new fd or -1.
        let raw = unsafe { libc::syscall(libc::SYS_pidfd_open, raw_pid, 0) };
        let Some(pidfd) = i32::try_from(raw).ok().and_then(FileDescriptor::new) else {
            // ESRCH: the process is already gone. Report it like any other death.
            if std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH) {
                self.watched.borrow_mut().push((key, pid, None));
                return Ok(());
            }
            return Err(os_error(&format!("pidfd_open({pid})")));
        };
        self.add(key, &pidfd)?;
        self.watched.borrow_mut().push((key, pid, Some(pidfd)));
        Ok(())
    }

    fn add(&self, key: u64, fd: &FileDescriptor) -> Result<(), BusError> {
        let mut event = libc::epoll_event {
            events: libc::EPOLLIN as u32,
            u64: key,
        };
        // SAFETY: both fds are open and owned by us; `event` is valid for the call.
        let rc = unsafe {
            libc::epoll_ctl(
                self.epoll.native_handle(),
                libc::EPOLL_CTL_ADD,
                fd.native_handle(),
                &mut event,
            )
        };
        if rc != 0 {
            return Err(os_error("epoll_ctl(ADD)"));
        }
        Ok(())
    }

    /// Stops watching `key` (closing its pidfd removes it from the epoll set).
    pub fn forget(&self, key: u64) {
        self.watched.borrow_mut().retain(|(k, _, _)| *k != key);
    }

    /// The keys and pids of watched processes that have died since they were watched;
    /// they are no longer watched. Does not block.
    pub fn dead(&self) -> Vec<(u64, u32)> {
        let mut events = [libc::epoll_event { events: 0, u64: 0 }; 16];
        let mut dead = Vec::new();
        // Gone before they could be watched.
        dead.extend(
            self.watched
                .borrow()
                .iter()
                .filter(|(_, _, fd)| fd.is_none())
                .map(|&(k, p, _)| (k, p)),
        );
        loop {
            // SAFETY: `events` is a valid buffer of its length; timeout 0 never blocks.
            let n = unsafe {
                libc::epoll_wait(
                    self.epoll.native_handle(),
                    events.as_mut_ptr(),
                    events.len() as i32,
                    0,
                )
            };
            let Ok(n) = usize::try_from(n) else { break };
            for event in &events[..n] {
                let key = event.u64;
                if let Some(&(k, p, _)) = self.watched.borrow().iter().find(|(k, _, _)| *k == key) {
                    dead.push((k, p));
                }
                // Level-triggered: a dead pidfd stays readable until it is closed.
                self.forget(key);
            }
            if n < events.len() {
                break;
            }
        }
        for &(key, _) in &dead {
            self.forget(key);
        }
        dead
    }

    /// The pids being watched, with their keys.
    pub fn watched(&self) -> Vec<(u64, u32)> {
        self.watched
            .borrow()
            .iter()
            .map(|&(k, p, _)| (k, p))
            .collect()
    }
}

/// The executable of `pid` (for a log of who asked for something), or why it is unknown.
pub fn executable(pid: u32) -> String {
    if pid == 0 {
        return "(no pid given)".into();
    }
    std::fs::read_link(format!("/proc/{pid}/exe")).map_or_else(
        |e| format!("(unknown: {e})"),
        |path| path.display().to_string(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;
    use std::time::{Duration, Instant};

    fn wait_dead(watch: &DeathWatch, within: Duration) -> Vec<(u64, u32)> {
        let start = Instant::now();
        loop {
            let dead = watch.dead();
            if !dead.is_empty() || start.elapsed() > within {
                return dead;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    #[test]
    fn an_executable_is_named_or_says_why_not() {
        let me = executable(std::process::id());
        assert!(me.contains("exc_bus"), "{me}");
        assert_eq!(executable(0), "(no pid given)");
        assert!(executable(u32::MAX).starts_with("(unknown: "));
    }

    #[test]
    fn a_killed_process_is_reported_once_by_key() {
        let mut child = Command::new("sleep").arg("30").spawn().unwrap();
        let mut other = Command::new("sleep").arg("30").spawn().unwrap();
        let watch = DeathWatch::new().unwrap();
        watch.watch(3, child.id()).unwrap();
        watch.watch(4, other.id()).unwrap();
        assert!(watch.dead().is_empty());
        child.kill().unwrap();
        // Not reaped yet: a zombie is dead too.
        assert_eq!(
            wait_dead(&watch, Duration::from_secs(5)),
            vec![(3, child.id())]
        );
        assert!(watch.dead().is_empty(), "reported once");
        assert_eq!(watch.watched(), vec![(4, other.id())]);
        child.wait().unwrap();
        other.kill().unwrap();
        other.wait().unwrap();
        assert_eq!(
            wait_dead(&watch, Duration::from_secs(5)),
            vec![(4, other.id())]
        );
    }

    #[test]
    fn a_pid_already_gone_is_reported_and_rewatching_replaces() {
        let mut child = Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        let watch = DeathWatch::new().unwrap();
        watch.watch(1, pid).unwrap();
        assert_eq!(watch.dead(), vec![(1, pid)]);
        // A new pid under the same key replaces the old one.
        let mut a = Command::new("sleep").arg("30").spawn().unwrap();
        let mut b = Command::new("sleep").arg("30").spawn().unwrap();
        watch.watch(1, a.id()).unwrap();
        watch.watch(1, b.id()).unwrap();
        a.kill().unwrap();
        a.wait().unwrap();
        std::thread::sleep(Duration::from_millis(20));
        assert!(watch.dead().is_empty(), "the replaced pid is not watched");
        b.kill().unwrap();
        b.wait().unwrap();
        assert_eq!(wait_dead(&watch, Duration::from_secs(5)), vec![(1, b.id())]);
    }
}
