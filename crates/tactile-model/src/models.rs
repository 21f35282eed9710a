//! The models of a daemon or of `tactile infer`: an object model, a properties model or both,
//! loaded together, checked against each other, and run on one frame at a time into buffers
//! that are kept from one frame to the next.
//!
//! A properties model trained on grasp-relative samples (`tactile_core::input`) is given
//! what it was trained on: [`Models::predict_frame_into`] keeps the stream's
//! [`GraspReference`] and runs that model only on frames its grasp finds ready, on their
//! grasp-relative form, answering nothing on the others.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};
use tactile_layout::Layout;

use crate::{Backend, Model, ModelError, Task};

/// The contract's nine property labels, in the order the outputs are given.
use tactile_core::PROPERTY_LABELS;
use tactile_core::{GraspPhase, GraspReference, InputMode};

/// Why a set of models cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelsError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("{path}: a {found} model, expected a {expected} model")]
    WrongTask {
        path: PathBuf,
        found: Task,
        expected: Task,
    },
    #[error("{path}: the properties model has no output {label:?}")]
    MissingPropertyOutput { path: PathBuf, label: &'static str },
    #[error("{path}: {source}")]
    Calibration {
        path: PathBuf,
        #[source]
        source: ModelError,
    },
    #[error("the properties model gave {got} outputs, fewer than its labels")]
    PropertyOutputs { got: usize },
}

pub type Result<T> = std::result::Result<T, ModelsError>;

/// A model file in use.
pub struct LoadedModel {
    pub model: Model,
    /// `<file stem>@<first 12 hex digits of the file's SHA-256>`.
    pub id: String,
    pub path: PathBuf,
}

impl LoadedModel {
    /// The model in `path`, which must be a `task` model for `layout`.
    pub fn load(path: &Path, layout: &Layout, task: Task) -> Result<LoadedModel> {
        let bytes = std::fs::read(path).map_err(|source| ModelsError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let model = Model::load(path, layout)?;
        if model.task() != task {
            return Err(ModelsError::WrongTask {
                path: path.to_path_buf(),
                found: model.task(),
                expected: task,
            });
        }
        Ok(LoadedModel {
            model,
            id: model_id(path, &bytes),
            path: path.to_path_buf(),
        })
    }
}

/// `<file stem>@<first 12 hex digits of the SHA-256 of bytes>`.
fn model_id(path: &Path, bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    let hex: String = digest.iter().take(6).map(|b| format!("{b:02x}")).collect();
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("model");
    format!("{stem}@{hex}")
}

/// The models of a node: at least one of the two.
pub struct Models {
    pub object: Option<LoadedModel>,
    pub properties: Option<LoadedModel>,
    /// For each contract property label, the model output holding it.
    property_index: Vec<usize>,
    /// How the models' training frames were calibrated (the same for both; checked at load).
    calibration: tactile_core::CalibrationConfig,
    /// The properties model's grasp state, when it takes grasp-relative frames.
    grasp: Option<GraspReference>,
    /// Scratch: the grasp-relative form of the current frame.
    relative: Vec<f32>,
}

impl Models {
    /// The models in the files given (either may be absent), on `backend`: an object model
    /// and a properties model, whose training frames must have been calibrated alike.
    pub fn load(
        object: Option<&Path>,
        properties: Option<&Path>,
        layout: &Layout,
        backend: Backend,
    ) -> Result<Models> {
        let load = |p: &Path, task| -> Result<LoadedModel> {
            let mut m = LoadedModel::load(p, layout, task)?;
            m.model = m.model.with_backend(backend)?;
            Ok(m)
        };
        let object = object.map(|p| load(p, Task::Object)).transpose()?;
        let properties = properties.map(|p| load(p, Task::Properties)).transpose()?;
        let property_index = match &properties {
            Some(p) => property_index(p)?,
            None => Vec::new(),
        };
        let calibration = match (&object, &properties) {
            (Some(o), Some(p)) => {
                p.model
                    .info
                    .check_calibration(
                        &o.model.info.calibration,
                        &format!("the object model {}", o.path.display()),
                    )
                    .map_err(|source| ModelsError::Calibration {
                        path: p.path.clone(),
                        source,
                    })?;
                o.model.info.calibration
            }
            (Some(m), None) | (None, Some(m)) => m.model.info.calibration,
            (None, None) => tactile_core::CalibrationConfig::default(),
        };
        let grasp = properties.as_ref().and_then(|p| {
            let input = p.model.info.input;
            (input.mode == InputMode::GraspRelative)
                .then(|| GraspReference::new(input, layout.map_len()))
        });
        Ok(Models {
            object,
            properties,
            property_index,
            calibration,
            grasp,
            relative: Vec::with_capacity(layout.len()),
        })
    }

    /// How the frames given to these models must be calibrated: as their training frames.
    pub fn calibration(&self) -> tactile_core::CalibrationConfig {
        self.calibration
    }

    /// The properties model's grasp state, when it takes grasp-relative frames.
    pub fn grasp(&self) -> Option<&GraspReference> {
        self.grasp.as_ref()
    }

    /// One calibrated hand frame of a stream (stamps in order, `touching` the driver's contact
    /// rule) through the models, as the daemon runs them: [`Models::predict_into`] when the
    /// properties model takes frames; otherwise the object model on the frame and the
    /// properties model on its grasp-relative form, on ready frames only
    /// ([`Predictions::properties`] empty on the others, [`Predictions::grasp`] says why).
    /// Allocates nothing once the buffers have their sizes.
    pub fn predict_frame_into(
        &mut self,
        frame: &[f32],
        stamp_ns: u64,
        touching: bool,
        out: &mut Predictions,
    ) -> Result<()> {
        let Some(grasp) = &mut self.grasp else {
            out.grasp = None;
            return self.predict_into(frame, out);
        };
        let phase = grasp.observe_into(stamp_ns, touching, frame, &mut self.relative);
        out.grasp = Some(phase);
        out.object.resize(
            self.object.as_ref().map_or(0, |m| m.model.labels().len()),
            0.0,
        );
        if let Some(o) = &self.object {
            let _s = tracing::debug_span!("forward", task = "object").entered();
            o.model.predict_into(frame, &mut out.object)?;
        }
        out.properties.clear();
        let Some(p) = &self.properties else {
            return Ok(());
        };
        if phase != GraspPhase::Ready {
            return Ok(());
        }
        out.raw.resize(p.model.labels().len(), 0.0);
        let _s = tracing::debug_span!("forward", task = "properties").entered();
        p.model.predict_into(&self.relative, &mut out.raw)?;
        self.pick_properties(out)
    }

    fn pick_properties(&self, out: &mut Predictions) -> Result<()> {
        out.properties.clear();
        for &i in &self.property_index {
            let Some(&v) = out.raw.get(i) else {
                return Err(ModelsError::PropertyOutputs { got: out.raw.len() });
            };
            out.properties.push(v);
        }
        Ok(())
    }

    /// Object probabilities (in the object model's label order) and the nine property
    /// probabilities (in the contract's order) of one frame, each model given the frame as it
    /// is: a sample of a dataset made for them. A stream of hand frames (the daemon, `tactile
    /// infer`) goes through [`Models::predict_frame_into`] instead, which gives a
    /// grasp-relative properties model what it takes.
    #[allow(clippy::type_complexity)]
    pub fn predict(&self, frame: &[f32]) -> Result<(Option<Vec<f32>>, Option<Vec<f32>>)> {
        let mut out = Predictions::default();
        self.predict_into(frame, &mut out)?;
        Ok((
            self.object.as_ref().map(|_| out.object),
            self.properties.as_ref().map(|_| out.properties),
        ))
    }

    /// [`Models::predict`] into buffers kept from one frame to the next: once they have
    /// grown to the models' outputs, a frame allocates nothing. A model that is not loaded
    /// leaves its buffer empty.
    pub fn predict_into(&self, frame: &[f32], out: &mut Predictions) -> Result<()> {
        let size = |v: &mut Vec<f32>, m: Option<&LoadedModel>| {
            v.resize(m.map_or(0, |m| m.model.labels().len()), 0.0);
        };
        size(&mut out.object, self.object.as_ref());
        size(&mut out.raw, self.properties.as_ref());
        match (&self.object, &self.properties) {
            (Some(o), Some(p)) => {
                // Both at once: one convolution pass when the properties model shares the
                // recognition model's (transfer learning copies it).
                let _s = tracing::debug_span!("forward", task = "object+properties").entered();
                o.model
                    .predict_pair_into(&p.model, frame, &mut out.object, &mut out.raw)?;
            }
            (Some(o), None) => {
                let _s = tracing::debug_span!("forward", task = "object").entered();
                o.model.predict_into(frame, &mut out.object)?;
            }
            (None, Some(p)) => {
                let _s = tracing::debug_span!("forward", task = "properties").entered();
                p.model.predict_into(frame, &mut out.raw)?;
            }
            (None, None) => {}
        }
        out.properties.clear();
        if self.properties.is_some() {
            self.pick_properties(out)?;
        }
        Ok(())
    }
}

/// For each contract property label, the output of `p` that holds it.
fn property_index(p: &LoadedModel) -> Result<Vec<usize>> {
    PROPERTY_LABELS
        .iter()
        .map(|&label| {
            p.model
                .labels()
                .iter()
                .position(|l| l == label)
                .ok_or_else(|| ModelsError::MissingPropertyOutput {
                    path: p.path.clone(),
                    label,
                })
        })
        .collect()
}

/// One frame's outputs (see [`Models::predict_into`]).
#[derive(Debug, Default, Clone)]
pub struct Predictions {
    /// In the object model's label order.
    pub object: Vec<f32>,
    /// In the contract's order ([`PROPERTY_LABELS`]).
    pub properties: Vec<f32>,
    /// The properties model's outputs in its own order.
    raw: Vec<f32>,
    /// Where the grasp stood on the frame, for a grasp-relative properties model
    /// ([`Models::predict_frame_into`]); `None` otherwise.
    pub grasp: Option<GraspPhase>,
}

/// The bundled models: the first `*object*` and `*properties*` model files in
/// [`bundled_dir`].
pub fn bundled() -> (Option<PathBuf>, Option<PathBuf>) {
    let dir = bundled_dir();
    (find_model(&dir, "object"), find_model(&dir, "properties"))
}

/// The first `*<task>*.safetensors` file (sorted by name) in `dir`.
pub fn find_model(dir: &Path, task: &str) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|e| e == "safetensors")
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.contains(task))
        })
        .collect();
    found.sort();
    found.into_iter().next()
}

/// The folder of the bundled models: `./models` when it exists, else the repository's.
pub fn bundled_dir() -> PathBuf {
    let here = PathBuf::from("models");
    if here.is_dir() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models")
}

/// Index and value of the largest probability (first on ties).
pub fn argmax(p: &[f32]) -> (usize, f32) {
    let mut best = (0, f32::NEG_INFINITY);
    for (i, &v) in p.iter().enumerate() {
        if v > best.1 {
            best = (i, v);
        }
    }
    if p.is_empty() {
        (0, 0.0)
    } else {
        best
    }
}
