//! `/tactile/hand_map`: the current frame's forces drawn on the hand picture
//! (`sensor_msgs/msg/Image`, `rgb8`), for RViz and Foxglove; optionally with the Grad-CAM++
//! map of the object model's top class beside it.
//!
//! Drawing takes milliseconds, so it never runs on the inference thread: that thread only
//! offers frames (a copy into a one-slot mailbox, at most `rate_hz` per second of frame
//! time, measured on the frame stamps so a replay gives the same pictures), and a worker
//! thread draws and publishes the newest one. Frames offered while the worker is busy
//! replace the waiting one.
//!
//! Forces are shown against the first frame the node saw (the hand before it touches
//! anything), spread over each picture's own range; the saliency map comes from a second
//! copy of the object model file loaded at start (a hot-reloaded model is not picked up).

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

use ros2_client::Publisher;
use tactile_layout::Layout;
use tactile_model::Model;
use tactile_msgs::sensor_msgs::msg::Image as ImageMsg;
use tactile_msgs::std_msgs::msg::Header;
use tactile_viz::colour::blue_to_red;
use tactile_viz::hand::{force_colours, ColourBar, HandPicture};
use tactile_viz::Image;

use crate::{Result, RosError};

pub const HAND_MAP_TOPIC: &str = "tactile/hand_map";

/// What the worker draws.
struct Pending {
    header: Header,
    frame: Vec<f32>,
}

#[derive(Default)]
struct Slot {
    pending: Option<Pending>,
    closed: bool,
}

struct Mailbox {
    slot: Mutex<Slot>,
    ready: Condvar,
}

impl Mailbox {
    fn lock(&self) -> MutexGuard<'_, Slot> {
        self.slot.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The hand-map publisher: [`HandMap::offer`] from the inference thread, drawing and
/// publishing on its own thread.
pub struct HandMap {
    period_ns: u64,
    last_offer_ns: AtomicU64,
    mailbox: Arc<Mailbox>,
    worker: Option<JoinHandle<()>>,
    /// Pictures published, and pictures that could not be drawn or published.
    pub published: Arc<AtomicU64>,
    pub errors: Arc<AtomicU64>,
}

/// Draws one hand map: the forces, and the saliency panel when a model is given.
pub fn draw(
    layout: &Layout,
    frame: &[f32],
    baseline: Option<&[f32]>,
    saliency: Option<&Model>,
) -> std::result::Result<Image, tactile_viz::VizError> {
    let pic = HandPicture::with_cell(layout, 16);
    let (forces, (lo, hi)) = force_colours(layout, frame, baseline);
    let bar = ColourBar {
        map: &tactile_viz::colour::heat,
        low: format!("{lo:.3}"),
        high: format!("{hi:.3}"),
    };
    let forces_pic = pic.render("|force - first frame|", &|c| forces[c], Some(&bar))?;
    let Some(model) = saliency else {
        return Ok(forces_pic);
    };
    let s = tactile_viz::grad_cam_pp(model, frame, None)?;
    let cam_bar = ColourBar {
        map: &blue_to_red,
        low: "0".into(),
        high: "1".into(),
    };
    let cam = pic.render(
        &format!("Grad-CAM++ {} p={:.2}", s.label, s.probability),
        &|c| blue_to_red(s.cam[c]),
        Some(&cam_bar),
    )?;
    Ok(Image::row(&[forces_pic, cam], 6, [255, 255, 255]))
}

/// An [`Image`] as `sensor_msgs/Image`, `rgb8`.
pub fn image_message(header: Header, image: Image) -> ImageMsg {
    ImageMsg {
        header,
        height: image.height,
        width: image.width,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: image.width * 3,
        data: image.data,
    }
}

impl HandMap {
    /// Starts the worker. `rate_hz` > 0 (frame time); `saliency_model`: the object model file
    /// whose Grad-CAM++ map is drawn beside the forces.
    pub fn start(
        layout: Arc<Layout>,
        rate_hz: f64,
        saliency_model: Option<&Path>,
        publisher: Publisher<ImageMsg>,
    ) -> Result<HandMap> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(RosError::parameter(
                "hand_map_rate_hz",
                rate_hz,
                "expected a positive number of pictures per second",
            ));
        }
        let model = saliency_model
            .map(|p| Model::load(p, &layout))
            .transpose()?;
        let mailbox = Arc::new(Mailbox {
            slot: Mutex::new(Slot::default()),
            ready: Condvar::new(),
        });
        let published = Arc::new(AtomicU64::new(0));
        let errors = Arc::new(AtomicU64::new(0));
        let worker = {
            let (mailbox, published, errors) = (mailbox.clone(), published.clone(), errors.clone());
            std::thread::Builder::new()
                .name("hand-map".into())
                .spawn(move || {
                    let mut baseline: Option<Vec<f32>> = None;
                    loop {
                        let job = {
                            let mut slot = mailbox.lock();
                            loop {
                                if let Some(p) = slot.pending.take() {
                                    break p;
                                }
                                if slot.closed {
                                    return;
                                }
                                slot = mailbox.ready.wait(slot).unwrap_or_else(|e| e.into_inner());
                            }
                        };
                        let base = baseline.get_or_insert_with(|| job.frame.clone());
                        let _span = tracing::debug_span!("hand_map").entered();
                        let result = draw(&layout, &job.frame, Some(base), model.as_ref())
                            .map_err(|e| e.to_string())
                            .and_then(|image| {
                                publisher
                                    .publish(image_message(job.header, image))
                                    .map_err(|e| format!("{e:?}"))
                            });
                        match result {
                            Ok(()) => {
                                published.fetch_add(1, Ordering::SeqCst);
                            }
                            Err(e) => {
                                tracing::warn!("{HAND_MAP_TOPIC}: {e}");
                                errors.fetch_add(1, Ordering::SeqCst);
                            }
                        }
                    }
                })
                .map_err(|source| RosError::Thread {
                    what: "hand-map",
                    source,
                })?
        };
        Ok(HandMap {
            period_ns: (1e9 / rate_hz) as u64,
            last_offer_ns: AtomicU64::new(u64::MAX),
            mailbox,
            worker: Some(worker),
            published,
            errors,
        })
    }

    /// Offers a frame: taken when at least one period of frame time has passed since the
    /// last one taken (or the stamps went backwards, as when a replay restarts).
    pub fn offer(&self, stamp_ns: u64, header: &Header, frame: &[f32]) {
        let last = self.last_offer_ns.load(Ordering::Relaxed);
        if last != u64::MAX && stamp_ns >= last && stamp_ns - last < self.period_ns {
            return;
        }
        self.last_offer_ns.store(stamp_ns, Ordering::Relaxed);
        let mut slot = self.mailbox.lock();
        slot.pending = Some(Pending {
            header: header.clone(),
            frame: frame.to_vec(),
        });
        self.mailbox.ready.notify_one();
    }
}

impl Drop for HandMap {
    fn drop(&mut self) {
        self.mailbox.lock().closed = true;
        self.mailbox.ready.notify_one();
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_picture_and_its_message() {
        let layout = Layout::default_layout().unwrap();
        let frame: Vec<f32> = (0..layout.len()).map(|i| (i % 13) as f32 / 13.0).collect();
        let im = draw(&layout, &frame, None, None).unwrap();
        let (w, h) = HandPicture::with_cell(&layout, 16).size(true);
        assert_eq!((im.width, im.height), (w, h));
        let msg = image_message(Header::default(), im);
        assert_eq!(msg.encoding, "rgb8");
        assert_eq!(msg.step, 3 * msg.width);
        assert_eq!(msg.data.len(), (msg.step * msg.height) as usize);
    }

    #[test]
    fn with_saliency_two_panels() {
        let layout = Layout::default_layout().unwrap();
        let model = Model::new_random(
            &layout,
            tactile_model::NetConfig::new(tactile_model::Arch::IV, 3),
            tactile_model::Task::Object,
            vec!["a".into(), "b".into(), "c".into()],
            1,
            &candle_core::Device::Cpu,
        )
        .unwrap();
        let frame = vec![0.4f32; layout.len()];
        let one = draw(&layout, &frame, None, None).unwrap();
        let two = draw(&layout, &frame, Some(&frame), Some(&model)).unwrap();
        assert_eq!(two.width, 2 * one.width + 6);
    }
}
