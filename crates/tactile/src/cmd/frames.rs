use std::io::{BufWriter, Write};
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use tactile_bag::Bag;
use tactile_dataset::frames::{Event, HandMessages, HandTopics};
use tactile_driver::{
    Driver, DriverConfig, DriverStats, HandFrame, Input, MissingPatchPolicy, UnknownJointPolicy,
};

use super::LayoutArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A bag folder (with metadata.yaml) or a single .mcap / .db3 file.
    bag: PathBuf,
    #[command(flatten)]
    layout: LayoutArgs,
    /// Tactile topic (default: the preset's, /xServTopic).
    #[arg(long)]
    tactile_topic: Option<String>,
    /// Joint-state topic (default: the preset's).
    #[arg(long)]
    joint_topic: Option<String>,
    /// Pair a tactile message only with a joint state at most this far away in time.
    #[arg(long, default_value_t = 50.0)]
    max_joint_age_ms: f64,
    /// What a frame with a missing patch does: drop it, or zero-fill the patch.
    #[arg(long, value_enum, default_value = "drop")]
    missing_patch: MissingPatchArg,
    /// What a joint state with joints the preset lacks does: reject it, or ignore them.
    #[arg(long, value_enum, default_value = "reject")]
    unknown_joints: UnknownJointsArg,
    /// Decode and count only; print no frames (for timing the decoder).
    #[arg(long)]
    count_only: bool,
    /// Taxel calibration: `raw` (default: the layout's raw / 65535) or `tare` (each taxel
    /// axis's offset from the first quiet window subtracted, as the bundled models see
    /// frames; frames before it are dropped as `uncalibrated`).
    #[arg(long, default_value = "raw", value_parser = super::parse_calibration)]
    calibration: tactile_driver::CalibrationMode,
    /// With `--calibration tare`: the hand's taxel response, applied after the tare.
    #[command(flatten)]
    response: super::rig::TaxelResponseArgs,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum MissingPatchArg {
    Drop,
    ZeroFill,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum UnknownJointsArg {
    Reject,
    Ignore,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let (layout, preset) = args.layout.load()?;
    let tactile_topic = args
        .tactile_topic
        .clone()
        .unwrap_or_else(|| preset.tactile_topic.clone());
    let joint_topic = args
        .joint_topic
        .clone()
        .unwrap_or_else(|| preset.joint_topic.clone());
    let bag = Bag::open(&args.bag).with_context(|| format!("bag {}", args.bag.display()))?;
    // Read and decompressed on a second thread while this one decodes.
    let bag = Arc::new(bag);
    let topic_names = || {
        bag.topics()
            .iter()
            .map(|t| t.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let Some(tactile) = bag.topic_index(&tactile_topic) else {
        bail!(
            "bag {} has no topic {tactile_topic} (it has: {}); choose one with --tactile-topic",
            args.bag.display(),
            topic_names()
        );
    };
    let joints = bag.topic_index(&joint_topic);
    HandTopics { tactile, joints }
        .check_types(&bag)
        .with_context(|| format!("bag {}", args.bag.display()))?;
    if joints.is_none() {
        tracing::warn!(
            "bag {} has no topic {joint_topic}: every frame will be dropped (no joint state)",
            args.bag.display()
        );
    }
    if !(args.max_joint_age_ms.is_finite() && args.max_joint_age_ms >= 0.0) {
        bail!("--max-joint-age-ms must be a non-negative number");
    }
    let config = DriverConfig {
        max_joint_age_ns: (args.max_joint_age_ms * 1e6) as u64,
        missing_patch: match args.missing_patch {
            MissingPatchArg::Drop => MissingPatchPolicy::Drop,
            MissingPatchArg::ZeroFill => MissingPatchPolicy::ZeroFill,
        },
        unknown_joints: match args.unknown_joints {
            UnknownJointsArg::Reject => UnknownJointPolicy::Reject,
            UnknownJointsArg::Ignore => UnknownJointPolicy::Ignore,
        },
        calibration: tactile_driver::CalibrationConfig::new(args.calibration),
        response: args.response.load()?,
        ..DriverConfig::default()
    };
    let mut driver = Driver::new(layout.clone(), &preset, config)?;

    let started = Instant::now();
    let mut out = BufWriter::with_capacity(1 << 16, std::io::stdout().lock());
    let mut frame = HandFrame::zeros(&layout);
    let mut line = Vec::with_capacity(16 * 1024);
    let messages = HandMessages::ahead(&bag, HandTopics { tactile, joints })?;
    let read = messages.drive(&mut driver, &mut frame, |event| match event {
        Event::Frame(_) if args.count_only => ControlFlow::Continue(()),
        Event::Frame(frame) => {
            write_frame_json(&mut line, frame);
            match out.write_all(&line) {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => ControlFlow::Break(e),
            }
        }
        Event::Refused { stamp_ns, error } => {
            tracing::debug!(stamp_ns, "{error}");
            ControlFlow::Continue(())
        }
    });
    let read_error = match read {
        Ok(Some(e)) => return broken_pipe_or(e),
        Ok(None) => None,
        Err(e) => Some(e),
    };
    if let Err(e) = out.flush() {
        return broken_pipe_or(e);
    }
    let elapsed = started.elapsed().as_secs_f64();
    eprint!("{}", summary(driver.stats(), Some(elapsed)));
    if let Some(e) = read_error {
        return Err(anyhow::Error::new(e).context(format!("bag {}", args.bag.display())));
    }
    Ok(ExitCode::SUCCESS)
}

fn broken_pipe_or(e: std::io::Error) -> Result<ExitCode> {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        Ok(ExitCode::SUCCESS)
    } else {
        Err(e.into())
    }
}

/// `{"stamp_ns": N, "frame": [v0, v1, ...]}` and a newline, into `line`.
fn write_frame_json(line: &mut Vec<u8>, frame: &HandFrame) {
    let mut num = ryu::Buffer::new();
    line.clear();
    line.extend_from_slice(b"{\"stamp_ns\":");
    // Writing into a Vec cannot fail.
    let _ = write!(line, "{}", frame.stamp_ns);
    line.extend_from_slice(b",\"frame\":[");
    for (i, v) in frame.data.iter().enumerate() {
        if i > 0 {
            line.push(b',');
        }
        if *v == 0.0 {
            line.push(b'0');
        } else if v.is_finite() {
            line.extend_from_slice(num.format_finite(*v).as_bytes());
        } else {
            line.extend_from_slice(b"null");
        }
    }
    line.extend_from_slice(b"]}\n");
}

/// The stderr summary: frames made, messages rejected by reason, frames dropped by reason,
/// and the decode rate when the time taken is given.
pub fn summary(stats: &DriverStats, elapsed_s: Option<f64>) -> String {
    let fmt = |m: std::collections::BTreeMap<&'static str, u64>| {
        if m.is_empty() {
            "none".to_string()
        } else {
            m.iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let timing = match elapsed_s {
        Some(e) => {
            let rate = if e > 0.0 {
                stats.frames as f64 / e
            } else {
                0.0
            };
            format!(" in {e:.3} s ({rate:.0} frames/s)")
        }
        None => String::new(),
    };
    format!(
        "frames: {} made from {} {} and {} {} messages{}\n\
         rejected: {} ({})\n\
         dropped: {} ({})\n\
         joints out of range: {}\n",
        stats.frames,
        stats.tactile_messages,
        Input::Tactile,
        stats.joint_messages,
        Input::Joints,
        timing,
        stats.rejected_total(),
        fmt(stats.rejected()),
        stats.dropped_total(),
        fmt(stats.dropped()),
        stats.joints_out_of_range,
    )
}
