//! From labelled trial bags to training sets.
//!
//! A corpus is a folder of rosbag2 bags, one per trial, with a label manifest `trials.csv`
//! beside them (see [`manifest`]). [`build`] decodes every bag through the same driver the
//! daemon uses ([`frames`]) and samples frames as the paper did; the result is a [`Dataset`],
//! saved as one safetensors file (see [`Dataset::save`] for the tensors and metadata it holds).
//!
//! The dataset file, the task and label sets, the splits and the safetensors writer are
//! `tactile-core`'s (no I/O crates), re-exported here.

pub mod baseline;
pub mod build;
pub mod frames;
pub mod manifest;

use std::path::PathBuf;

pub use build::{build, build_many, merge, BuildOptions, BuildReport};
pub use manifest::{Manifest, Trial, TrialLabel};
pub use tactile_core::{
    safetensors_io, split, Dataset, DatasetFileError, Protocol, Provenance, Split, SplitChoice,
    Task, FORMAT, PROPERTY_GROUPS, PROPERTY_LABELS, PROPERTY_LEVELS, SPLITS,
};

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Reading or writing the dataset file, or a split not in it.
    #[error(transparent)]
    File(#[from] DatasetFileError),
    #[error("{path} line {line}: {reason}")]
    Manifest {
        path: PathBuf,
        line: usize,
        reason: String,
    },
    #[error("bag {bag}: {source}")]
    Bag {
        bag: PathBuf,
        #[source]
        source: tactile_bag::BagError,
    },
    #[error("bag {bag}: {reason}")]
    Trial { bag: PathBuf, reason: String },
    #[error("{0}")]
    Driver(#[from] tactile_driver::DriverError),
    #[error("{0}")]
    Layout(#[from] tactile_layout::LayoutError),
    /// Corpus folders that cannot go into one dataset.
    #[error("{0}")]
    Corpora(String),
}

pub type Result<T> = std::result::Result<T, DatasetError>;
