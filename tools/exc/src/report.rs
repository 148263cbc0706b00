//! `exc report FILE.mcap --out DIR`: a log becomes `DIR/report.md` with SVG plots (force
//! against the expert pattern band and the truth, tip path over the terrain, payload per
//! cycle) and the supervisor's events; a truncated log is reported up to its end.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use crate::InputError;

/// Turn a log into a Markdown report with SVG plots.
#[derive(clap::Args)]
pub struct Args {
    /// The MCAP log (`exc run --record`, `exc sim --record`, the recorder's).
    file: PathBuf,
    /// The directory to write `report.md` and the plots into (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// The configuration directory (`lidar-features.toml`: the digging strip of the
    /// terrain profiles).
    #[arg(long, default_value = "config")]
    config: PathBuf,
}

pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    let input = |e: String| anyhow::Error::new(InputError(e));
    let strip = exc_terrain::FeatureConfig::load(&args.config.join("lidar-features.toml"))
        .map_err(input)?;
    let bytes = std::fs::read(&args.file)
        .map_err(|e| input(format!("cannot read {}: {e}", args.file.display())))?;
    let analysis = exc_report::analyse(&bytes, &strip)
        .map_err(|e| input(format!("{}: {e}", args.file.display())))?;
    let title = args.file.file_name().map_or_else(
        || args.file.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let report = exc_report::render(&analysis, &title)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let markdown = args.out.join("report.md");
    crate::output::write_bytes(&markdown, report.markdown.as_bytes())?;
    for plot in &report.plots {
        crate::output::write_bytes(&args.out.join(plot.file), plot.svg.as_bytes())?;
    }
    for damage in &analysis.damage {
        tracing::warn!(file = %args.file.display(), %damage, "the log is damaged: this stretch was skipped");
    }
    if let Some(why) = &analysis.truncated {
        tracing::warn!(file = %args.file.display(), reason = %why, "the log is truncated: reported up to its end");
    }
    println!(
        "wrote {} and {} plot(s) ({})",
        markdown.display(),
        report.plots.len(),
        report
            .plots
            .iter()
            .map(|p| p.file)
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(ExitCode::SUCCESS)
}
