//! Training speed: samples/s per epoch on random frames.

use serde_json::{json, Value};
use tactile_dataset::{Dataset, Provenance, Task};
use tactile_layout::Layout;
use tactile_model::{train, Arch, TrainBackend, TrainOptions, TrainSpec};

use crate::stats::{median, random_frames};
use crate::Result;

/// `n` random frames of `layout` as an object dataset of 20 classes, five sixths of them
/// in the `train` split, the rest in `test`.
fn random_dataset(layout: &Layout, n: usize) -> Dataset {
    let frames = random_frames(layout, n, 1);
    let mut splits = std::collections::BTreeMap::new();
    splits.insert("train".into(), (0..n).map(|i| i % 6 != 5).collect());
    splits.insert("test".into(), (0..n).map(|i| i % 6 == 5).collect());
    Dataset {
        task: Task::Object,
        layout_name: layout.name().into(),
        layout_hash: layout.hash().into(),
        frame_len: layout.len(),
        frames,
        classes: (0..n as u32).map(|i| i % 20).collect(),
        property_levels: vec![],
        label_names: (0..20).map(|i| format!("o{i}")).collect(),
        trial: (0..n as u32).collect(),
        step: vec![0; n],
        trials: vec![],
        trial_objects: Vec::new(),
        trial_hands: Vec::new(),
        splits,
        provenance: Provenance::default(),
    }
}

/// Samples/s of each epoch of training `arch` (object task, 20 classes) on random frames.
pub fn train_samples_per_s(
    layout: &Layout,
    arch: Arch,
    n: usize,
    epochs: usize,
    backend: TrainBackend,
) -> Result<Vec<f64>> {
    let data = random_dataset(layout, n);
    let (tr, te) = TrainSpec::default_splits(&data, false);
    let spec = TrainSpec::new(arch, &data, tr, te);
    let opts = TrainOptions {
        max_epochs: epochs,
        patience: epochs + 1,
        backend,
        ..TrainOptions::default()
    };
    let t = train(layout, &spec, &opts, &mut |_| {}, None)?;
    Ok(t.history.iter().map(|r| r.samples_per_s).collect())
}

/// Training samples/s (Adam, batch 100) of `tactile bench train`.
#[derive(Debug, Clone)]
pub struct TrainFigures {
    pub arch: Arch,
    pub samples: usize,
    pub backend: TrainBackend,
    /// Per epoch.
    pub samples_per_s: Vec<f64>,
    pub samples_per_s_median: f64,
}

/// Samples/s of training `arch` on `samples` random frames for `epochs` epochs.
pub fn train_figures(
    layout: &Layout,
    arch: Arch,
    samples: usize,
    epochs: usize,
    backend: TrainBackend,
) -> Result<TrainFigures> {
    let sps = train_samples_per_s(layout, arch, samples, epochs, backend)?;
    let med = median(&mut sps.clone());
    Ok(TrainFigures {
        arch,
        samples,
        backend,
        samples_per_s: sps,
        samples_per_s_median: med,
    })
}

impl TrainFigures {
    /// What `tactile bench train --json` prints.
    pub fn json(&self) -> Value {
        json!({"arch": self.arch.name(), "samples": self.samples, "batch": 100,
               "backend": self.backend.as_str(),
               "threads": candle_core::utils::get_num_threads(),
               "samples_per_s": self.samples_per_s, "samples_per_s_median": self.samples_per_s_median})
    }

    /// What `tactile bench train` prints.
    pub fn text(&self) -> String {
        format!(
            "train {} ({}): {:.0} samples/s (median over {} epochs)",
            self.arch,
            self.backend,
            self.samples_per_s_median,
            self.samples_per_s.len()
        )
    }
}
