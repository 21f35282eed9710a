//! `tactile echo TOPIC`: prints a topic's messages (YAML like `ros2 topic echo`, or JSON).

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Result;
use tactile_ros::dds::Reliability;
use tactile_ros::echo::{echo, EchoOptions};

use super::run::DdsArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The topic to print (e.g. /tactile/object).
    pub topic: String,
    /// One JSON object per line instead of YAML.
    #[arg(long)]
    pub json: bool,
    /// Exit after N messages.
    #[arg(long)]
    pub count: Option<u64>,
    /// Message type (pkg/msg/Name) when discovery cannot tell.
    #[arg(long = "type")]
    pub type_name: Option<String>,
    /// Subscribe reliable (default best-effort, which matches every publisher).
    #[arg(long)]
    pub reliable: bool,
    /// Exit after this many seconds (exit status 1 if --count was not reached).
    #[arg(long)]
    pub timeout: Option<f64>,
    #[command(flatten)]
    pub dds: DdsArgs,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let opts = EchoOptions {
        topic: args.topic.clone(),
        type_name: args.type_name.clone(),
        json: args.json,
        count: args.count,
        reliability: if args.reliable {
            Reliability::Reliable
        } else {
            Reliability::BestEffort
        },
        discovery_timeout: Duration::from_secs_f64(args.timeout.unwrap_or(10.0).clamp(0.1, 3600.0)),
        timeout: args
            .timeout
            .map(|t| Duration::from_secs_f64(t.clamp(0.0, 1e9))),
        dds: args.dds.options(),
    };
    let rt = super::run::runtime()?;
    let n = rt.block_on(async move {
        let shutdown = tactile_ros::dds::shutdown_on_signals()?;
        let mut out = std::io::stdout().lock();
        echo(&opts, &mut out, &shutdown).await
    })?;
    rt.shutdown_timeout(Duration::from_secs(1));
    Ok(match args.count {
        Some(c) if n < c => ExitCode::FAILURE,
        _ => ExitCode::SUCCESS,
    })
}
