use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use tactile_dataset::{build, BuildOptions, Dataset};

use super::progress::Progress;
use super::LayoutArgs;

/// Builds a dataset file from a folder of trial bags and its trials.csv.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The corpus folder: bags and trials.csv.
    dir: PathBuf,
    /// The dataset file to write (safetensors).
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Tactile and joint topics (default: the preset's).
    #[arg(long)]
    tactile_topic: Option<String>,
    #[arg(long)]
    joint_topic: Option<String>,
    #[arg(long)]
    threads: Option<usize>,
    #[command(flatten)]
    layout: LayoutArgs,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let (layout, preset) = args.layout.load()?;
    let mut opts = BuildOptions::new(layout, preset);
    opts.seed = args.seed;
    opts.tactile_topic = args.tactile_topic;
    opts.joint_topic = args.joint_topic;
    if let Some(t) = args.threads {
        opts.threads = t.max(1);
    }
    let progress = Progress::new("dataset", "trials");
    let (ds, report) = build(&args.dir, &opts, &|d, t| progress.update(d, t))?;
    ds.save(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let splits: Vec<String> = report
        .split_sizes
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    eprintln!(
        "dataset: {} {} samples from {} trials ({} frames decoded) -> {}; splits: {}; synthetic: {}",
        report.samples,
        ds.task,
        report.trials,
        report.frames_decoded,
        args.out.display(),
        splits.join(", "),
        ds.provenance.synthetic
    );
    if !report.rejected.is_empty() || !report.dropped.is_empty() {
        eprintln!(
            "dataset: rejected {:?}, dropped {:?}",
            report.rejected, report.dropped
        );
    }
    if !report.short_trials.is_empty() {
        eprintln!(
            "dataset: {} trial(s) had fewer samples than wanted, e.g. {} ({} samples)",
            report.short_trials.len(),
            report.short_trials[0].0,
            report.short_trials[0].1
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Scores simple baselines (nearest centroid, linear) on a dataset's train/test split.
#[derive(Debug, clap::Args)]
pub struct BaselineArgs {
    /// A dataset file.
    data: PathBuf,
    #[arg(long, default_value_t = 30)]
    epochs: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long)]
    json: bool,
    /// Train and test splits (e.g. trial_train / trial_test).
    #[arg(long, default_value = "train")]
    train: String,
    #[arg(long, default_value = "test")]
    test: String,
}

pub fn baselines(args: BaselineArgs) -> Result<ExitCode> {
    let ds = Dataset::load(&args.data)?;
    let s = tactile_dataset::baseline::baselines_on(
        &ds,
        &args.train,
        &args.test,
        args.epochs,
        args.seed,
    );
    if s.train_samples == 0 || s.test_samples == 0 {
        anyhow::bail!(
            "dataset {} has no samples in split {:?} or {:?}",
            args.data.display(),
            args.train,
            args.test
        );
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!(
            "dataset {} ({} task, {} train / {} test)",
            args.data.display(),
            s.task,
            s.train_samples,
            s.test_samples
        );
        if let Some(nc) = s.nearest_centroid {
            println!("nearest class centroid, raw values: {:.1} %", nc * 100.0);
        }
        if let Some(neg) = s.all_negative {
            println!("all labels negative (floor):        {:.1} %", neg * 100.0);
        }
        println!(
            "linear classifier, standardised:    {:.1} % test ({:.1} % train)",
            s.linear * 100.0,
            s.linear_train * 100.0
        );
    }
    Ok(ExitCode::SUCCESS)
}
