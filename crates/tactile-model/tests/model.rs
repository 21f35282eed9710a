//! The MS-CNN family end to end on small synthetic datasets: shapes of all nine
//! architectures against a naive reference, save/load, refusal of mismatched files, a short
//! training run, and transfer learning with frozen conv layers.

use std::collections::BTreeMap;

use candle_core::Device;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tactile_core::{Dataset, Provenance, Task, PROPERTY_LABELS};
use tactile_layout::Layout;
use tactile_model::arch::{Arch, NetConfig, Plan};
use tactile_model::confidence;
use tactile_model::properties::property_answer;
use tactile_model::{
    evaluate, train, Augment, Expect, Model, ModelError, PropertyHead, Standardize, TrainBackend,
    TrainOptions, TrainSpec,
};

fn layout() -> Layout {
    Layout::default_layout().unwrap()
}

/// `n` samples of `classes` objects: each object presses its own seeded pattern of taxels
/// (scaled by a random grip force) plus noise; joints random. Every 5th sample is test.
fn synthetic(layout: &Layout, task: Task, n: usize, classes: usize, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let len = layout.len();
    let taxels: Vec<usize> = (0..layout.patches().len())
        .flat_map(|p| {
            (0..layout.patches()[p].taxels()).flat_map(move |t| (0..3).map(move |c| (p, t, c)))
        })
        .map(|(p, t, c)| layout.taxel_index(p, t, c))
        .collect();
    let patterns: Vec<Vec<f32>> = (0..classes)
        .map(|_| taxels.iter().map(|_| rng.random::<f32>().powi(3)).collect())
        .collect();
    let mut frames = vec![0f32; n * len];
    let mut class = Vec::new();
    let mut levels = Vec::new();
    for i in 0..n {
        let k = i % classes;
        let force = 0.5 + rng.random::<f32>();
        let f = &mut frames[i * len..(i + 1) * len];
        for (j, &ix) in taxels.iter().enumerate() {
            f[ix] = (patterns[k][j] * force * 0.5 + 0.05 * rng.random::<f32>()).min(1.0);
        }
        for v in &mut f[layout.map_len()..] {
            *v = rng.random();
        }
        class.push(k as u32);
        levels.push([(k % 3) as u8, ((k / 3) % 3) as u8, ((k / 9) % 3) as u8]);
    }
    let test: Vec<bool> = (0..n).map(|i| i % 5 == 4).collect();
    let mut splits = BTreeMap::new();
    splits.insert("train".to_string(), test.iter().map(|t| !t).collect());
    splits.insert("test".to_string(), test.clone());
    splits.insert(
        "transfer_train".to_string(),
        (0..n).map(|i| i % 2 == 0).collect(),
    );
    splits.insert(
        "transfer_test".to_string(),
        (0..n).map(|i| i % 2 == 1).collect(),
    );
    let (classes_v, levels_v, labels) = match task {
        Task::Object => (
            class,
            vec![],
            (0..classes).map(|k| format!("object{k}")).collect(),
        ),
        Task::Properties => (
            vec![],
            levels,
            PROPERTY_LABELS.iter().map(|s| s.to_string()).collect(),
        ),
    };
    Dataset {
        task,
        layout_name: layout.name().to_string(),
        layout_hash: layout.hash().to_string(),
        frame_len: len,
        frames,
        classes: classes_v,
        property_levels: levels_v,
        label_names: labels,
        trial: (0..n as u32).collect(),
        step: vec![0; n],
        trials: (0..n).map(|i| format!("t{i}")).collect(),
        trial_objects: Vec::new(),
        trial_hands: Vec::new(),
        splits,
        provenance: Provenance {
            source: "synthetic test".into(),
            seed,
            sampling: "test".into(),
            synthetic: true,
            calibration: Default::default(),
            input: Default::default(),
            taxel_response: None,
        },
    }
}

/// A direct, loop-by-loop implementation of a plan, for checking the gather/matmul one.
fn naive_logits(model: &Model, frame: &[f32]) -> Vec<f32> {
    let plan = model.plan();
    let t = |n: &str| -> Vec<f32> {
        model.tensors()[n]
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
    };
    // Stage outputs: per region, [c][y][x] with the region's width.
    let mut prev: Vec<(usize, Vec<f32>)> = plan
        .input
        .iter()
        .map(|p| {
            let mut v = Vec::new();
            for c in 0..plan.map_channels {
                for y in 0..p.rows {
                    for x in 0..p.cols {
                        v.push(frame[c * plan.plane_len + (p.row + y) * plan.map_cols + p.col + x]);
                    }
                }
            }
            (p.cols, v)
        })
        .collect();
    let mut prev_hw: Vec<usize> = plan.input.iter().map(|p| p.rows * p.cols).collect();
    for c in &plan.convs {
        let mut next = Vec::new();
        for r in &c.regions {
            let w = t(&format!("{}.{}.weight", c.prefix(), r.name));
            let b = t(&format!("{}.{}.bias", c.prefix(), r.name));
            let input = |ci: usize, y: usize, x: usize| -> f32 {
                match r.cells[y * r.in_w + x] {
                    None => 0.0,
                    Some((s, sy, sx)) => {
                        let (sw, v) = &prev[s as usize];
                        v[ci * prev_hw[s as usize] + sy as usize * sw + sx as usize]
                    }
                }
            };
            let mut out = Vec::new();
            for o in 0..c.out_channels {
                for oy in 0..r.out_h {
                    for ox in 0..r.out_w {
                        let mut s = b[o];
                        for ci in 0..c.in_channels {
                            for ky in 0..r.fh {
                                for kx in 0..r.fw {
                                    s += w[((o * c.in_channels + ci) * r.fh + ky) * r.fw + kx]
                                        * input(ci, oy + ky, ox + kx);
                                }
                            }
                        }
                        out.push(s.max(0.0));
                    }
                }
            }
            next.push((r.out_w, out));
        }
        prev_hw = c.regions.iter().map(|r| r.out_h * r.out_w).collect();
        prev = next;
    }
    // Features: region, cell, channel; then the joints.
    let last = plan.convs.last().unwrap();
    let mut feat = Vec::new();
    for (ri, (_, v)) in prev.iter().enumerate() {
        let cells = prev_hw[ri];
        for p in 0..cells {
            for ch in 0..last.out_channels {
                feat.push(v[ch * cells + p]);
            }
        }
    }
    feat.extend_from_slice(&frame[plan.map_len..]);
    let dense = |w: &[f32], b: &[f32], x: &[f32], relu: bool| -> Vec<f32> {
        (0..b.len())
            .map(|o| {
                let s = b[o] + (0..x.len()).map(|i| w[o * x.len() + i] * x[i]).sum::<f32>();
                if relu {
                    s.max(0.0)
                } else {
                    s
                }
            })
            .collect()
    };
    let h = dense(&t("fc1.weight"), &t("fc1.bias"), &feat, true);
    dense(&t("out.weight"), &t("out.bias"), &h, false)
}

fn labels(n: usize) -> Vec<String> {
    (0..n).map(|k| format!("object{k}")).collect()
}

#[test]
fn all_nine_architectures_match_a_naive_reference() {
    let layout = layout();
    let data = synthetic(&layout, Task::Object, 4, 4, 7);
    let dev = Device::Cpu;
    println!("arch  params   conv3 output            fc1 in");
    for arch in Arch::ALL {
        let model = Model::new_random(
            &layout,
            NetConfig::new(arch, 20),
            Task::Object,
            labels(20),
            1,
            &dev,
        )
        .unwrap();
        let plan = model.plan();
        let c3 = plan.convs.last().unwrap();
        println!(
            "{:<5} {:>7}  {} x {}x{}x{}  {:>6}",
            arch.name(),
            plan.param_count(),
            c3.regions.len(),
            c3.regions[0].out_h,
            c3.regions[0].out_w,
            c3.out_channels,
            plan.fc1_in()
        );
        let probs = model.predict_batch(&data.frames).unwrap();
        assert_eq!(probs.len(), 4);
        for (i, p) in probs.iter().enumerate() {
            assert_eq!(p.len(), 20, "{arch}");
            assert!(
                (p.iter().sum::<f32>() - 1.0).abs() < 1e-4,
                "{arch}: softmax"
            );
            let want = naive_logits(&model, data.frame(i));
            let x = candle_core::Tensor::from_slice(data.frame(i), (1, 880), &dev).unwrap();
            let got = model
                .logits(&x)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            for (a, b) in want.iter().zip(&got) {
                assert!(
                    (a - b).abs() <= 1e-3 * (1.0 + a.abs()),
                    "{arch}: {a} vs {b}"
                );
            }
        }
        // Batch of one gives the same as the batch.
        let one = model.predict(data.frame(2)).unwrap();
        for (a, b) in one.iter().zip(&probs[2]) {
            assert!((a - b).abs() < 1e-5);
        }
    }
    let i = Plan::generate(&NetConfig::new(Arch::I, 20), &layout).unwrap();
    let r = &i.convs[0].regions[0];
    assert_eq!((r.out_h, r.out_w, i.convs[0].out_channels), (10, 8, 14));
}

#[test]
fn model_files_round_trip_and_refuse_what_does_not_fit() {
    let layout = layout();
    let dev = Device::Cpu;
    let mut model = Model::new_random(
        &layout,
        NetConfig::new(Arch::IV, 5),
        Task::Object,
        labels(5),
        3,
        &dev,
    )
    .unwrap();
    model.info.dataset = "objects.safetensors".into();
    model.info.metrics = serde_json::json!({"accuracy_percent": 12.5});
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("iv-object.safetensors");
    model.save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(bytes, model.to_bytes().unwrap(), "deterministic bytes");
    let back = Model::load(&path, &layout).unwrap();
    assert_eq!(back.info, model.info);
    let data = synthetic(&layout, Task::Object, 3, 5, 1);
    assert_eq!(
        back.predict_batch(&data.frames).unwrap(),
        model.predict_batch(&data.frames).unwrap()
    );
    assert_eq!(
        back.to_bytes().unwrap(),
        bytes,
        "load -> save gives the same bytes"
    );

    // Metadata is readable by the safetensors crate and says what the contract says.
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta = header.metadata().clone().unwrap();
    for k in [
        "format",
        "architecture",
        "task",
        "labels",
        "layout",
        "layout_hash",
        "normalisation",
        "dataset",
        "seed",
        "epochs",
        "metrics",
    ] {
        assert!(meta.contains_key(k), "{k}");
    }
    assert_eq!(meta["architecture"], "IV");
    assert_eq!(meta["task"], "object");

    // Refusals: one line naming the file and the mismatch.
    let err = Model::load_expecting(
        &path,
        &layout,
        Expect {
            arch: Some(Arch::VI),
            task: None,
        },
        &dev,
    )
    .err()
    .unwrap();
    assert!(matches!(
        err,
        ModelError::Mismatch {
            what: "architecture",
            ..
        }
    ));
    let msg = err.to_string();
    assert!(msg.contains("iv-object.safetensors") && msg.contains("VI") && !msg.contains('\n'));
    let err = Model::load_expecting(
        &path,
        &layout,
        Expect {
            arch: None,
            task: Some(Task::Properties),
        },
        &dev,
    )
    .err()
    .unwrap();
    assert!(
        matches!(err, ModelError::Mismatch { what: "task", .. }),
        "{err}"
    );
    let text = tactile_layout::builtin_text("allegro-uskin")
        .unwrap()
        .replace("taxel_full_scale = 65535.0", "taxel_full_scale = 4096.0");
    let other = Layout::from_toml_str(&text, "other").unwrap();
    assert_ne!(other.hash(), layout.hash());
    let err = Model::load(&path, &other).err().unwrap();
    assert!(
        matches!(
            err,
            ModelError::Mismatch {
                what: "layout hash",
                ..
            }
        ),
        "{err}"
    );
    println!("{err}");
    // A truncated file.
    let broken = Model::new_random(
        &layout,
        NetConfig::new(Arch::V, 5),
        Task::Object,
        labels(5),
        3,
        &dev,
    )
    .unwrap()
    .to_bytes()
    .unwrap();
    let err = Model::from_bytes(
        &broken[..broken.len() - 4],
        &path,
        &layout,
        Expect::default(),
        &dev,
    )
    .err()
    .unwrap();
    assert!(matches!(err, ModelError::Format { .. }), "{err}");
    assert!(matches!(
        model.predict(&[0.0; 10]),
        Err(ModelError::FrameLen {
            expected: 880,
            got: 10
        })
    ));
}

fn quick(epochs: usize) -> TrainOptions {
    TrainOptions {
        max_epochs: epochs,
        patience: epochs,
        learning_rate: 1e-3,
        batch_size: 50,
        ..TrainOptions::default()
    }
}

#[test]
fn training_lowers_the_loss_and_transfer_keeps_the_conv_weights() {
    let layout = layout();
    let objects = synthetic(&layout, Task::Object, 400, 4, 11);
    let (tr, te) = TrainSpec::default_splits(&objects, false);
    let mut spec = TrainSpec::new(Arch::IV, &objects, tr, te.clone());
    spec.dataset_name = "objects".into();
    spec.net.standardize = true;
    spec.standardize_values = Standardize::All;
    let mut seen = Vec::new();
    let mut log = Vec::new();
    let trained = train(
        &layout,
        &spec,
        &quick(6),
        &mut |r| seen.push(r.clone()),
        Some(&mut log),
    )
    .unwrap();
    for r in &trained.history {
        println!(
            "epoch {} loss {:.4} acc {:.3} heldout {:.4}/{:.3} {:.0} samples/s",
            r.epoch,
            r.train_loss,
            r.train_accuracy,
            r.heldout_loss,
            r.heldout_accuracy,
            r.samples_per_s
        );
    }
    assert_eq!(seen.len(), 6);
    let lines: Vec<&str> = std::str::from_utf8(&log).unwrap().lines().collect();
    assert_eq!(lines.len(), 6);
    let first: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    assert_eq!(first["epoch"], 1);
    let h = &trained.history;
    assert!(
        h.last().unwrap().train_loss < h[0].train_loss * 0.8,
        "loss goes down"
    );
    assert!(h.last().unwrap().heldout_accuracy > 0.5);
    let source = trained.model;
    let eval = evaluate(&source, &objects, &te, 1).unwrap();
    println!(
        "object eval: {}",
        serde_json::to_string(&eval.to_json()).unwrap()
    );
    assert!(eval.accuracy_percent() > 50.0);
    println!("{eval}");
    let probs = source.predict(objects.frame(0)).unwrap();
    let ranked = source.ranked(&probs);
    assert_eq!(ranked.len(), 4);
    assert!(
        ranked.windows(2).all(|w| w[0].1 >= w[1].1),
        "sorted by score"
    );

    // Transfer: properties, conv layers copied and frozen.
    let props = synthetic(&layout, Task::Properties, 300, 27, 12);
    let (tr, te) = TrainSpec::default_splits(&props, true);
    let mut spec = TrainSpec::new(Arch::IV, &props, tr, te.clone());
    spec.transfer_from = Some(&source);
    spec.transfer_name = Some("iv-object.safetensors".into());
    let tuned = train(&layout, &spec, &quick(3), &mut |_| {}, None).unwrap();
    let fresh = Model::new_random(
        &layout,
        NetConfig::new(Arch::IV, 9),
        Task::Properties,
        props.label_names.clone(),
        1,
        &Device::Cpu,
    )
    .unwrap();
    let values = |m: &Model, k: &str| {
        m.tensors()[k]
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
    };
    for p in tuned.model.plan().params() {
        let now = values(&tuned.model, &p.name);
        if Plan::is_conv_param(&p.name) {
            let was = values(&source, &p.name);
            assert!(
                now.iter()
                    .zip(&was)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{} changed",
                p.name
            );
        } else {
            assert_ne!(now, values(&fresh, &p.name), "{} was not trained", p.name);
        }
    }
    assert!(tuned.model.tensors().contains_key("input.scale"));
    assert_ne!(
        values(&source, "input.scale"),
        vec![1.0; 880],
        "fitted to the data"
    );
    assert_eq!(
        tuned.model.info.transfer_from.as_deref(),
        Some("iv-object.safetensors")
    );
    let eval = evaluate(&tuned.model, &props, &te, 1).unwrap();
    println!("{eval}");

    // Transfer refuses another architecture.
    let mut spec = TrainSpec::new(Arch::III, &props, vec![0], vec![1]);
    spec.transfer_from = Some(&source);
    assert!(matches!(
        train(&layout, &spec, &quick(1), &mut |_| {}, None),
        Err(ModelError::Transfer { .. })
    ));
}

#[test]
fn joint_standardisation_leaves_the_taxels_alone() {
    let layout = layout();
    let data = synthetic(&layout, Task::Object, 60, 3, 5);
    let idx: Vec<usize> = (0..data.len()).collect();
    let map_len = layout.map_len();
    let (shift, scale) =
        tactile_model::train::standardisation(&data, &idx, map_len, &Device::Cpu).unwrap();
    let shift = shift.to_vec1::<f32>().unwrap();
    let scale = scale.to_vec1::<f32>().unwrap();
    assert!(shift[..map_len].iter().all(|&v| v == 0.0));
    assert!(scale[..map_len].iter().all(|&v| v == 1.0));
    // The joints: standardised to mean 0 and spread 1 over the samples.
    for j in map_len..data.frame_len {
        let z: Vec<f64> = idx
            .iter()
            .map(|&i| ((data.frame(i)[j] - shift[j]) * scale[j]) as f64)
            .collect();
        let mean = z.iter().sum::<f64>() / z.len() as f64;
        let var = z.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / z.len() as f64;
        assert!(mean.abs() < 1e-3, "joint {j} mean {mean}");
        assert!(
            (var - 1.0).abs() < 1e-2 || var == 0.0,
            "joint {j} variance {var}"
        );
    }
}

/// The default (fast) training step against candle's autograd over whole runs: the same
/// initial values, batches and order, so the per-epoch losses and the final weights agree up
/// to rounding (which compounds over the steps), from scratch and by transfer.
#[test]
fn fast_and_candle_training_agree_over_whole_runs() {
    let layout = layout();
    let objects = synthetic(&layout, Task::Object, 300, 4, 21);
    let (tr, te) = TrainSpec::default_splits(&objects, false);
    let mut spec = TrainSpec::new(Arch::IV, &objects, tr, te);
    spec.net.standardize = true;
    let run = |spec: &TrainSpec, backend, epochs| {
        let opts = TrainOptions {
            backend,
            ..quick(epochs)
        };
        train(&layout, spec, &opts, &mut |_| {}, None).unwrap()
    };
    let close = |what: &str, a: f64, b: f64, tol: f64| {
        assert!(
            (a - b).abs() <= tol * b.abs().max(1e-3),
            "{what}: fast {a}, candle {b}"
        );
    };
    let compare = |fast: &tactile_model::Trained, candle: &tactile_model::Trained| {
        assert_eq!(fast.history.len(), candle.history.len());
        assert_eq!(fast.best_epoch, candle.best_epoch);
        for (f, c) in fast.history.iter().zip(&candle.history) {
            close("train loss", f.train_loss, c.train_loss, 1e-3);
            close("held-out loss", f.heldout_loss, c.heldout_loss, 1e-3);
            close("train accuracy", f.train_accuracy, c.train_accuracy, 0.02);
        }
        for p in fast.model.plan().params() {
            let v = |m: &Model| {
                m.tensors()[&p.name]
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
            };
            let (a, b) = (v(&fast.model), v(&candle.model));
            let worst = a
                .iter()
                .zip(&b)
                .map(|(x, y)| (x - y).abs())
                .fold(0f32, f32::max);
            assert!(worst < 1e-3, "{}: weights differ by {worst}", p.name);
        }
    };
    let fast = run(&spec, TrainBackend::Fast, 4);
    let candle = run(&spec, TrainBackend::Candle, 4);
    compare(&fast, &candle);

    let props = synthetic(&layout, Task::Properties, 240, 27, 22);
    let (tr, te) = TrainSpec::default_splits(&props, true);
    let mut spec = TrainSpec::new(Arch::IV, &props, tr, te);
    spec.transfer_from = Some(&fast.model);
    compare(
        &run(&spec, TrainBackend::Fast, 3),
        &run(&spec, TrainBackend::Candle, 3),
    );

    // The softmax-per-property head: both backends train the same network, the file keeps
    // the head, and both forwards give three scores per property that sum to 1.
    let (tr, te) = TrainSpec::default_splits(&props, false);
    let mut spec = TrainSpec::new(Arch::IV, &props, tr, te);
    spec.net.property_head = PropertyHead::Softmax;
    let fast = run(&spec, TrainBackend::Fast, 3);
    compare(&fast, &run(&spec, TrainBackend::Candle, 3));
    let reloaded = Model::from_bytes(
        &fast.model.to_bytes().unwrap(),
        std::path::Path::new("softmax-head.safetensors"),
        &layout,
        Expect::default(),
        &Device::Cpu,
    )
    .unwrap();
    assert_eq!(reloaded.info.config.property_head, PropertyHead::Softmax);
    let batch = reloaded
        .predict_batch_candle(&props.frames[..4 * 880])
        .unwrap();
    for (i, p) in batch.iter().enumerate() {
        let one = reloaded.predict(props.frame(i)).unwrap();
        for g in 0..3 {
            let sum: f32 = p[g * 3..g * 3 + 3].iter().sum();
            assert!((sum - 1.0).abs() < 1e-4, "property {g}: {sum}");
        }
        for (a, b) in one.iter().zip(p) {
            assert!((a - b).abs() < 1e-4, "packed {a} against candle {b}");
        }
    }
}

/// Virtual hands ([`Augment`]): the training samples are seen through drawn sensitivities and
/// crosstalks, the same ones for both backends (their runs agree), so the run differs from one
/// on frames as recorded; the held-out loss that selects the epoch is of frames as recorded, so
/// the kept model scores on them what its epoch reported.
#[test]
fn virtual_hands_change_the_training_samples_and_not_the_heldout_ones() {
    let layout = layout();
    let objects = synthetic(&layout, Task::Object, 300, 4, 31);
    let (tr, te) = TrainSpec::default_splits(&objects, false);
    let mut spec = TrainSpec::new(Arch::IV, &objects, tr, te.clone());
    spec.net.standardize = true;
    let augment = Augment {
        gain_sigma: 0.3,
        crosstalk_sigma: 0.06,
    };
    let run = |backend, augment| {
        let opts = TrainOptions {
            backend,
            augment,
            ..quick(3)
        };
        train(&layout, &spec, &opts, &mut |_| {}, None).unwrap()
    };
    let plain = run(TrainBackend::Fast, Augment::default());
    let fast = run(TrainBackend::Fast, augment);
    let candle = run(TrainBackend::Candle, augment);
    for (f, c) in fast.history.iter().zip(&candle.history) {
        let rel = (f.train_loss - c.train_loss).abs() / c.train_loss.max(1e-3);
        assert!(
            rel < 1e-3,
            "train loss: fast {}, candle {}",
            f.train_loss,
            c.train_loss
        );
    }
    let differs = plain
        .history
        .iter()
        .zip(&fast.history)
        .any(|(p, a)| (p.train_loss - a.train_loss).abs() > 1e-4 * p.train_loss);
    assert!(differs, "augmented training saw the frames as recorded");

    let reported = fast.history[fast.best_epoch - 1].heldout_accuracy * 100.0;
    let measured = evaluate(&fast.model, &objects, &te, 1)
        .unwrap()
        .accuracy_percent();
    let one_sample = 100.0 / te.len() as f64;
    assert!(
        (reported - measured).abs() <= one_sample,
        "held-out accuracy {reported} % at its epoch, {measured} % on the frames as recorded"
    );

    let bad = TrainOptions {
        augment: Augment {
            gain_sigma: f32::NAN,
            crosstalk_sigma: 0.0,
        },
        ..quick(1)
    };
    let Err(err) = train(&layout, &spec, &bad, &mut |_| {}, None) else {
        panic!("a NaN gain sigma was accepted");
    };
    assert!(err.to_string().contains("gain sigma"), "{err}");
}

/// Temperatures folded into the output layer ([`confidence::with_temperatures`]): every
/// decision stays (each output's side of 0.5, each property's level), the confidences move
/// the way the temperature says, the file records the product of successive calibrations,
/// and an object model or a temperature of 0 is refused.
#[test]
fn confidence_temperatures_keep_every_decision() {
    let layout = layout();
    let dev = Device::Cpu;
    let model = Model::new_random(
        &layout,
        NetConfig::new(Arch::IV, 9),
        Task::Properties,
        PROPERTY_LABELS.iter().map(|s| s.to_string()).collect(),
        5,
        &dev,
    )
    .unwrap();
    let data = synthetic(&layout, Task::Properties, 40, 27, 3);
    let idx: Vec<usize> = (0..data.len()).collect();
    let t = [2.0f32, 1.0, 0.5];
    let warm = confidence::with_temperatures(&model, t).unwrap();
    let (a, b) = (
        model.predict_batch(&data.frames).unwrap(),
        warm.predict_batch(&data.frames).unwrap(),
    );
    let mut moved = [0usize; 3];
    for (p, q) in a.iter().zip(&b) {
        let (pa, qa) = (property_answer(p).unwrap(), property_answer(q).unwrap());
        for g in 0..3 {
            // Unless two outputs are equal to rounding, the level stays.
            let mut three = [p[g * 3], p[g * 3 + 1], p[g * 3 + 2]];
            three.sort_by(f32::total_cmp);
            if three[2] - three[1] > 1e-5 {
                assert_eq!(pa.levels[g], qa.levels[g], "property {g}");
            }
        }
        for (k, (x, y)) in p.iter().zip(q).enumerate() {
            if (x - 0.5).abs() > 1e-5 {
                assert_eq!(*x > 0.5, *y > 0.5, "output {k}: {x} -> {y}");
            }
            let g = k / 3;
            // Logits divided by T: closer to 0.5 for T > 1, farther for T < 1, equal at 1.
            let (dx, dy) = ((x - 0.5).abs(), (y - 0.5).abs());
            match g {
                0 => assert!(dy <= dx + 1e-6, "{x} -> {y}"),
                1 => assert!((x - y).abs() < 1e-5, "{x} -> {y}"),
                _ => assert!(dy + 1e-6 >= dx, "{x} -> {y}"),
            }
            moved[g] += usize::from((x - y).abs() > 1e-4);
        }
    }
    assert!(moved[0] > 0 && moved[2] > 0 && moved[1] == 0, "{moved:?}");
    // The held-out figures of the paper's measure do not move.
    let (ea, eb) = (
        evaluate(&model, &data, &idx, 1).unwrap(),
        evaluate(&warm, &data, &idx, 1).unwrap(),
    );
    // At most an output at 0.5 to rounding could change sides.
    let one_output = 100.0 / (9.0 * data.len() as f64);
    assert!((ea.accuracy_percent() - eb.accuracy_percent()).abs() <= one_output);

    let twice = confidence::with_temperatures(&warm, [0.5, 3.0, 2.0]).unwrap();
    assert_eq!(twice.info.confidence_temperature, Some([1.0, 3.0, 1.0]));
    let back = Model::from_bytes(
        &twice.to_bytes().unwrap(),
        std::path::Path::new("twice.safetensors"),
        &layout,
        Expect::default(),
        &dev,
    )
    .unwrap();
    assert_eq!(back.info.confidence_temperature, Some([1.0, 3.0, 1.0]));
    assert_eq!(
        back.predict_batch(&data.frames).unwrap(),
        twice.predict_batch(&data.frames).unwrap()
    );

    let Err(zero) = confidence::with_temperatures(&model, [1.0, 0.0, 1.0]) else {
        panic!("a temperature of 0 was accepted");
    };
    assert!(zero.to_string().contains("temperature of 0"), "{zero}");
    let object = Model::new_random(
        &layout,
        NetConfig::new(Arch::IV, 5),
        Task::Object,
        labels(5),
        3,
        &dev,
    )
    .unwrap();
    let Err(err) = confidence::with_temperatures(&object, [1.0; 3]) else {
        panic!("an object model was given temperatures");
    };
    assert!(err.to_string().contains("per property"), "{err}");
}

/// A model trained on frames corrected by a taxel response records their hands, and is
/// refused uncorrected frames; a model trained on uncorrected hands takes either.
#[test]
fn a_taxel_response_is_recorded_and_required_where_trained_with() {
    let layout = layout();
    let mut model = Model::new_random(
        &layout,
        NetConfig::new(Arch::IV, 5),
        Task::Object,
        labels(5),
        3,
        &Device::Cpu,
    )
    .unwrap();
    assert!(model.info.check_taxel_response(None, "the driver").is_ok());
    assert!(model
        .info
        .check_taxel_response(Some("seed-4"), "the driver")
        .is_ok());
    model.info.taxel_response = Some("seed-1, seed-7".into());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corrected.safetensors");
    model.save(&path).unwrap();
    let back = Model::load(&path, &layout).unwrap();
    assert_eq!(back.info.taxel_response.as_deref(), Some("seed-1, seed-7"));
    let bytes = std::fs::read(&path).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    assert_eq!(
        header.metadata().as_ref().unwrap()["taxel_response"],
        "seed-1, seed-7"
    );
    let e = back
        .info
        .check_taxel_response(None, "the dataset")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("seed-1, seed-7") && e.contains("the dataset") && !e.contains('\n'),
        "{e}"
    );
    assert!(back
        .info
        .check_taxel_response(Some("seed-4"), "the driver")
        .is_ok());
    // Evaluation on a dataset built without one is refused.
    let data = synthetic(&layout, Task::Object, 3, 5, 1);
    let idx: Vec<usize> = (0..data.len()).collect();
    let e = tactile_model::evaluate(&back, &data, &idx, 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("taxel response missing"), "{e}");
}
