//! The log survives what a crash or a full disk does to it.

#![allow(clippy::unwrap_used)]

mod common;

use common::state;

use std::io::{Cursor, Seek, SeekFrom, Write};

use exc_messages::channels;
use exc_messages::{Heartbeat, LidarPoint, Name, PointCloudHeader, Sample};
use exc_record::{LogError, McapLog, RECORDER_METADATA, decode_cloud, read_log, recover};

/// Writes `n` states, flushing every `flush_every`, and returns the bytes without finishing
/// (as a killed recorder leaves them) plus the byte length at each flush.
fn unfinished_log(n: u64, flush_every: u64) -> (Vec<u8>, Vec<(u64, usize)>) {
    let out = SharedBuffer::default();
    let mut log = McapLog::new(out.clone(), &[("prefix", "test")]).unwrap();
    let mut flushes = Vec::new();
    for seq in 0..n {
        log.write_message(&channels::MACHINE_STATE, &state(seq))
            .unwrap();
        if (seq + 1) % flush_every == 0 {
            log.flush().unwrap();
            flushes.push((seq + 1, out.len()));
        }
    }
    // Half a chunk more, never flushed: lost with the "crash".
    std::mem::forget(log);
    (out.bytes(), flushes)
}

#[derive(Clone, Default)]
struct SharedBuffer(std::rc::Rc<std::cell::RefCell<Cursor<Vec<u8>>>>);

impl SharedBuffer {
    fn len(&self) -> usize {
        self.0.borrow().get_ref().len()
    }
    fn bytes(&self) -> Vec<u8> {
        self.0.borrow().get_ref().clone()
    }
}

impl Write for SharedBuffer {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.borrow_mut().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for SharedBuffer {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.0.borrow_mut().seek(pos)
    }
}

#[test]
fn finished_log_holds_every_message_and_the_counts() {
    let mut out = Cursor::new(Vec::new());
    let mut log = McapLog::new(&mut out, &[("prefix", "test")]).unwrap();
    for seq in 0..500 {
        log.write_message(&channels::MACHINE_STATE, &state(seq))
            .unwrap();
    }
    log.write_message(&channels::HEARTBEAT, &Heartbeat::default())
        .unwrap();
    log.set_dropped("machine_state", 3);
    log.finish(&[("stopped", "signal")]).unwrap();
    let read = read_log(out.get_ref()).unwrap();
    assert_eq!(read.truncated, None);
    let states: Vec<_> = read.topic("/machine_state").collect();
    assert_eq!(states.len(), 500);
    assert_eq!(states[42].log_time_ns, 42_000_000);
    assert_eq!(states[42].schema, "exc.MachineState");
    assert_eq!(states[42].json["header"]["seq"], 42);
    let meta = &read.metadata[RECORDER_METADATA];
    assert_eq!(meta["written.machine_state"], "500");
    assert_eq!(meta["dropped.machine_state"], "3");
    assert_eq!(meta["dropped_total"], "3");
    assert_eq!(meta["stopped"], "signal");
    assert_eq!(meta["prefix"], "test");
}

#[test]
fn a_killed_log_keeps_everything_flushed_and_recovers() {
    let (bytes, flushes) = unfinished_log(2_050, 500);
    let read = read_log(&bytes).unwrap();
    // Every flushed message is there; the unflushed 50 are not.
    assert_eq!(read.messages.len(), 2_000);
    let (flushed, _) = flushes.last().unwrap();
    assert_eq!(read.messages.len() as u64, *flushed);
    let mut fixed = Cursor::new(Vec::new());
    let report = recover(&bytes, &mut fixed).unwrap();
    assert_eq!(report.messages, 2_000);
    assert_eq!(report.last_log_time_ns, Some(1_999_000_000));
    // The recovered file is complete: a strict reader (end magic, summary) accepts it.
    let strict = mcap::MessageStream::new(fixed.get_ref()).unwrap();
    assert_eq!(strict.count(), 2_000);
    let summary = mcap::Summary::read(fixed.get_ref())
        .unwrap()
        .expect("summary");
    assert_eq!(summary.stats.unwrap().message_count, 2_000);
    let read = read_log(fixed.get_ref()).unwrap();
    assert_eq!(read.truncated, None);
    assert!(read.metadata.contains_key("exc.recovery"));
}

#[test]
fn a_log_cut_anywhere_reads_up_to_the_last_whole_chunk() {
    let (bytes, flushes) = unfinished_log(1_000, 100);
    for (flushed, len) in flushes {
        for cut in [len, len + 1, len + 37] {
            let cut = cut.min(bytes.len());
            let read = read_log(&bytes[..cut]).unwrap();
            assert!(
                read.messages.len() as u64 >= flushed,
                "cut at {cut}: {} < {flushed}",
                read.messages.len()
            );
            let mut fixed = Cursor::new(Vec::new());
            let report = recover(&bytes[..cut], &mut fixed).unwrap();
            assert_eq!(report.messages, read.messages.len() as u64);
        }
    }
}

#[test]
fn garbage_is_refused_with_a_reason() {
    let error = read_log(b"not an mcap file at all").unwrap_err();
    assert!(matches!(error, LogError::NotMcap(_)), "{error}");
    let error = recover(b"", Cursor::new(Vec::new())).unwrap_err();
    assert!(error.to_string().contains("MCAP"), "{error}");
}

/// A writer that fails like a full disk after `limit` bytes.
struct FullDisk {
    inner: SharedBuffer,
    limit: usize,
}

impl Write for FullDisk {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.inner.len() + buf.len() > self.limit {
            return Err(std::io::Error::from_raw_os_error(libc_enospc()));
        }
        self.inner.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for FullDisk {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(pos)
    }
}

fn libc_enospc() -> i32 {
    28 // ENOSPC on Linux
}

#[test]
fn a_full_disk_is_a_clear_error_and_what_was_flushed_stays_readable() {
    let inner = SharedBuffer::default();
    let mut log = McapLog::new(
        FullDisk {
            inner: inner.clone(),
            limit: 60_000,
        },
        &[],
    )
    .unwrap();
    let mut flushed = 0;
    let mut error = None;
    for seq in 0..100_000 {
        if let Err(e) = log.write_message(&channels::MACHINE_STATE, &state(seq)) {
            error = Some(e);
            break;
        }
        if (seq + 1) % 200 == 0 {
            match log.flush() {
                Ok(()) => flushed = seq + 1,
                Err(e) => {
                    error = Some(e);
                    break;
                }
            }
        }
    }
    let error = error.expect("the disk fills up");
    assert!(error.to_string().contains("No space left"), "{error}");
    std::mem::forget(log);
    let read = read_log(&inner.bytes()).unwrap();
    assert!(flushed > 0);
    assert!(
        read.messages.len() as u64 >= flushed,
        "{} < {flushed}",
        read.messages.len()
    );
}

#[test]
fn an_unwritable_path_names_the_path() {
    let error = McapLog::create(std::path::Path::new("/nonexistent/dir/run.mcap"), &[])
        .err()
        .unwrap();
    let text = error.to_string();
    assert!(text.contains("/nonexistent/dir/run.mcap"), "{text}");
}

#[test]
fn log_files_are_private_to_the_user() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let log = McapLog::create(&path, &[]).unwrap();
    log.finish(&[]).unwrap();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);
    // Issue 13: an existing, world-readable log recorded over stayed 0644.
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    let log = McapLog::create(&path, &[]).unwrap();
    log.finish(&[]).unwrap();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(
        mode, 0o600,
        "a log recorded over an existing file is private too"
    );
}

#[test]
fn point_clouds_are_foxglove_point_clouds() {
    let mut out = Cursor::new(Vec::new());
    let mut log = McapLog::new(&mut out, &[]).unwrap();
    let info = channels::find(channels::POINT_CLOUD_NAME).unwrap();
    let points = vec![
        LidarPoint {
            x_m: 4.0,
            y_m: 0.1,
            z_m: -2.0,
            intensity: 0.7
        };
        10
    ];
    let header = PointCloudHeader {
        frame_id: Name::new("machine"),
        ..Default::default()
    };
    log.write(info, Sample::Cloud(&header, &points)).unwrap();
    log.finish(&[]).unwrap();
    let read = read_log(out.get_ref()).unwrap();
    let cloud = &read.messages[0];
    assert_eq!(cloud.schema, "foxglove.PointCloud");
    assert_eq!(cloud.json["frame_id"], "machine");
    assert_eq!(decode_cloud(&cloud.json).unwrap(), points);
}
