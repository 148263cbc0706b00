//! Writing the log.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use exc_messages::channels::{Channel, ChannelInfo};
use exc_messages::{Message, Sample};

use crate::LogError;
use crate::schema::schema_for;

/// Name of the metadata record with the recorder's counts.
pub const RECORDER_METADATA: &str = "exc.recorder";

/// The MCAP topic of a channel: `/` + its name (the service prefix is a deployment detail,
/// kept in the file's metadata).
pub fn topic_of(channel: &str) -> String {
    format!("/{channel}")
}

/// Counts for one channel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ChannelCounts {
    /// Messages written.
    pub written: u64,
    /// Messages lost before they reached the log (reported by the subscriber).
    pub dropped: u64,
}

/// Counts bytes on their way to the file, for the recorder's status.
struct Counting<W> {
    inner: W,
    bytes: Arc<AtomicU64>,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Seek> Seek for Counting<W> {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(pos)
    }
}

/// An MCAP log being written.
pub struct McapLog<W: Write + Seek> {
    writer: mcap::Writer<Counting<W>>,
    channels: BTreeMap<&'static str, u16>,
    counts: BTreeMap<&'static str, ChannelCounts>,
    header_metadata: BTreeMap<String, String>,
    buffer: Vec<u8>,
    bytes: Arc<AtomicU64>,
}

impl McapLog<BufWriter<File>> {
    /// Creates `path` (owner read/write only; an existing file is replaced).
    pub fn create(path: &Path, metadata: &[(&str, &str)]) -> Result<Self, LogError> {
        let open_error = |source| LogError::Open {
            path: path.display().to_string(),
            source,
        };
        let file = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(path)
            .map_err(open_error)?;
        // `mode` applies to a new file only: an existing log replaced is made private too.
        file.set_permissions(std::fs::Permissions::from_mode(0o600))
            .map_err(open_error)?;
        let log = Self::new(BufWriter::new(file), metadata)?;
        Ok(log)
    }
}

impl<W: Write + Seek> McapLog<W> {
    /// Starts a log on `out`; `metadata` (prefix, run, version…) goes into the file's
    /// `exc.recorder` record when it is finished, and into every channel's metadata now.
    pub fn new(out: W, metadata: &[(&str, &str)]) -> Result<Self, LogError> {
        let bytes = Arc::new(AtomicU64::new(0));
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("exc")
            .library(concat!("exc-record ", env!("CARGO_PKG_VERSION")))
            .create(Counting {
                inner: out,
                bytes: bytes.clone(),
            })
            .map_err(LogError::Write)?;
        let mut log = Self {
            writer,
            channels: BTreeMap::new(),
            counts: BTreeMap::new(),
            header_metadata: metadata
                .iter()
                .map(|(k, v)| ((*k).to_owned(), (*v).to_owned()))
                .collect(),
            buffer: Vec::with_capacity(4096),
            bytes,
        };
        // Push the file header to disk at once, so even an empty log is recognisable.
        log.flush()?;
        Ok(log)
    }

    fn channel_id(&mut self, info: &'static ChannelInfo) -> Result<u16, LogError> {
        if let Some(id) = self.channels.get(info.name) {
            return Ok(*id);
        }
        let (schema_name, encoding, data) = schema_for(info.kind);
        let schema = self
            .writer
            .add_schema(schema_name, encoding, &data)
            .map_err(LogError::Write)?;
        let mut metadata = self.header_metadata.clone();
        metadata.insert("rate_hz".into(), info.rate_hz.to_string());
        let id = self
            .writer
            .add_channel(schema, &topic_of(info.name), "json", &metadata)
            .map_err(LogError::Write)?;
        self.channels.insert(info.name, id);
        self.counts.entry(info.name).or_default();
        Ok(id)
    }

    /// Appends one sample of `info`'s channel, logged at its own stamp.
    pub fn write(
        &mut self,
        info: &'static ChannelInfo,
        sample: Sample<'_>,
    ) -> Result<(), LogError> {
        let channel_id = self.channel_id(info)?;
        let header = *sample.header();
        crate::live::encode_sample(sample, &mut self.buffer).map_err(|error| LogError::Encode {
            channel: info.name.to_owned(),
            detail: error.to_string(),
        })?;
        self.writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    // MCAP sequence numbers are 32 bits; the full seq is in the JSON header.
                    sequence: header.seq as u32,
                    log_time: header.stamp_ns,
                    publish_time: header.stamp_ns,
                },
                &self.buffer,
            )
            .map_err(LogError::Write)?;
        if let Some(counts) = self.counts.get_mut(info.name) {
            counts.written += 1;
        }
        Ok(())
    }

    /// Appends a typed message (for processes that log without the bus, like `exc sim`).
    pub fn write_message<T: Message>(
        &mut self,
        channel: &Channel<T>,
        message: &T,
    ) -> Result<(), LogError> {
        self.write(channel.info(), Sample::Message(message))
    }

    /// Records that `dropped` messages of `channel` were lost before reaching the log
    /// (the total so far, as the subscriber counts it).
    pub fn set_dropped(&mut self, channel: &'static str, dropped: u64) {
        self.counts.entry(channel).or_default().dropped = dropped;
    }

    /// Records the subscriber's loss total of `channel`, warning when it grew: messages
    /// lost before they reached the log. Returns how many were newly lost.
    pub fn update_dropped(&mut self, channel: &'static str, dropped: u64) -> u64 {
        let entry = self.counts.entry(channel).or_default();
        let lost_now = dropped.saturating_sub(entry.dropped);
        entry.dropped = entry.dropped.max(dropped);
        if lost_now > 0 {
            let lost_total = entry.dropped;
            tracing::warn!(
                channel,
                lost_now,
                lost_total,
                "recorder fell behind: messages lost before they reached the log"
            );
        }
        lost_now
    }

    /// The recorder's status: messages and bytes written, per channel what was written
    /// and lost (as many channels as the status holds).
    pub fn status(&self) -> exc_messages::RecorderStatus {
        let mut status = exc_messages::RecorderStatus {
            messages_written: self.counts.values().map(|c| c.written).sum(),
            bytes_written: self.bytes_written(),
            ..Default::default()
        };
        for (name, counts) in &self.counts {
            let entry = exc_messages::ChannelStats {
                channel: exc_messages::Name::new(name),
                received: counts.written,
                dropped: counts.dropped,
            };
            if status.channels.push(entry).is_err() {
                break;
            }
        }
        status
    }

    /// Counts per channel.
    pub fn counts(&self) -> &BTreeMap<&'static str, ChannelCounts> {
        &self.counts
    }

    /// Bytes handed to the output so far.
    pub fn bytes_written(&self) -> u64 {
        self.bytes.load(Ordering::Relaxed)
    }

    /// Closes the open chunk and pushes it to the operating system: after this returns, a
    /// crash of this process loses nothing written before the call.
    pub fn flush(&mut self) -> Result<(), LogError> {
        self.writer.flush().map_err(LogError::Write)
    }

    /// Writes the `exc.recorder` metadata (counts per channel, `extra`) and the summary.
    pub fn finish(mut self, extra: &[(&str, &str)]) -> Result<W, LogError> {
        let mut metadata = self.header_metadata.clone();
        for (name, counts) in &self.counts {
            metadata.insert(format!("written.{name}"), counts.written.to_string());
            metadata.insert(format!("dropped.{name}"), counts.dropped.to_string());
        }
        let dropped: u64 = self.counts.values().map(|c| c.dropped).sum();
        metadata.insert("dropped_total".into(), dropped.to_string());
        for (key, value) in extra {
            metadata.insert((*key).to_owned(), (*value).to_owned());
        }
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: RECORDER_METADATA.to_owned(),
                metadata,
            })
            .map_err(LogError::Write)?;
        self.writer.finish().map_err(LogError::Write)?;
        let mut out = self.writer.into_inner();
        out.flush().map_err(|e| LogError::Write(e.into()))?;
        Ok(out.inner)
    }
}
