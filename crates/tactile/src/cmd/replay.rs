//! `tactile replay BAG`: plays a rosbag2 bag onto its topics, raw CDR untouched.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Result};
use tactile_ros::replay::{replay, ReplayOptions};

use super::run::{parse_remap, DdsArgs};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The bag: a rosbag2 folder, or one .mcap / .db3 file.
    pub bag: PathBuf,
    /// Speed factor (0: as fast as possible).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Play again from the start at the end, until SIGINT / SIGTERM.
    #[arg(long = "loop")]
    pub loop_playback: bool,
    /// Only these topics (comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Skip this many seconds of bag time.
    #[arg(long, default_value_t = 0.0)]
    pub start_offset: f64,
    /// Publish /clock with the bag time.
    #[arg(long)]
    pub clock: bool,
    /// Wait until this many subscriptions are matched (over all played topics) before playing.
    #[arg(long, default_value_t = 0)]
    pub wait_for_subscribers: usize,
    /// How long to wait for them, seconds.
    #[arg(long, default_value_t = 30.0)]
    pub wait_timeout: f64,
    /// Topic remapping FROM:=TO (repeat).
    #[arg(long = "remap", value_parser = parse_remap)]
    pub remap: Vec<(String, String)>,
    #[command(flatten)]
    pub dds: DdsArgs,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    if !(args.rate >= 0.0 && args.rate.is_finite()) {
        bail!("--rate must be >= 0");
    }
    if !(args.start_offset >= 0.0 && args.wait_timeout >= 0.0) {
        bail!("--start-offset and --wait-timeout must be >= 0");
    }
    let opts = ReplayOptions {
        rate: args.rate,
        loop_playback: args.loop_playback,
        topics: args.topics.clone(),
        start_offset: Duration::try_from_secs_f64(args.start_offset)
            .map_err(|e| anyhow::anyhow!("--start-offset: {e}"))?,
        clock: args.clock,
        wait_for_subscribers: args.wait_for_subscribers,
        wait_timeout: Duration::try_from_secs_f64(args.wait_timeout)
            .map_err(|e| anyhow::anyhow!("--wait-timeout: {e}"))?,
        remap: args.remap.iter().cloned().collect(),
        dds: args.dds.options(),
        ..ReplayOptions::default()
    };
    let rt = super::run::runtime()?;
    let shutdown = rt.block_on(async { tactile_ros::dds::shutdown_on_signals() })?;
    let bag = args.bag.clone();
    let report = rt.block_on(async move {
        tokio::task::spawn_blocking(move || replay(&bag, &opts, &shutdown)).await
    })??;
    if args.json {
        outln!("{}", serde_json::to_string(&report)?);
    }
    eprintln!(
        "tactile replay: {} messages ({}), {:.3} s of bag in {:.3} s: achieved rate {:.4} (asked {}), send lateness mean {:.3} ms p99 {:.3} ms max {:.3} ms",
        report.messages,
        report
            .per_topic
            .iter()
            .map(|(t, n)| format!("{t} {n}"))
            .collect::<Vec<_>>()
            .join(", "),
        report.bag_seconds,
        report.wall_seconds,
        report.achieved_rate,
        args.rate,
        report.mean_lateness_ns as f64 / 1e6,
        report.lateness.p99_ns as f64 / 1e6,
        report.lateness.max_ns as f64 / 1e6,
    );
    rt.shutdown_timeout(Duration::from_secs(1));
    Ok(ExitCode::SUCCESS)
}
