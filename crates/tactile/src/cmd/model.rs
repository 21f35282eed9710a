//! `tactile arch`, `train`, `eval` and `infer`: the MS-CNN family of crates/tactile-model.

use std::io::Write;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use tactile_core::output::Output;
use tactile_dataset::frames::{Event, HandMessages};
use tactile_dataset::{Dataset, Protocol, Task, PROPERTY_LABELS};
use tactile_driver::{Driver, DriverConfig, HandFrame};
use tactile_model::confidence;
use tactile_model::eval::Evaluation;
use tactile_model::model::log_path_for;
use tactile_model::{
    arch_table, argmax, evaluate, train, Arch, Augment, EpochReport, Expect, Model, Models,
    Predictions, PropertyHead, Standardize, TrainBackend, TrainOptions, TrainSpec,
};

use super::sim::parse_task;
use super::{parse_protocol, LayoutArgs};

/// Prints each architecture's layers with shapes and parameter counts (the paper's Fig. 5(b)).
#[derive(Debug, clap::Args)]
pub struct ArchArgs {
    /// I..IX (or 1..9); all nine when left out.
    name: Option<String>,
    /// Outputs of the network: object (20 classes) or properties (9 labels).
    #[arg(long, value_parser = parse_task, default_value = "object")]
    task: Task,
    /// Number of object classes (object task).
    #[arg(long, default_value_t = 20)]
    classes: usize,
    #[command(flatten)]
    layout: LayoutArgs,
}

pub fn arch(args: ArchArgs) -> Result<ExitCode> {
    let (layout, _) = args.layout.load()?;
    let outputs = match args.task {
        Task::Object => args.classes,
        Task::Properties => PROPERTY_LABELS.len(),
    };
    let archs = match &args.name {
        Some(n) => vec![Arch::parse(n)?],
        None => Arch::ALL.to_vec(),
    };
    let mut out = std::io::stdout().lock();
    for (i, a) in archs.iter().enumerate() {
        if i > 0 {
            writeln!(out)?;
        }
        write!(out, "{}", arch_table(*a, &layout, outputs)?)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Trains an MS-CNN on a dataset file; writes the model and a per-epoch JSON-lines log
/// beside it (MODEL.log.jsonl).
/// Which frame values `tactile train` standardises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StandardizeArg {
    None,
    Joints,
    All,
    TaxelScale,
}

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// I..IX.
    #[arg(long, default_value = "IV")]
    arch: String,
    /// Must match the dataset's task.
    #[arg(long, value_parser = parse_task)]
    task: Task,
    /// The dataset file to train on (`tactile dataset`).
    #[arg(long)]
    data: PathBuf,
    /// The model file to write (MODEL.safetensors; its training log goes beside it as MODEL.train.jsonl).
    #[arg(long)]
    out: PathBuf,
    /// Upper bound on epochs (training stops early when the held-out loss stops improving).
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = TrainOptions::default().max_epochs)]
    epochs: usize,
    /// Epochs without a held-out improvement before stopping.
    #[arg(long, default_value_t = TrainOptions::default().patience)]
    patience: usize,
    /// Initialisation and shuffling seed.
    #[arg(long, default_value_t = TrainOptions::default().seed)]
    seed: u64,
    /// Adam step size (the paper's 1e-4 by default).
    #[arg(long, default_value_t = TrainOptions::default().learning_rate, value_parser = super::learning_rate, allow_negative_numbers = true)]
    lr: f64,
    /// Standardise inputs with the training split's per-value mean and spread (stored in the
    /// model, kept by transfer): the 16 joint values (default); `taxel-scale`, the joints and
    /// every taxel by one common scale (1 / the taxels' RMS, no shift: for tared frames, whose
    /// values are a few hundredths); every value; or none (the paper: only the layout's
    /// normalisation).
    #[arg(long, value_enum, default_value = "joints")]
    standardize: StandardizeArg,
    /// Copy and freeze the convolution layers of this trained recognition model; FC1 and the
    /// output start fresh (with `--protocol paper`, trains on the paper's transfer split).
    #[arg(long)]
    transfer_from: Option<PathBuf>,
    /// Which splits to train on and to stop on (select the best epoch, stop early): `trial`
    /// (default), trial_train / trial_test, whole trials held out; `paper`, the paper's
    /// per-sample train / test (transfer_train / transfer_test with --transfer-from), for
    /// reproducing its tables.
    #[arg(long, value_parser = parse_protocol, default_value = "trial")]
    protocol: Protocol,
    /// Train on this split instead (with --split-heldout), e.g. object_train.
    #[arg(long, requires = "split_heldout", conflicts_with = "protocol")]
    split_train: Option<String>,
    /// Stop on this split instead (with --split-train), e.g. object_test.
    #[arg(long, requires = "split_train", conflicts_with = "protocol")]
    split_heldout: Option<String>,
    /// Which implementation computes the training steps: `fast` (hand-written forward and
    /// backward) or `candle` (candle's autograd); they differ by rounding only.
    #[arg(long, default_value = "fast", value_parser = parse_train_backend)]
    backend: TrainBackend,
    /// Properties task: `sigmoid`, the paper's nine independent outputs with binary
    /// cross-entropy, or `softmax`, one softmax over the three levels of each property with a
    /// cross-entropy per property (recorded in the model file).
    #[arg(long, value_parser = parse_property_head, default_value = "sigmoid")]
    property_head: PropertyHead,
    /// See each training sample through a virtual hand, one of 256 drawn per run: every taxel
    /// axis's value times a log-normal factor of this log standard deviation (e.g. 0.3; 0, the
    /// default, is none). Held-out samples are left as recorded.
    #[arg(long, default_value_t = 0.0)]
    augment_gain: f32,
    /// With the virtual hands: add to each taxel's shear axes a share of its normal value,
    /// drawn with this standard deviation (e.g. 0.06; 0, the default, is none).
    #[arg(long, default_value_t = 0.0)]
    augment_crosstalk: f32,
    #[command(flatten)]
    layout: LayoutArgs,
}

pub fn parse_property_head(s: &str) -> std::result::Result<PropertyHead, String> {
    PropertyHead::parse(s).ok_or_else(|| format!("{s:?}: expected sigmoid or softmax"))
}

pub fn parse_train_backend(s: &str) -> std::result::Result<TrainBackend, String> {
    TrainBackend::parse(s).ok_or_else(|| format!("{s:?}: expected fast or candle"))
}

pub fn train_cmd(args: TrainArgs) -> Result<ExitCode> {
    // The model and its log are checked before any work, and written only once complete:
    // a failed run leaves the previous model and log as they were.
    let inputs: Vec<&Path> = std::iter::once(args.data.as_path())
        .chain(args.transfer_from.as_deref())
        .collect();
    let model_out = Output::check(&args.out, &inputs)?;
    let log_path = log_path_for(&args.out);
    let log_out = Output::check(&log_path, &inputs)?;
    if args.property_head != PropertyHead::Sigmoid && args.task != Task::Properties {
        bail!(
            "--property-head {} is how a properties model scores its nine outputs: it needs \
             --task properties, not --task {}",
            args.property_head.name(),
            args.task
        );
    }
    if args.transfer_from.is_some() && args.task != Task::Properties {
        bail!(
            "--transfer-from trains a properties model on a recognition model's convolutions: \
             it needs --task properties, not --task {}",
            args.task
        );
    }
    let (layout, _) = args.layout.load()?;
    let arch = Arch::parse(&args.arch)?;
    let data = Dataset::load(&args.data)?;
    if data.task != args.task {
        bail!(
            "{} is {} {} dataset, but --task {}",
            args.data.display(),
            super::article(data.task.as_str()),
            data.task,
            args.task
        );
    }
    let source = match &args.transfer_from {
        Some(p) => Some(Model::load_expecting(
            p,
            &layout,
            Expect {
                arch: Some(arch),
                task: Some(Task::Object),
            },
            &candle_core::Device::Cpu,
        )?),
        None => None,
    };
    let (train_split, heldout_split, tr, te) = train_splits(&args, &data, source.is_some())?;
    let opts = TrainOptions {
        max_epochs: args.epochs,
        patience: args.patience,
        seed: args.seed,
        learning_rate: args.lr,
        backend: args.backend,
        augment: Augment {
            gain_sigma: args.augment_gain,
            crosstalk_sigma: args.augment_crosstalk,
        },
        ..TrainOptions::default()
    };
    let mut spec = TrainSpec::new(arch, &data, tr.clone(), te.clone());
    spec.dataset_name = file_name(&args.data);
    spec.transfer_from = source.as_ref();
    spec.transfer_name = args.transfer_from.as_deref().map(file_name);
    spec.net.standardize = args.standardize != StandardizeArg::None;
    spec.net.property_head = args.property_head;
    spec.standardize_values = match args.standardize {
        StandardizeArg::All => Standardize::All,
        StandardizeArg::TaxelScale => Standardize::JointsAndTaxelScale,
        StandardizeArg::Joints | StandardizeArg::None => Standardize::Joints,
    };
    eprintln!(
        "train: architecture {arch}, {} task, {} {train_split} / {} {heldout_split} samples ({}){}",
        data.task,
        tr.len(),
        te.len(),
        data.describe_split(&heldout_split),
        if source.is_some() {
            ", convolutions transferred and frozen"
        } else {
            ""
        }
    );
    let mut log = log_out.stage()?;
    let trained = train(&layout, &spec, &opts, &mut print_epoch, Some(log.file()))?;
    let mut model = trained.model;
    let eval = evaluate(&model, &data, &te, opts.seed)?;
    // The metrics say which samples they were measured on.
    model.info.metrics = metrics_json(&eval, &data, &heldout_split);
    model_out.write(&model.to_bytes()?)?;
    log.commit()?;
    eprintln!(
        "train: best epoch {} of {} ({}); held-out accuracy {:.2} %; wrote {} and {}",
        trained.best_epoch,
        trained.history.len(),
        if trained.stopped_early {
            "stopped early"
        } else {
            "epoch budget reached"
        },
        eval.accuracy_percent(),
        args.out.display(),
        log_path.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// `--split-train` / `--split-heldout`, or `--protocol`'s pair: their names and samples,
/// both non-empty and disjoint.
fn train_splits(
    args: &TrainArgs,
    data: &Dataset,
    transfer: bool,
) -> Result<(String, String, Vec<usize>, Vec<usize>)> {
    let (train_split, heldout_split) = match (&args.split_train, &args.split_heldout) {
        (Some(t), Some(h)) => (t.clone(), h.clone()),
        _ => {
            let c = super::default_splits(data, args.protocol, transfer);
            (c.train.name().to_string(), c.heldout.name().to_string())
        }
    };
    let checked = |name: &str| {
        data.split(name)
            .with_context(|| args.data.display().to_string())
    };
    let (tr, te) = (checked(&train_split)?, checked(&heldout_split)?);
    if tr.is_empty() || te.is_empty() {
        bail!(
            "{}: an empty train or held-out split ({train_split} {}, {heldout_split} {})",
            args.data.display(),
            tr.len(),
            te.len()
        );
    }
    // From the indices, not the stored masks: `all` is no stored split.
    let mut in_train = vec![false; data.len()];
    for &i in &tr {
        if let Some(m) = in_train.get_mut(i) {
            *m = true;
        }
    }
    if let Some(t) = te
        .iter()
        .find(|&&i| in_train.get(i).copied().unwrap_or(false))
    {
        bail!(
            "{}: sample {t} is in both {train_split} and {heldout_split}",
            args.data.display()
        );
    }
    Ok((train_split, heldout_split, tr, te))
}

/// The line `tactile train` prints per epoch.
fn print_epoch(r: &EpochReport) {
    eprintln!(
        "epoch {:>4}  loss {:.4}  acc {:6.2} %  | held-out loss {:.4}  acc {:6.2} %  | {:>5.0} samples/s  {:>6.0} s{}",
        r.epoch,
        r.train_loss,
        r.train_accuracy * 100.0,
        r.heldout_loss,
        r.heldout_accuracy * 100.0,
        r.samples_per_s,
        r.elapsed_s,
        if r.best { "  best" } else { "" }
    )
}

/// An evaluation as JSON, with the split it was measured on (`split`, `split_description`).
fn metrics_json(e: &tactile_model::Evaluation, data: &Dataset, split: &str) -> serde_json::Value {
    let mut j = e.to_json();
    if let Some(o) = j.as_object_mut() {
        o.insert("split".into(), split.into());
        o.insert(
            "split_description".into(),
            data.describe_split(split).into(),
        );
    }
    j
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// Evaluates a model on a dataset's held-out split with the paper's measures.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// The model file to evaluate.
    #[arg(long)]
    model: PathBuf,
    /// The dataset file to evaluate on.
    #[arg(long, required_unless_present = "corpus")]
    data: Option<PathBuf>,
    /// Instead of a dataset, a properties model on a corpus folder (bags and trials.csv):
    /// every bag streamed through the daemon's driver and models, every touching frame it
    /// answers scored as published (--answer-after, --estimate), the answers by time since
    /// the grasp's reference, and the accuracy's spread with whole trials resampled.
    #[arg(long, conflicts_with_all = ["data", "split", "protocol", "plots"])]
    corpus: Option<PathBuf>,
    /// With --corpus: also draw the answers right by time since the grasp's reference into
    /// this PNG file.
    #[arg(long, requires = "corpus")]
    plot: Option<PathBuf>,
    #[command(flatten)]
    answering: AnsweringArgs,
    /// With --corpus: the corpus hand's taxel response (`tactile fit-response`).
    #[command(flatten)]
    response: super::rig::TaxelResponseArgs,
    /// Split to evaluate on (default: the held-out split of --protocol); `all`, every sample,
    /// for a fresh corpus none of which the model was trained on.
    #[arg(long)]
    split: Option<String>,
    /// Default split: `trial` (default), trial_test, whole trials held out (test for a
    /// dataset without it); `paper`, the paper's test, or transfer_test for a transferred
    /// model, for reproducing its tables.
    #[arg(long, value_parser = parse_protocol, default_value = "trial")]
    protocol: Protocol,
    /// Seeds the evaluation's 10 draws.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print one JSON object instead of the text.
    #[arg(long)]
    json: bool,
    /// Also write the plots (confusion matrix or ROC curves, training curves) as PNG files
    /// into this folder.
    #[arg(long)]
    plots: Option<PathBuf>,
    #[command(flatten)]
    layout: LayoutArgs,
}

pub fn eval(args: EvalArgs) -> Result<ExitCode> {
    let Some(data_path) = &args.data else {
        return eval_corpus(&args);
    };
    if let Some(r) = &args.response.taxel_response {
        bail!(
            "--taxel-response {}: a dataset's frames were corrected, or not, when it was built (tactile dataset --taxel-response); it applies to --corpus",
            r.display()
        );
    }
    let (layout, _) = args.layout.load()?;
    let model = Model::load(&args.model, &layout)?;
    let data = Dataset::load(data_path)?;
    super::check_task(&args.model, &model, data_path, &data)?;
    let (split, idx) = super::heldout_split(
        &data,
        data_path,
        args.split.as_deref(),
        args.protocol,
        model.info.transfer_from.is_some(),
    )?;
    let e = evaluate(&model, &data, &idx, args.seed)?;
    let what = data.describe_split(&split);
    if args.json {
        let j = metrics_json(&e, &data, &split);
        outln!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        outln!(
            "model {} on {} ({split}: {what}, {} samples)",
            args.model.display(),
            data_path.display(),
            idx.len()
        );
        out!("{e}");
    }
    if let Some(dir) = &args.plots {
        for p in super::viz::eval_plots(&args.model, &model, &data, &idx, &e, dir)? {
            eprintln!("eval: wrote {}", p.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Width of [`eval_corpus`]'s time bins, seconds since the grasp's reference.
const CORPUS_BIN_S: f64 = 0.5;
/// Its last bin holds everything from this many seconds on.
const CORPUS_LAST_BIN_S: f64 = 8.0;

/// Answers in one time bin of [`eval_corpus`]: frames, and the nine outputs and each
/// property's answer right.
#[derive(Debug, Clone, Default)]
struct TimeBin {
    from_s: f64,
    frames: u64,
    outputs_right: u64,
    answers_right: [u64; 3],
}

impl TimeBin {
    fn nine_output_percent(&self) -> f64 {
        100.0 * self.outputs_right as f64 / (9 * self.frames.max(1)) as f64
    }
    fn answer_percent(&self, g: usize) -> f64 {
        100.0 * self.answers_right[g] as f64 / self.frames.max(1) as f64
    }
}

/// `tactile eval --corpus DIR`: a properties model scored on what it publishes, every trial
/// of a corpus streamed through the daemon's driver and models as `tactile infer` does.
fn eval_corpus(args: &EvalArgs) -> Result<ExitCode> {
    let Some(dir) = &args.corpus else {
        bail!("eval: give --data FILE or --corpus DIR");
    };
    let (layout, preset) = args.layout.load()?;
    let model = Model::load(&args.model, &layout)?;
    if model.task() != Task::Properties {
        bail!(
            "--corpus scores a properties model's published answers; {} is {} {} model (score it on a dataset, --data)",
            args.model.display(),
            super::article(model.task().as_str()),
            model.task()
        );
    }
    let plot_out = match &args.plot {
        Some(p) => {
            super::viz::check_png(p)?;
            Some(Output::check(p, &[args.model.as_path(), dir.as_path()])?)
        }
        None => None,
    };
    let manifest = tactile_dataset::manifest::Manifest::load(dir)?;
    if manifest.task != Task::Properties {
        bail!(
            "{}: a {} corpus; --corpus scores a properties model on property trials",
            dir.display(),
            manifest.task
        );
    }
    let mut models = Models::load(
        None,
        Some(&args.model),
        &layout,
        tactile_model::Backend::Fast,
    )?
    .with_answering(args.answering.answering(), &layout)?;
    let answer_after = models.answer_after_s();
    let response = args.response.load()?;
    let bins_n = (CORPUS_LAST_BIN_S / CORPUS_BIN_S) as usize + 1;
    let mut bins: Vec<TimeBin> = (0..bins_n)
        .map(|i| TimeBin {
            from_s: i as f64 * CORPUS_BIN_S,
            ..TimeBin::default()
        })
        .collect();
    let (mut probs, mut targets) = (Vec::new(), Vec::new());
    // Every trial's nine outputs right and scored, for the trial bootstrap.
    let mut per_trial: Vec<(u64, u64)> = Vec::with_capacity(manifest.trials.len());
    let progress = super::progress::Progress::new("eval", "trials");
    let total = manifest.trials.len();
    for (done, trial) in manifest.trials.iter().enumerate() {
        let tactile_dataset::manifest::TrialLabel::Properties(levels) = trial.label else {
            continue;
        };
        let mut target = [0f32; 9];
        for (g, &level) in levels.iter().enumerate() {
            target[3 * g + usize::from(level.min(2))] = 1.0;
        }
        // A fresh grasp state for every trial, as a daemon started for it.
        models = models.with_answering(args.answering.answering(), &layout)?;
        let mut reference_ns: Option<u64> = None;
        let mut trial_outputs = (0u64, 0u64);
        let bag = dir.join(&trial.bag);
        stream_bag(
            &bag,
            &layout,
            &preset,
            response.clone(),
            &mut models,
            |frame, p| {
                match p.grasp {
                    Some(tactile_core::GraspPhase::Idle | tactile_core::GraspPhase::Settling) => {
                        reference_ns = None
                    }
                    Some(_) if reference_ns.is_none() => reference_ns = Some(frame.stamp_ns),
                    _ => {}
                }
                if p.properties.is_empty() || !frame.touching {
                    return Ok(());
                }
                let outputs_right = (0..9)
                    .filter(|&l| (p.properties[l] > 0.5) == (target[l] > 0.5))
                    .count() as u64;
                if let Some(r) = reference_ns {
                    let t = frame.stamp_ns.saturating_sub(r) as f64 / 1e9;
                    let i = ((t / CORPUS_BIN_S) as usize).min(bins_n - 1);
                    let b = &mut bins[i];
                    b.frames += 1;
                    b.outputs_right += outputs_right;
                    if let Some(a) = tactile_model::properties::property_answer(&p.properties) {
                        for (g, right) in b.answers_right.iter_mut().enumerate() {
                            *right += u64::from(a.levels[g] == usize::from(levels[g]));
                        }
                    }
                }
                trial_outputs.0 += outputs_right;
                trial_outputs.1 += 9;
                probs.push(p.properties.clone());
                targets.push(target);
                Ok(())
            },
        )
        .with_context(|| format!("{} line {}", dir.join("trials.csv").display(), trial.line))?;
        per_trial.push(trial_outputs);
        progress.update(done + 1, total);
    }
    let labels: Vec<String> = PROPERTY_LABELS.iter().map(|l| l.to_string()).collect();
    let e = Evaluation::Properties(tactile_model::eval::property_eval(
        &probs, &targets, &labels, args.seed,
    ));
    let spread = tactile_model::eval::trial_bootstrap(
        &per_trial,
        tactile_model::eval::BOOTSTRAP_DRAWS,
        args.seed,
    );
    let scored = match answer_after {
        Some(s) => format!(
            "every touching frame answered, from {s} s after each grasp's reference, as {}",
            args.answering.estimate.describe()
        ),
        None => "every touching frame, its own outputs (a frame-input model)".to_string(),
    };
    let scored = match &response {
        Some(r) => format!(
            "{scored}; taxels corrected by the taxel response of hand {}",
            r.hand
        ),
        None => scored,
    };
    let bins: Vec<&TimeBin> = bins.iter().filter(|b| b.frames > 0).collect();
    if let (Some(out), Some(path)) = (plot_out, &args.plot) {
        let centre = |b: &TimeBin| b.from_s + CORPUS_BIN_S / 2.0;
        let mut series = vec![tactile_viz::plots::TimeSeries {
            label: "nine outputs".into(),
            points: bins
                .iter()
                .map(|b| (centre(b), b.nine_output_percent()))
                .collect(),
        }];
        for (g, property) in tactile_model::properties::PROPERTY_GROUPS
            .iter()
            .enumerate()
        {
            series.push(tactile_viz::plots::TimeSeries {
                label: format!("{property}: level right"),
                points: bins
                    .iter()
                    .map(|b| (centre(b), b.answer_percent(g)))
                    .collect(),
            });
        }
        let corrected = response
            .as_ref()
            .map_or_else(String::new, |r| format!(", taxel response of {}", r.hand));
        let title = format!(
            "{} on {}{corrected}: {}",
            file_name(&args.model),
            file_name(dir),
            args.answering.estimate.describe()
        );
        let image =
            tactile_viz::plots::answers_by_time(&title, &series, CORPUS_LAST_BIN_S + CORPUS_BIN_S)?;
        out.write(&image.to_png()?)?;
        eprintln!("eval: wrote {}", path.display());
    }
    if args.json {
        let mut j = e.to_json();
        if let Some(o) = j.as_object_mut() {
            o.insert("corpus".into(), dir.display().to_string().into());
            o.insert("trials".into(), total.into());
            o.insert("scored".into(), scored.into());
            o.insert("trial_bootstrap".into(), serde_json::to_value(&spread)?);
            o.insert(
                "by_seconds_after_reference".into(),
                bins.iter()
                    .map(|b| {
                        serde_json::json!({
                            "from_s": b.from_s,
                            "frames": b.frames,
                            "accuracy_percent": b.nine_output_percent(),
                            "answers_right_percent": [b.answer_percent(0), b.answer_percent(1), b.answer_percent(2)],
                        })
                    })
                    .collect::<Vec<_>>()
                    .into(),
            );
        }
        outln!("{}", serde_json::to_string_pretty(&j)?);
        return Ok(ExitCode::SUCCESS);
    }
    outln!(
        "model {} on corpus {} ({total} trials; {scored}; {} frames)",
        args.model.display(),
        dir.display(),
        probs.len()
    );
    out!("{e}");
    outln!(
        "nine-output accuracy with whole trials resampled ({} draws of {} trials): median {:.2} %, 95 % of draws {:.2}-{:.2} %",
        spread.draws,
        spread.trials,
        spread.median_percent,
        spread.low_percent,
        spread.high_percent
    );
    if !bins.is_empty() {
        outln!("by seconds after the grasp's reference (the last row: {CORPUS_LAST_BIN_S} s on):");
        outln!("  from s   frames  nine-output  heaviness  softness  slipperiness right");
        for b in bins {
            outln!(
                "  {:>6.1} {:>8} {:>11.2} % {:>8.1} % {:>8.1} % {:>8.1} %",
                b.from_s,
                b.frames,
                b.nine_output_percent(),
                b.answer_percent(0),
                b.answer_percent(1),
                b.answer_percent(2)
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `tactile calibrate`: fit one temperature per property on held-out samples and fold it into
/// a properties model's output layer ([`tactile_model::confidence`]).
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The properties model file to calibrate.
    #[arg(long)]
    model: PathBuf,
    /// The dataset file whose held-out samples it is fitted on.
    #[arg(long)]
    data: PathBuf,
    /// Split to fit on (default: trial_test, the whole trials held out from training).
    #[arg(long)]
    split: Option<String>,
    /// The calibrated model file to write (not the model itself).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    layout: LayoutArgs,
}

pub fn calibrate(args: CalibrateArgs) -> Result<ExitCode> {
    let model_out = Output::check(&args.out, &[args.model.as_path(), args.data.as_path()])?;
    let (layout, _) = args.layout.load()?;
    let model = Model::load(&args.model, &layout)?;
    if model.task() != Task::Properties {
        bail!(
            "{} is {} {} model: calibrate fits the confidence of a properties model's answers",
            args.model.display(),
            super::article(model.task().as_str()),
            model.task()
        );
    }
    let data = Dataset::load(&args.data)?;
    super::check_task(&args.model, &model, &args.data, &data)?;
    let (split, idx) = super::heldout_split(
        &data,
        &args.data,
        args.split.as_deref(),
        Protocol::Trial,
        model.info.transfer_from.is_some(),
    )?;
    // Evaluated first: it refuses a dataset of another layout or calibration.
    let before = evaluate(&model, &data, &idx, 1)?;
    let logits = confidence::logits_of(&model, &data, &idx, 500)?;
    let levels: Vec<[u8; 3]> = idx
        .iter()
        .filter_map(|&i| data.property_levels.get(i).copied())
        .collect();
    let output = tactile_model::arch::Output::of(model.task(), &model.info.config);
    let Some(fits) = confidence::fit_temperatures(output, &logits, &levels) else {
        bail!("{}: split {split} has no samples", args.data.display());
    };
    let calibrated = confidence::with_temperatures(&model, fits.map(|f| f.temperature))?;
    let after = evaluate(&calibrated, &data, &idx, 1)?;
    eprintln!(
        "calibrate: {} samples of {split} ({}); nine-output accuracy {:.2} % before and {:.2} % after",
        idx.len(),
        data.describe_split(&split),
        before.accuracy_percent(),
        after.accuracy_percent()
    );
    if let (Evaluation::Properties(b), Evaluation::Properties(a)) = (&before, &after) {
        for ((fit, ab), aa) in fits.iter().zip(&b.answers).zip(&a.answers) {
            eprintln!(
                "calibrate: {:<13} temperature {:.3}  log-likelihood loss {:.4} -> {:.4}  confidence error {:.2} % -> {:.2} %  answers right {:.2} %",
                ab.property,
                fit.temperature,
                fit.nll_before,
                fit.nll_after,
                ab.calibration_error_percent,
                aa.calibration_error_percent,
                aa.accuracy_percent
            );
        }
    }
    model_out.write(&calibrated.to_bytes()?)?;
    eprintln!("calibrate: wrote {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}

/// When and what a grasp-relative properties model answers, as the daemon's parameters
/// `properties_answer_after_s` and `properties_estimate` say (docs/ros.md).
#[derive(Debug, Clone, clap::Args)]
pub struct AnsweringArgs {
    /// Seconds from a grasp's reference to its first property answer (a model trained on
    /// later frames answers from those).
    #[arg(long, default_value_t = tactile_model::DEFAULT_PROPERTIES_ANSWER_AFTER_S, value_parser = super::seconds)]
    answer_after: f64,
    /// What a property answer is: `grasp-mean`, the mean of the model's logits over the
    /// grasp's answered frames so far; `grasp-mean-probability`, the mean of its
    /// probabilities; or `frame`, the frame's own.
    #[arg(long, default_value = "grasp-mean", value_parser = parse_estimate)]
    estimate: tactile_model::Estimate,
}

fn parse_estimate(s: &str) -> std::result::Result<tactile_model::Estimate, String> {
    tactile_model::Estimate::parse(s).ok_or_else(|| {
        format!(
            "{s:?} is not an estimate: {}",
            tactile_model::Estimate::NAMES
        )
    })
}

impl AnsweringArgs {
    fn answering(&self) -> tactile_model::Answering {
        tactile_model::Answering {
            answer_after_s: self.answer_after,
            estimate: self.estimate,
        }
    }
}

/// Predictions for every frame of a bag, through the daemon's own driver and forward pass.
#[derive(Debug, clap::Args)]
pub struct InferArgs {
    /// The bag to read (a rosbag2 folder or file).
    bag: PathBuf,
    /// Model files (an object and/or a properties model); default: the bundled ones.
    #[arg(long = "model")]
    models: Vec<PathBuf>,
    /// One JSON object per frame instead of a line of text.
    #[arg(long)]
    jsonl: bool,
    #[command(flatten)]
    answering: AnsweringArgs,
    #[command(flatten)]
    response: super::rig::TaxelResponseArgs,
    #[command(flatten)]
    layout: LayoutArgs,
}

pub fn infer(args: InferArgs) -> Result<ExitCode> {
    let (layout, preset) = args.layout.load()?;
    let (mut object, mut properties) = (None, None);
    for path in &args.models {
        let m = Model::load(path, &layout)?;
        let slot = match m.task() {
            Task::Object => &mut object,
            Task::Properties => &mut properties,
        };
        if let Some(first) = slot.replace(path.clone()) {
            bail!(
                "--model {} and --model {} are both {} models: give at most one of each task",
                first.display(),
                path.display(),
                m.task()
            );
        }
    }
    if args.models.is_empty() {
        (object, properties) = tactile_model::models::bundled();
        if object.is_none() && properties.is_none() {
            anyhow::bail!(
                "no model: none given (--model) and none in {}",
                tactile_model::models::bundled_dir().display()
            );
        }
    }
    let mut models = Models::load(
        object.as_deref(),
        properties.as_deref(),
        &layout,
        tactile_model::Backend::Fast,
    )?
    .with_answering(args.answering.answering(), &layout)?;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let object_labels: Vec<String> = models
        .object
        .as_ref()
        .map(|m| m.model.labels().to_vec())
        .unwrap_or_default();
    let response = args.response.load()?;
    let (frames, stats) = stream_bag(
        &args.bag,
        &layout,
        &preset,
        response,
        &mut models,
        |frame, p| write_prediction(&mut out, p, &object_labels, args.jsonl, frame),
    )?;
    out.flush()?;
    eprint!("{}", super::frames::summary(&stats, None));
    eprintln!("infer: {frames} frames predicted");
    Ok(ExitCode::SUCCESS)
}

/// Every hand frame of `bag`, through the daemon's own driver (calibrated as the models'
/// training frames were) and [`Models::predict_frame_into`], handed to `each` with its
/// predictions; the frames predicted and the driver's counters.
fn stream_bag(
    bag_path: &Path,
    layout: &std::sync::Arc<tactile_layout::Layout>,
    preset: &tactile_layout::Preset,
    response: Option<std::sync::Arc<tactile_core::TaxelResponse>>,
    models: &mut Models,
    mut each: impl FnMut(&HandFrame, &Predictions) -> Result<()>,
) -> Result<(u64, tactile_driver::DriverStats)> {
    let (bag, topics) = super::open_hand_bag(bag_path, preset)?;
    let bag = std::sync::Arc::new(bag);
    models.check_taxel_response(
        response.as_ref().map(|r| r.hand.as_str()),
        "the driver (no --taxel-response)",
    )?;
    let driver_config = DriverConfig {
        calibration: models.calibration(),
        response,
        ..DriverConfig::default()
    };
    let mut driver = Driver::new(layout.clone(), preset, driver_config)?;
    let mut frames = 0u64;
    let messages = HandMessages::ahead(&bag, topics)?;
    let mut frame = HandFrame::zeros(layout);
    let mut predictions = Predictions::default();
    let stopped = messages.drive(&mut driver, &mut frame, |event| {
        let Event::Frame(frame) = event else {
            return ControlFlow::Continue(());
        };
        frames += 1;
        let step = models
            .predict_frame_into(
                &frame.data,
                frame.stamp_ns,
                frame.touching,
                &mut predictions,
            )
            .map_err(anyhow::Error::from)
            .and_then(|()| each(frame, &predictions));
        match step {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => ControlFlow::Break(e),
        }
    })?;
    if let Some(e) = stopped {
        return Err(e);
    }
    Ok((frames, driver.stats().clone()))
}

/// The models' predictions for `frame`, as the daemon makes them: a JSON object (`jsonl`) or
/// a line of text. A grasp-relative properties model's properties are `null` (absent from the
/// text) on frames it does not answer, and `grasp` says where the grasp stood.
fn write_prediction(
    out: &mut impl Write,
    p: &Predictions,
    object_labels: &[String],
    jsonl: bool,
    frame: &HandFrame,
) -> Result<()> {
    let obj = (!object_labels.is_empty()).then(|| p.object.clone());
    let props = (!p.properties.is_empty()).then(|| p.properties.clone());
    let grasp = p.grasp.map(tactile_core::GraspPhase::as_str);
    let best = obj.as_ref().map(|p| argmax(p));
    if jsonl {
        let line = serde_json::json!({
            "stamp_ns": frame.stamp_ns,
            "object": best.map(|(i, _)| object_labels.get(i).cloned().unwrap_or_default()),
            "confidence": best.map(|(_, c)| c),
            "object_probabilities": obj,
            "object_labels": object_labels,
            "properties": props,
            "property_labels": PROPERTY_LABELS,
            "grasp": grasp,
            "estimate_frames": (!p.properties.is_empty() && grasp.is_some()).then_some(p.estimate_frames),
            "property_answers": props
                .as_deref()
                .and_then(tactile_model::properties::property_answer)
                .map(|a| {
                    (0..3)
                        .map(|g| serde_json::json!({
                            "property": tactile_model::properties::PROPERTY_GROUPS[g],
                            "level": a.level_name(g),
                            "confidence": a.confidences[g],
                        }))
                        .collect::<Vec<_>>()
                }),
        });
        writeln!(out, "{line}")?;
    } else {
        let mut line = format!("{}", frame.stamp_ns);
        if let Some((i, c)) = best {
            line.push_str(&format!(
                "  {} {:.3}",
                object_labels.get(i).map_or("?", String::as_str),
                c
            ));
        }
        // One level and confidence per property, as the daemon publishes them.
        if let Some(a) = props
            .as_deref()
            .and_then(tactile_model::properties::property_answer)
        {
            line.push_str(&format!("  {}", a.describe_all()));
        } else if let Some(g) = grasp {
            line.push_str(&format!("  properties: none (grasp {g})"));
        }
        writeln!(out, "{line}")?;
    }
    Ok(())
}
