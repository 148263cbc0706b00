//! `exc reset`: clears the supervisor's latched halt (DESIGN §10). It asks the supervisor
//! of the set on this service prefix, offering the request again every 100 ms, until its
//! status leaves `Halted`; then it prints the state it went to (`starting` or `enabled`:
//! the supervisor re-enables only once every check passes again, and halts again at once
//! if the cause is still there).

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;

use exc_bus::{Bus, ServicePrefix, monotonic_ns};
use exc_messages::{Name, SupervisorAction, SupervisorRequest, SupervisorState, channels};

use crate::InputError;

/// How often the request is offered again.
const REOFFER: Duration = Duration::from_millis(100);

/// Clear the supervisor's latched halt.
#[derive(clap::Args)]
pub struct Args {
    /// How long to wait for the supervisor to answer (s).
    #[arg(long, default_value_t = 3.0)]
    timeout: f64,
}

pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    if !(args.timeout > 0.0 && args.timeout <= 60.0) {
        return Err(InputError(format!(
            "--timeout must be in (0, 60] s, got {}",
            args.timeout
        ))
        .into());
    }
    let prefix = ServicePrefix::from_env().map_err(|e| InputError(e.to_string()))?;
    let prefix_name = prefix.as_str().to_owned();
    let bus = Bus::with_prefix("exc-reset", prefix).context("cannot open the bus")?;
    let statuses = bus.subscriber(&channels::SUPERVISOR_STATUS)?;
    let mut requests = bus.publisher(&channels::SUPERVISOR_REQUEST)?;
    let request = SupervisorRequest {
        action: SupervisorAction::Reset,
        detail: Name::new("exc reset"),
        pid: std::process::id(),
        ..Default::default()
    };
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout);
    let mut last = None;
    let mut sent = false;
    let mut next_offer = Instant::now();
    while Instant::now() < deadline {
        while let Some(s) = statuses.receive()? {
            last = Some(s);
        }
        match last {
            Some(s) if s.state != SupervisorState::Halted => {
                if !sent {
                    println!("not halted: the supervisor is {}", state_name(s.state));
                    return Ok(ExitCode::SUCCESS);
                }
                println!("reset: the supervisor is {}", state_name(s.state));
                return Ok(ExitCode::SUCCESS);
            }
            Some(s) if Instant::now() >= next_offer => {
                if !sent {
                    eprintln!(
                        "clearing {} ({})",
                        exc_supervisor::reason_name(s.halt_reason),
                        s.halt_detail.as_str()
                    );
                }
                requests.publish(request, monotonic_ns())?;
                sent = true;
                next_offer = Instant::now() + REOFFER;
            }
            _ => {}
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    anyhow::bail!(match last {
        None => format!(
            "no supervisor status on prefix {prefix_name:?} within {} s",
            args.timeout
        ),
        Some(_) => format!("the supervisor is still halted after {} s", args.timeout),
    })
}

fn state_name(state: SupervisorState) -> &'static str {
    match state {
        SupervisorState::Starting => "starting",
        SupervisorState::Enabled => "enabled",
        SupervisorState::Halted => "halted",
    }
}
