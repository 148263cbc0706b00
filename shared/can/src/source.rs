//! Frame sources for the sensor driver: where the machine's CAN frames come from.
//!
//! A [`FrameSource`] answers one question per 1 kHz step, "which frames are available
//! now?", without blocking: [`FrameSource::next_batch`] refills a caller-owned `Vec`
//! (no allocation once it has grown) and says whether the source has ended. Backends:
//!
//! * [`CandumpReplay`]: a `candump -l` / `-L` log, such as
//!   `(1700000000.123456) can0 18FF1234#0102030405060708`, parsed with the `socketcan`
//!   crate's dump reader and cut into batches on a fixed grid of the log's time (below).
//! * [`SocketCanSource`]: a Linux SocketCAN interface (`can0`), read non-blocking. Needs
//!   a kernel with CAN support; where there is none, opening fails with an error naming
//!   the interface.
//!
//! Not here: the shared-memory CAN channel of the simulator (it is an iceoryx2 service,
//! and this crate does not depend on the bus; the sensor-driver process implements
//! [`FrameSource`] for it), clocks (the caller stamps each batch with the run's clock),
//! and the checks of the frames' content (the [`StateDecoder`](crate::StateDecoder) does
//! them: a frame whose id is not in the DBC is still a frame here, and counted there).
//!
//! # Candump replay
//!
//! * **Grouping.** Batches are windows of `batch_period_ns` (default 1 ms) of the log's
//!   time, starting at the first frame's timestamp: window *k* holds the frames stamped
//!   in `[t0 + k·period, t0 + (k+1)·period)`, in file order, and each call returns the next
//!   window with its start as [`Batch::Frames::log_stamp_ns`]. A silent stretch of the log
//!   gives empty batches, so a replay shows the decoder a bus that went quiet; after
//!   `max_gap_ns` (default 1 s) of empty batches the grid jumps to the next frame instead
//!   (a log that stops and resumes, or a corrupt timestamp far ahead, does not produce
//!   millions of empty batches). A frame stamped before its window but by no more than
//!   one period (candump's interfaces are stamped independently) joins the window and is
//!   counted in [`ReplayStats::out_of_order`]; one stamped earlier still starts a new grid
//!   at its own stamp ([`ReplayStats::clock_jumps`]), as does the jump over a long gap.
//! * **What becomes a frame.** Classic data frames with standard (3 hex digits) or
//!   extended (8 digits) identifiers, on any interface, received or transmitted (`candump
//!   -x`'s `R`/`T`). Skipped and counted, not errors: CAN FD (`id##flags data`), remote
//!   (`id#R`) and error frames (id with `CAN_ERR_FLAG`), and blank lines.
//! * **Errors.** A line that does not parse is [`SourceError::Malformed`] with the source
//!   name, the 1-based line number, the reason and the line. The line is consumed: a
//!   further call goes on with the next one (the frames of the current window so far are
//!   kept).
//! * **Cost.** The dump reader allocates per line (its record owns the interface name and
//!   a payload `Vec`), so replay is for tests and offline runs, not a hard real-time path.

use std::fs::File;
use std::io::{self, BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

use serde::Deserialize;
use socketcan::dump::ParseError;
use socketcan::{
    CanAnyFrame, CanDataFrame, CanSocket, EmbeddedFrame, ExtendedId, Id, Socket, StandardId,
};

use exc_messages::{CanFrame, CanFrameBatch};

/// What one [`FrameSource::next_batch`] call gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Batch {
    /// The frames available now are in the caller's `Vec` (possibly none).
    Frames {
        /// Start of the batch's window on the log's clock, ns since the Unix epoch
        /// (replay); `None` for live sources, which the caller stamps itself.
        log_stamp_ns: Option<u64>,
    },
    /// The source has ended (the end of a replay) and will give no more frames; the
    /// caller's `Vec` is empty.
    Ended,
}

/// A source of CAN frames, polled once per step.
pub trait FrameSource {
    /// Replaces the content of `frames` with the frames available now, in bus order,
    /// without blocking. An error leaves `frames` empty; whether the source can be
    /// polled again after it is up to the backend (see each one).
    fn next_batch(&mut self, frames: &mut Vec<CanFrame>) -> Result<Batch, SourceError>;
}

impl<S: FrameSource + ?Sized> FrameSource for Box<S> {
    fn next_batch(&mut self, frames: &mut Vec<CanFrame>) -> Result<Batch, SourceError> {
        (**self).next_batch(frames)
    }
}

/// A frame source that cannot be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The candump log could not be opened.
    #[error("{}: cannot open candump log: {source}", path.display())]
    OpenLog {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: io::Error,
    },
    /// Reading the candump log failed.
    #[error("{source_name}:{line}: cannot read candump log: {source}")]
    ReadLog {
        /// File path or the name given to [`CandumpReplay::from_reader`].
        source_name: String,
        /// Line being read, 1-based.
        line: u64,
        /// What the operating system said.
        source: io::Error,
    },
    /// A line of the candump log does not parse.
    #[error("{source_name}:{line}: malformed candump line: {reason}: {text:?}")]
    Malformed {
        /// File path or the name given to [`CandumpReplay::from_reader`].
        source_name: String,
        /// Line number, 1-based.
        line: u64,
        /// What is wrong with it.
        reason: String,
        /// The line (trimmed, at most 120 characters).
        text: String,
    },
    /// A candump log without a single classic CAN data frame: nothing the excavator's
    /// bus carries (an empty file, or CAN FD, remote or error frames only).
    #[error(
        "{source_name}: no classic CAN data frame in {lines} lines ({skipped_fd} CAN FD, \
         {skipped_remote} remote, {skipped_error} error frames skipped): nothing to replay"
    )]
    NoFrames {
        /// File path or the name given to [`CandumpReplay::from_reader`].
        source_name: String,
        /// Lines read.
        lines: u64,
        /// CAN FD frames skipped.
        skipped_fd: u64,
        /// Remote frames skipped.
        skipped_remote: u64,
        /// Error frames skipped.
        skipped_error: u64,
    },
    /// A `--source` that is none of `sim`, `candump:FILE`, `socketcan:IFACE`.
    #[error("--source {0}: expected sim, candump:FILE or socketcan:IFACE")]
    Spec(String),
    /// A replay configuration value is unusable.
    #[error("replay config: {key} = {value}: {detail}")]
    Config {
        /// The key.
        key: String,
        /// Its value.
        value: String,
        /// What is wrong with it.
        detail: String,
    },
    /// The CAN interface could not be opened (no such interface, or no SocketCAN in
    /// the kernel).
    #[error("CAN interface {interface}: cannot open: {source}")]
    Open {
        /// The interface name.
        interface: String,
        /// What the operating system said.
        source: io::Error,
    },
    /// Reading from the CAN interface failed (other than "nothing to read").
    #[error("CAN interface {interface}: read failed: {source}")]
    Read {
        /// The interface name.
        interface: String,
        /// What the operating system said.
        source: io::Error,
    },
    /// Writing to the CAN interface failed (a full transmit queue included).
    #[error("CAN interface {interface}: write of id {id:#x} failed: {source}")]
    Write {
        /// The interface name.
        interface: String,
        /// The frame's identifier.
        id: u32,
        /// What the operating system said.
        source: io::Error,
    },
    /// A frame that is not a valid classic CAN frame (id too large for its format, or
    /// length above 8) was given to send.
    #[error(
        "CAN interface {interface}: cannot send id {id:#x} (extended: {extended}, length {len})"
    )]
    InvalidFrame {
        /// The interface name.
        interface: String,
        /// The frame's identifier.
        id: u32,
        /// The frame's format.
        extended: bool,
        /// The frame's length.
        len: u8,
    },
}

/// Default window of one replay batch, ns: one step of the 1 kHz driver.
pub const DEFAULT_BATCH_PERIOD_NS: u64 = 1_000_000;
/// Default longest silence replayed as empty batches, ns.
pub const DEFAULT_MAX_GAP_NS: u64 = 1_000_000_000;
/// Longest candump line read, bytes (a real line is under 100).
const MAX_LINE_BYTES: u64 = 4096;
/// Characters of a malformed line quoted in its error.
const QUOTED_CHARS: usize = 120;

/// Configuration of a [`CandumpReplay`] (the sensor driver's `[replay]` table). Missing
/// keys take the defaults documented on each field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayConfig {
    /// Window of log time per batch, ns, > 0; default 1 ms
    /// ([`DEFAULT_BATCH_PERIOD_NS`]), the driver's step.
    pub batch_period_ns: u64,
    /// Longest silence in the log replayed as empty batches, ns, ≥ `batch_period_ns`;
    /// default 1 s ([`DEFAULT_MAX_GAP_NS`]: four times the longest staleness deadline,
    /// GNSS's 250 ms, so the decoder sees every sensor go stale first).
    pub max_gap_ns: u64,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        ReplayConfig {
            batch_period_ns: DEFAULT_BATCH_PERIOD_NS,
            max_gap_ns: DEFAULT_MAX_GAP_NS,
        }
    }
}

/// What a [`CandumpReplay`] has read so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayStats {
    /// Lines read, blank and malformed ones included.
    pub lines: u64,
    /// Frames yielded.
    pub frames: u64,
    /// Batches yielded (empty ones included).
    pub batches: u64,
    /// Blank lines skipped.
    pub blank_lines: u64,
    /// Malformed lines (each also returned as an error).
    pub malformed: u64,
    /// CAN FD frames skipped (the excavator's bus is classic CAN).
    pub skipped_fd: u64,
    /// Remote frames skipped.
    pub skipped_remote: u64,
    /// Error frames skipped.
    pub skipped_error: u64,
    /// Frames stamped up to one period before their window, put in it.
    pub out_of_order: u64,
    /// Times the grid restarted: a timestamp more than a period back, or the end of a
    /// silence longer than `max_gap_ns`.
    pub clock_jumps: u64,
}

/// Replays a candump log in batches; see the [module](crate::source) docs.
#[derive(Debug)]
pub struct CandumpReplay<R> {
    reader: R,
    source_name: String,
    config: ReplayConfig,
    line: u64,
    buffer: Vec<u8>,
    /// Start of the next window; `None` before the first frame.
    window_start_ns: Option<u64>,
    /// Stamp of the last frame put in a window.
    last_frame_ns: u64,
    /// A frame read but not yet placed (it belongs to a later window).
    lookahead: Option<(u64, CanFrame)>,
    /// Frames of the current window (kept across an error).
    pending: Vec<CanFrame>,
    end_of_file: bool,
    stats: ReplayStats,
}

impl CandumpReplay<BufReader<File>> {
    /// Opens the candump log at `path`. Errors name the file.
    pub fn open(path: impl AsRef<Path>, config: ReplayConfig) -> Result<Self, SourceError> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| SourceError::OpenLog {
            path: path.to_path_buf(),
            source,
        })?;
        CandumpReplay::from_reader(BufReader::new(file), &path.display().to_string(), config)
    }
}

impl<R: BufRead> CandumpReplay<R> {
    /// Replays the candump text `reader` gives; `source_name` (a path, or a name for
    /// text not from a file) appears in every error. Checks `config`.
    pub fn from_reader(
        reader: R,
        source_name: &str,
        config: ReplayConfig,
    ) -> Result<Self, SourceError> {
        let invalid = |key: &str, value: u64, detail: &str| SourceError::Config {
            key: key.to_string(),
            value: value.to_string(),
            detail: detail.to_string(),
        };
        if config.batch_period_ns == 0 {
            return Err(invalid("batch_period_ns", 0, "must be > 0"));
        }
        if config.max_gap_ns < config.batch_period_ns {
            return Err(invalid(
                "max_gap_ns",
                config.max_gap_ns,
                "must be at least batch_period_ns",
            ));
        }
        Ok(CandumpReplay {
            reader,
            source_name: source_name.to_string(),
            config,
            line: 0,
            buffer: Vec::with_capacity(128),
            window_start_ns: None,
            last_frame_ns: 0,
            lookahead: None,
            pending: Vec::new(),
            end_of_file: false,
            stats: ReplayStats::default(),
        })
    }

    /// The file path or name given at open.
    pub fn source_name(&self) -> &str {
        &self.source_name
    }

    /// The configuration in use.
    pub fn config(&self) -> &ReplayConfig {
        &self.config
    }

    /// Lines, frames and skips so far.
    pub fn stats(&self) -> ReplayStats {
        self.stats
    }

    /// The next placed-or-not frame: the lookahead, else the next data frame of the log.
    fn take_next(&mut self) -> Result<Option<(u64, CanFrame)>, SourceError> {
        if let Some(next) = self.lookahead.take() {
            return Ok(Some(next));
        }
        if self.end_of_file {
            return Ok(None);
        }
        let next = self.read_frame()?;
        self.end_of_file = next.is_none();
        Ok(next)
    }

    /// Reads lines up to the next classic data frame, with its stamp in ns.
    fn read_frame(&mut self) -> Result<Option<(u64, CanFrame)>, SourceError> {
        loop {
            self.buffer.clear();
            let read = (&mut self.reader)
                .take(MAX_LINE_BYTES)
                .read_until(b'\n', &mut self.buffer)
                .map_err(|source| SourceError::ReadLog {
                    source_name: self.source_name.clone(),
                    line: self.line + 1,
                    source,
                })?;
            if read == 0 {
                return Ok(None);
            }
            self.line += 1;
            self.stats.lines += 1;
            let malformed = |stats: &mut ReplayStats, reason: String, text: &str| {
                stats.malformed += 1;
                SourceError::Malformed {
                    source_name: self.source_name.clone(),
                    line: self.line,
                    reason,
                    text: text.chars().take(QUOTED_CHARS).collect(),
                }
            };
            let Ok(text) = std::str::from_utf8(&self.buffer) else {
                let text = String::from_utf8_lossy(&self.buffer);
                return Err(malformed(
                    &mut self.stats,
                    "not UTF-8 text".to_string(),
                    text.trim(),
                ));
            };
            if read as u64 == MAX_LINE_BYTES && !text.ends_with('\n') {
                // The rest of the over-long line is read (and refused) as further lines.
                let reason = format!("longer than {MAX_LINE_BYTES} bytes");
                return Err(malformed(&mut self.stats, reason, text.trim()));
            }
            let text = text.trim();
            if text.is_empty() {
                self.stats.blank_lines += 1;
                continue;
            }
            // One reader per line, so that the line number is ours to count and blank
            // lines can be skipped; the dump reader allocates per line anyway.
            let record = match socketcan::dump::Reader::from_reader(text.as_bytes()).next_record() {
                Ok(Some(record)) => record,
                Ok(None) => {
                    return Err(malformed(&mut self.stats, "no record".to_string(), text));
                }
                Err(error) => return Err(malformed(&mut self.stats, parse_reason(&error), text)),
            };
            let Some(stamp_ns) = record.t_us.checked_mul(1_000) else {
                let reason = "timestamp beyond the year 2554 (u64 ns)".to_string();
                return Err(malformed(&mut self.stats, reason, text));
            };
            match &record.frame {
                CanAnyFrame::Normal(frame) => return Ok(Some((stamp_ns, from_socketcan(frame)))),
                CanAnyFrame::Fd(_) => self.stats.skipped_fd += 1,
                CanAnyFrame::Remote(_) => self.stats.skipped_remote += 1,
                CanAnyFrame::Error(_) => self.stats.skipped_error += 1,
            }
        }
    }
}

impl<R: BufRead> FrameSource for CandumpReplay<R> {
    /// The next window of the log (see the [module](crate::source) docs). After the
    /// last frame's window, [`Batch::Ended`] for good. After an error, may be called
    /// again: it goes on with the next line.
    fn next_batch(&mut self, frames: &mut Vec<CanFrame>) -> Result<Batch, SourceError> {
        frames.clear();
        let period = self.config.batch_period_ns;
        let mut start = match self.window_start_ns {
            Some(start) => start,
            None => {
                let Some((stamp_ns, frame)) = self.take_next()? else {
                    // Not one frame to replay: say so rather than end as if replayed.
                    if self.stats.frames == 0 {
                        return Err(SourceError::NoFrames {
                            source_name: self.source_name.clone(),
                            lines: self.stats.lines,
                            skipped_fd: self.stats.skipped_fd,
                            skipped_remote: self.stats.skipped_remote,
                            skipped_error: self.stats.skipped_error,
                        });
                    }
                    return Ok(Batch::Ended);
                };
                self.lookahead = Some((stamp_ns, frame));
                self.last_frame_ns = stamp_ns;
                stamp_ns
            }
        };
        // Past a long silence: jump to the next frame instead of more empty windows.
        if self.pending.is_empty()
            && let Some((next_ns, _)) = self.lookahead
            && next_ns >= start.saturating_add(period)
            && start >= self.last_frame_ns.saturating_add(self.config.max_gap_ns)
        {
            start = next_ns;
            self.stats.clock_jumps += 1;
        }
        self.window_start_ns = Some(start);
        while let Some((stamp_ns, frame)) = self.take_next()? {
            if stamp_ns < start.saturating_sub(period) {
                if !self.pending.is_empty() {
                    self.lookahead = Some((stamp_ns, frame));
                    break;
                }
                // The log's clock went back: a new grid from here.
                start = stamp_ns;
                self.window_start_ns = Some(start);
                self.stats.clock_jumps += 1;
            }
            if stamp_ns >= start.saturating_add(period) {
                self.lookahead = Some((stamp_ns, frame));
                break;
            }
            if stamp_ns < start {
                self.stats.out_of_order += 1;
            }
            self.last_frame_ns = stamp_ns;
            self.pending.push(frame);
        }
        if self.pending.is_empty() && self.lookahead.is_none() && self.end_of_file {
            return Ok(Batch::Ended);
        }
        self.window_start_ns = Some(start.saturating_add(period));
        self.stats.frames += self.pending.len() as u64;
        self.stats.batches += 1;
        frames.append(&mut self.pending);
        Ok(Batch::Frames {
            log_stamp_ns: Some(start),
        })
    }
}

/// The dump reader's error, said with what the line should look like.
fn parse_reason(error: &ParseError) -> String {
    match error {
        ParseError::UnexpectedEndOfLine => {
            "too few fields, expected `(seconds.micros) interface id#data`".to_string()
        }
        ParseError::InvalidTimestamp => {
            "timestamp is not `(seconds.micros)` with six digits of microseconds".to_string()
        }
        ParseError::InvalidDeviceName => "bad interface name".to_string(),
        ParseError::InvalidCanFrame => "frame is not `id#data`: 3 hex digits for a standard id \
             (≤ 7FF) or 8 for an extended one (≤ 1FFFFFFF), `#`, then at most 8 bytes as hex \
             pairs (the `_dlc` suffix is not supported)"
            .to_string(),
        ParseError::InvalidFrameDirection => {
            "a fourth field that is not the direction `R` or `T`".to_string()
        }
        ParseError::ConstructionError(error) => error.to_string(),
        ParseError::Io(error) => error.to_string(),
    }
}

/// Most frames one [`SocketCanSource::next_batch`] call reads: a bound on the time one
/// step can spend reading, should the bus flood (8 ms of a saturated 1 Mbit/s bus).
pub const MAX_SOCKET_FRAMES_PER_BATCH: usize = 64;

/// What a [`SocketCanSource`] has read so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SocketStats {
    /// Data frames yielded.
    pub frames: u64,
    /// Remote frames skipped.
    pub skipped_remote: u64,
    /// Error frames skipped (the raw socket delivers them only if asked to).
    pub skipped_error: u64,
    /// Calls that stopped at [`MAX_SOCKET_FRAMES_PER_BATCH`] with frames left.
    pub full_batches: u64,
    /// Frames sent.
    pub sent: u64,
}

/// A Linux SocketCAN interface (the real machine's bus), opened by name and read
/// without blocking; see the [module](crate::source) docs.
#[derive(Debug)]
pub struct SocketCanSource {
    interface: String,
    socket: CanSocket,
    stats: SocketStats,
}

impl SocketCanSource {
    /// Opens the raw CAN socket of `interface` (`can0`) in non-blocking mode. Fails with
    /// [`SourceError::Open`] naming the interface when it does not exist or the kernel
    /// has no SocketCAN.
    pub fn open(interface: &str) -> Result<SocketCanSource, SourceError> {
        let open_error = |source| SourceError::Open {
            interface: interface.to_string(),
            source,
        };
        let socket = CanSocket::open(interface).map_err(open_error)?;
        socket.set_nonblocking(true).map_err(open_error)?;
        Ok(SocketCanSource {
            interface: interface.to_string(),
            socket,
            stats: SocketStats::default(),
        })
    }

    /// The interface name.
    pub fn interface(&self) -> &str {
        &self.interface
    }

    /// Frames read, skipped and sent so far.
    pub fn stats(&self) -> SocketStats {
        self.stats
    }

    /// Sends one frame (an actuator command) without blocking. A full transmit queue
    /// is an error ([`SourceError::Write`] with `WouldBlock`): the frame is not queued.
    pub fn send(&mut self, frame: &CanFrame) -> Result<(), SourceError> {
        let Some(data_frame) = to_socketcan(frame) else {
            return Err(SourceError::InvalidFrame {
                interface: self.interface.clone(),
                id: frame.id,
                extended: frame.extended,
                len: frame.len,
            });
        };
        self.socket
            .write_frame(&data_frame)
            .map_err(|source| SourceError::Write {
                interface: self.interface.clone(),
                id: frame.id,
                source,
            })?;
        self.stats.sent += 1;
        Ok(())
    }
}

impl FrameSource for SocketCanSource {
    /// Every frame queued on the socket, up to [`MAX_SOCKET_FRAMES_PER_BATCH`]; never
    /// [`Batch::Ended`]. After an error (the interface went down) the socket may be
    /// polled again.
    fn next_batch(&mut self, frames: &mut Vec<CanFrame>) -> Result<Batch, SourceError> {
        frames.clear();
        while frames.len() < MAX_SOCKET_FRAMES_PER_BATCH {
            match self.socket.read_frame() {
                Ok(socketcan::CanFrame::Data(frame)) => frames.push(from_socketcan(&frame)),
                Ok(socketcan::CanFrame::Remote(_)) => self.stats.skipped_remote += 1,
                Ok(socketcan::CanFrame::Error(_)) => self.stats.skipped_error += 1,
                Err(error)
                    if matches!(
                        error.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                    ) =>
                {
                    self.stats.frames += frames.len() as u64;
                    return Ok(Batch::Frames { log_stamp_ns: None });
                }
                Err(source) => {
                    frames.clear();
                    return Err(SourceError::Read {
                        interface: self.interface.clone(),
                        source,
                    });
                }
            }
        }
        self.stats.full_batches += 1;
        self.stats.frames += frames.len() as u64;
        Ok(Batch::Frames { log_stamp_ns: None })
    }
}

/// `frame` at `stamp_ns` on `interface` as a line of `candump -l` (with its newline):
/// `(seconds.microseconds) can0 ID#DATA`, the identifier in 3 hex digits, or 8 when
/// extended. What [`CandumpReplay`] reads back.
pub fn candump_line(stamp_ns: u64, interface: &str, frame: &CanFrame) -> String {
    let us = stamp_ns / 1_000;
    let id = if frame.extended {
        format!("{:08X}", frame.id)
    } else {
        format!("{:03X}", frame.id)
    };
    let data: String = frame.data[..usize::from(frame.len.min(8))]
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect();
    format!(
        "({}.{:06}) {interface} {id}#{data}\n",
        us / 1_000_000,
        us % 1_000_000
    )
}

/// Our frame from a socketcan data frame (at most 8 bytes by construction).
fn from_socketcan(frame: &CanDataFrame) -> CanFrame {
    let (id, extended) = match EmbeddedFrame::id(frame) {
        Id::Standard(id) => (u32::from(id.as_raw()), false),
        Id::Extended(id) => (id.as_raw(), true),
    };
    let payload = EmbeddedFrame::data(frame);
    let len = payload.len().min(8);
    let mut data = [0u8; 8];
    data[..len].copy_from_slice(&payload[..len]);
    CanFrame {
        id,
        extended,
        len: len as u8, // <= 8
        data,
    }
}

/// A socketcan data frame from ours; `None` for an id too large for its format or a
/// length above 8.
fn to_socketcan(frame: &CanFrame) -> Option<CanDataFrame> {
    let id: Id = if frame.extended {
        ExtendedId::new(frame.id)?.into()
    } else {
        StandardId::new(u16::try_from(frame.id).ok()?)?.into()
    };
    let payload = frame.data.get(..usize::from(frame.len))?;
    <CanDataFrame as EmbeddedFrame>::new(id, payload)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::excavator::{self, signal};
    use crate::{Dbc, StateDecoder, StateDecoderConfig};
    use exc_messages::CanFrameBatch;
    use proptest::prelude::*;

    const US: u64 = 1_000;
    const MS: u64 = 1_000_000;
    /// 1700000000 s in ns: the logs' epoch.
    const T0: u64 = 1_700_000_000 * 1_000_000_000;

    fn replay(text: &str) -> CandumpReplay<&[u8]> {
        CandumpReplay::from_reader(text.as_bytes(), "test.log", ReplayConfig::default())
            .expect("default config")
    }

    #[test]
    fn a_log_without_a_classic_frame_is_an_error_not_an_empty_replay() {
        // Issue 13: such a log replayed as 0 states with exit code 0 and no word.
        let mut frames = Vec::new();
        for (text, fd) in [
            ("", 0),
            ("\n\n", 0),
            (
                "(1700000000.001300) can0 123##1AABBCC\n(1700000000.001400) can0 124##0\n",
                2,
            ),
            ("(1700000000.001200) can1 7FF#R\n", 0),
        ] {
            let error = replay(text).next_batch(&mut frames).unwrap_err();
            assert!(matches!(error, SourceError::NoFrames { skipped_fd, .. } if skipped_fd == fd));
            assert!(
                error
                    .to_string()
                    .contains("test.log: no classic CAN data frame"),
                "{error}"
            );
        }
        // One classic frame is enough; its end is an end, not an error.
        let mut replay = replay("(1700000000.001300) can0 123#01\n");
        assert!(matches!(
            replay.next_batch(&mut frames),
            Ok(Batch::Frames { .. })
        ));
        assert!(matches!(replay.next_batch(&mut frames), Ok(Batch::Ended)));
    }

    fn frame(id: u32, extended: bool, payload: &[u8]) -> CanFrame {
        let mut data = [0u8; 8];
        data[..payload.len()].copy_from_slice(payload);
        CanFrame {
            id,
            extended,
            len: payload.len() as u8,
            data,
        }
    }

    /// Every batch until the end: `(log stamp, frames)`.
    fn batches(replay: &mut CandumpReplay<&[u8]>) -> Vec<(u64, Vec<CanFrame>)> {
        let mut out = Vec::new();
        let mut frames = Vec::new();
        loop {
            match replay.next_batch(&mut frames).expect("no error") {
                Batch::Frames { log_stamp_ns } => {
                    out.push((log_stamp_ns.expect("replay stamps"), frames.clone()));
                }
                Batch::Ended => return out,
            }
            assert!(out.len() < 10_000, "runaway replay");
        }
    }

    fn candump_line(stamp_ns: u64, frame: &CanFrame) -> String {
        super::candump_line(stamp_ns, "can0", frame)
    }

    #[test]
    fn candump_text_parses_into_frames_and_1ms_batches() {
        let text = "\
(1700000000.000100) can0 18FF1234#0102030405060708
(1700000000.000900) can0 123#DEAD
(1700000000.001100) can0 00000123#

(1700000000.001200) can1 7FF#R
(1700000000.001300) can0 123##1AABBCC
(1700000000.001400) can0 123#01
(1700000000.004200) can0 20000004#000C000000000000
(1700000000.004300) can0 1ABCDEF0#11 T
";
        let mut replay = replay(text);
        let got = batches(&mut replay);
        let start = T0 + 100 * US;
        let expected = vec![
            (
                start,
                vec![
                    frame(0x18FF_1234, true, &[1, 2, 3, 4, 5, 6, 7, 8]),
                    frame(0x123, false, &[0xDE, 0xAD]),
                ],
            ),
            // 8 digits make an extended id, whatever its value.
            (
                start + MS,
                vec![frame(0x123, true, &[]), frame(0x123, false, &[1])],
            ),
            (start + 2 * MS, vec![]),
            (start + 3 * MS, vec![]),
            (start + 4 * MS, vec![frame(0x1ABC_DEF0, true, &[0x11])]),
        ];
        assert_eq!(got, expected);
        let stats = replay.stats();
        assert_eq!(stats.lines, 9);
        assert_eq!(stats.frames, 5);
        assert_eq!(stats.batches, 5);
        assert_eq!(stats.blank_lines, 1);
        assert_eq!(
            (stats.skipped_fd, stats.skipped_remote, stats.skipped_error),
            (1, 1, 1)
        );
        // Ended stays ended.
        let mut frames = vec![frame(1, false, &[])];
        assert_eq!(replay.next_batch(&mut frames).expect("ok"), Batch::Ended);
        assert!(frames.is_empty());
    }

    #[test]
    fn malformed_lines_name_their_line_number_and_reason() {
        let good = "(1700000000.000100) can0 123#01\n(1700000000.000200) can0 124#02\n";
        for (bad, reason) in [
            ("1700000000.000300 can0 123#01", "timestamp"),
            ("(1700000000.3) can0 123#01", "six digits"),
            ("(1700000000.000300) can0", "too few fields"),
            ("(1700000000.000300) can0 123-01", "id#data"),
            ("(1700000000.000300) can0 12345#01", "id#data"),
            ("(1700000000.000300) can0 800#01", "id#data"),
            ("(1700000000.000300) can0 123#010203040506070809", "id#data"),
            ("(1700000000.000300) can0 123#0", "id#data"),
            ("(1700000000.000300) can0 123#zz", "id#data"),
            ("(1700000000.000300) can0 123#01 X", "direction"),
            ("(99999999999999.000300) can0 123#01", "timestamp"),
            ("(20000000000.000300) can0 123#01", "timestamp beyond"),
        ] {
            let text = format!("{good}{bad}\n(1700000000.000400) can0 125#03\n");
            let mut replay = replay(&text);
            let mut frames = Vec::new();
            let error = replay.next_batch(&mut frames).expect_err(bad);
            let message = error.to_string();
            assert!(
                matches!(error, SourceError::Malformed { line: 3, .. }),
                "{bad}: {message}"
            );
            assert!(message.starts_with("test.log:3: "), "{message}");
            assert!(message.contains(reason), "{bad}: {message}");
            assert!(frames.is_empty());
            // The replay goes on after the bad line, keeping the window's frames.
            assert_eq!(
                replay.next_batch(&mut frames).expect("continues"),
                Batch::Frames {
                    log_stamp_ns: Some(T0 + 100 * US)
                }
            );
            assert_eq!(frames.len(), 3, "{bad}");
            assert_eq!(replay.stats().malformed, 1);
        }
    }

    #[test]
    fn non_utf8_line_is_malformed() {
        let text: &[u8] = b"(1700000000.000100) can0 123#01\n(1700000000.000200) can0 \xff#01\n";
        let mut replay =
            CandumpReplay::from_reader(text, "bytes.log", ReplayConfig::default()).expect("ok");
        let error = replay.next_batch(&mut Vec::new()).expect_err("bad bytes");
        assert!(error.to_string().contains("bytes.log:2: "), "{error}");
        assert!(error.to_string().contains("UTF-8"), "{error}");
    }

    #[test]
    fn long_silence_jumps_and_clock_going_back_restarts() {
        let text = "\
(1700000000.000000) can0 123#01
(1700000005.000000) can0 123#02
(1700000005.000500) can0 123#03
(1700000004.000000) can0 123#04
(1700000004.000200) can0 123#05
";
        let mut replay = replay(text);
        let got = batches(&mut replay);
        // 1 window with the first frame, empty windows until 1 s after it (max_gap),
        // then the jump to 5 s, then the clock going back by a second.
        assert_eq!(got.len(), 1 + 999 + 1 + 1);
        assert_eq!(got[0], (T0, vec![frame(0x123, false, &[1])]));
        assert!(got[1..1000].iter().all(|(_, f)| f.is_empty()));
        assert_eq!(got[999].0, T0 + 999 * MS);
        assert_eq!(
            got[1000],
            (
                T0 + 5_000 * MS,
                vec![frame(0x123, false, &[2]), frame(0x123, false, &[3])]
            )
        );
        assert_eq!(
            got[1001],
            (
                T0 + 4_000 * MS,
                vec![frame(0x123, false, &[4]), frame(0x123, false, &[5])]
            )
        );
        assert_eq!(replay.stats().clock_jumps, 2);
    }

    #[test]
    fn slightly_early_frame_joins_its_window() {
        let text = "\
(1700000000.000000) can0 123#01
(1700000000.001100) can0 123#02
(1700000000.000950) can1 124#03
";
        let got = batches(&mut replay(text));
        assert_eq!(got.len(), 2);
        assert_eq!(got[1].1.len(), 2);
    }

    #[test]
    fn replay_config_defaults_and_refusals() {
        let config: ReplayConfig = toml::from_str("").expect("empty table");
        assert_eq!(config, ReplayConfig::default());
        assert_eq!(config.batch_period_ns, 1_000_000);
        assert_eq!(config.max_gap_ns, 1_000_000_000);
        assert!(toml::from_str::<ReplayConfig>("period_ns = 1").is_err());
        for (config, key) in [
            (
                ReplayConfig {
                    batch_period_ns: 0,
                    ..Default::default()
                },
                "batch_period_ns",
            ),
            (
                ReplayConfig {
                    batch_period_ns: 2 * MS,
                    max_gap_ns: MS,
                },
                "max_gap_ns",
            ),
        ] {
            let error = CandumpReplay::from_reader(&b""[..], "x", config).expect_err("refused");
            assert!(error.to_string().contains(key), "{error}");
        }
    }

    #[test]
    fn missing_log_file_is_named() {
        let error = CandumpReplay::open("/nonexistent/exc.log", ReplayConfig::default())
            .expect_err("no such file");
        assert!(
            error.to_string().contains("/nonexistent/exc.log"),
            "{error}"
        );
    }

    #[test]
    fn replay_of_encoded_frames_round_trips_through_the_state_decoder() {
        let dbc = Dbc::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/excavator.dbc"
        ))
        .expect("config/excavator.dbc loads");
        // A level machine (no GNSS: the decoder's base pitch stays 0).
        let joints = [0.35, -1.9, -1.7];
        let links = excavator::link_pitch_from_joint_angles(joints, 0.0);
        let mut text = String::new();
        for step in 0..5u64 {
            for (k, name) in excavator::IMU_LINKS.into_iter().enumerate() {
                let frame = dbc
                    .encode(
                        name,
                        &[(signal::ANGLE, links[k]), (signal::RATE, 0.0)],
                        step as u8,
                    )
                    .expect("encodes");
                // Frames of one step 50 µs apart, as they come off a bus.
                let stamp_ns = T0 + step * MS + k as u64 * 50 * US;
                text.push_str(&candump_line(stamp_ns, &frame));
            }
            // A node the DBC does not know: still a frame, counted by the decoder.
            text.push_str(&candump_line(
                T0 + step * MS + 400 * US,
                &frame(0x7E0, false, &[0; 8]),
            ));
        }
        let mut replay = replay(&text);
        let mut decoder = StateDecoder::new(&dbc, StateDecoderConfig::default()).expect("ok");
        let mut frames = Vec::new();
        let mut steps = 0u64;
        while let Batch::Frames { log_stamp_ns } = replay.next_batch(&mut frames).expect("ok") {
            assert_eq!(log_stamp_ns, Some(T0 + steps * MS));
            assert_eq!(frames.len(), 4);
            let mut batch = CanFrameBatch::default();
            for frame in &frames {
                batch.frames.push(*frame).expect("fits");
            }
            let state = decoder.decode(&batch, steps * MS, steps);
            assert!(state.valid.joints, "step {steps}: {:?}", state.valid);
            for (got, want) in state.joint_angle_rad.iter().zip(joints) {
                // Two angle signals enter each joint: twice half a step of 1e-4 rad.
                assert!((got - want).abs() <= 1e-4 + 1e-9, "{got} vs {want}");
            }
            assert_eq!(state.can_errors.counter, 0);
            assert_eq!(state.can_errors.checksum, 0);
            steps += 1;
        }
        assert_eq!(steps, 5);
        assert_eq!(decoder.can_errors().unknown_id, 5);
    }

    #[test]
    fn socketcan_open_fails_with_the_interface_named() {
        // This machine's kernel has no SocketCAN (DESIGN §15): opening must fail cleanly.
        // On a machine that has a real `can0` this test would open it; skip there.
        match SocketCanSource::open("can0") {
            Err(error) => {
                eprintln!("{error}");
                assert!(matches!(error, SourceError::Open { .. }), "{error}");
                assert!(error.to_string().contains("CAN interface can0"), "{error}");
            }
            Ok(source) => eprintln!("{} exists here; nothing to check", source.interface()),
        }
        let error = SocketCanSource::open("no-such-can-interface").expect_err("no interface");
        assert!(
            error.to_string().contains("no-such-can-interface"),
            "{error}"
        );
        // A name no kernel accepts (a NUL byte) is an error too, not a panic.
        assert!(SocketCanSource::open("can\0x").is_err());
    }

    #[test]
    fn socketcan_frame_conversion_round_trips() {
        for frame in [
            frame(0x18FF_1234, true, &[1, 2, 3, 4, 5, 6, 7, 8]),
            frame(0x123, false, &[0xAB]),
            frame(0x7FF, false, &[]),
        ] {
            let converted = to_socketcan(&frame).expect("valid");
            assert_eq!(from_socketcan(&converted), frame);
        }
        assert!(to_socketcan(&frame(0x800, false, &[])).is_none());
        assert!(to_socketcan(&frame(0x2000_0000, true, &[])).is_none());
        let mut too_long = frame(0x123, false, &[]);
        too_long.len = 9;
        assert!(to_socketcan(&too_long).is_none());
    }

    proptest! {
        #[test]
        fn any_text_never_panics(lines in prop::collection::vec(
            prop_oneof![
                "\\PC{0,60}",
                "\\([0-9]{1,11}\\.[0-9]{6}\\) can[0-9] [0-9A-F]{3,8}#{1,2}[0-9A-FR]{0,18}( [RTX])?",
            ],
            0..30,
        )) {
            let text = lines.join("\n");
            let mut replay = CandumpReplay::from_reader(
                text.as_bytes(), "any.log", ReplayConfig::default()).expect("ok");
            let mut frames = Vec::new();
            for _ in 0..3_000 {
                match replay.next_batch(&mut frames) {
                    Ok(Batch::Ended) => break,
                    Ok(Batch::Frames { .. }) => prop_assert!(frames.iter().all(|f| f.len <= 8)),
                    Err(error) => prop_assert!(error.to_string().starts_with("any.log:")),
                }
            }
        }
    }
}

/// Where the sensor driver's frames come from and its actuator frames go: the
/// simulator's shared-memory CAN channel (the process moves those), a candump log
/// replayed at 1 kHz (nothing to command), or a SocketCAN interface.
pub struct FrameBackend {
    kind: Backend,
    frames: Vec<CanFrame>,
    dropped: u64,
}

enum Backend {
    Sim,
    Replay(Box<CandumpReplay<BufReader<File>>>),
    Socket(SocketCanSource),
}

/// What one [`FrameBackend::poll`] gave.
#[derive(Debug, Clone, Copy, PartialEq)]
// Returned by value once per tick: a box would allocate at 1 kHz.
#[allow(clippy::large_enum_variant)]
pub enum Polled {
    /// The simulator's channel: its frames arrive on the bus, not here.
    Sim,
    /// The frames available now, as one step.
    Batch(CanFrameBatch),
    /// The replay is over.
    Ended,
}

impl FrameBackend {
    /// Opens `sim`, `candump:FILE` or `socketcan:IFACE`.
    pub fn open(spec: &str) -> Result<Self, SourceError> {
        let kind = match spec.split_once(':') {
            None if spec == "sim" => Backend::Sim,
            Some(("candump", path)) if !path.is_empty() => Backend::Replay(Box::new(
                CandumpReplay::open(path, ReplayConfig::default())?,
            )),
            Some(("socketcan", iface)) if !iface.is_empty() => {
                Backend::Socket(SocketCanSource::open(iface)?)
            }
            _ => return Err(SourceError::Spec(spec.to_owned())),
        };
        Ok(Self {
            kind,
            frames: Vec::new(),
            dropped: 0,
        })
    }

    /// True for the simulator's channel.
    pub fn is_sim(&self) -> bool {
        matches!(self.kind, Backend::Sim)
    }

    /// The frames available now as one step stamped `stamp_ns` (frames beyond a batch's
    /// capacity are dropped and counted, [`Self::dropped`]).
    pub fn poll(&mut self, stamp_ns: u64) -> Result<Polled, SourceError> {
        let source: &mut dyn FrameSource = match &mut self.kind {
            Backend::Sim => return Ok(Polled::Sim),
            Backend::Replay(replay) => replay.as_mut(),
            Backend::Socket(socket) => socket,
        };
        if source.next_batch(&mut self.frames)? == Batch::Ended {
            return Ok(Polled::Ended);
        }
        let (batch, dropped) = CanFrameBatch::of("can", stamp_ns, &self.frames);
        self.dropped += dropped as u64;
        Ok(Polled::Batch(batch))
    }

    /// Frames dropped because a step held more than a batch does.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Sends an actuator frame to the hardware; false for the simulator's channel (the
    /// caller publishes it there). A replay has no machine to command: dropped.
    pub fn send(&mut self, frame: &CanFrame) -> Result<bool, SourceError> {
        match &mut self.kind {
            Backend::Sim => Ok(false),
            Backend::Replay(_) => Ok(true),
            Backend::Socket(socket) => socket.send(frame).map(|()| true),
        }
    }
}

#[cfg(test)]
mod backend_tests {
    use super::*;

    #[test]
    fn a_backend_spec_is_parsed_or_named_in_the_error() {
        let mut sim = FrameBackend::open("sim").unwrap();
        assert!(sim.is_sim());
        assert_eq!(sim.poll(1).unwrap(), Polled::Sim);
        assert!(!sim.send(&CanFrame::default()).unwrap());
        for bad in ["", "sim:", "candump:", "socketcan:", "can0", "file:x"] {
            let error = FrameBackend::open(bad).err().unwrap().to_string();
            assert!(error.contains(&format!("--source {bad}:")), "{error}");
        }
        let error = FrameBackend::open("candump:/nonexistent/x.log")
            .err()
            .unwrap();
        assert!(error.to_string().contains("/nonexistent/x.log"), "{error}");
        // No SocketCAN in this kernel (or no such interface): the interface is named.
        let error = FrameBackend::open("socketcan:exc-none0").err().unwrap();
        assert!(error.to_string().contains("exc-none0"), "{error}");
    }
}
