//! Training (paper, section III-B): Adam (alpha 1e-4, beta1 0.9, beta2 0.999, eps 1e-8),
//! mini-batches of 100, categorical cross-entropy over softmax (object) or binary
//! cross-entropy over sigmoid (properties). Training stops when the held-out loss has not
//! improved for `patience` epochs, and the weights of the best held-out epoch are kept.
//!
//! Transfer learning (III-B3): the convolution weights of a trained recognition model are
//! copied as constants (no gradient is computed for them, their output is detached); FC1 and
//! the output layer start fresh.
//!
//! Wall-clock time is read only to report samples/s; it never changes a result.

use std::collections::HashMap;
use std::io::Write;
use std::time::Instant;

use candle_core::backprop::GradStore;
use candle_core::Var;
use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::VarBuilder;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tactile_core::{Dataset, Standardisation, StandardiseRule};
use tactile_layout::Layout;

use crate::arch::{Arch, NetConfig, Output, ParamId, Plan};
use crate::augment::{Augment, VirtualHands};
use crate::model::{normalisation_json, Model, ModelInfo};
use crate::net::{const_builder, init_varmap, MsCnn, DEFAULT_SEED};
use crate::packed_train::{AdamSettings, PackedTrainer, Targets};
use crate::{ModelError, Result, Task};

/// Training settings. The defaults are the paper's optimiser with an epoch budget a 2-core
/// CPU affords (the paper ran up to 10 000 epochs on GPUs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainOptions {
    /// Upper bound on epochs.
    pub max_epochs: usize,
    /// Stop after this many epochs without a held-out loss improvement.
    pub patience: usize,
    /// An improvement must lower the best held-out loss by more than this.
    pub min_delta: f64,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Initialisation and shuffling seed.
    pub seed: u64,
    /// Batch size for held-out evaluation.
    pub eval_batch: usize,
    /// Which implementation computes the steps.
    pub backend: TrainBackend,
    /// Virtual hands the training samples are seen through ([`Augment`]); off by default.
    pub augment: Augment,
}

/// Which implementation computes forward, backward and the Adam step. Both train the same
/// network from the same initial values on the same batches in the same order; their results
/// differ only by floating-point rounding (the tests hold them together).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TrainBackend {
    /// [`PackedTrainer`]: buffers allocated once, the matrix products in `gemm`.
    #[default]
    Fast,
    /// Candle's graph and autograd ([`MsCnn`], `Tensor::backward`), with a fused Adam.
    Candle,
}

impl TrainBackend {
    pub fn as_str(self) -> &'static str {
        match self {
            TrainBackend::Fast => "fast",
            TrainBackend::Candle => "candle",
        }
    }

    pub fn parse(s: &str) -> Option<TrainBackend> {
        match s {
            "fast" => Some(TrainBackend::Fast),
            "candle" => Some(TrainBackend::Candle),
            _ => None,
        }
    }
}

impl std::fmt::Display for TrainBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            max_epochs: 300,
            patience: 15,
            min_delta: 1e-4,
            batch_size: 100,
            learning_rate: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            seed: DEFAULT_SEED,
            eval_batch: 500,
            backend: TrainBackend::Fast,
            augment: Augment::default(),
        }
    }
}

/// What to train.
pub struct TrainSpec<'a> {
    pub arch: Arch,
    pub data: &'a Dataset,
    /// Sample indices to train on and to stop on (e.g. `data.split("trial_train")`,
    /// `"trial_test"`; see [`TrainSpec::default_splits`]).
    pub train: Vec<usize>,
    pub heldout: Vec<usize>,
    /// A trained recognition model whose conv layers are copied and frozen.
    pub transfer_from: Option<&'a Model>,
    /// How the dataset is named in the model's provenance (its file name).
    pub dataset_name: String,
    /// How the source model is named in the provenance (`transfer_from`).
    pub transfer_name: Option<String>,
    /// Channels and FC1 width (`arch` and `outputs` are set from the spec and the data).
    pub net: NetConfig,
    /// Which values `net.standardize` standardises (a transferred model keeps its source's).
    pub standardize_values: Standardize,
}

impl<'a> TrainSpec<'a> {
    /// Training on `train`, stopping on `heldout`, default network sizes.
    pub fn new(arch: Arch, data: &'a Dataset, train: Vec<usize>, heldout: Vec<usize>) -> Self {
        TrainSpec {
            arch,
            data,
            train,
            heldout,
            transfer_from: None,
            dataset_name: String::new(),
            transfer_name: None,
            net: NetConfig::new(arch, data.outputs()),
            standardize_values: Standardize::default(),
        }
    }

    /// The default splits: whole trials held out, `trial_train` / `trial_test`, for both tasks,
    /// with or without transfer. A dataset without them (a file from before they were built
    /// for its task) gives the paper's `train` / `test`, or `transfer_train` /
    /// `transfer_test` when fine-tuning a transferred model;
    /// [`Dataset::default_splits`] says which pair it is and why. Both empty when the
    /// dataset lacks the pair.
    pub fn default_splits(data: &Dataset, transfer: bool) -> (Vec<usize>, Vec<usize>) {
        data.default_splits(tactile_core::Protocol::Trial, transfer)
            .samples(data)
            .unwrap_or_default()
    }
}

/// One epoch's numbers (one line of the JSON-lines log).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpochReport {
    /// 1-based.
    pub epoch: usize,
    pub train_loss: f64,
    /// Object: fraction of correct argmax. Properties: mean over the nine outputs of
    /// correct thresholded (0.5) predictions.
    pub train_accuracy: f64,
    pub heldout_loss: f64,
    pub heldout_accuracy: f64,
    /// Training samples per second of this epoch (forward, backward, step).
    pub samples_per_s: f64,
    /// Seconds since training started.
    pub elapsed_s: f64,
    /// Whether this epoch has the best held-out loss so far (its weights are kept).
    pub best: bool,
}

impl EpochReport {
    pub fn to_json_line(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// The result of [`train`].
pub struct Trained {
    /// The best held-out epoch's weights; `info.metrics` is `null` until evaluated.
    pub model: Model,
    pub history: Vec<EpochReport>,
    pub best_epoch: usize,
    pub stopped_early: bool,
}

/// Checks that `data` can train or be evaluated by a network on `layout`.
pub(crate) fn check_dataset(data: &Dataset, layout: &Layout) -> Result<()> {
    let mismatch = |what, expected: String, found: String| {
        Err(ModelError::Dataset {
            what,
            expected,
            found,
        })
    };
    if data.layout_hash != layout.hash() {
        return mismatch(
            "layout hash",
            layout.hash().into(),
            data.layout_hash.clone(),
        );
    }
    if data.frame_len != layout.len() {
        return mismatch(
            "frame length",
            layout.len().to_string(),
            data.frame_len.to_string(),
        );
    }
    if data.frames.len() != data.len() * data.frame_len {
        return mismatch(
            "frame values",
            (data.len() * data.frame_len).to_string(),
            data.frames.len().to_string(),
        );
    }
    match data.task {
        Task::Object if data.classes.len() != data.len() => mismatch(
            "class labels",
            data.len().to_string(),
            data.classes.len().to_string(),
        ),
        Task::Object => match data
            .classes
            .iter()
            .find(|&&c| c as usize >= data.label_names.len())
        {
            Some(c) => mismatch(
                "class index",
                format!("< {}", data.label_names.len()),
                c.to_string(),
            ),
            None => Ok(()),
        },
        Task::Properties if data.property_levels.len() != data.len() => mismatch(
            "property levels",
            data.len().to_string(),
            data.property_levels.len().to_string(),
        ),
        Task::Properties => match data.property_levels.iter().flatten().find(|&&l| l > 2) {
            Some(l) => mismatch("property level", "0..=2".into(), l.to_string()),
            None => Ok(()),
        },
    }
}

/// A mini-batch as tensors: frames `(n, frame_len)` and targets (object: `u32 (n)`,
/// properties: `f32 (n, 9)`).
pub(crate) fn batch(data: &Dataset, idx: &[usize], dev: &Device) -> Result<(Tensor, Tensor)> {
    batch_seen(data, idx, None, dev)
}

/// [`batch`], its frames seen through `hands` when given.
fn batch_seen(
    data: &Dataset,
    idx: &[usize],
    hands: Option<&mut VirtualHands>,
    dev: &Device,
) -> Result<(Tensor, Tensor)> {
    let n = data.frame_len;
    let mut frames = Vec::with_capacity(idx.len() * n);
    for &i in idx {
        frames.extend_from_slice(data.frame(i));
    }
    if let Some(h) = hands {
        h.apply(&mut frames);
    }
    let x = Tensor::from_vec(frames, (idx.len(), n), dev)?;
    let y = match data.task {
        Task::Object => {
            let c: Vec<u32> = idx.iter().map(|&i| data.classes[i]).collect();
            Tensor::from_vec(c, idx.len(), dev)?
        }
        Task::Properties => {
            let t: Vec<f32> = idx.iter().flat_map(|&i| data.property_targets(i)).collect();
            Tensor::from_vec(t, (idx.len(), 9), dev)?
        }
    };
    Ok((x, y))
}

/// Mean loss of a batch of logits.
pub(crate) fn loss(output: Output, logits: &Tensor, y: &Tensor) -> candle_core::Result<Tensor> {
    match output {
        Output::Softmax => candle_nn::loss::cross_entropy(logits, y),
        // Stable binary cross-entropy on logits: max(x, 0) - x t + log(1 + exp(-|x|)).
        Output::Sigmoid => {
            let a = logits.relu()?;
            let b = (logits * y)?;
            let c = ((logits.abs()?.neg()?.exp()? + 1.0)?).log()?;
            ((a - b)? + c)?.mean_all()
        }
        // One cross-entropy per property over its levels, averaged over batch and properties.
        Output::GroupSoftmax { group } => {
            let (batch, outputs) = logits.dims2()?;
            let z = logits.reshape((batch * outputs / group, group))?;
            let t = y.reshape((batch * outputs / group, group))?;
            let logp = candle_nn::ops::log_softmax(&z, D::Minus1)?;
            (logp * t)?.sum(D::Minus1)?.neg()?.mean_all()
        }
    }
}

/// Correct predictions in a batch: object, count of correct argmax; properties, count of
/// correct thresholded outputs divided by 9.
pub(crate) fn correct(output: Output, logits: &Tensor, y: &Tensor) -> candle_core::Result<f64> {
    match output {
        Output::Softmax => {
            let p = logits.argmax(D::Minus1)?;
            Ok(p.eq(y)?
                .to_dtype(DType::F32)?
                .sum_all()?
                .to_scalar::<f32>()? as f64)
        }
        Output::Sigmoid | Output::GroupSoftmax { .. } => {
            let p = match output {
                // logit > 0 <=> sigmoid > 0.5
                Output::Sigmoid => logits.gt(0.0)?.to_dtype(DType::F32)?,
                _ => crate::net::scores(output, logits)?
                    .gt(0.5)?
                    .to_dtype(DType::F32)?,
            };
            let ok = p
                .eq(y)?
                .to_dtype(DType::F32)?
                .sum_all()?
                .to_scalar::<f32>()? as f64;
            Ok(ok / 9.0)
        }
    }
}

/// Adam (Kingma & Ba) as the paper configures it, fused into one pass per parameter tensor:
/// candle-nn's optimiser runs about fourteen tensor ops per tensor and step, each allocating,
/// which for FC1 costs more than the network's own forward and backward pass.
struct Adam {
    vars: Vec<Var>,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    t: i32,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

impl Adam {
    fn new(vars: Vec<Var>, opts: &TrainOptions) -> Result<Adam> {
        let sizes: Vec<usize> = vars.iter().map(|v| v.elem_count()).collect();
        Ok(Adam {
            m: sizes.iter().map(|&n| vec![0.0; n]).collect(),
            v: sizes.iter().map(|&n| vec![0.0; n]).collect(),
            vars,
            t: 0,
            lr: opts.learning_rate,
            beta1: opts.beta1,
            beta2: opts.beta2,
            eps: opts.eps,
        })
    }

    fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.t += 1;
        let (b1, b2) = (self.beta1 as f32, self.beta2 as f32);
        let c1 = 1.0 - self.beta1.powi(self.t);
        let c2 = 1.0 - self.beta2.powi(self.t);
        // theta -= lr * m_hat / (sqrt(v_hat) + eps), folded: lr_t = lr / c1, v_hat = v / c2.
        let lr_t = (self.lr / c1) as f32;
        let inv_c2 = (1.0 / c2) as f32;
        let eps = self.eps as f32;
        for (i, var) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = g.flatten_all()?.to_vec1::<f32>()?;
            let mut theta = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            let (m, v) = (&mut self.m[i], &mut self.v[i]);
            for j in 0..theta.len() {
                m[j] = b1 * m[j] + (1.0 - b1) * g[j];
                v[j] = b2 * v[j] + (1.0 - b2) * g[j] * g[j];
                theta[j] -= lr_t * m[j] / ((v[j] * inv_c2).sqrt() + eps);
            }
            var.set(&Tensor::from_vec(theta, var.shape(), var.device())?)?;
        }
        Ok(())
    }
}

/// Which frame values a network standardises with the training split's mean and spread.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Standardize {
    /// The 16 joint values only: the taxels keep the layout's normalisation. Joint angles
    /// tell objects apart by small, consistent differences (how far the fingers closed);
    /// standardised, they weigh at FC1 as much as the convolution features do.
    #[default]
    Joints,
    /// Every value, taxels included (a taxel that barely varies gets a large scale, which
    /// lets the network fit sensor noise).
    All,
    /// The joints as [`Standardize::Joints`], and every taxel value by one common scale, 1 /
    /// the root mean square of the training split's taxel values, with no shift: tared taxels
    /// keep their relative sizes (zero stays "no force", a force's spread over a patch its
    /// shape) but reach the joints' unit scale, where Adam's steps, which do not scale with the
    /// input, move the convolutions as much as FC1's joint weights.
    JointsAndTaxelScale,
}

/// Per-value mean and 1/std over the samples `idx` (values that never vary get scale 1), for
/// the values from `first` on; the values before it get shift 0 and scale 1.
pub fn standardisation(
    data: &Dataset,
    idx: &[usize],
    first: usize,
    dev: &Device,
) -> Result<(Tensor, Tensor)> {
    let s = Standardisation::fit(data, idx, &StandardiseRule::network(first));
    let n = data.frame_len;
    Ok((
        Tensor::from_vec(s.shift, n, dev)?,
        Tensor::from_vec(s.scale, n, dev)?,
    ))
}

/// `scale` with its first `map_len` values (the taxels) set to 1 / the root mean square of
/// those values over the samples `idx` (1 when they are all zero).
pub fn common_taxel_scale(
    data: &Dataset,
    idx: &[usize],
    map_len: usize,
    scale: &Tensor,
) -> Result<Tensor> {
    let mut sq = 0f64;
    let mut count = 0u64;
    for &i in idx {
        let frame = data.frame(i);
        for &v in &frame[..map_len.min(frame.len())] {
            if v != 0.0 {
                sq += v as f64 * v as f64;
                count += 1;
            }
        }
    }
    let rms = (sq / count.max(1) as f64).sqrt();
    let common = if rms > 1e-9 { (1.0 / rms) as f32 } else { 1.0 };
    let mut values: Vec<f32> = scale.to_vec1()?;
    for v in values.iter_mut().take(map_len) {
        *v = common;
    }
    let n = values.len();
    Ok(Tensor::from_vec(values, n, scale.device())?)
}

/// Mean loss and accuracy of `net` over `idx`.
fn evaluate_net(
    net: &MsCnn,
    output: Output,
    data: &Dataset,
    idx: &[usize],
    batch_size: usize,
    dev: &Device,
) -> Result<(f64, f64)> {
    let (mut loss_sum, mut ok) = (0.0, 0.0);
    for chunk in idx.chunks(batch_size.max(1)) {
        let (x, y) = batch(data, chunk, dev)?;
        let logits = net.forward(&x)?.detach();
        loss_sum += loss(output, &logits, &y)?.to_scalar::<f32>()? as f64 * chunk.len() as f64;
        ok += correct(output, &logits, &y)?;
    }
    let n = idx.len().max(1) as f64;
    Ok((loss_sum / n, ok / n))
}

/// The implementation [`train`] runs, with what it keeps between steps.
enum Engine {
    Candle(Box<CandleEngine>),
    Packed(Box<PackedEngine>),
}

struct CandleEngine {
    net: MsCnn,
    output: Output,
    varmap: candle_nn::VarMap,
    opt: Adam,
}

struct PackedEngine {
    trainer: PackedTrainer,
    batch: Batch,
}

/// A batch's frames and targets (class indices or property targets), reused.
#[derive(Default)]
struct Batch {
    frames: Vec<f32>,
    classes: Vec<u32>,
    targets: Vec<f32>,
}

impl Engine {
    fn candle(
        plan: &Plan,
        varmap: &candle_nn::VarMap,
        frozen: &HashMap<String, Tensor>,
        spec: &TrainSpec,
        opts: &TrainOptions,
        dev: &Device,
    ) -> Result<Engine> {
        let vb = VarBuilder::from_varmap(varmap, DType::F32, dev);
        let net = if spec.transfer_from.is_some() {
            MsCnn::new_parts(plan, const_builder(frozen.clone(), dev), vb)?
        } else {
            let mut net = MsCnn::new(plan, vb)?;
            if let (Some(shift), Some(scale)) = (
                frozen.get(&ParamId::InputShift.to_string()),
                frozen.get(&ParamId::InputScale.to_string()),
            ) {
                net.set_input(shift, scale)?;
            }
            net
        };
        // Vars in name order, so the run does not depend on hash order.
        let mut named: Vec<(String, candle_core::Var)> = varmap
            .data()
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
            .filter(|(k, _)| Plan::is_trainable(k))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        let opt = Adam::new(named.into_iter().map(|(_, v)| v).collect(), opts)?;
        Ok(Engine::Candle(Box::new(CandleEngine {
            net,
            output: Output::of(spec.data.task, &plan.config),
            varmap: varmap.clone(),
            opt,
        })))
    }

    /// The packed training step ([`PackedTrainer`]) from the initial `varmap` and the
    /// constants `frozen`.
    fn packed(
        plan: &Plan,
        varmap: &candle_nn::VarMap,
        frozen: &HashMap<String, Tensor>,
        spec: &TrainSpec,
        opts: &TrainOptions,
    ) -> Result<Engine> {
        let mut initial: HashMap<String, Tensor> = varmap
            .data()
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect();
        initial.extend(frozen.iter().map(|(k, v)| (k.clone(), v.clone())));
        let transfer = spec.transfer_from.is_some();
        let trainer = PackedTrainer::new(
            plan,
            &initial,
            |id| !(transfer && id.is_feature()),
            opts.batch_size.max(opts.eval_batch),
            AdamSettings {
                learning_rate: opts.learning_rate,
                beta1: opts.beta1,
                beta2: opts.beta2,
                eps: opts.eps,
            },
            // One thread: splitting these products (batch 100, at most 1 360 wide) over
            // two cores was slower here, 7 038-7 758 against 9 223-9 326 samples/s
            // (`tactile bench train --threads 2` and `1`, alternating).
            1,
        )?;
        Ok(Engine::Packed(Box::new(PackedEngine {
            trainer,
            batch: Batch::default(),
        })))
    }

    /// One training step on the samples `idx`, seen through `hands` when given: their mean
    /// loss and correct count.
    fn step(
        &mut self,
        data: &Dataset,
        idx: &[usize],
        hands: Option<&mut VirtualHands>,
    ) -> Result<(f64, f64)> {
        match self {
            Engine::Candle(e) => {
                let dev = Device::Cpu;
                let (x, y) = batch_seen(data, idx, hands, &dev)?;
                let logits = e.net.forward(&x)?;
                let l = loss(e.output, &logits, &y)?;
                e.opt.step(&l.backward()?)?;
                Ok((
                    l.to_scalar::<f32>()? as f64,
                    correct(e.output, &logits.detach(), &y)?,
                ))
            }
            Engine::Packed(e) => {
                e.batch.load(data, idx);
                if let Some(h) = hands {
                    h.apply(&mut e.batch.frames);
                }
                let r = e
                    .trainer
                    .step(&e.batch.frames, e.batch.targets(data.task))?;
                Ok((r.loss, r.correct))
            }
        }
    }

    /// Mean loss and accuracy over `idx`, in batches of `batch_size`.
    fn evaluate(&mut self, data: &Dataset, idx: &[usize], batch_size: usize) -> Result<(f64, f64)> {
        let dev = Device::Cpu;
        match self {
            Engine::Candle(e) => evaluate_net(&e.net, e.output, data, idx, batch_size, &dev),
            Engine::Packed(e) => {
                let (mut loss_sum, mut ok) = (0.0, 0.0);
                for chunk in idx.chunks(batch_size.clamp(1, e.trainer.max_batch())) {
                    e.batch.load(data, chunk);
                    let r = e
                        .trainer
                        .evaluate(&e.batch.frames, e.batch.targets(data.task))?;
                    loss_sum += r.loss * chunk.len() as f64;
                    ok += r.correct;
                }
                let n = idx.len().max(1) as f64;
                Ok((loss_sum / n, ok / n))
            }
        }
    }

    /// Every parameter's current value (constants included for the packed engine; the candle
    /// engine's constants are added by the caller).
    fn snapshot(&self, dev: &Device) -> Result<HashMap<String, Tensor>> {
        match self {
            Engine::Candle(e) => {
                let vm = e.varmap.data().lock().unwrap_or_else(|e| e.into_inner());
                let mut m = HashMap::new();
                for (k, v) in vm.iter() {
                    m.insert(k.clone(), v.as_tensor().copy()?);
                }
                Ok(m)
            }
            Engine::Packed(e) => e.trainer.tensors(dev),
        }
    }
}

impl Batch {
    /// The frames of `idx` and their targets into the kept buffers.
    fn load(&mut self, data: &Dataset, idx: &[usize]) {
        self.frames.clear();
        self.classes.clear();
        self.targets.clear();
        for &i in idx {
            self.frames.extend_from_slice(data.frame(i));
            match data.task {
                Task::Object => self.classes.push(data.classes[i]),
                Task::Properties => self.targets.extend_from_slice(&data.property_targets(i)),
            }
        }
    }

    /// The targets [`Batch::load`] filled.
    fn targets(&self, task: Task) -> Targets<'_> {
        match task {
            Task::Object => Targets::Classes(&self.classes),
            Task::Properties => Targets::Properties(&self.targets),
        }
    }
}

/// Trains a network of `spec.arch` on `spec.data` (see the module docs). `progress` is
/// called after every epoch; `log`, when given, gets one JSON line per epoch.
pub fn train(
    layout: &Layout,
    spec: &TrainSpec,
    opts: &TrainOptions,
    progress: &mut dyn FnMut(&EpochReport),
    log: Option<&mut dyn Write>,
) -> Result<Trained> {
    let data = spec.data;
    check_spec(spec, opts, layout)?;
    let dev = Device::Cpu;
    let config = net_config(spec)?;
    let plan = Plan::generate(&config, layout)?;
    // Parameters: all trainable, or (transfer) conv constants from the source model.
    let (varmap, frozen) = match spec.transfer_from {
        None => (
            init_varmap(&plan, opts.seed, &dev, |_| true)?,
            standardisation_constants(&plan, spec, &dev)?,
        ),
        Some(src) => transferred(src, &plan, spec, layout, opts, &dev)?,
    };
    let mut engine = match opts.backend {
        TrainBackend::Candle => Engine::candle(&plan, &varmap, &frozen, spec, opts, &dev)?,
        TrainBackend::Fast => Engine::packed(&plan, &varmap, &frozen, spec, opts)?,
    };
    let hands = VirtualHands::new(opts.augment, layout.map_len(), data.frame_len, opts.seed);
    let run = run_epochs(&mut engine, spec, opts, hands, progress, log)?;
    let mut tensors = run.best_tensors;
    tensors.extend(frozen);
    let info = ModelInfo {
        arch: spec.arch,
        task: data.task,
        labels: data.label_names.clone(),
        layout_name: layout.name().to_string(),
        layout_hash: layout.hash().to_string(),
        normalisation: normalisation_json(layout),
        calibration: data.provenance.calibration.recorded(),
        taxel_response: data.provenance.taxel_response.clone(),
        input: data.provenance.input.recorded(),
        config,
        dataset: spec.dataset_name.clone(),
        seed: opts.seed,
        epochs: run.history.len(),
        metrics: serde_json::Value::Null,
        transfer_from: spec
            .transfer_from
            .map(|_| spec.transfer_name.clone().unwrap_or_default()),
        confidence_temperature: None,
    };
    let model = Model::from_tensors(info, plan, tensors, &dev)?;
    Ok(Trained {
        model,
        history: run.history,
        best_epoch: run.best_epoch,
        stopped_early: run.stopped_early,
    })
}

/// Refuses a spec [`train`] cannot run: a dataset that does not fit `layout`, empty or
/// out-of-range splits, a zero batch size or epoch budget.
fn check_spec(spec: &TrainSpec, opts: &TrainOptions, layout: &Layout) -> Result<()> {
    let data = spec.data;
    check_dataset(data, layout)?;
    if spec.train.is_empty() || spec.heldout.is_empty() {
        return Err(ModelError::Train {
            reason: format!(
                "{} training and {} held-out samples; both must be non-empty",
                spec.train.len(),
                spec.heldout.len()
            ),
        });
    }
    if let Some(&i) = spec
        .train
        .iter()
        .chain(&spec.heldout)
        .find(|&&i| i >= data.len())
    {
        return Err(ModelError::Train {
            reason: format!("sample index {i} is beyond the dataset's {}", data.len()),
        });
    }
    if opts.batch_size == 0 || opts.max_epochs == 0 {
        return Err(ModelError::Train {
            reason: "batch size and epochs must be positive".into(),
        });
    }
    if let Some(reason) = opts.augment.problem() {
        return Err(ModelError::Train { reason });
    }
    Ok(())
}

/// The network to train: the spec's sizes, its architecture, the data's outputs; with
/// transfer, the source model's conv sizes and input standardisation (checked to have been
/// trained on frames calibrated as the dataset's).
fn net_config(spec: &TrainSpec) -> Result<NetConfig> {
    let data = spec.data;
    let mut config = NetConfig {
        arch: spec.arch,
        outputs: data.outputs(),
        ..spec.net
    };
    if let Some(src) = spec.transfer_from {
        src.info.check_calibration(
            &data.provenance.calibration,
            "the dataset being transferred to",
        )?;
        // The copied feature extractor fixes the conv sizes and the input standardisation.
        config.channels = src.info.config.channels;
        config.standardize = src.info.config.standardize;
    }
    Ok(config)
}

/// The input standardisation of a network trained from scratch, from the training split
/// (none when `plan` does not standardise), keyed by checkpoint name.
fn standardisation_constants(
    plan: &Plan,
    spec: &TrainSpec,
    dev: &Device,
) -> Result<HashMap<String, Tensor>> {
    let mut constants = HashMap::new();
    if plan.config.standardize {
        let first = match spec.standardize_values {
            Standardize::Joints | Standardize::JointsAndTaxelScale => plan.map_len,
            Standardize::All => 0,
        };
        let (shift, mut scale) = standardisation(spec.data, &spec.train, first, dev)?;
        if spec.standardize_values == Standardize::JointsAndTaxelScale {
            scale = common_taxel_scale(spec.data, &spec.train, plan.map_len, &scale)?;
        }
        constants.insert(ParamId::InputShift.to_string(), shift);
        constants.insert(ParamId::InputScale.to_string(), scale);
    }
    Ok(constants)
}

/// Transfer from `src`: fresh FC1 and output layer, and `src`'s feature extractor (conv
/// layers and input standardisation) as constants, once `src` is checked to fit.
fn transferred(
    src: &Model,
    plan: &Plan,
    spec: &TrainSpec,
    layout: &Layout,
    opts: &TrainOptions,
    dev: &Device,
) -> Result<(candle_nn::VarMap, HashMap<String, Tensor>)> {
    let fail = |reason: String| ModelError::Transfer {
        source_arch: src.info.arch,
        source_task: src.info.task,
        reason,
    };
    if src.info.arch != spec.arch {
        return Err(fail(format!("cannot train architecture {}", spec.arch)));
    }
    if src.info.layout_hash != layout.hash() {
        return Err(fail(format!(
            "trained on layout {}, running {}",
            src.info.layout_hash,
            layout.hash()
        )));
    }
    if src.plan().convs != plan.convs {
        return Err(fail("its conv layers differ from this network's".into()));
    }
    let conv: HashMap<String, Tensor> = src
        .tensors()
        .iter()
        .filter(|(k, _)| Plan::is_conv_param(k))
        .map(|(k, v)| Ok((k.clone(), v.copy()?)))
        .collect::<candle_core::Result<_>>()?;
    let vm = init_varmap(plan, opts.seed, dev, |id| !id.is_feature())?;
    Ok((vm, conv))
}

/// What [`run_epochs`] gives back.
struct Run {
    history: Vec<EpochReport>,
    best_epoch: usize,
    /// Every parameter [`Engine::snapshot`] holds, at the best held-out epoch.
    best_tensors: HashMap<String, Tensor>,
    stopped_early: bool,
}

/// The epochs: shuffled mini-batch steps, then the held-out loss, until it has not improved
/// for `opts.patience` epochs or the budget is spent.
fn run_epochs(
    engine: &mut Engine,
    spec: &TrainSpec,
    opts: &TrainOptions,
    mut hands: Option<VirtualHands>,
    progress: &mut dyn FnMut(&EpochReport),
    mut log: Option<&mut dyn Write>,
) -> Result<Run> {
    let (data, dev) = (spec.data, Device::Cpu);
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut order = spec.train.clone();
    let mut best: Option<(f64, usize, HashMap<String, Tensor>)> = None;
    let mut history = Vec::new();
    let mut stale = 0;
    let start = Instant::now();
    let mut stopped_early = false;
    for epoch in 1..=opts.max_epochs {
        order.shuffle(&mut rng);
        let t0 = Instant::now();
        let (mut loss_sum, mut ok) = (0.0, 0.0);
        for chunk in order.chunks(opts.batch_size) {
            let (l, c) = engine.step(data, chunk, hands.as_mut())?;
            loss_sum += l * chunk.len() as f64;
            ok += c;
        }
        let secs = t0.elapsed().as_secs_f64();
        let n = order.len() as f64;
        let (hl, ha) = engine.evaluate(data, &spec.heldout, opts.eval_batch)?;
        let improved = best
            .as_ref()
            .is_none_or(|(b, _, _)| hl < *b - opts.min_delta);
        if improved {
            best = Some((hl, epoch, engine.snapshot(&dev)?));
            stale = 0;
        } else {
            stale += 1;
        }
        let report = EpochReport {
            epoch,
            train_loss: loss_sum / n,
            train_accuracy: ok / n,
            heldout_loss: hl,
            heldout_accuracy: ha,
            samples_per_s: n / secs.max(1e-9),
            elapsed_s: start.elapsed().as_secs_f64(),
            best: improved,
        };
        tracing::debug!(epoch, loss = report.train_loss, heldout = hl, "epoch");
        progress(&report);
        if let Some(w) = log.as_deref_mut() {
            writeln!(w, "{}", report.to_json_line()).map_err(|source| ModelError::Io {
                path: "training log".into(),
                source,
            })?;
        }
        history.push(report);
        if !hl.is_finite() {
            return Err(ModelError::Train {
                reason: format!("held-out loss is {hl} at epoch {epoch}"),
            });
        }
        if stale >= opts.patience {
            stopped_early = true;
            break;
        }
    }
    let (_, best_epoch, best_tensors) = best.ok_or_else(|| ModelError::Train {
        reason: "no epoch ran".into(),
    })?;
    Ok(Run {
        history,
        best_epoch,
        best_tensors,
        stopped_early,
    })
}
