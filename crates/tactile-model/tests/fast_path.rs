//! The packed batch-1 path (`tactile_model::packed`) against the candle graph: every
//! architecture, both tasks, with and without input standardisation, every kernel this CPU
//! runs, f32 and bf16 weights.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tactile_layout::Layout;
use tactile_model::packed::Kernel;
use tactile_model::{Arch, Backend, Model, NetConfig, Task};

/// A random model whose standardisation (when on) has non-trivial shift and scale.
fn model(layout: &Layout, arch: Arch, task: Task, standardize: bool, seed: u64) -> Model {
    let labels: Vec<String> = match task {
        Task::Object => (0..20).map(|i| format!("o{i}")).collect(),
        Task::Properties => tactile_core::PROPERTY_LABELS
            .iter()
            .map(|s| s.to_string())
            .collect(),
    };
    let config = NetConfig {
        standardize,
        ..NetConfig::new(arch, labels.len())
    };
    let dev = Device::Cpu;
    let m = Model::new_random(layout, config, task, labels, seed, &dev).unwrap();
    if !standardize {
        return m;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
    let n = layout.len();
    let mut tensors: HashMap<String, Tensor> = m.tensors().clone();
    let shift: Vec<f32> = (0..n).map(|_| rng.random::<f32>() * 0.2).collect();
    let scale: Vec<f32> = (0..n).map(|_| 0.5 + rng.random::<f32>() * 3.0).collect();
    tensors.insert(
        "input.shift".into(),
        Tensor::from_vec(shift, n, &dev).unwrap(),
    );
    tensors.insert(
        "input.scale".into(),
        Tensor::from_vec(scale, n, &dev).unwrap(),
    );
    Model::from_tensors(m.info.clone(), m.plan().clone(), tensors, &dev).unwrap()
}

fn frames(layout: &Layout, count: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count * layout.len())
        .map(|_| rng.random::<f32>() * 0.6)
        .collect()
}

fn max_diff(a: &[Vec<f32>], b: &[Vec<f32>]) -> f32 {
    a.iter()
        .flatten()
        .zip(b.iter().flatten())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn fast_path_matches_candle_on_all_architectures_and_tasks() {
    let layout = Layout::default_layout().unwrap();
    let n = layout.len();
    let batch = 3;
    let xs = frames(&layout, batch, 5);
    eprintln!(
        "kernels tested: {:?}; skipped, this CPU lacks them: {:?}",
        Kernel::available(),
        Kernel::unavailable()
    );
    for (i, arch) in Arch::ALL.into_iter().enumerate() {
        for task in [Task::Object, Task::Properties] {
            // Standardisation on for every other architecture keeps the test short.
            let standardize = i % 2 == 0;
            let m = model(&layout, arch, task, standardize, i as u64 + 1);
            assert_eq!(m.backend(), Backend::Fast);
            let want = m.predict_batch_candle(&xs).unwrap();
            let got = m.predict_batch(&xs).unwrap();
            let d = max_diff(&want, &got);
            assert!(d <= 2e-5, "{arch} {task}: fast vs candle {d}");
            for kernel in Kernel::available() {
                let net = m.packed_net().clone().with_kernel(kernel);
                let mut scratch = net.scratch();
                let mut probs = vec![0.0; net.outputs()];
                for b in 0..batch {
                    net.forward(&xs[b * n..(b + 1) * n], &mut scratch, &mut probs)
                        .unwrap();
                    let d = max_diff(&want[b..b + 1], &[probs.clone()]);
                    assert!(d <= 2e-5, "{arch} {task} {kernel:?} frame {b}: {d}");
                }
            }
            let bf16 = m.with_backend(Backend::FastBf16).unwrap();
            let got = bf16.predict_batch(&xs).unwrap();
            let d = max_diff(&want, &got);
            // bf16 weights: a probability moves by at most a few hundredths here.
            assert!(d <= 0.05, "{arch} {task}: bf16 vs candle {d}");
        }
    }
}

#[test]
fn candle_backend_is_the_candle_graph_and_bad_frames_are_errors() {
    let layout = Layout::default_layout().unwrap();
    let m = model(&layout, Arch::IV, Task::Object, true, 9)
        .with_backend(Backend::Candle)
        .unwrap();
    let xs = frames(&layout, 2, 3);
    assert_eq!(
        m.predict_batch(&xs).unwrap(),
        m.predict_batch_candle(&xs).unwrap()
    );
    let mut probs = vec![0.0; 20];
    assert!(m.predict_into(&xs[..10], &mut probs).is_err());
    assert!(m
        .predict_into(&xs[..layout.len()], &mut probs[..3])
        .is_err());
    assert!(m.predict(&xs[..layout.len() - 1]).is_err());
    let fast = m.with_backend(Backend::Fast).unwrap();
    assert!(fast.predict(&[]).is_err());
    assert!(fast.predict_batch(&xs[..layout.len() + 1]).is_err());
    // Non-finite inputs give non-finite or valid outputs, never a panic.
    let mut bad = xs[..layout.len()].to_vec();
    bad[5] = f32::NAN;
    bad[700] = f32::INFINITY;
    let _ = fast.predict(&bad).unwrap();
}

#[test]
fn concurrent_callers_get_the_same_answers() {
    let layout = Layout::default_layout().unwrap();
    let m = model(&layout, Arch::IV, Task::Properties, false, 4);
    let xs = frames(&layout, 8, 8);
    let want = m.predict_batch(&xs).unwrap();
    std::thread::scope(|s| {
        for _ in 0..3 {
            s.spawn(|| {
                for _ in 0..5 {
                    assert_eq!(m.predict_batch(&xs).unwrap(), want);
                }
            });
        }
    });
}

#[test]
fn a_transferred_properties_model_shares_the_conv_pass() {
    let layout = Layout::default_layout().unwrap();
    let dev = Device::Cpu;
    let object = model(&layout, Arch::IV, Task::Object, true, 21);
    let fresh = model(&layout, Arch::IV, Task::Properties, true, 22);
    // Transfer: the conv layers and the standardisation are the recognition model's.
    let mut tensors = fresh.tensors().clone();
    for (name, t) in object.tensors() {
        if tactile_model::Plan::is_conv_param(name) {
            tensors.insert(name.clone(), t.clone());
        }
    }
    let props =
        Model::from_tensors(fresh.info.clone(), fresh.plan().clone(), tensors, &dev).unwrap();
    assert!(object.packed_net().shares_features(props.packed_net()));
    assert!(!object.packed_net().shares_features(fresh.packed_net()));
    let xs = frames(&layout, 3, 13);
    let n = layout.len();
    for other in [&props, &fresh] {
        for b in 0..3 {
            let f = &xs[b * n..(b + 1) * n];
            let (mut a, mut p) = (vec![0.0; 20], vec![0.0; 9]);
            object.predict_pair_into(other, f, &mut a, &mut p).unwrap();
            assert_eq!(a, object.predict(f).unwrap());
            assert_eq!(p, other.predict(f).unwrap());
        }
    }
    // A pair with a candle-backend model, and wrong output sizes.
    let candle = object.with_backend(Backend::Candle).unwrap();
    let f = &xs[..n];
    let (mut a, mut p) = (vec![0.0; 20], vec![0.0; 9]);
    candle.predict_pair_into(&props, f, &mut a, &mut p).unwrap();
    let d = max_diff(&[a], &[candle.predict_batch_candle(f).unwrap().remove(0)]);
    assert!(d <= 1e-6);
    let fast = candle.with_backend(Backend::Fast).unwrap();
    let mut short = vec![0.0; 3];
    assert!(fast
        .predict_pair_into(&props, f, &mut [0.0; 20], &mut short)
        .is_err());
}
