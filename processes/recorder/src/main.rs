//! The recorder process (DESIGN §1.6, §11): every contract channel under its prefix (also
//! those that appear later) into one MCAP file, flushed at least every second (a crash
//! loses at most that; `exc recover` completes a killed file). Messages lost before it read
//! them are counted per channel, warned about, in its status and in the file's metadata.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{AnySubscriber, Bus, Flow, ProcessLoop, RealtimeClock, Replay, monotonic_ns};
use exc_messages::channels;
use exc_record::{McapLog, metadata};

/// Record every channel to MCAP
#[derive(Parser)]
#[command(name = "exc-recorder")]
struct Args {
    /// The log file to write (replaced if it exists; created owner-only).
    #[arg(long)]
    out: PathBuf,
    /// Close and flush a chunk at least this often, in ms (10-1000).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(10..=1000))]
    flush_ms: u64,
    /// The machine the log is of (`exc export` files it so; else the host name).
    #[arg(long, env = "EXC_MACHINE_ID")]
    machine: Option<String>,
    /// More of the log's metadata, e.g. `--meta scenario=flat-clay` (repeatable).
    #[arg(long = "meta", value_name = "KEY=VALUE", value_parser = metadata::parse_meta)]
    meta: Vec<(String, String)>,
}

/// How often waiting samples are moved to the log: 5 ms keeps a 1 kHz channel's queue
/// (one second deep) nearly empty even when the run goes 100x faster than real time.
const DRAIN_PERIOD: Duration = Duration::from_millis(5);
/// How often the bus is searched for channels that appeared.
const DISCOVERY_PERIOD: Duration = Duration::from_millis(200);

type Log = McapLog<std::io::BufWriter<std::fs::File>>;

fn main() -> ExitCode {
    exc_bus::logging::run_main(|| record(&Args::parse()))
}

fn record(args: &Args) -> anyhow::Result<()> {
    let bus = Bus::open("recorder")?;
    let (machine, prefix) = (args.machine.as_deref(), bus.prefix().as_str());
    let metadata = metadata::recorder_metadata(machine, prefix, monotonic_ns(), &args.meta);
    let mut log = McapLog::create(&args.out, &metadata::pairs(&metadata))?;
    let mut status = bus.publisher(&channels::RECORDER_STATUS)?;
    let mut subscribers: Vec<Box<dyn AnySubscriber>> = Vec::new();
    let process = ProcessLoop::new(&bus, &RealtimeClock)?;
    let drain_tick = process.every(DRAIN_PERIOD)?;
    let flush_tick = process.every(Duration::from_millis(args.flush_ms))?;
    let discover_tick = process.every(DISCOVERY_PERIOD)?;
    let discover = |subscribers: &mut Vec<Box<dyn AnySubscriber>>| -> anyhow::Result<()> {
        for info in bus.follow_new_channels(subscribers, Replay::LastSecond)? {
            tracing::info!(channel = info.name, "following");
        }
        Ok(())
    };
    discover(&mut subscribers)?;
    tracing::info!(out = %args.out.display(), channels = subscribers.len(), "recording");
    let run = process.try_run(|wake| -> anyhow::Result<Flow> {
        if wake.is(&discover_tick) {
            discover(&mut subscribers)?;
        }
        if wake.is(&drain_tick) || wake.is(&flush_tick) {
            drain(&subscribers, &mut log)?;
        }
        if wake.is(&flush_tick) {
            log.flush()?;
            status.publish(log.status(), monotonic_ns())?;
        }
        Ok(Flow::Continue)
    });
    if let Err(error) = run {
        // Everything flushed before the failure stays readable; try to close the file.
        let _ = log.flush();
        return Err(error.context(format!("recording to {} stopped", args.out.display())));
    }
    drain(&subscribers, &mut log)?;
    let dropped: u64 = log.counts().values().map(|c| c.dropped).sum();
    let written = log.status().messages_written;
    log.finish(&[("stopped", "cleanly")])
        .with_context(|| format!("finishing {}", args.out.display()))?;
    tracing::info!(written, dropped, out = %args.out.display(), "log finished");
    Ok(())
}

/// Moves every waiting sample to the log, and the subscribers' loss counts.
fn drain(subscribers: &[Box<dyn AnySubscriber>], log: &mut Log) -> anyhow::Result<()> {
    exc_bus::drain_all::<anyhow::Error>(subscribers, |info, s| Ok(log.write(info, s)?))?;
    for subscriber in subscribers {
        log.update_dropped(subscriber.info().name, subscriber.lost());
    }
    Ok(())
}
