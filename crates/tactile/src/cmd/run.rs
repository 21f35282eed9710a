//! `tactile run`: the ROS 2 inference daemon (crate tactile-ros does the work).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use tactile_ros::config::Weights;
use tactile_ros::dds::{DdsOptions, Reliability};
use tactile_ros::NodeConfig;

/// `--domain-id` and `--interface`, shared by the DDS commands.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct DdsArgs {
    /// DDS domain (default: ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// Network interface to use, as an IP address or `loopback` (repeat; default: all).
    #[arg(long = "interface")]
    pub interfaces: Vec<String>,
    /// SROS2 enclave name, as `--ros-args -e` (default `/`); used only with
    /// ROS_SECURITY_ENABLE=true, ROS_SECURITY_KEYSTORE and ROS_SECURITY_STRATEGY
    /// (docs/security.md).
    #[arg(long)]
    pub enclave: Option<String>,
}

impl DdsArgs {
    pub fn apply(&self, dds: &mut DdsOptions) {
        if self.domain_id.is_some() {
            dds.domain_id = self.domain_id;
        }
        if !self.interfaces.is_empty() {
            dds.interfaces = self.interfaces.clone();
        }
        if self.enclave.is_some() {
            dds.enclave = self.enclave.clone();
        }
    }
    pub fn options(&self) -> DdsOptions {
        let mut d = DdsOptions::default();
        self.apply(&mut d);
        d
    }
}

/// Parses `FROM:=TO` (or `FROM=TO`).
pub fn parse_remap(s: &str) -> std::result::Result<(String, String), String> {
    s.split_once(":=")
        .or_else(|| s.split_once('='))
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .ok_or_else(|| format!("{s:?}: expected FROM:=TO"))
}

/// A multi-threaded tokio runtime for the DDS commands.
pub fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("tokio runtime")
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// TOML config file (keys as the ROS parameters); flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Node name (default tactile).
    #[arg(long)]
    pub node_name: Option<String>,
    /// Namespace: outputs go to <ns>/tactile/... (one daemon per hand).
    #[arg(long)]
    pub namespace: Option<String>,
    /// Layout: a built-in name or a layout TOML file.
    #[arg(long)]
    pub layout: Option<String>,
    /// Joint-name and topic preset (allegro-ros2, allegro-legacy).
    #[arg(long)]
    pub preset: Option<String>,
    /// Object model (default: models/*object*.safetensors).
    #[arg(long)]
    pub object_model: Option<PathBuf>,
    /// Properties model (default: models/*properties*.safetensors).
    #[arg(long)]
    pub properties_model: Option<PathBuf>,
    /// Tactile input topic (default: the preset's, /xServTopic).
    #[arg(long)]
    pub tactile_topic: Option<String>,
    /// Joint input topic (default: the preset's).
    #[arg(long)]
    pub joint_topic: Option<String>,
    /// Newest joint state older than this is not paired (ms, default 50).
    #[arg(long)]
    pub max_joint_age_ms: Option<f64>,
    /// Input QoS reliability: best-effort (sensor data, default) or reliable.
    #[arg(long, value_parser = parse_reliability)]
    pub qos: Option<Reliability>,
    /// Input QoS history depth (default 5).
    #[arg(long)]
    pub qos_depth: Option<usize>,
    /// Also publish tactile/hand_frame (tactile_msgs/HandFrame).
    #[arg(long)]
    pub publish_hand_frame: bool,
    /// Frames waiting for inference (oldest dropped when full; default 32).
    #[arg(long)]
    pub queue_depth: Option<usize>,
    /// Model weights for the forward: f32 (as trained, default) or bf16 (half the bytes;
    /// check the accuracy with `tactile bench accuracy` first).
    #[arg(long, value_parser = parse_weights)]
    pub weights: Option<Weights>,
    /// Run the inference thread under SCHED_FIFO at this priority (1-99; needs CAP_SYS_NICE
    /// or `ulimit -r`; refused, it stays on the normal scheduler and /diagnostics says so).
    /// 0 (default): the normal scheduler.
    #[arg(long, value_parser = clap::value_parser!(u8).range(0..=99))]
    pub inference_priority: Option<u8>,
    /// Topic remapping FROM:=TO (repeat).
    #[arg(long = "remap", value_parser = parse_remap)]
    pub remap: Vec<(String, String)>,
    #[command(flatten)]
    pub dds: DdsArgs,
    /// Print the effective config as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// ROS 2 arguments as rcl reads them (what `ros2 run` and launch_ros pass): --ros-args
    /// -r/--remap [node:]from:=to, -p/--param [node:]name:=value, --params-file FILE,
    /// --log-level [logger:=]level, --enable-/--disable-rosout-logs, --enable-/--disable-stdout-logs,
    /// -e/--enclave, ending with -- (docs/ros.md).
    #[arg(
        trailing_var_arg = true,
        allow_hyphen_values = true,
        value_name = "ROS_ARGS"
    )]
    pub ros_args: Vec<String>,
}

pub fn parse_weights(s: &str) -> std::result::Result<Weights, String> {
    Weights::parse(s).ok_or_else(|| format!("{s:?}: expected f32 or bf16"))
}

pub fn parse_reliability(s: &str) -> std::result::Result<Reliability, String> {
    Reliability::parse(s).ok_or_else(|| format!("{s:?}: expected best-effort or reliable"))
}

impl Args {
    /// The effective config, and warnings about the ROS arguments to log.
    pub fn config(&self) -> Result<(NodeConfig, Vec<String>)> {
        let mut c = match &self.config {
            Some(p) => NodeConfig::from_toml_file(p)?,
            None => NodeConfig::default(),
        };
        macro_rules! set {
            ($field:ident) => {
                if let Some(v) = &self.$field {
                    c.$field = v.clone();
                }
            };
        }
        set!(node_name);
        set!(namespace);
        set!(layout);
        set!(preset);
        set!(tactile_topic);
        set!(joint_topic);
        set!(max_joint_age_ms);
        set!(queue_depth);
        set!(weights);
        set!(inference_priority);
        if self.object_model.is_some() {
            c.object_model = self.object_model.clone();
        }
        if self.properties_model.is_some() {
            c.properties_model = self.properties_model.clone();
        }
        if let Some(q) = self.qos {
            c.qos.reliability = q;
        }
        if let Some(d) = self.qos_depth {
            c.qos.depth = d;
        }
        if self.publish_hand_frame {
            c.publish_hand_frame = true;
        }
        for (a, b) in &self.remap {
            c.remap.insert(a.clone(), b.clone());
        }
        self.dds.apply(&mut c.dds);
        let ros = tactile_ros::ros_args::RosArgs::parse(&self.ros_args)?;
        let warnings = ros.apply(&mut c)?;
        Ok((c, warnings))
    }
}

/// The daemon's settings, read before logging starts (the ROS arguments set its levels).
fn log_settings(args: &Args) -> Result<tactile_ros::ros_args::LogSettings> {
    Ok(tactile_ros::ros_args::RosArgs::parse(&args.ros_args)?.log)
}

pub fn run(args: Args) -> Result<ExitCode> {
    let log = log_settings(&args)?;
    let (config, warnings) = args.config()?;
    let logger = tactile_ros::rosout::logger_name(&config.namespace, &config.node_name);
    super::logging::init(super::logging::RUN, Some((&log, &logger)));
    for w in warnings {
        tracing::warn!("{w}");
    }
    if args.print_config {
        out!("{}", toml::to_string(&config).context("config as TOML")?);
        return Ok(ExitCode::SUCCESS);
    }
    let rt = runtime()?;
    let report = rt.block_on(async move {
        let shutdown = tactile_ros::dds::shutdown_on_signals()?;
        let status = Arc::new(tactile_ros::node::NodeStatus::default());
        tactile_ros::node::run(config, shutdown, status).await
    })?;
    eprintln!(
        "tactile run: {} tactile + {} joint messages, {} frames, {} published, dropped {:?}, refused {:?}, latency p50 {:.2} ms p99 {:.2} ms",
        report.tactile_messages,
        report.joint_messages,
        report.frames,
        report.published,
        report.dropped,
        report.rejected,
        report.latency.p50_ns as f64 / 1e6,
        report.latency.p99_ns as f64 / 1e6
    );
    rt.shutdown_timeout(std::time::Duration::from_secs(1));
    Ok(ExitCode::SUCCESS)
}
