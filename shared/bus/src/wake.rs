//! Wake-ups only for readers that may sleep: a count, per channel, of the subscribers
//! whose loop is polling their queue, kept in a small file shared by a polling lockstep
//! set.
//!
//! A publisher's wake-up (an iceoryx2 notification) is a syscall for it and one or two for
//! each reader that takes it. A polling lockstep loop ([`crate::LOCKSTEP_POLL_ENV`])
//! looks at its queues itself, so while it polls it needs none: it puts its subscribers
//! on their channels' counts, and a publisher skips the wake-up while every listener of
//! the channel (iceoryx2's own count of them) is on it. Before it blocks, the loop takes
//! them off and looks at its queues once more (an event count): either the publisher saw
//! the lower count, or the reader sees the message — the sample is in its queue before
//! the publisher reads the count, and the count is lowered before the reader looks (both
//! fenced, sequentially consistent).
//!
//! A reader that is not on a board (the launcher, the recorder, a tool started by hand,
//! any realtime loop) is a listener never counted as polling, so its channel's messages
//! always wake. A polling process killed leaves its readers counted: once its listeners
//! are cleaned up (the next bus opened under the prefix) the count would be too high and
//! a sleeping reader could miss wake-ups, so the launcher clears the board when a process
//! of its set dies ([`WakeBoard::clear`]; a count too low only costs wake-ups), and a
//! blocked polling loop still looks at its queues every few milliseconds
//! ([`crate::ProcessLoop`]). The board is opened only when [`crate::LOCKSTEP_POLL_ENV`]
//! is `on`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering, fence};

use exc_messages::channels::{self, ServicePrefix};

use crate::BusError;

/// Bytes between two counters: one cache line each, so a reader's count and a
/// publisher's look at a neighbour's do not share a line.
const STRIDE: usize = 64;
/// Counters on a board: room for every channel of the contract.
const SLOTS: usize = 64;
const SIZE: usize = STRIDE * SLOTS;

/// The polling readers' counts of one process set (one service prefix), mapped from its file.
pub struct WakeBoard {
    map: memmap2::MmapMut,
    path: PathBuf,
}

impl std::fmt::Debug for WakeBoard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WakeBoard")
            .field("path", &self.path)
            .finish()
    }
}

impl WakeBoard {
    /// The board's file for the set of `prefix` in iceoryx2's private `root`.
    pub fn path_in(root: &Path, prefix: &ServicePrefix) -> PathBuf {
        // `/` is allowed in a prefix, `%` is not: the name stays unique.
        root.join(format!("{}.wake", prefix.as_str().replace('/', "%")))
    }

    /// Opens the board at `path`, creating it (zeroed, owner-only) if it is missing. A
    /// board is never truncated: processes that opened it earlier keep their counts.
    pub fn open(path: &Path) -> Result<Arc<Self>, BusError> {
        use std::os::unix::fs::OpenOptionsExt;
        let error = |detail: String| BusError::WakeBoard {
            path: path.display().to_string(),
            detail,
        };
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .open(path)
            .map_err(|e| error(e.to_string()))?;
        let len = file.metadata().map_err(|e| error(e.to_string()))?.len();
        if len < SIZE as u64 {
            // Extending fills with zeros; a board of the full size is left as it is.
            file.set_len(SIZE as u64)
                .map_err(|e| error(e.to_string()))?;
        }
        // SAFETY: the file is this user's (in the 0700 private root, mode 0600) and only
        // ever accessed through the atomics below, by this and the set's other processes;
        // it is never truncated while mapped (only extended, above, to the full size).
        let map = unsafe { memmap2::MmapOptions::new().len(SIZE).map_mut(&file) }
            .map_err(|e| error(e.to_string()))?;
        Ok(Arc::new(Self {
            map,
            path: path.to_owned(),
        }))
    }

    /// Removes the board's file (the launcher, once its set has stopped). Processes that
    /// still map it keep their mapping.
    pub fn remove(path: &Path) -> std::io::Result<bool> {
        match std::fs::remove_file(path) {
            Ok(()) => Ok(true),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
            Err(e) => Err(e),
        }
    }

    /// The count of `channel` (a name of the contract, [`channels::ALL`]); `None` for a
    /// channel outside it, whose publishers then always wake.
    pub fn count(self: &Arc<Self>, channel: &str) -> Option<WakeCount> {
        let slot = channels::ALL.iter().position(|c| c.name == channel)?;
        (slot < SLOTS).then(|| WakeCount {
            board: self.clone(),
            slot,
        })
    }

    /// Forgets every count (the launcher, when a process of the set died: the readers it
    /// had counted as polling are gone, and a count too low only costs wake-ups). Live
    /// readers count again from their next change; meanwhile some are counted too low,
    /// never too high.
    pub fn clear(&self) {
        for slot in 0..SLOTS {
            self.counter(slot).store(0, Ordering::SeqCst);
        }
    }

    fn counter(&self, slot: usize) -> &AtomicU32 {
        let offset = slot * STRIDE;
        debug_assert!(offset + 4 <= self.map.len());
        // SAFETY: in bounds (slot < SLOTS), 4-aligned (the map is page-aligned, STRIDE a
        // multiple of 4), and the memory is only ever used as atomics, here and in every
        // other process mapping the board.
        unsafe { AtomicU32::from_ptr(self.map.as_ptr().add(offset) as *mut u32) }
    }
}

/// One channel's count of polling readers.
#[derive(Clone)]
pub struct WakeCount {
    board: Arc<WakeBoard>,
    slot: usize,
}

impl std::fmt::Debug for WakeCount {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "WakeCount({})", self.get())
    }
}

impl WakeCount {
    /// A reader looks at its queue itself from now on.
    pub fn polling(&self) {
        self.board.counter(self.slot).fetch_add(1, Ordering::SeqCst);
    }

    /// A reader may sleep from now on: publishers wake it. Fenced, so that the reader's
    /// look at its queue after this sees every message sent before a publisher read a
    /// count that still had it.
    pub fn sleeping(&self) {
        // Never below zero: a board made anew under a live set (`exc reset` during a run)
        // would otherwise wrap to a count that never wakes anyone.
        let counter = self.board.counter(self.slot);
        let _ = counter.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| n.checked_sub(1));
        fence(Ordering::SeqCst);
    }

    /// Whether a publisher that has just sent must send the wake-up: fewer readers poll
    /// than `listeners()` says the channel has. Call after the message is in the queues.
    /// The count is read first: a reader joining meanwhile is a listener before it
    /// counts as polling, so the comparison can only err towards waking.
    pub fn wanted(&self, listeners: impl FnOnce() -> usize) -> bool {
        fence(Ordering::SeqCst);
        let polling = self.get() as usize;
        polling < listeners()
    }

    /// The count now.
    pub fn get(&self) -> u32 {
        self.board.counter(self.slot).load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn board(dir: &Path) -> Arc<WakeBoard> {
        WakeBoard::open(&dir.join("set.wake")).unwrap()
    }

    #[test]
    fn two_openings_of_a_board_share_its_counts() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (board(dir.path()), board(dir.path()));
        let name = channels::MACHINE_STATE.name;
        let (reader, writer) = (a.count(name).unwrap(), b.count(name).unwrap());
        assert!(writer.wanted(|| 2), "a new board has no polling readers");
        assert!(!writer.wanted(|| 0), "no listener, no wake-up");
        reader.polling();
        assert!(writer.wanted(|| 2), "one of two listeners may sleep");
        reader.polling();
        assert!(!writer.wanted(|| 2), "both poll");
        assert!(
            writer.wanted(|| 3),
            "a listener not on the board is always woken"
        );
        reader.sleeping();
        assert!(writer.wanted(|| 2));
        // Other channels are counted apart.
        let other = b.count(channels::JOINT_COMMAND.name).unwrap();
        assert_eq!((other.get(), writer.get()), (0, 1));
    }

    #[test]
    fn a_board_opened_again_keeps_the_counts_of_those_that_opened_it() {
        let dir = tempfile::tempdir().unwrap();
        let first = board(dir.path());
        first.count(channels::ENABLE_LEASE.name).unwrap().polling();
        let later = board(dir.path());
        assert_eq!(later.count(channels::ENABLE_LEASE.name).unwrap().get(), 1);
    }

    #[test]
    fn a_count_never_goes_below_zero() {
        let dir = tempfile::tempdir().unwrap();
        let count = board(dir.path()).count(channels::HEARTBEAT.name).unwrap();
        count.sleeping();
        assert_eq!(count.get(), 0);
        count.polling();
        assert!(!count.wanted(|| 1));
    }

    #[test]
    fn a_cleared_board_wakes_everyone_until_readers_count_again() {
        let dir = tempfile::tempdir().unwrap();
        let board = board(dir.path());
        let count = board.count(channels::MACHINE_STATE.name).unwrap();
        count.polling();
        count.polling();
        assert!(!count.wanted(|| 2));
        board.clear();
        assert!(
            count.wanted(|| 2),
            "a process died: its readers are not assumed to poll"
        );
        count.sleeping(); // a reader counted before the clear goes to sleep: no wrap
        assert!(count.wanted(|| 2));
    }

    #[test]
    fn a_channel_outside_the_contract_has_no_count() {
        let dir = tempfile::tempdir().unwrap();
        assert!(board(dir.path()).count("not/a/channel").is_none());
    }

    #[test]
    fn the_file_is_named_per_prefix_and_removed_once() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (
            ServicePrefix::new("exc/a").unwrap(),
            ServicePrefix::new("exc_a").unwrap(),
        );
        let path = WakeBoard::path_in(dir.path(), &a);
        assert_ne!(path, WakeBoard::path_in(dir.path(), &b));
        drop(WakeBoard::open(&path).unwrap());
        assert!(WakeBoard::remove(&path).unwrap());
        assert!(!WakeBoard::remove(&path).unwrap());
    }
}
