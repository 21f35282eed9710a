//! The ROS 2 side of tactile: the one crate that does DDS and async I/O.
//!
//! It adapts the pure crates (layout, driver, bag, model) to ROS 2 with
//! [ros2-client](https://crates.io/crates/ros2-client) and RustDDS, with no ROS install:
//!
//! - [`node`]: `tactile run`, the inference daemon. Sensor-data (best-effort) subscriptions to
//!   the layout's tactile and joint topics, a [`Driver`](tactile_driver::Driver) pairing them
//!   into hand frames on the receive task, the MS-CNN on a dedicated thread fed by a bounded
//!   drop-oldest queue, and the outputs of the design's contract (`/tactile/object`,
//!   `/tactile/properties`, `/tactile/inference`, `/diagnostics` at 1 Hz, optionally
//!   `/tactile/hand_frame`), and the `~/tare` service ([`tare`]).
//! - [`replay`]: a rosbag2 bag onto its recorded topics, raw CDR untouched, at recorded timing
//!   from a monotonic clock.
//! - [`echo`] and [`record`]: print or record any topic, raw CDR through RustDDS readers.
//! - [`demo`]: daemon + replay + subscriber in one process over loopback DDS.
//! - [`dds`]: what they share: participants (`ROS_DOMAIN_ID`, interfaces), QoS, raw CDR
//!   adapters, ROS <-> DDS names, shutdown signals.

pub mod clock;
pub mod config;
pub mod dds;
pub mod demo;
pub mod echo;
pub mod hand_map;
pub mod health;
pub mod node;
pub mod params;
pub mod record;
pub mod reload;
pub mod replay;
pub mod ros_args;
pub mod rosout;
pub mod sched;
pub mod security;
mod stats;
pub mod tare;
pub mod view;

pub use config::{NodeConfig, QosChoice};
pub use dds::{DdsOptions, Shutdown};

use std::path::PathBuf;

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    #[error("ROS_DOMAIN_ID {value:?} is not a domain id (0..=232)")]
    DomainId { value: String },
    #[error("network interface {value:?}: expected an IP address or \"loopback\"")]
    Interface { value: String },
    #[error("DDS: {what}: {reason}")]
    Dds { what: String, reason: String },
    #[error("ROS name {name:?}: {reason}")]
    Name { name: String, reason: String },
    #[error("type {type_name:?} is not a ROS type name (pkg/msg/Name)")]
    TypeName { type_name: String },
    /// A setting refused: the parameter (or option), its value as given, and why.
    #[error("parameter {name} = {value}: {reason}")]
    Parameter {
        name: String,
        value: String,
        reason: String,
    },
    #[error("unknown parameter {name:?}")]
    UnknownParameter { name: String },
    /// A config or parameters file that does not parse, or says something refused.
    #[error("{path}: {reason}")]
    ConfigFile { path: PathBuf, reason: String },
    /// The ROS arguments (`--ros-args ...`), refused as rcl would refuse them.
    #[error("{reason}")]
    RosArgs { reason: String },
    #[error("no model: none configured (object_model, properties_model) and none in {}", dir.display())]
    NoModel { dir: PathBuf },
    #[error("topic {topic} is not in the bag")]
    TopicNotInBag { topic: String },
    #[error("nothing to record: no topics given")]
    NoTopics,
    /// A `tactile record` label that cannot go into the bag folder's trials.csv.
    #[error("{path}: {reason}")]
    TrialLabel { path: PathBuf, reason: String },
    #[error("cannot start the {what} thread: {source}")]
    Thread {
        what: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Layout(#[from] tactile_layout::LayoutError),
    #[error(transparent)]
    Driver(#[from] tactile_driver::DriverError),
    #[error(transparent)]
    Bag(#[from] tactile_bag::BagError),
    #[error(transparent)]
    Model(#[from] tactile_model::ModelError),
    #[error(transparent)]
    Models(#[from] tactile_model::ModelsError),
    #[error(transparent)]
    Dataset(#[from] tactile_dataset::DatasetError),
    #[error("timed out after {seconds} s: {what}")]
    Timeout { what: String, seconds: f64 },
    /// DDS Security refused: no usable enclave under `ROS_SECURITY_STRATEGY=Enforce`.
    #[error("DDS security: {reason}")]
    Security { reason: String },
    #[error("{0}")]
    Failed(String),
}

pub type Result<T> = std::result::Result<T, RosError>;

impl RosError {
    pub(crate) fn dds(what: impl Into<String>, reason: impl std::fmt::Display) -> RosError {
        RosError::Dds {
            what: what.into(),
            reason: reason.to_string(),
        }
    }
    pub(crate) fn parameter(
        name: impl Into<String>,
        value: impl std::fmt::Display,
        reason: impl Into<String>,
    ) -> RosError {
        RosError::Parameter {
            name: name.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> RosError {
        RosError::Io {
            path: path.into(),
            source,
        }
    }
}
