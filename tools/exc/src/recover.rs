//! `exc recover IN OUT`.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::InputError;

/// Rewrite a truncated MCAP log into a complete one.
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
    let status = match &report.truncated {
        Some(reason) => format!("input was truncated ({reason})"),
        None => "input was complete".to_owned(),
    };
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
