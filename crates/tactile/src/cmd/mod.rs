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

/// Parses `--calibration`: raw or tare.
pub fn parse_calibration(s: &str) -> std::result::Result<tactile_driver::CalibrationMode, String> {
    tactile_driver::CalibrationMode::parse(s)
        .ok_or_else(|| format!("{s:?} is not a calibration: tare or raw"))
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
