//! The `tracing` subscriber of every command.

/// The default log filter; `TACTILE_LOG` replaces it, `--ros-args --log-level` adjusts it.
pub const DEFAULT: &str = "warn,rustdds=off,ros2_client=error";
/// The daemon's: it says what it started and stopped at info, as ROS nodes do.
pub const RUN: &str = "info,rustdds=off,ros2_client=error";

/// Colours only on a terminal, and never with `NO_COLOR` set (<https://no-color.org>).
pub fn colour() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

/// Installs the `tracing` subscriber: stderr (unless disabled) and, for the daemon, `/rosout`.
pub fn init(default: &str, ros: Option<(&tactile_ros::ros_args::LogSettings, &str)>) {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    use tracing_subscriber::Layer;
    let base = std::env::var("TACTILE_LOG")
        .ok()
        .filter(|v| !v.trim().is_empty())
        .unwrap_or_else(|| default.to_string());
    let directives = match ros {
        Some((log, logger)) => log.filter_directives(&base, logger),
        None => base,
    };
    let filter = || {
        tracing_subscriber::EnvFilter::try_new(&directives)
            .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT))
    };
    let stderr = ros.is_none_or(|(log, _)| log.stdout).then(|| {
        tracing_subscriber::fmt::layer()
            .with_writer(std::io::stderr)
            .with_ansi(colour())
            .with_filter(filter())
    });
    let rosout = ros
        .filter(|(log, _)| log.rosout)
        .map(|_| tactile_ros::rosout::RosoutLayer::new().with_filter(filter()));
    tracing_subscriber::registry()
        .with(stderr)
        .with(rosout)
        .init();
}
