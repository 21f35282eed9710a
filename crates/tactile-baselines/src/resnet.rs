//! ResNet-18 on the hand map (the paper's Fig. 9(b) CNN baseline), trained here and run for
//! evaluation by candle's own ResNet-18 ([`candle_transformers::models::resnet`]).
//!
//! candle's ResNet runs its batch norms in inference mode only, so it cannot be trained as
//! ResNets are. [`TrainNet`] is the same network, parameter for parameter and under the same
//! names, with batch norms that normalise by the batch and update their running statistics
//! while training. After training, the test samples go through candle's
//! `resnet18_no_final_layer` built on the trained parameters; a test holds the two networks
//! to the same outputs.
//!
//! Input: the frame's hand map, `channels x rows x cols` (3 x 18 x 16 for the default
//! layout), standardised per value like the other baselines, and squared with zero cells
//! (18 x 18) on the right or bottom. The joint values join the 512 pooled features at the
//! output layer, as they join the MS-CNN at FC1, so both see the same frame. On an 18 x 18
//! map the stem (7 x 7, stride 2) and the max pool leave 5 x 5 cells, and the last stage
//! works on a single cell.
//!
//! Two limits of candle 0.9.2's backward pass shape the training network: `max_pool2d` has no
//! gradient when the window is not the stride (ResNet's is 3 with stride 2), so
//! [`TrainNet`] takes the maximum of the nine strided taps instead (the same values); and
//! `conv2d`'s gradient applies the output padding worked out for the rows to the columns too,
//! which gives a wrongly shaped gradient for a strided convolution on a map that is not
//! square, hence the squared map.

use candle_core::{DType, Tensor, D};
use candle_nn::{batch_norm, BatchNorm, Conv2d, Conv2dConfig, Linear, Optimizer, VarBuilder};
use candle_nn::{ParamsAdamW, VarMap};
use rand::distr::Uniform;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Channels, rows and columns of the hand map at the start of each frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MapShape {
    pub channels: usize,
    pub rows: usize,
    pub cols: usize,
}

impl MapShape {
    pub fn len(&self) -> usize {
        self.channels * self.rows * self.cols
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Output width of candle's ResNet-18 feature extractor.
pub const FEATURES: usize = 512;
/// Input channels candle's ResNet-18 stem takes.
pub const INPUT_CHANNELS: usize = 3;
const BN_EPS: f64 = 1e-5;

fn conv(
    c_in: usize,
    c_out: usize,
    k: usize,
    padding: usize,
    stride: usize,
    vb: VarBuilder,
) -> candle_core::Result<Conv2d> {
    let cfg = Conv2dConfig {
        stride,
        padding,
        ..Default::default()
    };
    candle_nn::conv2d_no_bias(c_in, c_out, k, cfg, vb)
}

/// One basic block: two 3 x 3 convolutions with batch norms and a skip connection (a 1 x 1
/// convolution where the shape changes).
struct Block {
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
    downsample: Option<(Conv2d, BatchNorm)>,
}

impl Block {
    fn new(c_in: usize, c_out: usize, stride: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let downsample = if stride != 1 || c_in != c_out {
            let d = vb.pp("downsample");
            Some((
                conv(c_in, c_out, 1, 0, stride, d.pp(0))?,
                batch_norm(c_out, BN_EPS, d.pp(1))?,
            ))
        } else {
            None
        };
        Ok(Block {
            conv1: conv(c_in, c_out, 3, 1, stride, vb.pp("conv1"))?,
            bn1: batch_norm(c_out, BN_EPS, vb.pp("bn1"))?,
            conv2: conv(c_out, c_out, 3, 1, 1, vb.pp("conv2"))?,
            bn2: batch_norm(c_out, BN_EPS, vb.pp("bn2"))?,
            downsample,
        })
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let y = x
            .apply(&self.conv1)?
            .apply_t(&self.bn1, train)?
            .relu()?
            .apply(&self.conv2)?
            .apply_t(&self.bn2, train)?;
        let skip = match &self.downsample {
            Some((c, b)) => x.apply(c)?.apply_t(b, train)?,
            None => x.clone(),
        };
        (skip + y)?.relu()
    }
}

/// ResNet-18 as candle-transformers builds it (same layers, same parameter names), with
/// batch norms that can train, and an output layer over the pooled features and the joints.
pub struct TrainNet {
    conv1: Conv2d,
    bn1: BatchNorm,
    blocks: Vec<Block>,
    head: Linear,
}

impl TrainNet {
    /// The network's parameters live in `vb` (created there if missing); `joints` values
    /// join the features, `outputs` logits come out.
    pub fn new(joints: usize, outputs: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let mut blocks = Vec::new();
        for (stage, (c_in, c_out, stride)) in
            [(64, 64, 1), (64, 128, 2), (128, 256, 2), (256, 512, 2)]
                .into_iter()
                .enumerate()
        {
            let s = vb.pp(format!("layer{}", stage + 1));
            blocks.push(Block::new(c_in, c_out, stride, s.pp(0))?);
            blocks.push(Block::new(c_out, c_out, 1, s.pp(1))?);
        }
        Ok(TrainNet {
            conv1: conv(INPUT_CHANNELS, 64, 7, 3, 2, vb.pp("conv1"))?,
            bn1: batch_norm(64, BN_EPS, vb.pp("bn1"))?,
            blocks,
            head: candle_nn::linear(FEATURES + joints, outputs, vb.pp("head"))?,
        })
    }

    /// The pooled features `[batch, 512]` of maps `[batch, 3, rows, cols]`.
    pub fn features(&self, map: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let x = map
            .apply(&self.conv1)?
            .apply_t(&self.bn1, train)?
            .relu()?
            .pad_with_same(D::Minus1, 1, 1)?
            .pad_with_same(D::Minus2, 1, 1)?;
        let mut x = max_pool_3_stride_2(&x)?;
        for b in &self.blocks {
            x = b.forward_t(&x, train)?;
        }
        x.mean(D::Minus1)?.mean(D::Minus1)
    }

    /// Logits from pooled features and joint values.
    pub fn head(&self, features: &Tensor, joints: &Tensor) -> candle_core::Result<Tensor> {
        Tensor::cat(&[features, joints], 1)?.apply(&self.head)
    }
}

/// `max_pool2d_with_stride(3, 2)` as the maximum of its nine strided taps, which candle can
/// differentiate.
fn max_pool_3_stride_2(x: &Tensor) -> candle_core::Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    if h < 3 || w < 3 {
        candle_core::bail!("a 3 x 3 max pool needs at least 3 x 3 cells, got {h} x {w}");
    }
    let taps = |len: usize, offset: usize| -> candle_core::Result<Tensor> {
        let n = (len - 3) / 2 + 1;
        let idx: Vec<u32> = (0..n).map(|i| (2 * i + offset) as u32).collect();
        Tensor::from_vec(idx, n, x.device())
    };
    let x = x.contiguous()?;
    let mut out: Option<Tensor> = None;
    for di in 0..3 {
        let rows = x.index_select(&taps(h, di)?, 2)?;
        for dj in 0..3 {
            let t = rows.index_select(&taps(w, dj)?, 3)?;
            out = Some(match out {
                None => t,
                Some(o) => o.maximum(&t)?,
            });
        }
    }
    out.ok_or_else(|| candle_core::Error::Msg("no max pool taps".into()))
}

/// The parameters of `map`, by name.
fn lock(
    map: &VarMap,
) -> candle_core::Result<
    std::sync::MutexGuard<'_, std::collections::HashMap<String, candle_core::Var>>,
> {
    map.data()
        .lock()
        .map_err(|_| candle_core::Error::Msg("the ResNet parameter map's lock is poisoned".into()))
}

/// A batch norm's running mean or variance: updated by the batch norm, not the optimiser.
fn is_running_statistic(name: &str) -> bool {
    name.ends_with("running_mean") || name.ends_with("running_var")
}

/// Seeded initial values for every parameter of `map`, in name order: convolutions Kaiming
/// normal (std sqrt(2 / fan-in), as torchvision's ResNet), batch norms the identity, the
/// output layer uniform within 1/sqrt(fan-in) with zero bias.
pub fn seed_parameters(map: &VarMap, seed: u64) -> candle_core::Result<()> {
    let data = lock(map)?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for name in names {
        let var = &data[name];
        let shape = var.shape().clone();
        let n = shape.elem_count();
        let dims = shape.dims();
        let values: Vec<f32> = if name.ends_with("running_var")
            || name.ends_with("bn1.weight")
            || name.ends_with("bn2.weight")
            || name.ends_with("downsample.1.weight")
        {
            vec![1.0; n]
        } else if name.ends_with("running_mean") || name.ends_with(".bias") {
            vec![0.0; n]
        } else if dims.len() == 4 {
            let fan_in = dims[1] * dims[2] * dims[3];
            let normal = Normal::new(0.0f32, (2.0 / fan_in as f32).sqrt())
                .map_err(|e| candle_core::Error::Msg(format!("normal distribution: {e}")))?;
            (0..n).map(|_| normal.sample(&mut rng)).collect()
        } else {
            let fan_in = dims.last().copied().unwrap_or(1).max(1);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let uniform = Uniform::new_inclusive(-bound, bound)
                .map_err(|e| candle_core::Error::Msg(format!("uniform distribution: {e}")))?;
            (0..n).map(|_| uniform.sample(&mut rng)).collect()
        };
        var.set(&Tensor::from_vec(values, dims, var.device())?)?;
    }
    Ok(())
}

/// How the ResNet trains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResNetOptions {
    pub epochs: usize,
    pub learning_rate: f64,
    pub batch: usize,
    pub seed: u64,
}

/// Which loss the output layer trains with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Head {
    /// Softmax over classes; targets are class indices.
    Softmax,
    /// One sigmoid per label; targets are 0/1 per label.
    Sigmoid,
}

/// Splits standardised frames `[n, frame_len]` into maps `[n, 3, side, side]` (squared
/// with zero cells) and joints.
fn split(x: &Tensor, map: MapShape) -> candle_core::Result<(Tensor, Tensor)> {
    let (n, d) = x.dims2()?;
    let side = map.rows.max(map.cols);
    let m = x
        .narrow(1, 0, map.len())?
        .reshape((n, map.channels, map.rows, map.cols))?
        .pad_with_zeros(D::Minus1, 0, side - map.cols)?
        .pad_with_zeros(D::Minus2, 0, side - map.rows)?;
    let j = x.narrow(1, map.len(), d - map.len())?.contiguous()?;
    Ok((m, j))
}

/// Trains on `x` `[n, frame_len]` (standardised frames) against `y` (`[n]` u32 classes or
/// `[n, labels]` 0/1) and returns the test frames' probabilities, computed by candle's
/// ResNet-18 on the trained parameters. `progress` gets (epoch, mean training loss).
#[allow(clippy::too_many_arguments)]
pub fn train_and_predict(
    x: &Tensor,
    y: &Tensor,
    xt: &Tensor,
    map: MapShape,
    outputs: usize,
    head: Head,
    opts: &ResNetOptions,
    mut progress: impl FnMut(usize, f64),
) -> candle_core::Result<Vec<Vec<f32>>> {
    if map.channels != INPUT_CHANNELS {
        candle_core::bail!(
            "ResNet-18 takes a {INPUT_CHANNELS}-channel map, the layout has {}",
            map.channels
        );
    }
    for (what, t) in [("training", x), ("test", xt)] {
        if t.dim(1)? < map.len() {
            candle_core::bail!(
                "{what} frames of {} values cannot hold a {}-value hand map",
                t.dim(1)?,
                map.len()
            );
        }
    }
    let dev = x.device().clone();
    let n = x.dim(0)?;
    let joints = x.dim(1)? - map.len();
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
    let net = TrainNet::new(joints, outputs, vb.clone())?;
    seed_parameters(&vm, opts.seed)?;
    // Running statistics change by the batch norms' own update, not by the optimiser.
    let trained: Vec<_> = {
        let data = lock(&vm)?;
        let mut named: Vec<_> = data
            .iter()
            .filter(|(k, _)| !is_running_statistic(k))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        named.into_iter().map(|(_, v)| v).collect()
    };
    let mut opt = candle_nn::AdamW::new(
        trained,
        ParamsAdamW {
            lr: opts.learning_rate,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut order: Vec<u32> = (0..n as u32).collect();
    for epoch in 0..opts.epochs {
        order.shuffle(&mut rng);
        let (mut sum, mut batches) = (0.0, 0usize);
        for chunk in order.chunks(opts.batch.max(2)) {
            // A batch norm needs two samples to have a spread.
            if chunk.len() < 2 {
                continue;
            }
            let idx = Tensor::from_slice(chunk, chunk.len(), &dev)?;
            let (m, j) = split(&x.index_select(&idx, 0)?, map)?;
            let logits = net.head(&net.features(&m, true)?, &j)?;
            let yb = y.index_select(&idx, 0)?;
            let loss = match head {
                Head::Softmax => candle_nn::loss::cross_entropy(&logits, &yb)?,
                Head::Sigmoid => crate::stable_bce_with_logits(&logits, &yb)?,
            };
            opt.backward_step(&loss)?;
            sum += loss.to_scalar::<f32>()? as f64;
            batches += 1;
        }
        progress(epoch + 1, sum / batches.max(1) as f64);
    }
    // Evaluation through candle's own ResNet-18 on the same parameters.
    let features = candle_transformers::models::resnet::resnet18_no_final_layer(vb)?;
    let mut probs = Vec::with_capacity(xt.dim(0)?);
    let nt = xt.dim(0)?;
    let mut start = 0;
    while start < nt {
        let len = 500.min(nt - start);
        let (m, j) = split(&xt.narrow(0, start, len)?, map)?;
        let logits = net.head(&m.apply(&features)?, &j)?;
        let p = match head {
            Head::Softmax => candle_nn::ops::softmax_last_dim(&logits)?,
            Head::Sigmoid => candle_nn::ops::sigmoid(&logits)?,
        };
        probs.extend(p.to_vec2::<f32>()?);
        start += len;
    }
    Ok(probs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Module};

    #[test]
    fn the_trained_network_is_candles_resnet18_in_inference() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let net = TrainNet::new(4, 5, vb.clone()).unwrap();
        seed_parameters(&vm, 7).unwrap();
        let map = Tensor::randn(0f32, 1.0, (6, 3, 18, 16), &dev).unwrap();
        // A few training steps' worth of batch statistics, so the running values are not
        // the identity they start as.
        for _ in 0..3 {
            net.features(&map, true).unwrap();
        }
        let ours = net.features(&map, false).unwrap();
        let candle = candle_transformers::models::resnet::resnet18_no_final_layer(vb)
            .unwrap()
            .forward(&map)
            .unwrap();
        assert_eq!(ours.dims(), &[6, FEATURES]);
        let diff = (ours - candle)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(diff < 1e-4, "max difference {diff}");
        // 11.18 M parameters in the feature extractor (torchvision's resnet18 less its fc).
        let params: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum::<usize>();
        let head = (FEATURES + 4) * 5 + 5;
        let running = 2 * (64 + 4 * 64 + 4 * 128 + 4 * 256 + 4 * 512 + 128 + 256 + 512);
        assert_eq!(params - head - running, 11_176_512);
    }

    #[test]
    fn a_training_step_on_the_allegro_map_shape() {
        // 3 x 18 x 16 maps and 16 joints, as the default layout makes them.
        let dev = Device::Cpu;
        let map = MapShape {
            channels: 3,
            rows: 18,
            cols: 16,
        };
        let x = Tensor::randn(0f32, 1.0, (4, map.len() + 16), &dev).unwrap();
        let (m, j) = split(&x, map).unwrap();
        assert_eq!(m.dims(), &[4, 3, 18, 18]);
        assert_eq!(j.dims(), &[4, 16]);
        let y = Tensor::new(&[0u32, 1, 2, 1], &dev).unwrap();
        let opts = ResNetOptions {
            epochs: 2,
            learning_rate: 1e-3,
            batch: 4,
            seed: 1,
        };
        let mut losses = Vec::new();
        let p = train_and_predict(&x, &y, &x, map, 3, Head::Softmax, &opts, |_, l| {
            losses.push(l)
        })
        .unwrap();
        assert_eq!(losses.len(), 2);
        assert!(losses.iter().all(|l| l.is_finite()), "{losses:?}");
        assert_eq!(p.len(), 4);
        for row in p {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        }
    }

    #[test]
    fn seeding_is_deterministic_and_bn_starts_as_identity() {
        let dev = Device::Cpu;
        let values = |seed| {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            TrainNet::new(0, 2, vb).unwrap();
            seed_parameters(&vm, seed).unwrap();
            let data = vm.data().lock().unwrap();
            let w = data["layer2.0.conv1.weight"].flatten_all().unwrap();
            let g = data["layer2.0.bn1.weight"].flatten_all().unwrap();
            (w.to_vec1::<f32>().unwrap(), g.to_vec1::<f32>().unwrap())
        };
        let (a, g) = values(1);
        assert_eq!(a, values(1).0);
        assert_ne!(a, values(2).0);
        assert!(g.iter().all(|&v| v == 1.0));
        // Kaiming normal: std sqrt(2 / (64 * 3 * 3)) = 0.0589
        let sd = (a.iter().map(|v| v * v).sum::<f32>() / a.len() as f32).sqrt();
        assert!((sd - 0.0589).abs() < 0.003, "{sd}");
    }
}
