//! `tactile view`: the live hand map, top classes, properties and latency in a terminal.

use std::io::IsTerminal;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Result;
use tactile_ros::view::{view, ViewOptions};

use super::run::DdsArgs;
use super::LayoutArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The daemon's namespace.
    #[arg(long, default_value = "/")]
    namespace: String,
    /// Plain text screens one after another (no colour, no redraw in place); the default
    /// when stdout is not a terminal.
    #[arg(long)]
    plain: bool,
    /// Exit after N screens that show an inference.
    #[arg(long)]
    count: Option<u64>,
    /// Exit after this many seconds (exit status 1 if --count was not reached).
    #[arg(long)]
    timeout: Option<f64>,
    /// Screens per second at most.
    #[arg(long, default_value_t = 10.0)]
    rate: f64,
    #[command(flatten)]
    dds: DdsArgs,
    #[command(flatten)]
    layout: LayoutArgs,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let (layout, _) = args.layout.load()?;
    if !(args.rate.is_finite() && args.rate > 0.0) {
        anyhow::bail!(
            "--rate {}: must be a positive number of screens per second",
            args.rate
        );
    }
    let opts = ViewOptions {
        namespace: args.namespace.clone(),
        colour: !args.plain && std::io::stdout().is_terminal(),
        count: args.count,
        timeout: args
            .timeout
            .map(|t| Duration::from_secs_f64(t.clamp(0.0, 1e9))),
        refresh: Duration::from_secs_f64((1.0 / args.rate).min(3600.0)),
        dds: args.dds.options(),
    };
    let rt = super::run::runtime()?;
    let n = rt.block_on(async move {
        let shutdown = tactile_ros::dds::shutdown_on_signals()?;
        let mut out = std::io::stdout().lock();
        view(&opts, &layout, &mut out, &shutdown).await
    })?;
    rt.shutdown_timeout(Duration::from_secs(1));
    Ok(match args.count {
        Some(c) if n < c => ExitCode::FAILURE,
        _ => ExitCode::SUCCESS,
    })
}
