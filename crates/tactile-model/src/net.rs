//! The Candle layers of the MS-CNN.
//!
//! [`MorphConv`] is one convolution layer of a [`Plan`]: every region (patch, finger or hand)
//! has its own filters. Instead of one `conv2d` per region (slow on maps this small), the
//! layer does one gather (`index_select` with the plan's im2col indices, [`Plan::gather`],
//! whose [`PAD`] gives zero for padding and unused filter slots) and one batched matmul over
//! the regions.
//!
//! Activations between conv layers are kept region-major, `(regions, batch * cells,
//! channels)`, which is exactly what the batched matmul produces and what the next gather
//! reads; only the last layer's output is turned sample-major for FC1.

use std::collections::HashMap;
use std::sync::Mutex;

use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::{Linear, VarBuilder, VarMap};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::arch::{Output, ParamId, ParamKind, Plan, PAD};
use crate::Result;

/// Standard deviation of the truncated normal initialisation (paper, section III-B1).
pub const INIT_STD: f64 = 0.1;
/// Initial value of every bias (the TensorFlow convention the paper's setup follows).
pub const INIT_BIAS: f32 = 0.1;
/// Default initialisation seed (paper: "a random seed defined as 1").
pub const DEFAULT_SEED: u64 = 1;

/// Batch sizes whose gather indices are kept.
const INDEX_CACHE: usize = 4;

/// One convolution layer of the family: one filter bank per region, stride 1, no padding,
/// ReLU. Input: the frame `(batch, frame_len)` for the first layer, the previous layer's
/// `(regions, batch * cells, channels)` otherwise. Output `(regions, batch * cells, channels)`.
///
/// The gather works on rows of channels (channel-last cells), so one index moves all input
/// channels of one cell: the im2col matrix of a region is `(batch * cells, taps * in)` with
/// the filter taps `(ky, kx)` outermost.
pub struct MorphConv {
    regions: usize,
    out_cells: usize,
    /// Largest `fh * fw` over the regions; smaller filters get zero taps.
    taps: usize,
    in_channels: usize,
    map_len: usize,
    plane_len: usize,
    /// Per sample: `regions * out_cells * taps` input cells ([`Plan::gather`] of each
    /// region, padded to `taps`), or [`PAD`] for padding and unused taps: `index_select`
    /// yields 0.0 for it and its backward skips it.
    table: Vec<u32>,
    /// Cells of one source region per sample (the hand-map plane for the first layer).
    src_cells: usize,
    src_regions: usize,
    first: bool,
    weights: Vec<Tensor>,
    biases: Vec<Tensor>,
    /// Stacked `(regions, taps * in, out)` weights and `(regions, 1, out)` biases when the
    /// weights are constants (inference, frozen transfer layers).
    stacked: Option<(Tensor, Tensor)>,
    cache: Mutex<Vec<(usize, Tensor)>>,
    device: Device,
}

impl MorphConv {
    /// Layer `layer` (0-based) of `plan`; `vb` is scoped to the model root, the weights are
    /// `conv{k}.{level}.{region}.weight` `(out, in, fh, fw)` and `.bias` `(out)`.
    pub fn new(plan: &Plan, layer: usize, vb: VarBuilder) -> Result<MorphConv> {
        let c = &plan.convs[layer];
        let taps = c.max_taps();
        let out_cells = c.out_cells();
        let first = layer == 0;
        let (src_cells, src_regions) = if first {
            (plan.plane_len, 1)
        } else {
            let p = &plan.convs[layer - 1];
            (p.out_cells(), p.regions.len())
        };
        let mut table = Vec::with_capacity(c.regions.len() * out_cells * taps);
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for (ri, r) in c.regions.iter().enumerate() {
            table.extend(plan.gather(layer, ri, taps)?);
            let weight = c.param_id(r, ParamKind::Weight).to_string();
            weights.push(vb.get(&c.weight_shape(r), &weight)?);
            let bias = c.param_id(r, ParamKind::Bias).to_string();
            biases.push(vb.get(c.out_channels, &bias)?);
        }
        let device = vb.device().clone();
        let mut layer = MorphConv {
            regions: c.regions.len(),
            out_cells,
            taps,
            in_channels: c.in_channels,
            map_len: plan.map_len,
            plane_len: plan.plane_len,
            table,
            src_cells,
            src_regions,
            first,
            weights,
            biases,
            stacked: None,
            cache: Mutex::new(Vec::new()),
            device,
        };
        if !layer
            .weights
            .iter()
            .chain(layer.biases.iter())
            .any(|t| t.is_variable())
        {
            layer.stacked = Some(layer.stack()?);
        }
        Ok(layer)
    }

    /// The weights as one `(regions, taps * in, out)` tensor, unused taps zero: each region's
    /// matrix is [`pack_conv_weight`](crate::arch::pack_conv_weight)'s, built with tensor
    /// ops so that gradients flow through it.
    fn stack(&self) -> candle_core::Result<(Tensor, Tensor)> {
        let mut ws = Vec::with_capacity(self.weights.len());
        for w in &self.weights {
            let (o, i, fh, fw) = w.dims4()?;
            let mut t = w.permute((2, 3, 1, 0))?.reshape((fh * fw * i, o))?;
            if fh * fw < self.taps {
                t = t.pad_with_zeros(0, 0, (self.taps - fh * fw) * i)?;
            }
            ws.push(t);
        }
        let w = Tensor::stack(&ws, 0)?;
        let b = Tensor::stack(&self.biases, 0)?.unsqueeze(1)?;
        Ok((w, b))
    }

    /// Gather indices (source rows) for batch size `batch`,
    /// `(regions * batch * out_cells * taps)`.
    fn indices(&self, batch: usize) -> candle_core::Result<Tensor> {
        let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, t)) = cache.iter().find(|(b, _)| *b == batch) {
            return Ok(t.clone());
        }
        if self.src_regions * batch * self.src_cells >= PAD as usize {
            candle_core::bail!("batch {batch} is too large for 32-bit gather indices");
        }
        let per = self.out_cells * self.taps;
        let mut idx = Vec::with_capacity(self.regions * batch * per);
        for r in 0..self.regions {
            let row = &self.table[r * per..(r + 1) * per];
            for b in 0..batch {
                for &cell in row {
                    idx.push(if cell == PAD {
                        PAD
                    } else {
                        // Region `src` of the previous layer holds `batch` samples.
                        let (src, cell) = (
                            cell as usize / self.src_cells,
                            cell as usize % self.src_cells,
                        );
                        ((src * batch + b) * self.src_cells + cell) as u32
                    });
                }
            }
        }
        let t = Tensor::from_vec(idx, self.regions * batch * per, &self.device)?;
        if cache.len() >= INDEX_CACHE {
            cache.remove(0);
        }
        cache.push((batch, t.clone()));
        Ok(t)
    }

    /// The input as channel-last rows `(cells, channels)` and the batch size.
    fn rows(&self, xs: &Tensor) -> candle_core::Result<(Tensor, usize)> {
        if self.first {
            let batch = xs.dims2()?.0;
            let rows = xs
                .narrow(1, 0, self.map_len)?
                .reshape((batch, self.in_channels, self.plane_len))?
                .transpose(1, 2)?
                .contiguous()?
                .reshape((batch * self.plane_len, self.in_channels))?;
            Ok((rows, batch))
        } else {
            let (r, n, c) = xs.dims3()?;
            Ok((xs.reshape((r * n, c))?, n / self.src_cells.max(1)))
        }
    }
}

impl MorphConv {
    /// The layer before its ReLU: `(regions, batch * cells, channels)`.
    pub fn pre_activation(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let (rows, batch) = self.rows(xs)?;
        let idx = self.indices(batch)?;
        let cols = rows.index_select(&idx, 0)?.reshape((
            self.regions,
            batch * self.out_cells,
            self.taps * self.in_channels,
        ))?;
        let (w, b) = match &self.stacked {
            Some((w, b)) => (w.clone(), b.clone()),
            None => self.stack()?,
        };
        cols.matmul(&w)?.broadcast_add(&b)
    }
}

impl Module for MorphConv {
    fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        self.pre_activation(xs)?.relu()
    }
}

/// A whole MS-CNN: three [`MorphConv`] layers, FC1 (conv features and the joints, ReLU) and
/// the output layer. [`Module::forward`] gives logits; [`MsCnn::probabilities`] applies
/// softmax (object task) or sigmoid (properties).
pub struct MsCnn {
    /// `(1, frame_len)` shift and scale when the network standardises its input.
    input: Option<(Tensor, Tensor)>,
    convs: Vec<MorphConv>,
    fc1: Linear,
    out: Linear,
    map_len: usize,
    joints: usize,
    frame_len: usize,
    /// The conv layers are constants: their output is detached.
    frozen: bool,
}

impl MsCnn {
    /// All parameters from one `vb` (a model root).
    pub fn new(plan: &Plan, vb: VarBuilder) -> Result<MsCnn> {
        MsCnn::new_parts(plan, vb.clone(), vb)
    }

    /// Convolution layers from `conv_vb`, FC1 and output from `head_vb`; for transfer
    /// learning `conv_vb` holds the source model's constant tensors.
    pub fn new_parts(plan: &Plan, conv_vb: VarBuilder, head_vb: VarBuilder) -> Result<MsCnn> {
        let input = if plan.config.standardize {
            let n = plan.frame_len;
            let get = |id: ParamId| conv_vb.get(n, &id.to_string())?.reshape((1, n));
            Some((get(ParamId::InputShift)?, get(ParamId::InputScale)?))
        } else {
            None
        };
        let mut convs = Vec::new();
        for i in 0..plan.convs.len() {
            convs.push(MorphConv::new(plan, i, conv_vb.clone())?);
        }
        let (width, outputs, fin) = (plan.config.fc1, plan.config.outputs, plan.fc1_in());
        let linear = |layer: fn(ParamKind) -> ParamId, (n, k): (usize, usize)| -> Result<Linear> {
            let weight = head_vb.get((n, k), &layer(ParamKind::Weight).to_string())?;
            let bias = head_vb.get(n, &layer(ParamKind::Bias).to_string())?;
            Ok(Linear::new(weight, Some(bias)))
        };
        let fc1 = linear(ParamId::Fc1, (width, fin))?;
        let out = linear(ParamId::Out, (outputs, width))?;
        let frozen = convs.iter().all(|c| c.stacked.is_some());
        Ok(MsCnn {
            input,
            convs,
            fc1,
            out,
            map_len: plan.map_len,
            joints: plan.joints(),
            frame_len: plan.frame_len,
            frozen,
        })
    }

    /// Replaces the input standardisation with constant `shift` and `scale` `(frame_len)`
    /// (training computes them from the training set).
    pub fn set_input(&mut self, shift: &Tensor, scale: &Tensor) -> Result<()> {
        let n = self.frame_len;
        self.input = Some((shift.reshape((1, n))?, scale.reshape((1, n))?));
        Ok(())
    }

    /// Conv features and joints, `(batch, fc1_in)`.
    pub fn features(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let batch = xs.dims2()?.0;
        let xs = self.standardized(xs)?;
        let mut h = xs.clone();
        for c in &self.convs {
            h = c.forward(&h)?;
        }
        let h = sample_major(&h, batch)?;
        let h = if self.frozen { h.detach() } else { h };
        let joints = xs.narrow(1, self.map_len, self.joints)?;
        Tensor::cat(&[&h, &joints], 1)
    }

    /// The input after the optional standardisation, checked for its length.
    fn standardized(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let (_, len) = xs.dims2()?;
        if len != self.frame_len {
            candle_core::bail!(
                "frames have {len} values, the network takes {}",
                self.frame_len
            );
        }
        match &self.input {
            Some((shift, scale)) => xs.broadcast_sub(shift)?.broadcast_mul(scale),
            None => Ok(xs.clone()),
        }
    }

    /// First half of the forward pass, for gradient-based explanations (Grad-CAM++): the last
    /// convolution layer's activations `(regions, batch * cells, channels)` of frames `xs`
    /// `(batch, frame_len)`. `activation` stands for every ReLU (guided backpropagation
    /// changes its backward pass). Nothing is detached, even for constant weights, so
    /// gradients reach `xs` when it is a variable.
    pub fn last_conv_activations(
        &self,
        xs: &Tensor,
        activation: &dyn Fn(&Tensor) -> candle_core::Result<Tensor>,
    ) -> candle_core::Result<Tensor> {
        let mut h = self.standardized(xs)?;
        for c in &self.convs {
            h = activation(&c.pre_activation(&h)?)?;
        }
        Ok(h)
    }

    /// Second half: logits from last-conv activations (as [`MsCnn::last_conv_activations`]
    /// gives them) and the frames they came from (for the joints).
    pub fn logits_from_last_conv(
        &self,
        activations: &Tensor,
        xs: &Tensor,
        activation: &dyn Fn(&Tensor) -> candle_core::Result<Tensor>,
    ) -> candle_core::Result<Tensor> {
        let batch = xs.dims2()?.0;
        let h = sample_major(activations, batch)?;
        let joints = self
            .standardized(xs)?
            .narrow(1, self.map_len, self.joints)?;
        let h = activation(&self.fc1.forward(&Tensor::cat(&[&h, &joints], 1)?)?)?;
        self.out.forward(&h)
    }

    /// The scores of `xs`: softmax, sigmoid or a softmax per property ([`scores`]).
    pub fn probabilities(&self, xs: &Tensor, output: Output) -> candle_core::Result<Tensor> {
        scores(output, &self.forward(xs)?)
    }
}

/// A batch of logits `(batch, outputs)` into scores by `output`: the graph form of
/// [`Output::apply`].
pub(crate) fn scores(output: Output, logits: &Tensor) -> candle_core::Result<Tensor> {
    match output {
        Output::Softmax => candle_nn::ops::softmax_last_dim(logits),
        Output::Sigmoid => candle_nn::ops::sigmoid(logits),
        Output::GroupSoftmax { group } => {
            let (batch, outputs) = logits.dims2()?;
            let grouped = logits.reshape((batch, outputs / group, group))?;
            candle_nn::ops::softmax_last_dim(&grouped)?.reshape((batch, outputs))
        }
    }
}

impl Module for MsCnn {
    fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let h = self.fc1.forward(&self.features(xs)?)?.relu()?;
        self.out.forward(&h)
    }
}

/// Region-major conv activations `(regions, batch * cells, channels)` as FC1 reads them,
/// `(batch, regions * cells * channels)`.
fn sample_major(h: &Tensor, batch: usize) -> candle_core::Result<Tensor> {
    let (r, n, ch) = h.dims3()?;
    let cells = n / batch.max(1);
    h.reshape((r, batch, cells * ch))?
        .transpose(0, 1)?
        .contiguous()?
        .reshape((batch, r * cells * ch))
}

/// Seeded initial values of the parameters `keep` selects: weights from a normal of std
/// [`INIT_STD`] truncated at two standard deviations (redrawn, as TensorFlow does), biases
/// [`INIT_BIAS`]. Parameters are drawn in plan order whether kept or not, so a value does not
/// depend on which others are kept.
pub fn init_varmap(
    plan: &Plan,
    seed: u64,
    device: &Device,
    keep: impl Fn(&ParamId) -> bool,
) -> Result<VarMap> {
    let map = VarMap::new();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0f64, INIT_STD).map_err(|e| crate::ModelError::Train {
        reason: format!("normal distribution: {e}"),
    })?;
    let mut vars = HashMap::new();
    for p in plan.params() {
        let n = p.len();
        let values: Vec<f32> = match (&p.id, p.id.kind()) {
            (ParamId::InputShift, _) => vec![0.0; n],
            (ParamId::InputScale, _) => vec![1.0; n],
            (_, Some(ParamKind::Bias)) => vec![INIT_BIAS; n],
            _ => (0..n)
                .map(|_| loop {
                    let v = normal.sample(&mut rng);
                    if v.abs() <= 2.0 * INIT_STD {
                        break v as f32;
                    }
                })
                .collect(),
        };
        if keep(&p.id) {
            let t = Tensor::from_vec(values, p.shape.as_slice(), device)?;
            vars.insert(p.name.clone(), candle_core::Var::from_tensor(&t)?);
        }
    }
    map.data()
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .extend(vars);
    Ok(map)
}

/// A `VarBuilder` over constant tensors (a loaded model).
pub fn const_builder(tensors: HashMap<String, Tensor>, device: &Device) -> VarBuilder<'static> {
    VarBuilder::from_tensors(tensors, DType::F32, device)
}

/// Logits of the last dimension to class indices.
pub fn argmax(probs: &Tensor) -> candle_core::Result<Vec<u32>> {
    probs.argmax(D::Minus1)?.to_vec1::<u32>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arch::{Arch, NetConfig};
    use tactile_layout::Layout;

    /// The gather + matmul layer against candle's `conv2d`, region by region.
    #[test]
    fn morph_conv_matches_conv2d() {
        let layout = Layout::default_layout().unwrap();
        let dev = Device::Cpu;
        for arch in [Arch::I, Arch::IV, Arch::VII] {
            let plan = Plan::generate(&NetConfig::new(arch, 5), &layout).unwrap();
            let vm = init_varmap(&plan, 3, &dev, |_| true).unwrap();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            let conv = MorphConv::new(&plan, 0, vb.clone()).unwrap();
            let x = Tensor::rand(0f32, 1f32, (2, plan.frame_len), &dev).unwrap();
            let y = conv.forward(&x).unwrap();
            let c = &plan.convs[0];
            let map = x
                .narrow(1, 0, plan.map_len)
                .unwrap()
                .reshape((2, 3, 18, 16))
                .unwrap();
            for (ri, r) in c.regions.iter().enumerate() {
                // Rebuild the region's input map from its cells.
                let mut data = vec![0f32; 2 * 3 * r.in_h * r.in_w];
                let xv = x.to_vec2::<f32>().unwrap();
                for b in 0..2 {
                    for ch in 0..3 {
                        for (i, cell) in r.cells.iter().enumerate() {
                            if let Some((p, yy, xx)) = cell {
                                let p = &plan.input[*p as usize];
                                let off =
                                    ch * 288 + (p.row + *yy as usize) * 16 + p.col + *xx as usize;
                                data[(b * 3 + ch) * r.in_h * r.in_w + i] = xv[b][off];
                            }
                        }
                    }
                }
                let _ = &map;
                let inp = Tensor::from_vec(data, (2, 3, r.in_h, r.in_w), &dev).unwrap();
                let w = vb
                    .pp(c.prefix())
                    .pp(&r.name)
                    .get((c.out_channels, 3, r.fh, r.fw), "weight")
                    .unwrap();
                let bias = vb
                    .pp(c.prefix())
                    .pp(&r.name)
                    .get(c.out_channels, "bias")
                    .unwrap();
                let want = inp
                    .conv2d(&w, 0, 1, 1, 1)
                    .unwrap()
                    .broadcast_add(&bias.reshape((1, c.out_channels, 1, 1)).unwrap())
                    .unwrap()
                    .relu()
                    .unwrap(); // (2, out, oh, ow)
                let got = y
                    .get(ri)
                    .unwrap()
                    .reshape((2, r.out_h, r.out_w, c.out_channels))
                    .unwrap()
                    .permute((0, 3, 1, 2))
                    .unwrap();
                let diff = (want - got)
                    .unwrap()
                    .abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap();
                assert!(diff < 1e-4, "{arch} {}: {diff}", r.name);
            }
        }
    }

    /// The two halves Grad-CAM++ uses give the same logits as the forward pass, and
    /// gradients reach the input through constant (loaded) weights.
    #[test]
    fn split_forward_matches_forward_and_reaches_the_input() {
        let layout = Layout::default_layout().unwrap();
        let dev = Device::Cpu;
        for arch in [Arch::I, Arch::IV, Arch::VI] {
            let plan = Plan::generate(&NetConfig::new(arch, 5), &layout).unwrap();
            let vm = init_varmap(&plan, 2, &dev, |_| true).unwrap();
            let tensors = vm
                .data()
                .lock()
                .unwrap()
                .iter()
                .map(|(k, v)| (k.clone(), v.as_tensor().detach()))
                .collect();
            let net = MsCnn::new(&plan, const_builder(tensors, &dev)).unwrap();
            let x = candle_core::Var::from_tensor(
                &Tensor::rand(0f32, 1f32, (3, plan.frame_len), &dev).unwrap(),
            )
            .unwrap();
            let relu = |t: &Tensor| t.relu();
            let a = net.last_conv_activations(x.as_tensor(), &relu).unwrap();
            let split = net.logits_from_last_conv(&a, x.as_tensor(), &relu).unwrap();
            let whole = net.forward(x.as_tensor()).unwrap();
            let diff = (split.clone() - whole)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(diff < 1e-5, "{arch}: {diff}");
            let grads = split.sum_all().unwrap().backward().unwrap();
            let g = grads.get(x.as_tensor()).expect("a gradient for the input");
            let norm = g
                .abs()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(norm > 0.0, "{arch}: zero input gradient");
        }
    }

    #[test]
    fn init_is_seeded_and_truncated() {
        let layout = Layout::default_layout().unwrap();
        let plan = Plan::generate(&NetConfig::new(Arch::IV, 20), &layout).unwrap();
        let dev = Device::Cpu;
        let a = init_varmap(&plan, 1, &dev, |_| true).unwrap();
        let b = init_varmap(&plan, 1, &dev, |id| matches!(id, ParamId::Fc1(_))).unwrap();
        let get = |m: &VarMap, n: &str| {
            m.data().lock().unwrap()[n]
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        assert_eq!(get(&a, "fc1.weight"), get(&b, "fc1.weight"));
        let w = get(&a, "fc1.weight");
        assert!(w.iter().all(|v| v.abs() <= 0.2));
        let mean = w.iter().sum::<f32>() / w.len() as f32;
        assert!(mean.abs() < 0.01);
        assert!(b.data().lock().unwrap().get("out.weight").is_none());
    }
}
