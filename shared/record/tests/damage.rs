//! A damaged log is read as far as it can be: a chunk whose CRC fails or whose length is
//! wrong is named and skipped, and everything after it is read.

#![allow(clippy::unwrap_used)]

mod common;

use common::state;

use std::io::Cursor;

use exc_messages::channels;
use exc_messages::{Header, Heartbeat, Name};
use exc_record::{McapLog, read_log, recover};

const CHUNK: u8 = 0x06;

/// A finished log of 1000 states and 100 heartbeats in chunks of 100 states (+ 10
/// heartbeats), the summary written if `finish`.
fn log(finish: bool) -> Vec<u8> {
    log_of(1_000, finish)
}

fn log_of(states: u64, finish: bool) -> Vec<u8> {
    let mut bytes = Cursor::new(Vec::new());
    let mut log = McapLog::new(&mut bytes, &[("prefix", "test")]).unwrap();
    for seq in 0..states {
        log.write_message(&channels::MACHINE_STATE, &state(seq))
            .unwrap();
        if seq % 10 == 0 {
            let beat = Heartbeat {
                header: Header {
                    seq: seq / 10,
                    stamp_ns: 1_000_000 * seq,
                    source: Name::new("test"),
                },
                ..Default::default()
            };
            log.write_message(&channels::HEARTBEAT, &beat).unwrap();
        }
        if (seq + 1) % 100 == 0 {
            log.flush().unwrap();
        }
    }
    if finish {
        log.finish(&[]).unwrap();
    } else {
        std::mem::forget(log);
    }
    bytes.into_inner()
}

/// (offset, opcode, body length) of every record after the magic, up to the footer.
fn records(bytes: &[u8]) -> Vec<(usize, u8, usize)> {
    let mut out = Vec::new();
    let mut pos = 8;
    while pos + 9 <= bytes.len() {
        let opcode = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if pos + 9 + len > bytes.len() {
            break;
        }
        out.push((pos, opcode, len));
        pos += 9 + len;
        if opcode == 0x02 {
            break;
        }
    }
    out
}

fn chunks(bytes: &[u8]) -> Vec<(usize, usize)> {
    records(bytes)
        .into_iter()
        .filter(|r| r.1 == CHUNK)
        .map(|r| (r.0, r.2))
        .collect()
}

#[test]
fn a_flipped_byte_in_a_chunk_is_named_and_only_that_chunk_is_lost() {
    for finish in [true, false] {
        let mut bytes = log(finish);
        let chunks = chunks(&bytes);
        assert_eq!(chunks.len(), 10, "one chunk per 100 states");
        // The fourth chunk holds states 300..399 and heartbeats 30..39.
        let (offset, len) = chunks[3];
        bytes[offset + 9 + len - 20] ^= 0x10;
        let read = read_log(&bytes).unwrap();
        assert_eq!(read.damage.len(), 1, "finish {finish}: {:?}", read.damage);
        let damage = &read.damage[0];
        assert_eq!(damage.offset, offset as u64);
        assert!(damage.reason.contains("chunk"), "{}", damage.reason);
        assert_eq!(damage.lost["/machine_state"], 100);
        assert_eq!(damage.lost["/heartbeat"], 10);
        assert_eq!(damage.time_range_ns, Some((300_000_000, 399_000_000)));
        let states = read.topic("/machine_state").count();
        assert_eq!(states, 900, "every other chunk is read");
        let text = damage.to_string();
        assert!(text.contains(&format!("bytes {offset}..")), "{text}");
        assert!(text.contains("0.300..0.399 s"), "{text}");
    }
}

#[test]
fn a_damaged_chunk_length_is_read_by_the_chunks_contents() {
    let clean = log(true);
    let (offset, len) = chunks(&clean)[0];
    for wrong in [
        u64::MAX,
        (clean.len() as u64) * 2,
        3 * len as u64,
        len as u64 - 10,
        3,
        0,
    ] {
        let mut bytes = clean.clone();
        bytes[offset + 1..offset + 9].copy_from_slice(&wrong.to_le_bytes());
        let read = read_log(&bytes).unwrap();
        assert_eq!(
            read.topic("/machine_state").count(),
            1_000,
            "length {wrong}: {:?} {:?}",
            read.damage,
            read.truncated
        );
        assert_eq!(read.damage.len(), 1, "length {wrong}: {:?}", read.damage);
        assert_eq!(read.damage[0].offset, offset as u64 + 1);
        assert!(read.damage[0].reason.contains("nothing lost"));
        assert_eq!(read.truncated, None);
        // With the contents damaged as well, only that chunk is lost.
        bytes[offset + 9 + len / 2] ^= 0x20;
        let read = read_log(&bytes).unwrap();
        assert_eq!(read.topic("/machine_state").count(), 900, "length {wrong}");
        assert_eq!(read.damage.len(), 1, "length {wrong}: {:?}", read.damage);
        assert_eq!(read.damage[0].offset, offset as u64);
        assert_eq!(read.damage[0].lost_messages(), 110, "{}", read.damage[0]);
    }
}

#[test]
fn recover_keeps_every_readable_message_and_records_what_it_dropped() {
    let mut bytes = log(true);
    let (offset, len) = chunks(&bytes)[6];
    bytes[offset + 9 + len / 2] ^= 0xff;
    let mut fixed = Cursor::new(Vec::new());
    let report = recover(&bytes, &mut fixed).unwrap();
    assert_eq!(report.messages, 900 + 90);
    assert_eq!(report.damage.len(), 1);
    assert_eq!(report.damage[0].lost_messages(), 110);
    // The output is whole and clean: a strict reader with CRC checks accepts it.
    let strict = mcap::MessageStream::new_with_options(
        fixed.get_ref(),
        mcap::read::Options::ValidateChunkCrcs.into(),
    )
    .unwrap();
    assert_eq!(strict.map(Result::unwrap).count(), 990);
    let read = read_log(fixed.get_ref()).unwrap();
    assert!(read.damage.is_empty());
    let recovery = &read.metadata["exc.recovery"];
    assert_eq!(recovery["damaged"], "1");
    assert!(recovery["damage.0"].contains("110") || recovery["damage.0"].contains("lost"));
    assert!(recovery["damage.0"].contains(&format!("bytes {offset}..")));
}

#[test]
fn a_changed_byte_between_chunks_fails_the_data_section_crc() {
    let mut bytes = log(true);
    // A message index record (after the first chunk) is covered by no chunk CRC.
    let (offset, _, len) = records(&bytes)
        .into_iter()
        .find(|r| r.1 == 0x07 && r.2 > 20)
        .unwrap();
    bytes[offset + 9 + len - 1] ^= 0x01;
    let read = read_log(&bytes).unwrap();
    assert_eq!(read.topic("/machine_state").count(), 1_000);
    assert_eq!(read.damage.len(), 1);
    assert!(
        read.damage[0].reason.contains("data section"),
        "{}",
        read.damage[0]
    );
}

/// The bad-input suite's MCAP part: every record kind with a flipped byte, a length out
/// of range, and the log cut at every record boundary. Nothing panics, what is read is
/// what was written, and damage or truncation is said.
#[test]
fn every_record_damaged_or_cut_reads_without_panic_and_says_so() {
    let clean = log_of(300, true);
    let all = read_log(&clean).unwrap();
    assert!(all.damage.is_empty() && all.truncated.is_none());
    let total = all.messages.len();
    let mut cases = 0;
    for (offset, opcode, len) in records(&clean) {
        let mut variants = Vec::new();
        if len > 0 {
            let mut flipped = clean.clone();
            flipped[offset + 9 + len / 2] ^= 0x5a;
            variants.push(("flipped body", flipped));
        }
        let mut op = clean.clone();
        op[offset] = 0x42;
        variants.push(("unknown opcode", op));
        for wrong in [u64::MAX, u64::MAX / 2, clean.len() as u64, 1] {
            let mut length = clean.clone();
            length[offset + 1..offset + 9].copy_from_slice(&wrong.to_le_bytes());
            variants.push(("length", length));
        }
        variants.push(("cut before", clean[..offset].to_vec()));
        variants.push(("cut inside", clean[..offset + 9 + len / 2].to_vec()));
        for (what, bytes) in variants {
            cases += 1;
            let read = read_log(&bytes).unwrap();
            let same = read.messages.len() == total && read.messages == all.messages;
            assert!(
                same || !read.damage.is_empty() || read.truncated.is_some(),
                "{what} at record {opcode:#04x} @ {offset}: {} of {total} messages and no word",
                read.messages.len()
            );
            // Every message read is one that was written, in order.
            let mut written = all.messages.iter();
            for message in &read.messages {
                assert!(
                    written.any(|w| w == message),
                    "{what} at {offset}: a message that was not written"
                );
            }
            recover(&bytes, Cursor::new(Vec::new())).unwrap();
        }
    }
    assert!(cases > 100, "{cases} cases");
}
