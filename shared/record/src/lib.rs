//! The MCAP log of exc (DESIGN §11): one channel per service of the contract, JSON
//! messages with a JSON Schema each (Foxglove plots them directly), point clouds as
//! `foxglove.PointCloud`, zstd chunks, `log_time` = the message's own stamp.
//!
//! * [`McapLog`] writes. Chunks are closed by [`McapLog::flush`], which the recorder calls
//!   at least every second: a crash loses at most the open chunk. The summary is written
//!   only by [`McapLog::finish`], together with a metadata record `exc.recorder` that holds
//!   the received and dropped counts per channel.
//! * [`read_log`] reads a log back, also one cut short by a crash or a full disk; it says
//!   where it stopped and why. Every chunk's CRC is checked: a damaged chunk is named
//!   ([`Damage`]: offset, time range, messages lost per topic) and skipped, and reading
//!   goes on at the next readable record.
//! * [`recover`] rewrites a truncated or damaged log into a complete, indexed one that every MCAP
//!   reader accepts (`exc recover`).
//!
//! * [`live`]: the same schemas and JSON for the live view, and its decimation.
//!
//! What this crate is not: it does not subscribe to anything (the recorder process does)
//! and it does not analyse (the report tool does).
//!
//! ```
//! use exc_messages::{channels, MachineState};
//! use exc_record::{McapLog, read_log};
//! let mut bytes = std::io::Cursor::new(Vec::new());
//! let mut log = McapLog::new(&mut bytes, &[("prefix", "exc")]).unwrap();
//! log.write_message(&channels::MACHINE_STATE, &MachineState::default()).unwrap();
//! log.finish(&[]).unwrap();
//! let read = read_log(bytes.get_ref()).unwrap();
//! assert_eq!(read.messages.len(), 1);
//! assert_eq!(read.messages[0].topic, "/machine_state");
//! ```

pub mod live;
pub mod metadata;
mod read;
mod scan;
mod schema;
mod write;

pub use read::{LogMessage, LogSummary, ReadLog, RecoverReport, read_log, recover, visit_log};
pub use scan::Damage;
pub use schema::decode_cloud;
pub use write::{ChannelCounts, McapLog, RECORDER_METADATA, topic_of};

/// What went wrong with a log file.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file could not be created or opened.
    #[error("cannot open {path}: {source}")]
    Open {
        /// The file.
        path: String,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// Writing failed (disk full, file removed, I/O error). What was flushed before stays
    /// readable.
    #[error("cannot write the log: {}", with_causes(.0))]
    Write(#[source] mcap::McapError),
    /// The file is not an MCAP log (or not even its start could be read).
    #[error("not a readable MCAP log: {0}")]
    NotMcap(String),
    /// A message could not be encoded.
    #[error("cannot encode a message of {channel}: {detail}")]
    Encode {
        /// The channel.
        channel: String,
        /// The reason.
        detail: String,
    },
}

/// An error and its causes on one line: mcap's own messages leave the I/O reason (such as
/// "No space left on device") to the source.
fn with_causes(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}
