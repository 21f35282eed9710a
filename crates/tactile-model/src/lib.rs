//! The morphology-specific CNN (MS-CNN) family of Funabashi et al., "Tactile Transfer Learning
//! and Object Recognition With a Multifingered Hand Using Morphology Specific Convolutional
//! Neural Networks" (IEEE TNNLS, 2022), in Candle, on the CPU.
//!
//! - [`arch`]: the nine architectures I..IX as descriptions (which map level, patch / finger /
//!   hand, each layer works on) and the one generator that turns a description and the hand
//!   [`Layout`](tactile_layout::Layout) into a [`Plan`]; [`Plan::table`] is `tactile arch`.
//! - [`net`]: the Candle layers ([`MorphConv`], [`MsCnn`]), built the candle way with
//!   `new(.., vb)`; the `vb` names are the safetensors keys.
//! - [`train`](mod@train): Adam, batch 100, early stop on held-out loss, transfer learning.
//! - [`model`]: the self-describing model file and the inference API the daemon uses.
//! - [`packed`]: the batch-1 inference path `Model::predict` runs (weights packed for the
//!   kernel, no per-frame allocation, AVX2 kernel), checked against the candle graph.
//! - [`packed_train`]: the training step `train` runs by default (forward, backward and Adam
//!   on packed buffers, without candle's per-op tensors), checked against candle's autograd.
//! - [`eval`]: the paper's metrics (accuracy over 10 draws of 1 500, per-class error,
//!   confusion, property accuracy, ROC AUC).
//!
//! A frame is `layout.len()` (880) `f32`: the hand map channel-major
//! (`c * 288 + row * 16 + col`), then the joints.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use std::path::Path;
//! use tactile_layout::Layout;
//! use tactile_model::{evaluate, train, Arch, Model, TrainOptions, TrainSpec};
//!
//! let layout = Layout::default_layout()?;
//! // tactile arch IV
//! println!("{}", tactile_model::arch_table(Arch::IV, &layout, 20)?);
//! // tactile train --arch IV --task object --data objects.safetensors --out iv.safetensors
//! let data = tactile_core::Dataset::load(Path::new("objects.safetensors"))?;
//! let (tr, te) = TrainSpec::default_splits(&data, false);
//! let spec = TrainSpec::new(Arch::IV, &data, tr, te.clone());
//! let mut log = std::fs::File::create("iv.train.jsonl")?;
//! let trained = train(&layout, &spec, &TrainOptions::default(), &mut |e| println!("{e:?}"), Some(&mut log))?;
//! let mut model = trained.model;
//! // tactile eval
//! let eval = evaluate(&model, &data, &te, 1)?;
//! model.info.metrics = eval.to_json();
//! model.save(Path::new("iv.safetensors"))?;
//! // the daemon
//! let model = Model::load(Path::new("iv.safetensors"), &layout)?;
//! let probs = model.predict(&vec![0.0; layout.len()])?;
//! # let _ = probs; Ok(()) }
//! ```

pub mod arch;
pub mod augment;
pub mod confidence;
pub mod eval;
pub mod model;
pub mod models;
pub mod net;
pub mod packed;
pub mod packed_train;
pub mod properties;
pub mod train;

use std::path::PathBuf;

pub use arch::{
    arch_table, Arch, ArchTable, Level, NetConfig, Output, ParamId, ParamKind, Plan, PropertyHead,
};
pub use augment::Augment;
pub use eval::{evaluate, roc_auc, Evaluation};
pub use model::{Expect, Model, ModelInfo, FORMAT};
pub use models::{
    argmax, Answering, Estimate, LoadedModel, Models, ModelsError, Predictions,
    DEFAULT_PROPERTIES_ANSWER_AFTER_S,
};
pub use net::{MorphConv, MsCnn};
pub use tactile_core::Task;
pub use train::{train, EpochReport, Standardize, TrainBackend, TrainOptions, TrainSpec, Trained};

pub use packed::{Backend, PackedNet, PackedScratch, WeightFormat};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error(transparent)]
    Output(#[from] tactile_core::output::OutputError),
    #[error("{}: the weights do not match their SHA-256 (a damaged file): the file says {expected}, the weights give {found}", path.display())]
    WeightsChecksum {
        path: PathBuf,
        expected: String,
        found: String,
    },
    #[error("unknown architecture {name:?} (expected I..IX or 1..9)")]
    UnknownArch { name: String },
    #[error("unknown parameter {key:?} (not a checkpoint key of any plan)")]
    UnknownParam { key: String },
    #[error("architecture {arch}: {reason}")]
    Architecture { arch: Arch, reason: String },
    #[error("{0}")]
    Candle(#[from] candle_core::Error),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a usable model file: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("{path}: {what} mismatch: the model has {found}, expected {expected}")]
    Mismatch {
        path: PathBuf,
        what: &'static str,
        expected: String,
        found: String,
    },
    #[error("calibration mismatch: the model was trained on frames calibrated {model}, {what} gives {given}")]
    Calibration {
        what: String,
        model: String,
        given: String,
    },
    #[error("taxel response missing: the model was trained on frames corrected by the taxel responses of {hands}, {what} gives uncorrected ones (give the hand's, --taxel-response or taxel_response)")]
    TaxelResponse { what: String, hands: String },
    #[error("input mismatch: the model was trained on {model}, {what} gives {given}")]
    Input {
        what: String,
        model: String,
        given: String,
    },
    #[error("a frame has {got} values, the model takes {expected}")]
    FrameLen { expected: usize, got: usize },
    #[error("dataset does not fit: {what}: the dataset has {found}, expected {expected}")]
    Dataset {
        what: &'static str,
        expected: String,
        found: String,
    },
    #[error("cannot train: {reason}")]
    Train { reason: String },
    #[error("transfer from {source_arch}/{source_task}: {reason}")]
    Transfer {
        source_arch: Arch,
        source_task: Task,
        reason: String,
    },
}

pub type Result<T> = std::result::Result<T, ModelError>;
