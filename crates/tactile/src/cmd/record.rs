//! `tactile record OUT --topics ..`: records topics into an MCAP rosbag2 bag.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Result};
use tactile_ros::dds::Reliability;
use tactile_ros::record::{record, RecordOptions};

use super::run::{parse_remap, DdsArgs};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Bag folder to create (must not exist).
    pub out: PathBuf,
    /// Topics to record (comma-separated).
    #[arg(long, value_delimiter = ',', required = true)]
    pub topics: Vec<String>,
    /// TOPIC:=TYPE where discovery cannot tell the type (repeat).
    #[arg(long = "type", value_parser = parse_remap)]
    pub types: Vec<(String, String)>,
    /// Label KEY=VALUE (object=..., or heaviness/softness/slipperiness=low|medium|high);
    /// appends a line for this bag to trials.csv beside it (repeat).
    #[arg(long = "label", value_parser = parse_label)]
    pub labels: Vec<(String, String)>,
    /// Stop after this many seconds (default: at SIGINT / SIGTERM).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Stop after this many messages in all.
    #[arg(long)]
    pub max_messages: Option<u64>,
    /// Subscribe reliable (default best-effort, which matches every publisher).
    #[arg(long)]
    pub reliable: bool,
    #[command(flatten)]
    pub dds: DdsArgs,
}

fn parse_label(s: &str) -> std::result::Result<(String, String), String> {
    s.split_once('=')
        .map(|(a, b)| (a.trim().to_string(), b.trim().to_string()))
        .filter(|(a, b)| !a.is_empty() && !b.is_empty())
        .ok_or_else(|| format!("{s:?}: expected KEY=VALUE"))
}

pub fn run(args: Args) -> Result<ExitCode> {
    if args.out.exists() {
        bail!("{} exists", args.out.display());
    }
    let opts = RecordOptions {
        out: args.out.clone(),
        topics: args.topics.clone(),
        types: args.types.iter().cloned().collect(),
        labels: args.labels.clone(),
        duration: args
            .duration
            .map(|d| Duration::from_secs_f64(d.clamp(0.0, 1e9))),
        max_messages: args.max_messages,
        reliability: if args.reliable {
            Reliability::Reliable
        } else {
            Reliability::BestEffort
        },
        dds: args.dds.options(),
        ..RecordOptions::default()
    };
    let rt = super::run::runtime()?;
    let report = rt.block_on(async move {
        let shutdown = tactile_ros::dds::shutdown_on_signals()?;
        record(&opts, &shutdown).await
    })?;
    eprintln!(
        "tactile record: {} messages ({}) in {}{}",
        report.messages,
        report
            .per_topic
            .iter()
            .map(|(t, n)| format!("{t} {n}"))
            .collect::<Vec<_>>()
            .join(", "),
        report.bag.display(),
        report
            .trials_line
            .map(|l| format!("; trials.csv += {l}"))
            .unwrap_or_default()
    );
    rt.shutdown_timeout(Duration::from_secs(1));
    Ok(ExitCode::SUCCESS)
}
