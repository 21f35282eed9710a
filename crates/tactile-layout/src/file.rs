//! The layout TOML file as written, and its validation into a [`Layout`].

use std::collections::{BTreeMap, HashSet};

use serde::Deserialize;

use crate::{
    compute_hash, Finger, Joint, Layout, LayoutError, Normalisation, Patch, Preset, Result, Shape,
};

/// Most cells a hand map may have per channel (keeps a hostile file from allocating much).
const MAX_MAP_CELLS: usize = 1 << 16;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayoutFile {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub map: MapFile,
    pub normalisation: NormalisationFile,
    pub fingers: Vec<FingerFile>,
    pub shapes: BTreeMap<String, ShapeFile>,
    pub patches: Vec<PatchFile>,
    pub joints: Vec<JointFile>,
    #[serde(default)]
    pub presets: Vec<PresetFile>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapFile {
    pub rows: u16,
    pub cols: u16,
    pub channels: Vec<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NormalisationFile {
    pub taxel_full_scale: f64,
    #[serde(default)]
    pub tare: bool,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FingerFile {
    pub name: String,
    pub col: u16,
    pub width: u16,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapeFile {
    pub cells: Vec<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatchFile {
    pub name: String,
    pub finger: String,
    pub shape: String,
    pub sensor_pos: u8,
    pub row: u16,
    /// Defaults to the finger's first column.
    pub col: Option<u16>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointFile {
    pub finger: String,
    pub joint: u8,
    pub lower: f64,
    pub upper: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PresetFile {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub tactile_topic: String,
    pub joint_topic: String,
    pub joint_names: Vec<String>,
}

impl LayoutFile {
    pub fn validate(self) -> Result<Layout> {
        let layout = self.name.clone();
        self.check_map(&layout)?;
        let (rows, cols) = (self.map.rows, self.map.cols);
        let fingers = checked_fingers(&layout, &self.fingers, cols)?;
        let shapes = checked_shapes(&layout, &self.shapes, rows, cols)?;
        let mut placer = PatchPlacer {
            layout: &layout,
            rows,
            cols,
            fingers: &fingers,
            shapes: &shapes,
            patches: Vec::new(),
            by_sensor_pos: [None; 256],
            occupied: vec![false; rows as usize * cols as usize],
        };
        if self.patches.len() > u8::MAX as usize {
            return Err(invalid(&layout)("more than 255 patches".into()));
        }
        for p in &self.patches {
            placer.place(p)?;
        }
        let PatchPlacer {
            patches,
            by_sensor_pos,
            ..
        } = placer;
        if patches.is_empty() {
            return Err(invalid(&layout)("no patches".into()));
        }
        let joints = checked_joints(&layout, &self.joints, &fingers)?;
        let presets = checked_presets(&layout, &self.presets, joints.len())?;

        let mut layout = Layout {
            name: self.name,
            description: self.description,
            rows,
            cols,
            channels: self.map.channels,
            normalisation: Normalisation {
                taxel_full_scale: self.normalisation.taxel_full_scale,
                tare: self.normalisation.tare,
            },
            shapes,
            fingers,
            patches,
            joints,
            presets,
            by_sensor_pos,
            hash: String::new(),
        };
        layout.hash = compute_hash(&layout.canonical_description());
        Ok(layout)
    }

    /// The name, the map's size and channels, and the normalisation.
    fn check_map(&self, layout: &str) -> Result<()> {
        let bad = invalid(layout);
        if self.name.trim().is_empty() {
            return Err(bad("name is empty".into()));
        }
        let (rows, cols) = (self.map.rows, self.map.cols);
        if rows == 0 || cols == 0 || rows as usize * cols as usize > MAX_MAP_CELLS {
            return Err(bad(format!("map size {rows}x{cols} is not usable")));
        }
        if self.map.channels.is_empty() || self.map.channels.len() > 8 {
            return Err(bad("map.channels must name 1 to 8 channels".into()));
        }
        if self.normalisation.tare {
            return Err(bad("normalisation.tare = true is no longer a layout setting: the tare is the driver's calibration (`--calibration tare`, recorded in datasets and models; docs/layout.md)".into()));
        }
        let nf = self.normalisation.taxel_full_scale;
        if !(nf.is_finite() && nf > 0.0) {
            return Err(bad(format!(
                "normalisation.taxel_full_scale {nf} must be finite and positive"
            )));
        }
        Ok(())
    }
}

/// The error of an invalid layout, for its reason.
fn invalid(layout: &str) -> impl Fn(String) -> LayoutError + '_ {
    move |reason| LayoutError::Invalid {
        layout: layout.to_string(),
        reason,
    }
}

/// The fingers: distinct names, column ranges inside the map that do not overlap.
fn checked_fingers(layout: &str, files: &[FingerFile], cols: u16) -> Result<Vec<Finger>> {
    let bad = invalid(layout);
    let mut fingers = Vec::new();
    for f in files {
        if fingers.iter().any(|g: &Finger| g.name == f.name) {
            return Err(bad(format!("finger {:?} is listed twice", f.name)));
        }
        if f.width == 0 || f.col as u32 + f.width as u32 > cols as u32 {
            return Err(bad(format!(
                "finger {:?} columns {}..{} do not fit the {cols}-column map",
                f.name,
                f.col,
                f.col as u32 + f.width as u32
            )));
        }
        if let Some(g) = fingers
            .iter()
            .find(|g: &&Finger| f.col < g.col + g.width && g.col < f.col + f.width)
        {
            return Err(bad(format!(
                "fingers {:?} and {:?} overlap",
                g.name, f.name
            )));
        }
        fingers.push(Finger {
            name: f.name.clone(),
            col: f.col,
            width: f.width,
        });
    }
    Ok(fingers)
}

/// The shapes, in name order: rectangular grids of 'X' (taxel) and '.' (padding) that fit
/// the map and have a taxel.
fn checked_shapes(
    layout: &str,
    files: &BTreeMap<String, ShapeFile>,
    rows: u16,
    cols: u16,
) -> Result<Vec<Shape>> {
    let bad = invalid(layout);
    let mut shapes = Vec::new();
    for (name, s) in files {
        let srows = s.cells.len();
        let scols = s.cells.first().map_or(0, |r| r.chars().count());
        if srows == 0 || scols == 0 || srows > rows as usize || scols > cols as usize {
            return Err(bad(format!("shape {name:?} has no usable size")));
        }
        let mut cells = Vec::new();
        for (r, line) in s.cells.iter().enumerate() {
            if line.chars().count() != scols {
                return Err(bad(format!(
                    "shape {name:?} row {r} has {} cells, row 0 has {scols}",
                    line.chars().count()
                )));
            }
            for (c, ch) in line.chars().enumerate() {
                match ch {
                    'X' | 'x' => cells.push((r as u16, c as u16)),
                    '.' => {}
                    other => {
                        return Err(bad(format!(
                            "shape {name:?} row {r} has {other:?}; use 'X' (taxel) or '.' (padding)"
                        )))
                    }
                }
            }
        }
        if cells.is_empty() {
            return Err(bad(format!("shape {name:?} has no active cell")));
        }
        shapes.push(Shape {
            name: name.clone(),
            rows: srows as u16,
            cols: scols as u16,
            cells,
        });
    }
    Ok(shapes)
}

/// Places patches on the hand map one by one, checking each against those placed.
struct PatchPlacer<'a> {
    layout: &'a str,
    rows: u16,
    cols: u16,
    fingers: &'a [Finger],
    shapes: &'a [Shape],
    patches: Vec<Patch>,
    by_sensor_pos: [Option<u8>; 256],
    /// Per map cell: whether a patch covers it.
    occupied: Vec<bool>,
}

impl PatchPlacer<'_> {
    /// Checks patch `p` (distinct name and `sensor_pos`, a known finger and shape, inside its
    /// finger and the map, over no other patch) and adds it.
    fn place(&mut self, p: &PatchFile) -> Result<()> {
        let bad = invalid(self.layout);
        let (fingers, shapes) = (self.fingers, self.shapes);
        if self.patches.iter().any(|q| q.name == p.name) {
            return Err(bad(format!("patch {:?} is listed twice", p.name)));
        }
        let finger = fingers
            .iter()
            .position(|f| f.name == p.finger)
            .ok_or_else(|| bad(format!("patch {:?}: no finger {:?}", p.name, p.finger)))?;
        let shape = shapes
            .iter()
            .position(|s| s.name == p.shape)
            .ok_or_else(|| bad(format!("patch {:?}: no shape {:?}", p.name, p.shape)))?;
        if p.sensor_pos == 0 {
            return Err(bad(format!(
                "patch {:?}: sensor_pos is 1-based, 0 is not valid",
                p.name
            )));
        }
        if let Some(q) = self.by_sensor_pos[p.sensor_pos as usize] {
            let q: u8 = q;
            return Err(bad(format!(
                "patches {:?} and {:?} share sensor_pos {}",
                self.patches[q as usize].name, p.name, p.sensor_pos
            )));
        }
        let f = &fingers[finger];
        let s = &shapes[shape];
        let col = p.col.unwrap_or(f.col);
        self.check_bounds(p, f, s, col)?;
        self.occupy(p, s, col)?;
        let cols = self.cols;
        let taxel_cells = s
            .cells
            .iter()
            .map(|&(r, c)| (p.row + r) * cols + (col + c))
            .collect();
        self.by_sensor_pos[p.sensor_pos as usize] = Some(self.patches.len() as u8);
        self.patches.push(Patch {
            name: p.name.clone(),
            finger,
            shape,
            sensor_pos: p.sensor_pos,
            row: p.row,
            col,
            rows: s.rows,
            cols: s.cols,
            taxel_cells,
        });
        Ok(())
    }

    /// Patch `p` of shape `s` at column `col` lies inside finger `f`'s columns and the map's
    /// rows.
    fn check_bounds(&self, p: &PatchFile, f: &Finger, s: &Shape, col: u16) -> Result<()> {
        let bad = invalid(self.layout);
        let rows = self.rows;
        if col < f.col || col as u32 + s.cols as u32 > f.col as u32 + f.width as u32 {
            return Err(bad(format!(
                "patch {:?} columns {}..{} leave finger {:?} ({}..{})",
                p.name,
                col,
                col as u32 + s.cols as u32,
                f.name,
                f.col,
                f.col + f.width
            )));
        }
        if p.row as u32 + s.rows as u32 > rows as u32 {
            return Err(bad(format!(
                "patch {:?} rows {}..{} leave the {rows}-row map",
                p.name,
                p.row,
                p.row as u32 + s.rows as u32
            )));
        }
        Ok(())
    }

    /// Marks the cells patch `p` covers, unless another patch covers one.
    fn occupy(&mut self, p: &PatchFile, s: &Shape, col: u16) -> Result<()> {
        for r in p.row..p.row + s.rows {
            for c in col..col + s.cols {
                let cell = r as usize * self.cols as usize + c as usize;
                if self.occupied[cell] {
                    return Err(invalid(self.layout)(format!(
                        "patch {:?} overlaps another patch at row {r} col {c}",
                        p.name
                    )));
                }
                self.occupied[cell] = true;
            }
        }
        Ok(())
    }
}

/// The joints: a known finger each, listed once, with finite limits lower < upper.
fn checked_joints(layout: &str, files: &[JointFile], fingers: &[Finger]) -> Result<Vec<Joint>> {
    let bad = invalid(layout);
    let mut joints: Vec<Joint> = Vec::new();
    for j in files {
        let finger = fingers
            .iter()
            .position(|f| f.name == j.finger)
            .ok_or_else(|| {
                bad(format!(
                    "joint {} {}: no finger {:?}",
                    j.finger, j.joint, j.finger
                ))
            })?;
        if joints
            .iter()
            .any(|k| k.finger == finger && k.joint == j.joint)
        {
            return Err(bad(format!(
                "joint {} {} is listed twice",
                j.finger, j.joint
            )));
        }
        if !(j.lower.is_finite() && j.upper.is_finite() && j.lower < j.upper) {
            return Err(bad(format!(
                "joint {} {}: limits [{}, {}] must be finite with lower < upper",
                j.finger, j.joint, j.lower, j.upper
            )));
        }
        joints.push(Joint {
            finger,
            joint: j.joint,
            lower: j.lower,
            upper: j.upper,
        });
    }
    Ok(joints)
}

/// The presets: distinct names, each naming every one of the `n_joints` joints once.
fn checked_presets(layout: &str, files: &[PresetFile], n_joints: usize) -> Result<Vec<Preset>> {
    let bad = invalid(layout);
    let mut presets: Vec<Preset> = Vec::new();
    for p in files {
        if presets.iter().any(|q| q.name == p.name) {
            return Err(bad(format!("preset {:?} is listed twice", p.name)));
        }
        if p.joint_names.len() != n_joints {
            return Err(bad(format!(
                "preset {:?} names {} joints, the layout has {}",
                p.name,
                p.joint_names.len(),
                n_joints
            )));
        }
        let mut seen = HashSet::new();
        for n in &p.joint_names {
            if !seen.insert(n.as_str()) {
                return Err(bad(format!("preset {:?} names joint {n:?} twice", p.name)));
            }
        }
        presets.push(Preset {
            name: p.name.clone(),
            description: p.description.clone(),
            tactile_topic: p.tactile_topic.clone(),
            joint_topic: p.joint_topic.clone(),
            joint_names: p.joint_names.clone(),
        });
    }
    Ok(presets)
}
