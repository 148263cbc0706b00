//! A tolerant walk over the records of an MCAP file: every chunk's CRC is checked, a
//! damaged record is named and skipped, and reading goes on at the next record that can be
//! read (found by a scan for a chunk whose CRC holds, a message index, a metadata record or
//! the data end). The summary, when the file still has one, supplies the channel
//! definitions a damaged chunk took with it.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::sync::Arc;

use mcap::records::{self, Record, op};

use crate::LogError;

/// A stretch of a log that could not be read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// Byte offset of the first record that could not be read.
    pub offset: u64,
    /// Bytes skipped to the next readable record.
    pub length: u64,
    /// What was wrong with it.
    pub reason: String,
    /// Log times of the lost messages (first, last), where the chunk's header or its
    /// message index survived.
    pub time_range_ns: Option<(u64, u64)>,
    /// Lost messages per topic, where the chunk's message index survived.
    pub lost: BTreeMap<String, u64>,
}

impl Damage {
    /// Messages known to be lost in this stretch.
    pub fn lost_messages(&self) -> u64 {
        self.lost.values().sum()
    }

    fn widen(&mut self, log_time_ns: u64) {
        self.time_range_ns = Some(match self.time_range_ns {
            Some((first, last)) => (first.min(log_time_ns), last.max(log_time_ns)),
            None => (log_time_ns, log_time_ns),
        });
    }
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "bytes {}..{} ({})",
            self.offset,
            self.offset + self.length,
            self.reason
        )?;
        if let Some((first, last)) = self.time_range_ns {
            write!(
                f,
                ", log time {:.3}..{:.3} s",
                first as f64 * 1e-9,
                last as f64 * 1e-9
            )?;
        }
        if self.lost.is_empty() {
            write!(f, ", messages lost unknown")
        } else {
            let lost: Vec<String> = self
                .lost
                .iter()
                .map(|(topic, n)| format!("{n} {topic}"))
                .collect();
            write!(f, ", lost {}", lost.join(", "))
        }
    }
}

/// One readable item of a log, in file order.
pub(crate) enum Item<'a> {
    Message {
        channel: &'a Arc<mcap::Channel<'static>>,
        header: &'a records::MessageHeader,
        data: &'a [u8],
    },
    Metadata(records::Metadata),
}

/// What [`walk`] found besides the items.
#[derive(Debug, Default)]
pub(crate) struct Walked {
    pub damage: Vec<Damage>,
    pub truncated: Option<String>,
}

#[derive(Default)]
struct Definitions {
    schemas: HashMap<u16, Arc<mcap::Schema<'static>>>,
    channels: HashMap<u16, Arc<mcap::Channel<'static>>>,
}

impl Definitions {
    fn topic(&self, id: u16) -> String {
        self.channels.get(&id).map_or_else(
            || format!("channel #{id} (definition lost)"),
            |c| c.topic.clone(),
        )
    }

    fn add(&mut self, record: &Record<'static>) {
        match record {
            Record::Schema { header, data } => {
                self.schemas.insert(
                    header.id,
                    Arc::new(mcap::Schema {
                        id: header.id,
                        name: header.name.clone(),
                        encoding: header.encoding.clone(),
                        data: data.clone(),
                    }),
                );
            }
            Record::Channel(channel) => {
                self.channels.insert(
                    channel.id,
                    Arc::new(mcap::Channel {
                        id: channel.id,
                        topic: channel.topic.clone(),
                        schema: self.schemas.get(&channel.schema_id).cloned(),
                        message_encoding: channel.message_encoding.clone(),
                        metadata: channel.metadata.clone(),
                    }),
                );
            }
            _ => {}
        }
    }
}

const RECORD_HEADER: usize = 9;

/// The largest chunk (uncompressed) a reader accepts: the recorder closes a chunk at least
/// every second, ≈ 1 MB at the contract's rates, so 256 MiB is far beyond any real one.
const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// A record's opcode, body and the offset just past it.
type RawRecord<'a> = (u8, &'a [u8], usize);

/// The record at `pos`, or why there is none.
fn record_at(bytes: &[u8], pos: usize) -> Result<RawRecord<'_>, String> {
    let rest = bytes.len() - pos;
    if rest < RECORD_HEADER {
        return Err(format!("{rest} bytes, too few for a record header"));
    }
    let opcode = bytes[pos];
    let length = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().expect("8 bytes"));
    if length > (rest - RECORD_HEADER) as u64 {
        return Err(format!(
            "a record (opcode {opcode:#04x}) of {length} bytes where {} remain",
            rest - RECORD_HEADER
        ));
    }
    let end = pos + RECORD_HEADER + length as usize;
    Ok((opcode, &bytes[pos + RECORD_HEADER..end], end))
}

/// The records of a chunk, decompressed and checked against its CRC.
fn chunk_records(body: &[u8]) -> Result<(records::ChunkHeader, Vec<Record<'static>>), String> {
    let (header, data) = match mcap::parse_record(op::CHUNK, body) {
        Ok(Record::Chunk { header, data }) => (header, data),
        Ok(_) => unreachable!("parse_record keeps the opcode"),
        Err(e) => return Err(format!("a chunk that does not parse: {e}")),
    };
    // The decompressor allocates what the header claims: a damaged size must not take the
    // machine's memory.
    if header.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(format!(
            "a chunk claiming {} bytes uncompressed (more than the {MAX_CHUNK_BYTES} a reader accepts)",
            header.uncompressed_size
        ));
    }
    let raw = match header.compression.as_str() {
        "" => data.into_owned(),
        "zstd" => zstd::bulk::decompress(&data, header.uncompressed_size as usize)
            .map_err(|e| format!("a chunk that does not decompress: {e}"))?,
        other => {
            return Err(format!(
                "a chunk compressed with {other:?}, which exc does not read"
            ));
        }
    };
    if raw.len() as u64 != header.uncompressed_size {
        return Err(format!(
            "a chunk of {} bytes uncompressed where its header says {}",
            raw.len(),
            header.uncompressed_size
        ));
    }
    if header.uncompressed_crc != 0 {
        let computed = crc32fast::hash(&raw);
        if computed != header.uncompressed_crc {
            return Err(format!(
                "a chunk whose CRC does not match (saved {:#010x}, computed {computed:#010x})",
                header.uncompressed_crc
            ));
        }
    }
    let mut records = Vec::new();
    let mut pos = 0;
    while pos < raw.len() {
        let (opcode, body, end) =
            record_at(&raw, pos).map_err(|e| format!("a chunk with {e} inside"))?;
        let record = mcap::parse_record(opcode, body)
            .map_err(|e| format!("a chunk with a record that does not parse: {e}"))?;
        records.push(record.into_owned());
        pos = end;
    }
    Ok((header, records))
}

/// A chunk at `pos` whose length field disagrees with its contents but whose contents
/// are whole and pass their CRC: read by its contents (the record and a note of the
/// damaged field, nothing lost).
fn repaired_chunk(bytes: &[u8], pos: usize) -> Option<(RawRecord<'_>, Damage)> {
    if bytes.get(pos) != Some(&op::CHUNK) || bytes.len() < pos + RECORD_HEADER {
        return None;
    }
    let claimed = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().expect("8 bytes"));
    let available = &bytes[pos + RECORD_HEADER..];
    // Start and end time, size, CRC; the compression string; the compressed size.
    let name = u32_at(available, 28)?;
    let at = 32 + name;
    let compressed = u64::from_le_bytes(available.get(at..at + 8)?.try_into().ok()?);
    let natural = (at as u64 + 8).checked_add(compressed)?;
    if natural == claimed || natural > available.len() as u64 {
        return None;
    }
    let body = &available[..natural as usize];
    chunk_records(body).ok()?;
    let end = pos + RECORD_HEADER + body.len();
    Some((
        (op::CHUNK, body, end),
        Damage {
            offset: pos as u64 + 1,
            length: 8,
            reason: format!(
                "a chunk's length field says {claimed} bytes, its contents {natural}: \
                 read by its contents, nothing lost"
            ),
            time_range_ns: None,
            lost: BTreeMap::new(),
        },
    ))
}

fn u32_at(body: &[u8], at: usize) -> Option<usize> {
    Some(u32::from_le_bytes(body.get(at..at + 4)?.try_into().ok()?) as usize)
}

/// Whether a record that reading can go on from starts at `pos`: one whose own structure
/// checks it (a chunk's CRC, a message index's or metadata record's lengths), so that the
/// scan does not land inside the bytes of a damaged one.
fn resumes_at(bytes: &[u8], pos: usize, known: &Definitions) -> bool {
    let Ok((opcode, body, _)) = record_at(bytes, pos) else {
        return false;
    };
    match opcode {
        op::CHUNK => {
            body.len() > 28
                && u32::from_le_bytes(body[24..28].try_into().expect("4 bytes")) != 0
                && chunk_records(body).is_ok()
        }
        op::MESSAGE_INDEX => {
            body.len() >= 6
                && known
                    .channels
                    .contains_key(&u16::from_le_bytes([body[0], body[1]]))
                && u32_at(body, 2).is_some_and(|n| n % 16 == 0 && 6 + n == body.len())
        }
        op::METADATA => u32_at(body, 0).is_some_and(|name| {
            u32_at(body, 4 + name).is_some_and(|map| 8 + name + map == body.len())
                && mcap::parse_record(op::METADATA, body).is_ok()
        }),
        op::DATA_END => body.len() == 4,
        op::FOOTER => body.len() == 20,
        _ => false,
    }
}

/// Walks the data section of `bytes` (which starts with the MCAP magic), handing every
/// readable message and metadata record to `each` in file order.
pub(crate) fn walk(
    bytes: &[u8],
    mut each: impl FnMut(Item<'_>) -> Result<(), LogError>,
) -> Result<Walked, LogError> {
    let mut walked = Walked::default();
    let mut known = Definitions::default();
    // A finished log repeats its definitions in the summary: a damaged chunk then takes
    // none of them with it.
    if let Ok(Some(summary)) = mcap::Summary::read(bytes) {
        known.schemas = summary.schemas.clone();
        known.channels = summary.channels.clone();
    }
    // The damage the message indexes that follow describe (they come after their chunk).
    let mut indexes_of: Option<usize> = None;
    let mut pos = mcap::MAGIC.len();
    let mut finished = false;
    while pos < bytes.len() {
        let failure: Option<(String, Option<(u64, u64)>)> = match repaired_chunk(bytes, pos)
            .map(|(record, damage)| {
                walked.damage.push(damage);
                Ok(record)
            })
            .unwrap_or_else(|| record_at(bytes, pos))
        {
            Err(reason) => Some((reason, None)),
            Ok((opcode, body, end)) => {
                let outcome = match opcode {
                    op::CHUNK => match chunk_records(body) {
                        Ok((_, records)) => {
                            indexes_of = None;
                            for record in &records {
                                take(record, &mut known, &mut walked, (pos, end), &mut each)?;
                            }
                            Ok(())
                        }
                        Err(reason) => {
                            // The header may still say when its messages were.
                            let span = match mcap::parse_record(op::CHUNK, body) {
                                Ok(Record::Chunk { header, .. })
                                    if header.message_start_time <= header.message_end_time =>
                                {
                                    Some((header.message_start_time, header.message_end_time))
                                }
                                _ => None,
                            };
                            Err((reason, span))
                        }
                    },
                    op::MESSAGE_INDEX => {
                        if let (Some(i), Ok(Record::MessageIndex(index))) =
                            (indexes_of, mcap::parse_record(opcode, body))
                        {
                            let topic = known.topic(index.channel_id);
                            let damage = &mut walked.damage[i];
                            *damage.lost.entry(topic).or_default() += index.records.len() as u64;
                            for entry in &index.records {
                                damage.widen(entry.log_time);
                            }
                        }
                        Ok(())
                    }
                    op::METADATA => match mcap::parse_record(opcode, body) {
                        Ok(Record::Metadata(metadata)) => {
                            indexes_of = None;
                            each(Item::Metadata(metadata))?;
                            Ok(())
                        }
                        _ => Err(("a metadata record that does not parse".to_owned(), None)),
                    },
                    op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                        match mcap::parse_record(opcode, body) {
                            Ok(record) => {
                                let record = record.into_owned();
                                take(&record, &mut known, &mut walked, (pos, end), &mut each)?;
                                Ok(())
                            }
                            Err(e) => Err((format!("a record that does not parse: {e}"), None)),
                        }
                    }
                    op::DATA_END => {
                        finished = true;
                        // The data section's CRC covers what no chunk CRC does (the records
                        // between chunks); it is only news if nothing was found damaged.
                        let saved = u32_at(body, 0).unwrap_or(0) as u32;
                        if saved != 0 && walked.damage.is_empty() {
                            let computed = crc32fast::hash(&bytes[..pos]);
                            if computed != saved {
                                walked.damage.push(Damage {
                                    offset: mcap::MAGIC.len() as u64,
                                    length: (pos - mcap::MAGIC.len()) as u64,
                                    reason: format!(
                                        "the data section's CRC does not match (saved {saved:#010x}, \
                                         computed {computed:#010x}): a byte outside the chunks changed"
                                    ),
                                    time_range_ns: None,
                                    lost: BTreeMap::new(),
                                });
                            }
                        }
                        Ok(())
                    }
                    op::FOOTER => {
                        finished = true;
                        Ok(())
                    }
                    // Private records (0x80 and up) and the rest of the known kinds carry
                    // nothing a reader of exc's logs needs.
                    op::HEADER..=op::SUMMARY_OFFSET | 0x80..=0xff => Ok(()),
                    unknown => Err((format!("an unknown opcode {unknown:#04x}"), None)),
                };
                match outcome {
                    Ok(()) if finished => break,
                    Ok(()) => {
                        pos = end;
                        None
                    }
                    Err(failure) => Some(failure),
                }
            }
        };
        let Some((reason, span)) = failure else {
            continue;
        };
        // Resume at the next record that can be read.
        let resume = (pos + 1..bytes.len()).find(|&q| resumes_at(bytes, q, &known));
        match resume {
            Some(next) => {
                walked.damage.push(Damage {
                    offset: pos as u64,
                    length: (next - pos) as u64,
                    reason,
                    time_range_ns: span,
                    lost: BTreeMap::new(),
                });
                indexes_of = Some(walked.damage.len() - 1);
                pos = next;
            }
            None => {
                walked.truncated = Some(format!(
                    "the log ends in an unreadable record at byte {pos} ({reason})"
                ));
                finished = true;
                break;
            }
        }
    }
    if !finished && walked.truncated.is_none() {
        walked.truncated = Some(format!(
            "the log ends at byte {} without its summary",
            bytes.len()
        ));
    }
    Ok(walked)
}

/// A schema or channel definition is kept, a message handed on (or counted lost when its
/// channel's definition is).
fn take(
    record: &Record<'static>,
    known: &mut Definitions,
    walked: &mut Walked,
    (pos, end): (usize, usize),
    each: &mut impl FnMut(Item<'_>) -> Result<(), LogError>,
) -> Result<(), LogError> {
    match record {
        Record::Message { header, data } => match known.channels.get(&header.channel_id) {
            Some(channel) => each(Item::Message {
                channel,
                header,
                data,
            }),
            None => {
                orphan(walked, header, known, pos, end);
                Ok(())
            }
        },
        other => {
            known.add(other);
            Ok(())
        }
    }
}

/// A message whose channel's definition was lost (in a damaged chunk, with no summary).
fn orphan(
    walked: &mut Walked,
    header: &records::MessageHeader,
    known: &Definitions,
    pos: usize,
    end: usize,
) {
    let topic = known.topic(header.channel_id);
    let at_this_record = walked
        .damage
        .last()
        .is_some_and(|d| d.offset == pos as u64 && d.reason.starts_with("messages of"));
    if !at_this_record {
        walked.damage.push(Damage {
            offset: pos as u64,
            length: (end - pos) as u64,
            reason: "messages of a channel whose definition was in a damaged chunk".to_owned(),
            time_range_ns: None,
            lost: BTreeMap::new(),
        });
    }
    let damage = walked.damage.last_mut().expect("pushed");
    *damage.lost.entry(topic).or_default() += 1;
    damage.widen(header.log_time);
}
