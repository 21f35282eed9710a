pub mod bag;
pub mod bench;
pub mod compare;
pub mod dataset;
pub mod demo;
pub mod echo;
pub mod frames;
pub mod layout;
pub mod logging;
pub mod model;
pub mod progress;
pub mod record;
pub mod replay;
pub mod rig;
pub mod run;
pub mod sim;
pub mod view;
pub mod viz;

use std::path::Path;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use tactile_dataset::{Dataset, Protocol, SplitChoice};
use tactile_layout::{Layout, Preset};

/// `--layout` and `--preset`, shared by every command that makes frames.
#[derive(Debug, Clone, clap::Args)]
pub struct LayoutArgs {
    /// Layout: a built-in name (allegro-uskin) or a path to a layout TOML file.
    #[arg(long, default_value = tactile_layout::DEFAULT_LAYOUT)]
    pub layout: String,
    /// Joint-name and topic preset of the layout (allegro-ros2, allegro-legacy).
    #[arg(long, default_value = tactile_layout::DEFAULT_PRESET)]
    pub preset: String,
}

/// A bag of a hand's messages, opened, with the preset's tactile topic (which it must have)
/// and joint topic (if it has one), their types checked against what the driver decodes.
pub fn open_hand_bag(
    path: &Path,
    preset: &Preset,
) -> Result<(tactile_bag::Bag, tactile_dataset::frames::HandTopics)> {
    let bag = tactile_bag::Bag::open(path).with_context(|| format!("bag {}", path.display()))?;
    let tactile = bag.topic_index(&preset.tactile_topic).with_context(|| {
        format!(
            "bag {} has no topic {}",
            path.display(),
            preset.tactile_topic
        )
    })?;
    let topics = tactile_dataset::frames::HandTopics {
        tactile,
        joints: bag.topic_index(&preset.joint_topic),
    };
    topics
        .check_types(&bag)
        .with_context(|| format!("bag {}", path.display()))?;
    Ok((bag, topics))
}

/// "a" or "an" before `word`.
pub fn article(word: &str) -> &'static str {
    match word.chars().next() {
        Some('a' | 'e' | 'i' | 'o' | 'u') => "an",
        _ => "a",
    }
}

/// A model and a dataset of the same task: the check of every command that takes both.
pub fn check_task(
    model_path: &Path,
    model: &tactile_model::Model,
    data_path: &Path,
    data: &Dataset,
) -> Result<()> {
    if data.task != model.task() {
        let (m, d) = (model.task().as_str(), data.task.as_str());
        bail!(
            "{} is {} {m} model, {} {} {d} dataset: give a {m} dataset or a {d} model",
            model_path.display(),
            article(m),
            data_path.display(),
            article(d),
        );
    }
    Ok(())
}

/// A count a flag sets (epochs, trials, samples, rounds, threads): a whole number, at least 1.
pub fn count(s: &str) -> std::result::Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(_) => Err(format!("{s:?} is not a whole number (at least 1)")),
    }
}

/// The largest learning rate taken: Adam's steps past it only diverge.
pub const MAX_LEARNING_RATE: f64 = 1.0;

/// `--lr`: a finite step size in (0, 1].
pub fn learning_rate(s: &str) -> std::result::Result<f64, String> {
    let lr: f64 = s
        .parse()
        .map_err(|_| format!("{s:?} is not a number (a learning rate such as 1e-4)"))?;
    if lr.is_finite() && lr > 0.0 && lr <= MAX_LEARNING_RATE {
        Ok(lr)
    } else {
        Err(format!(
            "{s}: a learning rate is a number greater than 0 and at most {MAX_LEARNING_RATE} (the paper's is 1e-4)"
        ))
    }
}

/// Parses `--calibration`: raw or tare.
pub fn parse_calibration(s: &str) -> std::result::Result<tactile_driver::CalibrationMode, String> {
    tactile_driver::CalibrationMode::parse(s)
        .ok_or_else(|| format!("{s:?} is not a calibration: tare or raw"))
}

pub fn parse_input(s: &str) -> std::result::Result<tactile_core::InputMode, String> {
    tactile_core::InputMode::parse(s)
        .ok_or_else(|| format!("{s:?} is not an input: frame or grasp-relative"))
}

/// A number of seconds, 0 or more (e.g. `--answer-after`).
pub fn seconds(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{s:?} is not a number of seconds (0 or more)")),
    }
}

impl LayoutArgs {
    pub fn load(&self) -> Result<(Arc<Layout>, Preset)> {
        let layout = Layout::load(&self.layout)?;
        let preset = layout.preset(&self.preset)?.clone();
        Ok((Arc::new(layout), preset))
    }
}

/// `--protocol trial|paper`.
pub fn parse_protocol(s: &str) -> std::result::Result<Protocol, String> {
    Protocol::parse(s).ok_or_else(|| format!("{s:?}: expected trial or paper"))
}

/// The train / held-out pair a command uses when no split is named: `protocol`'s (held-out
/// whole trials by default; `transfer`: for a model fine-tuned by transfer), or the paper's
/// for a dataset without them, with a warning line on stderr.
pub fn default_splits(data: &Dataset, protocol: Protocol, transfer: bool) -> SplitChoice {
    let choice = data.default_splits(protocol, transfer);
    if let Some(why) = &choice.fallback {
        eprintln!("tactile: warning: {why}");
    }
    choice
}

/// The split a command evaluates on, and its samples: `given` (a name the user gave, which
/// must be one of the dataset's splits) or the default held-out split ([`default_splits`]).
pub fn heldout_split(
    data: &Dataset,
    path: &Path,
    given: Option<&str>,
    protocol: Protocol,
    transfer: bool,
) -> Result<(String, Vec<usize>)> {
    let name = match given {
        Some(n) => n.to_string(),
        None => default_splits(data, protocol, transfer)
            .heldout
            .name()
            .to_string(),
    };
    let idx = data
        .split(&name)
        .with_context(|| path.display().to_string())?;
    if idx.is_empty() {
        bail!("{}: no samples in split {name:?}", path.display());
    }
    Ok((name, idx))
}
