//! The live view (DESIGN §11): every channel of the set over the Foxglove WebSocket
//! protocol, with the recorder's schemas, each channel at most at `--max-rate-hz`.
//!
//! It reads the bus as the recorder does — its subscribers never hold a publisher back, a
//! viewer that falls behind loses its oldest samples and the loss is counted — and hands
//! each admitted sample to the Foxglove SDK's server, which queues it per client and drops
//! for a client that does not read (`message_backlog_size`). So neither a slow network nor
//! a stalled app reaches the 1 kHz loop. Loopback by default: the set's data goes to
//! another computer only when `--bind` names its address.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use exc_bus::{AnySubscriber, Bus, Flow, ProcessLoop, RealtimeClock, Replay, monotonic_ns};
use exc_record::live::{Decimator, parse_bind};

mod view;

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
/// A nice-10 process gets about a tenth of a contended core's share.
const NICENESS: i32 = 10;

fn main() -> ExitCode {
    exc_bus::logging::run_main(|| serve(&Args::parse()))
}

fn serve(args: &Args) -> anyhow::Result<()> {
    view::be_nice(NICENESS);
    let (host, port) = parse_bind(&args.bind).map_err(|e| anyhow::anyhow!("--bind {e}"))?;
    let mut view = view::View::new(Decimator::new(args.max_rate_hz).context("--max-rate-hz")?);
    let bus = Bus::open("foxglove")?;
    // Every channel of the contract is advertised before the server listens, whether its
    // service is up yet or not: the SDK (0.30.3) sends a later channel's advertisement
    // before it files the channel as the client's, so a viewer that subscribes at once (an
    // app whose layout names the topic) could be refused it as unknown. A client that
    // connects is told of every existing channel before its first message is read.
    for info in exc_messages::channels::ALL {
        view.add(info)?;
    }
    let server = foxglove::WebSocketServer::new()
        .name(format!("exc {}", bus.prefix().as_str()))
        .bind(host.as_str(), port)
        .message_backlog_size(args.backlog)
        .start_blocking()
        .with_context(|| format!("cannot serve on {}", args.bind))?;
    let port = server.port();
    tracing::info!(host, port, "serving the Foxglove WebSocket protocol");
    let mut subscribers: Vec<Box<dyn AnySubscriber>> = Vec::new();
    let lost = |subscribers: &[Box<dyn AnySubscriber>]| subscribers.iter().map(|s| s.lost()).sum();
    let process = ProcessLoop::new(&bus, &RealtimeClock)?;
    let drain_tick = process.every(DRAIN_PERIOD)?;
    let discover_tick = process.every(DISCOVERY_PERIOD)?;
    let report_tick = process.every(REPORT_PERIOD)?;
    let run = process.try_run(|wake| -> anyhow::Result<Flow> {
        if wake.is(&discover_tick) || subscribers.is_empty() {
            for info in bus.follow_new_channels(&mut subscribers, Replay::None)? {
                tracing::info!(channel = info.name, "forwarding");
            }
        }
        if wake.is(&drain_tick) {
            let now_ns = monotonic_ns();
            exc_bus::drain_all::<anyhow::Error>(&subscribers, |info, sample| {
                view.offer(info, sample, now_ns);
                Ok(())
            })?;
        }
        if wake.is(&report_tick) {
            view.report(lost(&subscribers));
        }
        Ok(Flow::Continue)
    });
    view.report(lost(&subscribers));
    let _ = server.stop();
    run.map(drop)
}
