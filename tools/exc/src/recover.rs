//! `exc recover IN OUT`.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::InputError;

/// Rewrite a truncated or damaged MCAP log into a complete one.
#[derive(clap::Args)]
pub struct Args {
    /// The damaged log.
    input: PathBuf,
    /// Where to write the recovered log (must differ from the input).
    output: PathBuf,
}

pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    let bytes = std::fs::read(&args.input)
        .map_err(|e| InputError(format!("cannot read {}: {e}", args.input.display())))?;
    let same = args.output == args.input
        || std::fs::canonicalize(&args.output)
            .is_ok_and(|out| std::fs::canonicalize(&args.input).is_ok_and(|inp| inp == out));
    if same {
        return Err(InputError("the output must not be the input".into()).into());
    }
    // Written beside the output and renamed over it only when complete: a bad input
    // never truncates an existing log.
    let report = crate::output::write_whole(&args.output, |out| {
        exc_record::recover(&bytes, out).map_err(|e| match e {
            exc_record::LogError::NotMcap(_) => {
                anyhow::Error::new(InputError(format!("{}: {e}", args.input.display())))
            }
            other => {
                anyhow::Error::new(other).context(format!("writing {}", args.output.display()))
            }
        })
    })?;
    for damage in &report.damage {
        tracing::warn!(input = %args.input.display(), %damage, "dropped a stretch that could not be read");
    }
    let mut status = match &report.truncated {
        Some(reason) => format!("input was truncated ({reason})"),
        None => "input was complete".to_owned(),
    };
    if !report.damage.is_empty() {
        let lost: u64 = report
            .damage
            .iter()
            .map(exc_record::Damage::lost_messages)
            .sum();
        status = format!(
            "{status}; {} damaged stretch(es) dropped ({lost} messages known lost): {}",
            report.damage.len(),
            report
                .damage
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
    println!(
        "recovered {} messages on {} channels and {} metadata records into {}; {}",
        report.messages,
        report.channels,
        report.metadata,
        args.output.display(),
        status
    );
    Ok(ExitCode::SUCCESS)
}
