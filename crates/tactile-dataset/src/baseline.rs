//! Simple baselines on raw frames, to tell whether a dataset is trivially separable: nearest
//! class centroid and a linear softmax (object task) or linear logistic (properties)
//! classifier on the standardised raw values. Plain Rust, no framework: they are measuring
//! sticks for the data, not models to ship.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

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
pub fn baselines(ds: &Dataset, epochs: usize, seed: u64) -> BaselineScores {
    baselines_on(ds, "train", "test", epochs, seed)
}

/// Computes the baselines training on split `train` and testing on split `test`.
pub fn baselines_on(
    ds: &Dataset,
    train: &str,
    test: &str,
    epochs: usize,
    seed: u64,
) -> BaselineScores {
    let train = ds.split(train);
    let test = ds.split(test);
    let d = ds.frame_len;
    // Standardise with the train split's mean and spread.
    let mut mean = vec![0.0f64; d];
    let mut var = vec![0.0f64; d];
    for &i in &train {
        for (j, v) in ds.frame(i).iter().enumerate() {
            mean[j] += *v as f64;
        }
    }
    let n = train.len().max(1) as f64;
    mean.iter_mut().for_each(|m| *m /= n);
    for &i in &train {
        for (j, v) in ds.frame(i).iter().enumerate() {
            var[j] += (*v as f64 - mean[j]).powi(2);
        }
    }
    let scale: Vec<f32> = var
        .iter()
        .map(|v| {
            let s = (v / n).sqrt();
            if s > 1e-9 {
                (1.0 / s) as f32
            } else {
                0.0
            }
        })
        .collect();
    let standard = |i: usize| -> Vec<f32> {
        ds.frame(i)
            .iter()
            .enumerate()
            .map(|(j, v)| (v - mean[j] as f32) * scale[j])
            .collect()
    };
    let xs_train: Vec<Vec<f32>> = train.iter().map(|&i| standard(i)).collect();
    let xs_test: Vec<Vec<f32>> = test.iter().map(|&i| standard(i)).collect();
    let outputs = ds.outputs();
    let targets = |i: usize| -> Vec<f32> {
        match ds.task {
            Task::Object => {
                let mut t = vec![0.0; outputs];
                t[ds.classes[i] as usize] = 1.0;
                t
            }
            Task::Properties => ds.property_targets(i).to_vec(),
        }
    };
    let ys_train: Vec<Vec<f32>> = train.iter().map(|&i| targets(i)).collect();
    let ys_test: Vec<Vec<f32>> = test.iter().map(|&i| targets(i)).collect();

    let nearest_centroid = (ds.task == Task::Object).then(|| {
        let mut centroids = vec![vec![0.0f64; d]; outputs];
        let mut counts = vec![0usize; outputs];
        for &i in &train {
            let c = ds.classes[i] as usize;
            counts[c] += 1;
            for (j, v) in ds.frame(i).iter().enumerate() {
                centroids[c][j] += *v as f64;
            }
        }
        for (c, cent) in centroids.iter_mut().enumerate() {
            cent.iter_mut().for_each(|v| *v /= counts[c].max(1) as f64);
        }
        let correct = test
            .iter()
            .filter(|&&i| {
                let f = ds.frame(i);
                let best = (0..outputs)
                    .min_by(|&a, &b| {
                        let da: f64 = f
                            .iter()
                            .zip(&centroids[a])
                            .map(|(x, c)| (*x as f64 - c).powi(2))
                            .sum();
                        let db: f64 = f
                            .iter()
                            .zip(&centroids[b])
                            .map(|(x, c)| (*x as f64 - c).powi(2))
                            .sum();
                        da.total_cmp(&db)
                    })
                    .unwrap_or(0);
                best == ds.classes[i] as usize
            })
            .count();
        correct as f64 / test.len().max(1) as f64
    });

    // Linear model trained with Adam on minibatches of 100.
    let mut w = vec![0.0f32; outputs * d];
    let mut b = vec![0.0f32; outputs];
    let (mut mw, mut vw) = (vec![0.0f32; w.len()], vec![0.0f32; w.len()]);
    let (mut mb, mut vb) = (vec![0.0f32; outputs], vec![0.0f32; outputs]);
    let (lr, b1, b2, eps) = (1e-3f32, 0.9f32, 0.999f32, 1e-8f32);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut order: Vec<usize> = (0..xs_train.len()).collect();
    let mut step = 0i32;
    let forward = |w: &[f32], b: &[f32], x: &[f32]| -> Vec<f32> {
        let mut z: Vec<f32> = (0..outputs)
            .map(|o| {
                b[o] + w[o * d..(o + 1) * d]
                    .iter()
                    .zip(x)
                    .map(|(a, c)| a * c)
                    .sum::<f32>()
            })
            .collect();
        match ds.task {
            Task::Object => {
                let m = z.iter().cloned().fold(f32::MIN, f32::max);
                let s: f32 = z.iter().map(|v| (v - m).exp()).sum();
                z.iter_mut().for_each(|v| *v = (*v - m).exp() / s);
            }
            Task::Properties => z.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-*v).exp())),
        }
        z
    };
    let mut gw = vec![0.0f32; w.len()];
    let mut gb = vec![0.0f32; outputs];
    for _ in 0..epochs {
        order.shuffle(&mut rng);
        for batch in order.chunks(100) {
            gw.fill(0.0);
            gb.fill(0.0);
            for &i in batch {
                let p = forward(&w, &b, &xs_train[i]);
                for o in 0..outputs {
                    let g = (p[o] - ys_train[i][o]) / batch.len() as f32;
                    gb[o] += g;
                    for (gwj, xj) in gw[o * d..(o + 1) * d].iter_mut().zip(&xs_train[i]) {
                        *gwj += g * xj;
                    }
                }
            }
            step += 1;
            let (c1, c2) = (1.0 - b1.powi(step), 1.0 - b2.powi(step));
            for j in 0..w.len() {
                mw[j] = b1 * mw[j] + (1.0 - b1) * gw[j];
                vw[j] = b2 * vw[j] + (1.0 - b2) * gw[j] * gw[j];
                w[j] -= lr * (mw[j] / c1) / ((vw[j] / c2).sqrt() + eps);
            }
            for o in 0..outputs {
                mb[o] = b1 * mb[o] + (1.0 - b1) * gb[o];
                vb[o] = b2 * vb[o] + (1.0 - b2) * gb[o] * gb[o];
                b[o] -= lr * (mb[o] / c1) / ((vb[o] / c2).sqrt() + eps);
            }
        }
    }
    let accuracy = |xs: &[Vec<f32>], ys: &[Vec<f32>]| -> f64 {
        let mut correct = 0usize;
        let mut total = 0usize;
        for (x, y) in xs.iter().zip(ys) {
            let p = forward(&w, &b, x);
            match ds.task {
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
    };
    let all_negative = (ds.task == Task::Properties).then(|| {
        let pos: usize = ys_test
            .iter()
            .map(|y| y.iter().filter(|v| **v > 0.5).count())
            .sum();
        1.0 - pos as f64 / (ys_test.len() * 9).max(1) as f64
    });
    BaselineScores {
        task: ds.task,
        train_samples: train.len(),
        test_samples: test.len(),
        nearest_centroid,
        linear: accuracy(&xs_test, &ys_test),
        linear_train: accuracy(&xs_train, &ys_train),
        all_negative,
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
        let s = baselines(&ds, 300, 1);
        assert!(s.nearest_centroid.unwrap() > 0.9, "{s:?}");
        assert!(s.linear > 0.9, "{s:?}");
        ds.classes.shuffle(&mut rng);
        let s = baselines(&ds, 300, 1);
        assert!(s.linear < 0.7, "{s:?}");
    }
}
