//! `exc bench`: measured performance, in the JSON shape of DESIGN §14.

mod ipc;
mod round_trip;
mod sim;
mod step;

use std::process::ExitCode;

/// Which benchmark.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    /// One-way latency between two processes at 1 kHz: iceoryx2 event-driven, iceoryx2
    /// busy-poll and a Unix datagram socket, same message size, same run.
    Ipc,
    /// Wall time of one headless 6.5 s digging cycle, with the arm alone as baseline.
    Sim,
    /// State published → joint command received, across processes at 1 kHz (a controller
    /// process does the real work).
    Loop,
    /// The controller's 1 kHz step on a real cycle's states, the observer alone as baseline.
    Step,
}

/// Measure latency and throughput.
#[derive(clap::Args)]
pub struct Args {
    /// Which part to run (all parts when omitted).
    part: Option<Part>,
    /// Seconds per measurement.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
    /// `loop`: the predictive wait measured beside the event-driven baseline.
    #[arg(long, value_name = "LEAD_US/WINDOW_US", default_value = round_trip::DEFAULT_PREDICTIVE_WAIT)]
    predictive_wait: exc_bus::PredictiveWait,
}

/// Arguments of the hidden receiving side.
#[derive(clap::Args)]
pub struct PeerArgs {
    /// Transport to receive on.
    #[arg(long)]
    transport: ipc::Transport,
    /// Where to listen (service name or socket path).
    #[arg(long)]
    endpoint: String,
    /// Messages to expect.
    #[arg(long)]
    count: u64,
}

pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    if !(args.seconds > 0.0 && args.seconds <= 3600.0) {
        return Err(crate::InputError(format!(
            "--seconds must be in (0, 3600], got {}",
            args.seconds
        ))
        .into());
    }
    let parts = match args.part {
        Some(part) => vec![part],
        None => vec![Part::Ipc, Part::Loop, Part::Step, Part::Sim],
    };
    let mut report = serde_json::Map::new();
    for part in parts {
        match part {
            Part::Ipc => {
                let ipc = ipc::run(args.seconds)?;
                if !args.json {
                    ipc::print_table(&ipc);
                }
                report.insert("ipc".into(), serde_json::to_value(&ipc)?);
            }
            Part::Loop => {
                let round_trip = round_trip::run(args.seconds, args.predictive_wait)?;
                if !args.json {
                    round_trip::print(&round_trip);
                }
                report.insert("loop".into(), serde_json::to_value(round_trip)?);
            }
            Part::Step => {
                let step = step::run(args.seconds)?;
                if !args.json {
                    step::print(&step);
                }
                report.insert("step".into(), serde_json::to_value(&step)?);
            }
            Part::Sim => {
                let sim = sim::run(args.seconds)?;
                if !args.json {
                    sim::print(&sim);
                }
                report.insert("sim".into(), serde_json::to_value(&sim)?);
            }
        }
    }
    if args.json {
        println!("{}", serde_json::Value::Object(report));
    }
    Ok(ExitCode::SUCCESS)
}

pub fn peer(args: PeerArgs) -> anyhow::Result<ExitCode> {
    ipc::receive(args.transport, &args.endpoint, args.count)?;
    Ok(ExitCode::SUCCESS)
}
