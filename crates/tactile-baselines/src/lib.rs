//! Comparison classifiers of the paper's Fig. 9(b), on the same datasets and through the
//! same evaluation as the MS-CNN ([`tactile_model::eval`]: accuracy over 10 draws of 1 500,
//! per-class errors or per-label AUC):
//!
//! - [`Baseline::Linear`]: a linear classifier on the 880-value frame (softmax for objects,
//!   one logistic output per property label), Adam, batch 100, in candle.
//! - [`Baseline::Svm`]: support vector machines with a Gaussian kernel (linfa-svm, SMO, Platt
//!   probabilities): one per class against the rest (objects, the top probability wins) or
//!   one per property label. Kernel SVM training grows with the square of the samples, so at
//!   most `svm_max_train` training samples are used (drawn with the seed).
//!
//! - [`Baseline::ResNet18`]: candle's ResNet-18 on the hand map, the joints joining its pooled
//!   features at the output layer ([`resnet`]), Adam, batch 100; at most `resnet_max_train`
//!   training samples (drawn with the seed), since a 2-core CPU trains it at about 50 samples
//!   per second.
//!
//! All standardise each frame value with the training samples' mean and spread. The paper's
//! other CNN baselines (ResNet-34, MobileNetV2, ShuffleNetV2, MnasNet) are not here.

pub mod resnet;

use candle_core::{DType, Device, Tensor, D};
use candle_nn::{Module, Optimizer, VarBuilder, VarMap};
use linfa::prelude::*;
use linfa_svm::Svm;
use ndarray::{Array1, Array2};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tactile_core::{Dataset, Standardisation, StandardiseRule, Task, PROPERTY_LABELS};
use tactile_model::eval::{object_eval, property_eval};
use tactile_model::Evaluation;

pub use resnet::MapShape;

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    #[error("{0}")]
    Candle(#[from] candle_core::Error),
    #[error("SVM: {0}")]
    Svm(String),
    #[error("cannot train the {baseline} baseline: {reason}")]
    Data {
        baseline: &'static str,
        reason: String,
    },
}

pub type Result<T> = std::result::Result<T, BaselineError>;

/// A comparison classifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Baseline {
    Linear,
    Svm,
    ResNet18,
}

impl Baseline {
    pub const ALL: [Baseline; 3] = [Baseline::Linear, Baseline::Svm, Baseline::ResNet18];

    pub fn name(self) -> &'static str {
        match self {
            Baseline::Linear => "linear",
            Baseline::Svm => "SVM",
            Baseline::ResNet18 => "ResNet-18",
        }
    }

    /// The baseline a command-line name means (`linear`, `svm`, `resnet18`, any case).
    pub fn from_name(name: &str) -> Option<Baseline> {
        match name.to_ascii_lowercase().replace('-', "").as_str() {
            "linear" => Some(Baseline::Linear),
            "svm" => Some(Baseline::Svm),
            "resnet18" => Some(Baseline::ResNet18),
            _ => None,
        }
    }
}

/// Settings of the baselines.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineOptions {
    /// Linear classifier: epochs over the training samples.
    pub epochs: usize,
    pub learning_rate: f64,
    /// SVM: most training samples used; the soft-margin constant C.
    pub svm_max_train: usize,
    pub svm_c: f64,
    /// ResNet-18: epochs, most training samples used, learning rate.
    pub resnet_epochs: usize,
    pub resnet_max_train: usize,
    pub resnet_learning_rate: f64,
    /// Shuffling, the SVM's sample draw and the evaluation's draws.
    pub seed: u64,
}

impl Default for BaselineOptions {
    fn default() -> Self {
        BaselineOptions {
            epochs: 30,
            learning_rate: 1e-3,
            svm_max_train: 2000,
            svm_c: 1.0,
            resnet_epochs: 4,
            resnet_max_train: 4000,
            resnet_learning_rate: 1e-3,
            seed: 1,
        }
    }
}

/// 0/1 targets per output: one-hot classes or the nine property labels.
fn targets(data: &Dataset, idx: &[usize]) -> Vec<Vec<f32>> {
    idx.iter()
        .map(|&i| match data.task {
            Task::Object => {
                let mut t = vec![0.0; data.label_names.len()];
                if let Some(&c) = data.classes.get(i) {
                    if let Some(slot) = t.get_mut(c as usize) {
                        *slot = 1.0;
                    }
                }
                t
            }
            Task::Properties => data.property_targets(i).to_vec(),
        })
        .collect()
}

fn outputs(data: &Dataset) -> usize {
    match data.task {
        Task::Object => data.label_names.len(),
        Task::Properties => PROPERTY_LABELS.len(),
    }
}

/// Trains `baseline` on the samples `train` and evaluates it on `test` as the MS-CNN is.
/// `map` is the hand map at the start of each frame (the ResNet's input); `progress` gets a
/// line per epoch of the baselines that train by epochs.
pub fn evaluate_baseline(
    baseline: Baseline,
    data: &Dataset,
    map: MapShape,
    train: &[usize],
    test: &[usize],
    opts: &BaselineOptions,
    progress: &mut dyn FnMut(String),
) -> Result<Evaluation> {
    if train.is_empty() || test.is_empty() {
        return Err(BaselineError::Data {
            baseline: baseline.name(),
            reason: "an empty train or test split".into(),
        });
    }
    if map.len() > data.frame_len {
        return Err(BaselineError::Data {
            baseline: baseline.name(),
            reason: format!(
                "a {}x{}x{} hand map does not fit in {}-value frames",
                map.channels, map.rows, map.cols, data.frame_len
            ),
        });
    }
    let standard = Standardisation::fit(data, train, &StandardiseRule::baselines());
    let probs = match baseline {
        Baseline::Linear => linear(data, train, test, &standard, opts, progress)?,
        Baseline::Svm => svm(data, train, test, &standard, opts, progress)?,
        Baseline::ResNet18 => resnet18(data, map, train, test, &standard, opts, progress)?,
    };
    Ok(match data.task {
        Task::Object => {
            let predicted: Vec<usize> = probs
                .iter()
                .map(|p| {
                    p.iter()
                        .enumerate()
                        .max_by(|a, b| a.1.total_cmp(b.1))
                        .map_or(0, |(i, _)| i)
                })
                .collect();
            let truth: Vec<usize> = test.iter().map(|&i| data.classes[i] as usize).collect();
            Evaluation::Object(object_eval(
                &predicted,
                &truth,
                &data.label_names,
                opts.seed,
            ))
        }
        Task::Properties => {
            let t: Vec<[f32; 9]> = test.iter().map(|&i| data.property_targets(i)).collect();
            let labels: Vec<String> = PROPERTY_LABELS.iter().map(|s| s.to_string()).collect();
            Evaluation::Properties(property_eval(&probs, &t, &labels, opts.seed))
        }
    })
}

/// Mean binary cross-entropy of logits `x` against 0/1 targets `t`, in the form that does not
/// overflow for large logits: `max(x, 0) - x t + log(1 + exp(-|x|))` (candle-nn's
/// `binary_cross_entropy_with_logit` takes the log of a saturated sigmoid and gives NaN).
fn stable_bce_with_logits(x: &Tensor, t: &Tensor) -> candle_core::Result<Tensor> {
    let softplus = (x.abs()?.neg()?.exp()? + 1.0)?.log()?;
    (x.relu()? - x.mul(t)?)?.add(&softplus)?.mean_all()
}

/// The linear classifier's test probabilities.
fn linear(
    data: &Dataset,
    train: &[usize],
    test: &[usize],
    standard: &Standardisation,
    opts: &BaselineOptions,
    progress: &mut dyn FnMut(String),
) -> Result<Vec<Vec<f32>>> {
    let dev = Device::Cpu;
    let d = data.frame_len;
    let k = outputs(data);
    let x = Tensor::from_vec(standard.apply(data, train), (train.len(), d), &dev)?;
    let t: Vec<f32> = targets(data, train).into_iter().flatten().collect();
    let y = Tensor::from_vec(t, (train.len(), k), &dev)?;
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
    // Zero initial weights (the loss is convex; nothing random to seed).
    let zero = candle_nn::Init::Const(0.0);
    let layer = candle_nn::Linear::new(
        vb.get_with_hints((k, d), "linear.weight", zero)?,
        Some(vb.get_with_hints(k, "linear.bias", zero)?),
    );
    let mut opt = candle_nn::AdamW::new(
        vm.all_vars(),
        candle_nn::ParamsAdamW {
            lr: opts.learning_rate,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut order: Vec<u32> = (0..train.len() as u32).collect();
    let started = std::time::Instant::now();
    for epoch in 0..opts.epochs {
        progress(format!(
            "linear: epoch {}/{} ({:.1} s)",
            epoch + 1,
            opts.epochs,
            started.elapsed().as_secs_f64()
        ));
        order.shuffle(&mut rng);
        for chunk in order.chunks(100) {
            let idx = Tensor::from_slice(chunk, chunk.len(), &dev)?;
            let xb = x.index_select(&idx, 0)?;
            let yb = y.index_select(&idx, 0)?;
            let logits = layer.forward(&xb)?;
            let loss = match data.task {
                Task::Object => {
                    let classes = yb.argmax(D::Minus1)?;
                    candle_nn::loss::cross_entropy(&logits, &classes)?
                }
                Task::Properties => stable_bce_with_logits(&logits, &yb)?,
            };
            opt.backward_step(&loss)?;
        }
    }
    let xt = Tensor::from_vec(standard.apply(data, test), (test.len(), d), &dev)?;
    let logits = layer.forward(&xt)?;
    let p = match data.task {
        Task::Object => candle_nn::ops::softmax_last_dim(&logits)?,
        Task::Properties => candle_nn::ops::sigmoid(&logits)?,
    };
    Ok(p.to_vec2::<f32>()?)
}

/// `train`, or `max` of its samples drawn with `seed` (in their original order).
fn at_most(train: &[usize], max: usize, seed: u64) -> Vec<usize> {
    let mut picked = train.to_vec();
    if picked.len() > max.max(1) {
        picked.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        picked.truncate(max.max(1));
        picked.sort_unstable();
    }
    picked
}

/// ResNet-18's test probabilities.
#[allow(clippy::too_many_arguments)]
fn resnet18(
    data: &Dataset,
    map: MapShape,
    train: &[usize],
    test: &[usize],
    standard: &Standardisation,
    opts: &BaselineOptions,
    progress: &mut dyn FnMut(String),
) -> Result<Vec<Vec<f32>>> {
    let dev = Device::Cpu;
    let d = data.frame_len;
    let k = outputs(data);
    let picked = at_most(train, opts.resnet_max_train, opts.seed);
    let x = Tensor::from_vec(standard.apply(data, &picked), (picked.len(), d), &dev)?;
    let (y, head) = match data.task {
        Task::Object => {
            let c: Vec<u32> = picked.iter().map(|&i| data.classes[i]).collect();
            (
                Tensor::from_vec(c, picked.len(), &dev)?,
                resnet::Head::Softmax,
            )
        }
        Task::Properties => {
            let t: Vec<f32> = targets(data, &picked).into_iter().flatten().collect();
            (
                Tensor::from_vec(t, (picked.len(), k), &dev)?,
                resnet::Head::Sigmoid,
            )
        }
    };
    let xt = Tensor::from_vec(standard.apply(data, test), (test.len(), d), &dev)?;
    let ropts = resnet::ResNetOptions {
        epochs: opts.resnet_epochs,
        learning_rate: opts.resnet_learning_rate,
        batch: 100,
        seed: opts.seed,
    };
    let epochs = opts.resnet_epochs;
    let n = picked.len();
    let started = std::time::Instant::now();
    let probs = resnet::train_and_predict(&x, &y, &xt, map, k, head, &ropts, |e, loss| {
        let s = started.elapsed().as_secs_f64();
        progress(format!(
            "ResNet-18 epoch {e}/{epochs}: loss {loss:.4}, {:.0} samples/s",
            (e * n) as f64 / s.max(1e-9)
        ))
    })
    .map_err(|e| BaselineError::Data {
        baseline: Baseline::ResNet18.name(),
        reason: e.to_string(),
    })?;
    Ok(probs)
}

/// The SVMs' test probabilities (Platt scaling), one SVM per output.
fn svm(
    data: &Dataset,
    train: &[usize],
    test: &[usize],
    standard: &Standardisation,
    opts: &BaselineOptions,
    progress: &mut dyn FnMut(String),
) -> Result<Vec<Vec<f32>>> {
    let d = data.frame_len;
    let k = outputs(data);
    let started = std::time::Instant::now();
    let picked = at_most(train, opts.svm_max_train, opts.seed);
    let to_array = |idx: &[usize]| -> Result<Array2<f64>> {
        let v: Vec<f64> = standard
            .apply(data, idx)
            .into_iter()
            .map(f64::from)
            .collect();
        Array2::from_shape_vec((idx.len(), d), v).map_err(|e| BaselineError::Svm(e.to_string()))
    };
    let x = to_array(&picked)?;
    let xt = to_array(test)?;
    let t = targets(data, &picked);
    let mut probs = vec![vec![0f32; k]; test.len()];
    for out in 0..k {
        progress(format!(
            "svm: output {}/{k} ({:.1} s)",
            out + 1,
            started.elapsed().as_secs_f64()
        ));
        let y: Array1<bool> = t.iter().map(|row| row[out] > 0.5).collect();
        let positives = y.iter().filter(|&&b| b).count();
        let column: Vec<f32> = if positives == 0 || positives == y.len() {
            // One class only: the SVM cannot be fitted; the answer is that class.
            vec![if positives == 0 { 0.0 } else { 1.0 }; test.len()]
        } else {
            let set = linfa::Dataset::new(x.clone(), y);
            let model = Svm::<f64, Pr>::params()
                .pos_neg_weights(opts.svm_c, opts.svm_c)
                // exp(-|a - b|^2 / eps): eps = the number of standardised values, so the
                // kernel width follows the data's spread (scikit-learn's gamma = "scale").
                .gaussian_kernel(d as f64)
                .fit(&set)
                .map_err(|e| BaselineError::Svm(e.to_string()))?;
            let p: Array1<Pr> = model.predict(&xt);
            p.iter().map(|v| **v).collect()
        };
        for (row, v) in probs.iter_mut().zip(column) {
            row[out] = v;
        }
    }
    Ok(probs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use tactile_core::Provenance;

    /// A 3 x 6 x 4 hand map and 4 joints.
    const MAP: MapShape = MapShape {
        channels: 3,
        rows: 6,
        cols: 4,
    };

    /// The baselines that look at single values (linear, SVM) get three classes that differ
    /// in one value each; the ResNet, a CNN, three classes that differ in one channel of the
    /// map each (over every cell). Plus noise; the split masks say which samples train and
    /// test.
    fn separable_for(b: Baseline, task: Task) -> Dataset {
        match b {
            Baseline::ResNet18 => separable(task, |c, j| j / (MAP.rows * MAP.cols) == c, 150),
            _ => separable(task, |c, j| j == c, 300),
        }
    }

    fn separable(task: Task, signal: fn(usize, usize) -> bool, n: usize) -> Dataset {
        let d = MAP.len() + 4;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut frames = Vec::with_capacity(n * d);
        let mut classes = Vec::new();
        let mut levels = Vec::new();
        for i in 0..n {
            let c = i % 3;
            for j in 0..d {
                let noise = rand::Rng::random_range(&mut rng, -0.2f32..0.2);
                frames.push(if signal(c, j) { 2.0 + noise } else { noise });
            }
            classes.push(c as u32);
            levels.push([c as u8, (2 - c) as u8, 0]);
        }
        let train: Vec<bool> = (0..n).map(|i| i % 5 != 0).collect();
        let test: Vec<bool> = train.iter().map(|t| !t).collect();
        let mut splits = BTreeMap::new();
        splits.insert("train".to_string(), train);
        splits.insert("test".to_string(), test);
        Dataset {
            task,
            layout_name: "test".into(),
            layout_hash: "sha256:0".into(),
            frame_len: d,
            frames,
            classes: if task == Task::Object {
                classes
            } else {
                Vec::new()
            },
            property_levels: if task == Task::Properties {
                levels
            } else {
                Vec::new()
            },
            label_names: match task {
                Task::Object => vec!["a".into(), "b".into(), "c".into()],
                Task::Properties => PROPERTY_LABELS.iter().map(|s| s.to_string()).collect(),
            },
            trial: vec![0; n],
            step: (0..n as u32).collect(),
            trials: vec!["t".into()],
            trial_objects: Vec::new(),
            trial_hands: Vec::new(),
            splits,
            provenance: Provenance {
                source: "test".into(),
                seed: 3,
                sampling: "test".into(),
                synthetic: true,
                calibration: Default::default(),
                input: Default::default(),
                taxel_response: None,
            },
        }
    }

    #[test]
    fn the_loss_stays_finite_for_saturated_logits() {
        let dev = Device::Cpu;
        let x = Tensor::new(&[[-200f32, 200.0, 0.0]], &dev).unwrap();
        let t = Tensor::new(&[[1f32, 0.0, 1.0]], &dev).unwrap();
        let l = stable_bce_with_logits(&x, &t)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        // (200 + 200 + ln 2) / 3
        assert!((l - (400.0 + 2f32.ln()) / 3.0).abs() < 1e-3, "{l}");
    }

    #[test]
    fn every_baseline_separates_separable_classes() {
        let opts = BaselineOptions {
            epochs: 60,
            learning_rate: 0.05,
            resnet_epochs: 20,
            ..BaselineOptions::default()
        };
        for b in Baseline::ALL {
            let data = separable_for(b, Task::Object);
            let (train, test) = (data.split("train").unwrap(), data.split("test").unwrap());
            let mut lines = Vec::new();
            let e = evaluate_baseline(b, &data, MAP, &train, &test, &opts, &mut |l| lines.push(l))
                .unwrap();
            if b == Baseline::ResNet18 {
                assert_eq!(lines.len(), 20, "{lines:?}");
                assert!(
                    lines[19].starts_with("ResNet-18 epoch 20/20: loss "),
                    "{lines:?}"
                );
            }
            let Evaluation::Object(o) = e else {
                panic!("not an object evaluation")
            };
            assert_eq!(o.samples, test.len());
            assert!(
                o.accuracy_percent > 95.0,
                "{}: {}",
                b.name(),
                o.accuracy_percent
            );
        }
    }

    #[test]
    fn properties_go_through_the_property_evaluation() {
        let opts = BaselineOptions {
            epochs: 60,
            learning_rate: 0.05,
            resnet_epochs: 20,
            ..BaselineOptions::default()
        };
        for b in Baseline::ALL {
            let data = separable_for(b, Task::Properties);
            let (train, test) = (data.split("train").unwrap(), data.split("test").unwrap());
            let e = evaluate_baseline(b, &data, MAP, &train, &test, &opts, &mut |_| {}).unwrap();
            let Evaluation::Properties(p) = e else {
                panic!("not a properties evaluation")
            };
            assert_eq!(p.per_label.len(), 9);
            // heaviness and softness levels follow the class; slipperiness is always low.
            assert!(
                p.accuracy_percent > 90.0,
                "{}: {}",
                b.name(),
                p.accuracy_percent
            );
        }
        let data = separable_for(Baseline::Svm, Task::Properties);
        let (train, test) = (data.split("train").unwrap(), data.split("test").unwrap());
        assert!(
            evaluate_baseline(Baseline::Svm, &data, MAP, &[], &test, &opts, &mut |_| {}).is_err()
        );
        let too_big = MapShape { rows: 7, ..MAP };
        let err = evaluate_baseline(
            Baseline::ResNet18,
            &data,
            too_big,
            &train,
            &test,
            &opts,
            &mut |_| {},
        )
        .unwrap_err();
        assert!(
            err.to_string()
                .contains("3x7x4 hand map does not fit in 76-value frames"),
            "{err}"
        );
    }
}
