//! `/diagnostics`: one status per period with the node's rates, counters, latencies and
//! clock, at OK, WARN or ERROR by thresholds the parameters set.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tactile_driver::DriverStats;
use tactile_layout::Layout;
use tactile_msgs::diagnostic_msgs::msg::{DiagnosticArray, DiagnosticStatus, KeyValue};
use tactile_msgs::std_msgs::msg::Header;

use super::inference::{lock, InferenceStats};
use crate::clock::RosClock;
use crate::config::NodeConfig;
use crate::dds;
use crate::security::{PeerAuthentication, Security};
use crate::stats::Summary;
use crate::{Result, RosError};

/// A positive, finite number of seconds from a parameter, else the reason.
pub(crate) fn seconds_parameter(name: &str, seconds: f64) -> Result<Duration> {
    Duration::try_from_secs_f64(seconds)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| RosError::parameter(name, seconds, "expected a positive number of seconds"))
}

/// The `/diagnostics` period from `diagnostics_period_s`, clamped to 0.05 s ..= 1 h; NaN
/// (which `clamp` keeps, and `Duration::from_secs_f64` panics on) is refused.
pub(crate) fn diagnostics_period(seconds: f64) -> Result<Duration> {
    if seconds.is_nan() {
        return Err(RosError::parameter(
            "diagnostics_period_s",
            seconds,
            "expected a number of seconds",
        ));
    }
    Ok(Duration::from_secs_f64(seconds.clamp(0.05, 3600.0)))
}

/// Finds patches whose values did not change at all over a period (a dead or stuck sensor:
/// a live uSkin patch always shows some noise).
pub(crate) struct StaleTracker {
    /// Frame indices of each patch's taxel values.
    indices: Vec<Vec<usize>>,
    prev: Vec<f32>,
    changed: Vec<bool>,
    frames: u64,
}

impl StaleTracker {
    pub(crate) fn new(layout: &Layout) -> StaleTracker {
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
    pub(crate) fn observe(&mut self, frame: &[f32]) {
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
    pub(crate) fn take_stale(&mut self) -> Vec<usize> {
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

/// What the diagnostics name: the node, its hardware, topics and models.
pub(crate) struct DiagnosticsNames {
    /// `<node>: inference`.
    pub(crate) name: String,
    pub(crate) hardware_id: String,
    pub(crate) tactile_topic: String,
    pub(crate) joint_topic: String,
    pub(crate) object_model: String,
    pub(crate) properties_model: String,
}

/// The diagnostics of the receive task: what it saw at the last period, to give rates and
/// news of this one.
pub(crate) struct Diagnostics {
    pub(crate) stale: StaleTracker,
    names: DiagnosticsNames,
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
    clock: Arc<RosClock>,
    /// What DDS Security the node's participant runs with, and the remote participants it
    /// has authenticated.
    security: Security,
    peers: Arc<PeerAuthentication>,
}

/// The counters at the end of a period, from the receive task and the inference thread.
pub(crate) struct PeriodCounts<'a> {
    pub(crate) stats: &'a DriverStats,
    pub(crate) queue_dropped: u64,
    pub(crate) published: u64,
    pub(crate) read_errors: u64,
}

/// What the inference thread reported over the period.
struct InferencePeriod {
    latency: Summary,
    inference_errors: u64,
    publish_errors: u64,
    scheduling: String,
    properties_answered: u64,
    grasp: Option<super::inference::GraspStatus>,
}

/// The period's news that decides the level.
struct PeriodNews<'a> {
    silent_s: f64,
    new_input: bool,
    budget_ms: Option<f64>,
    p99_ms: f64,
    latency_samples: usize,
    stale: &'a [&'a str],
    missing: &'a [&'a str],
    new_drops: bool,
    new_rejects: bool,
    frames: u64,
    published: u64,
}

impl Diagnostics {
    pub(crate) fn new(
        names: DiagnosticsNames,
        layout: &Layout,
        config: &NodeConfig,
        clock: Arc<RosClock>,
        (security, peers): (Security, Arc<PeerAuthentication>),
    ) -> Result<Diagnostics> {
        Ok(Diagnostics {
            stale: StaleTracker::new(layout),
            names,
            patch_names: layout.patches().iter().map(|p| p.name.clone()).collect(),
            last: Instant::now(),
            last_stats: DriverStats::new(layout),
            last_queue_dropped: 0,
            last_published: 0,
            last_input: Instant::now(),
            no_input_error: seconds_parameter(
                crate::config::DIAGNOSTICS_NO_INPUT_PARAMETER,
                config.diagnostics_no_input_error_s,
            )?,
            latency_budget_ms: config.diagnostics_latency_budget_ms,
            clock,
            security,
            peers,
        })
    }

    /// The period's status; then the next period starts.
    pub(crate) fn make(
        &mut self,
        counts: PeriodCounts<'_>,
        inference: &Mutex<InferenceStats>,
    ) -> DiagnosticArray {
        let now = Instant::now();
        let dt = now.duration_since(self.last).as_secs_f64().max(1e-9);
        let period = {
            let mut s = lock(inference);
            InferencePeriod {
                latency: s.latencies.take_period(),
                inference_errors: s.inference_errors,
                publish_errors: s.publish_errors,
                scheduling: s.scheduling.clone(),
                properties_answered: s.properties_answered,
                grasp: s.grasp,
            }
        };
        let stats = counts.stats;
        let mut values = Vec::new();
        self.counters(&mut values, &counts, &period, dt);
        let missing: Vec<&str> = stats
            .patch_missing
            .iter()
            .zip(&self.last_stats.patch_missing)
            .zip(&self.patch_names)
            .filter(|((a, b), _)| a > b)
            .map(|(_, n)| n.as_str())
            .collect();
        kv(&mut values, "patches_missing", missing.join(","));
        let stale: Vec<&str> = self
            .stale
            .take_stale()
            .into_iter()
            .filter_map(|p| self.patch_names.get(p).map(String::as_str))
            .collect();
        kv(&mut values, "patches_stale", stale.join(","));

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
        kv(&mut values, "clock", self.clock.describe().to_string());
        for (key, value) in self.security.diagnostics() {
            kv(&mut values, key, value);
        }
        let peers = self.peers.authenticated().to_string();
        kv(&mut values, "security_peers_authenticated", peers);
        kv(
            &mut values,
            "seconds_since_tactile_input",
            format!("{silent_s:.2}"),
        );
        kv(
            &mut values,
            "no_input_error_s",
            format!("{:.2}", self.no_input_error.as_secs_f64()),
        );
        kv(
            &mut values,
            "latency_budget_ms",
            budget_ms.map_or_else(String::new, |b| format!("{b:.3}")),
        );
        let news = PeriodNews {
            silent_s,
            new_input,
            budget_ms,
            p99_ms: period.latency.p99_ns as f64 / 1e6,
            latency_samples: period.latency.count,
            stale: &stale,
            missing: &missing,
            new_drops: stats.dropped_total() + counts.queue_dropped
                > self.last_stats.dropped_total() + self.last_queue_dropped,
            new_rejects: stats.rejected_total() > self.last_stats.rejected_total(),
            frames: stats.frames - self.last_stats.frames,
            published: counts.published - self.last_published,
        };
        let (level, message) = self.level(&news);
        let status = DiagnosticStatus {
            level,
            name: self.names.name.clone(),
            message,
            hardware_id: self.names.hardware_id.clone(),
            values,
        };
        self.last = now;
        self.last_stats = stats.clone();
        self.last_queue_dropped = counts.queue_dropped;
        self.last_published = counts.published;
        DiagnosticArray {
            header: Header {
                stamp: dds::ros_time(self.clock.now_ns()),
                frame_id: String::new(),
            },
            status: vec![status],
        }
    }

    /// The topics, rates, counters, latencies and models of the period.
    fn counters(
        &self,
        values: &mut Vec<KeyValue>,
        counts: &PeriodCounts<'_>,
        period: &InferencePeriod,
        dt: f64,
    ) {
        let stats = counts.stats;
        let rate = |now: u64, before: u64| format!("{:.1}", now.saturating_sub(before) as f64 / dt);
        kv(values, "tactile_topic", self.names.tactile_topic.clone());
        kv(values, "joint_topic", self.names.joint_topic.clone());
        let last = &self.last_stats;
        kv(
            values,
            "tactile_rate_hz",
            rate(stats.tactile_messages, last.tactile_messages),
        );
        kv(
            values,
            "joint_rate_hz",
            rate(stats.joint_messages, last.joint_messages),
        );
        kv(values, "frame_rate_hz", rate(stats.frames, last.frames));
        kv(
            values,
            "tactile_messages",
            stats.tactile_messages.to_string(),
        );
        kv(values, "joint_messages", stats.joint_messages.to_string());
        kv(values, "frames_made", stats.frames.to_string());
        kv(values, "frames_published", counts.published.to_string());
        let mut dropped_total = counts.queue_dropped;
        for (k, v) in &stats.dropped() {
            kv(values, &format!("dropped.{k}"), v.to_string());
            dropped_total += v;
        }
        kv(
            values,
            "dropped.queue_full",
            counts.queue_dropped.to_string(),
        );
        kv(values, "dropped_total", dropped_total.to_string());
        for (k, v) in &stats.rejected() {
            kv(values, &format!("decode_errors.{k}"), v.to_string());
        }
        let rejected_total = stats.rejected_total();
        kv(values, "decode_errors_total", rejected_total.to_string());
        kv(values, "dds_read_errors", counts.read_errors.to_string());
        kv(
            values,
            "inference_errors",
            period.inference_errors.to_string(),
        );
        kv(values, "publish_errors", period.publish_errors.to_string());
        let out_of_range = stats.joints_out_of_range;
        kv(values, "joints_out_of_range", out_of_range.to_string());
        let ms = |ns: u64| format!("{:.3}", ns as f64 / 1e6);
        let lat = &period.latency;
        kv(values, "latency_samples", lat.count.to_string());
        kv(values, "latency_p50_ms", ms(lat.p50_ns));
        kv(values, "latency_p99_ms", ms(lat.p99_ns));
        kv(values, "latency_max_ms", ms(lat.max_ns));
        kv(values, "inference_scheduling", period.scheduling.clone());
        kv(values, "object_model", self.names.object_model.clone());
        kv(
            values,
            "properties_model",
            self.names.properties_model.clone(),
        );
        kv(
            values,
            "properties_answered",
            period.properties_answered.to_string(),
        );
        if let Some(g) = period.grasp {
            kv(
                values,
                "properties_grasp_phase",
                g.phase.as_str().to_string(),
            );
            kv(values, "properties_grasps", g.grasps.to_string());
            kv(
                values,
                "properties_estimate_frames",
                g.estimate_frames.to_string(),
            );
            kv(
                values,
                "properties_answer_after_s",
                g.answer_after_s.to_string(),
            );
        }
    }

    /// The level (0 OK, 1 WARN, 2 ERROR) and the message of the period: ERROR when input
    /// has been missing for `no_input_error` or the latency p99 is over the budget, WARN for
    /// any other news worth a look.
    fn level(&self, news: &PeriodNews<'_>) -> (u8, String) {
        let topic = &self.names.tactile_topic;
        let over_budget = news
            .budget_ms
            .filter(|&b| news.latency_samples > 0 && news.p99_ms > b);
        if news.silent_s >= self.no_input_error.as_secs_f64() {
            let s = news.silent_s;
            (2, format!("no tactile input on {topic} for {s:.1} s"))
        } else if let Some(budget) = over_budget {
            let p99 = news.p99_ms;
            let message = format!("latency p99 {p99:.2} ms over the budget of {budget:.2} ms");
            (2, message)
        } else if let Security::Unsecured { reason, .. } = &self.security {
            (
                1,
                format!("DDS security asked for, running unsecured: {reason}"),
            )
        } else if !news.new_input {
            (1, format!("no tactile input on {topic}"))
        } else if !news.stale.is_empty() {
            let stale = news.stale.join(",");
            (1, format!("patches unchanged for a period: {stale}"))
        } else if news.new_rejects || news.new_drops || !news.missing.is_empty() {
            let (frames, published) = (news.frames, news.published);
            let message = format!(
                "frames dropped or messages refused ({frames} frames, {published} published)"
            );
            (1, message)
        } else {
            (0, "ok".to_string())
        }
    }
}

fn kv(values: &mut Vec<KeyValue>, key: &str, value: String) {
    values.push(KeyValue {
        key: key.to_string(),
        value,
    });
}
