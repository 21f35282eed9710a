//! `tactile saliency`, `tactile plot ...`, `tactile report` and `tactile eval --plots`: the
//! pictures of crates/tactile-viz.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use tactile_core::output::Output;
use tactile_dataset::frames::{Event, HandMessages};
use tactile_dataset::Dataset;
use tactile_driver::{Driver, DriverConfig, HandFrame};
use tactile_layout::{Layout, Preset};
use tactile_model::model::log_path_for;
use tactile_model::{evaluate, Evaluation, Model};
use tactile_viz::figures::{
    comparison_figure, error_rates_figure, evaluation_figures, saliency_figures, saliency_panels,
    spread, training_figure, Figure, SavedEvaluation,
};
use tactile_viz::plots;
use tactile_viz::report::Report;

use super::LayoutArgs;

/// Grad-CAM++ and guided Grad-CAM++ of the last convolution layer, drawn on the hand.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("frames").args(["data", "bag"]).required(true)))]
pub struct SaliencyArgs {
    /// The model file whose saliency to draw.
    #[arg(long)]
    model: PathBuf,
    /// A dataset file (samples from --split).
    #[arg(long)]
    data: Option<PathBuf>,
    /// A rosbag2 bag (frames through the daemon's driver).
    #[arg(long)]
    bag: Option<PathBuf>,
    /// The output to explain: an index or a label (default: each frame's top output). With an
    /// object model and --data, only samples of that class are drawn.
    #[arg(long)]
    class: Option<String>,
    /// Frames to draw, spread evenly over the split or the bag.
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 4)]
    samples: usize,
    /// Dataset split to take samples from (default: trial_test, whole trials held out; test
    /// for a dataset without it).
    #[arg(long)]
    split: Option<String>,
    /// Output folder (created if absent): one PNG per frame.
    #[arg(long)]
    out: PathBuf,
    /// With --bag: the bag's hand's taxel response (`tactile fit-response`).
    #[command(flatten)]
    response: super::rig::TaxelResponseArgs,
    #[command(flatten)]
    layout: LayoutArgs,
}

/// The output index `class` names for `model`: an index or a label.
fn parse_class(model: &Model, class: &str) -> Result<usize> {
    let labels = model.labels();
    if let Some(i) = labels.iter().position(|l| l == class) {
        return Ok(i);
    }
    match class.parse::<usize>() {
        Ok(i) if i < labels.len() => Ok(i),
        _ => bail!(
            "--class {class:?}: not an output of the model (0..{} or one of {})",
            labels.len().saturating_sub(1),
            labels.join(", ")
        ),
    }
}

/// The split `given` (checked) or the default held-out split, and its samples.
fn split_for(
    data: &Dataset,
    path: &Path,
    given: Option<&str>,
    model: &Model,
) -> Result<(String, Vec<usize>)> {
    super::heldout_split(
        data,
        path,
        given,
        tactile_dataset::Protocol::Trial,
        model.info.transfer_from.is_some(),
    )
}

fn load_data(path: &Path, model_path: &Path, model: &Model) -> Result<Dataset> {
    let data = Dataset::load(path)?;
    super::check_task(model_path, model, path, &data)?;
    model
        .info
        .check_calibration(&data.provenance.calibration, &path.display().to_string())?;
    model
        .info
        .check_input(&data.provenance.input, &path.display().to_string())?;
    model.info.check_taxel_response(
        data.provenance.taxel_response.as_deref(),
        &path.display().to_string(),
    )?;
    if data.frame_len != model.frame_len() || data.layout_hash != model.info.layout_hash {
        bail!(
            "{}: made for layout {} ({} values a frame), the model for {} ({})",
            path.display(),
            data.layout_hash,
            data.frame_len,
            model.info.layout_hash,
            model.frame_len()
        );
    }
    Ok(data)
}

fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
}

fn save(fig: &Figure, dir: &Path) -> Result<PathBuf> {
    let path = dir.join(format!("{}.png", fig.name));
    fig.image.save_png(&path)?;
    Ok(path)
}

/// Stamped frames.
type Frames = Vec<(u64, Vec<f32>)>;

/// Frames of a bag, through the daemon's driver and given as the model takes them (`input`):
/// the first (the baseline the forces are shown against; `None` for grasp-relative frames,
/// already changes) and at most `n`, spread evenly. A grasp-relative model's frames are the
/// ready ones, in their grasp-relative form (the daemon's `GraspReference`). Two passes
/// (count, then collect) so a long bag is not held in memory.
fn bag_frames(
    bag_path: &Path,
    layout: &Arc<Layout>,
    preset: &Preset,
    calibration: tactile_driver::CalibrationConfig,
    response: Option<Arc<tactile_core::TaxelResponse>>,
    input: tactile_core::InputConfig,
    n: usize,
) -> Result<(Option<Vec<f32>>, Frames)> {
    let pass = |keep: &dyn Fn(usize) -> bool| -> Result<(usize, Frames)> {
        let (bag, topics) = super::open_hand_bag(bag_path, preset)?;
        let config = DriverConfig {
            calibration,
            response: response.clone(),
            ..DriverConfig::default()
        };
        let mut driver = Driver::new(layout.clone(), preset, config)?;
        let mut frame = HandFrame::zeros(layout);
        let mut count = 0usize;
        let mut kept = Vec::new();
        let mut grasp = (input.mode == tactile_core::InputMode::GraspRelative)
            .then(|| tactile_core::GraspReference::new(input, layout.map_len()));
        let mut relative = Vec::new();
        HandMessages::here(&bag, topics)?
            .drive(&mut driver, &mut frame, |event| {
                let Event::Frame(frame) = event else {
                    return ControlFlow::Continue(());
                };
                let data: &[f32] = match &mut grasp {
                    None => &frame.data,
                    Some(g) => {
                        let phase = g.observe_into(
                            frame.stamp_ns,
                            frame.touching,
                            &frame.data,
                            &mut relative,
                        );
                        if phase != tactile_core::GraspPhase::Ready {
                            return ControlFlow::Continue(());
                        }
                        &relative
                    }
                };
                if keep(count) {
                    kept.push((frame.stamp_ns, data.to_vec()));
                }
                count += 1;
                ControlFlow::<()>::Continue(())
            })
            .with_context(|| format!("bag {}", bag_path.display()))?;
        Ok((count, kept))
    };
    let (total, first) = pass(&|i| i == 0)?;
    let Some((_, first)) = first.into_iter().next() else {
        if input.mode == tactile_core::InputMode::GraspRelative {
            bail!(
                "bag {}: no frame of a grasp is ready for the grasp-relative model ({})",
                bag_path.display(),
                input.describe()
            );
        }
        bail!("bag {}: no hand frames could be made", bag_path.display());
    };
    let first = (input.mode == tactile_core::InputMode::Frame).then_some(first);
    let all: Vec<usize> = (0..total).collect();
    let picked = spread(&all, n);
    let (_, frames) = pass(&|i| picked.binary_search(&i).is_ok())?;
    Ok((first, frames))
}

pub fn saliency(args: SaliencyArgs) -> Result<ExitCode> {
    let (layout, preset) = args.layout.load()?;
    let model = Model::load(&args.model, &layout)?;
    if args.samples == 0 {
        bail!("--samples 0: draw at least one frame");
    }
    let class = args
        .class
        .as_deref()
        .map(|c| parse_class(&model, c))
        .transpose()?;
    create_dir(&args.out)?;
    let mut written = 0usize;
    if let Some(data_path) = &args.data {
        let data = load_data(data_path, &args.model, &model)?;
        let (split, idx) = split_for(&data, data_path, args.split.as_deref(), &model)?;
        let figs = saliency_figures(&layout, &model, &data, &idx, class, args.samples)?;
        if figs.is_empty() {
            bail!(
                "{}: no samples of class {} in split {split:?}",
                data_path.display(),
                args.class.as_deref().unwrap_or("?")
            );
        }
        for (_, _, fig) in &figs {
            let path = save(fig, &args.out)?;
            outln!("{}  {}", path.display(), fig.caption);
            written += 1;
        }
    } else if let Some(bag_path) = &args.bag {
        let response = args.response.load()?;
        model.info.check_taxel_response(
            response.as_ref().map(|r| r.hand.as_str()),
            "the driver (no --taxel-response)",
        )?;
        let (first, frames) = bag_frames(
            bag_path,
            &layout,
            &preset,
            model.info.calibration,
            response,
            model.info.input,
            args.samples,
        )?;
        for (stamp, frame) in frames {
            let s = tactile_viz::grad_cam_pp(&model, &frame, class)?;
            let what = format!("frame {stamp}");
            let image = saliency_panels(&layout, &frame, first.as_deref(), &s, &what)?;
            let path = args.out.join(format!(
                "saliency-{stamp}-{}.png",
                tactile_viz::figures::file_safe(&s.label)
            ));
            image.save_png(&path)?;
            outln!(
                "{}  frame {stamp}: architecture {} explains {} (p = {:.3}) at {}",
                path.display(),
                model.info.arch,
                s.label,
                s.probability,
                s.layer_name()
            );
            written += 1;
        }
    }
    eprintln!("saliency: {written} pictures in {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}

/// Plots from training logs and saved evaluations.
#[derive(Debug, clap::Subcommand)]
pub enum PlotCommand {
    /// Training curves (loss, accuracy per epoch) from a MODEL.train.jsonl log.
    Training {
        /// The training log (MODEL.train.jsonl beside the model).
        log: PathBuf,
        /// The PNG file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Mean accuracy per architecture (Fig. 6) from saved evaluations: model files (their
    /// metrics) or `tactile eval --json` files.
    Compare {
        /// Model files (their metrics) or `tactile eval --json` files, one per architecture.
        #[arg(required = true)]
        evaluations: Vec<PathBuf>,
        /// The PNG file to write.
        #[arg(long)]
        out: PathBuf,
        /// The plot's title (default: "Recognition rate per architecture", or "Property
        /// accuracy per architecture" for properties evaluations).
        #[arg(long)]
        title: Option<String>,
        #[command(flatten)]
        layout: LayoutArgs,
    },
    /// Per-object error rates per architecture (Fig. 7) from saved recognition evaluations.
    Errors {
        /// `tactile eval --json` files of recognition models.
        #[arg(required = true)]
        evaluations: Vec<PathBuf>,
        /// The PNG file to write.
        #[arg(long)]
        out: PathBuf,
        /// The plot's title.
        #[arg(long, default_value = "Error rate per object")]
        title: String,
        #[command(flatten)]
        layout: LayoutArgs,
    },
    /// The confusion matrix of a saved recognition evaluation.
    Confusion {
        /// A `tactile eval --json` file of a recognition model.
        evaluation: PathBuf,
        /// The PNG file to write.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        layout: LayoutArgs,
    },
}

pub fn check_png(out: &Path) -> Result<()> {
    if out.extension().is_none_or(|e| e != "png") {
        bail!(
            "--out {}: the plot is a PNG file (name it .png)",
            out.display()
        );
    }
    Ok(())
}

fn saved_all(paths: &[PathBuf], layout: &Layout) -> Result<Vec<SavedEvaluation>> {
    paths
        .iter()
        .map(|p| SavedEvaluation::load(p, layout).map_err(anyhow::Error::from))
        .collect()
}

fn paths(files: &[PathBuf]) -> Vec<&Path> {
    files.iter().map(PathBuf::as_path).collect()
}

pub fn plot(cmd: PlotCommand) -> Result<ExitCode> {
    let (fig, out) = match cmd {
        PlotCommand::Training { log, out } => {
            check_png(&out)?;
            Output::check(&out, &[&log])?;
            let title = log.display().to_string();
            let fig = training_figure(&log, &title)?
                .with_context(|| format!("{}: no such training log", log.display()))?;
            (fig, out)
        }
        PlotCommand::Compare {
            evaluations,
            out,
            title,
            layout,
        } => {
            check_png(&out)?;
            Output::check(&out, &paths(&evaluations))?;
            let (layout, _) = layout.load()?;
            let saved = saved_all(&evaluations, &layout)?;
            let properties = saved
                .iter()
                .any(|e| e.metrics.get("task").and_then(|t| t.as_str()) == Some("properties"));
            let title = title.unwrap_or_else(|| {
                if properties {
                    "Property accuracy per architecture".into()
                } else {
                    "Recognition rate per architecture".into()
                }
            });
            (comparison_figure(&saved, &title)?, out)
        }
        PlotCommand::Errors {
            evaluations,
            out,
            title,
            layout,
        } => {
            check_png(&out)?;
            Output::check(&out, &paths(&evaluations))?;
            let (layout, _) = layout.load()?;
            (
                error_rates_figure(&saved_all(&evaluations, &layout)?, &title)?,
                out,
            )
        }
        PlotCommand::Confusion {
            evaluation,
            out,
            layout,
        } => {
            check_png(&out)?;
            Output::check(&out, &[&evaluation])?;
            let (layout, _) = layout.load()?;
            let e = SavedEvaluation::load(&evaluation, &layout)?;
            let (labels, _) = e.class_errors()?;
            let confusion: Vec<Vec<u32>> =
                serde_json::from_value(e.metrics.get("confusion").cloned().unwrap_or_default())
                    .with_context(|| format!("{}: no confusion matrix", evaluation.display()))?;
            let image = plots::confusion_matrix(
                &format!("Confusion matrix: {}", e.name),
                &labels,
                &confusion,
            )?;
            (
                Figure {
                    name: "confusion".into(),
                    caption: String::new(),
                    image,
                },
                out,
            )
        }
    };
    fig.image.save_png(&out)?;
    outln!("{}  {}", out.display(), fig.caption);
    Ok(ExitCode::SUCCESS)
}

/// `tactile eval --plots DIR`: the evaluation's plots and the training curves beside the
/// model, as PNG files in `dir`.
pub fn eval_plots(
    model_path: &Path,
    model: &Model,
    data: &Dataset,
    idx: &[usize],
    eval: &Evaluation,
    dir: &Path,
) -> Result<Vec<PathBuf>> {
    create_dir(dir)?;
    let title = format!(
        "architecture {} ({})",
        model.info.arch,
        model_path.display()
    );
    let mut figs = evaluation_figures(model, data, idx, eval, &title)?;
    if let Some(t) = training_figure(&log_path_for(model_path), &title)? {
        figs.push(t);
    }
    figs.iter().map(|f| save(f, dir)).collect()
}

/// A self-contained HTML report of a model on a dataset.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// The model file to report on.
    #[arg(long)]
    model: PathBuf,
    /// The dataset file to evaluate it on.
    #[arg(long)]
    data: PathBuf,
    /// Split to evaluate on (default: trial_test, whole trials held out; test for a dataset
    /// without it).
    #[arg(long)]
    split: Option<String>,
    /// Saliency maps to include.
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 3)]
    samples: usize,
    /// Seeds the evaluation's draws and the saliency samples.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The HTML file to write.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    layout: LayoutArgs,
}

pub fn report(args: ReportArgs) -> Result<ExitCode> {
    let out = Output::check(&args.out, &[&args.model, &args.data])?;
    let (layout, _) = args.layout.load()?;
    let model = Model::load(&args.model, &layout)?;
    let data = load_data(&args.data, &args.model, &model)?;
    let (split, idx) = split_for(&data, &args.data, args.split.as_deref(), &model)?;
    let eval = evaluate(&model, &data, &idx, args.seed)?;
    let title = format!("architecture {}", model.info.arch);
    let mut plots = evaluation_figures(&model, &data, &idx, &eval, &title)?;
    if let Some(t) = training_figure(&log_path_for(&args.model), &title)? {
        plots.push(t);
    }
    let saliency = saliency_figures(&layout, &model, &data, &idx, None, args.samples)?
        .into_iter()
        .map(|(_, _, f)| f)
        .collect();
    let table = model.plan().table();
    let report = Report {
        model_name: args.model.display().to_string(),
        info: &model.info,
        table: &table,
        data_name: args.data.display().to_string(),
        split: format!("{split} ({})", data.describe_split(&split)),
        evaluation: &eval,
        plots,
        saliency,
    };
    let html = report.to_html()?;
    out.write(html.as_bytes())?;
    outln!(
        "{}: architecture {}, {:.2} % on {} samples",
        args.out.display(),
        model.info.arch,
        eval.accuracy_percent(),
        idx.len()
    );
    Ok(ExitCode::SUCCESS)
}
