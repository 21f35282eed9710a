//! The inference thread: frames from the queue through the models, then every output
//! published; counters and latencies shared with the receive task's diagnostics.

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex, MutexGuard};

use ros2_client::Publisher;
use tactile_model::{Models, ModelsError, Predictions};
use tactile_msgs::tactile_msgs::msg::{HandFrame as HandFrameMsg, TactileInference};
use tactile_msgs::vision_msgs::msg::Classification;

use super::messages::{MessageRef, OutMessages, HAND_FRAME_ROOM};
use super::queue::{FrameQueue, Job};
use super::{NodeStatus, HAND_FRAME_TOPIC, INFERENCE_TOPIC, OBJECT_TOPIC, PROPERTIES_TOPIC};
use crate::stats::Latencies;
use crate::{Result, RosError};

/// The node's publishers of a frame's outputs (those of a model not loaded are absent).
pub(crate) struct Outputs {
    pub(crate) object: Option<Publisher<MessageRef<Classification>>>,
    pub(crate) properties: Option<Publisher<MessageRef<Classification>>>,
    pub(crate) inference: Publisher<MessageRef<TactileInference>>,
    pub(crate) hand_frame: Option<Publisher<MessageRef<HandFrameMsg, HAND_FRAME_ROOM>>>,
    pub(crate) hand_map: Option<crate::hand_map::HandMap>,
}

/// Where a grasp-relative properties model's grasp stood on a frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GraspStatus {
    pub(crate) phase: tactile_core::GraspPhase,
    /// Grasps begun since the model was loaded.
    pub(crate) grasps: u64,
    /// Answered frames in the frame's estimate (0 on a frame not answered).
    pub(crate) estimate_frames: u64,
    /// Seconds from the reference to the first answer, as the model and the parameter give it.
    pub(crate) answer_after_s: f64,
}

/// What the inference thread counts, read by the diagnostics on the receive task.
#[derive(Default)]
pub(crate) struct InferenceStats {
    pub(crate) latencies: Latencies,
    pub(crate) inference_errors: u64,
    pub(crate) publish_errors: u64,
    /// How the inference thread is scheduled ([`crate::sched::Scheduling`] as text).
    pub(crate) scheduling: String,
    /// Frames with property answers published, since the start.
    pub(crate) properties_answered: u64,
    /// A grasp-relative properties model's grasp on the newest frame; `None` for a model that
    /// takes frames.
    pub(crate) grasp: Option<GraspStatus>,
}

/// The inference thread's state.
pub(crate) struct Inference {
    pub(crate) models: Models,
    /// Models loaded by a hot reload, swapped in between two frames.
    pub(crate) reload: Arc<crate::reload::ModelReload>,
    pub(crate) outputs: Outputs,
    pub(crate) messages: OutMessages,
    pub(crate) predictions: Predictions,
    pub(crate) layout_name: String,
    pub(crate) layout_hash: String,
    pub(crate) frame_id: String,
    pub(crate) stats: Arc<Mutex<InferenceStats>>,
    pub(crate) status: Arc<NodeStatus>,
}

pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Starts the inference thread on `queue`, scheduled at `priority` (SCHED_FIFO; 0: the
/// normal scheduler).
pub(crate) fn spawn(
    inference: Inference,
    queue: Arc<FrameQueue>,
    priority: u8,
) -> Result<std::thread::JoinHandle<()>> {
    if priority > crate::sched::MAX_PRIORITY {
        return Err(RosError::parameter(
            "inference_priority",
            priority,
            format!(
                "SCHED_FIFO priorities go from 1 to {} (0: the normal scheduler)",
                crate::sched::MAX_PRIORITY
            ),
        ));
    }
    std::thread::Builder::new()
        .name("tactile-inference".into())
        .spawn(move || {
            let scheduling = crate::sched::set_current_thread(priority);
            match &scheduling {
                crate::sched::Scheduling::Refused { .. } => {
                    tracing::warn!("inference thread: {scheduling}")
                }
                _ => tracing::info!("inference thread: {scheduling} scheduling"),
            }
            lock(&inference.stats).scheduling = scheduling.to_string();
            inference.run(queue)
        })
        .map_err(|e| RosError::io("inference thread", e))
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
                    let mut stats = lock(&self.stats);
                    stats.latencies.push(latency_ns);
                    stats.properties_answered += u64::from(!self.predictions.properties.is_empty());
                    stats.grasp =
                        self.predictions
                            .grasp
                            .zip(self.models.grasp())
                            .map(|(phase, g)| GraspStatus {
                                phase,
                                grasps: g.grasps(),
                                estimate_frames: self.predictions.estimate_frames,
                                answer_after_s: g.config().answer_after_s,
                            });
                    drop(stats);
                    self.status.published.fetch_add(1, Ordering::SeqCst);
                }
                Err(InferFail::Model(e)) => {
                    tracing::warn!("inference failed: {e}");
                    lock(&self.stats).inference_errors += 1;
                }
                Err(InferFail::Publish { topic, reason }) => {
                    tracing::warn!("publish failed: {topic}: {reason}");
                    lock(&self.stats).publish_errors += 1;
                }
            }
            queue.recycle(job.frame);
        }
    }

    fn infer(&mut self, job: &Job) -> std::result::Result<u64, InferFail> {
        let frame = &job.frame;
        self.models
            .predict_frame_into(
                &frame.data,
                frame.stamp_ns,
                frame.touching,
                &mut self.predictions,
            )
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
                .publish(MessageRef::new(&m.object))
                .map_err(|e| InferFail::publish(OBJECT_TOPIC, e))?;
        }
        // Nothing on `/tactile/properties` for a frame the properties model does not answer
        // (a grasp-relative model before its grasp is ready).
        let answered = !self.predictions.properties.is_empty();
        if let (Some(publisher), true) = (&self.outputs.properties, answered) {
            publisher
                .publish(MessageRef::new(&m.properties))
                .map_err(|e| InferFail::publish(PROPERTIES_TOPIC, e))?;
        }
        let latency_ns = job.received.elapsed().as_nanos() as u64;
        Arc::make_mut(&mut m.inference).receive_to_publish_ns = latency_ns;
        self.outputs
            .inference
            .publish(MessageRef::new(&m.inference))
            .map_err(|e| InferFail::publish(INFERENCE_TOPIC, e))?;
        if let Some(hand_map) = &self.outputs.hand_map {
            hand_map.offer(job.frame.stamp_ns, &m.inference.header, &job.frame.data);
        }
        if let Some(publisher) = &self.outputs.hand_frame {
            publisher
                .publish(MessageRef::new(&m.hand_frame))
                .map_err(|e| InferFail::publish(HAND_FRAME_TOPIC, e))?;
        }
        Ok(latency_ns)
    }
}

/// Why a frame's outputs were not all published.
enum InferFail {
    Model(ModelsError),
    Publish { topic: &'static str, reason: String },
}

impl InferFail {
    fn publish(topic: &'static str, e: impl std::fmt::Debug) -> InferFail {
        InferFail::Publish {
            topic,
            reason: format!("{e:?}"),
        }
    }
}
