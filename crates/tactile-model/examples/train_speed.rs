//! Training and inference speed on this machine, on random frames (the speed does not
//! depend on the values).
//!
//! ```text
//! cargo run --release -p tactile-model --example train_speed [--features mimalloc] [-- ARCH..]
//! ```

#[cfg(feature = "mimalloc")]
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::collections::BTreeMap;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use tactile_core::{Dataset, Provenance, Task};
use tactile_layout::Layout;
use tactile_model::{train, Arch, Model, NetConfig, TrainOptions, TrainSpec};

fn main() -> anyhow::Result<()> {
    let layout = Layout::default_layout()?;
    let archs: Vec<Arch> = std::env::args()
        .skip(1)
        .map(|a| Arch::parse(&a))
        .collect::<Result<_, _>>()?;
    let archs = if archs.is_empty() {
        vec![Arch::IV]
    } else {
        archs
    };
    let n = 3000;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let frames: Vec<f32> = (0..n * layout.len())
        .map(|_| rng.random::<f32>() * 0.3)
        .collect();
    let mut splits = BTreeMap::new();
    splits.insert("train".into(), (0..n).map(|i| i % 6 != 5).collect());
    splits.insert("test".into(), (0..n).map(|i| i % 6 == 5).collect());
    let data = Dataset {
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
    };
    let alloc = if cfg!(feature = "mimalloc") {
        "mimalloc"
    } else {
        "system"
    };
    println!(
        "allocator {alloc}, threads {}",
        candle_core::utils::get_num_threads()
    );
    for arch in archs {
        let (tr, te) = TrainSpec::default_splits(&data, false);
        let spec = TrainSpec::new(arch, &data, tr, te);
        let opts = TrainOptions {
            max_epochs: 3,
            patience: 10,
            ..TrainOptions::default()
        };
        let t = train(&layout, &spec, &opts, &mut |_| {}, None)?;
        let sps: Vec<String> = t
            .history
            .iter()
            .map(|r| format!("{:.0}", r.samples_per_s))
            .collect();
        // Batch-1 inference, the daemon's path.
        let m = Model::new_random(
            &layout,
            NetConfig::new(arch, 20),
            Task::Object,
            data.label_names.clone(),
            1,
            &candle_core::Device::Cpu,
        )?;
        for i in 0..20 {
            m.predict(data.frame(i))?;
        }
        let k = 500;
        let t0 = Instant::now();
        for i in 0..k {
            m.predict(data.frame(i))?;
        }
        let us = t0.elapsed().as_secs_f64() * 1e6 / k as f64;
        println!(
            "arch {:<4} params {:>7}  train samples/s per epoch (batch 100): {}  batch-1 predict {:.0} us",
            arch.name(),
            m.plan().param_count(),
            sps.join(" "),
            us
        );
    }
    Ok(())
}
