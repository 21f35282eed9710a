//! `tactile compare`: the comparison classifiers (linear, SVM, ResNet-18) beside MS-CNN models
//! on one dataset, through the same evaluation, as a table and optionally a bar chart.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use tactile_baselines::{evaluate_baseline, Baseline, BaselineOptions, MapShape};
use tactile_dataset::{Dataset, Protocol, Split, SPLITS};
use tactile_model::{evaluate, Evaluation, Model};
use tactile_viz::plots::{arch_comparison, Bar};

use super::{parse_protocol, LayoutArgs};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dataset: baselines train on its training split and every row is scored on its
    /// held-out split.
    #[arg(long)]
    data: PathBuf,
    /// MS-CNN model files to score beside the baselines.
    #[arg(long = "model")]
    models: Vec<PathBuf>,
    /// Held-out split (the training split is its partner, e.g. trial_train for trial_test;
    /// default: the held-out split of --protocol).
    #[arg(long)]
    split: Option<String>,
    /// Allow --split to name a training split (the models were trained on it: their rows
    /// then measure memory, not recognition).
    #[arg(long)]
    allow_training_split: bool,
    /// Default split: `trial` (default), trial_test, whole trials held out; `paper`, test, or
    /// transfer_test when a model was trained by transfer.
    #[arg(long, value_parser = parse_protocol, default_value = "trial")]
    protocol: Protocol,
    /// Linear classifier epochs.
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = BaselineOptions::default().epochs)]
    epochs: usize,
    /// Most training samples the SVM uses (kernel SVM training grows with their square).
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = BaselineOptions::default().svm_max_train)]
    svm_max_train: usize,
    /// The baselines to train, comma-separated: linear, svm, resnet18.
    #[arg(long, value_delimiter = ',', default_value = "linear,svm,resnet18")]
    baselines: Vec<String>,
    /// ResNet-18 epochs.
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = BaselineOptions::default().resnet_epochs)]
    resnet_epochs: usize,
    /// Most training samples ResNet-18 uses (a 2-core CPU trains it at about 50 samples/s).
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = BaselineOptions::default().resnet_max_train)]
    resnet_max_train: usize,
    /// Seeds the baselines' training and the evaluation draws.
    #[arg(long, default_value_t = BaselineOptions::default().seed)]
    seed: u64,
    /// Also draw the comparison as a bar chart (PNG).
    #[arg(long)]
    out: Option<PathBuf>,
    /// One JSON object per row instead of the table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    layout: LayoutArgs,
}

struct Row {
    name: String,
    kind: &'static str,
    eval: Evaluation,
    seconds: f64,
}

fn draws(e: &Evaluation) -> (f64, f64) {
    match e {
        Evaluation::Object(o) => (o.draws.mean_percent, o.draws.variance_percent2),
        Evaluation::Properties(p) => (p.draws.mean_percent, p.draws.variance_percent2),
    }
}

pub fn run(args: Args) -> Result<ExitCode> {
    let (layout, _) = args.layout.load()?;
    if let Some(out) = &args.out {
        let inputs: Vec<&std::path::Path> = std::iter::once(args.data.as_path())
            .chain(args.models.iter().map(PathBuf::as_path))
            .collect();
        tactile_core::output::Output::check(out, &inputs)?;
        if out.extension().is_none_or(|e| e != "png") {
            bail!(
                "--out {}: the chart is a PNG file (name it .png)",
                out.display()
            );
        }
    }
    let baselines = parse_baselines(&args.baselines)?;
    let data = Dataset::load(&args.data)?;
    if data.frame_len != layout.len() {
        bail!(
            "{}: {}-value frames, but layout {} makes {}-value frames",
            args.data.display(),
            data.frame_len,
            layout.name(),
            layout.len()
        );
    }
    let map = MapShape {
        channels: layout.channels().len(),
        rows: layout.rows(),
        cols: layout.cols(),
    };
    let models = args
        .models
        .iter()
        .map(|p| Model::load(p, &layout).map(|m| (p, m)))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    for (path, model) in &models {
        super::check_task(path, model, &args.data, &data)?;
    }
    let transfer = models.iter().any(|(_, m)| m.info.transfer_from.is_some());
    let splits = Splits::choose(&args, &data, transfer)?;
    let mut rows = score_models(&models, &data, &splits.test, args.seed)?;
    let opts = BaselineOptions {
        epochs: args.epochs,
        svm_max_train: args.svm_max_train,
        resnet_epochs: args.resnet_epochs,
        resnet_max_train: args.resnet_max_train,
        seed: args.seed,
        ..BaselineOptions::default()
    };
    for b in baselines {
        rows.push(score_baseline(b, &data, map, &splits, &opts)?);
    }
    write_rows(&args, &data, &splits, &rows)?;
    if let Some(path) = &args.out {
        draw_chart(path, &args.data, &rows)?;
        eprintln!("compare: wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// `--baselines`: the names, empty ones skipped.
fn parse_baselines(names: &[String]) -> Result<Vec<Baseline>> {
    names
        .iter()
        .filter(|n| !n.is_empty())
        .map(|n| {
            Baseline::from_name(n).ok_or_else(|| {
                anyhow::anyhow!(
                    "--baselines: unknown baseline {n:?} (known: linear, svm, resnet18)"
                )
            })
        })
        .collect()
}

/// The held-out split every row is scored on and its partner, the baselines' training split.
struct Splits {
    /// The held-out split's name.
    heldout: String,
    train_split: Split,
    train: Vec<usize>,
    test: Vec<usize>,
}

impl Splits {
    /// `--split` (one of the builder's splits, which has a partner) or `--protocol`'s.
    fn choose(args: &Args, data: &Dataset, transfer: bool) -> Result<Splits> {
        let path = args.data.display();
        let (heldout, test) = super::heldout_split(
            data,
            &args.data,
            args.split.as_deref(),
            args.protocol,
            transfer,
        )?;
        let training = matches!(
            Split::parse(&heldout),
            Some(
                Split::Train
                    | Split::TransferTrain
                    | Split::TrialTrain
                    | Split::ObjectTrain
                    | Split::HandTrain
            )
        );
        if training && !args.allow_training_split {
            bail!(
                "--split {heldout} is a training split: the models learnt from it, so they would \
                 be scored on what they saw; give its held-out partner, or --allow-training-split"
            );
        }
        let Some(train_split) = Split::parse(&heldout).map(Split::partner) else {
            bail!(
                "{path}: split {heldout:?} has no training partner: --split takes one of the builder's splits ({})",
                SPLITS.join(", ")
            );
        };
        let train = data
            .split(train_split.name())
            .with_context(|| path.to_string())?;
        if test.is_empty() || train.is_empty() {
            bail!(
                "{path}: split {heldout:?} or {:?} is empty",
                train_split.name()
            );
        }
        Ok(Splits {
            heldout,
            train_split,
            train,
            test,
        })
    }
}

/// The MS-CNN models' rows.
fn score_models(
    models: &[(&PathBuf, Model)],
    data: &Dataset,
    test: &[usize],
    seed: u64,
) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for (path, m) in models {
        let t = Instant::now();
        let eval = evaluate(m, data, test, seed)?;
        rows.push(Row {
            name: format!(
                "MS-CNN {} ({})",
                m.info.arch,
                path.file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
            ),
            kind: "ms-cnn",
            eval,
            seconds: t.elapsed().as_secs_f64(),
        });
    }
    Ok(rows)
}

/// Trains baseline `b` on the training split and scores it on the held-out split.
fn score_baseline(
    b: Baseline,
    data: &Dataset,
    map: MapShape,
    splits: &Splits,
    opts: &BaselineOptions,
) -> Result<Row> {
    let t = Instant::now();
    let train = &splits.train;
    let used = match b {
        Baseline::Linear => train.len(),
        Baseline::Svm => train.len().min(opts.svm_max_train),
        Baseline::ResNet18 => train.len().min(opts.resnet_max_train),
    };
    eprintln!(
        "compare: training the {} baseline on {used} of {} training samples",
        b.name(),
        train.len()
    );
    let eval = evaluate_baseline(b, data, map, train, &splits.test, opts, &mut |line| {
        eprintln!("compare: {line}")
    })?;
    Ok(Row {
        name: b.name().to_string(),
        kind: "baseline",
        eval,
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// The rows on stdout: JSON lines (`--json`) or the table.
fn write_rows(args: &Args, data: &Dataset, splits: &Splits, rows: &[Row]) -> Result<()> {
    let split = &splits.heldout;
    let mut out = std::io::stdout().lock();
    if args.json {
        for r in rows {
            let (mean, var) = draws(&r.eval);
            writeln!(
                out,
                "{}",
                serde_json::json!({
                    "name": r.name, "kind": r.kind, "mean_percent": mean,
                    "variance_percent2": var, "accuracy_percent": r.eval.accuracy_percent(),
                    "seconds": r.seconds, "split": split,
                })
            )?;
        }
        return Ok(());
    }
    writeln!(
        out,
        "{} ({}: {} {} / {} {split} samples, {}; {} draws)",
        args.data.display(),
        data.task,
        splits.train.len(),
        splits.train_split,
        splits.test.len(),
        data.describe_split(split),
        tactile_model::eval::DRAWS
    )?;
    writeln!(
        out,
        "  {:<40} {:>11} {:>9} {:>9}",
        "model", "accuracy %", "variance", "seconds"
    )?;
    for r in rows {
        let (mean, var) = draws(&r.eval);
        writeln!(
            out,
            "  {:<40} {:>11.2} {:>9.2} {:>9.1}",
            r.name, mean, var, r.seconds
        )?;
    }
    Ok(())
}

/// The rows as a bar chart, a PNG file at `path`.
fn draw_chart(path: &Path, data_path: &Path, rows: &[Row]) -> Result<()> {
    let bars: Vec<Bar> = rows
        .iter()
        .map(|r| {
            let (mean, var) = draws(&r.eval);
            Bar {
                name: r.name.split(" (").next().unwrap_or(&r.name).to_string(),
                mean_percent: mean,
                variance_percent2: var,
            }
        })
        .collect();
    arch_comparison(
        &format!(
            "MS-CNN and baselines on {}",
            data_path.file_name().map_or_else(
                || data_path.display().to_string(),
                |n| n.to_string_lossy().into_owned()
            )
        ),
        "accuracy (%)",
        &bars,
    )?
    .save_png(path)?;
    Ok(())
}
