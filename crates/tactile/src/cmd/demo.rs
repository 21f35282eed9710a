//! `tactile demo`: daemon + bundled recording + subscriber over loopback DDS, one command.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Result;
use tactile_ros::demo::{default_recording, demo, DemoOptions};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder of trial bags with trials.csv (default: models/demo, the bundled recording).
    #[arg(long)]
    pub recording: Option<PathBuf>,
    /// Object model (default: models/*object*.safetensors).
    #[arg(long)]
    pub object_model: Option<PathBuf>,
    /// Properties model (default: models/*properties*.safetensors).
    #[arg(long)]
    pub properties_model: Option<PathBuf>,
    /// Replay speed (1: as recorded).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// DDS domain (default: ROS_DOMAIN_ID, else one picked from the process id).
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// SROS2 enclave name (default `/`); used only with ROS_SECURITY_ENABLE=true,
    /// ROS_SECURITY_KEYSTORE and ROS_SECURITY_STRATEGY (docs/security.md).
    #[arg(long)]
    pub enclave: Option<String>,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 120.0)]
    pub timeout: f64,
    /// Print the report as JSON at the end.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let opts = DemoOptions {
        recording: args.recording.clone().unwrap_or_else(default_recording),
        object_model: args.object_model.clone(),
        properties_model: args.properties_model.clone(),
        rate: args.rate.max(0.0),
        domain_id: args.domain_id,
        timeout: Duration::from_secs_f64(args.timeout.clamp(1.0, 1e6)),
        enclave: args.enclave.clone(),
    };
    let rt = super::run::runtime()?;
    let report = rt.block_on(async move {
        let mut out = std::io::stdout();
        demo(&opts, &mut out).await
    })?;
    if args.json {
        outln!("{}", serde_json::to_string(&report)?);
    }
    rt.shutdown_timeout(Duration::from_secs(1));
    Ok(ExitCode::SUCCESS)
}
