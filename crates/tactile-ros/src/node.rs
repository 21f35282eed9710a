//! `tactile run`: the inference daemon.
//!
//! ```text
//! DDS reader (tactile) ─┐  receive task: Driver (decode, pair)   bounded queue     inference thread
//! DDS reader (joints) ──┴─> HandFrame stamped with receive time ─> (drop oldest) ─> MS-CNN ─> publish
//!                           1 Hz /diagnostics from the same task
//! ```
//!
//! The receive task never waits for inference: a slow frame delays only the inference
//! thread, and when the queue is full the oldest frame is dropped and counted
//! (`dropped.queue_full`).

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use futures::StreamExt;
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, Publisher, Subscription};
use sha2::{Digest, Sha256};
use tactile_dataset::{Task, PROPERTY_LABELS};
use tactile_driver::wire::{
    Decoded, JointStateSeed, JointStateView, SensStreamSeed, SensStreamView,
};
use tactile_driver::{Driver, DriverConfig, DriverStats, HandFrame};
use tactile_layout::Layout;
use tactile_model::Model;
use tactile_msgs::diagnostic_msgs::msg::{DiagnosticArray, DiagnosticStatus, KeyValue};
use tactile_msgs::std_msgs::msg::Header;
use tactile_msgs::tactile_msgs::msg::{HandFrame as HandFrameMsg, TactileInference};
use tactile_msgs::vision_msgs::msg::{Classification, ObjectHypothesis};

use crate::config::{find_model, models_dir, NodeConfig};
use crate::dds::{self, Shutdown};
use crate::properties::{property_answer, PROPERTY_GROUPS, PROPERTY_LEVELS};
use crate::stats::{Latencies, Summary};
use crate::{Result, RosError};

/// Output topics, relative to the node's namespace (contract names with namespace `/`).
pub const OBJECT_TOPIC: &str = "tactile/object";
pub const PROPERTIES_TOPIC: &str = "tactile/properties";
pub const INFERENCE_TOPIC: &str = "tactile/inference";
pub const HAND_FRAME_TOPIC: &str = "tactile/hand_frame";
pub const DIAGNOSTICS_TOPIC: &str = "/diagnostics";

/// A model file in use.
pub struct LoadedModel {
    pub model: Model,
    /// `<file stem>@<first 12 hex digits of the file's SHA-256>`.
    pub id: String,
    pub path: PathBuf,
}

impl LoadedModel {
    pub fn load(path: &Path, layout: &Layout, task: Task) -> Result<LoadedModel> {
        let bytes = std::fs::read(path).map_err(|e| RosError::io(path, e))?;
        let model = Model::load(path, layout)?;
        if model.task() != task {
            return Err(RosError::Config(format!(
                "{}: a {} model, expected a {} model",
                path.display(),
                model.task().as_str(),
                task.as_str()
            )));
        }
        let digest = Sha256::digest(&bytes);
        let hex: String = digest.iter().take(6).map(|b| format!("{b:02x}")).collect();
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("model")
            .to_string();
        Ok(LoadedModel {
            model,
            id: format!("{stem}@{hex}"),
            path: path.to_path_buf(),
        })
    }
}

/// The models of a node: at least one of the two.
pub struct Models {
    pub object: Option<LoadedModel>,
    pub properties: Option<LoadedModel>,
    /// For each contract property label, the model output holding it.
    property_index: Vec<usize>,
    /// How the models' training frames were calibrated (the same for both; checked at load).
    calibration: tactile_driver::CalibrationConfig,
}

impl Models {
    /// Loads the configured models, or the bundled ones (`models/*object*.safetensors`,
    /// `models/*properties*.safetensors`) when none is configured.
    pub fn load(config: &NodeConfig, layout: &Layout) -> Result<Models> {
        let (obj_path, prop_path) =
            if config.object_model.is_none() && config.properties_model.is_none() {
                let dir = models_dir();
                (find_model(&dir, "object"), find_model(&dir, "properties"))
            } else {
                (config.object_model.clone(), config.properties_model.clone())
            };
        if obj_path.is_none() && prop_path.is_none() {
            return Err(RosError::Config(format!(
                "no model: none configured (object_model, properties_model) and none in {}",
                models_dir().display()
            )));
        }
        let backend = match config.weights {
            crate::config::Weights::F32 => tactile_model::Backend::Fast,
            crate::config::Weights::Bf16 => tactile_model::Backend::FastBf16,
        };
        let load = |p: PathBuf, task| -> Result<LoadedModel> {
            let mut m = LoadedModel::load(&p, layout, task)?;
            m.model = m.model.with_backend(backend)?;
            Ok(m)
        };
        let object = obj_path.map(|p| load(p, Task::Object)).transpose()?;
        let properties = prop_path.map(|p| load(p, Task::Properties)).transpose()?;
        let mut property_index = Vec::new();
        if let Some(p) = &properties {
            for want in PROPERTY_LABELS {
                let i = p
                    .model
                    .labels()
                    .iter()
                    .position(|l| l == want)
                    .ok_or_else(|| {
                        RosError::Config(format!(
                            "{}: the properties model has no output {want:?}",
                            p.path.display()
                        ))
                    })?;
                property_index.push(i);
            }
        }
        let calibration = match (&object, &properties) {
            (Some(o), Some(p)) => {
                p.model
                    .info
                    .check_calibration(
                        &o.model.info.calibration,
                        &format!("the object model {}", o.path.display()),
                    )
                    .map_err(|e| RosError::Config(format!("{}: {e}", p.path.display())))?;
                o.model.info.calibration
            }
            (Some(m), None) | (None, Some(m)) => m.model.info.calibration,
            (None, None) => tactile_driver::CalibrationConfig::default(),
        };
        Ok(Models {
            object,
            properties,
            property_index,
            calibration,
        })
    }

    /// How the frames given to these models must be calibrated: as their training frames.
    pub fn calibration(&self) -> tactile_driver::CalibrationConfig {
        self.calibration
    }
    /// Object probabilities (in the object model's label order) and the nine property
    /// probabilities (in the contract's order) of one frame: the daemon's forward pass, also
    /// used by `tactile infer`.
    #[allow(clippy::type_complexity)]
    pub fn predict(
        &self,
        frame: &[f32],
    ) -> std::result::Result<(Option<Vec<f32>>, Option<Vec<f32>>), String> {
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
    pub fn predict_into(
        &self,
        frame: &[f32],
        out: &mut Predictions,
    ) -> std::result::Result<(), String> {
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
                    .predict_pair_into(&p.model, frame, &mut out.object, &mut out.raw)
                    .map_err(|e| e.to_string())?;
            }
            (Some(o), None) => {
                let _s = tracing::debug_span!("forward", task = "object").entered();
                o.model
                    .predict_into(frame, &mut out.object)
                    .map_err(|e| e.to_string())?;
            }
            (None, Some(p)) => {
                let _s = tracing::debug_span!("forward", task = "properties").entered();
                p.model
                    .predict_into(frame, &mut out.raw)
                    .map_err(|e| e.to_string())?;
            }
            (None, None) => {}
        }
        out.properties.clear();
        if self.properties.is_some() {
            for &i in &self.property_index {
                let Some(&v) = out.raw.get(i) else {
                    return Err(format!("properties model gave {} outputs", out.raw.len()));
                };
                out.properties.push(v);
            }
        }
        Ok(())
    }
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
}

/// What the node reports to its caller while and after it runs.
#[derive(Debug, Default)]
pub struct NodeStatus {
    /// Frames whose outputs were published.
    pub published: AtomicU64,
    /// Subscribers matched to `tactile/inference` (updated every 100 ms).
    pub inference_subscribers: AtomicUsize,
    /// Subscribers matched to `tactile/object`.
    pub object_subscribers: AtomicUsize,
}

/// The node's totals when it stops.
#[derive(Debug, Clone, serde::Serialize)]
pub struct NodeReport {
    pub tactile_messages: u64,
    pub joint_messages: u64,
    pub frames: u64,
    pub published: u64,
    pub dropped: BTreeMap<String, u64>,
    pub rejected: BTreeMap<String, u64>,
    pub latency: Summary,
}

// ---------------------------------------------------------------------------------------
// The bounded queue

struct Job {
    frame: HandFrame,
    received: Instant,
}

#[derive(Default)]
struct QueueInner {
    items: VecDeque<Job>,
    /// Frames the inference thread is done with, reused by the next pushes.
    free: Vec<HandFrame>,
    closed: bool,
    dropped: u64,
}

/// Frames waiting for inference: bounded, and full means the oldest is dropped. The frames
/// go round (receive task -> queue -> inference thread -> back), so once `depth + 2` of them
/// exist a push allocates nothing.
struct FrameQueue {
    inner: Mutex<QueueInner>,
    ready: Condvar,
    depth: usize,
}

impl FrameQueue {
    fn new(depth: usize) -> FrameQueue {
        let depth = depth.max(1);
        FrameQueue {
            inner: Mutex::new(QueueInner {
                items: VecDeque::with_capacity(depth + 1),
                free: Vec::with_capacity(depth + 2),
                ..QueueInner::default()
            }),
            ready: Condvar::new(),
            depth,
        }
    }
    fn lock(&self) -> MutexGuard<'_, QueueInner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
    /// Queues a copy of `frame` (into a reused frame: the copy is made outside the lock).
    fn push(&self, frame: &HandFrame, received: Instant) {
        let mut copy = self.lock().free.pop().unwrap_or_else(|| HandFrame {
            stamp_ns: 0,
            data: Vec::with_capacity(frame.data.len()),
            missing_patches: Vec::new(),
            touching: false,
        });
        copy.stamp_ns = frame.stamp_ns;
        copy.data.clone_from(&frame.data);
        copy.missing_patches.clone_from(&frame.missing_patches);
        copy.touching = frame.touching;
        let mut q = self.lock();
        while q.items.len() >= self.depth {
            if let Some(old) = q.items.pop_front() {
                q.free.push(old.frame);
            }
            q.dropped += 1;
        }
        q.items.push_back(Job {
            frame: copy,
            received,
        });
        drop(q);
        self.ready.notify_one();
    }
    /// The next frame; `None` once closed and empty.
    fn pop(&self) -> Option<Job> {
        let mut q = self.lock();
        loop {
            if let Some(j) = q.items.pop_front() {
                return Some(j);
            }
            if q.closed {
                return None;
            }
            q = self.ready.wait(q).unwrap_or_else(|e| e.into_inner());
        }
    }
    /// Gives a popped frame back for reuse.
    fn recycle(&self, frame: HandFrame) {
        let mut q = self.lock();
        if q.free.len() < self.depth + 2 {
            q.free.push(frame);
        }
    }
    fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }
    fn dropped(&self) -> u64 {
        self.lock().dropped
    }
}

// ---------------------------------------------------------------------------------------
// Inference thread

struct Outputs {
    object: Option<Publisher<Shared<Classification>>>,
    properties: Option<Publisher<Shared<Classification>>>,
    inference: Publisher<Shared<TactileInference>>,
    hand_frame: Option<Publisher<Shared<HandFrameMsg, HAND_FRAME_ROOM>>>,
    hand_map: Option<crate::hand_map::HandMap>,
}

/// A message published by reference: the publisher serialises it through the `Arc` and
/// drops its clone, so the next frame updates the same message in place
/// ([`Arc::make_mut`] copies only if a clone were still alive) instead of building one.
///
/// RustDDS sizes the buffer it serialises into as twice the size of the value it is given
/// (`CDRSerializerAdapter::to_bytes`) and grows it from there: for an `Arc` alone that is
/// 16 bytes, doubled five or six times for a 1 KB message. `room` makes the value as large as
/// half the buffer the message needs (`ROOM`: half the largest encoding expected), so the
/// buffer is allocated once and not grown. It is never read.
struct Shared<M, const ROOM: usize = 1024> {
    msg: Arc<M>,
    room: [u8; ROOM],
}

impl<M, const ROOM: usize> Shared<M, ROOM> {
    fn new(msg: &Arc<M>) -> Self {
        Shared {
            msg: msg.clone(),
            room: [0; ROOM],
        }
    }
}

/// Write errors carry the message back; their one-line report leaves its contents out.
impl<M, const ROOM: usize> std::fmt::Debug for Shared<M, ROOM> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("message")
    }
}

impl<M: serde::Serialize, const ROOM: usize> serde::Serialize for Shared<M, ROOM> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let _ = &self.room;
        (*self.msg).serialize(s)
    }
}

/// A hand frame's encoding: 880 f32 and the header, about 3.6 KB.
const HAND_FRAME_ROOM: usize = 2048;

/// The messages of one frame, kept from one frame to the next and updated in place: labels,
/// model ids and frame ids are written once (and again after a model swap), a frame changes
/// only stamps, probabilities and the order of the object hypotheses.
struct OutMessages {
    object: Arc<Classification>,
    /// For each position of `object.results`, the label it holds.
    object_order: Vec<usize>,
    properties: Arc<Classification>,
    inference: Arc<TactileInference>,
    hand_frame: Arc<HandFrameMsg>,
}

impl OutMessages {
    fn new(models: &Models, frame_id: &str, layout_name: &str, layout_hash: &str) -> OutMessages {
        let header = Header {
            stamp: Default::default(),
            frame_id: frame_id.to_string(),
        };
        let labels = models
            .object
            .as_ref()
            .map(|m| m.model.labels().to_vec())
            .unwrap_or_default();
        let object = object_classification(header.clone(), &labels, &vec![0.0; labels.len()]);
        let properties = properties_classification(header.clone(), &[0.0; PROPERTY_LABELS.len()]);
        let inference = TactileInference {
            header: header.clone(),
            layout: layout_name.to_string(),
            object_model_id: models
                .object
                .as_ref()
                .map(|m| m.id.clone())
                .unwrap_or_default(),
            properties_model_id: models
                .properties
                .as_ref()
                .map(|m| m.id.clone())
                .unwrap_or_default(),
            object_labels: labels.clone(),
            object_probabilities: vec![0.0; labels.len()],
            object_class: -1,
            object_confidence: 0.0,
            property_labels: if models.properties.is_some() {
                PROPERTY_LABELS.iter().map(|s| s.to_string()).collect()
            } else {
                Vec::new()
            },
            property_probabilities: if models.properties.is_some() {
                vec![0.0; PROPERTY_LABELS.len()]
            } else {
                Vec::new()
            },
            property_names: if models.properties.is_some() {
                PROPERTY_GROUPS.iter().map(|s| s.to_string()).collect()
            } else {
                Vec::new()
            },
            // Room for the longest level name, so that a frame rewrites them in place.
            property_levels: if models.properties.is_some() {
                let room = PROPERTY_LEVELS.iter().map(|l| l.len()).max().unwrap_or(0);
                (0..PROPERTY_GROUPS.len())
                    .map(|_| {
                        let mut s = String::with_capacity(room);
                        s.push_str(PROPERTY_LEVELS[0]);
                        s
                    })
                    .collect()
            } else {
                Vec::new()
            },
            property_confidences: if models.properties.is_some() {
                vec![0.0; PROPERTY_GROUPS.len()]
            } else {
                Vec::new()
            },
            receive_to_publish_ns: 0,
        };
        OutMessages {
            object: Arc::new(object),
            object_order: (0..labels.len()).collect(),
            properties: Arc::new(properties),
            inference: Arc::new(inference),
            hand_frame: Arc::new(HandFrameMsg {
                header,
                layout: layout_name.to_string(),
                layout_hash: layout_hash.to_string(),
                data: Vec::new(),
            }),
        }
    }

    /// One frame's outputs written into the messages, in place: the stamps, the
    /// probabilities of the models `p` holds (an empty buffer: that model is not loaded), the
    /// best class, the object hypotheses' order, and the frame itself when `hand_frame` is
    /// given. Allocates nothing once the messages have their sizes.
    fn update(&mut self, stamp_ns: u64, p: &Predictions, hand_frame: Option<&[f32]>) {
        let stamp = dds::ros_time(stamp_ns);
        let inference = Arc::make_mut(&mut self.inference);
        inference.header.stamp = stamp.clone();
        if !p.object.is_empty() {
            let (best, conf) = argmax(&p.object);
            copy_into(&mut inference.object_probabilities, &p.object);
            inference.object_class = best as i32;
            inference.object_confidence = conf;
            let c = Arc::make_mut(&mut self.object);
            c.header.stamp = stamp.clone();
            update_object_classification(c, &mut self.object_order, &p.object);
        }
        if let Some(answer) = property_answer(&p.properties) {
            copy_into(&mut inference.property_probabilities, &p.properties);
            copy_into(&mut inference.property_confidences, &answer.confidences);
            for (s, g) in inference.property_levels.iter_mut().zip(0..) {
                s.clear();
                s.push_str(answer.level_name(g));
            }
            let c = Arc::make_mut(&mut self.properties);
            c.header.stamp = stamp.clone();
            for (h, &v) in c.results.iter_mut().zip(&answer.scores) {
                h.score = v as f64;
            }
        }
        if let Some(frame) = hand_frame {
            let h = Arc::make_mut(&mut self.hand_frame);
            h.header.stamp = stamp;
            copy_into(&mut h.data, frame);
        }
    }
}

/// `/tactile/object` for new probabilities, in place: what [`object_classification`] builds
/// (every class, highest score first, ties in label order), without building it. `order`
/// says which label each position holds and is kept in step; the results are already nearly
/// in order from the last frame, so the insertion sort is short.
fn update_object_classification(c: &mut Classification, order: &mut [usize], p: &[f32]) {
    for (h, &i) in c.results.iter_mut().zip(order.iter()) {
        h.score = p.get(i).copied().unwrap_or(0.0) as f64;
    }
    let n = c.results.len().min(order.len());
    for k in 1..n {
        let mut j = k;
        // Before: a higher score, or the same and an earlier label.
        while j > 0
            && match c.results[j].score.total_cmp(&c.results[j - 1].score) {
                std::cmp::Ordering::Greater => true,
                std::cmp::Ordering::Equal => order[j] < order[j - 1],
                std::cmp::Ordering::Less => false,
            }
        {
            c.results.swap(j, j - 1);
            order.swap(j, j - 1);
            j -= 1;
        }
    }
}

/// Copies `src` into `dst`, allocating only if `dst` is too small.
fn copy_into<T: Copy>(dst: &mut Vec<T>, src: &[T]) {
    dst.clear();
    dst.extend_from_slice(src);
}

#[derive(Default)]
struct InferShared {
    latencies: Latencies,
    inference_errors: u64,
    publish_errors: u64,
    /// How the inference thread is scheduled ([`crate::sched::Scheduling`] as text).
    scheduling: String,
}

struct Inference {
    models: Models,
    /// Models loaded by a hot reload, swapped in between two frames.
    reload: Arc<crate::reload::ModelReload>,
    outputs: Outputs,
    messages: OutMessages,
    predictions: Predictions,
    layout_name: String,
    layout_hash: String,
    frame_id: String,
    shared: Arc<Mutex<InferShared>>,
    status: Arc<NodeStatus>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Inference {
    fn run(mut self, queue: Arc<FrameQueue>) {
        while let Some(job) = queue.pop() {
            if let Some(models) = self.reload.take() {
                self.models = models;
                self.messages = OutMessages::new(
                    &self.models,
                    &self.frame_id,
                    &self.layout_name,
                    &self.layout_hash,
                );
            }
            let _span = tracing::debug_span!("frame", stamp_ns = job.frame.stamp_ns).entered();
            match self.infer(&job) {
                Ok(latency_ns) => {
                    lock(&self.shared).latencies.push(latency_ns);
                    self.status.published.fetch_add(1, Ordering::SeqCst);
                }
                Err(InferFail::Model(e)) => {
                    tracing::warn!("inference failed: {e}");
                    lock(&self.shared).inference_errors += 1;
                }
                Err(InferFail::Publish(e)) => {
                    tracing::warn!("publish failed: {e}");
                    lock(&self.shared).publish_errors += 1;
                }
            }
            queue.recycle(job.frame);
        }
    }

    fn infer(&mut self, job: &Job) -> std::result::Result<u64, InferFail> {
        self.models
            .predict_into(&job.frame.data, &mut self.predictions)
            .map_err(InferFail::Model)?;
        let _s = tracing::debug_span!("publish").entered();
        let m = &mut self.messages;
        let hand_frame = self
            .outputs
            .hand_frame
            .as_ref()
            .map(|_| &job.frame.data[..]);
        m.update(job.frame.stamp_ns, &self.predictions, hand_frame);
        if let Some(publisher) = &self.outputs.object {
            publisher
                .publish(Shared::new(&m.object))
                .map_err(|e| InferFail::Publish(format!("{OBJECT_TOPIC}: {e:?}")))?;
        }
        if let Some(publisher) = &self.outputs.properties {
            publisher
                .publish(Shared::new(&m.properties))
                .map_err(|e| InferFail::Publish(format!("{PROPERTIES_TOPIC}: {e:?}")))?;
        }
        let latency_ns = job.received.elapsed().as_nanos() as u64;
        Arc::make_mut(&mut m.inference).receive_to_publish_ns = latency_ns;
        self.outputs
            .inference
            .publish(Shared::new(&m.inference))
            .map_err(|e| InferFail::Publish(format!("{INFERENCE_TOPIC}: {e:?}")))?;
        if let Some(hand_map) = &self.outputs.hand_map {
            hand_map.offer(job.frame.stamp_ns, &m.inference.header, &job.frame.data);
        }
        if let Some(publisher) = &self.outputs.hand_frame {
            publisher
                .publish(Shared::new(&m.hand_frame))
                .map_err(|e| InferFail::Publish(format!("{HAND_FRAME_TOPIC}: {e:?}")))?;
        }
        Ok(latency_ns)
    }
}

enum InferFail {
    Model(String),
    Publish(String),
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

/// `/tactile/object`: every class, sorted by score (highest first; ties keep label order).
pub fn object_classification(header: Header, labels: &[String], p: &[f32]) -> Classification {
    let mut results: Vec<ObjectHypothesis> = labels
        .iter()
        .zip(p)
        .map(|(l, &s)| ObjectHypothesis {
            class_id: l.clone(),
            score: s as f64,
        })
        .collect();
    results.sort_by(|a, b| b.score.total_cmp(&a.score));
    Classification { header, results }
}

/// `/tactile/properties` from the nine property outputs `p`: the nine results in the
/// contract order, each score the output normalised within its property (the three of a
/// property sum to 1, so a property's top result is its level; see [`crate::properties`]).
pub fn properties_classification(header: Header, p: &[f32]) -> Classification {
    let scores = property_answer(p).map(|a| a.scores);
    Classification {
        header,
        results: PROPERTY_LABELS
            .iter()
            .zip(scores.as_ref().map_or(p, |s| &s[..]))
            .map(|(l, &s)| ObjectHypothesis {
                class_id: l.to_string(),
                score: s as f64,
            })
            .collect(),
    }
}

// ---------------------------------------------------------------------------------------
// The node

fn out_qos() -> ros2_client::QosProfile {
    dds::qos_profile(dds::Reliability::Reliable, 10)
}

/// Services: reliable, volatile, keep last 10 (ROS `ServicesQoS`).
fn service_qos() -> ros2_client::QosProfile {
    dds::qos_profile(dds::Reliability::Reliable, 10)
}

/// A subscription of the node (listed in the graph) to `topic` of type `ros_type`.
fn typed_subscription<M: 'static>(
    node: &mut ros2_client::Node,
    topic: &str,
    ros_type: &str,
    qos: ros2_client::QosProfile,
) -> Result<Subscription<M>> {
    let name = Name::parse(topic).map_err(|e| RosError::Name {
        name: topic.to_string(),
        reason: format!("{e:?}"),
    })?;
    let mut parts = ros_type.split('/');
    let (Some(pkg), Some(_), Some(ty)) = (parts.next(), parts.next(), parts.next()) else {
        return Err(RosError::TypeName {
            type_name: ros_type.to_string(),
        });
    };
    let t = node
        .create_topic(&name, MessageTypeName::new(pkg, ty), &qos)
        .map_err(|e| RosError::dds(format!("topic {topic}"), e))?;
    node.create_subscription::<M>(&t, Some(qos))
        .map_err(|e| RosError::dds(format!("subscription of {topic}"), e))
}

fn typed_publisher<M: serde::Serialize>(
    node: &mut ros2_client::Node,
    topic: &str,
    ros_type: &str,
) -> Result<Publisher<M>> {
    let name = Name::parse(topic).map_err(|e| RosError::Name {
        name: topic.to_string(),
        reason: format!("{e:?}"),
    })?;
    let mut parts = ros_type.split('/');
    let (Some(pkg), Some(_), Some(ty)) = (parts.next(), parts.next(), parts.next()) else {
        return Err(RosError::TypeName {
            type_name: ros_type.to_string(),
        });
    };
    let t = node
        .create_topic(&name, MessageTypeName::new(pkg, ty), &out_qos())
        .map_err(|e| RosError::dds(format!("topic {topic}"), e))?;
    node.create_publisher::<M>(&t, Some(out_qos()))
        .map_err(|e| RosError::dds(format!("publisher of {topic}"), e))
}

/// Runs the daemon until `shutdown` is set, then leaves the graph and returns its totals.
pub async fn run(
    config: NodeConfig,
    shutdown: Shutdown,
    status: Arc<NodeStatus>,
) -> Result<NodeReport> {
    let layout = Arc::new(Layout::load(&config.layout)?);
    let preset = layout.preset(&config.preset)?.clone();
    let models = Models::load(&config, &layout)?;
    let reload = crate::reload::ModelReload::new(&config, layout.clone(), &models);
    let driver_config = DriverConfig {
        max_joint_age_ns: (config.max_joint_age_ms.max(0.0) * 1e6) as u64,
        missing_patch: config.missing_patch,
        unknown_joints: config.unknown_joints,
        calibration: tactile_driver::CalibrationConfig {
            // A run-time choice, not the model's: the frames stay calibrated as trained.
            drift_time_constant_s: crate::config::drift_tau(config.calibration_drift_tau_s)
                .map_err(RosError::Config)?,
            ..models.calibration()
        },
        ..DriverConfig::default()
    };
    let mut driver = Driver::new(layout.clone(), &preset, driver_config)?;
    // Run-time sets of `calibration_drift_tau_s`, from the parameter service to the driver.
    let (drift_tx, mut drift_rx) =
        tokio::sync::watch::channel(driver.config().calibration.drift_time_constant_s);
    let tactile_topic = config.topic(if config.tactile_topic.is_empty() {
        &preset.tactile_topic
    } else {
        &config.tactile_topic
    });
    let joint_topic = config.topic(if config.joint_topic.is_empty() {
        &preset.joint_topic
    } else {
        &config.joint_topic
    });

    let ctx = dds::context(&config.dds)?;
    // No ros2-client `Spinner`: it would subscribe `/clock` as builtin_interfaces/msg/Time (a
    // second type on the topic) and describe no parameter. The node serves its parameters
    // ([`crate::params`]), follows `/clock` ([`crate::clock`]) and logs on `/rosout`
    // ([`crate::rosout`]) itself, through ros2-client's public API.
    let options = NodeOptions::new()
        .enable_rosout(false)
        .start_parameter_services(false);
    let node_name =
        NodeName::new(&dds::absolute(&config.namespace), &config.node_name).map_err(|e| {
            RosError::Name {
                name: format!("{}/{}", config.namespace, config.node_name),
                reason: format!("{e:?}"),
            }
        })?;
    let mut node = ctx
        .new_node(node_name, options)
        .map_err(|e| RosError::dds("node", format!("{e:?}")))?;
    let clock = Arc::new(crate::clock::RosClock::new(config.use_sim_time));
    let mut background = Vec::new();
    // The `/clock` reader, while `use_sim_time` is true (as rclcpp: none otherwise).
    let mut clock_task = if config.use_sim_time {
        Some(tokio::spawn(crate::clock::follow(
            crate::clock::subscribe(&mut node)?,
            clock.clone(),
        )))
    } else {
        None
    };
    // Run-time sets of `use_sim_time`, from the parameter service to the receive task.
    let (sim_tx, mut sim_rx) = tokio::sync::watch::channel(config.use_sim_time);
    if let Some(records) = crate::rosout::take_receiver() {
        let publisher = node
            .create_publisher::<ros2_client::log::Log>(
                &ctx.get_rosout_topic(),
                Some(crate::rosout::qos()),
            )
            .map_err(|e| RosError::dds("publisher of /rosout", e))?;
        background.push(tokio::spawn(crate::rosout::publish(
            records,
            publisher,
            crate::rosout::logger_name(&config.namespace, &config.node_name),
            clock.clone(),
        )));
    }
    let parameter_table = crate::params::ParameterTable::new(
        config.parameter_table()?,
        {
            // Except the model files: a new one is loaded, checked and swapped in; and the
            // drift tracker's time constant, handed to the driver. The others are read only.
            let reload = reload.clone();
            Box::new(move |name: &str, value| {
                if let Some(checked) = reload.validate_parameter(name, value) {
                    return checked;
                }
                match (name, value) {
                    (
                        crate::config::DRIFT_TAU_PARAMETER,
                        ros2_client::parameters::ParameterValue::Double(t),
                    ) => crate::config::drift_tau(*t).map(|_| ()),
                    _ => Ok(()),
                }
            })
        },
        Box::new(move |name: &str, value| {
            match (name, value) {
                (
                    crate::config::DRIFT_TAU_PARAMETER,
                    ros2_client::parameters::ParameterValue::Double(t),
                ) => {
                    let tau = crate::config::drift_tau(*t)?;
                    // The receive task applies it between two messages.
                    drift_tx.send_if_modified(|now| std::mem::replace(now, tau) != tau);
                }
                ("use_sim_time", ros2_client::parameters::ParameterValue::Boolean(on)) => {
                    sim_tx.send_if_modified(|now| std::mem::replace(now, *on) != *on);
                }
                _ => {}
            }
            Ok(())
        }),
    );
    let parameter_services = crate::params::ParameterServices::create(&mut node, clock.clone())?;
    background.push(tokio::spawn(parameter_services.serve(parameter_table)));

    // `~/tare` (std_srvs/srv/Trigger), answered on the receive task, where the driver is.
    let tare_service = config.topic(&format!(
        "{}/{}",
        node.fully_qualified_name(),
        crate::tare::TARE_SERVICE
    ));
    let tare_server = {
        let name = Name::parse(&tare_service).map_err(|e| RosError::Name {
            name: tare_service.clone(),
            reason: format!("{e:?}"),
        })?;
        let (pkg, ty) = crate::tare::TRIGGER_TYPE;
        node.create_server::<crate::tare::TriggerRequest, crate::tare::TriggerResponse>(
            ros2_client::ServiceMapping::Enhanced,
            &name,
            &ros2_client::ServiceTypeName::new(pkg, ty),
            service_qos(),
            service_qos(),
        )
        .map_err(|e| RosError::dds(format!("service {tare_service}"), format!("{e:?}")))?
    };
    let mut tare = crate::tare::Tare::new(&driver, tare_service.clone());

    let object_topic = config.topic(OBJECT_TOPIC);
    let properties_topic = config.topic(PROPERTIES_TOPIC);
    let inference_topic = config.topic(INFERENCE_TOPIC);
    let diagnostics_topic = config.topic(DIAGNOSTICS_TOPIC);
    let outputs = Outputs {
        object: match models.object {
            Some(_) => Some(typed_publisher(
                &mut node,
                &object_topic,
                Classification::TYPE,
            )?),
            None => None,
        },
        properties: match models.properties {
            Some(_) => Some(typed_publisher(
                &mut node,
                &properties_topic,
                Classification::TYPE,
            )?),
            None => None,
        },
        inference: typed_publisher(&mut node, &inference_topic, TactileInference::TYPE)?,
        hand_frame: if config.publish_hand_frame {
            Some(typed_publisher(
                &mut node,
                &config.topic(HAND_FRAME_TOPIC),
                HandFrameMsg::TYPE,
            )?)
        } else {
            None
        },
        hand_map: if config.hand_map_rate_hz != 0.0 {
            let saliency_model = match (&models.object, config.hand_map_saliency) {
                (Some(m), true) => Some(m.path.as_path()),
                (None, true) => {
                    return Err(RosError::Config(
                        "hand_map_saliency needs an object model".into(),
                    ))
                }
                _ => None,
            };
            Some(crate::hand_map::HandMap::start(
                layout.clone(),
                config.hand_map_rate_hz,
                saliency_model,
                typed_publisher(
                    &mut node,
                    &config.topic(crate::hand_map::HAND_MAP_TOPIC),
                    tactile_msgs::sensor_msgs::msg::Image::TYPE,
                )?,
            )?)
        } else {
            None
        },
    };
    let diagnostics: Publisher<DiagnosticArray> =
        typed_publisher(&mut node, &diagnostics_topic, DiagnosticArray::TYPE)?;

    // The inputs: subscriptions of the node (so the graph lists them), each sample read by a
    // serde seed straight into the driver's reused view of its message.
    let in_qos = dds::qos_profile(config.qos.reliability, config.qos.depth);
    let tactile_subscription: Subscription<Decoded> = typed_subscription(
        &mut node,
        &tactile_topic,
        tactile_msgs::xela_server_ros2::msg::SensStream::TYPE,
        in_qos.clone(),
    )?;
    let joint_subscription: Subscription<Decoded> = typed_subscription(
        &mut node,
        &joint_topic,
        tactile_msgs::sensor_msgs::msg::JointState::TYPE,
        in_qos,
    )?;
    let tactile_view = Arc::new(Mutex::new(SensStreamView::new()));
    let joint_view = Arc::new(Mutex::new(JointStateView::new()));
    let limits = driver.config().limits;

    let model_ids = (
        models
            .object
            .as_ref()
            .map(|m| m.id.clone())
            .unwrap_or_default(),
        models
            .properties
            .as_ref()
            .map(|m| m.id.clone())
            .unwrap_or_default(),
    );
    let queue = Arc::new(FrameQueue::new(config.queue_depth));
    let shared = Arc::new(Mutex::new(InferShared::default()));
    let messages = OutMessages::new(&models, &config.frame_id, layout.name(), layout.hash());
    let inference = Inference {
        models,
        reload: reload.clone(),
        outputs,
        messages,
        predictions: Predictions::default(),
        layout_name: layout.name().to_string(),
        layout_hash: layout.hash().to_string(),
        frame_id: config.frame_id.clone(),
        shared: shared.clone(),
        status: status.clone(),
    };
    let q = queue.clone();
    if config.inference_priority > crate::sched::MAX_PRIORITY {
        return Err(RosError::Config(format!(
            "inference_priority {}: SCHED_FIFO priorities go from 1 to {} (0: the normal scheduler)",
            config.inference_priority,
            crate::sched::MAX_PRIORITY
        )));
    }
    let priority = config.inference_priority;
    let worker = std::thread::Builder::new()
        .name("tactile-inference".into())
        .spawn(move || {
            let scheduling = crate::sched::set_current_thread(priority);
            match &scheduling {
                crate::sched::Scheduling::Refused { .. } => {
                    tracing::warn!("inference thread: {scheduling}")
                }
                _ => tracing::info!("inference thread: {scheduling} scheduling"),
            }
            lock(&inference.shared).scheduling = scheduling.to_string();
            inference.run(q)
        })
        .map_err(|e| RosError::io("inference thread", e))?;
    tracing::info!(
        node = %node.fully_qualified_name(),
        tactile = %tactile_topic,
        joints = %joint_topic,
        domain = ctx.domain_id(),
        "tactile node running"
    );

    let mut diag = Diagnostics {
        stale: StaleTracker::new(&layout),
        name: format!(
            "{}: inference",
            node.fully_qualified_name().trim_start_matches('/')
        ),
        hardware_id: layout.name().to_string(),
        tactile_topic: tactile_topic.clone(),
        joint_topic: joint_topic.clone(),
        object_model: model_ids.0,
        properties_model: model_ids.1,
        patch_names: layout.patches().iter().map(|p| p.name.clone()).collect(),
        last: Instant::now(),
        last_stats: DriverStats::new(&layout),
        last_queue_dropped: 0,
        last_published: 0,
        last_input: Instant::now(),
        no_input_error: seconds_parameter(
            crate::config::DIAGNOSTICS_NO_INPUT_PARAMETER,
            config.diagnostics_no_input_error_s,
        )?,
        latency_budget_ms: config.diagnostics_latency_budget_ms,
        clock: clock.clone(),
    };
    let period = diagnostics_period(config.diagnostics_period_s)?;
    let mut diag_tick = tokio::time::interval(period);
    diag_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut match_tick = tokio::time::interval(Duration::from_millis(100));
    let mut ts = Box::pin(
        tactile_subscription.async_stream_seed(SensStreamSeed::new(tactile_view.clone(), limits)),
    );
    let mut js = Box::pin(
        joint_subscription.async_stream_seed(JointStateSeed::new(joint_view.clone(), limits)),
    );
    let mut frame = HandFrame::zeros(&layout);
    let mut read_errors = 0u64;
    let mut health = crate::health::HealthDiagnostics::new(
        layout.patches().iter().map(|p| p.name.clone()).collect(),
        joint_topic.clone(),
        driver.config().max_joint_age_ns,
    );
    let mut hangup = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup())
        .map_err(|e| RosError::io("SIGHUP handler", e))?;
    let mut tare_requests = tare_server.receive_request_stream();
    let (mut tare_open, mut drift_open, mut sim_open) = (true, true, true);
    loop {
        // In this order, not at random (tokio's default): the rare ticks first, then every
        // joint state that is waiting before the next tactile message, so that after a stall
        // (a burst of both) each frame pairs with the newest joint state that had arrived,
        // instead of with one from before the stall that may have gone stale meanwhile.
        tokio::select! {
            biased;
            _ = hangup.recv() => {
                // Load and check off the receive task; the inference thread swaps.
                let reload = reload.clone();
                tokio::task::spawn_blocking(move || reload.reload_files());
            }
            _ = diag_tick.tick() => {
                let published = status.published.load(Ordering::SeqCst);
                let mut msg = diag.make(driver.stats(), queue.dropped(), published, read_errors, &shared);
                health.annotate(&mut msg, &driver, dds::wall_ns());
                reload.annotate(&mut msg);
                tare.annotate(&mut msg, &driver);
                if let Err(e) = diagnostics.publish(msg) {
                    tracing::warn!("diagnostics publish failed: {e:?}");
                }
            }
            _ = match_tick.tick() => {
                status.inference_subscribers.store(node.subscription_count(&inference_topic), Ordering::SeqCst);
                status.object_subscribers.store(node.subscription_count(&object_topic), Ordering::SeqCst);
                if shutdown.is_set() {
                    break;
                }
            }
            r = tare_requests.next(), if tare_open => match r {
                Some(Ok((id, _request))) => {
                    let response = tare.request(&mut driver);
                    if let Err(e) = tare_server.send_response(id, response) {
                        tracing::warn!("{tare_service}: response not sent: {e:?}");
                    }
                }
                Some(Err(e)) => tracing::warn!("{tare_service}: bad request: {e:?}"),
                None => tare_open = false,
            },
            r = sim_rx.changed(), if sim_open => match r {
                Ok(()) => {
                    let on = *sim_rx.borrow_and_update();
                    match (on, clock_task.take()) {
                        (true, None) => match crate::clock::subscribe(&mut node) {
                            Ok(subscription) => {
                                clock_task = Some(tokio::spawn(crate::clock::follow(subscription, clock.clone())));
                            }
                            Err(e) => tracing::warn!("use_sim_time: /clock not subscribed: {e}"),
                        },
                        (false, Some(task)) => task.abort(),
                        (_, task) => clock_task = task,
                    }
                    clock.set_sim(on);
                    tracing::info!("use_sim_time {on}: outputs stamped with {}", clock.describe());
                }
                Err(_) => sim_open = false,
            },
            r = drift_rx.changed(), if drift_open => match r {
                Ok(()) => {
                    let tau = *drift_rx.borrow_and_update();
                    driver.set_drift_time_constant(tau);
                    tracing::info!(
                        "calibration drift tracker {}",
                        tau.map_or_else(|| "off".to_string(), |t| format!("on, time constant {t} s"))
                    );
                }
                Err(_) => drift_open = false,
            },
            r = js.next() => match r {
                Some(Ok((decoded, _))) => {
                    let stamp = dds::wall_ns();
                    let _ = driver.on_joint_state_view(stamp, decoded.0, &lock(&joint_view));
                }
                Some(Err(e)) => {
                    read_errors += 1;
                    tracing::debug!("joint read error: {e:?}");
                }
                None => break,
            },
            r = ts.next() => match r {
                Some(Ok((decoded, _))) => {
                    let received = Instant::now();
                    let stamp = dds::wall_ns();
                    let _s = tracing::debug_span!("frame", input = "tactile").entered();
                    let made = driver
                        .on_tactile_view_into(stamp, decoded.0, &lock(&tactile_view), &mut frame)
                        .is_ok();
                    tare.after_message(&driver);
                    if made {
                        if clock.is_sim() {
                            // Outputs in ROS time; the driver paired on the arrival times.
                            frame.stamp_ns = clock.now_ns();
                        }
                        diag.stale.observe(&frame.data);
                        queue.push(&frame, received);
                    }
                }
                Some(Err(e)) => {
                    read_errors += 1;
                    tracing::debug!("tactile read error: {e:?}");
                }
                None => break,
            },
        }
    }
    drop(ts);
    drop(js);
    drop(tare_requests);
    queue.close();
    let _ = tokio::task::spawn_blocking(move || worker.join()).await;
    let stats = driver.stats().clone();
    let mut dropped: BTreeMap<String, u64> = stats
        .dropped()
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
    let qd = queue.dropped();
    if qd > 0 {
        dropped.insert("queue_full".into(), qd);
    }
    let latency = lock(&shared).latencies.total();
    let report = NodeReport {
        tactile_messages: stats.tactile_messages,
        joint_messages: stats.joint_messages,
        frames: stats.frames,
        published: status.published.load(Ordering::SeqCst),
        dropped,
        rejected: stats
            .rejected()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
        latency,
    };
    // Leave the graph: readers, writers, then the node and the participant.
    drop(tactile_subscription);
    drop(joint_subscription);
    drop(tare_server);
    drop(diagnostics);
    background.extend(clock_task);
    for task in &background {
        task.abort();
    }
    for task in background {
        let _ = tokio::time::timeout(Duration::from_secs(2), task).await;
    }
    drop(node);
    drop(ctx);
    tracing::info!("tactile node stopped");
    Ok(report)
}

/// A positive, finite number of seconds from a parameter, else the reason.
fn seconds_parameter(name: &str, seconds: f64) -> Result<Duration> {
    Duration::try_from_secs_f64(seconds)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| {
            RosError::Config(format!(
                "parameter {name}: bad value {seconds}: a positive number of seconds"
            ))
        })
}

/// The `/diagnostics` period from `diagnostics_period_s`, clamped to 0.05 s ..= 1 h; NaN
/// (which `clamp` keeps, and `Duration::from_secs_f64` panics on) is refused.
fn diagnostics_period(seconds: f64) -> Result<Duration> {
    if seconds.is_nan() {
        return Err(RosError::Config(format!(
            "parameter diagnostics_period_s: bad value {seconds}"
        )));
    }
    Ok(Duration::from_secs_f64(seconds.clamp(0.05, 3600.0)))
}

/// Type names of the generated messages, for typed publishers.
trait RosType {
    const TYPE: &'static str;
}
impl<M: tactile_msgs::RosMessage> RosType for M {
    const TYPE: &'static str = M::TYPE_NAME;
}

/// Finds patches whose values did not change at all over a period (a dead or stuck sensor:
/// a live uSkin patch always shows some noise).
struct StaleTracker {
    /// Frame indices of each patch's taxel values.
    indices: Vec<Vec<usize>>,
    prev: Vec<f32>,
    changed: Vec<bool>,
    frames: u64,
}

impl StaleTracker {
    fn new(layout: &Layout) -> StaleTracker {
        let indices = (0..layout.patches().len())
            .map(|p| {
                let n = layout.patches()[p].taxels();
                (0..layout.channels().len())
                    .flat_map(|c| (0..n).map(move |t| (c, t)))
                    .map(|(c, t)| layout.taxel_index(p, t, c))
                    .collect()
            })
            .collect();
        StaleTracker {
            indices,
            prev: Vec::new(),
            changed: vec![false; layout.patches().len()],
            frames: 0,
        }
    }
    fn observe(&mut self, frame: &[f32]) {
        if self.prev.len() == frame.len() {
            for (p, idx) in self.indices.iter().enumerate() {
                if !self.changed[p] {
                    self.changed[p] = idx.iter().any(|&i| frame.get(i) != self.prev.get(i));
                }
            }
        }
        self.prev.clear();
        self.prev.extend_from_slice(frame);
        self.frames += 1;
    }
    /// Patches unchanged since the last call (needs two frames in the period), then resets.
    fn take_stale(&mut self) -> Vec<usize> {
        let stale = if self.frames >= 2 {
            (0..self.changed.len())
                .filter(|&p| !self.changed[p])
                .collect()
        } else {
            Vec::new()
        };
        self.changed.fill(false);
        self.frames = u64::from(!self.prev.is_empty());
        stale
    }
}

struct Diagnostics {
    stale: StaleTracker,
    name: String,
    hardware_id: String,
    tactile_topic: String,
    joint_topic: String,
    object_model: String,
    properties_model: String,
    patch_names: Vec<String>,
    last: Instant,
    last_stats: DriverStats,
    last_queue_dropped: u64,
    last_published: u64,
    /// When the last tactile message came (or the node started).
    last_input: Instant,
    /// ERROR past this long without tactile input.
    no_input_error: Duration,
    /// ERROR past this latency p99 (ms); 0: the measured frame period.
    latency_budget_ms: f64,
    clock: Arc<crate::clock::RosClock>,
}

impl Diagnostics {
    fn make(
        &mut self,
        stats: &DriverStats,
        queue_dropped: u64,
        published: u64,
        read_errors: u64,
        shared: &Mutex<InferShared>,
    ) -> DiagnosticArray {
        let now = Instant::now();
        let dt = now.duration_since(self.last).as_secs_f64().max(1e-9);
        let (lat, inference_errors, publish_errors, scheduling) = {
            let mut s = lock(shared);
            (
                s.latencies.take_period(),
                s.inference_errors,
                s.publish_errors,
                s.scheduling.clone(),
            )
        };
        let rate = |now: u64, before: u64| format!("{:.1}", now.saturating_sub(before) as f64 / dt);
        let mut values = Vec::new();
        let mut kv = |k: &str, v: String| {
            values.push(KeyValue {
                key: k.to_string(),
                value: v,
            })
        };
        kv("tactile_topic", self.tactile_topic.clone());
        kv("joint_topic", self.joint_topic.clone());
        kv(
            "tactile_rate_hz",
            rate(stats.tactile_messages, self.last_stats.tactile_messages),
        );
        kv(
            "joint_rate_hz",
            rate(stats.joint_messages, self.last_stats.joint_messages),
        );
        kv("frame_rate_hz", rate(stats.frames, self.last_stats.frames));
        kv("tactile_messages", stats.tactile_messages.to_string());
        kv("joint_messages", stats.joint_messages.to_string());
        kv("frames_made", stats.frames.to_string());
        kv("frames_published", published.to_string());
        let dropped = stats.dropped();
        let mut dropped_total = queue_dropped;
        for (k, v) in &dropped {
            kv(&format!("dropped.{k}"), v.to_string());
            dropped_total += v;
        }
        kv("dropped.queue_full", queue_dropped.to_string());
        kv("dropped_total", dropped_total.to_string());
        let rejected = stats.rejected();
        for (k, v) in &rejected {
            kv(&format!("decode_errors.{k}"), v.to_string());
        }
        kv("decode_errors_total", stats.rejected_total().to_string());
        kv("dds_read_errors", read_errors.to_string());
        kv("inference_errors", inference_errors.to_string());
        kv("publish_errors", publish_errors.to_string());
        kv("joints_out_of_range", stats.joints_out_of_range.to_string());
        let ms = |ns: u64| format!("{:.3}", ns as f64 / 1e6);
        kv("latency_samples", lat.count.to_string());
        kv("latency_p50_ms", ms(lat.p50_ns));
        kv("latency_p99_ms", ms(lat.p99_ns));
        kv("latency_max_ms", ms(lat.max_ns));
        kv("inference_scheduling", scheduling);
        kv("object_model", self.object_model.clone());
        kv("properties_model", self.properties_model.clone());
        let missing: Vec<&str> = stats
            .patch_missing
            .iter()
            .zip(&self.last_stats.patch_missing)
            .zip(&self.patch_names)
            .filter(|((a, b), _)| a > b)
            .map(|(_, n)| n.as_str())
            .collect();
        kv("patches_missing", missing.join(","));
        let stale: Vec<&str> = self
            .stale
            .take_stale()
            .into_iter()
            .filter_map(|p| self.patch_names.get(p).map(String::as_str))
            .collect();
        kv("patches_stale", stale.join(","));

        let new_input = stats.tactile_messages > self.last_stats.tactile_messages;
        if new_input {
            self.last_input = now;
        }
        let silent_s = now.duration_since(self.last_input).as_secs_f64();
        let tactile_hz = stats
            .tactile_messages
            .saturating_sub(self.last_stats.tactile_messages) as f64
            / dt;
        // The budget: as set, else the input's frame period (none before input comes).
        let budget_ms = if self.latency_budget_ms > 0.0 {
            Some(self.latency_budget_ms)
        } else {
            (tactile_hz > 0.0).then(|| 1e3 / tactile_hz)
        };
        let p99_ms = lat.p99_ns as f64 / 1e6;
        kv("clock", self.clock.describe().to_string());
        kv("seconds_since_tactile_input", format!("{silent_s:.2}"));
        kv(
            "no_input_error_s",
            format!("{:.2}", self.no_input_error.as_secs_f64()),
        );
        kv(
            "latency_budget_ms",
            budget_ms.map_or_else(String::new, |b| format!("{b:.3}")),
        );
        let new_drops = stats.dropped_total() + queue_dropped
            > self.last_stats.dropped_total() + self.last_queue_dropped;
        let new_rejects = stats.rejected_total() > self.last_stats.rejected_total();
        let (level, message) = if silent_s >= self.no_input_error.as_secs_f64() {
            (
                2u8,
                format!(
                    "no tactile input on {} for {silent_s:.1} s",
                    self.tactile_topic
                ),
            )
        } else if lat.count > 0 && budget_ms.is_some_and(|b| p99_ms > b) {
            (
                2u8,
                format!(
                    "latency p99 {p99_ms:.2} ms over the budget of {:.2} ms",
                    budget_ms.unwrap_or_default()
                ),
            )
        } else if !new_input {
            (1u8, format!("no tactile input on {}", self.tactile_topic))
        } else if !stale.is_empty() {
            (
                1u8,
                format!("patches unchanged for a period: {}", stale.join(",")),
            )
        } else if new_rejects || new_drops || !missing.is_empty() {
            (
                1u8,
                format!(
                    "frames dropped or messages refused ({} frames, {} published)",
                    stats.frames - self.last_stats.frames,
                    published - self.last_published
                ),
            )
        } else {
            (0u8, "ok".to_string())
        };
        self.last = now;
        self.last_stats = stats.clone();
        self.last_queue_dropped = queue_dropped;
        self.last_published = published;
        DiagnosticArray {
            header: Header {
                stamp: dds::ros_time(self.clock.now_ns()),
                frame_id: String::new(),
            },
            status: vec![DiagnosticStatus {
                level,
                name: self.name.clone(),
                message,
                hardware_id: self.hardware_id.clone(),
                values,
            }],
        }
    }
}

/// This crate's unit-test binary counts the heap allocations of each thread, so that a test
/// can hold the per-frame path to none.
#[cfg(test)]
mod thread_allocations {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    thread_local! {
        static COUNT: Cell<u64> = const { Cell::new(0) };
    }

    pub struct Counting;

    // SAFETY: every call goes to `System` unchanged; counting touches a const-initialised
    // thread-local `Cell`, which never allocates.
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            COUNT.with(|c| c.set(c.get() + 1));
            // SAFETY: the caller's contract is passed on unchanged.
            unsafe { System.alloc(layout) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            // SAFETY: as above.
            unsafe { System.dealloc(ptr, layout) }
        }
        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            COUNT.with(|c| c.set(c.get() + 1));
            // SAFETY: as above.
            unsafe { System.realloc(ptr, layout, new_size) }
        }
    }

    #[global_allocator]
    static GLOBAL: Counting = Counting;

    /// Allocations and reallocations made by the calling thread so far.
    pub fn count() -> u64 {
        COUNT.with(|c| c.get())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A config with both bundled models.
    fn bundled() -> NodeConfig {
        let dir = crate::config::models_dir();
        NodeConfig {
            object_model: Some(dir.join("ms-cnn-iv-object.safetensors")),
            properties_model: Some(dir.join("ms-cnn-iv-properties.safetensors")),
            ..NodeConfig::default()
        }
    }

    #[test]
    fn bf16_weights_are_used_and_stay_close_to_f32() {
        let layout = Layout::default_layout().unwrap();
        let config = bundled();
        let f32_models = Models::load(&config, &layout).unwrap();
        let bf16_models = Models::load(
            &NodeConfig {
                weights: crate::config::Weights::Bf16,
                ..config
            },
            &layout,
        )
        .unwrap();
        for m in [&bf16_models.object, &bf16_models.properties] {
            assert_eq!(
                m.as_ref().unwrap().model.backend(),
                tactile_model::Backend::FastBf16
            );
        }
        let frame: Vec<f32> = (0..layout.len()).map(|i| (i % 13) as f32 / 13.0).collect();
        let (a, b) = (
            f32_models.predict(&frame).unwrap(),
            bf16_models.predict(&frame).unwrap(),
        );
        let close = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(p, q)| (p - q).abs() < 0.05);
        assert!(close(a.0.as_deref().unwrap(), b.0.as_deref().unwrap()));
        assert!(close(a.1.as_deref().unwrap(), b.1.as_deref().unwrap()));
        // Rounded weights give other numbers, not the same ones.
        assert_ne!(a.0, b.0);
    }

    /// A frame's work on both threads, apart from the DDS reads and writes: the driver
    /// (decode, pair, tare subtraction, contact, drift tracking), the tare bookkeeping and
    /// stale-patch tracking of the receive task, the queue, both bundled models' forward
    /// and every output message updated in place. The driver calibrates in tare mode with
    /// drift tracking on (the most work per frame, whatever the bundled models record) and
    /// gets enough quiet messages for its first tare before the count starts.
    #[test]
    fn a_frame_allocates_nothing_once_warm() {
        let layout = Arc::new(Layout::default_layout().unwrap());
        let models = Models::load(&bundled(), &layout).unwrap();
        let mut messages = OutMessages::new(&models, "hand", layout.name(), layout.hash());
        let queue = FrameQueue::new(4);
        let mut predictions = Predictions::default();
        let calibration = tactile_driver::CalibrationConfig {
            mode: tactile_driver::CalibrationMode::Tare,
            drift_time_constant_s: Some(30.0),
            ..models.calibration()
        };
        let preset = layout
            .preset(tactile_layout::DEFAULT_PRESET)
            .unwrap()
            .clone();
        let mut driver = Driver::new(
            layout.clone(),
            &preset,
            DriverConfig {
                calibration,
                ..DriverConfig::default()
            },
        )
        .unwrap();
        let mut tare = crate::tare::Tare::new(&driver, "/hand/tare".into());
        let mut stale = StaleTracker::new(&layout);
        let mut frame = HandFrame::zeros(&layout);
        // Eight idle messages, then eight with the index tip pressed.
        let inputs: Vec<(Vec<u8>, Vec<u8>)> = (0..16)
            .map(|k| crate::tare::tests::hand_messages(&layout, k, k >= 8))
            .collect();
        // Whether message `i` made a frame.
        let mut frame_once = |i: usize, messages: &mut OutMessages| -> bool {
            let stamp = 1_000_000_000 + i as u64 * 10_000_000;
            // Idle until the first tare, then idle and pressed in turn.
            let (tactile, joints) = &inputs[if i < 8 { i } else { i % inputs.len() }];
            driver.on_joint_state(stamp, joints).unwrap();
            let ok = driver.on_tactile_into(stamp, tactile, &mut frame).is_ok();
            tare.after_message(&driver);
            if !ok {
                return false;
            }
            stale.observe(&frame.data);
            queue.push(&frame, Instant::now());
            let job = queue.pop().unwrap();
            models
                .predict_into(&job.frame.data, &mut predictions)
                .unwrap();
            messages.update(job.frame.stamp_ns, &predictions, Some(&job.frame.data));
            // What a publish does with the message: a clone of the `Arc`, dropped.
            drop(Shared::<_, 1024>::new(&messages.inference));
            Arc::make_mut(&mut messages.inference).receive_to_publish_ns = i as u64;
            queue.recycle(job.frame);
            true
        };
        for i in 0..32 {
            frame_once(i, &mut messages);
        }
        let before = thread_allocations::count();
        let mut made = 0;
        for i in 32..232 {
            made += u32::from(frame_once(i, &mut messages));
        }
        assert_eq!(
            thread_allocations::count() - before,
            0,
            "allocations in 200 frames"
        );
        assert_eq!(made, 200, "every message made a frame");
        assert!(driver.calibration().is_tared());
        let status = driver.calibration().status();
        assert!(status.frames_touching >= 100, "{status:?}");
        assert_eq!(status.below_tare, 0, "{status:?}");
        // And the messages hold what the plain builders make of the last frame.
        let last = &frame.data;
        let (obj, props) = models.predict(last).unwrap();
        let labels = models.object.as_ref().unwrap().model.labels();
        let built = object_classification(Header::default(), labels, &obj.unwrap());
        assert!(messages
            .object
            .results
            .iter()
            .zip(&built.results)
            .all(|(a, b)| a.class_id == b.class_id && a.score == b.score));
        let props = props.unwrap();
        assert_eq!(messages.inference.property_probabilities, props);
        let answer = property_answer(&props).unwrap();
        assert_eq!(messages.inference.property_names, PROPERTY_GROUPS);
        let levels: Vec<&str> = (0..3).map(|g| answer.level_name(g)).collect();
        assert_eq!(messages.inference.property_levels, levels);
        assert_eq!(messages.inference.property_confidences, answer.confidences);
        let built = properties_classification(Header::default(), &props);
        assert_eq!(messages.properties.results, built.results);
        assert_eq!(&messages.hand_frame.data, last);
    }

    #[test]
    fn diagnostics_period_refuses_nan() {
        // `-p diagnostics_period_s:=nan` parses as f64 NaN.
        assert!(matches!(
            diagnostics_period(f64::NAN),
            Err(RosError::Config(_))
        ));
        assert_eq!(
            diagnostics_period(f64::INFINITY).ok(),
            Some(Duration::from_secs(3600))
        );
        assert_eq!(diagnostics_period(1.0).ok(), Some(Duration::from_secs(1)));
    }

    #[test]
    fn queue_drops_oldest() {
        let q = FrameQueue::new(2);
        for i in 0..5u64 {
            let frame = HandFrame {
                stamp_ns: i,
                data: vec![i as f32; 3],
                missing_patches: vec![i as usize],
                touching: false,
            };
            q.push(&frame, Instant::now());
        }
        assert_eq!(q.dropped(), 3);
        q.close();
        let f = q.pop().map(|j| j.frame);
        assert_eq!(f.as_ref().map(|f| f.stamp_ns), Some(3));
        assert_eq!(
            f.as_ref()
                .map(|f| (f.data.clone(), f.missing_patches.clone())),
            Some((vec![3.0; 3], vec![3]))
        );
        assert_eq!(q.pop().map(|j| j.frame.stamp_ns), Some(4));
        assert!(q.pop().is_none());
    }

    #[test]
    fn object_classification_updated_in_place_is_the_one_built() {
        let labels: Vec<String> = (0..20).map(|i| format!("object{i}")).collect();
        let header = Header::default();
        let mut c = object_classification(header.clone(), &labels, &[0.0; 20]);
        let mut order: Vec<usize> = (0..20).collect();
        let mut x = 0x2545_f491u64;
        for frame in 0..2000 {
            let p: Vec<f32> = (0..20)
                .map(|_| {
                    x = x
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    match (x >> 60, frame % 7) {
                        // Ties, zeros, NaN and infinities, as well as ordinary scores.
                        (0, _) => 0.25,
                        (1, 3) => f32::NAN,
                        (2, 5) => f32::INFINITY,
                        (3, _) => 0.0,
                        _ => (x >> 40) as f32 / (1u64 << 24) as f32,
                    }
                })
                .collect();
            update_object_classification(&mut c, &mut order, &p);
            let built = object_classification(header.clone(), &labels, &p);
            assert_eq!(c.results.len(), built.results.len());
            for (a, b) in c.results.iter().zip(&built.results) {
                assert_eq!(a.class_id, b.class_id, "frame {frame}");
                assert_eq!(a.score.to_bits(), b.score.to_bits(), "frame {frame}");
            }
        }
    }

    #[test]
    fn queue_reuses_frames() {
        let q = FrameQueue::new(2);
        let frame = HandFrame {
            stamp_ns: 7,
            data: vec![1.0; 880],
            missing_patches: vec![],
            touching: false,
        };
        q.push(&frame, Instant::now());
        let job = q.pop().unwrap();
        let data = job.frame.data.as_ptr();
        q.recycle(job.frame);
        q.push(&frame, Instant::now());
        let again = q.pop().unwrap();
        // The same buffer came back, holding the new frame.
        assert_eq!(again.frame.data.as_ptr(), data);
        assert_eq!(again.frame, frame);
    }

    #[test]
    fn stale_patches() {
        let layout = Layout::default_layout().unwrap();
        let mut t = StaleTracker::new(&layout);
        let mut f = vec![0.5f32; layout.len()];
        t.observe(&f);
        // Only patch 0 changes.
        f[layout.taxel_index(0, 3, 2)] = 0.6;
        t.observe(&f);
        let stale = t.take_stale();
        assert_eq!(stale.len(), layout.patches().len() - 1);
        assert!(!stale.contains(&0));
        assert!(t.take_stale().is_empty(), "one frame is not enough to tell");
    }

    #[test]
    fn classification_order() {
        let labels: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let c = object_classification(Header::default(), &labels, &[0.2, 0.5, 0.3]);
        let ids: Vec<&str> = c.results.iter().map(|r| r.class_id.as_str()).collect();
        assert_eq!(ids, ["b", "c", "a"]);
        let p = properties_classification(Header::default(), &[0.5; 9]);
        assert_eq!(p.results.len(), 9);
        assert_eq!(p.results[0].class_id, "heaviness_low");
        assert_eq!(p.results[8].class_id, "slipperiness_high");
        assert_eq!(argmax(&[0.1, 0.7, 0.2]), (1, 0.7));
    }
}
