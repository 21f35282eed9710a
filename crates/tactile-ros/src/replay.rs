//! `tactile replay BAG`: a rosbag2 bag onto its recorded topics, raw CDR untouched.
//!
//! Message `i` is sent at `start + (log_time_i - first_log_time) / rate` on the monotonic
//! clock: each send time comes from the schedule, never from the previous send, so timing
//! errors do not add up over a long bag. The report gives the achieved rate (bag time over
//! wall time) and the lateness of the sends against the schedule.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use ros2_client::dds::rustdds::{DomainParticipant, QosPolicies};
use tactile_bag::Bag;
use tactile_msgs::rosgraph_msgs::msg::Clock;
use tactile_msgs::{cdr::Endian, RosMessage};

use crate::dds::{self, DdsOptions, RawCdr, RawWriter, Shutdown};
use crate::stats::Summary;
use crate::{Result, RosError};

/// Options of [`replay`].
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// Speed factor; 0 plays as fast as possible.
    pub rate: f64,
    /// Start again at the end, until shutdown.
    pub loop_playback: bool,
    /// Topics to play (empty: all).
    pub topics: Vec<String>,
    /// Skip this much bag time from the start.
    pub start_offset: Duration,
    /// Publish `/clock` (rosgraph_msgs/Clock) with the bag time, before each message and at
    /// least every `clock_period`.
    pub clock: bool,
    pub clock_period: Duration,
    /// Before playing, wait until this many subscriptions are matched (summed over the
    /// played topics), then `settle`.
    pub wait_for_subscribers: usize,
    pub wait_timeout: Duration,
    /// After matching, the time for the peers to match back (volatile durability: a sample
    /// sent before is lost to them). A secured participant takes at least
    /// [`SECURED_SETTLE`].
    pub settle: Duration,
    /// Topic remapping (bag topic -> published topic).
    pub remap: BTreeMap<String, String>,
    pub dds: DdsOptions,
    /// Writer history depth.
    pub depth: usize,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions {
            rate: 1.0,
            loop_playback: false,
            topics: Vec::new(),
            start_offset: Duration::ZERO,
            clock: false,
            clock_period: Duration::from_millis(25),
            wait_for_subscribers: 0,
            wait_timeout: Duration::from_secs(30),
            settle: Duration::from_millis(300),
            remap: BTreeMap::new(),
            dds: DdsOptions::default(),
            depth: 1000,
        }
    }
}

/// What a replay did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplayReport {
    pub messages: u64,
    pub per_topic: BTreeMap<String, u64>,
    pub loops: u64,
    /// Bag time covered, seconds.
    pub bag_seconds: f64,
    /// Wall time of the playing (after waiting for subscribers), seconds.
    pub wall_seconds: f64,
    /// Bag seconds per wall second.
    pub achieved_rate: f64,
    /// Lateness of the sends against the schedule.
    pub lateness: Summary,
    pub mean_lateness_ns: u64,
    pub skipped_topics: Vec<String>,
}

/// Plays `bag` until its end (or forever with `loop_playback`) or `shutdown`. Blocking: call
/// it from a thread of its own (or `spawn_blocking`).
pub fn replay(bag: &Path, opts: &ReplayOptions, shutdown: &Shutdown) -> Result<ReplayReport> {
    let (dp, security) = dds::secured_participant(&opts.dds)?;
    let opts = opts.clone().settled_for(&security);
    replay_on(&dp, &mut ReplayWriters::default(), bag, &opts, shutdown)
}

/// The settle time of a secured participant: after a writer has matched, RustDDS 0.15.1
/// still exchanges the endpoints' crypto tokens, and a sample sent before they are in is
/// lost to a best-effort reader (measured: the first 16 of 577 messages of the demo with
/// the 300 ms of an unsecured replay).
pub const SECURED_SETTLE: Duration = Duration::from_millis(1500);

impl ReplayOptions {
    /// `self`, its settle time at least [`SECURED_SETTLE`] when `security` is on.
    pub fn settled_for(mut self, security: &crate::security::Security) -> ReplayOptions {
        if security.is_enabled() {
            self.settle = self.settle.max(SECURED_SETTLE);
        }
        self
    }
}

/// The writers of the topics played so far, kept from one bag to the next by a caller that
/// replays several bags on one participant. The same writers then serve every bag: peers
/// see no writer leave and another come per bag (with DDS Security, RustDDS 0.15.1 does not
/// deliver the samples of a writer that replaces a deleted one of the same participant and
/// topic when metadata protection is on; docs/security.md).
#[derive(Default)]
pub struct ReplayWriters {
    writers: Vec<RawWriter>,
}

impl ReplayWriters {
    /// The index of the writer of `name` with `type_name`, made on `dp` when there is none.
    fn writer(
        &mut self,
        dp: &DomainParticipant,
        name: &str,
        type_name: &str,
        qos: &QosPolicies,
    ) -> Result<usize> {
        if let Some(i) = self
            .writers
            .iter()
            .position(|w| w.ros_topic == name && w.ros_type == type_name)
        {
            return Ok(i);
        }
        self.writers.push(RawWriter::new(dp, name, type_name, qos)?);
        Ok(self.writers.len() - 1)
    }
}

/// [`replay`] on an existing participant (`opts.dds` is not used) with the writers of
/// `writers`: several bags in a row then need no new discovery.
pub fn replay_on(
    dp: &DomainParticipant,
    writers: &mut ReplayWriters,
    bag: &Path,
    opts: &ReplayOptions,
    shutdown: &Shutdown,
) -> Result<ReplayReport> {
    // Read and decompressed ahead on a thread of its own, so file reads and zstd do not
    // delay the publishing schedule.
    let bag = std::sync::Arc::new(Bag::open(bag)?);
    let mut report = ReplayReport::default();
    let (by_topic, selected) = open_writers(dp, writers, &bag, opts, &mut report)?;
    let writers = &mut writers.writers;
    let mut clock = if opts.clock {
        Some(RawWriter::new(
            dp,
            "/clock",
            Clock::TYPE_NAME,
            &dds::writer_qos(10),
        )?)
    } else {
        None
    };
    if !wait_for_subscribers(writers, &by_topic, opts, shutdown)? {
        return Ok(report);
    }

    let first = bag.start_time_ns().unwrap_or(0);
    let offset = u64::try_from(opts.start_offset.as_nanos()).unwrap_or(u64::MAX);
    let mut lateness = Vec::new();
    let started = Instant::now();
    let mut bag_ns_total = 0u64;
    // Each loop restarts the schedule where the previous one ended.
    let mut loop_start = started;
    'outer: loop {
        let mut last_rel = 0u64;
        let mut next_clock = Instant::now();
        let mut messages = bag.read_ahead(Some(&selected))?;
        while let Some(msg) = messages.next_message() {
            let msg = msg?;
            let rel = msg.log_time_ns.saturating_sub(first);
            if rel < offset {
                continue;
            }
            let rel = rel - offset;
            let due = if opts.rate > 0.0 {
                loop_start + Duration::from_nanos((rel as f64 / opts.rate) as u64)
            } else {
                Instant::now()
            };
            // Keep /clock ticking through gaps.
            if let Some(c) = clock.as_mut() {
                while opts.rate > 0.0 && next_clock < due {
                    if shutdown.sleep_until(next_clock) {
                        break 'outer;
                    }
                    let el = next_clock.duration_since(loop_start).as_nanos() as f64 * opts.rate;
                    publish_clock(c, clock_stamp(first, offset, el))?;
                    next_clock += opts.clock_period;
                }
            }
            if shutdown.sleep_until(due) {
                break 'outer;
            }
            let now = Instant::now();
            lateness.push(now.saturating_duration_since(due).as_nanos() as u64);
            if let Some(c) = clock.as_mut() {
                publish_clock(c, msg.log_time_ns)?;
            }
            let Some(w) = by_topic
                .get(msg.topic)
                .copied()
                .flatten()
                .and_then(|i| writers.get_mut(i))
            else {
                continue;
            };
            w.write(RawCdr(msg.data.to_vec()))?;
            report.messages += 1;
            *report.per_topic.entry(w.ros_topic.clone()).or_default() += 1;
            last_rel = rel;
        }
        report.loops += 1;
        bag_ns_total = bag_ns_total.saturating_add(last_rel);
        if !opts.loop_playback || shutdown.is_set() {
            break;
        }
        loop_start = Instant::now();
    }
    finish(&mut report, started, bag_ns_total, lateness);
    // Reliable writers: give late acknowledgements a moment before the participant goes.
    shutdown.sleep_until(Instant::now() + Duration::from_millis(200));
    Ok(report)
}

/// Per topic of the bag, the index of its writer in `cache` (`None` for topics not played,
/// and for a topic whose writer could not be made: reported as skipped), and the indices of
/// the played topics.
fn open_writers(
    dp: &DomainParticipant,
    cache: &mut ReplayWriters,
    bag: &Bag,
    opts: &ReplayOptions,
    report: &mut ReplayReport,
) -> Result<(Vec<Option<usize>>, Vec<usize>)> {
    for t in &opts.topics {
        if bag.topic_index(t).is_none() {
            return Err(RosError::TopicNotInBag { topic: t.clone() });
        }
    }
    let qos = dds::writer_qos(opts.depth);
    let mut writers: Vec<Option<usize>> = Vec::new();
    let mut selected = Vec::new();
    for (i, t) in bag.topics().iter().enumerate() {
        let wanted = opts.topics.is_empty() || opts.topics.contains(&t.name);
        if !wanted {
            writers.push(None);
            continue;
        }
        let name = opts
            .remap
            .get(&t.name)
            .cloned()
            .unwrap_or_else(|| t.name.clone());
        match cache.writer(dp, &name, &t.type_name, &qos) {
            Ok(w) => {
                writers.push(Some(w));
                selected.push(i);
            }
            Err(e) => {
                tracing::warn!("{}: not played: {e}", t.name);
                report.skipped_topics.push(t.name.clone());
                writers.push(None);
            }
        }
    }
    Ok((writers, selected))
}

/// Until `opts.wait_for_subscribers` subscriptions (summed over the writers) have matched,
/// then 300 ms to settle; false when `shutdown` came first.
fn wait_for_subscribers(
    writers: &mut [RawWriter],
    by_topic: &[Option<usize>],
    opts: &ReplayOptions,
    shutdown: &Shutdown,
) -> Result<bool> {
    if opts.wait_for_subscribers == 0 {
        return Ok(true);
    }
    let deadline = Instant::now()
        .checked_add(opts.wait_timeout)
        .ok_or_else(|| {
            RosError::parameter(
                "wait_timeout",
                format!("{:?}", opts.wait_timeout),
                "too long",
            )
        })?;
    loop {
        let matched: usize = by_topic
            .iter()
            .flatten()
            .filter_map(|&i| writers.get_mut(i).map(|w| w.matched()))
            .sum();
        if matched >= opts.wait_for_subscribers {
            break;
        }
        if Instant::now() >= deadline {
            return Err(RosError::Timeout {
                what: format!(
                    "waiting for {} subscriber(s), {matched} matched",
                    opts.wait_for_subscribers
                ),
                seconds: opts.wait_timeout.as_secs_f64(),
            });
        }
        if shutdown.sleep_until(Instant::now() + Duration::from_millis(20)) {
            return Ok(false);
        }
    }
    // The peer may not have matched back yet (volatile durability): settle.
    shutdown.sleep_until(Instant::now() + opts.settle);
    Ok(true)
}

/// The report's rates and lateness from the playback's totals.
fn finish(report: &mut ReplayReport, started: Instant, bag_ns_total: u64, mut lateness: Vec<u64>) {
    let wall = started.elapsed().as_secs_f64();
    report.bag_seconds = bag_ns_total as f64 / 1e9;
    report.wall_seconds = wall;
    report.achieved_rate = if wall > 0.0 {
        report.bag_seconds / wall
    } else {
        0.0
    };
    report.mean_lateness_ns = if lateness.is_empty() {
        0
    } else {
        (lateness.iter().map(|&v| v as u128).sum::<u128>() / lateness.len() as u128) as u64
    };
    report.lateness = Summary::of(&mut lateness);
}

/// The `/clock` time `el` bag nanoseconds after the (offset) start; log times come from the
/// bag, so the sum saturates rather than overflows.
fn clock_stamp(first: u64, offset: u64, el: f64) -> u64 {
    first.saturating_add(offset).saturating_add(el as u64)
}

fn publish_clock(w: &mut RawWriter, ns: u64) -> Result<()> {
    let msg = Clock {
        clock: dds::ros_time(ns),
    };
    w.write(RawCdr(msg.encode_cdr(Endian::Little)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_stamp_saturates() {
        // A metadata.yaml may give a starting time near u64::MAX.
        assert_eq!(clock_stamp(u64::MAX - 5, 10, 1e3), u64::MAX);
        assert_eq!(clock_stamp(1, 2, f64::INFINITY), u64::MAX);
        assert_eq!(clock_stamp(100, 20, 3.0), 123);
    }
}
