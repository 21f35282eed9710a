use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use tactile_dataset::{build_many, merge, BuildOptions, Dataset, Protocol};

use super::progress::Progress;
use super::LayoutArgs;

/// Builds a dataset file from one or more folders of trial bags with their trials.csv.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The corpus folders: bags and trials.csv, all of one task; their trials go into one
    /// dataset in this order (named `<folder name>/<bag>` when there are several). With
    /// --merge, dataset files instead.
    #[arg(required = true, num_args = 1..)]
    dirs: Vec<PathBuf>,
    /// Merge dataset files (of one task, layout, calibration and sampling) into one: their
    /// samples in order, each trial named `<file stem>/<trial>`, every split drawn anew over
    /// the whole with --seed. Builds a corpus a folder at a time, its bags deleted as it goes.
    #[arg(long, conflicts_with_all = ["samples_per_trial", "tactile_topic", "joint_topic", "calibration", "input", "answer_after", "taxel_response"])]
    merge: bool,
    /// The dataset file to write (safetensors).
    #[arg(long)]
    out: PathBuf,
    /// Seeds the sampling of frames from each trial.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Tactile and joint topics (default: the preset's).
    #[arg(long)]
    tactile_topic: Option<String>,
    /// The joint-state topic in the bags (default: the preset's).
    #[arg(long)]
    joint_topic: Option<String>,
    /// Worker threads (the output does not depend on it).
    #[arg(long, value_parser = super::count, allow_negative_numbers = true)]
    threads: Option<usize>,
    /// Taxel calibration: `tare` subtracts each taxel axis's offset, taken from the trial's
    /// first quiet window with no contact (docs/layout.md); `raw` is the paper's raw / 65535.
    /// Recorded in the dataset and in the models trained on it.
    #[arg(long, default_value = "tare", value_parser = super::parse_calibration)]
    calibration: tactile_driver::CalibrationMode,
    /// What the samples hold: `frame`, the calibrated frames; or, for a properties corpus,
    /// `grasp-relative`: each taxel's change since its grasp's reference frame, 0.3 s after
    /// first contact, sampled from --answer-after seconds after the reference (docs/layout.md).
    /// Recorded in the dataset and in the models trained on it; the daemon then feeds them
    /// the same, and answers from that time or its own answer time, whichever is later.
    #[arg(long, default_value = "frame", value_parser = super::parse_input)]
    input: tactile_core::InputMode,
    /// With `--input grasp-relative`: seconds from a grasp's reference to its first frame
    /// sampled (default 0.2), and so the earliest a model trained on it answers (the daemon
    /// answers from `properties_answer_after_s`, 1.5 s, when that is later).
    #[arg(long, value_parser = super::seconds)]
    answer_after: Option<f64>,
    /// Samples drawn from each trial: the object task's time steps (default 25, the paper's)
    /// or the properties task's touching frames (default 291, the paper's). A corpus of many
    /// short-sampled trials generalises better than one of few long-sampled ones.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    samples_per_trial: Option<u32>,
    /// The corpus hand's taxel response (`tactile fit-response`), applied after the tare
    /// (`--calibration tare`); recorded in the dataset. One hand per build: build each hand's
    /// corpus with its own, then --merge.
    #[arg(long, value_name = "FILE")]
    taxel_response: Option<PathBuf>,
    #[command(flatten)]
    layout: LayoutArgs,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let dirs: Vec<&std::path::Path> = args.dirs.iter().map(PathBuf::as_path).collect();
    let out = tactile_core::output::Output::check(&args.out, &dirs)?;
    let (layout, preset) = args.layout.load()?;
    let mut opts = BuildOptions::new(layout, preset);
    opts.seed = args.seed;
    opts.tactile_topic = args.tactile_topic;
    opts.joint_topic = args.joint_topic;
    opts.driver.calibration = tactile_driver::CalibrationConfig::new(args.calibration);
    if let (Some(r), tactile_driver::CalibrationMode::Raw) =
        (&args.taxel_response, args.calibration)
    {
        anyhow::bail!(
            "--taxel-response {}: a taxel response corrects tared counts; give --calibration tare",
            r.display()
        );
    }
    opts.driver.response = super::rig::load_taxel_response(args.taxel_response.as_deref())?;
    opts.input = tactile_core::InputConfig::new(args.input);
    if let Some(s) = args.answer_after {
        if args.input != tactile_core::InputMode::GraspRelative {
            anyhow::bail!("--answer-after {s}: only a grasp-relative input (--input grasp-relative) has an answer time");
        }
        opts.input.answer_after_s = s;
    }
    if let Some(n) = args.samples_per_trial {
        opts.object_steps = n as usize;
        opts.property_samples = n as usize;
        opts.property_static = opts.property_static.min(n as usize / 4);
    }
    if let Some(t) = args.threads {
        opts.threads = t.max(1);
    }
    let (ds, report) = if args.merge {
        let mut parts = Vec::with_capacity(dirs.len());
        for path in &dirs {
            let name = path.file_stem().map_or_else(
                || path.display().to_string(),
                |s| s.to_string_lossy().into_owned(),
            );
            parts.push((name, Dataset::load(path)?));
        }
        merge(&parts, &opts)?
    } else {
        let progress = Progress::new("dataset", "trials");
        build_many(&dirs, &opts, &|d, t| progress.update(d, t))?
    };
    out.write(&ds.to_bytes())?;
    let splits: Vec<String> = report
        .split_sizes
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    let decoded = if args.merge {
        format!("merged from {} files", dirs.len())
    } else {
        format!("{} frames decoded", report.frames_decoded)
    };
    eprintln!(
        "dataset: {} {} samples from {} trials ({decoded}) -> {}; splits: {}; synthetic: {}",
        report.samples,
        ds.task,
        report.trials,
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

/// Scores simple baselines (nearest centroid, linear) on a dataset's train / held-out split
/// (default: trial_train / trial_test, whole trials held out).
#[derive(Debug, clap::Args)]
pub struct BaselineArgs {
    /// A dataset file.
    data: PathBuf,
    /// Linear classifier epochs.
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 30)]
    epochs: usize,
    /// Seeds the linear classifier's training.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Train and test splits (default: trial_train / trial_test, falling back to the paper's
    /// train / test for a dataset without them; e.g. train / test for the paper's).
    #[arg(long)]
    train: Option<String>,
    /// The test split (with --train).
    #[arg(long)]
    test: Option<String>,
}

pub fn baselines(args: BaselineArgs) -> Result<ExitCode> {
    let ds = Dataset::load(&args.data)?;
    let choice = super::default_splits(&ds, Protocol::Trial, false);
    let train = args
        .train
        .unwrap_or_else(|| choice.train.name().to_string());
    let test = args
        .test
        .unwrap_or_else(|| choice.heldout.name().to_string());
    if train == test {
        anyhow::bail!(
            "--train and --test are both {train}: the baselines would be scored on the samples \
             they learnt from; give two different splits"
        );
    }
    let progress = super::progress::Progress::new("baselines: linear classifier", "epochs");
    let s = tactile_dataset::baseline::baselines_on(
        &ds,
        &train,
        &test,
        args.epochs,
        args.seed,
        &|done, total| progress.update(done, total),
    )
    .with_context(|| args.data.display().to_string())?;
    progress.update(args.epochs, args.epochs);
    if s.train_samples == 0 || s.test_samples == 0 {
        anyhow::bail!(
            "dataset {} has no samples in split {train:?} or {test:?}",
            args.data.display(),
        );
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        outln!(
            "dataset {} ({} task, {} {train} / {} {test}: {})",
            args.data.display(),
            s.task,
            s.train_samples,
            s.test_samples,
            ds.describe_split(&test)
        );
        if let Some(nc) = s.nearest_centroid {
            outln!("nearest class centroid, raw values: {:.1} %", nc * 100.0);
        }
        if let Some(neg) = s.all_negative {
            outln!("all labels negative (floor):        {:.1} %", neg * 100.0);
        }
        outln!(
            "linear classifier, standardised:    {:.1} % test ({:.1} % train)",
            s.linear * 100.0,
            s.linear_train * 100.0
        );
    }
    Ok(ExitCode::SUCCESS)
}
