//! Decode plus pairing: frames/s from a bag file and from its messages in memory (what the
//! daemon does per message), with allocations per frame; and the simulated bags the benches
//! run on when given none.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde_json::{json, Value};
use tactile_bag::Bag;
use tactile_dataset::frames::{HandMessages, HandTopics};
use tactile_dataset::Task;
use tactile_driver::{Driver, DriverConfig, HandFrame};
use tactile_layout::{Layout, Preset};

use crate::stats::median;
use crate::{BenchError, Result};
use tactile_alloc::allocations;

/// A bag's message in log order: (tactile?, log time, CDR).
type Message = (bool, u64, Vec<u8>);

/// A one-trial bag of `steps` tactile messages in `dir`.
pub fn simulate_bag(
    layout: &Arc<Layout>,
    preset: &Preset,
    task: Task,
    steps: usize,
    dir: &Path,
) -> Result<PathBuf> {
    let out = dir.join("sim");
    let mut opts = tactile_sim::SimOptions::new(task, layout.clone(), preset.clone());
    opts.trials_per_object = Some(1);
    opts.objects = Some(vec![match task {
        Task::Object => "baseball".to_string(),
        Task::Properties => tactile_sim::object_names(task)
            .into_iter()
            .next()
            .ok_or(BenchError::NoPropertiesObject)?,
    }]);
    opts.steps = Some(steps);
    tactile_sim::simulate(&out, &opts, &|_| {})?;
    let bag = std::fs::read_dir(&out)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.is_dir() || p.extension().is_some_and(|e| e == "mcap"))
        .ok_or(BenchError::NoSimulatedBag)?;
    Ok(bag)
}

/// Decode plus pairing of `bag`, median of `rounds`: from the file (the loop of
/// `tactile frames --count-only`: bag reading and decompression included) and from the
/// messages held in memory (the driver alone, as the daemon runs it per DDS sample), with
/// the heap allocations per frame of the in-memory loop (each round runs a fresh driver, so
/// they include its first messages sizing its buffers: a few dozen per round).
pub fn decode_figures(
    bag: &Path,
    layout: &Arc<Layout>,
    preset: &Preset,
    config: DriverConfig,
    rounds: usize,
) -> Result<Value> {
    let mut from_file = Vec::new();
    let mut frames_made = 0;
    for _ in 0..rounds.max(1) {
        let (n, secs) = decode_count(bag, layout, preset, &config)?;
        frames_made = n;
        from_file.push(n as f64 / secs);
    }
    let messages = bag_messages(bag, preset)?;
    let mut in_memory = Vec::new();
    let mut allocs_per_frame = 0.0;
    // One untimed round first: the driver's buffers grow to the messages' sizes.
    decode_messages(&messages, layout, preset, &config)?;
    for _ in 0..rounds.max(1) {
        let (n, secs, allocs) = decode_messages(&messages, layout, preset, &config)?;
        in_memory.push(n as f64 / secs);
        allocs_per_frame = allocs as f64 / n.max(1) as f64;
    }
    let joints = messages.iter().filter(|m| !m.0).count();
    Ok(json!({
        "bag": bag.display().to_string(),
        "frames": frames_made,
        "tactile_messages": messages.len() - joints,
        "joint_messages": joints,
        "rounds": rounds.max(1),
        "calibration": config.calibration.mode.as_str(),
        "taxel_response": config.response.as_ref().map(|r| r.hand.clone()),
        "frames_per_s_median": median(&mut from_file),
        "in_memory_frames_per_s_median": median(&mut in_memory),
        "in_memory_allocations_per_frame": allocs_per_frame,
    }))
}

/// What `tactile bench decode` prints of [`decode_figures`]' `r`.
pub fn decode_text(r: &Value) -> String {
    format!(
        "decode + pairing of {} ({} frames from {} tactile and {} joint messages), median of {}:\n\
         \x20 from the bag file: {:.0} frames/s\n\
         \x20 from memory:       {:.0} frames/s, {:.2} allocations per frame",
        r["bag"].as_str().unwrap_or(""),
        r["frames"],
        r["tactile_messages"],
        r["joint_messages"],
        r["rounds"],
        r["frames_per_s_median"].as_f64().unwrap_or(0.0),
        r["in_memory_frames_per_s_median"].as_f64().unwrap_or(0.0),
        r["in_memory_allocations_per_frame"].as_f64().unwrap_or(0.0),
    )
}

/// `bag` opened, its tactile topic's index, and the topics the driver reads (tactile, then
/// joints if the bag has them).
/// Opens `bag` and finds the preset's hand topics, checked against the types the driver
/// decodes.
pub(crate) fn open_inputs(bag: &Path, preset: &Preset) -> Result<(Bag, usize, Vec<usize>)> {
    let b = Bag::open(bag).map_err(|source| BenchError::OpenBag {
        path: bag.to_path_buf(),
        source,
    })?;
    let tactile = b
        .topic_index(&preset.tactile_topic)
        .ok_or_else(|| BenchError::NoTopic {
            path: bag.to_path_buf(),
            topic: preset.tactile_topic.clone(),
        })?;
    let joints = b.topic_index(&preset.joint_topic);
    HandTopics { tactile, joints }
        .check_types(&b)
        .map_err(|source| BenchError::TopicType {
            path: bag.to_path_buf(),
            source,
        })?;
    let wanted = std::iter::once(tactile).chain(joints).collect();
    Ok((b, tactile, wanted))
}

/// The tactile (`true`) and joint messages of `bag` in log order.
fn bag_messages(bag: &Path, preset: &Preset) -> Result<Vec<Message>> {
    let (b, tactile, wanted) = open_inputs(bag, preset)?;
    let mut out = Vec::new();
    for msg in b.messages_filtered(&wanted)? {
        let msg = msg?;
        out.push((msg.topic == tactile, msg.log_time_ns, msg.data));
    }
    Ok(out)
}

/// Frames made from messages in memory, the seconds it took and the heap allocations made.
fn decode_messages(
    messages: &[Message],
    layout: &Arc<Layout>,
    preset: &Preset,
    config: &DriverConfig,
) -> Result<(u64, f64, u64)> {
    let mut driver = Driver::new(layout.clone(), preset, config.clone())?;
    let mut frame = HandFrame::zeros(layout);
    let before = allocations();
    let t = Instant::now();
    for (tactile, stamp, data) in messages {
        if *tactile {
            let _ = driver.on_tactile_into(*stamp, data, &mut frame);
        } else {
            let _ = driver.on_joint_state(*stamp, data);
        }
    }
    let secs = t.elapsed().as_secs_f64();
    Ok((driver.stats().frames, secs, allocations() - before))
}

/// Frames made from `bag` and the seconds it took: the loop of `tactile frames --count-only`
/// ([`HandMessages::drive`], read ahead).
fn decode_count(
    bag: &Path,
    layout: &Arc<Layout>,
    preset: &Preset,
    config: &DriverConfig,
) -> Result<(u64, f64)> {
    let (b, tactile, wanted) = open_inputs(bag, preset)?;
    let joints = wanted.get(1).copied();
    let b = Arc::new(b);
    let mut driver = Driver::new(layout.clone(), preset, config.clone())?;
    let mut frame = HandFrame::zeros(layout);
    let t = Instant::now();
    HandMessages::ahead(&b, HandTopics { tactile, joints })?.drive(
        &mut driver,
        &mut frame,
        |_| ControlFlow::<()>::Continue(()),
    )?;
    Ok((driver.stats().frames, t.elapsed().as_secs_f64()))
}
