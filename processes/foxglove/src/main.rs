//! The live view (DESIGN §11): every channel of the set over the Foxglove WebSocket
//! protocol, with the recorder's schemas, each channel at most at `--max-rate-hz`.
//!
//! It reads the bus as the recorder does — its subscribers never hold a publisher back, a
//! viewer that falls behind loses its oldest samples and the loss is counted — and hands
//! each admitted sample to the Foxglove SDK's server, which queues it per client and drops
//! for a client that does not read (`message_backlog_size`). So neither a slow network nor
//! a stalled app reaches the 1 kHz loop. Loopback by default: the set's data goes to
//! another computer only when `--bind` names its address.

use std::collections::HashMap;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{AnySubscriber, Bus, Flow, ProcessLoop, RealtimeClock, Replay, monotonic_ns};
use exc_record::live::{Decimator, channel_schema, encode_sample};

/// Serve the set's channels over the Foxglove WebSocket protocol
#[derive(Parser)]
#[command(name = "exc-foxglove")]
struct Args {
    /// Address to serve on, HOST:PORT (loopback unless you name another; port 0 picks one).
    #[arg(long, default_value = "127.0.0.1:8765")]
    bind: String,
    /// Most samples per second forwarded of any one channel (a 1 kHz channel is thinned).
    #[arg(long, default_value_t = 50.0)]
    max_rate_hz: f64,
    /// Messages queued per client before the oldest are dropped (a client that stalls).
    #[arg(long, default_value_t = 1024)]
    backlog: usize,
}

/// How often waiting samples are forwarded, and the bus searched for new channels.
const DRAIN_PERIOD: Duration = Duration::from_millis(10);
const DISCOVERY_PERIOD: Duration = Duration::from_millis(200);
const REPORT_PERIOD: Duration = Duration::from_secs(10);

fn main() -> ExitCode {
    exc_bus::logging::run_main(|| serve(&Args::parse()))
}

/// The viewer's niceness: on a computer the 1 kHz loop shares, the scheduler serves the
/// loop first (a nice-10 process gets about a tenth of a contended core's share).
const NICENESS: i32 = 10;

fn serve(args: &Args) -> anyhow::Result<()> {
    // SAFETY: setpriority on this process only; a failure leaves the priority as it was.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, NICENESS) } != 0 {
        tracing::warn!(
            "cannot lower the viewer's priority: {}",
            std::io::Error::last_os_error()
        );
    }
    let (host, port) = args
        .bind
        .rsplit_once(':')
        .and_then(|(h, p)| Some((h.trim_matches(['[', ']']), p.parse::<u16>().ok()?)))
        .with_context(|| format!("--bind {:?}: expected HOST:PORT", args.bind))?;
    let mut decimator = Decimator::new(args.max_rate_hz).context("--max-rate-hz")?;
    let bus = Bus::open("foxglove")?;
    let server = foxglove::WebSocketServer::new()
        .name(format!("exc {}", bus.prefix().as_str()))
        .bind(host, port)
        .message_backlog_size(args.backlog)
        .start_blocking()
        .with_context(|| format!("cannot serve on {}", args.bind))?;
    // Where clients connect; the tests and `exc run` read this line.
    tracing::info!(
        host,
        port = server.port(),
        "serving the Foxglove WebSocket protocol"
    );

    let mut subscribers: Vec<Box<dyn AnySubscriber>> = Vec::new();
    let mut channels: HashMap<&'static str, Arc<foxglove::RawChannel>> = HashMap::new();
    let process = ProcessLoop::new(&bus, &RealtimeClock)?;
    let drain_tick = process.every(DRAIN_PERIOD)?;
    let discover_tick = process.every(DISCOVERY_PERIOD)?;
    let report_tick = process.every(REPORT_PERIOD)?;
    let mut buffer = Vec::new();
    let mut encode_failures = 0u64;
    let run = process.try_run(|wake| -> anyhow::Result<Flow> {
        if wake.is(&discover_tick) || channels.is_empty() {
            for info in bus.follow_new_channels(&mut subscribers, Replay::None)? {
                let (name, encoding, schema) = channel_schema(info);
                let channel = foxglove::ChannelBuilder::new(exc_record::topic_of(info.name))
                    .message_encoding("json")
                    .schema(foxglove::Schema::new(name, encoding, schema))
                    .build_raw()
                    .with_context(|| format!("channel {}", info.name))?;
                channels.insert(info.name, channel);
                tracing::info!(channel = info.name, "serving");
            }
        }
        if wake.is(&drain_tick) {
            let now_ns = monotonic_ns();
            exc_bus::drain_all::<anyhow::Error>(&subscribers, |info, sample| {
                if decimator.admit(info.name, now_ns)
                    && let Some(channel) = channels.get(info.name)
                {
                    match encode_sample(sample, &mut buffer) {
                        Ok(()) => channel.log(&buffer),
                        Err(_) => encode_failures += 1,
                    }
                }
                Ok(())
            })?;
        }
        if wake.is(&report_tick) {
            report(&decimator, &subscribers, encode_failures);
        }
        Ok(Flow::Continue)
    });
    report(&decimator, &subscribers, encode_failures);
    let _ = server.stop();
    run.map(drop)
}

/// Forwarded and thinned samples, and what the bus dropped before this process read it.
fn report(decimator: &Decimator, subscribers: &[Box<dyn AnySubscriber>], encode_failures: u64) {
    let tallies = decimator.tallies();
    let forwarded: u64 = tallies.values().map(|t| t.forwarded).sum();
    let decimated: u64 = tallies.values().map(|t| t.decimated).sum();
    let lost: u64 = subscribers.iter().map(|s| s.lost()).sum();
    tracing::info!(
        channels = tallies.len(),
        forwarded,
        decimated,
        lost,
        encode_failures,
        "live view"
    );
}
