//! Model files and the inference API.
//!
//! A model file is safetensors: every parameter of the [`Plan`] as F32 under its layer name
//! (`conv1.patch.index.tip.weight`, ..., `fc1.weight`, `out.bias`), and a `__metadata__` that
//! makes it self-describing (design, "Model files"):
//!
//! | key | value |
//! | --- | --- |
//! | `format` | [`FORMAT`] |
//! | `architecture` | `I` .. `IX` |
//! | `task` | `object` or `properties` |
//! | `labels` | JSON array of the output labels, in output order |
//! | `layout`, `layout_hash` | the layout the model was trained on |
//! | `normalisation` | JSON: taxel full scale, tare, joint rule |
//! | `calibration` | JSON `CalibrationConfig` of the driver the training frames came through (mode `tare` or `raw`, window, thresholds); absent in files from before it was recorded, which were raw |
//! | `input` | JSON `InputConfig`: what the model is given, when not the frame as it is (`grasp-relative`: the taxels' change since the grasp's reference frame, with its timing; `tactile_core::input`); absent for frame input |
//! | `taxel_response` | the hands whose taxel response (`tactile_core::response`) the training frames were corrected with, from the dataset; absent when none was (the bundled models) |
//! | `config` | JSON [`NetConfig`]: channels, FC1 width, outputs |
//! | `dataset`, `seed`, `epochs`, `metrics` | provenance; `metrics` is JSON (test results) |
//! | `transfer_from` | the recognition model whose conv layers were copied, if any |
//! | `confidence_temperature` | properties: JSON `[T_heaviness, T_softness, T_slipperiness]` folded into the output layer by `tactile calibrate` ([`crate::confidence`]); absent when never calibrated |
//!
//! Files are written with sorted metadata keys so that a seed gives identical bytes.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use candle_core::{Device, Module, Tensor};
use serde::{Deserialize, Serialize};
use tactile_core::safetensors_io::{self, TensorOut};
use tactile_core::{CalibrationConfig, InputConfig, InputMode};
use tactile_layout::Layout;

use crate::arch::{Arch, NetConfig, Output, ParamId, Plan};
use crate::net::{const_builder, MsCnn};
use crate::packed::{Backend, PackedNet, PackedScratch, WeightFormat};
use crate::{ModelError, Result, Task};

/// Version of the model file format, in its metadata as `format`.
pub const FORMAT: &str = "tactile-model/1";

/// What a model file says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    pub arch: Arch,
    pub task: Task,
    pub labels: Vec<String>,
    pub layout_name: String,
    pub layout_hash: String,
    /// JSON object: `taxel_full_scale`, `tare`, `joints`.
    pub normalisation: serde_json::Value,
    /// How the taxels were calibrated in the frames it was trained on; frames given to it must
    /// be calibrated the same way ([`ModelInfo::check_calibration`]).
    pub calibration: CalibrationConfig,
    /// What the model is given: the frame, or its grasp-relative form
    /// ([`ModelInfo::check_input`]).
    pub input: InputConfig,
    /// The hands whose taxel response corrected its training frames (from the dataset);
    /// `None`: tared counts as they are. Such a model is refused frames without one
    /// ([`ModelInfo::check_taxel_response`]).
    pub taxel_response: Option<String>,
    pub config: NetConfig,
    /// The dataset file it was trained on.
    pub dataset: String,
    pub seed: u64,
    /// Epochs trained (the weights are those of the best held-out epoch).
    pub epochs: usize,
    /// Test metrics (JSON, from [`crate::eval`]); `null` until evaluated.
    pub metrics: serde_json::Value,
    pub transfer_from: Option<String>,
    /// Properties: the temperatures each property's outputs were divided by to calibrate its
    /// confidence ([`crate::confidence`]), already folded into the output layer; `None` when
    /// never calibrated.
    pub confidence_temperature: Option<[f32; 3]>,
}

impl ModelInfo {
    fn metadata(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert("format".into(), FORMAT.into());
        m.insert("architecture".into(), self.arch.name().into());
        m.insert("task".into(), self.task.as_str().into());
        m.insert("labels".into(), j(&self.labels));
        m.insert("layout".into(), self.layout_name.clone());
        m.insert("layout_hash".into(), self.layout_hash.clone());
        m.insert("normalisation".into(), j(&self.normalisation));
        m.insert("calibration".into(), j(&self.calibration.recorded()));
        if self.input.mode != InputMode::Frame {
            m.insert("input".into(), j(&self.input.recorded()));
        }
        if let Some(r) = &self.taxel_response {
            m.insert("taxel_response".into(), r.clone());
        }
        m.insert("config".into(), j(&self.config));
        m.insert("dataset".into(), self.dataset.clone());
        m.insert("seed".into(), self.seed.to_string());
        m.insert("epochs".into(), self.epochs.to_string());
        m.insert("metrics".into(), j(&self.metrics));
        if let Some(t) = &self.confidence_temperature {
            m.insert("confidence_temperature".into(), j(t));
        }
        if let Some(t) = &self.transfer_from {
            m.insert("transfer_from".into(), t.clone());
        }
        m
    }

    fn from_metadata(meta: &HashMap<String, String>, path: &Path) -> Result<ModelInfo> {
        let bad = |reason: String| ModelError::Format {
            path: path.to_path_buf(),
            reason,
        };
        let get = |k: &str| {
            meta.get(k)
                .cloned()
                .ok_or_else(|| bad(format!("metadata has no {k:?}")))
        };
        let format = get("format")?;
        if format != FORMAT {
            return Err(ModelError::Mismatch {
                path: path.to_path_buf(),
                what: "format",
                expected: FORMAT.into(),
                found: format,
            });
        }
        let arch_s = get("architecture")?;
        let arch = Arch::parse(&arch_s).map_err(|_| bad(format!("architecture {arch_s:?}")))?;
        let task_s = get("task")?;
        let task = Task::parse(&task_s).ok_or_else(|| bad(format!("task {task_s:?}")))?;
        let json = |k: &str| -> Result<serde_json::Value> {
            serde_json::from_str(&get(k)?).map_err(|e| bad(format!("{k}: {e}")))
        };
        let labels: Vec<String> =
            serde_json::from_value(json("labels")?).map_err(|e| bad(format!("labels: {e}")))?;
        let config: NetConfig =
            serde_json::from_value(json("config")?).map_err(|e| bad(format!("config: {e}")))?;
        if config.arch != arch {
            return Err(bad(format!(
                "config is for architecture {}, the file says {arch}",
                config.arch
            )));
        }
        if config.outputs != labels.len() {
            return Err(bad(format!(
                "{} outputs but {} labels",
                config.outputs,
                labels.len()
            )));
        }
        let num = |k: &str| -> Result<u64> {
            let s = get(k)?;
            s.parse()
                .map_err(|_| bad(format!("{k} {s:?} is not a number")))
        };
        Ok(ModelInfo {
            arch,
            task,
            labels,
            layout_name: get("layout")?,
            layout_hash: get("layout_hash")?,
            normalisation: json("normalisation")?,
            calibration: match meta.get("calibration") {
                None => CalibrationConfig::default(),
                Some(text) => {
                    let c: CalibrationConfig =
                        serde_json::from_str(text).map_err(|e| bad(format!("calibration: {e}")))?;
                    c.validate().map_err(bad)?;
                    c
                }
            },
            input: match meta.get("input") {
                None => InputConfig::default(),
                Some(text) => {
                    InputConfig::from_recorded(text).map_err(|e| bad(format!("input: {e}")))?
                }
            },
            taxel_response: meta.get("taxel_response").cloned(),
            config,
            dataset: get("dataset")?,
            seed: num("seed")?,
            epochs: num("epochs")? as usize,
            metrics: json("metrics")?,
            transfer_from: meta.get("transfer_from").cloned(),
            confidence_temperature: match meta.get("confidence_temperature") {
                None => None,
                Some(text) => {
                    let t: [f32; 3] = serde_json::from_str(text)
                        .map_err(|e| bad(format!("confidence_temperature: {e}")))?;
                    if t.iter().any(|v| !v.is_finite() || *v <= 0.0) {
                        return Err(bad(format!(
                            "confidence_temperature {t:?}: each must be finite and above 0"
                        )));
                    }
                    Some(t)
                }
            },
        })
    }
}

impl ModelInfo {
    /// Refuses frames calibrated otherwise than the model's training frames (`what` names
    /// them, e.g. the dataset file or `--calibration`).
    pub fn check_calibration(&self, given: &CalibrationConfig, what: &str) -> Result<()> {
        if given.recorded() == self.calibration.recorded() {
            return Ok(());
        }
        Err(ModelError::Calibration {
            what: what.to_string(),
            model: self.calibration.describe(),
            given: given.recorded().describe(),
        })
    }
}

impl ModelInfo {
    /// Refuses frames whose taxels were not corrected by a taxel response when the model's
    /// training frames were (`given`: the hands of the response applied, if one is; `what`
    /// names the frames). A model trained on uncorrected hands takes either: its training
    /// hands' taxels scatter around the reference, which a response makes every hand.
    pub fn check_taxel_response(&self, given: Option<&str>, what: &str) -> Result<()> {
        match (&self.taxel_response, given) {
            (Some(hands), None) => Err(ModelError::TaxelResponse {
                what: what.to_string(),
                hands: hands.clone(),
            }),
            _ => Ok(()),
        }
    }
}

impl ModelInfo {
    /// Refuses samples that hold another input than the model's training samples, or that
    /// begin earlier in their grasps than those did (`what` names them, e.g. the dataset
    /// file).
    pub fn check_input(&self, given: &InputConfig, what: &str) -> Result<()> {
        let (g, m) = (given.recorded(), self.input.recorded());
        // Samples from later in their grasps than the model's training frames began are
        // frames it answers on (the daemon may answer later than that).
        let later = InputConfig {
            answer_after_s: m.answer_after_s,
            ..g
        };
        if g == m || (later == m && g.answer_after_s >= m.answer_after_s) {
            return Ok(());
        }
        Err(ModelError::Input {
            what: what.to_string(),
            model: self.input.describe(),
            given: given.recorded().describe(),
        })
    }
}

/// Serialising these plain values cannot fail.
fn j<T: Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// The normalisation a layout implies, as stored in model files.
pub fn normalisation_json(layout: &Layout) -> serde_json::Value {
    let n = layout.normalisation();
    serde_json::json!({
        "taxel_full_scale": n.taxel_full_scale,
        "tare": n.tare,
        "joints": "(q - lower) / (upper - lower), URDF limits of the layout",
    })
}

/// What a caller requires of a model it loads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Expect {
    pub arch: Option<Arch>,
    pub task: Option<Task>,
}

/// A trained network with its description, ready for inference.
pub struct Model {
    pub info: ModelInfo,
    plan: Plan,
    net: MsCnn,
    tensors: HashMap<String, Tensor>,
    device: Device,
    /// What [`Model::predict`] and [`Model::predict_batch`] run.
    backend: Backend,
    /// The packed batch-1 network and its buffers (one caller at a time; others get a
    /// buffer of their own).
    packed: PackedNet,
    scratch: Mutex<PackedScratch>,
}

/// The metadata key of the weights' SHA-256 ([`WeightsDigest`]), checked at every load.
pub const WEIGHTS_SHA256: &str = "weights_sha256";

/// SHA-256 over every parameter in the plan's order: its checkpoint key, a 0 byte, then its
/// values as little-endian f32, as the file stores them. A flipped bit in a weight changes it.
#[derive(Default)]
struct WeightsDigest(sha2::Sha256);

impl WeightsDigest {
    fn add(&mut self, name: &str, le_f32: &[u8]) {
        use sha2::Digest;
        self.0.update(name.as_bytes());
        self.0.update([0]);
        self.0.update(le_f32);
    }

    fn finish(self) -> String {
        use sha2::Digest;
        self.0
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}

impl Model {
    /// A model from parameter tensors (all of `plan.params()`, checked).
    pub fn from_tensors(
        info: ModelInfo,
        plan: Plan,
        tensors: HashMap<String, Tensor>,
        device: &Device,
    ) -> Result<Model> {
        for p in plan.params() {
            match tensors.get(&p.name) {
                Some(t) if t.dims() == p.shape.as_slice() => {}
                Some(t) => {
                    return Err(ModelError::Architecture {
                        arch: plan.config.arch,
                        reason: format!(
                            "{} has shape {:?}, expected {:?}",
                            p.name,
                            t.dims(),
                            p.shape
                        ),
                    })
                }
                None => {
                    return Err(ModelError::Architecture {
                        arch: plan.config.arch,
                        reason: format!("no tensor {}", p.name),
                    })
                }
            }
        }
        let net = MsCnn::new(&plan, const_builder(tensors.clone(), device))?;
        let packed = Model::pack(&plan, &tensors, info.task, WeightFormat::F32)?;
        let scratch = Mutex::new(packed.scratch());
        Ok(Model {
            info,
            plan,
            net,
            tensors,
            device: device.clone(),
            backend: Backend::default(),
            packed,
            scratch,
        })
    }

    fn pack(
        plan: &Plan,
        tensors: &HashMap<String, Tensor>,
        task: Task,
        format: WeightFormat,
    ) -> Result<PackedNet> {
        let param = |id: &ParamId| -> Result<Vec<f32>> {
            let t = tensors
                .get(&id.to_string())
                .ok_or_else(|| ModelError::Architecture {
                    arch: plan.config.arch,
                    reason: format!("no tensor {id}"),
                })?;
            Ok(t.flatten_all()?.to_vec1::<f32>()?)
        };
        PackedNet::new(plan, param, Output::of(task, &plan.config), format)
    }

    /// The same model running `backend` for [`Model::predict`] and
    /// [`Model::predict_batch`] (default [`Backend::Fast`]).
    pub fn with_backend(mut self, backend: Backend) -> Result<Model> {
        if let Some(format) = backend.weight_format() {
            if format != self.packed.format() {
                self.packed = Model::pack(&self.plan, &self.tensors, self.info.task, format)?;
                self.scratch = Mutex::new(self.packed.scratch());
            }
        }
        self.backend = backend;
        Ok(self)
    }

    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The packed batch-1 network (its weight format follows the backend).
    pub fn packed_net(&self) -> &PackedNet {
        &self.packed
    }

    /// Probabilities of one frame into `probs` (as many values as labels) through the packed
    /// path, whatever the backend: allocates nothing unless another thread is inside the
    /// same model at the same moment.
    pub fn predict_into(&self, frame: &[f32], probs: &mut [f32]) -> Result<()> {
        match self.scratch.try_lock() {
            Ok(mut s) => self.packed.forward(frame, &mut s, probs),
            Err(_) => self
                .packed
                .forward(frame, &mut self.packed.scratch(), probs),
        }
    }

    /// A freshly initialised (untrained) model: seeded truncated-normal weights, as training
    /// starts. `labels` gives the outputs.
    pub fn new_random(
        layout: &Layout,
        config: NetConfig,
        task: Task,
        labels: Vec<String>,
        seed: u64,
        device: &Device,
    ) -> Result<Model> {
        let config = NetConfig {
            outputs: labels.len(),
            ..config
        };
        let plan = Plan::generate(&config, layout)?;
        let vm = crate::net::init_varmap(&plan, seed, device, |_| true)?;
        let tensors = vm
            .data()
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().detach()))
            .collect();
        let info = ModelInfo {
            arch: config.arch,
            task,
            labels,
            layout_name: layout.name().to_string(),
            layout_hash: layout.hash().to_string(),
            normalisation: normalisation_json(layout),
            calibration: CalibrationConfig::default(),
            input: InputConfig::default(),
            config,
            dataset: String::new(),
            seed,
            epochs: 0,
            metrics: serde_json::Value::Null,
            transfer_from: None,
            confidence_temperature: None,
            taxel_response: None,
        };
        Model::from_tensors(info, plan, tensors, device)
    }

    /// Loads a model file for the running `layout` on the CPU, refusing a file made for
    /// another layout.
    pub fn load(path: &Path, layout: &Layout) -> Result<Model> {
        Model::load_expecting(path, layout, Expect::default(), &Device::Cpu)
    }

    /// Loads a model file and checks the layout hash and, where given, architecture and task.
    pub fn load_expecting(
        path: &Path,
        layout: &Layout,
        expect: Expect,
        device: &Device,
    ) -> Result<Model> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Model::from_bytes(&bytes, path, layout, expect, device)
    }

    /// Parses model bytes; `path` names the file in errors.
    pub fn from_bytes(
        bytes: &[u8],
        path: &Path,
        layout: &Layout,
        expect: Expect,
        device: &Device,
    ) -> Result<Model> {
        let bad = |reason: String| ModelError::Format {
            path: path.to_path_buf(),
            reason,
        };
        let (st, meta) = tactile_core::safetensors_io::parse(bytes).map_err(bad)?;
        let info = ModelInfo::from_metadata(&meta, path)?;
        let mismatch = |what: &'static str, expected: String, found: String| {
            Err(ModelError::Mismatch {
                path: path.to_path_buf(),
                what,
                expected,
                found,
            })
        };
        if info.layout_hash != layout.hash() {
            return mismatch(
                "layout hash",
                format!("{} ({})", layout.hash(), layout.name()),
                format!("{} ({})", info.layout_hash, info.layout_name),
            );
        }
        if let Some(a) = expect.arch {
            if a != info.arch {
                return mismatch("architecture", a.to_string(), info.arch.to_string());
            }
        }
        if let Some(t) = expect.task {
            if t != info.task {
                return mismatch("task", t.to_string(), info.task.to_string());
            }
        }
        if info.task == Task::Properties && info.labels.len() != tactile_core::PROPERTY_LABELS.len()
        {
            return Err(bad(format!(
                "a properties model has {} labels, expected 9",
                info.labels.len()
            )));
        }
        let plan = Plan::generate(&info.config, layout)?;
        let params = plan.params();
        let mut tensors = HashMap::new();
        let mut digest = WeightsDigest::default();
        for p in &params {
            let t = st.tensor(&p.name).map_err(|_| {
                bad(format!(
                    "no tensor {:?} (architecture {})",
                    p.name, info.arch
                ))
            })?;
            if t.dtype() != safetensors::Dtype::F32 || t.shape() != p.shape.as_slice() {
                return Err(bad(format!(
                    "tensor {:?} is {:?} {:?}, architecture {} needs F32 {:?}",
                    p.name,
                    t.dtype(),
                    t.shape(),
                    info.arch,
                    p.shape
                )));
            }
            digest.add(&p.name, t.data());
            let values: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            tensors.insert(
                p.name.clone(),
                Tensor::from_vec(values, p.shape.as_slice(), device)?,
            );
        }
        if let Some(extra) = st.names().into_iter().find(|n| !tensors.contains_key(*n)) {
            return Err(bad(format!(
                "unexpected tensor {extra:?} for architecture {}",
                info.arch
            )));
        }
        // Files written before the digest carry none, and load as they did.
        if let Some(expected) = meta.get(WEIGHTS_SHA256) {
            let found = digest.finish();
            if *expected != found {
                return Err(ModelError::WeightsChecksum {
                    path: path.to_path_buf(),
                    expected: expected.clone(),
                    found,
                });
            }
        }
        Model::from_tensors(info, plan, tensors, device)
    }

    /// The bytes of the model file (deterministic).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut values = Vec::new();
        for p in self.plan.params() {
            let v = self.tensors[&p.name].flatten_all()?.to_vec1::<f32>()?;
            values.push((p, v));
        }
        let outs: Vec<TensorOut> = values
            .iter()
            .map(|(p, v)| TensorOut::f32(p.name.clone(), p.shape.clone(), v))
            .collect();
        // Over the bytes the file stores, in the plan's order, as `from_bytes` checks it.
        let mut digest = WeightsDigest::default();
        for out in &outs {
            digest.add(&out.name, &out.data);
        }
        let mut metadata = self.info.metadata();
        metadata.insert(WEIGHTS_SHA256.into(), digest.finish());
        Ok(safetensors_io::serialize(&outs, &metadata))
    }

    /// Writes the model file as every output is written ([`tactile_core::output`]):
    /// complete or not at all.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes()?;
        tactile_core::output::Output::check(path, &[])?.write(&bytes)?;
        Ok(())
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }
    pub fn net(&self) -> &MsCnn {
        &self.net
    }
    pub fn device(&self) -> &Device {
        &self.device
    }
    /// The parameter tensors by name.
    pub fn tensors(&self) -> &HashMap<String, Tensor> {
        &self.tensors
    }
    pub fn task(&self) -> Task {
        self.info.task
    }
    pub fn labels(&self) -> &[String] {
        &self.info.labels
    }
    /// Values per frame the model takes.
    pub fn frame_len(&self) -> usize {
        self.plan.frame_len
    }

    /// [`Model::predict_into`] of `self` into `probs` and of `other` into `other_probs`,
    /// with one convolution pass when `other` shares this model's feature extractor (a
    /// properties model made by transfer from this recognition model). A model on the candle
    /// backend runs its candle graph instead.
    pub fn predict_pair_into(
        &self,
        other: &Model,
        frame: &[f32],
        probs: &mut [f32],
        other_probs: &mut [f32],
    ) -> Result<()> {
        if self.backend == Backend::Candle || other.backend == Backend::Candle {
            for (m, out) in [(self, probs), (other, other_probs)] {
                let p = m.predict(frame)?;
                if p.len() != out.len() {
                    return Err(ModelError::Architecture {
                        arch: m.info.arch,
                        reason: format!("{} outputs, given room for {}", p.len(), out.len()),
                    });
                }
                out.copy_from_slice(&p);
            }
            return Ok(());
        }
        let mut own = self.scratch.try_lock().ok();
        let mut theirs = other.scratch.try_lock().ok();
        let mut own_spare = None;
        let mut their_spare = None;
        let a = match own.as_deref_mut() {
            Some(s) => s,
            None => own_spare.insert(self.packed.scratch()),
        };
        let b = match theirs.as_deref_mut() {
            Some(s) => s,
            None => their_spare.insert(other.packed.scratch()),
        };
        self.packed
            .forward_shared(&other.packed, frame, a, probs, b, other_probs)
    }

    /// Probabilities for one frame (`frame_len` values): softmax over the objects, or the
    /// nine property scores in label order (nine sigmoids, or a softmax per property with
    /// the softmax head).
    pub fn predict(&self, frame: &[f32]) -> Result<Vec<f32>> {
        if self.backend != Backend::Candle {
            let mut probs = vec![0.0; self.packed.outputs()];
            self.predict_into(frame, &mut probs)?;
            return Ok(probs);
        }
        Ok(self
            .predict_batch(frame)?
            .into_iter()
            .next()
            .unwrap_or_default())
    }

    /// Probabilities for `frames.len() / frame_len` frames laid end to end.
    pub fn predict_batch(&self, frames: &[f32]) -> Result<Vec<Vec<f32>>> {
        let n = self.plan.frame_len;
        if frames.is_empty() || !frames.len().is_multiple_of(n) {
            return Err(ModelError::FrameLen {
                expected: n,
                got: frames.len(),
            });
        }
        if self.backend != Backend::Candle {
            return frames.chunks_exact(n).map(|f| self.predict(f)).collect();
        }
        self.predict_batch_candle(frames)
    }

    /// [`Model::predict_batch`] through the candle graph, whatever the backend.
    pub fn predict_batch_candle(&self, frames: &[f32]) -> Result<Vec<Vec<f32>>> {
        let n = self.plan.frame_len;
        if frames.is_empty() || !frames.len().is_multiple_of(n) {
            return Err(ModelError::FrameLen {
                expected: n,
                got: frames.len(),
            });
        }
        let batch = frames.len() / n;
        let _span = tracing::trace_span!("forward", arch = self.info.arch.name(), batch).entered();
        let x = Tensor::from_slice(frames, (batch, n), &self.device)?;
        let p = self
            .net
            .probabilities(&x, Output::of(self.info.task, &self.info.config))?;
        Ok(p.to_vec2::<f32>()?)
    }

    /// Labels with their probabilities, highest first (what `/tactile/object` publishes).
    /// Properties keep the label order (the design's fixed order) instead.
    pub fn ranked<'a>(&'a self, probs: &[f32]) -> Vec<(&'a str, f32)> {
        let mut v: Vec<(&str, f32)> = self
            .info
            .labels
            .iter()
            .map(String::as_str)
            .zip(probs.iter().copied())
            .collect();
        if self.info.task == Task::Object {
            v.sort_by(|a, b| b.1.total_cmp(&a.1));
        }
        v
    }

    /// Logits for a `(batch, frame_len)` tensor.
    pub fn logits(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.net.forward(x)?)
    }
}

/// The JSON-lines training log that belongs to a model file: `X.safetensors` ->
/// `X.train.jsonl`.
pub fn log_path_for(model: &Path) -> PathBuf {
    model.with_extension("train.jsonl")
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_model_can_be_shared_between_threads() {
        fn check<T: Send + Sync>() {}
        check::<super::Model>();
    }
}
