//! The nine MS-CNN architectures of Funabashi et al. (TNNLS 2022, section III-C, Fig. 5) as
//! data, and the one generator that turns a description and a hand layout into a network plan.
//!
//! A description says, for the input and each of the three convolution layers, at which map
//! level it works: [`Level::Patch`] (each sensor patch on its own), [`Level::Finger`] (the
//! patches of one finger stacked along the finger) or [`Level::Hand`] (the fingers side by
//! side, as on the hand map). Convolution layer k convolves every region of its level with
//! that region's own filter (no weight sharing, as in the paper); when its level is coarser
//! than the previous layer's, the previous outputs are first combined: patches stacked
//! top-to-bottom in hand-map row order, fingers left-to-right in hand-map column order, a
//! shorter finger (the thumb) zero-padded on top exactly like the input hand map.
//!
//! Stride 1, no padding, no pooling. The output size of every region of a layer is fixed per
//! (level, depth) by [`target_size`]; each region's filter is then `input - output + 1`
//! (equation (1) of the paper with P = 0, S = 1), so a 4x4 phalanx gets a 2x2 filter and a
//! 6x4 fingertip a 4x2 filter, both giving 3x3, and architecture I's first layer turns the
//! 18x16x3 hand map into 10x8x14.
//!
//! The paper's Fig. 5(b) parameter table is a figure, not text, so channel counts
//! ([`NetConfig::default`]: 14, 28, 56; FC1 256) and most output sizes are this project's
//! choice. Where the text names a filter, the generator gives it: architecture I conv1 9x9
//! (18x16x3 -> 10x8x14); patch conv1 2x2 (phalanx) and 4x2 (fingertip) -> 3x3; architecture
//! IV conv2 (4, 2) for the thumb (and (7, 2) for the four-patch fingers), conv3 3x3;
//! architecture VI conv3 2x2; architecture VII ends with a 4x2 filter (the paper writes
//! 2 x 4). Two remarks of the text are not reproduced: a (2, 3) filter for the thumb
//! phalanges in architecture II and a (2, 2) filter for the thumb tip in architecture III
//! conv2 imply a thumb placement on the hand map the text does not describe; here the thumb
//! is padded with zeros on top, as in the input hand map, and its filters equal the other
//! fingers'.

use std::fmt;

use serde::{Deserialize, Serialize};
use tactile_layout::Layout;

use crate::{ModelError, Result};

mod gather;
mod param;

pub use gather::{pack_conv_weight, unpack_conv_weight, PAD};
pub use param::{ParamId, ParamKind, ParamSpec};

/// The map level a layer works on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    /// "Patch Map Layer": one map (and one filter) per sensor patch.
    Patch,
    /// "Finger Map Layer": one map per finger, its patches stacked along it.
    Finger,
    /// "Hand Map Layer": one map for the whole hand.
    Hand,
}

impl Level {
    pub fn as_str(self) -> &'static str {
        match self {
            Level::Patch => "patch",
            Level::Finger => "finger",
            Level::Hand => "hand",
        }
    }
}

impl fmt::Display for Level {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.as_str())
    }
}

/// One of the paper's nine architectures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Arch {
    I,
    II,
    III,
    IV,
    V,
    VI,
    VII,
    VIII,
    IX,
}

use Level::{Finger as F, Hand as H, Patch as P};

/// Fig. 5(a): the level of the input and of conv1, conv2, conv3, per architecture.
const DESCRIPTIONS: [(Arch, [Level; 4]); 9] = [
    (Arch::I, [H, H, H, H]),
    (Arch::II, [P, P, H, H]),
    (Arch::III, [P, P, P, H]),
    (Arch::IV, [P, P, F, H]),
    (Arch::V, [P, P, F, F]),
    (Arch::VI, [P, P, P, P]),
    (Arch::VII, [F, F, F, F]),
    (Arch::VIII, [F, F, H, H]),
    (Arch::IX, [F, F, F, H]),
];

impl Arch {
    /// All nine, in order.
    pub const ALL: [Arch; 9] = [
        Arch::I,
        Arch::II,
        Arch::III,
        Arch::IV,
        Arch::V,
        Arch::VI,
        Arch::VII,
        Arch::VIII,
        Arch::IX,
    ];

    /// The Roman numeral.
    pub fn name(self) -> &'static str {
        match self {
            Arch::I => "I",
            Arch::II => "II",
            Arch::III => "III",
            Arch::IV => "IV",
            Arch::V => "V",
            Arch::VI => "VI",
            Arch::VII => "VII",
            Arch::VIII => "VIII",
            Arch::IX => "IX",
        }
    }

    /// Parses `IV`, `iv` or `4`.
    pub fn parse(s: &str) -> Result<Arch> {
        let t = s.trim();
        Arch::ALL
            .iter()
            .enumerate()
            .find(|(i, a)| a.name().eq_ignore_ascii_case(t) || (i + 1).to_string() == t)
            .map(|(_, a)| *a)
            .ok_or_else(|| ModelError::UnknownArch {
                name: s.to_string(),
            })
    }

    /// Levels of the input and of conv1..conv3 (Fig. 5(a)).
    pub fn levels(self) -> [Level; 4] {
        DESCRIPTIONS
            .iter()
            .find(|(a, _)| *a == self)
            .map(|(_, l)| *l)
            .unwrap_or([H; 4])
    }
}

impl fmt::Display for Arch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.name())
    }
}

/// Output size (rows, cols) of every region of a convolution layer at `level`, depth
/// `depth` (0 = conv1). Chosen so that architecture I's conv1 gives 10x8 (paper), patches
/// give 3x3 after conv1 (phalanx 2x2 filter, fingertip 4x2), architecture IV's thumb gets a
/// (4, 2) filter in conv2 and a 3x3 filter in conv3, and architecture VI ends with 2x2
/// filters, as the paper's text says.
pub fn target_size(level: Level, depth: usize) -> (usize, usize) {
    const PATCH: [(usize, usize); 3] = [(3, 3), (2, 2), (1, 1)];
    const FINGER: [(usize, usize); 3] = [(12, 3), (6, 2), (3, 1)];
    const HAND: [(usize, usize); 3] = [(10, 8), (8, 8), (4, 6)];
    let d = depth.min(2);
    match level {
        Level::Patch => PATCH[d],
        Level::Finger => FINGER[d],
        Level::Hand => HAND[d],
    }
}

/// Sizes that are not in the layout: channels per conv layer, FC1 width, outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetConfig {
    pub arch: Arch,
    /// Output channels of conv1, conv2, conv3 (each region has its own filters).
    pub channels: [usize; 3],
    /// Width of the first fully connected layer (conv features + joints -> FC1).
    pub fc1: usize,
    /// Outputs: the number of objects (softmax) or 9 properties (sigmoid).
    pub outputs: usize,
    /// Whether the network standardises its input with per-value `input.shift` and
    /// `input.scale` tensors (training-set mean and 1/std; identity for values left alone)
    /// before conv1. The paper only normalises by the full sensor range; `tactile train`
    /// standardises the joint values by default (see `train::Standardize`).
    #[serde(default)]
    pub standardize: bool,
    /// Properties task: how the nine outputs become scores. Absent in files from before it
    /// was recorded, which are the paper's nine sigmoids.
    #[serde(default)]
    pub property_head: PropertyHead,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            arch: Arch::IV,
            channels: [14, 28, 56],
            fc1: 256,
            outputs: 20,
            standardize: false,
            property_head: PropertyHead::Sigmoid,
        }
    }
}

/// How a property network's nine outputs become scores, and which loss trains them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PropertyHead {
    /// Nine independent sigmoids with binary cross-entropy: the paper's.
    #[default]
    Sigmoid,
    /// One softmax over the three levels of each property (its low, medium, high outputs),
    /// with one cross-entropy per property: the three scores of a property sum to 1.
    Softmax,
}

impl PropertyHead {
    pub fn parse(s: &str) -> Option<PropertyHead> {
        match s {
            "sigmoid" => Some(PropertyHead::Sigmoid),
            "softmax" => Some(PropertyHead::Softmax),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            PropertyHead::Sigmoid => "sigmoid",
            PropertyHead::Softmax => "softmax",
        }
    }
}

/// The function from a network's logits to its scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// One softmax over every output (the object task).
    Softmax,
    /// Every output its own sigmoid (the paper's properties).
    Sigmoid,
    /// A softmax over each run of `group` consecutive outputs (the levels of one property).
    GroupSoftmax { group: usize },
}

impl Output {
    /// The output function of a network of `task` built with `config`.
    pub fn of(task: crate::Task, config: &NetConfig) -> Output {
        match (task, config.property_head) {
            (crate::Task::Object, _) => Output::Softmax,
            (crate::Task::Properties, PropertyHead::Sigmoid) => Output::Sigmoid,
            (crate::Task::Properties, PropertyHead::Softmax) => Output::GroupSoftmax {
                group: tactile_core::PROPERTY_LEVELS.len(),
            },
        }
    }

    /// Logits into scores, in place, one sample of outputs at a time. Allocates nothing.
    pub fn apply(self, values: &mut [f32]) {
        match self {
            Output::Softmax => softmax_in_place(values),
            Output::Sigmoid => {
                for v in values {
                    *v = 1.0 / (1.0 + (-*v).exp());
                }
            }
            Output::GroupSoftmax { group } => {
                for g in values.chunks_mut(group.max(1)) {
                    softmax_in_place(g);
                }
            }
        }
    }
}

/// Softmax of `v` in place, shifted by its largest value.
fn softmax_in_place(v: &mut [f32]) {
    let max = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for x in v.iter_mut() {
        *x = (*x - max).exp();
        sum += *x;
    }
    for x in v.iter_mut() {
        *x /= sum;
    }
}

impl NetConfig {
    pub fn new(arch: Arch, outputs: usize) -> NetConfig {
        NetConfig {
            arch,
            outputs,
            ..NetConfig::default()
        }
    }
}

/// Where a cell of a region's input map comes from: region `region` of the previous stage,
/// spatial cell `(y, x)` there. `None` is zero padding.
pub type Cell = Option<(u32, u16, u16)>;

/// One region (patch, finger or hand) of one convolution layer.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvRegion {
    /// Patch, finger or `hand`; the weight names are `conv{k}.{level}.{name}.weight`.
    pub name: String,
    pub in_h: usize,
    pub in_w: usize,
    pub fh: usize,
    pub fw: usize,
    pub out_h: usize,
    pub out_w: usize,
    /// `in_h * in_w` cells, row-major: the combined input map.
    pub cells: Vec<Cell>,
}

/// One convolution layer of a plan.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvPlan {
    /// 1, 2 or 3.
    pub index: usize,
    pub level: Level,
    pub in_channels: usize,
    pub out_channels: usize,
    pub regions: Vec<ConvRegion>,
}

impl ConvPlan {
    /// Safetensors prefix of this layer, e.g. `conv2.finger`.
    pub fn prefix(&self) -> String {
        format!("conv{}.{}", self.index, self.level)
    }
    /// The id of region `r`'s weight or bias.
    pub fn param_id(&self, r: &ConvRegion, kind: ParamKind) -> ParamId {
        ParamId::Conv {
            layer: self.index,
            level: self.level,
            region: r.name.clone(),
            kind,
        }
    }
    /// Output cells per region (the same for every region).
    pub fn out_cells(&self) -> usize {
        self.regions.first().map_or(0, |r| r.out_h * r.out_w)
    }
    /// Largest `in_channels * fh * fw` over the regions.
    pub fn k_max(&self) -> usize {
        self.regions
            .iter()
            .map(|r| self.in_channels * r.fh * r.fw)
            .max()
            .unwrap_or(0)
    }
    /// Output values of the whole layer per sample.
    pub fn out_len(&self) -> usize {
        self.regions.len() * self.out_cells() * self.out_channels
    }
    pub fn region_params(&self, r: &ConvRegion) -> usize {
        self.out_channels * self.in_channels * r.fh * r.fw + self.out_channels
    }
    pub fn params(&self) -> usize {
        self.regions.iter().map(|r| self.region_params(r)).sum()
    }
}

/// Where the input (stage 0) patches sit in the frame.
#[derive(Debug, Clone, PartialEq)]
pub struct InputPatch {
    pub name: String,
    pub row: usize,
    pub col: usize,
    pub rows: usize,
    pub cols: usize,
}

/// A generated network: everything needed to build, check and describe it.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub config: NetConfig,
    pub layout_name: String,
    pub layout_hash: String,
    /// Values per frame (880), of which `map_len` (864) are the hand map.
    pub frame_len: usize,
    pub map_len: usize,
    /// Hand-map columns and values per channel, for frame indexing.
    pub map_cols: usize,
    pub plane_len: usize,
    pub map_channels: usize,
    pub input: Vec<InputPatch>,
    pub convs: Vec<ConvPlan>,
}

impl Plan {
    /// Generates the network of `config.arch` for `layout`.
    pub fn generate(config: &NetConfig, layout: &Layout) -> Result<Plan> {
        let bad = |reason: String| ModelError::Architecture {
            arch: config.arch,
            reason,
        };
        if config.outputs == 0 || config.fc1 == 0 || config.channels.contains(&0) {
            return Err(bad(
                "channels, FC1 width and outputs must be positive".into()
            ));
        }
        let levels = config.arch.levels();
        if levels.windows(2).any(|w| w[1] < w[0]) {
            return Err(bad("levels must go from patch towards hand".into()));
        }
        let input = input_patches(layout);
        if input.is_empty() {
            return Err(bad("the layout has no patches".into()));
        }
        let convs = conv_layers(config, layout, &input).map_err(bad)?;
        // The sizes come from a model file's config: refuse any whose size arithmetic (layer
        // outputs, parameter counts) would overflow, so the unchecked sums elsewhere cannot.
        if sizes_fit(config, layout, &convs).is_none() {
            return Err(bad(format!(
                "channels {:?}, FC1 width {} and outputs {} are too large",
                config.channels, config.fc1, config.outputs
            )));
        }
        Ok(Plan {
            config: *config,
            layout_name: layout.name().to_string(),
            layout_hash: layout.hash().to_string(),
            frame_len: layout.len(),
            map_len: layout.map_len(),
            map_cols: layout.cols(),
            plane_len: layout.plane_len(),
            map_channels: layout.channels().len(),
            input,
            convs,
        })
    }

    /// Joint values at the end of the frame.
    pub fn joints(&self) -> usize {
        self.frame_len - self.map_len
    }

    /// Inputs of FC1: conv3 features and the joints.
    pub fn fc1_in(&self) -> usize {
        self.convs.last().map_or(0, |c| c.out_len()) + self.joints()
    }

    /// Every parameter, in file order: `input.shift` and `input.scale` (if the network
    /// standardises), conv layers (regions in plan order, weight then bias), `fc1`, `out`.
    pub fn params(&self) -> Vec<ParamSpec> {
        use ParamKind::{Bias, Weight};
        let mut v = Vec::new();
        if self.config.standardize {
            for id in [ParamId::InputShift, ParamId::InputScale] {
                v.push(ParamSpec::new(id, vec![self.frame_len]));
            }
        }
        for c in &self.convs {
            for r in &c.regions {
                v.push(ParamSpec::new(
                    c.param_id(r, Weight),
                    c.weight_shape(r).to_vec(),
                ));
                v.push(ParamSpec::new(c.param_id(r, Bias), vec![c.out_channels]));
            }
        }
        let (fc1, out) = (self.config.fc1, self.config.outputs);
        v.push(ParamSpec::new(
            ParamId::Fc1(Weight),
            vec![fc1, self.fc1_in()],
        ));
        v.push(ParamSpec::new(ParamId::Fc1(Bias), vec![fc1]));
        v.push(ParamSpec::new(ParamId::Out(Weight), vec![out, fc1]));
        v.push(ParamSpec::new(ParamId::Out(Bias), vec![out]));
        v
    }

    /// Whether checkpoint key `name` is a parameter of the feature extractor
    /// ([`ParamId::is_feature`]: the convolution layers and the input standardisation).
    pub fn is_conv_param(name: &str) -> bool {
        ParamId::parse(name).is_some_and(|id| id.is_feature())
    }

    /// Whether checkpoint key `name` is a parameter training updates
    /// ([`ParamId::is_trainable`]: all but the input standardisation).
    pub fn is_trainable(name: &str) -> bool {
        ParamId::parse(name).is_some_and(|id| id.is_trainable())
    }

    pub fn param_count(&self) -> usize {
        self.params().iter().map(ParamSpec::len).sum()
    }

    /// The table `tactile arch` prints (the project's version of Fig. 5(b)).
    pub fn table(&self) -> ArchTable {
        let mut rows = Vec::new();
        rows.push(TableRow {
            layer: "input".into(),
            level: self.config.arch.levels()[0],
            regions: vec![format!("hand map + {} joints", self.joints())],
            input: None,
            filter: None,
            output: (
                self.plane_len / self.map_cols.max(1),
                self.map_cols,
                self.map_channels,
            ),
            count: 1,
            params: 0,
        });
        for c in &self.convs {
            // Regions with the same geometry share a row.
            let mut groups: Vec<TableRow> = Vec::new();
            for r in &c.regions {
                let input = (r.in_h, r.in_w, c.in_channels);
                let filter = (r.fh, r.fw);
                let output = (r.out_h, r.out_w, c.out_channels);
                let params = c.region_params(r);
                if let Some(g) = groups
                    .iter_mut()
                    .find(|g| g.input == Some(input) && g.filter == Some(filter))
                {
                    g.regions.push(r.name.clone());
                    g.count += 1;
                    g.params += params;
                } else {
                    groups.push(TableRow {
                        layer: format!("conv{}", c.index),
                        level: c.level,
                        regions: vec![r.name.clone()],
                        input: Some(input),
                        filter: Some(filter),
                        output,
                        count: 1,
                        params,
                    });
                }
            }
            rows.extend(groups);
        }
        let (fc1, out) = (self.config.fc1, self.config.outputs);
        let fin = self.fc1_in();
        rows.push(TableRow {
            layer: "fc1".into(),
            level: Level::Hand,
            regions: vec![format!("conv3 features + {} joints, ReLU", self.joints())],
            input: Some((1, 1, fin)),
            filter: None,
            output: (1, 1, fc1),
            count: 1,
            params: fin * fc1 + fc1,
        });
        rows.push(TableRow {
            layer: "out".into(),
            level: Level::Hand,
            regions: vec!["softmax (object) or sigmoid (properties)".into()],
            input: Some((1, 1, fc1)),
            filter: None,
            output: (1, 1, out),
            count: 1,
            params: fc1 * out + out,
        });
        ArchTable {
            arch: self.config.arch,
            levels: self.config.arch.levels(),
            rows,
            params: self.param_count(),
        }
    }
}

/// A described architecture (see [`Plan::table`]); `Display` prints it as a text table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArchTable {
    pub arch: Arch,
    /// Input, conv1, conv2, conv3.
    pub levels: [Level; 4],
    pub rows: Vec<TableRow>,
    /// Total trainable parameters.
    pub params: usize,
}

/// One row: a layer, or the regions of a layer that share one geometry.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableRow {
    pub layer: String,
    pub level: Level,
    /// Region names (patches, fingers, `hand`) or a description.
    pub regions: Vec<String>,
    /// Input (rows, cols, channels) of each region.
    pub input: Option<(usize, usize, usize)>,
    /// Filter (rows, cols).
    pub filter: Option<(usize, usize)>,
    /// Output (rows, cols, channels) of each region.
    pub output: (usize, usize, usize),
    /// Regions in this row.
    pub count: usize,
    /// Parameters of all regions in this row.
    pub params: usize,
}

impl fmt::Display for ArchTable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let l = self.levels;
        writeln!(
            f,
            "Architecture {}: input {}, conv1 {}, conv2 {}, conv3 {}",
            self.arch, l[0], l[1], l[2], l[3]
        )?;
        writeln!(
            f,
            "  {:<6} {:<6} {:>3}  {:<10} {:<7} {:<10} {:>9}  regions",
            "layer", "level", "n", "input", "filter", "output", "params"
        )?;
        let shape = |s: (usize, usize, usize)| format!("{}x{}x{}", s.0, s.1, s.2);
        for r in &self.rows {
            let input = r.input.map(shape).unwrap_or_else(|| "-".into());
            let filter = r
                .filter
                .map(|(a, b)| format!("{a}x{b}"))
                .unwrap_or_else(|| "-".into());
            writeln!(
                f,
                "  {:<6} {:<6} {:>3}  {:<10} {:<7} {:<10} {:>9}  {}",
                r.layer,
                r.level,
                r.count,
                input,
                filter,
                shape(r.output),
                r.params,
                r.regions.join(", ")
            )?;
        }
        writeln!(f, "  total parameters: {}", self.params)
    }
}

/// The table of architecture `arch` for `layout` with `outputs` outputs and default sizes.
pub fn arch_table(arch: Arch, layout: &Layout, outputs: usize) -> Result<ArchTable> {
    Ok(Plan::generate(&NetConfig::new(arch, outputs), layout)?.table())
}

/// A region's input map while it is being combined.
#[derive(Debug, Clone)]
struct Map {
    name: String,
    h: usize,
    w: usize,
    cells: Vec<Cell>,
}

impl Map {
    fn identity(name: String, region: usize, h: usize, w: usize) -> Map {
        let mut cells = Vec::with_capacity(h * w);
        for y in 0..h {
            for x in 0..w {
                cells.push(Some((region as u32, y as u16, x as u16)));
            }
        }
        Map { name, h, w, cells }
    }

    fn stack_vertical(name: String, parts: &[&Map]) -> std::result::Result<Map, String> {
        let w = parts.first().map_or(0, |m| m.w);
        if let Some(m) = parts.iter().find(|m| m.w != w) {
            return Err(format!(
                "{name}: cannot stack {:?} ({} wide) under maps {w} wide",
                m.name, m.w
            ));
        }
        let mut cells = Vec::new();
        for m in parts {
            cells.extend_from_slice(&m.cells);
        }
        Ok(Map {
            name,
            h: cells.len() / w.max(1),
            w,
            cells,
        })
    }

    /// Side by side, shorter maps zero-padded on top.
    fn join_horizontal(name: String, parts: &[Map]) -> Map {
        let h = parts.iter().map(|m| m.h).max().unwrap_or(0);
        let w: usize = parts.iter().map(|m| m.w).sum();
        let mut cells = vec![None; h * w];
        let mut x0 = 0;
        for m in parts {
            let pad = h - m.h;
            for y in 0..m.h {
                for x in 0..m.w {
                    cells[(pad + y) * w + x0 + x] = m.cells[y * m.w + x];
                }
            }
            x0 += m.w;
        }
        Map { name, h, w, cells }
    }
}

/// The layout's patches: the input stage.
fn input_patches(layout: &Layout) -> Vec<InputPatch> {
    layout
        .patches()
        .iter()
        .map(|p| InputPatch {
            name: p.name.clone(),
            row: p.row as usize,
            col: p.col as usize,
            rows: p.rows as usize,
            cols: p.cols as usize,
        })
        .collect()
}

/// The three convolution layers of `config.arch` over the `input` patches: each combines
/// the previous stage's maps at its level and gives every map the filter that yields the
/// layer's [`target_size`].
fn conv_layers(
    config: &NetConfig,
    layout: &Layout,
    input: &[InputPatch],
) -> std::result::Result<Vec<ConvPlan>, String> {
    let levels = config.arch.levels();
    // Stage 0: the patches themselves.
    let mut prev_level = Level::Patch;
    let mut prev: Vec<Map> = input
        .iter()
        .enumerate()
        .map(|(i, p)| Map::identity(p.name.clone(), i, p.rows, p.cols))
        .collect();
    let mut in_channels = layout.channels().len();
    let mut convs = Vec::new();
    for depth in 0..3 {
        let level = levels[depth + 1];
        let regions = combine(layout, prev_level, &prev, level)?
            .into_iter()
            .map(|m| ConvRegion::over(m, level, depth))
            .collect::<std::result::Result<Vec<_>, String>>()?;
        let out_channels = config.channels[depth];
        prev = regions
            .iter()
            .enumerate()
            .map(|(i, r)| Map::identity(r.name.clone(), i, r.out_h, r.out_w))
            .collect();
        convs.push(ConvPlan {
            index: depth + 1,
            level,
            in_channels,
            out_channels,
            regions,
        });
        in_channels = out_channels;
        prev_level = level;
    }
    Ok(convs)
}

impl ConvRegion {
    /// The region over the combined input map `m` of a layer at `level`, depth `depth`: its
    /// filter is what gives the layer's [`target_size`].
    fn over(m: Map, level: Level, depth: usize) -> std::result::Result<ConvRegion, String> {
        let (th, tw) = target_size(level, depth);
        if m.h < th || m.w < tw {
            return Err(format!(
                "conv{} {} {:?}: input {}x{} is smaller than the output {th}x{tw}",
                depth + 1,
                level,
                m.name,
                m.h,
                m.w
            ));
        }
        Ok(ConvRegion {
            name: m.name,
            in_h: m.h,
            in_w: m.w,
            fh: m.h - th + 1,
            fw: m.w - tw + 1,
            out_h: th,
            out_w: tw,
            cells: m.cells,
        })
    }
}

/// `Some` when no layer output, parameter count or FC size of the plan overflows a `usize`.
fn sizes_fit(config: &NetConfig, layout: &Layout, convs: &[ConvPlan]) -> Option<()> {
    let mut total = 0usize;
    let mut conv_out = 0usize;
    for c in convs {
        let cells = c.out_cells();
        conv_out = c
            .regions
            .len()
            .checked_mul(cells)?
            .checked_mul(c.out_channels)?;
        for r in &c.regions {
            let k = c.in_channels.checked_mul(r.fh)?.checked_mul(r.fw)?;
            let params = c.out_channels.checked_mul(k)?.checked_add(c.out_channels)?;
            total = total.checked_add(params)?;
        }
    }
    let fc1_in = conv_out.checked_add(layout.len().saturating_sub(layout.map_len()))?;
    let fc1 = config.fc1.checked_mul(fc1_in)?.checked_add(config.fc1)?;
    let out = config
        .outputs
        .checked_mul(config.fc1)?
        .checked_add(config.outputs)?;
    total.checked_add(fc1)?.checked_add(out)?;
    Some(())
}

/// Fingers left to right on the hand map.
fn fingers_by_col(layout: &Layout) -> Vec<usize> {
    let mut f: Vec<usize> = (0..layout.fingers().len()).collect();
    f.sort_by_key(|&i| layout.fingers()[i].col);
    f
}

/// Combines the previous stage's maps (at `from`) into maps at level `to`.
fn combine(
    layout: &Layout,
    from: Level,
    prev: &[Map],
    to: Level,
) -> std::result::Result<Vec<Map>, String> {
    if to == from {
        return Ok(prev.to_vec());
    }
    let fingers = fingers_by_col(layout);
    let finger_maps: Vec<Map> = match from {
        Level::Patch => {
            let mut out = Vec::new();
            for &f in &fingers {
                let mut ps: Vec<usize> = layout
                    .patches()
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| p.finger == f)
                    .map(|(i, _)| i)
                    .collect();
                if ps.is_empty() {
                    continue;
                }
                ps.sort_by_key(|&i| layout.patches()[i].row);
                let parts: Vec<&Map> = ps.iter().map(|&i| &prev[i]).collect();
                out.push(Map::stack_vertical(
                    layout.fingers()[f].name.clone(),
                    &parts,
                )?);
            }
            out
        }
        Level::Finger => prev.to_vec(),
        Level::Hand => return Err("a hand map cannot be split again".into()),
    };
    match to {
        Level::Finger => Ok(finger_maps),
        Level::Hand => Ok(vec![Map::join_horizontal("hand".into(), &finger_maps)]),
        Level::Patch => Err("maps cannot be split into patches again".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Layout {
        Layout::default_layout().unwrap()
    }

    #[test]
    fn sizes_that_overflow_are_refused() {
        // A model file's config may carry any usize; the plan's size arithmetic must not
        // overflow (a panic in debug builds).
        let layout = layout();
        for config in [
            NetConfig {
                channels: [14, 28, usize::MAX / 2],
                ..NetConfig::default()
            },
            NetConfig {
                fc1: usize::MAX / 3,
                ..NetConfig::default()
            },
            NetConfig {
                outputs: usize::MAX,
                ..NetConfig::default()
            },
        ] {
            assert!(matches!(
                Plan::generate(&config, &layout),
                Err(ModelError::Architecture { .. })
            ));
        }
    }

    #[test]
    fn all_nine_generate_with_three_layers_that_fit() {
        let layout = layout();
        for arch in Arch::ALL {
            let plan = Plan::generate(&NetConfig::new(arch, 20), &layout).unwrap();
            assert_eq!(plan.convs.len(), 3);
            let levels = arch.levels();
            assert_eq!(levels[0], levels[1], "{arch}: input and conv1 levels");
            for c in &plan.convs {
                assert_eq!(c.level, levels[c.index]);
                for r in &c.regions {
                    // Equation (1), P = 0, S = 1.
                    assert_eq!(r.in_h - r.fh + 1, r.out_h);
                    assert_eq!(r.in_w - r.fw + 1, r.out_w);
                    assert_eq!(r.cells.len(), r.in_h * r.in_w);
                }
            }
            let t = plan.table();
            println!("{t}");
            // Counted independently: the tensors the candle network asks for when it is
            // built on an empty VarMap (which creates each one with the shape requested).
            let varmap = candle_nn::VarMap::new();
            let vb = candle_nn::VarBuilder::from_varmap(
                &varmap,
                candle_core::DType::F32,
                &candle_core::Device::Cpu,
            );
            crate::net::MsCnn::new(&plan, vb).unwrap();
            let built: usize = varmap.all_vars().iter().map(|v| v.elem_count()).sum();
            assert_eq!(t.params, built, "{arch}: table against the built network");
            let rows_sum: usize = t.rows.iter().map(|r| r.params).sum();
            assert_eq!(rows_sum, t.params);
        }
    }

    #[test]
    fn architecture_i_first_layer_is_10x8x14() {
        let plan = Plan::generate(&NetConfig::new(Arch::I, 20), &layout()).unwrap();
        let c1 = &plan.convs[0];
        assert_eq!(c1.regions.len(), 1);
        let r = &c1.regions[0];
        assert_eq!((r.in_h, r.in_w, c1.in_channels), (18, 16, 3));
        assert_eq!((r.fh, r.fw), (9, 9));
        assert_eq!((r.out_h, r.out_w, c1.out_channels), (10, 8, 14));
    }

    #[test]
    fn the_combined_input_hand_map_is_the_layout_hand_map() {
        let layout = layout();
        let plan = Plan::generate(&NetConfig::new(Arch::I, 20), &layout).unwrap();
        let r = &plan.convs[0].regions[0];
        for row in 0..18u16 {
            for col in 0..16u16 {
                let cell = r.cells[row as usize * 16 + col as usize];
                match layout.patch_at(row, col) {
                    Some(p) => {
                        let q = &layout.patches()[p];
                        assert_eq!(
                            cell,
                            Some((p as u32, row - q.row, col - q.col)),
                            "({row},{col})"
                        );
                    }
                    None => assert_eq!(cell, None, "({row},{col}) is padding"),
                }
            }
        }
    }

    #[test]
    fn filter_sizes_the_paper_names() {
        let layout = layout();
        let iv = Plan::generate(&NetConfig::new(Arch::IV, 20), &layout).unwrap();
        let c1 = &iv.convs[0];
        let tip = c1.regions.iter().find(|r| r.name == "index.tip").unwrap();
        let p1 = c1.regions.iter().find(|r| r.name == "index.p1").unwrap();
        assert_eq!(((tip.fh, tip.fw), (tip.out_h, tip.out_w)), ((4, 2), (3, 3)));
        assert_eq!(((p1.fh, p1.fw), (p1.out_h, p1.out_w)), ((2, 2), (3, 3)));
        let thumb = iv.convs[1]
            .regions
            .iter()
            .find(|r| r.name == "thumb")
            .unwrap();
        assert_eq!((thumb.fh, thumb.fw), (4, 2));
        assert_eq!(
            (iv.convs[2].regions[0].fh, iv.convs[2].regions[0].fw),
            (3, 3)
        );
        let vi = Plan::generate(&NetConfig::new(Arch::VI, 20), &layout).unwrap();
        assert!(vi.convs[2].regions.iter().all(|r| (r.fh, r.fw) == (2, 2)));
        assert_eq!(vi.convs[2].regions.len(), 15);
    }

    #[test]
    fn names_parse() {
        assert_eq!(Arch::parse("iv").unwrap(), Arch::IV);
        assert_eq!(Arch::parse("9").unwrap(), Arch::IX);
        assert!(Arch::parse("X").is_err());
    }
}
