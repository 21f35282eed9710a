pub mod bag;
pub mod bench;
pub mod compare;
pub mod dataset;
pub mod demo;
pub mod echo;
pub mod frames;
pub mod layout;
pub mod model;
pub mod progress;
pub mod record;
pub mod replay;
pub mod run;
pub mod sim;
pub mod view;
pub mod viz;

use std::sync::Arc;

use anyhow::Result;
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

impl LayoutArgs {
    pub fn load(&self) -> Result<(Arc<Layout>, Preset)> {
        let layout = Layout::load(&self.layout)?;
        let preset = layout.preset(&self.preset)?.clone();
        Ok((Arc::new(layout), preset))
    }
}
