//! The hand frame layout contract.
//!
//! A layout says which of the values of a hand frame holds which taxel axis, padding cell or
//! joint. It is data (a TOML file, see `models/allegro-uskin.toml`), not code: the driver fills
//! frames from it and the MS-CNN architectures are generated from its patches and fingers.
//!
//! The frame is the hand map in channel-major order, `c * rows * cols + row * cols + col`,
//! followed by the joints in canonical order. For the default layout that is
//! 3 x 18 x 16 = 864 map values and 16 joints: 880 values.
//!
//! A [`Layout`] is validated when it is built and cannot hold an inconsistent description.
//! Its [`Layout::hash`] covers everything that shapes the frame (map, patches, cells,
//! `sensor_pos`, joints, limits, normalisation) and nothing that does not (names of presets,
//! topics, joint names), so a model file can tell whether a frame was made the way it expects.

mod file;

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;
use sha2::{Digest, Sha256};

pub use file::LayoutFile;

/// Name of the layout used when none is given.
pub const DEFAULT_LAYOUT: &str = "allegro-uskin";
/// Name of the joint/topic preset used when none is given.
pub const DEFAULT_PRESET: &str = "allegro-ros2";

/// Layouts compiled into the binary, by name.
const BUILTIN: &[(&str, &str)] = &[(
    "allegro-uskin",
    include_str!("../../../models/allegro-uskin.toml"),
)];

/// Names of the layouts compiled into the binary.
pub fn builtin_names() -> impl Iterator<Item = &'static str> {
    BUILTIN.iter().map(|(n, _)| *n)
}

/// The TOML text of a built-in layout.
pub fn builtin_text(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

#[derive(Debug, thiserror::Error)]
pub enum LayoutError {
    #[error("layout {source_name}: cannot read: {reason}")]
    Read { source_name: String, reason: String },
    #[error("layout {source_name}: invalid TOML: {reason}")]
    Toml { source_name: String, reason: String },
    #[error("layout {layout}: {reason}")]
    Invalid { layout: String, reason: String },
    #[error("no layout named {name:?} (built in: {known}); give a path to a layout TOML file")]
    UnknownLayout { name: String, known: String },
    #[error("layout {layout} has no preset {name:?} (it has: {known})")]
    UnknownPreset {
        layout: String,
        name: String,
        known: String,
    },
}

pub type Result<T> = std::result::Result<T, LayoutError>;

/// What a patch is made of.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Shape {
    pub name: String,
    pub rows: u16,
    pub cols: u16,
    /// Active cells `(row, col)` in taxel order (row-major).
    pub cells: Vec<(u16, u16)>,
}

impl Shape {
    pub fn taxels(&self) -> usize {
        self.cells.len()
    }
    pub fn is_active(&self, row: u16, col: u16) -> bool {
        self.cells.contains(&(row, col))
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Finger {
    pub name: String,
    /// First hand-map column of the finger.
    pub col: u16,
    pub width: u16,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Patch {
    /// `finger.part`, e.g. `index.tip`.
    pub name: String,
    /// Index into [`Layout::fingers`].
    pub finger: usize,
    /// Index into [`Layout::shapes`].
    pub shape: usize,
    /// The XELA `sensor_pos` (1-based) that feeds this patch.
    pub sensor_pos: u8,
    /// Hand-map row and column of the patch's top-left cell.
    pub row: u16,
    pub col: u16,
    pub rows: u16,
    pub cols: u16,
    /// For each taxel, its cell's offset in one channel of the hand map (`row * cols + col`).
    pub taxel_cells: Vec<u16>,
}

impl Patch {
    pub fn taxels(&self) -> usize {
        self.taxel_cells.len()
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Joint {
    /// Index into [`Layout::fingers`].
    pub finger: usize,
    /// Joint number within the finger (0 = base).
    pub joint: u8,
    /// Lower and upper limit in radians.
    pub lower: f64,
    pub upper: f64,
}

impl Joint {
    /// `(q - lower) / (upper - lower)`, not clamped.
    #[inline]
    pub fn normalise(&self, q: f64) -> f32 {
        ((q - self.lower) / (self.upper - self.lower)) as f32
    }
    pub fn in_range(&self, q: f64) -> bool {
        q >= self.lower && q <= self.upper
    }
}

/// How a driver stack names the joints and topics.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Preset {
    pub name: String,
    pub description: String,
    pub tactile_topic: String,
    pub joint_topic: String,
    /// One per joint, in canonical (frame) order.
    pub joint_names: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Normalisation {
    /// A taxel value is `(raw - offset) / taxel_full_scale`, the offset being the driver's
    /// calibration (zero unless it tares).
    pub taxel_full_scale: f64,
    /// Always false: kept so that the layout hash of files written before the tare moved to
    /// the driver's calibration does not change (`tare = true` is refused at load).
    pub tare: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum EntryKind {
    Taxel,
    Pad,
    Joint,
}

/// What one index of the frame holds (the `tactile layout --json` entries).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Entry {
    pub index: usize,
    pub kind: EntryKind,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub finger: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub patch: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_pos: Option<u8>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub taxel: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub axis: Option<String>,
    /// Hand-map row and column.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub row: Option<u16>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub col: Option<u16>,
    /// Joint slot (0-based, canonical order).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slot: Option<usize>,
    /// Joint name in the chosen preset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
}

/// A validated hand frame layout.
#[derive(Debug, Clone)]
pub struct Layout {
    name: String,
    description: String,
    rows: u16,
    cols: u16,
    channels: Vec<String>,
    normalisation: Normalisation,
    shapes: Vec<Shape>,
    fingers: Vec<Finger>,
    patches: Vec<Patch>,
    joints: Vec<Joint>,
    presets: Vec<Preset>,
    /// `sensor_pos` -> patch index.
    by_sensor_pos: [Option<u8>; 256],
    hash: String,
}

impl Layout {
    /// The default layout (`allegro-uskin`), compiled into the binary.
    pub fn default_layout() -> Result<Layout> {
        Layout::load(DEFAULT_LAYOUT)
    }

    /// A built-in layout by name, or a layout TOML file by path.
    pub fn load(name_or_path: &str) -> Result<Layout> {
        if let Some(text) = builtin_text(name_or_path) {
            return Layout::from_toml_str(text, name_or_path);
        }
        let path = Path::new(name_or_path);
        let looks_like_path = name_or_path.ends_with(".toml")
            || name_or_path.contains(std::path::MAIN_SEPARATOR)
            || path.exists();
        if !looks_like_path {
            return Err(LayoutError::UnknownLayout {
                name: name_or_path.to_string(),
                known: builtin_names().collect::<Vec<_>>().join(", "),
            });
        }
        Layout::from_file(path)
    }

    pub fn from_file(path: &Path) -> Result<Layout> {
        let source_name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| LayoutError::Read {
            source_name: source_name.clone(),
            reason: e.to_string(),
        })?;
        Layout::from_toml_str(&text, &source_name)
    }

    /// Parses and validates a layout. `source_name` names it in errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Layout> {
        let file: LayoutFile = toml::from_str(text).map_err(|e| {
            // The line the parser stopped at, counted from its byte offset.
            let line = e.span().map(|span| {
                let end = span.start.min(text.len());
                text.as_bytes()[..end]
                    .iter()
                    .filter(|&&b| b == b'\n')
                    .count()
                    + 1
            });
            LayoutError::Toml {
                source_name: source_name.to_string(),
                reason: match line {
                    Some(line) => format!("line {line}: {}", e.message()),
                    None => e.message().to_string(),
                },
            }
        })?;
        file.validate()
    }

    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn description(&self) -> &str {
        &self.description
    }
    /// `sha256:` and the first 16 hex digits of the digest of the frame-shaping description.
    pub fn hash(&self) -> &str {
        &self.hash
    }
    pub fn rows(&self) -> usize {
        self.rows as usize
    }
    pub fn cols(&self) -> usize {
        self.cols as usize
    }
    pub fn channels(&self) -> &[String] {
        &self.channels
    }
    /// Values in one channel of the hand map.
    pub fn plane_len(&self) -> usize {
        self.rows() * self.cols()
    }
    /// Values of the hand map (all channels).
    pub fn map_len(&self) -> usize {
        self.channels.len() * self.plane_len()
    }
    /// Values of a whole frame: hand map then joints.
    pub fn len(&self) -> usize {
        self.map_len() + self.joints.len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn normalisation(&self) -> Normalisation {
        self.normalisation
    }
    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }
    pub fn fingers(&self) -> &[Finger] {
        &self.fingers
    }
    pub fn patches(&self) -> &[Patch] {
        &self.patches
    }
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }
    pub fn presets(&self) -> &[Preset] {
        &self.presets
    }
    pub fn taxel_count(&self) -> usize {
        self.patches.iter().map(Patch::taxels).sum()
    }

    pub fn preset(&self, name: &str) -> Result<&Preset> {
        self.presets
            .iter()
            .find(|p| p.name == name)
            .ok_or_else(|| LayoutError::UnknownPreset {
                layout: self.name.clone(),
                name: name.to_string(),
                known: self
                    .presets
                    .iter()
                    .map(|p| p.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// The patch fed by a XELA `sensor_pos`.
    #[inline]
    pub fn patch_for_sensor_pos(&self, sensor_pos: u8) -> Option<usize> {
        self.by_sensor_pos[sensor_pos as usize].map(usize::from)
    }

    /// Frame index of taxel `taxel` of patch `patch`, channel `channel`.
    #[inline]
    pub fn taxel_index(&self, patch: usize, taxel: usize, channel: usize) -> usize {
        channel * self.plane_len() + self.patches[patch].taxel_cells[taxel] as usize
    }

    /// Frame index of hand-map cell `(row, col)` in `channel`.
    #[inline]
    pub fn map_index(&self, channel: usize, row: usize, col: usize) -> usize {
        channel * self.plane_len() + row * self.cols() + col
    }

    /// Frame index of joint slot `slot`.
    #[inline]
    pub fn joint_index(&self, slot: usize) -> usize {
        self.map_len() + slot
    }

    /// The finger whose column block holds `col`.
    pub fn finger_at_col(&self, col: u16) -> Option<usize> {
        self.fingers
            .iter()
            .position(|f| col >= f.col && col < f.col + f.width)
    }

    /// The patch covering hand-map cell `(row, col)`, active or not.
    pub fn patch_at(&self, row: u16, col: u16) -> Option<usize> {
        self.patches.iter().position(|p| {
            row >= p.row && row < p.row + p.rows && col >= p.col && col < p.col + p.cols
        })
    }

    /// One entry per frame index saying what it holds; joint names come from `preset`.
    pub fn entries(&self, preset: &Preset) -> Vec<Entry> {
        let mut entries = Vec::with_capacity(self.len());
        // Per plane: which (patch, taxel) holds each cell.
        let mut taxel_at: HashMap<u16, (usize, usize)> = HashMap::new();
        for (p, patch) in self.patches.iter().enumerate() {
            for (t, &cell) in patch.taxel_cells.iter().enumerate() {
                taxel_at.insert(cell, (p, t));
            }
        }
        for (c, axis) in self.channels.iter().enumerate() {
            for row in 0..self.rows {
                for col in 0..self.cols {
                    let cell = row * self.cols + col;
                    let finger = self
                        .finger_at_col(col)
                        .map(|f| self.fingers[f].name.clone());
                    let (kind, patch, taxel) = match taxel_at.get(&cell) {
                        Some(&(p, t)) => (EntryKind::Taxel, Some(p), Some(t)),
                        None => (EntryKind::Pad, self.patch_at(row, col), None),
                    };
                    entries.push(Entry {
                        index: self.map_index(c, row as usize, col as usize),
                        kind,
                        finger,
                        patch: patch.map(|p| self.patches[p].name.clone()),
                        sensor_pos: patch.map(|p| self.patches[p].sensor_pos),
                        taxel,
                        axis: Some(axis.clone()),
                        row: Some(row),
                        col: Some(col),
                        slot: None,
                        name: None,
                    });
                }
            }
        }
        for (slot, joint) in self.joints.iter().enumerate() {
            entries.push(Entry {
                index: self.joint_index(slot),
                kind: EntryKind::Joint,
                finger: Some(self.fingers[joint.finger].name.clone()),
                patch: None,
                sensor_pos: None,
                taxel: None,
                axis: None,
                row: None,
                col: None,
                slot: Some(slot),
                name: preset.joint_names.get(slot).cloned(),
            });
        }
        entries
    }

    /// The canonical text the hash is computed over: everything that shapes a frame.
    pub fn canonical_description(&self) -> String {
        let mut s = String::from("tactile-layout 1\n");
        let _ = writeln!(
            s,
            "map {} {} {}",
            self.rows,
            self.cols,
            self.channels.join(",")
        );
        let _ = writeln!(
            s,
            "normalisation {} tare={}",
            self.normalisation.taxel_full_scale, self.normalisation.tare
        );
        for f in &self.fingers {
            let _ = writeln!(s, "finger {} {} {}", f.name, f.col, f.width);
        }
        for p in &self.patches {
            let cells: Vec<String> = p.taxel_cells.iter().map(u16::to_string).collect();
            let _ = writeln!(
                s,
                "patch {} finger={} sensor_pos={} at={},{} size={}x{} cells={}",
                p.name,
                self.fingers[p.finger].name,
                p.sensor_pos,
                p.row,
                p.col,
                p.rows,
                p.cols,
                cells.join(",")
            );
        }
        for j in &self.joints {
            let _ = writeln!(
                s,
                "joint {} {} {} {}",
                self.fingers[j.finger].name, j.joint, j.lower, j.upper
            );
        }
        s
    }
}

fn compute_hash(canonical: &str) -> String {
    let digest = Sha256::digest(canonical.as_bytes());
    let mut hex = String::with_capacity(7 + 16);
    hex.push_str("sha256:");
    for b in &digest[..8] {
        let _ = write!(hex, "{b:02x}");
    }
    hex
}

#[cfg(test)]
mod tests;
