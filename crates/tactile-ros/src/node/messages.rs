//! The output messages of one frame, kept from one frame to the next and updated in place,
//! and the builders of `/tactile/object` and `/tactile/properties` they are held to.

use std::sync::Arc;

use tactile_dataset::PROPERTY_LABELS;
use tactile_model::{argmax, Models, Predictions};
use tactile_msgs::std_msgs::msg::Header;
use tactile_msgs::tactile_msgs::msg::{HandFrame as HandFrameMsg, TactileInference};
use tactile_msgs::vision_msgs::msg::{Classification, ObjectHypothesis};

use crate::dds;
use tactile_model::properties::{property_answer, PROPERTY_GROUPS, PROPERTY_LEVELS};
/// A message published by reference: the publisher serialises it through the `Arc` and
/// drops its clone, so the next frame updates the same message in place
/// ([`Arc::make_mut`] copies only if a clone were still alive) instead of building one.
///
/// RustDDS sizes the buffer it serialises into as twice the size of the value it is given
/// (`CDRSerializerAdapter::to_bytes`) and grows it from there: for an `Arc` alone that is
/// 16 bytes, doubled five or six times for a 1 KB message. `room` makes the value as large as
/// half the buffer the message needs (`ROOM`: half the largest encoding expected), so the
/// buffer is allocated once and not grown. It is never read.
pub(crate) struct MessageRef<M, const ROOM: usize = 1024> {
    msg: Arc<M>,
    room: [u8; ROOM],
}

impl<M, const ROOM: usize> MessageRef<M, ROOM> {
    pub(crate) fn new(msg: &Arc<M>) -> Self {
        MessageRef {
            msg: msg.clone(),
            room: [0; ROOM],
        }
    }
}

/// Write errors carry the message back; their one-line report leaves its contents out.
impl<M, const ROOM: usize> std::fmt::Debug for MessageRef<M, ROOM> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("message")
    }
}

impl<M: serde::Serialize, const ROOM: usize> serde::Serialize for MessageRef<M, ROOM> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let _ = &self.room;
        (*self.msg).serialize(s)
    }
}

/// A hand frame's encoding: 880 f32 and the header, about 3.6 KB.
pub(crate) const HAND_FRAME_ROOM: usize = 2048;

/// The messages of one frame, kept from one frame to the next and updated in place: labels,
/// model ids and frame ids are written once (and again after a model swap), a frame changes
/// only stamps, probabilities and the order of the object hypotheses.
pub(crate) struct OutMessages {
    pub(crate) object: Arc<Classification>,
    /// For each position of `object.results`, the label it holds.
    object_order: Vec<usize>,
    pub(crate) properties: Arc<Classification>,
    pub(crate) inference: Arc<TactileInference>,
    pub(crate) hand_frame: Arc<HandFrameMsg>,
    /// The level strings while `inference.property_levels` is empty (a frame the properties
    /// model did not answer), kept for the next answer.
    level_pool: Vec<String>,
}

impl OutMessages {
    pub(crate) fn new(
        models: &Models,
        frame_id: &str,
        layout_name: &str,
        layout_hash: &str,
    ) -> OutMessages {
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
            level_pool: Vec::with_capacity(PROPERTY_GROUPS.len()),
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
    /// given. A properties model loaded but not answering (an empty `p.properties`: a
    /// grasp-relative model before its grasp is ready) empties the property probabilities,
    /// levels and confidences. Allocates nothing once the messages have their sizes.
    pub(crate) fn update(&mut self, stamp_ns: u64, p: &Predictions, hand_frame: Option<&[f32]>) {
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
            while inference.property_levels.len() < PROPERTY_GROUPS.len() {
                let s = self.level_pool.pop().unwrap_or_default();
                inference.property_levels.push(s);
            }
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
        } else if !inference.property_labels.is_empty() {
            // The properties model did not answer this frame: no stale answer stays.
            inference.property_probabilities.clear();
            inference.property_confidences.clear();
            self.level_pool.append(&mut inference.property_levels);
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
pub(crate) fn update_object_classification(c: &mut Classification, order: &mut [usize], p: &[f32]) {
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
/// property sum to 1, so a property's top result is its level; see [`tactile_model::properties`]).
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
