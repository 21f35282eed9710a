//! Simple baselines on raw frames, to tell whether a dataset is trivially separable: nearest
//! class centroid and a linear softmax (object task) or linear logistic (properties)
//! classifier on the standardised raw values. Plain Rust, no framework: they are measuring
//! sticks for the data, not models to ship.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use tactile_core::dataset::Result;
use tactile_core::{Split, Standardisation, StandardiseRule};

use crate::{Dataset, Task};

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BaselineScores {
    pub task: Task,
    pub train_samples: usize,
    pub test_samples: usize,
    /// Object task: test accuracy of nearest class centroid (raw values).
    pub nearest_centroid: Option<f64>,
    /// Test accuracy of the linear classifier (object: top-1; properties: mean over the nine
    /// outputs at threshold 0.5).
    pub linear: f64,
    /// Train accuracy of the linear classifier (how much it could fit).
    pub linear_train: f64,
    /// Properties: accuracy of always answering "no" on every label (the floor).
    pub all_negative: Option<f64>,
}

/// Computes the baselines on the `train`/`test` split.
pub fn baselines(ds: &Dataset, epochs: usize, seed: u64) -> Result<BaselineScores> {
    baselines_on(
        ds,
        Split::Train.name(),
        Split::Test.name(),
        epochs,
        seed,
        &|_, _| {},
    )
}

/// Computes the baselines training on split `train` and testing on split `test`; an error
/// when the dataset has no such split.
pub fn baselines_on(
    ds: &Dataset,
    train: &str,
    test: &str,
    epochs: usize,
    seed: u64,
    progress: &dyn Fn(usize, usize),
) -> Result<BaselineScores> {
    let train = ds.split(train)?;
    let test = ds.split(test)?;
    // Standardise with the train split's mean and spread.
    let standard = Standardisation::fit(ds, &train, &StandardiseRule::measuring_stick());
    let rows = |idx: &[usize]| -> Vec<Vec<f32>> {
        idx.iter()
            .map(|&i| {
                let mut x = Vec::with_capacity(ds.frame_len);
                standard.apply_into(ds, i, &mut x);
                x
            })
            .collect()
    };
    let (xs_train, xs_test) = (rows(&train), rows(&test));
    let ys_train: Vec<Vec<f32>> = train.iter().map(|&i| targets(ds, i)).collect();
    let ys_test: Vec<Vec<f32>> = test.iter().map(|&i| targets(ds, i)).collect();
    let linear = Linear::train(ds, &xs_train, &ys_train, epochs, seed, progress);
    let all_negative = (ds.task == Task::Properties).then(|| {
        let pos: usize = ys_test
            .iter()
            .map(|y| y.iter().filter(|v| **v > 0.5).count())
            .sum();
        1.0 - pos as f64 / (ys_test.len() * 9).max(1) as f64
    });
    Ok(BaselineScores {
        task: ds.task,
        train_samples: train.len(),
        test_samples: test.len(),
        nearest_centroid: (ds.task == Task::Object).then(|| nearest_centroid(ds, &train, &test)),
        linear: linear.accuracy(&xs_test, &ys_test),
        linear_train: linear.accuracy(&xs_train, &ys_train),
        all_negative,
    })
}

/// The 0/1 targets of sample `i`: one-hot class (object task) or the nine property labels.
fn targets(ds: &Dataset, i: usize) -> Vec<f32> {
    match ds.task {
        Task::Object => {
            let mut t = vec![0.0; ds.outputs()];
            t[ds.classes[i] as usize] = 1.0;
            t
        }
        Task::Properties => ds.property_targets(i).to_vec(),
    }
}

/// Test accuracy of the nearest class centroid (of the raw training values, object task).
fn nearest_centroid(ds: &Dataset, train: &[usize], test: &[usize]) -> f64 {
    let (d, outputs) = (ds.frame_len, ds.outputs());
    let mut centroids = vec![vec![0.0f64; d]; outputs];
    let mut counts = vec![0usize; outputs];
    for &i in train {
        let c = ds.classes[i] as usize;
        counts[c] += 1;
        for (j, v) in ds.frame(i).iter().enumerate() {
            centroids[c][j] += *v as f64;
        }
    }
    for (c, cent) in centroids.iter_mut().enumerate() {
        cent.iter_mut().for_each(|v| *v /= counts[c].max(1) as f64);
    }
    let distance = |f: &[f32], c: &[f64]| -> f64 {
        f.iter().zip(c).map(|(x, c)| (*x as f64 - c).powi(2)).sum()
    };
    let correct = test
        .iter()
        .filter(|&&i| {
            let f = ds.frame(i);
            let best = (0..outputs)
                .min_by(|&a, &b| distance(f, &centroids[a]).total_cmp(&distance(f, &centroids[b])))
                .unwrap_or(0);
            best == ds.classes[i] as usize
        })
        .count();
    correct as f64 / test.len().max(1) as f64
}

/// A linear classifier: softmax (object task) or one logistic output per label (properties).
struct Linear {
    task: Task,
    outputs: usize,
    /// Values per input.
    d: usize,
    /// `outputs` rows of `d` weights.
    w: Vec<f32>,
    b: Vec<f32>,
}

impl Linear {
    /// Trained with Adam (step 1e-3) on minibatches of 100, from zero weights, shuffled with
    /// a ChaCha RNG seeded with `seed`.
    /// Trains for `epochs`, telling `progress` (epochs done, epochs) after each.
    fn train(
        ds: &Dataset,
        xs: &[Vec<f32>],
        ys: &[Vec<f32>],
        epochs: usize,
        seed: u64,
        progress: &dyn Fn(usize, usize),
    ) -> Linear {
        let (outputs, d) = (ds.outputs(), ds.frame_len);
        let mut m = Linear {
            task: ds.task,
            outputs,
            d,
            w: vec![0.0f32; outputs * d],
            b: vec![0.0f32; outputs],
        };
        let (mut mw, mut vw) = (vec![0.0f32; m.w.len()], vec![0.0f32; m.w.len()]);
        let (mut mb, mut vb) = (vec![0.0f32; outputs], vec![0.0f32; outputs]);
        let (lr, b1, b2, eps) = (1e-3f32, 0.9f32, 0.999f32, 1e-8f32);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut order: Vec<usize> = (0..xs.len()).collect();
        let mut step = 0i32;
        let mut gw = vec![0.0f32; m.w.len()];
        let mut gb = vec![0.0f32; outputs];
        for epoch in 0..epochs {
            progress(epoch, epochs);
            order.shuffle(&mut rng);
            for batch in order.chunks(100) {
                m.gradient(batch, xs, ys, &mut gw, &mut gb);
                step += 1;
                let (c1, c2) = (1.0 - b1.powi(step), 1.0 - b2.powi(step));
                for j in 0..m.w.len() {
                    mw[j] = b1 * mw[j] + (1.0 - b1) * gw[j];
                    vw[j] = b2 * vw[j] + (1.0 - b2) * gw[j] * gw[j];
                    m.w[j] -= lr * (mw[j] / c1) / ((vw[j] / c2).sqrt() + eps);
                }
                for o in 0..outputs {
                    mb[o] = b1 * mb[o] + (1.0 - b1) * gb[o];
                    vb[o] = b2 * vb[o] + (1.0 - b2) * gb[o] * gb[o];
                    m.b[o] -= lr * (mb[o] / c1) / ((vb[o] / c2).sqrt() + eps);
                }
            }
        }
        m
    }

    /// The mean loss gradient over the samples `batch` of `xs`, into `gw` and `gb`.
    fn gradient(
        &self,
        batch: &[usize],
        xs: &[Vec<f32>],
        ys: &[Vec<f32>],
        gw: &mut [f32],
        gb: &mut [f32],
    ) {
        let d = self.d;
        gw.fill(0.0);
        gb.fill(0.0);
        for &i in batch {
            let p = self.forward(&xs[i]);
            for o in 0..self.outputs {
                let g = (p[o] - ys[i][o]) / batch.len() as f32;
                gb[o] += g;
                for (gwj, xj) in gw[o * d..(o + 1) * d].iter_mut().zip(&xs[i]) {
                    *gwj += g * xj;
                }
            }
        }
    }

    /// The output probabilities for input `x`.
    fn forward(&self, x: &[f32]) -> Vec<f32> {
        let d = self.d;
        let mut z: Vec<f32> = (0..self.outputs)
            .map(|o| {
                self.b[o]
                    + self.w[o * d..(o + 1) * d]
                        .iter()
                        .zip(x)
                        .map(|(a, c)| a * c)
                        .sum::<f32>()
            })
            .collect();
        match self.task {
            Task::Object => {
                let m = z.iter().cloned().fold(f32::MIN, f32::max);
                let s: f32 = z.iter().map(|v| (v - m).exp()).sum();
                z.iter_mut().for_each(|v| *v = (*v - m).exp() / s);
            }
            Task::Properties => z.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-*v).exp())),
        }
        z
    }

    /// Object task: top-1 accuracy; properties: the mean over the nine outputs at threshold
    /// 0.5.
    fn accuracy(&self, xs: &[Vec<f32>], ys: &[Vec<f32>]) -> f64 {
        let mut correct = 0usize;
        let mut total = 0usize;
        for (x, y) in xs.iter().zip(ys) {
            let p = self.forward(x);
            match self.task {
                Task::Object => {
                    let arg = |v: &[f32]| {
                        v.iter()
                            .enumerate()
                            .max_by(|a, b| a.1.total_cmp(b.1))
                            .map_or(0, |(i, _)| i)
                    };
                    correct += (arg(&p) == arg(y)) as usize;
                    total += 1;
                }
                Task::Properties => {
                    for (pi, yi) in p.iter().zip(y) {
                        correct += ((*pi >= 0.5) == (*yi >= 0.5)) as usize;
                        total += 1;
                    }
                }
            }
        }
        correct as f64 / total.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Provenance;
    use std::collections::BTreeMap;

    /// Two classes separated along one axis: both baselines must find it; shuffled labels:
    /// neither can beat chance by much.
    #[test]
    fn baselines_separate_separable_data_and_not_noise() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 400;
        let d = 10;
        let classes: Vec<u32> = (0..n).map(|i| (i % 2) as u32).collect();
        let mut frames = Vec::new();
        for &c in &classes {
            for j in 0..d {
                let noise: f32 = rand::Rng::random_range(&mut rng, -1.0..1.0);
                frames.push(if j == 3 {
                    c as f32 * 3.0 + noise
                } else {
                    noise
                });
            }
        }
        let test: Vec<bool> = (0..n).map(|i| i % 5 == 0).collect();
        let mut ds = Dataset {
            task: Task::Object,
            layout_name: "t".into(),
            layout_hash: "h".into(),
            frame_len: d,
            frames,
            classes,
            property_levels: vec![],
            label_names: vec!["a".into(), "b".into()],
            trial: vec![0; n],
            step: vec![0; n],
            trials: vec!["t".into()],
            trial_objects: Vec::new(),
            trial_hands: Vec::new(),
            splits: BTreeMap::from([
                ("train".to_string(), test.iter().map(|t| !t).collect()),
                ("test".to_string(), test),
            ]),
            provenance: Provenance::default(),
        };
        let s = baselines(&ds, 300, 1).unwrap();
        assert!(s.nearest_centroid.unwrap() > 0.9, "{s:?}");
        assert!(s.linear > 0.9, "{s:?}");
        ds.classes.shuffle(&mut rng);
        let s = baselines(&ds, 300, 1).unwrap();
        assert!(s.linear < 0.7, "{s:?}");
    }
}
