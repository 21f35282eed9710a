//! The plain types the other crates share, with no I/O dependencies (no bag reader, no
//! driver, no SQLite, MCAP or zstd): what a network trains on and how it is labelled.
//!
//! - [`Task`] and the property label set ([`PROPERTY_GROUPS`], [`PROPERTY_LEVELS`],
//!   [`PROPERTY_LABELS`]);
//! - [`Dataset`], the dataset file (see [`Dataset::save`]), and its [`Provenance`];
//! - [`Split`], the splits the builder writes, and which pair a command uses by default
//!   ([`Protocol`], [`Dataset::default_splits`]);
//! - [`safetensors_io`], the deterministic safetensors writer of datasets and models;
//! - [`CalibrationConfig`], how the driver calibrates taxels (a dataset and a model record it);
//! - [`TaxelResponse`], a hand's taxel response calibration (known loads -> a reference
//!   taxel's counts), which the driver applies after the tare;
//! - [`InputConfig`] and [`GraspReference`], what a network is given: the frame, or its change
//!   since a reference frame of the grasp (a dataset and a model record it);
//! - [`standardise`], the per-value standardisation of frames;
//! - [`output`], how every output file is checked and written.
//!
//! `tactile-dataset` builds datasets from bags and re-exports all of this; `tactile-model`
//! trains and evaluates on it without the I/O crates.

pub mod calibration;
pub mod dataset;
pub mod input;
pub mod output;
pub mod response;
pub mod safetensors_io;
pub mod split;
pub mod standardise;

use std::fmt;

pub use calibration::{CalibrationConfig, CalibrationMode};
pub use dataset::{Dataset, DatasetFileError, Provenance, FORMAT, SPLITS};
pub use input::{GraspPhase, GraspReference, InputConfig, InputMode};
pub use response::{ResponseError, TaxelResponse};
pub use split::{Protocol, Split, SplitChoice, ALL_SAMPLES};
pub use standardise::{Spread, Standardisation, StandardiseRule};

/// The three property groups, in order.
pub const PROPERTY_GROUPS: [&str; 3] = ["heaviness", "softness", "slipperiness"];
/// The three levels of each group, in order.
pub const PROPERTY_LEVELS: [&str; 3] = ["low", "medium", "high"];
/// The nine property outputs in the design's fixed order (`heaviness_low` ...).
pub const PROPERTY_LABELS: [&str; 9] = [
    "heaviness_low",
    "heaviness_medium",
    "heaviness_high",
    "softness_low",
    "softness_medium",
    "softness_high",
    "slipperiness_low",
    "slipperiness_medium",
    "slipperiness_high",
];

/// Which network a dataset trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// Recognise one of N objects (softmax).
    Object,
    /// Nine property labels, low/medium/high of heaviness, softness, slipperiness (sigmoid).
    Properties,
}

impl Task {
    pub fn as_str(self) -> &'static str {
        match self {
            Task::Object => "object",
            Task::Properties => "properties",
        }
    }
    pub fn parse(s: &str) -> Option<Task> {
        match s {
            "object" => Some(Task::Object),
            "properties" => Some(Task::Properties),
            _ => None,
        }
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}
