//! The training step without candle: forward, loss, backward and Adam for one mini-batch of
//! the same network as [`MsCnn`](crate::net::MsCnn), with every buffer allocated once.
//!
//! Candle's autograd pays per operation: every forward op, every gradient and every gradient
//! sum allocates a tensor (fresh pages for the large ones), and the elementwise ops
//! (`broadcast_add` of the biases, the gradient sums, ReLU) each make one more pass over
//! memory. On this network that overhead was about three quarters of candle's training
//! time; only a quarter was the matrix products. [`PackedTrainer`] does the same arithmetic
//! with the matrix products in [`gemm`] (the kernel candle calls) and everything else fused
//! into the passes that need it.
//!
//! Layouts follow the candle path, so the two compute the same function:
//! - the input is standardised with the same shift and scale;
//! - a convolution region gathers, for each sample and output cell, its receptive field into
//!   a column of `fh * fw * in` values (taps `(ky, kx)` outermost, then input channels;
//!   padding reads 0; the plan's [`Plan::gather`] table) and multiplies it by the region's
//!   weights, kept packed as a `(fh * fw * in, out)` matrix ([`pack_conv_weight`]);
//! - activations are region-major, `(region, sample, cell, channel)`;
//! - FC1 reads the last layer's activations sample-major, then the standardised joints.
//!
//! The backward pass is the textbook one: `dW = colsᵀ · dY`, `dcols = dY · Wᵀ` scattered back
//! onto the cells the columns were gathered from, ReLU masks from the saved activations. The
//! tests compare the loss, every gradient and whole training runs against candle's autograd.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use gemm::{gemm, Parallelism};

use crate::arch::ParamKind::{Bias, Weight};
use crate::arch::{
    pack_conv_weight, unpack_conv_weight, ParamId, ParamSpec, Plan, PropertyHead, PAD,
};
use crate::Result;

/// The targets of a mini-batch.
#[derive(Debug, Clone, Copy)]
pub enum Targets<'a> {
    /// Object task: one class index per sample.
    Classes(&'a [u32]),
    /// Property task: `outputs` values (0 or 1) per sample.
    Properties(&'a [f32]),
}

/// Adam's settings (the paper's, see [`TrainOptions`](crate::TrainOptions)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamSettings {
    pub learning_rate: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

/// One parameter tensor: its values in the trainer's layout, its gradient and Adam moments.
struct Param {
    id: ParamId,
    /// The file's shape.
    shape: Vec<usize>,
    value: Vec<f32>,
    grad: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
    trainable: bool,
    /// For a convolution weight `(out, in, fh, fw)`: kept packed as `(fh * fw * in, out)`
    /// ([`pack_conv_weight`]).
    packed_conv: Option<[usize; 4]>,
}

impl Param {
    fn new(spec: ParamSpec, file: &[f32], trainable: bool) -> Param {
        let packed_conv = match spec.shape[..] {
            [o, i, fh, fw] if spec.id.is_conv_weight() => Some([o, i, fh, fw]),
            _ => None,
        };
        let value = match packed_conv {
            Some(shape) => pack_conv_weight(file, shape),
            None => file.to_vec(),
        };
        let n = if trainable { value.len() } else { 0 };
        Param {
            id: spec.id,
            shape: spec.shape,
            value,
            grad: vec![0.0; n],
            m: vec![0.0; n],
            v: vec![0.0; n],
            trainable,
            packed_conv,
        }
    }

    fn to_file(&self, values: &[f32]) -> Vec<f32> {
        match self.packed_conv {
            Some(shape) => unpack_conv_weight(values, shape),
            None => values.to_vec(),
        }
    }
}

/// The parameters of `plan` from `tensors` (file layout, checked against the plan's shapes),
/// with the index of each; `trainable` as for [`PackedTrainer::new`].
fn load_params(
    plan: &Plan,
    tensors: &HashMap<String, Tensor>,
    trainable: &dyn Fn(&ParamId) -> bool,
) -> Result<(Vec<Param>, HashMap<ParamId, usize>)> {
    let mut params = Vec::new();
    let mut index = HashMap::new();
    for p in plan.params() {
        let t = tensors
            .get(&p.name)
            .ok_or_else(|| bad(format!("no tensor {}", p.name)))?;
        if t.dims() != p.shape.as_slice() {
            return Err(bad(format!(
                "{} has shape {:?}, expected {:?}",
                p.name,
                t.dims(),
                p.shape
            )));
        }
        let values = t.flatten_all()?.to_vec1::<f32>()?;
        let train = p.id.is_trainable() && trainable(&p.id);
        index.insert(p.id.clone(), params.len());
        params.push(Param::new(p, &values, train));
    }
    Ok((params, index))
}

fn bad(reason: String) -> crate::ModelError {
    crate::ModelError::Train { reason }
}

/// One region of a convolution layer.
struct Region {
    weight: usize,
    bias: usize,
    /// Column length `fh * fw * in`.
    k: usize,
    /// Per output cell and tap: the source cell ([`Plan::gather`]; first layer: the cell of
    /// the hand-map plane; later: `source region * source cells + cell`), or [`PAD`].
    src: Vec<u32>,
    /// Where the region's columns start in the layer's column buffer, per sample of a batch:
    /// the sum of `out_cells * k` over the regions before it.
    col_offset: usize,
}

struct Conv {
    regions: Vec<Region>,
    in_ch: usize,
    out_ch: usize,
    out_cells: usize,
    first: bool,
    /// Cells of one source region (the previous layer's output cells).
    src_cells: usize,
    /// Column values per sample, all regions.
    cols_per_sample: usize,
}

impl Conv {
    /// Layer `l` (0-based) of `plan`; `id` gives a parameter's index.
    fn new(plan: &Plan, l: usize, id: &dyn Fn(ParamId) -> Result<usize>) -> Result<Conv> {
        let c = &plan.convs[l];
        let first = l == 0;
        let out_cells = c.out_cells();
        let src_cells = if first {
            plan.plane_len
        } else {
            plan.convs[l - 1].out_cells()
        };
        let mut regions = Vec::new();
        let mut col_offset = 0;
        for (ri, r) in c.regions.iter().enumerate() {
            let taps = r.fh * r.fw;
            let k = taps * c.in_channels;
            regions.push(Region {
                weight: id(c.param_id(r, Weight))?,
                bias: id(c.param_id(r, Bias))?,
                k,
                src: plan.gather(l, ri, taps)?,
                col_offset,
            });
            col_offset += out_cells * k;
        }
        Ok(Conv {
            regions,
            in_ch: c.in_channels,
            out_ch: c.out_channels,
            out_cells,
            first,
            src_cells,
            cols_per_sample: col_offset,
        })
    }

    fn out_per_sample(&self) -> usize {
        self.regions.len() * self.out_cells * self.out_ch
    }
}

/// Forward, backward and Adam for one network; see the module docs.
pub struct PackedTrainer {
    params: Vec<Param>,
    convs: Vec<Conv>,
    shift: Option<(usize, usize)>,
    fc1_w: usize,
    fc1_b: usize,
    out_w: usize,
    out_b: usize,
    frame_len: usize,
    map_len: usize,
    plane_len: usize,
    joints: usize,
    fc1: usize,
    fc1_in: usize,
    outputs: usize,
    /// How property outputs are scored and trained (sigmoids, or a softmax per property).
    property_head: PropertyHead,
    max_batch: usize,
    /// Whether the convolution layers get gradients (not when they were transferred).
    train_convs: bool,
    adam: AdamSettings,
    t: i32,
    parallelism: Parallelism,
    // Buffers, sized for `max_batch`.
    xs: Vec<f32>,
    cols: Vec<Vec<f32>>,
    acts: Vec<Vec<f32>>,
    dacts: Vec<Vec<f32>>,
    dcols: Vec<f32>,
    features: Vec<f32>,
    dfeatures: Vec<f32>,
    hidden: Vec<f32>,
    dhidden: Vec<f32>,
    logits: Vec<f32>,
    dlogits: Vec<f32>,
}

/// Loss and correct predictions of a batch, summed over its samples (correct counts a
/// property sample's nine outputs as ninths, like the candle path).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchResult {
    /// Mean loss over the batch.
    pub loss: f64,
    pub correct: f64,
}

impl PackedTrainer {
    /// A trainer for `plan` starting from `tensors` (every parameter of the plan, file
    /// layout). Parameters `trainable` selects get gradients and Adam updates; the input
    /// standardisation never does. Batches hold at most `max_batch` samples. `threads` > 1
    /// splits the matrix products over that many rayon threads.
    pub fn new(
        plan: &Plan,
        tensors: &HashMap<String, Tensor>,
        trainable: impl Fn(&ParamId) -> bool,
        max_batch: usize,
        adam: AdamSettings,
        threads: usize,
    ) -> Result<PackedTrainer> {
        let (params, index) = load_params(plan, tensors, &trainable)?;
        let id = |p: ParamId| {
            index
                .get(&p)
                .copied()
                .ok_or_else(|| bad(format!("no parameter {p}")))
        };
        let shift = if plan.config.standardize {
            Some((id(ParamId::InputShift)?, id(ParamId::InputScale)?))
        } else {
            None
        };
        let convs = (0..plan.convs.len())
            .map(|l| Conv::new(plan, l, &id))
            .collect::<Result<Vec<_>>>()?;
        let train_convs = convs
            .iter()
            .flat_map(|c| &c.regions)
            .any(|r| params[r.weight].trainable || params[r.bias].trainable);
        let b = max_batch.max(1);
        let (fc1, fc1_in, outputs) = (plan.config.fc1, plan.fc1_in(), plan.config.outputs);
        let cols = convs
            .iter()
            .map(|c| vec![0.0; b * c.cols_per_sample])
            .collect();
        let acts: Vec<Vec<f32>> = convs
            .iter()
            .map(|c| vec![0.0; b * c.out_per_sample()])
            .collect();
        let dacts = if train_convs {
            acts.clone()
        } else {
            Vec::new()
        };
        let dcols_len = if train_convs {
            convs
                .iter()
                .map(|c| b * c.cols_per_sample)
                .max()
                .unwrap_or(0)
        } else {
            0
        };
        Ok(PackedTrainer {
            property_head: plan.config.property_head,
            fc1_w: id(ParamId::Fc1(Weight))?,
            fc1_b: id(ParamId::Fc1(Bias))?,
            out_w: id(ParamId::Out(Weight))?,
            out_b: id(ParamId::Out(Bias))?,
            params,
            convs,
            shift,
            frame_len: plan.frame_len,
            map_len: plan.map_len,
            plane_len: plan.plane_len,
            joints: plan.joints(),
            fc1,
            fc1_in,
            outputs,
            max_batch: b,
            train_convs,
            adam,
            t: 0,
            parallelism: if threads > 1 {
                Parallelism::Rayon(threads)
            } else {
                Parallelism::None
            },
            xs: vec![0.0; b * plan.frame_len],
            cols,
            acts,
            dacts,
            dcols: vec![0.0; dcols_len],
            features: vec![0.0; b * fc1_in],
            dfeatures: vec![0.0; if train_convs { b * fc1_in } else { 0 }],
            hidden: vec![0.0; b * fc1],
            dhidden: vec![0.0; b * fc1],
            logits: vec![0.0; b * outputs],
            dlogits: vec![0.0; b * outputs],
        })
    }

    /// Largest batch [`PackedTrainer::step`] and [`PackedTrainer::evaluate`] take.
    pub fn max_batch(&self) -> usize {
        self.max_batch
    }

    /// One training step on the frames `xs` (`batch * frame_len` values): forward, loss,
    /// gradients, then one Adam update of every trainable parameter.
    pub fn step(&mut self, xs: &[f32], targets: Targets) -> Result<BatchResult> {
        let r = self.gradients(xs, targets)?;
        self.adam_step();
        Ok(r)
    }

    /// Loss and correct predictions on `xs`, parameters unchanged.
    pub fn evaluate(&mut self, xs: &[f32], targets: Targets) -> Result<BatchResult> {
        let batch = self.batch_of(xs)?;
        self.forward(xs, batch);
        self.loss(batch, targets, false)
    }

    /// The logits of the last forward pass, `(batch, outputs)`.
    pub fn logits(&self, batch: usize) -> &[f32] {
        &self.logits[..batch * self.outputs]
    }

    /// Forward, loss and the gradient of every trainable parameter, without updating them
    /// (see [`PackedTrainer::gradient`]).
    pub fn gradients(&mut self, xs: &[f32], targets: Targets) -> Result<BatchResult> {
        let batch = self.batch_of(xs)?;
        self.forward(xs, batch);
        let r = self.loss(batch, targets, true)?;
        self.backward(batch);
        Ok(r)
    }

    /// The last computed gradient of parameter `id`, in the file's layout; `None` for an
    /// unknown or untrained parameter.
    pub fn gradient(&self, id: &ParamId) -> Option<Vec<f32>> {
        let p = self.params.iter().find(|p| &p.id == id)?;
        p.trainable.then(|| p.to_file(&p.grad))
    }

    /// Every parameter as a tensor in the file's layout.
    pub fn tensors(&self, device: &Device) -> Result<HashMap<String, Tensor>> {
        let mut m = HashMap::new();
        for p in &self.params {
            let t = Tensor::from_vec(p.to_file(&p.value), p.shape.as_slice(), device)?;
            m.insert(p.id.to_string(), t);
        }
        Ok(m)
    }

    fn batch_of(&self, xs: &[f32]) -> Result<usize> {
        let batch = xs.len() / self.frame_len.max(1);
        if batch == 0 || batch > self.max_batch || batch * self.frame_len != xs.len() {
            return Err(crate::ModelError::Train {
                reason: format!(
                    "a batch of {} values is not 1 to {} frames of {}",
                    xs.len(),
                    self.max_batch,
                    self.frame_len
                ),
            });
        }
        Ok(batch)
    }

    fn forward(&mut self, input: &[f32], batch: usize) {
        let n = batch * self.frame_len;
        let xs = &mut self.xs[..n];
        xs.copy_from_slice(input);
        if let Some((shift, scale)) = self.shift {
            let (shift, scale) = (&self.params[shift].value, &self.params[scale].value);
            for row in xs.chunks_exact_mut(self.frame_len) {
                for ((v, s), k) in row.iter_mut().zip(shift).zip(scale) {
                    *v = (*v - s) * k;
                }
            }
        }
        for l in 0..self.convs.len() {
            self.gather(l, batch);
            let conv = &self.convs[l];
            let (oc, out) = (conv.out_cells, conv.out_ch);
            let rows = batch * oc;
            let act = &mut self.acts[l];
            for (r, region) in conv.regions.iter().enumerate() {
                let cols = &self.cols[l][batch * region.col_offset..][..rows * region.k];
                let y = &mut act[r * rows * out..(r + 1) * rows * out];
                let w = &self.params[region.weight].value;
                matmul(
                    y,
                    (rows, out, region.k),
                    (cols, region.k, 1),
                    (w, out, 1),
                    self.parallelism,
                );
                bias_relu(y, &self.params[region.bias].value, true);
            }
        }
        // FC1's input: the last activations sample-major, then the joints.
        let fin = self.fc1_in;
        let feats = &mut self.features[..batch * fin];
        if let Some(last) = self.convs.last() {
            let (oc, ch, regions) = (last.out_cells, last.out_ch, last.regions.len());
            let act = &self.acts[self.convs.len() - 1];
            let per = oc * ch;
            for b in 0..batch {
                let f = &mut feats[b * fin..(b + 1) * fin];
                for r in 0..regions {
                    let src = (r * batch + b) * per;
                    f[r * per..(r + 1) * per].copy_from_slice(&act[src..src + per]);
                }
            }
        }
        let conv_len = fin - self.joints;
        for b in 0..batch {
            let x = &self.xs[b * self.frame_len + self.map_len..(b + 1) * self.frame_len];
            feats[b * fin + conv_len..(b + 1) * fin].copy_from_slice(x);
        }
        let hidden = &mut self.hidden[..batch * self.fc1];
        // hidden = feats · W1ᵀ, W1 `(fc1, fin)`.
        matmul(
            hidden,
            (batch, self.fc1, fin),
            (feats, fin, 1),
            (&self.params[self.fc1_w].value, 1, fin),
            self.parallelism,
        );
        bias_relu(hidden, &self.params[self.fc1_b].value, true);
        let logits = &mut self.logits[..batch * self.outputs];
        matmul(
            logits,
            (batch, self.outputs, self.fc1),
            (hidden, self.fc1, 1),
            (&self.params[self.out_w].value, 1, self.fc1),
            self.parallelism,
        );
        bias_relu(logits, &self.params[self.out_b].value, false);
    }

    /// The columns of layer `l` from the standardised input or the previous activations.
    fn gather(&mut self, l: usize, batch: usize) {
        let conv = &self.convs[l];
        let cols = &mut self.cols[l];
        let (oc, ch) = (conv.out_cells, conv.in_ch);
        for region in &conv.regions {
            let base = batch * region.col_offset;
            for b in 0..batch {
                let col = &mut cols[base + b * oc * region.k..base + (b + 1) * oc * region.k];
                for (cell, &s) in col.chunks_exact_mut(ch).zip(&region.src) {
                    if s == PAD {
                        cell.fill(0.0);
                    } else if conv.first {
                        let x = &self.xs[b * self.frame_len..];
                        for (c, v) in cell.iter_mut().enumerate() {
                            *v = x[c * self.plane_len + s as usize];
                        }
                    } else {
                        let (sr, sc) = (s as usize / conv.src_cells, s as usize % conv.src_cells);
                        let at = ((sr * batch + b) * conv.src_cells + sc) * ch;
                        cell.copy_from_slice(&self.acts[l - 1][at..at + ch]);
                    }
                }
            }
        }
    }

    /// The mean loss and correct count of the last forward pass; with `grad`, the gradient of
    /// the mean loss with respect to the logits into `dlogits`.
    fn loss(&mut self, batch: usize, targets: Targets, grad: bool) -> Result<BatchResult> {
        let k = self.outputs;
        let logits = &self.logits[..batch * k];
        let dl = &mut self.dlogits[..batch * k];
        let (mut loss, mut correct) = (0.0f64, 0.0f64);
        match targets {
            Targets::Classes(y) => {
                if y.len() != batch || y.iter().any(|&c| c as usize >= k) {
                    return Err(crate::ModelError::Train {
                        reason: format!("{} class targets below {k} for {batch} frames", y.len()),
                    });
                }
                let inv = 1.0 / batch as f32;
                for b in 0..batch {
                    let z = &logits[b * k..(b + 1) * k];
                    let (mut arg, mut max) = (0, f32::NEG_INFINITY);
                    for (j, &v) in z.iter().enumerate() {
                        if v > max {
                            (arg, max) = (j, v);
                        }
                    }
                    let sum: f32 = z.iter().map(|&v| (v - max).exp()).sum();
                    let lse = max + sum.ln();
                    let c = y[b] as usize;
                    loss += (lse - z[c]) as f64;
                    correct += (arg == c) as u8 as f64;
                    if grad {
                        for (j, (d, &v)) in dl[b * k..(b + 1) * k].iter_mut().zip(z).enumerate() {
                            *d = ((v - lse).exp() - (j == c) as u8 as f32) * inv;
                        }
                    }
                }
                loss /= batch as f64;
            }
            Targets::Properties(t) => {
                if t.len() != batch * k {
                    return Err(crate::ModelError::Train {
                        reason: format!("{} property targets for {batch} frames of {k}", t.len()),
                    });
                }
                let mut ok = 0usize;
                match self.property_head {
                    PropertyHead::Sigmoid => {
                        let inv = 1.0 / (batch * k) as f32;
                        for ((&z, &y), d) in logits.iter().zip(t).zip(dl.iter_mut()) {
                            // max(z, 0) - z y + log(1 + exp(-|z|)), as the candle path
                            // computes it.
                            loss += (z.max(0.0) - z * y + (-z.abs()).exp().ln_1p()) as f64;
                            ok += (((z > 0.0) as u8 as f32) == y) as usize;
                            if grad {
                                *d = (1.0 / (1.0 + (-z).exp()) - y) * inv;
                            }
                        }
                        loss /= (batch * k) as f64;
                    }
                    PropertyHead::Softmax => {
                        // One cross-entropy per property over its three levels, averaged
                        // over the batch's properties; the gradient is softmax - target.
                        let g = tactile_core::PROPERTY_LEVELS.len();
                        let groups = batch * k / g;
                        let inv = 1.0 / groups as f32;
                        for ((z, y), d) in logits.chunks(g).zip(t.chunks(g)).zip(dl.chunks_mut(g)) {
                            let max = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                            let lse = max + z.iter().map(|&v| (v - max).exp()).sum::<f32>().ln();
                            for ((&zj, &yj), dj) in z.iter().zip(y).zip(d.iter_mut()) {
                                let p = (zj - lse).exp();
                                loss -= (yj * (zj - lse)) as f64;
                                ok += (((p > 0.5) as u8 as f32) == yj) as usize;
                                if grad {
                                    *dj = (p - yj) * inv;
                                }
                            }
                        }
                        loss /= groups as f64;
                    }
                }
                correct = ok as f64 / 9.0;
            }
        }
        Ok(BatchResult { loss, correct })
    }

    /// The gradients of the last forward pass from the logits' gradient in `dlogits`.
    fn backward(&mut self, batch: usize) {
        self.backward_head(batch);
        if !self.train_convs {
            return;
        }
        self.backward_to_last_conv(batch);
        for l in (0..self.convs.len()).rev() {
            self.backward_conv(l, batch);
            if l > 0 {
                self.scatter_columns(l, batch);
            }
        }
    }

    /// The output layer and FC1: their weight gradients, and the gradient of FC1's output
    /// (masked by its ReLU) into `dhidden`.
    fn backward_head(&mut self, batch: usize) {
        let (k, fc1, fin) = (self.outputs, self.fc1, self.fc1_in);
        let par = self.parallelism;
        let dl = &self.dlogits[..batch * k];
        let hidden = &self.hidden[..batch * fc1];
        // Output layer: dWo = dZᵀ · H, dbo = Σ dZ, dH = dZ · Wo masked by ReLU.
        let (w, b) = (self.out_w, self.out_b);
        weight_grads(
            &mut self.params,
            (w, b),
            Rows::Out,
            (dl, k),
            (hidden, fc1),
            par,
        );
        let dh = &mut self.dhidden[..batch * fc1];
        let wo = &self.params[w].value;
        matmul(dh, (batch, fc1, k), (dl, k, 1), (wo, fc1, 1), par);
        for (d, &h) in dh.iter_mut().zip(hidden) {
            if h <= 0.0 {
                *d = 0.0;
            }
        }
        let dh = &self.dhidden[..batch * fc1];
        let feats = &self.features[..batch * fin];
        let (w, b) = (self.fc1_w, self.fc1_b);
        weight_grads(
            &mut self.params,
            (w, b),
            Rows::Out,
            (dh, fc1),
            (feats, fin),
            par,
        );
    }

    /// `dF = dH · W1`, the conv part only, scattered back region-major onto the last conv
    /// layer's output gradient.
    fn backward_to_last_conv(&mut self, batch: usize) {
        let (fc1, fin) = (self.fc1, self.fc1_in);
        let conv_len = fin - self.joints;
        let dh = &self.dhidden[..batch * fc1];
        let df = &mut self.dfeatures[..batch * conv_len];
        matmul(
            df,
            (batch, conv_len, fc1),
            (dh, fc1, 1),
            (&self.params[self.fc1_w].value, fin, 1),
            self.parallelism,
        );
        let nl = self.convs.len();
        let last = &self.convs[nl - 1];
        let per = last.out_cells * last.out_ch;
        let dact = &mut self.dacts[nl - 1];
        for b in 0..batch {
            for r in 0..last.regions.len() {
                let dst = (r * batch + b) * per;
                dact[dst..dst + per]
                    .copy_from_slice(&df[b * conv_len + r * per..b * conv_len + (r + 1) * per]);
            }
        }
    }

    /// Conv layer `l` from its output gradient in `dacts[l]`: ReLU mask, weight gradients,
    /// and (not for the first layer) the column gradients into `dcols`.
    fn backward_conv(&mut self, l: usize, batch: usize) {
        let par = self.parallelism;
        let conv = &self.convs[l];
        let (oc, out) = (conv.out_cells, conv.out_ch);
        let rows = batch * oc;
        let n = batch * conv.out_per_sample();
        // ReLU: no gradient where the output was clipped.
        let (dact, act) = (&mut self.dacts[l][..n], &self.acts[l][..n]);
        for (d, &a) in dact.iter_mut().zip(act) {
            if a <= 0.0 {
                *d = 0.0;
            }
        }
        for (r, region) in conv.regions.iter().enumerate() {
            let dy = &self.dacts[l][r * rows * out..(r + 1) * rows * out];
            let cols = &self.cols[l][batch * region.col_offset..][..rows * region.k];
            let (w, b) = (region.weight, region.bias);
            weight_grads(
                &mut self.params,
                (w, b),
                Rows::In,
                (dy, out),
                (cols, region.k),
                par,
            );
            let w = &self.params[w];
            if l > 0 {
                let dc = &mut self.dcols[batch * region.col_offset..][..rows * region.k];
                matmul(
                    dc,
                    (rows, region.k, out),
                    (dy, out, 1),
                    (&w.value, 1, out),
                    par,
                );
            }
        }
    }

    /// Scatters conv layer `l`'s column gradients onto the output gradient of layer `l - 1`,
    /// each onto the cell [`PackedTrainer::gather`] read it from.
    fn scatter_columns(&mut self, l: usize, batch: usize) {
        let conv = &self.convs[l];
        let oc = conv.out_cells;
        let (head, _) = self.dacts.split_at_mut(l);
        let prev = &mut head[l - 1][..batch * self.convs[l - 1].out_per_sample()];
        prev.fill(0.0);
        let ch = conv.in_ch;
        for region in &conv.regions {
            let base = batch * region.col_offset;
            for b in 0..batch {
                let dc = &self.dcols[base + b * oc * region.k..base + (b + 1) * oc * region.k];
                for (cell, &s) in dc.chunks_exact(ch).zip(&region.src) {
                    if s == PAD {
                        continue;
                    }
                    let (sr, sc) = (s as usize / conv.src_cells, s as usize % conv.src_cells);
                    let at = ((sr * batch + b) * conv.src_cells + sc) * ch;
                    for (d, &g) in prev[at..at + ch].iter_mut().zip(cell) {
                        *d += g;
                    }
                }
            }
        }
    }

    /// Adam (Kingma & Ba) on every trainable parameter, folded as the candle path's
    /// optimiser folds it: `lr_t = lr / (1 - beta1^t)`, `v_hat = v / (1 - beta2^t)`.
    fn adam_step(&mut self) {
        self.t += 1;
        let a = self.adam;
        let (b1, b2) = (a.beta1 as f32, a.beta2 as f32);
        let lr_t = (a.learning_rate / (1.0 - a.beta1.powi(self.t))) as f32;
        let inv_c2 = (1.0 / (1.0 - a.beta2.powi(self.t))) as f32;
        let eps = a.eps as f32;
        for p in self.params.iter_mut().filter(|p| p.trainable) {
            for (((theta, &g), m), v) in p
                .value
                .iter_mut()
                .zip(&p.grad)
                .zip(p.m.iter_mut())
                .zip(p.v.iter_mut())
            {
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                *theta -= lr_t * *m / ((*v * inv_c2).sqrt() + eps);
            }
        }
    }
}

/// How a weight matrix is stored: rows by output (`(out, in)`, the linear layers) or by input
/// (`(in, out)`, the packed convolution weights).
#[derive(Clone, Copy)]
enum Rows {
    Out,
    In,
}

/// The gradients of a trainable affine map `y = W x + b` from a batch of output gradients
/// `dy` (`(batch, out)`) and inputs `x` (`(batch, in)`), each given with its width: `dW = dyᵀ x`
/// (or `xᵀ dy` for [`Rows::In`]) and `db = Σ dy`. Nothing for a constant one.
fn weight_grads(
    params: &mut [Param],
    (w, b): (usize, usize),
    rows: Rows,
    (dy, out): (&[f32], usize),
    (x, inputs): (&[f32], usize),
    par: Parallelism,
) {
    if !params[w].trainable {
        return;
    }
    let batch = dy.len() / out.max(1);
    let grad = &mut params[w].grad;
    match rows {
        Rows::Out => matmul(
            grad,
            (out, inputs, batch),
            (dy, 1, out),
            (x, inputs, 1),
            par,
        ),
        Rows::In => matmul(
            grad,
            (inputs, out, batch),
            (x, 1, inputs),
            (dy, out, 1),
            par,
        ),
    }
    column_sums(dy, out, &mut params[b].grad);
}

/// `y += bias` per row (`bias.len()` columns), then ReLU when `relu`.
fn bias_relu(y: &mut [f32], bias: &[f32], relu: bool) {
    for row in y.chunks_exact_mut(bias.len()) {
        for (v, &b) in row.iter_mut().zip(bias) {
            *v += b;
            if relu && *v < 0.0 {
                *v = 0.0;
            }
        }
    }
}

/// `out[j] = Σ_i m[i * cols + j]`.
fn column_sums(m: &[f32], cols: usize, out: &mut [f32]) {
    out.fill(0.0);
    for row in m.chunks_exact(cols) {
        for (o, &v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
}

/// `dst (m, n) = lhs (m, k) · rhs (k, n)`, `dst` row-major and contiguous; `lhs` and `rhs`
/// given as `(values, row stride, column stride)`, so a transposed operand is a stride swap.
fn matmul(
    dst: &mut [f32],
    (m, n, k): (usize, usize, usize),
    (lhs, lhs_rs, lhs_cs): (&[f32], usize, usize),
    (rhs, rhs_rs, rhs_cs): (&[f32], usize, usize),
    parallelism: Parallelism,
) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        dst[..m * n].fill(0.0);
        return;
    }
    // The products below read and write inside these bounds only.
    assert!(dst.len() >= m * n, "matmul destination too small");
    assert!(
        lhs.len() > (m - 1) * lhs_rs + (k - 1) * lhs_cs,
        "matmul left operand too small"
    );
    assert!(
        rhs.len() > (k - 1) * rhs_rs + (n - 1) * rhs_cs,
        "matmul right operand too small"
    );
    // SAFETY: the asserts above bound every index gemm computes from these dimensions and
    // strides; `dst` does not overlap the operands (it is borrowed mutably).
    unsafe {
        gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arch::{Arch, NetConfig, Output};
    use crate::net::{const_builder, init_varmap, MsCnn};
    use crate::packed::tests::values;
    use crate::train::loss;
    use crate::Task;
    use candle_core::{DType, Module};
    use candle_nn::VarBuilder;
    use tactile_layout::Layout;

    const ADAM: AdamSettings = AdamSettings {
        learning_rate: 1e-3,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
    };

    struct Case {
        plan: Plan,
        tensors: HashMap<String, Tensor>,
        frames: Vec<f32>,
        classes: Vec<u32>,
        properties: Vec<f32>,
        batch: usize,
    }

    /// A network of `arch` with seeded initial weights, a non-trivial standardisation, and a
    /// batch of frames with zeros (so ReLUs clip and padding matters) and targets.
    fn case(arch: Arch, outputs: usize, batch: usize, seed: u32) -> Case {
        case_with(arch, outputs, batch, seed, PropertyHead::Sigmoid)
    }

    /// [`case`] with a property head; the softmax head's targets are one level per property.
    fn case_with(arch: Arch, outputs: usize, batch: usize, seed: u32, head: PropertyHead) -> Case {
        let layout = Layout::default_layout().expect("default layout");
        let config = NetConfig {
            // Every other case without the standardisation.
            standardize: seed % 2 == 1,
            property_head: head,
            ..NetConfig::new(arch, outputs)
        };
        let plan = Plan::generate(&config, &layout).expect("plan");
        let dev = Device::Cpu;
        let vm = init_varmap(&plan, seed as u64, &dev, |_| true).expect("init");
        let mut tensors: HashMap<String, Tensor> = vm
            .data()
            .lock()
            .expect("varmap")
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().copy().expect("copy")))
            .collect();
        let n = plan.frame_len;
        let shift: Vec<f32> = values(n, seed + 1).iter().map(|v| v * 0.1).collect();
        let scale: Vec<f32> = values(n, seed + 2).iter().map(|v| 1.0 + 0.5 * v).collect();
        if plan.config.standardize {
            tensors.insert(
                "input.shift".into(),
                Tensor::from_vec(shift, n, &dev).expect("shift"),
            );
            tensors.insert(
                "input.scale".into(),
                Tensor::from_vec(scale, n, &dev).expect("scale"),
            );
        }
        let frames: Vec<f32> = values(batch * n, seed + 3)
            .into_iter()
            .enumerate()
            .map(|(i, v)| if i % 7 == 0 { 0.0 } else { v })
            .collect();
        let classes = (0..batch as u32)
            .map(|i| (i * 7 + seed) % outputs as u32)
            .collect();
        let properties = match head {
            PropertyHead::Sigmoid => values(batch * outputs, seed + 4)
                .into_iter()
                .map(|v| (v > 0.0) as u8 as f32)
                .collect(),
            PropertyHead::Softmax => values(batch * outputs / 3, seed + 4)
                .into_iter()
                .flat_map(|v| {
                    let level = ((v + 1.0) * 1.5).clamp(0.0, 2.0) as usize;
                    (0..3).map(move |j| (j == level) as u8 as f32)
                })
                .collect(),
        };
        Case {
            plan,
            tensors,
            frames,
            classes,
            properties,
            batch,
        }
    }

    /// Candle's loss and gradients for the parameters `trainable` selects (the others are
    /// constants, as in transfer learning).
    fn candle_gradients(
        c: &Case,
        task: Task,
        trainable: impl Fn(&ParamId) -> bool,
    ) -> (f32, HashMap<String, Vec<f32>>) {
        let dev = Device::Cpu;
        let (vars, consts): (HashMap<_, _>, HashMap<_, _>) = c
            .tensors
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .partition(|(k, _)| {
                let id = ParamId::parse(k).expect("a parameter key");
                id.is_trainable() && trainable(&id)
            });
        let varmap = candle_nn::VarMap::new();
        {
            let mut data = varmap.data().lock().expect("varmap");
            for (k, v) in &vars {
                data.insert(k.clone(), candle_core::Var::from_tensor(v).expect("var"));
            }
        }
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let conv_frozen = !vars.keys().any(|k| Plan::is_conv_param(k));
        let net = if conv_frozen {
            MsCnn::new_parts(&c.plan, const_builder(consts.clone(), &dev), vb)
        } else {
            let mut net = MsCnn::new(&c.plan, vb).expect("net");
            if let (Some(shift), Some(scale)) =
                (consts.get("input.shift"), consts.get("input.scale"))
            {
                net.set_input(shift, scale).expect("input");
            }
            Ok(net)
        }
        .expect("net");
        let x = Tensor::from_vec(c.frames.clone(), (c.batch, c.plan.frame_len), &dev).expect("x");
        let y = match task {
            Task::Object => Tensor::from_vec(c.classes.clone(), c.batch, &dev),
            Task::Properties => {
                Tensor::from_vec(c.properties.clone(), (c.batch, c.plan.config.outputs), &dev)
            }
        }
        .expect("y");
        let output = Output::of(task, &c.plan.config);
        let l = loss(output, &net.forward(&x).expect("forward"), &y).expect("loss");
        let grads = l.backward().expect("backward");
        let data = varmap.data().lock().expect("varmap");
        let g = data
            .iter()
            .filter_map(|(k, v)| {
                let g = grads.get(v.as_tensor())?;
                Some((k.clone(), g.flatten_all().ok()?.to_vec1::<f32>().ok()?))
            })
            .collect();
        (l.to_scalar::<f32>().expect("scalar"), g)
    }

    fn targets(c: &Case, task: Task) -> Targets<'_> {
        match task {
            Task::Object => Targets::Classes(&c.classes),
            Task::Properties => Targets::Properties(&c.properties),
        }
    }

    /// `a` and `b` agree within `tol` of the larger magnitude of `b` (gradients of one
    /// tensor vary by orders of magnitude; the summation order differs between the two).
    fn assert_close(name: &str, a: &[f32], b: &[f32], tol: f32) {
        assert_eq!(a.len(), b.len(), "{name}: lengths");
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-12);
        let worst = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        assert!(
            worst <= tol * scale,
            "{name}: max difference {worst:e} against magnitude {scale:e}"
        );
    }

    fn check(arch: Arch, task: Task, transfer: bool) {
        check_head(arch, task, transfer, PropertyHead::Sigmoid);
    }

    fn check_head(arch: Arch, task: Task, transfer: bool, head: PropertyHead) {
        let outputs = if task == Task::Object { 20 } else { 9 };
        let c = case_with(arch, outputs, 13, arch as u32 + 5, head);
        let trainable = |id: &ParamId| !(transfer && id.is_feature());
        let (want_loss, want) = candle_gradients(&c, task, trainable);
        let mut t =
            PackedTrainer::new(&c.plan, &c.tensors, trainable, 16, ADAM, 1).expect("trainer");
        let got = t
            .gradients(&c.frames, targets(&c, task))
            .expect("gradients");
        assert!(
            (got.loss - want_loss as f64).abs() <= 1e-5 * (1.0 + want_loss.abs() as f64),
            "{arch} {task:?}: loss {} against candle's {want_loss}",
            got.loss
        );
        let mut checked = 0;
        for p in c.plan.params() {
            match (t.gradient(&p.id), want.get(&p.name)) {
                (Some(g), Some(w)) => {
                    assert_close(&format!("{arch} {task:?} {}", p.name), &g, w, 1e-4);
                    checked += 1;
                }
                (None, None) => {}
                (g, w) => panic!(
                    "{arch} {}: fast has a gradient {}, candle {}",
                    p.name,
                    g.is_some(),
                    w.is_some()
                ),
            }
        }
        let expected = c
            .plan
            .params()
            .iter()
            .filter(|p| p.id.is_trainable() && trainable(&p.id))
            .count();
        assert_eq!(checked, expected, "{arch}: gradients compared");
    }

    /// Loss and every parameter's gradient against candle's autograd, for every
    /// architecture (their gathers, paddings and region sizes differ).
    #[test]
    fn gradients_match_candle_on_every_architecture() {
        for arch in Arch::ALL {
            check(arch, Task::Object, false);
        }
    }

    #[test]
    fn property_gradients_match_candle() {
        check(Arch::IV, Task::Properties, false);
        check(Arch::VIII, Task::Properties, false);
    }

    /// The softmax-per-property head: its cross-entropy and gradients against candle's
    /// log-softmax and autograd, with and without transfer.
    #[test]
    fn softmax_head_gradients_match_candle() {
        check_head(Arch::IV, Task::Properties, false, PropertyHead::Softmax);
        check_head(Arch::II, Task::Properties, true, PropertyHead::Softmax);
    }

    /// Transfer learning: the conv layers are constants and get no gradient; the head's
    /// gradients still match.
    #[test]
    fn transfer_gradients_match_candle_with_frozen_convs() {
        check(Arch::IV, Task::Properties, true);
        check(Arch::II, Task::Object, true);
    }

    /// Forward logits against the candle graph, and the packed conv layout round-trips.
    #[test]
    fn logits_and_tensors_round_trip() {
        let c = case(Arch::V, 20, 5, 3);
        let mut t = PackedTrainer::new(&c.plan, &c.tensors, |_| true, 8, ADAM, 1).expect("trainer");
        t.evaluate(&c.frames, targets(&c, Task::Object))
            .expect("evaluate");
        let net = MsCnn::new(&c.plan, const_builder(c.tensors.clone(), &Device::Cpu)).expect("net");
        let x = Tensor::from_vec(c.frames.clone(), (5, c.plan.frame_len), &Device::Cpu).expect("x");
        let want = net
            .forward(&x)
            .expect("forward")
            .flatten_all()
            .expect("flat")
            .to_vec1::<f32>()
            .expect("vec");
        assert_close("logits", t.logits(5), &want, 1e-5);
        let back = t.tensors(&Device::Cpu).expect("tensors");
        for (k, v) in &c.tensors {
            let a = back[k]
                .flatten_all()
                .expect("flat")
                .to_vec1::<f32>()
                .expect("vec");
            let b = v
                .flatten_all()
                .expect("flat")
                .to_vec1::<f32>()
                .expect("vec");
            assert_eq!(a, b, "{k}");
        }
    }

    /// A step moves every trainable parameter the way Adam's first step does (by the
    /// learning rate, against the gradient's sign) and leaves the constants alone.
    #[test]
    fn one_adam_step_moves_against_the_gradient() {
        let c = case(Arch::IV, 9, 10, 8);
        let frozen = |id: &ParamId| !id.is_feature();
        let mut t = PackedTrainer::new(&c.plan, &c.tensors, frozen, 10, ADAM, 1).expect("trainer");
        t.gradients(&c.frames, targets(&c, Task::Properties))
            .expect("gradients");
        let grads: HashMap<String, Vec<f32>> = c
            .plan
            .params()
            .iter()
            .filter_map(|p| Some((p.name.clone(), t.gradient(&p.id)?)))
            .collect();
        t.step(&c.frames, targets(&c, Task::Properties))
            .expect("step");
        let after = t.tensors(&Device::Cpu).expect("tensors");
        for (k, before) in &c.tensors {
            let a = after[k]
                .flatten_all()
                .expect("flat")
                .to_vec1::<f32>()
                .expect("vec");
            let b = before
                .flatten_all()
                .expect("flat")
                .to_vec1::<f32>()
                .expect("vec");
            match grads.get(k) {
                None => assert_eq!(a, b, "{k} is constant"),
                Some(g) => {
                    for ((x, y), g) in a.iter().zip(&b).zip(g) {
                        if g.abs() > 1e-6 {
                            let moved = (x - y) / ADAM.learning_rate as f32;
                            assert!(
                                (moved + g.signum()).abs() < 0.05,
                                "{k}: moved {moved} for gradient {g}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_batch_of_the_wrong_size_is_an_error() {
        let c = case(Arch::I, 20, 4, 1);
        let mut t = PackedTrainer::new(&c.plan, &c.tensors, |_| true, 4, ADAM, 1).expect("trainer");
        assert!(t.step(&c.frames[1..], targets(&c, Task::Object)).is_err());
        assert!(t.step(&[], targets(&c, Task::Object)).is_err());
        let bad = [0u32, 1, 2, 99];
        assert!(t.step(&c.frames, Targets::Classes(&bad)).is_err());
        let big = case(Arch::I, 20, 5, 1);
        assert!(t
            .evaluate(&big.frames, Targets::Classes(&big.classes))
            .is_err());
    }
}
