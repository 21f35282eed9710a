//! What the project's speed figures come from (docs/performance.md); `tactile bench` parses
//! its arguments and calls these.
//!
//! - [`suite`]: batch-1 forward latency p50/p99 per architecture and backend on one thread,
//!   batch-100 throughput, decode plus pairing rate, training samples/s, heap allocations per
//!   forward, peak RSS.
//! - [`daemon`]: the daemon in this process fed by `tactile replay` in a child process over
//!   loopback DDS, at one or more input rates: receive-to-publish latency, frames dropped,
//!   heap allocations per frame, RSS.
//! - [`forward`], [`train`], [`decode`]: the pieces `launch-scripts/bench-compare.sh` runs
//!   beside PyTorch and ONNX Runtime.
//!
//! Heap allocations are counted by [`tactile_alloc::Counting`], which the binary installs as its
//! global allocator; without it every allocation figure reads 0.
//!
//! Wall-clock time is read here only to measure; nothing it reads changes a result.

use std::path::PathBuf;

pub mod daemon;
pub mod decode;
pub mod forward;
pub mod stats;
pub mod suite;
pub mod train;

pub use stats::{median, percentile, random_frames, rss_kb, set_threads, LatencyFigures};
pub use tactile_alloc::{allocations, Counting};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Model(#[from] tactile_model::ModelError),
    #[error("model {path}")]
    LoadModel {
        path: PathBuf,
        #[source]
        source: tactile_model::ModelError,
    },
    #[error(transparent)]
    Driver(#[from] tactile_driver::DriverError),
    #[error(transparent)]
    Bag(#[from] tactile_bag::BagError),
    #[error("bag {path}")]
    OpenBag {
        path: PathBuf,
        #[source]
        source: tactile_bag::BagError,
    },
    #[error("bag {}: {source}", path.display())]
    TopicType {
        path: PathBuf,
        #[source]
        source: tactile_dataset::frames::WrongTopicType,
    },
    #[error("bag {path} has no {topic}")]
    NoTopic { path: PathBuf, topic: String },
    #[error(transparent)]
    Sim(#[from] tactile_sim::SimError),
    #[error("the simulator has no properties objects")]
    NoPropertiesObject,
    #[error("the simulator wrote no bag")]
    NoSimulatedBag,
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("frames {path}")]
    ReadFrames {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {bytes} bytes is not a whole number of {frame_len}-value f32 frames")]
    PartialFrames {
        path: PathBuf,
        bytes: usize,
        frame_len: usize,
    },
    #[error(transparent)]
    Output(#[from] tactile_core::output::OutputError),
    #[error("--rates: {rate} is not a positive speed factor")]
    Rate { rate: f64 },
    #[error("this executable")]
    CurrentExe {
        #[source]
        source: std::io::Error,
    },
    #[error("tokio runtime")]
    Runtime {
        #[source]
        source: std::io::Error,
    },
    #[error("tactile replay")]
    SpawnReplay {
        #[source]
        source: std::io::Error,
    },
    #[error("tactile replay failed ({status})")]
    ReplayFailed { status: std::process::ExitStatus },
    #[error("tactile replay --json output")]
    ReplayOutput {
        #[source]
        source: serde_json::Error,
    },
    #[error(transparent)]
    Node(#[from] tactile_ros::RosError),
    #[error("the node stopped early")]
    NodeStopped,
    #[error("node task: {reason}")]
    NodeTask { reason: String },
}

pub type Result<T> = std::result::Result<T, BenchError>;
