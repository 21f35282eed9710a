//! `tactile view`: the daemon's live outputs in a terminal, for people at a robot without a
//! display. Subscribes to `tactile/inference` (classes, one level and confidence per
//! property, latency) and `tactile/hand_frame` (the frame; the daemon publishes it with
//! `publish_hand_frame:=true`) and redraws [`tactile_viz::terminal::render`] at most every
//! `refresh`.
//!
//! The forces are shown against the first hand frame received (the hand before it
//! touches anything).

use std::io::Write;
use std::time::Duration;

use futures::StreamExt;
use tactile_layout::Layout;
use tactile_msgs::tactile_msgs::msg::{HandFrame, TactileInference};
use tactile_msgs::RosMessage;
use tactile_viz::terminal::{render, ViewState};

use crate::dds::{self, DdsOptions, Reliability, Shutdown};
use crate::node::{HAND_FRAME_TOPIC, INFERENCE_TOPIC};
use crate::{Result, RosError};

/// Latencies kept for the median.
const RECENT: usize = 100;

#[derive(Debug, Clone)]
pub struct ViewOptions {
    /// The daemon's namespace (`/` for none).
    pub namespace: String,
    /// 24-bit colour and in-place redraws; otherwise plain screens one after another.
    pub colour: bool,
    /// Stop after this many screens that show an inference.
    pub count: Option<u64>,
    /// Stop after this long.
    pub timeout: Option<Duration>,
    /// Shortest time between two screens.
    pub refresh: Duration,
    pub dds: DdsOptions,
}

/// Draws screens to `out` until the count, the timeout or shutdown; returns the screens
/// drawn that showed an inference.
pub async fn view(
    opts: &ViewOptions,
    layout: &Layout,
    out: &mut dyn Write,
    shutdown: &Shutdown,
) -> Result<u64> {
    let dp = dds::participant(&opts.dds)?;
    let inference_topic = dds::resolve(&opts.namespace, INFERENCE_TOPIC);
    let frame_topic = dds::resolve(&opts.namespace, HAND_FRAME_TOPIC);
    let qos = dds::qos_policies(Reliability::BestEffort, 10);
    let inference_reader =
        dds::raw_reader(&dp, &inference_topic, TactileInference::TYPE_NAME, &qos)?;
    let frame_reader = dds::raw_reader(&dp, &frame_topic, HandFrame::TYPE_NAME, &qos)?;
    let mut inferences = Box::pin(inference_reader.as_async_stream());
    let mut frames = Box::pin(frame_reader.as_async_stream());
    let mut state = ViewState {
        source: format!("{inference_topic}, {frame_topic}"),
        ..ViewState::default()
    };
    let mut frame: Option<Vec<f32>> = None;
    let mut baseline: Option<Vec<f32>> = None;
    let mut recent: Vec<f64> = Vec::new();
    let deadline = opts.timeout.map(|t| tokio::time::Instant::now() + t);
    let mut last_draw: Option<tokio::time::Instant> = None;
    let mut dirty = true;
    let mut shown = 0u64;
    let io = |e| RosError::io("stdout", e);
    loop {
        if opts.count.is_some_and(|c| shown >= c) || shutdown.is_set() {
            break;
        }
        if deadline.is_some_and(|d| tokio::time::Instant::now() >= d) {
            break;
        }
        tokio::select! {
            Some(item) = inferences.next() => match item {
                Ok(sample) => match TactileInference::decode_cdr(&sample.into_value().0) {
                    Ok(m) => {
                        state.inferences += 1;
                        state.objects = m.object_labels.into_iter().zip(m.object_probabilities).collect();
                        // One line per property: its level and confidence, as the daemon
                        // computed them (tactile_model::properties), e.g. `heaviness medium 81.0 %`.
                        state.properties = m
                            .property_names
                            .iter()
                            .zip(&m.property_levels)
                            .zip(&m.property_confidences)
                            .map(|((name, level), &c)| (format!("{name} {level}"), c))
                            .collect();
                        let ms = m.receive_to_publish_ns as f64 / 1e6;
                        state.latency_ms = Some(ms);
                        if recent.len() == RECENT {
                            recent.remove(0);
                        }
                        recent.push(ms);
                        let mut sorted = recent.clone();
                        sorted.sort_by(f64::total_cmp);
                        state.latency_p50_ms = sorted.get(sorted.len() / 2).copied();
                        dirty = true;
                    }
                    Err(e) => tracing::warn!("{inference_topic}: {e}"),
                },
                Err(e) => tracing::warn!("{inference_topic}: read error: {e:?}"),
            },
            Some(item) = frames.next() => match item {
                Ok(sample) => match HandFrame::decode_cdr(&sample.into_value().0) {
                    Ok(m) if m.data.len() == layout.len() => {
                        state.frames += 1;
                        state.stamp_ns = m.header.stamp.sec.max(0) as u64 * 1_000_000_000
                            + m.header.stamp.nanosec as u64;
                        baseline.get_or_insert_with(|| m.data.clone());
                        frame = Some(m.data);
                        dirty = true;
                    }
                    Ok(m) => tracing::warn!(
                        "{frame_topic}: {} values, the layout has {}", m.data.len(), layout.len()
                    ),
                    Err(e) => tracing::warn!("{frame_topic}: {e}"),
                },
                Err(e) => tracing::warn!("{frame_topic}: read error: {e:?}"),
            },
            _ = tokio::time::sleep(Duration::from_millis(50)) => {}
        }
        let due = last_draw.is_none_or(|t| t.elapsed() >= opts.refresh);
        if dirty && due {
            let screen = render(
                layout,
                frame.as_deref(),
                baseline.as_deref(),
                &state,
                opts.colour,
            );
            if opts.colour {
                // Home and clear, then the screen.
                write!(out, "\x1b[H\x1b[2J{screen}").map_err(io)?;
            } else {
                writeln!(out, "{screen}").map_err(io)?;
            }
            out.flush().map_err(io)?;
            last_draw = Some(tokio::time::Instant::now());
            dirty = false;
            if state.inferences > 0 {
                shown += 1;
            }
        }
    }
    Ok(shown)
}
