//! The models of a daemon or of `tactile infer`: an object model, a properties model or both,
//! loaded together, checked against each other, and run on one frame at a time into buffers
//! that are kept from one frame to the next.
//!
//! A properties model trained on grasp-relative samples (`tactile_core::input`) is given
//! what it was trained on: [`Models::predict_frame_into`] keeps the stream's
//! [`GraspReference`] and runs that model only on frames its grasp finds ready, on their
//! grasp-relative form, answering nothing on the others. Its answers are published as
//! [`Answering`] says: from a time after the grasp's reference (never earlier than the
//! model's training frames), and by default as the grasp's estimate, the mean of the model's
//! logits over the grasp's answered frames so far: an object's properties do not change
//! while it is held, and one frame's answer is noisier than the grasp's.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};
use tactile_layout::Layout;

use crate::{Backend, Model, ModelError, Task};

/// The contract's nine property labels, in the order the outputs are given.
use tactile_core::PROPERTY_LABELS;
use tactile_core::{GraspPhase, GraspReference, InputMode};

/// Default [`Answering::answer_after_s`]: the simulator's lift begins 0.5-1.3 s after first
/// contact and loads the contacts fully 0.5 s later (docs/data.md), so 1.5 s after a
/// reference taken 0.3 s after contact the object's weight has shown in every trial. Before
/// it heaviness and slipperiness cannot be known: answered from 0.2 s, the bundled model's
/// first second of a grasp on hand 4's catalogue was right 71-78 % of the time
/// (docs/results.md, "When a grasp is answered").
pub const DEFAULT_PROPERTIES_ANSWER_AFTER_S: f64 = 1.5;

/// What a grasp-relative properties model's published answer is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Estimate {
    /// The mean of the model's logits over the grasp's answered frames so far, turned back
    /// into probabilities (the default): for the nine sigmoids each output's log-odds, for a
    /// softmax per property each level's log-probability, then that property's softmax.
    /// A frame that is sure counts for more than one that is not.
    #[default]
    GraspMean,
    /// The mean of the model's probabilities over the grasp's answered frames so far
    /// (published from 2026-12-22 until the logits' mean, which scored higher on every fresh
    /// corpus measured; docs/results.md).
    GraspMeanProbability,
    /// The model's outputs on this frame alone.
    Frame,
}

impl Estimate {
    /// Every estimate, in the order of their names in [`Estimate::NAMES`].
    pub const ALL: [Estimate; 3] = [
        Estimate::GraspMean,
        Estimate::GraspMeanProbability,
        Estimate::Frame,
    ];
    /// The names an estimate is given by, for messages.
    pub const NAMES: &'static str = "grasp-mean, grasp-mean-probability or frame";

    pub fn as_str(self) -> &'static str {
        match self {
            Estimate::GraspMean => "grasp-mean",
            Estimate::GraspMeanProbability => "grasp-mean-probability",
            Estimate::Frame => "frame",
        }
    }

    pub fn parse(s: &str) -> Option<Estimate> {
        Estimate::ALL.into_iter().find(|e| e.as_str() == s)
    }

    /// What it is, in words.
    pub fn describe(self) -> &'static str {
        match self {
            Estimate::GraspMean => "the mean of the grasp's logits so far",
            Estimate::GraspMeanProbability => "the mean of the grasp's probabilities so far",
            Estimate::Frame => "each frame's own outputs",
        }
    }
}

impl std::fmt::Display for Estimate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// When and what a grasp-relative properties model answers (a frame-input model answers
/// every frame with its own outputs, whatever this says).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answering {
    /// Seconds from the grasp's reference to its first answer; a model trained on later
    /// frames (its input's `answer_after_s`) answers from those instead.
    pub answer_after_s: f64,
    pub estimate: Estimate,
}

impl Default for Answering {
    /// From [`DEFAULT_PROPERTIES_ANSWER_AFTER_S`], the mean of the grasp's logits.
    fn default() -> Self {
        Answering {
            answer_after_s: DEFAULT_PROPERTIES_ANSWER_AFTER_S,
            estimate: Estimate::GraspMean,
        }
    }
}

impl Answering {
    /// Checks the numbers; `Err` holds the reason.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.answer_after_s.is_finite() && self.answer_after_s >= 0.0 {
            Ok(())
        } else {
            Err(format!(
                "answer after {} s: a number of seconds, 0 or more",
                self.answer_after_s
            ))
        }
    }
}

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
    #[error("{0}")]
    Answering(String),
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

/// Smallest distance from 0 and 1 a probability keeps before its logarithm is taken: a
/// saturated output (an f32 sigmoid reaches exactly 1 from a logit of about 17) counts as
/// that sure and no surer.
const PROBABILITY_FLOOR: f32 = 1e-6;

fn clamp_probability(p: f32) -> f32 {
    p.clamp(PROBABILITY_FLOOR, 1.0 - PROBABILITY_FLOOR)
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
    answering: Answering,
    /// The grasp's estimate so far (contract order), over `estimate_frames` answered frames
    /// of grasp number `estimate_grasp`: the mean of the outputs as [`Estimate`] says, logits
    /// or probabilities.
    estimate: Vec<f32>,
    estimate_frames: u64,
    estimate_grasp: u64,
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
        let mut models = Models {
            object,
            properties,
            property_index,
            calibration,
            grasp: None,
            relative: Vec::with_capacity(layout.len()),
            answering: Answering::default(),
            estimate: Vec::with_capacity(PROPERTY_LABELS.len()),
            estimate_frames: 0,
            estimate_grasp: 0,
        };
        models.set_answering(Answering::default(), layout.map_len())?;
        Ok(models)
    }

    /// The models with `answering` instead of [`Answering::default`]; the grasp begins anew.
    pub fn with_answering(mut self, answering: Answering, layout: &Layout) -> Result<Models> {
        self.set_answering(answering, layout.map_len())?;
        Ok(self)
    }

    fn set_answering(&mut self, answering: Answering, map_len: usize) -> Result<()> {
        answering.validate().map_err(ModelsError::Answering)?;
        self.answering = answering;
        self.grasp = self.properties.as_ref().and_then(|p| {
            let mut input = p.model.info.input;
            input.answer_after_s = input.answer_after_s.max(answering.answer_after_s);
            (input.mode == InputMode::GraspRelative).then(|| GraspReference::new(input, map_len))
        });
        self.estimate_frames = 0;
        self.estimate_grasp = 0;
        Ok(())
    }

    /// When and what the properties model answers.
    pub fn answering(&self) -> Answering {
        self.answering
    }

    /// Seconds from a grasp's reference to the properties model's first answer (the later of
    /// [`Answering::answer_after_s`] and the model's training frames'); `None` for a model that
    /// takes frames as they are.
    pub fn answer_after_s(&self) -> Option<f64> {
        self.grasp.as_ref().map(|g| g.config().answer_after_s)
    }

    /// How the frames given to these models must be calibrated: as their training frames.
    pub fn calibration(&self) -> tactile_core::CalibrationConfig {
        self.calibration
    }

    /// Refuses uncorrected frames (`response`: the hand of the taxel response the driver
    /// applies, if any) for a model trained on corrected ones
    /// ([`crate::ModelInfo::check_taxel_response`]).
    pub fn check_taxel_response(&self, response: Option<&str>, what: &str) -> Result<()> {
        for m in self.object.iter().chain(&self.properties) {
            m.model
                .info
                .check_taxel_response(response, what)
                .map_err(|source| ModelsError::Calibration {
                    path: m.path.clone(),
                    source,
                })?;
        }
        Ok(())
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
            out.estimate_frames = 0;
            return self.predict_into(frame, out);
        };
        let phase = grasp.observe_into(stamp_ns, touching, frame, &mut self.relative);
        let grasp_number = grasp.grasps();
        out.grasp = Some(phase);
        out.estimate_frames = 0;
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
        // A softmax per property is averaged in log-probabilities, nine sigmoids in log-odds.
        let group_softmax = p.model.info.config.property_head == crate::PropertyHead::Softmax;
        self.pick_properties(out)?;
        if self.estimate_grasp != grasp_number {
            self.estimate_grasp = grasp_number;
            self.estimate_frames = 0;
        }
        self.estimate_frames += 1;
        out.estimate_frames = self.estimate_frames;
        let logits = match self.answering.estimate {
            Estimate::Frame => return Ok(()),
            Estimate::GraspMean => true,
            Estimate::GraspMeanProbability => false,
        };
        // The running mean: the first frame's values, then each frame's share 1 / n.
        let n = self.estimate_frames as f32;
        self.estimate.resize(out.properties.len(), 0.0);
        for (m, p) in self.estimate.iter_mut().zip(out.properties.iter_mut()) {
            let v = if !logits {
                *p
            } else if group_softmax {
                clamp_probability(*p).ln()
            } else {
                let q = clamp_probability(*p);
                (q / (1.0 - q)).ln()
            };
            // The first answer stays the frame's own, exactly.
            if self.estimate_frames == 1 {
                *m = v;
            } else {
                *m += (v - *m) / n;
                *p = *m;
            }
        }
        if logits && self.estimate_frames > 1 {
            if group_softmax {
                for group in out.properties.chunks_mut(3) {
                    let top = group.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let sum: f32 = group.iter().map(|l| (l - top).exp()).sum();
                    for l in group.iter_mut() {
                        *l = (*l - top).exp() / sum;
                    }
                }
            } else {
                for l in out.properties.iter_mut() {
                    *l = 1.0 / (1.0 + (-*l).exp());
                }
            }
        }
        Ok(())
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
    /// The grasp's answered frames so far, this one included, when `properties` answers for a
    /// grasp-relative model (its estimate's frames); 0 otherwise.
    pub estimate_frames: u64,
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
