//! The recorder process (DESIGN §1.6, §11): subscribes to every channel of the contract
//! that exists under its prefix — also those that appear later — and writes them to one
//! MCAP file. Chunks are flushed at least every second, so a crash of anything, itself
//! included, loses at most that much; `exc recover` completes a killed file. Messages lost
//! before the recorder read them are counted per channel, logged as warnings, published in
//! its status and written into the file's metadata.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use clap::Parser;

use exc_bus::{AnySubscriber, Bus, Clock, Flow, ProcessLoop, RealtimeClock, Replay, monotonic_ns};
use exc_messages::channels::{self, ChannelInfo};
use exc_messages::{ChannelStats, Name, RecorderStatus};
use exc_record::McapLog;

#[derive(Parser)]
#[command(name = "exc-recorder", about = "Record every channel to MCAP")]
struct Args {
    /// The log file to write (replaced if it exists; created owner-only).
    #[arg(long)]
    out: PathBuf,
    /// Close and flush a chunk at least this often, in ms (10-1000).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(10..=1000))]
    flush_ms: u64,
}

/// How often waiting samples are moved to the log: 5 ms keeps a 1 kHz channel's queue
/// (one second deep) nearly empty even when the run goes 100x faster than real time.
const DRAIN_PERIOD: Duration = Duration::from_millis(5);
/// How often the bus is searched for channels that appeared.
const DISCOVERY_PERIOD: Duration = Duration::from_millis(200);

fn main() -> ExitCode {
    let args = Args::parse();
    exc_bus::logging::run_main(|| record(&args))
}

fn record(args: &Args) -> anyhow::Result<()> {
    let bus = Bus::open("recorder")?;
    let clock = RealtimeClock;
    let started_unix = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or_default();
    let mut log = McapLog::create(
        &args.out,
        &[
            ("prefix", bus.prefix().as_str()),
            ("started_unix_s", &format!("{started_unix:.3}")),
            ("started_monotonic_ns", &monotonic_ns().to_string()),
            ("clock", "realtime"),
        ],
    )?;
    let mut status = bus.publisher(&channels::RECORDER_STATUS)?;
    let mut subscribers: Vec<Box<dyn AnySubscriber>> = Vec::new();
    let mut reported_lost: Vec<u64> = Vec::new();
    let mut failure: Option<anyhow::Error> = None;

    let process = ProcessLoop::new(&bus, &clock)?;
    let drain_tick = process.every(DRAIN_PERIOD)?;
    let flush_tick = process.every(Duration::from_millis(args.flush_ms))?;
    let discover_tick = process.every(DISCOVERY_PERIOD)?;
    discover(&bus, &mut subscribers, &mut reported_lost)?;
    tracing::info!(out = %args.out.display(), channels = subscribers.len(), "recording");

    process.run(|wake| {
        let mut step = || -> anyhow::Result<()> {
            if wake.is(&discover_tick) {
                discover(&bus, &mut subscribers, &mut reported_lost)?;
            }
            if wake.is(&drain_tick) {
                drain(&subscribers, &mut log)?;
            }
            if wake.is(&flush_tick) {
                drain(&subscribers, &mut log)?;
                account_losses(&subscribers, &mut reported_lost, &mut log);
                log.flush()?;
                status.publish(status_of(&log), clock.now_ns())?;
            }
            Ok(())
        };
        Flow::stop_on_error(step(), &mut failure)
    })?;

    if let Some(error) = failure {
        // Everything flushed before the failure stays readable; try to close the file.
        let _ = log.flush();
        return Err(error.context(format!("recording to {} stopped", args.out.display())));
    }
    drain(&subscribers, &mut log)?;
    account_losses(&subscribers, &mut reported_lost, &mut log);
    let written: u64 = log.counts().values().map(|c| c.written).sum();
    let dropped: u64 = log.counts().values().map(|c| c.dropped).sum();
    log.finish(&[("stopped", "cleanly")])
        .with_context(|| format!("finishing {}", args.out.display()))?;
    tracing::info!(written, dropped, out = %args.out.display(), "log finished");
    Ok(())
}

/// Subscribes to every contract channel that exists now and is not yet followed.
fn discover(
    bus: &Bus,
    subscribers: &mut Vec<Box<dyn AnySubscriber>>,
    reported_lost: &mut Vec<u64>,
) -> anyhow::Result<()> {
    for info in bus.live_channels()? {
        if subscribers.iter().any(|s| std::ptr::eq(s.info(), info)) {
            continue;
        }
        subscribers.push(bus.any_subscriber(info, Replay::LastSecond)?);
        reported_lost.push(0);
        tracing::info!(channel = info.name, "following");
    }
    Ok(())
}

fn drain(
    subscribers: &[Box<dyn AnySubscriber>],
    log: &mut McapLog<std::io::BufWriter<std::fs::File>>,
) -> anyhow::Result<()> {
    for subscriber in subscribers {
        let info: &'static ChannelInfo = subscriber.info();
        let mut result = Ok(());
        subscriber.drain(&mut |sample| {
            if result.is_ok() {
                result = log.write(info, sample);
            }
        })?;
        result?;
    }
    Ok(())
}

/// Moves the subscribers' loss counts into the log and warns about new losses.
fn account_losses(
    subscribers: &[Box<dyn AnySubscriber>],
    reported_lost: &mut [u64],
    log: &mut McapLog<std::io::BufWriter<std::fs::File>>,
) {
    for (subscriber, reported) in subscribers.iter().zip(reported_lost.iter_mut()) {
        let lost = subscriber.lost();
        if lost > *reported {
            tracing::warn!(
                channel = subscriber.info().name,
                lost_now = lost - *reported,
                lost_total = lost,
                "recorder fell behind: messages lost before they reached the log"
            );
            *reported = lost;
        }
        log.set_dropped(subscriber.info().name, lost);
    }
}

fn status_of(log: &McapLog<std::io::BufWriter<std::fs::File>>) -> RecorderStatus {
    let mut status = RecorderStatus {
        messages_written: log.counts().values().map(|c| c.written).sum(),
        bytes_written: log.bytes_written(),
        ..Default::default()
    };
    for (name, counts) in log.counts() {
        let entry = ChannelStats {
            channel: Name::new(name),
            received: counts.written,
            dropped: counts.dropped,
        };
        if status.channels.push(entry).is_err() {
            break;
        }
    }
    status
}
