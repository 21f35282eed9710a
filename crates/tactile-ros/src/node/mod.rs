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
//!
//! The code follows one frame: [`setup`] makes a daemon (the ROS node, its readers, writers
//! and services, the models, the driver and the inference thread), [`events`] runs the
//! receive task's event loop over it, [`queue`] hands frames to the inference thread
//! ([`inference`]), which fills the output messages ([`messages`]) and publishes them;
//! [`diagnostics`] reports on all of it; `shutdown` takes the daemon apart.

mod diagnostics;
mod events;
mod inference;
mod messages;
mod queue;
mod setup;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, AtomicUsize};
use std::sync::Arc;

use crate::config::NodeConfig;
use crate::dds::Shutdown;
use crate::stats::Summary;
use crate::Result;

pub use messages::{object_classification, properties_classification};
pub use tactile_model::argmax;

/// Output topics, relative to the node's namespace (contract names with namespace `/`).
pub const OBJECT_TOPIC: &str = "tactile/object";
pub const PROPERTIES_TOPIC: &str = "tactile/properties";
pub const INFERENCE_TOPIC: &str = "tactile/inference";
pub const HAND_FRAME_TOPIC: &str = "tactile/hand_frame";
pub const DIAGNOSTICS_TOPIC: &str = "/diagnostics";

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

/// Runs the daemon until `shutdown` is set, then leaves the graph and returns its totals.
pub async fn run(
    config: NodeConfig,
    shutdown: Shutdown,
    status: Arc<NodeStatus>,
) -> Result<NodeReport> {
    let mut daemon = setup::Daemon::setup(config, status)?;
    let ran = daemon.event_loop(&shutdown).await;
    let report = daemon.shutdown().await;
    ran.map(|()| report)
}

/// This crate's unit-test binary counts the heap allocations of each thread, so that a test
/// can hold the per-frame path to none.
#[cfg(test)]
#[global_allocator]
static GLOBAL: tactile_alloc::Counting<std::alloc::System> =
    tactile_alloc::Counting::per_thread(std::alloc::System);

#[cfg(test)]
mod tests {
    use std::time::{Duration, Instant};

    use tactile_driver::{Driver, DriverConfig, HandFrame};
    use tactile_layout::Layout;
    use tactile_model::Predictions;
    use tactile_msgs::std_msgs::msg::Header;

    use super::diagnostics::{diagnostics_period, StaleTracker};
    use super::messages::{update_object_classification, MessageRef, OutMessages};
    use super::queue::FrameQueue;
    use super::*;
    use crate::RosError;
    use tactile_model::properties::{property_answer, PROPERTY_GROUPS};

    /// A config with both bundled models.
    fn bundled() -> NodeConfig {
        let dir = tactile_model::models::bundled_dir();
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
        let f32_models = config.load_models(&layout).unwrap();
        let bf16_models = NodeConfig {
            weights: crate::config::Weights::Bf16,
            ..config
        }
        .load_models(&layout)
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
        let mut models = bundled().load_models(&layout).unwrap();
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
        // 100 Hz: idle until the first tare, then the index tip pressed for 2.52 s, released
        // for 0.2 s, pressed for 0.2 s, released for 0.2 s and pressed to the end. The warm-up
        // (0-299) holds a grasp answered by the grasp-relative properties model (from 1.8 s
        // after first contact: 0.3 s to the reference, 1.5 s to the first answer), and every
        // phase of a grasp falls in the counted frames (300-599), the last 100 answered.
        let pressed = |i: usize| i >= 8 && !(260..280).contains(&i) && !(300..320).contains(&i);
        let answered = std::cell::Cell::new(0usize);
        // Whether message `i` made a frame.
        let mut frame_once = |i: usize, messages: &mut OutMessages| -> bool {
            let stamp = 1_000_000_000 + i as u64 * 10_000_000;
            let (tactile, joints) = &inputs[i % 8 + if pressed(i) { 8 } else { 0 }];
            driver.on_joint_state(stamp, joints).unwrap();
            let ok = driver.on_tactile_into(stamp, tactile, &mut frame).is_ok();
            tare.after_message(&driver);
            if !ok {
                return false;
            }
            stale.observe(&frame.data);
            queue.push(&frame, Instant::now());
            let job = queue.pop().unwrap();
            let f = &job.frame;
            models
                .predict_frame_into(&f.data, f.stamp_ns, f.touching, &mut predictions)
                .unwrap();
            answered.set(answered.get() + usize::from(!predictions.properties.is_empty()));
            messages.update(job.frame.stamp_ns, &predictions, Some(&job.frame.data));
            // What a publish does with the message: a clone of the `Arc`, dropped.
            drop(MessageRef::<_, 1024>::new(&messages.inference));
            Arc::make_mut(&mut messages.inference).receive_to_publish_ns = i as u64;
            queue.recycle(job.frame);
            true
        };
        for i in 0..300 {
            frame_once(i, &mut messages);
        }
        let answered_before = answered.get();
        let before = tactile_alloc::thread_allocations();
        let mut made = 0;
        for i in 300..600 {
            made += u32::from(frame_once(i, &mut messages));
        }
        assert_eq!(
            tactile_alloc::thread_allocations() - before,
            0,
            "allocations in 300 frames"
        );
        assert_eq!(made, 300, "every message made a frame");
        let answered = answered.get() - answered_before;
        assert!(answered >= 50, "{answered} of the counted frames answered");
        assert!(driver.calibration().is_tared());
        let status = driver.calibration().status();
        assert!(status.frames_touching >= 100, "{status:?}");
        assert_eq!(status.below_tare, 0, "{status:?}");
        // And the messages hold what the plain builders make of the last frame's outputs.
        let last = &frame.data;
        let (obj, props) = (&predictions.object, predictions.properties.clone());
        let labels = models.object.as_ref().unwrap().model.labels();
        let built = object_classification(Header::default(), labels, obj);
        assert_eq!(messages.object.results.len(), labels.len());
        assert_eq!(messages.object.results.len(), built.results.len());
        assert!(messages
            .object
            .results
            .iter()
            .zip(&built.results)
            .all(|(a, b)| a.class_id == b.class_id && a.score == b.score));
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
            Err(RosError::Parameter { name, .. }) if name == "diagnostics_period_s"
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
