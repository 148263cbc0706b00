//! The LiDAR features process (DESIGN §1, §7): a thin shell around `exc_terrain::extract`.
//! It wakes on every point cloud, fits the digging strip's profile, and publishes the
//! terrain features — valid, or invalid with the reason — stamped with the scan's time
//! and carrying its sequence number. Settings: `config/lidar-features.toml`. Changes of
//! validity are logged at most every 5 s, with how many there were.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Parser;

use exc_bus::{Bus, Flow, ProcessLoop, RealtimeClock, Replay};
use exc_messages::channels;
use exc_terrain::FeatureConfig;

/// Shortest time between two logged validity changes.
const LOG_EVERY: Duration = Duration::from_secs(5);

#[derive(Parser)]
/// Terrain features from every LiDAR scan
#[command(name = "exc-lidar-features")]
struct Args {
    /// The configuration directory (lidar-features.toml).
    #[arg(long, default_value = "config")]
    config: PathBuf,
}

fn main() -> ExitCode {
    exc_bus::logging::run_main(|| run(&Args::parse()))
}

fn load(args: &Args) -> anyhow::Result<FeatureConfig> {
    FeatureConfig::load(&args.config.join("lidar-features.toml")).map_err(anyhow::Error::msg)
}

fn run(args: &Args) -> anyhow::Result<()> {
    let config = load(args)?;
    let bus = Bus::open("lidar-features")?;
    let clouds = bus.cloud_subscriber(Replay::None)?;
    let mut features = bus.publisher(&channels::TERRAIN_FEATURES)?;
    let clock = RealtimeClock;
    let process = ProcessLoop::new(&bus, &clock)?;
    let on_cloud = process.on_cloud(&clouds)?;
    tracing::info!("extracting terrain features");
    // Validity changes are logged at most every LOG_EVERY (a dug profile can sit at the
    // residual limit and flip every few scans).
    let mut last_valid = None;
    let mut last_log: Option<Instant> = None;
    let mut changes = 0u64;
    let (mut scans, mut valid) = (0u64, 0u64);
    let mut failure = None;
    process.run(|wake| {
        if !wake.is(&on_cloud) {
            return Flow::Continue;
        }
        let result = (|| -> anyhow::Result<()> {
            // Each scan's features out as made: behind a faster input a drain never ends.
            let mut made = None;
            while clouds.receive_with(|header, points| {
                let mut f = exc_terrain::extract(points, header.header.seq, &config);
                f.header.stamp_ns = header.header.stamp_ns;
                made = Some(f);
            })? {
                let Some(f) = made.take() else { continue };
                scans += 1;
                valid += u64::from(f.valid);
                // Say when the features become invalid (and why) or valid again.
                if last_valid != Some(f.valid) {
                    last_valid = Some(f.valid);
                    changes += 1;
                    if last_log.is_none_or(|t| t.elapsed() >= LOG_EVERY) {
                        if f.valid {
                            tracing::info!(
                                slope_deg = format!("{:.1}", f.slope_rad.to_degrees()),
                                depth_m = format!("{:.2}", f.max_depth_m),
                                changes,
                                "features valid"
                            );
                        } else {
                            let reason = f.invalid_reason.as_str();
                            tracing::warn!(reason, changes, "features invalid");
                        }
                        last_log = Some(Instant::now());
                        changes = 0;
                    }
                }
                let stamp_ns = f.header.stamp_ns;
                features.publish(f, stamp_ns)?;
            }
            Ok(())
        })();
        Flow::stop_on_error(result, &mut failure)
    })?;
    tracing::info!(scans, valid, "lidar features stopped");
    match failure {
        Some(error) => Err(error),
        None => Ok(()),
    }
}
