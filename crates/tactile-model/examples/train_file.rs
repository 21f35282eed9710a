//! Trains one architecture on a dataset file and evaluates it: a stand-in for
//! `tactile train` / `tactile eval` while the CLI is being wired.
//!
//! ```text
//! cargo run --release -p tactile-model --features mimalloc --example train_file -- \
//!     DATA.safetensors ARCH OUT.safetensors [--epochs N] [--lr X] [--standardize] \
//!     [--transfer-from OBJECT_MODEL.safetensors]
//! ```

#[cfg(feature = "mimalloc")]
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::path::Path;

use anyhow::Context;
use tactile_dataset::Dataset;
use tactile_layout::Layout;
use tactile_model::model::log_path_for;
use tactile_model::{evaluate, train, Arch, Expect, Model, Task, TrainOptions, TrainSpec};

fn main() -> anyhow::Result<()> {
    let mut args: Vec<String> = Vec::new();
    let mut opts = TrainOptions::default();
    let mut standardize = false;
    let mut transfer: Option<String> = None;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--epochs" => opts.max_epochs = it.next().context("--epochs N")?.parse()?,
            "--lr" => opts.learning_rate = it.next().context("--lr X")?.parse()?,
            "--patience" => opts.patience = it.next().context("--patience N")?.parse()?,
            "--standardize" => standardize = true,
            "--transfer-from" => transfer = Some(it.next().context("--transfer-from MODEL")?),
            _ => args.push(a),
        }
    }
    anyhow::ensure!(args.len() == 3, "usage: DATA ARCH OUT [options]");
    let layout = Layout::default_layout()?;
    let data = Dataset::load(Path::new(&args[0]))?;
    let arch = Arch::parse(&args[1])?;
    let out = Path::new(&args[2]);
    let source = match &transfer {
        Some(p) => Some(Model::load_expecting(
            Path::new(p),
            &layout,
            Expect {
                arch: Some(arch),
                task: Some(Task::Object),
            },
            &candle_core::Device::Cpu,
        )?),
        None => None,
    };
    let (tr, te) = TrainSpec::default_splits(&data, source.is_some());
    println!(
        "{} train / {} held-out samples, architecture {arch}",
        tr.len(),
        te.len()
    );
    let mut spec = TrainSpec::new(arch, &data, tr, te.clone());
    spec.dataset_name = args[0].clone();
    spec.transfer_from = source.as_ref();
    spec.transfer_name = transfer.clone();
    spec.net.standardize = standardize;
    let mut log = std::fs::File::create(log_path_for(out))?;
    let trained = train(
        &layout,
        &spec,
        &opts,
        &mut |r| {
            println!(
                "epoch {:>4} loss {:.4} acc {:.4} | held-out loss {:.4} acc {:.4} | {:.0} samples/s {:.0} s{}",
                r.epoch,
                r.train_loss,
                r.train_accuracy,
                r.heldout_loss,
                r.heldout_accuracy,
                r.samples_per_s,
                r.elapsed_s,
                if r.best { " *" } else { "" }
            )
        },
        Some(&mut log),
    )?;
    let mut model = trained.model;
    let eval = evaluate(&model, &data, &te, 1)?;
    println!(
        "best epoch {} of {} (early stop: {}); test accuracy {:.2} %",
        trained.best_epoch,
        trained.history.len(),
        trained.stopped_early,
        eval.accuracy_percent()
    );
    println!("{}", serde_json::to_string(&eval.to_json())?);
    model.info.metrics = eval.to_json();
    model.save(out)?;
    Ok(())
}
