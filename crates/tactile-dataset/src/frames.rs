//! Bag -> driver -> frames: the one loop that feeds a bag's tactile and joint messages,
//! in log-time order at their log times, through a [`Driver`] (the dataset builder, `tactile
//! frames`, `tactile infer` and `tactile saliency --bag` all read bags through it).

use std::ops::ControlFlow;
use std::sync::Arc;

use tactile_bag::{Bag, BagError, Messages, ReadAhead};
use tactile_driver::{Driver, DriverError, HandFrame};

/// The bag topics (indexes into [`Bag::topics`]) that carry the hand's messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HandTopics {
    /// `xela_server_ros2/msg/SensStream`.
    pub tactile: usize,
    /// `sensor_msgs/msg/JointState`; `None`: the bag has none (every frame is dropped for want
    /// of a joint state).
    pub joints: Option<usize>,
}

/// The type the tactile topic must carry.
pub const TACTILE_TYPE: &str = "xela_server_ros2/msg/SensStream";
/// The type the joint topic must carry.
pub const JOINT_TYPE: &str = "sensor_msgs/msg/JointState";

/// A hand topic recorded with another type than the driver decodes.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("topic {topic} carries {found}, not {expected}")]
pub struct WrongTopicType {
    pub topic: String,
    pub found: String,
    pub expected: &'static str,
}

impl HandTopics {
    /// Checks the types `bag` recorded for the topics against what the driver decodes.
    pub fn check_types(&self, bag: &Bag) -> Result<(), WrongTopicType> {
        let wanted = std::iter::once((self.tactile, TACTILE_TYPE))
            .chain(self.joints.map(|j| (j, JOINT_TYPE)));
        for (index, expected) in wanted {
            if let Some(t) = bag.topics().get(index) {
                if t.type_name != expected {
                    return Err(WrongTopicType {
                        topic: t.name.clone(),
                        found: t.type_name.clone(),
                        expected,
                    });
                }
            }
        }
        Ok(())
    }

    /// The topics to read, tactile first.
    fn wanted(&self) -> Vec<usize> {
        std::iter::once(self.tactile).chain(self.joints).collect()
    }
}

/// What the driver made of one message.
#[derive(Debug)]
pub enum Event<'a> {
    /// A tactile message became this frame.
    Frame(&'a HandFrame),
    /// The driver refused a tactile or joint message logged at `stamp_ns` (its stats count
    /// it too).
    Refused { stamp_ns: u64, error: DriverError },
}

/// A bag's hand messages, opened for [`HandMessages::drive`].
pub struct HandMessages<'a> {
    topics: HandTopics,
    source: Source<'a>,
}

enum Source<'a> {
    Here(Messages<'a>),
    Ahead(ReadAhead),
}

impl<'a> HandMessages<'a> {
    /// The messages of `topics`, read on this thread ([`Bag::messages_filtered`]).
    pub fn here(bag: &'a Bag, topics: HandTopics) -> Result<HandMessages<'a>, BagError> {
        Ok(HandMessages {
            topics,
            source: Source::Here(bag.messages_filtered(&topics.wanted())?),
        })
    }

    /// The messages of `topics`, read and decompressed ahead on threads of their own
    /// ([`Bag::read_ahead`]).
    pub fn ahead(bag: &Arc<Bag>, topics: HandTopics) -> Result<HandMessages<'a>, BagError> {
        Ok(HandMessages {
            topics,
            source: Source::Ahead(bag.read_ahead(Some(&topics.wanted()))?),
        })
    }

    /// Feeds every message to `driver`, tactile ones into `frame` (reused: no frame is
    /// allocated), and tells `on` what each made. Stops at the first read error (`Err`) or
    /// when `on` breaks (`Ok(Some(..))`, what it broke with); `Ok(None)`: the bag was read to
    /// its end.
    pub fn drive<B>(
        self,
        driver: &mut Driver,
        frame: &mut HandFrame,
        mut on: impl FnMut(Event<'_>) -> ControlFlow<B>,
    ) -> Result<Option<B>, BagError> {
        let tactile = self.topics.tactile;
        let mut feed = |topic: usize, stamp_ns: u64, data: &[u8]| {
            let fed = if topic == tactile {
                driver.on_tactile_into(stamp_ns, data, frame).map(|()| true)
            } else {
                driver.on_joint_state(stamp_ns, data).map(|()| false)
            };
            match fed {
                Ok(true) => on(Event::Frame(frame)),
                Ok(false) => ControlFlow::Continue(()),
                Err(error) => on(Event::Refused { stamp_ns, error }),
            }
        };
        match self.source {
            Source::Here(messages) => {
                for m in messages {
                    let m = m?;
                    if let ControlFlow::Break(b) = feed(m.topic, m.log_time_ns, &m.data) {
                        return Ok(Some(b));
                    }
                }
            }
            Source::Ahead(mut messages) => {
                while let Some(m) = messages.next_message() {
                    let m = m?;
                    if let ControlFlow::Break(b) = feed(m.topic, m.log_time_ns, m.data) {
                        return Ok(Some(b));
                    }
                }
            }
        }
        Ok(None)
    }
}

/// A known-load recording's complete frames, as raw counts (the driver's raw normalisation
/// times the layout's full scale), added to a taxel response fit over `loads`
/// (`tactile fit-response`); with the frames the driver made.
pub fn fit_response(
    bag: &Arc<Bag>,
    topics: HandTopics,
    layout: &Arc<tactile_layout::Layout>,
    preset: &tactile_layout::Preset,
    loads: Vec<tactile_driver::response::KnownLoad>,
) -> Result<(tactile_driver::response::ResponseFit, u64), crate::DatasetError> {
    let mut driver = Driver::new(
        layout.clone(),
        preset,
        tactile_driver::DriverConfig::default(),
    )?;
    let full_scale = layout.normalisation().taxel_full_scale as f32;
    let map_len = layout.map_len();
    let mut fit = tactile_driver::response::ResponseFit::new(layout, loads);
    let mut raw = vec![0f32; map_len];
    let mut frame = HandFrame::zeros(layout);
    HandMessages::ahead(bag, topics)
        .and_then(|m| {
            m.drive(&mut driver, &mut frame, |event| {
                if let Event::Frame(frame) = event {
                    if frame.missing_patches.is_empty() {
                        for (r, v) in raw.iter_mut().zip(&frame.data[..map_len]) {
                            *r = v * full_scale;
                        }
                        fit.add(frame.stamp_ns, &raw);
                    }
                }
                ControlFlow::<()>::Continue(())
            })
        })
        .map_err(|source| crate::DatasetError::Bag {
            bag: bag.path().to_path_buf(),
            source,
        })?;
    Ok((fit, driver.stats().frames))
}
