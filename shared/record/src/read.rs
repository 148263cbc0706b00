//! Reading logs back, whole or truncated, and recovering truncated ones.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use crate::LogError;
use crate::scan::{Damage, Item, walk};

/// One message of a log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogMessage {
    /// Topic, e.g. `/machine_state`.
    pub topic: String,
    /// Schema name, e.g. `exc.MachineState`.
    pub schema: String,
    /// MCAP log time (the message's stamp).
    pub log_time_ns: u64,
    /// The JSON message.
    pub json: serde_json::Value,
}

/// What [`read_log`] found.
#[derive(Debug, Clone, Default)]
pub struct ReadLog {
    /// Every message that could be read, in file order.
    pub messages: Vec<LogMessage>,
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Why reading stopped before the end, if it did (a crash or a full disk leaves the
    /// last chunk unfinished).
    pub truncated: Option<String>,
    /// The stretches that could not be read (a chunk whose CRC fails, a damaged length),
    /// each skipped.
    pub damage: Vec<Damage>,
}

impl ReadLog {
    /// The messages of one topic.
    pub fn topic<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a LogMessage> + 'a {
        self.messages.iter().filter(move |m| m.topic == topic)
    }
}

fn check_magic(bytes: &[u8]) -> Result<(), LogError> {
    if bytes.len() < mcap::MAGIC.len() || !bytes.starts_with(mcap::MAGIC) {
        return Err(LogError::NotMcap(format!(
            "{} bytes without the MCAP magic at the start",
            bytes.len()
        )));
    }
    Ok(())
}

/// Reads every message and metadata record of `bytes`, stopping cleanly at a truncation
/// and reading on past a damaged chunk (which [`ReadLog::damage`] names).
pub fn read_log(bytes: &[u8]) -> Result<ReadLog, LogError> {
    let mut messages = Vec::new();
    let summary = messages_of(bytes, |channel, log_time_ns, data| {
        let json = serde_json::from_slice(data).unwrap_or_else(|error| {
            serde_json::Value::String(format!("undecodable JSON: {error}"))
        });
        messages.push(LogMessage {
            topic: channel.topic.clone(),
            schema: channel
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default(),
            log_time_ns,
            json,
        });
    })?;
    Ok(ReadLog {
        messages,
        metadata: summary.metadata,
        truncated: summary.truncated,
        damage: summary.damage,
    })
}

/// What [`visit_log`] found besides the messages.
#[derive(Debug, Clone, Default)]
pub struct LogSummary {
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Each topic's channel metadata (the writer's header metadata, rate).
    pub channel_metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Why reading stopped before the end, if it did.
    pub truncated: Option<String>,
    /// The stretches that could not be read, each skipped.
    pub damage: Vec<Damage>,
}

/// Streams the messages of `bytes` in file order to `visit(topic, log_time_ns, data)`
/// without keeping them (a long log need not fit in memory as JSON), stopping cleanly at
/// a truncation, which the summary reports.
pub fn visit_log(
    bytes: &[u8],
    mut visit: impl FnMut(&str, u64, &[u8]),
) -> Result<LogSummary, LogError> {
    messages_of(bytes, |channel, log_time_ns, data| {
        visit(&channel.topic, log_time_ns, data)
    })
}

/// The walk both readers share: each message with its channel to `on_message`, the
/// metadata records, channel metadata, truncation and damage into the summary.
fn messages_of(
    bytes: &[u8],
    mut on_message: impl FnMut(&mcap::Channel<'static>, u64, &[u8]),
) -> Result<LogSummary, LogError> {
    check_magic(bytes)?;
    let mut metadata = BTreeMap::new();
    let mut channel_metadata = BTreeMap::new();
    let walked = walk(bytes, |item| {
        match item {
            Item::Message {
                channel,
                header,
                data,
            } => {
                if !channel_metadata.contains_key(&channel.topic) {
                    channel_metadata.insert(channel.topic.clone(), channel.metadata.clone());
                }
                on_message(channel, header.log_time, data);
            }
            Item::Metadata(m) => {
                metadata.insert(m.name, m.metadata);
            }
        }
        Ok(())
    })?;
    Ok(LogSummary {
        metadata,
        channel_metadata,
        truncated: walked.truncated,
        damage: walked.damage,
    })
}

/// What [`recover`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecoverReport {
    /// Messages copied.
    pub messages: u64,
    /// Channels copied.
    pub channels: u64,
    /// Metadata records copied.
    pub metadata: u64,
    /// Where the input stopped being readable, if it did.
    pub truncated: Option<String>,
    /// Last log time copied.
    pub last_log_time_ns: Option<u64>,
    /// The stretches of the input that could not be read and were dropped.
    pub damage: Vec<Damage>,
}

/// Copies every readable schema, channel, message and metadata record of `input` into a
/// new, complete MCAP file on `out`, with a `exc.recovery` metadata record saying what
/// happened.
pub fn recover<W: Write + Seek>(input: &[u8], out: W) -> Result<RecoverReport, LogError> {
    check_magic(input)?;
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("exc")
        .create(out)
        .map_err(LogError::Write)?;
    let mut report = RecoverReport::default();
    let mut channel_ids: BTreeMap<u16, u16> = BTreeMap::new();
    let walked = walk(input, |item| {
        match item {
            Item::Message {
                channel,
                header,
                data,
            } => {
                let id = match channel_ids.get(&channel.id) {
                    Some(id) => *id,
                    None => {
                        let schema_id = match &channel.schema {
                            Some(schema) => writer
                                .add_schema(&schema.name, &schema.encoding, &schema.data)
                                .map_err(LogError::Write)?,
                            None => 0,
                        };
                        let id = writer
                            .add_channel(
                                schema_id,
                                &channel.topic,
                                &channel.message_encoding,
                                &channel.metadata,
                            )
                            .map_err(LogError::Write)?;
                        channel_ids.insert(channel.id, id);
                        report.channels += 1;
                        id
                    }
                };
                writer
                    .write_to_known_channel(
                        &mcap::records::MessageHeader {
                            channel_id: id,
                            ..*header
                        },
                        data,
                    )
                    .map_err(LogError::Write)?;
                report.messages += 1;
                report.last_log_time_ns = Some(header.log_time);
            }
            Item::Metadata(metadata) => {
                writer.write_metadata(&metadata).map_err(LogError::Write)?;
                report.metadata += 1;
            }
        }
        Ok(())
    })?;
    report.truncated = walked.truncated;
    report.damage = walked.damage;
    let mut recovery = BTreeMap::new();
    recovery.insert("messages".to_owned(), report.messages.to_string());
    recovery.insert(
        "truncated".to_owned(),
        report.truncated.clone().unwrap_or_else(|| "no".to_owned()),
    );
    recovery.insert("damaged".to_owned(), report.damage.len().to_string());
    for (i, damage) in report.damage.iter().enumerate() {
        recovery.insert(format!("damage.{i}"), damage.to_string());
    }
    writer
        .write_metadata(&mcap::records::Metadata {
            name: "exc.recovery".to_owned(),
            metadata: recovery,
        })
        .map_err(LogError::Write)?;
    writer.finish().map_err(LogError::Write)?;
    Ok(report)
}
