//! `tactile bench`: what the project's speed figures come from (docs/performance.md).
//!
//! - `tactile bench [--json] [--quick]`: the suite in one process: batch-1 forward latency
//!   p50/p99 per architecture and backend on one thread, batch-100 throughput, decode plus
//!   pairing rate, training samples/s, heap allocations per forward, peak RSS.
//! - `tactile bench daemon`: the daemon in this process fed by `tactile replay` in a child
//!   process over loopback DDS, at one or more input rates: receive-to-publish latency,
//!   frames dropped, heap allocations per frame, RSS.
//! - `tactile bench latency | predict | train | plan`: the pieces `launch-scripts/bench-compare.sh`
//!   runs beside PyTorch and ONNX Runtime.
//!
//! The measuring is `tactile_bench`'s; this module parses the arguments and prints.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use tactile_bench::daemon::{DaemonBench, DaemonOptions};
use tactile_bench::forward::{self, Accuracy};
use tactile_bench::suite::SuiteOptions;
use tactile_bench::{decode, random_frames, rss_kb, set_threads};
use tactile_dataset::Dataset;
use tactile_driver::DriverConfig;
use tactile_model::{Arch, Backend, TrainBackend};

use super::LayoutArgs;

#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    what: Option<What>,
    #[command(flatten)]
    suite: SuiteArgs,
}

#[derive(Debug, clap::Subcommand)]
enum What {
    /// The daemon over loopback DDS, fed by `tactile replay` at each rate.
    Daemon(DaemonArgs),
    /// Batch-1 forward latency of one model file.
    Latency(LatencyArgs),
    /// Probabilities of a model for raw little-endian f32 frames (for cross-checks).
    Predict(PredictArgs),
    /// Training samples/s (Adam, batch 100) on random frames.
    Train(TrainArgs),
    /// Test-set accuracy of a model through each backend (what reduced precision costs).
    Accuracy(AccuracyArgs),
    /// A model's architecture as JSON (regions, their input cells, filter sizes), for
    /// building the same network elsewhere.
    Plan(PlanArgs),
    /// Decode plus pairing: frames/s from the bag file, and from the messages in memory
    /// (what the daemon does per message), with allocations per frame.
    Decode(DecodeArgs),
}

#[derive(Debug, clap::Args)]
struct DecodeArgs {
    /// A bag (default: a simulated one-trial object bag in a temporary folder).
    #[arg(long)]
    bag: Option<PathBuf>,
    /// Tactile messages of the simulated bag.
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 30000)]
    steps: usize,
    /// Rounds of each measurement; the figures are medians.
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 5)]
    rounds: usize,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// The driver's taxel calibration: `raw` (default, the layout's) or `tare` (what the
    /// bundled models' daemon runs: the quiet window, contact check and offset per frame).
    #[arg(long, default_value = "raw", value_parser = super::parse_calibration)]
    calibration: tactile_driver::CalibrationMode,
    /// With `--calibration tare`: a taxel response applied after the tare.
    #[command(flatten)]
    response: super::rig::TaxelResponseArgs,
    #[command(flatten)]
    layout: LayoutArgs,
}

#[derive(Debug, clap::Args)]
struct SuiteArgs {
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Fewer iterations (a rough run in about 30 s).
    #[arg(long)]
    quick: bool,
    /// Architectures for the batch-1 latency (default: all nine).
    #[arg(long, value_delimiter = ',')]
    archs: Vec<String>,
    /// A bag for the decode rate (default: a simulated one-trial bag in a temporary folder).
    #[arg(long)]
    bag: Option<PathBuf>,
    /// Tactile messages of the simulated bag.
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 30000)]
    steps: usize,
    /// Worker threads for candle (sets RAYON_NUM_THREADS when it is not set).
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 1)]
    threads: usize,
    #[command(flatten)]
    layout: LayoutArgs,
}

#[derive(Debug, clap::Args)]
struct LatencyArgs {
    /// The model file to time.
    #[arg(long)]
    model: PathBuf,
    /// fast, fast-bf16 or candle.
    #[arg(long, default_value = "fast", value_parser = parse_backend)]
    backend: Backend,
    /// Forward passes timed (after a warm-up).
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 5000)]
    iters: usize,
    /// Frames to cycle through: raw little-endian f32 (default: 64 random frames).
    #[arg(long)]
    frames: Option<PathBuf>,
    /// A second model (the daemon's pair, e.g. the properties model): also time both
    /// forwards one after the other against `Model::predict_pair_into` (one convolution
    /// pass when the two share it), interleaved.
    #[arg(long)]
    pair: Option<PathBuf>,
    /// Print one JSON object instead of a line of text.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    layout: LayoutArgs,
}

#[derive(Debug, clap::Args)]
struct PredictArgs {
    /// The model file.
    #[arg(long)]
    model: PathBuf,
    /// fast, fast-bf16 or candle.
    #[arg(long, default_value = "fast", value_parser = parse_backend)]
    backend: Backend,
    /// Raw little-endian f32, frames end to end.
    #[arg(long)]
    frames: PathBuf,
    /// Output: raw little-endian f32 probabilities, frames end to end.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    layout: LayoutArgs,
}

#[derive(Debug, clap::Args)]
struct TrainArgs {
    /// Architecture to train (I..IX).
    #[arg(long, default_value = "IV")]
    arch: String,
    /// Random frames (five sixths train).
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 3000)]
    samples: usize,
    /// Go on past the memory bound (an estimated 4 GiB of frames and their training copies).
    #[arg(long)]
    allow_large: bool,
    /// Epochs over the samples.
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 3)]
    epochs: usize,
    /// Worker threads for candle.
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 1)]
    threads: usize,
    /// `fast` (the default training step) or `candle` (candle's autograd).
    #[arg(long, default_value = "fast", value_parser = super::model::parse_train_backend)]
    backend: TrainBackend,
    /// Print one JSON object instead of a line of text.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    layout: LayoutArgs,
}

#[derive(Debug, clap::Args)]
struct AccuracyArgs {
    /// The model file to score.
    #[arg(long)]
    model: PathBuf,
    /// A dataset file (`tactile dataset`).
    #[arg(long)]
    data: PathBuf,
    /// Split (default: `trial_test`, whole trials held out, as `tactile eval`; `test` for a
    /// dataset without it).
    #[arg(long)]
    split: Option<String>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    layout: LayoutArgs,
}

#[derive(Debug, clap::Args)]
struct PlanArgs {
    /// The model file whose architecture to print.
    #[arg(long)]
    model: PathBuf,
    #[command(flatten)]
    layout: LayoutArgs,
}

#[derive(Debug, clap::Args)]
struct DaemonArgs {
    /// The bag to replay (default: a simulated one-trial bag of --steps messages at
    /// 100 Hz, made in a temporary folder).
    #[arg(long)]
    bag: Option<PathBuf>,
    /// Tactile messages of the simulated bag.
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, default_value_t = 3000)]
    steps: usize,
    /// Replay speed factors (1: recorded timing, 100 Hz for the simulated properties bag).
    #[arg(long, value_delimiter = ',', default_value = "1")]
    rates: Vec<f64>,
    /// The node's object model (default: the bundled ones).
    #[arg(long)]
    object_model: Option<PathBuf>,
    /// The node's properties model (default: the bundled ones).
    #[arg(long)]
    properties_model: Option<PathBuf>,
    /// The node's frame queue depth.
    #[arg(long, default_value_t = tactile_ros::config::DEFAULT_QUEUE_DEPTH)]
    queue_depth: usize,
    /// The node's model weights: f32 or bf16.
    #[arg(long, default_value = "f32", value_parser = super::run::parse_weights)]
    weights: tactile_ros::config::Weights,
    /// The node's `inference_priority` (SCHED_FIFO 1-99; 0: the normal scheduler).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=99))]
    inference_priority: u8,
    /// DDS domain (default: 150 + pid % 50).
    #[arg(long)]
    domain_id: Option<u16>,
    /// SROS2 enclave of the daemon and the replay; with ROS_SECURITY_ENABLE=true,
    /// ROS_SECURITY_KEYSTORE and ROS_SECURITY_STRATEGY (docs/security.md), this measures the
    /// secured daemon. The keystore's governance must name the domain (--domain-id).
    #[arg(long)]
    enclave: Option<String>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    layout: LayoutArgs,
}

fn parse_backend(s: &str) -> std::result::Result<Backend, String> {
    Backend::parse(s).ok_or_else(|| format!("{s:?}: expected fast, fast-bf16 or candle"))
}

pub fn run(args: Args) -> Result<ExitCode> {
    match args.what {
        None => suite(args.suite),
        Some(What::Daemon(a)) => daemon(a),
        Some(What::Latency(a)) => latency_cmd(a),
        Some(What::Predict(a)) => predict_cmd(a),
        Some(What::Train(a)) => train_cmd(a),
        Some(What::Plan(a)) => plan_cmd(a),
        Some(What::Accuracy(a)) => accuracy_cmd(a),
        Some(What::Decode(a)) => decode_cmd(a),
    }?;
    Ok(ExitCode::SUCCESS)
}

/// Prints `json` (on one line) or `text`.
fn print_one(json_out: bool, json: serde_json::Value, text: impl FnOnce() -> String) -> Result<()> {
    if json_out {
        outln!("{json}");
    } else {
        outln!("{}", text());
    }
    Ok(())
}

fn suite(args: SuiteArgs) -> Result<()> {
    set_threads(args.threads);
    let (layout, preset) = args.layout.load()?;
    let archs: Vec<Arch> = if args.archs.is_empty() {
        Arch::ALL.to_vec()
    } else {
        args.archs
            .iter()
            .map(|a| Arch::parse(a))
            .collect::<std::result::Result<_, _>>()?
    };
    let opts = SuiteOptions {
        quick: args.quick,
        archs,
        bag: args.bag,
        steps: args.steps,
    };
    let report = tactile_bench::suite::suite(&layout, &preset, &opts)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        out!("{}", tactile_bench::suite::suite_table(&report));
    }
    Ok(())
}

fn decode_cmd(a: DecodeArgs) -> Result<()> {
    let (layout, preset) = a.layout.load()?;
    let tmp = tempfile::tempdir()?;
    let bag = match &a.bag {
        Some(b) => b.clone(),
        None => decode::simulate_bag(
            &layout,
            &preset,
            tactile_dataset::Task::Object,
            a.steps,
            tmp.path(),
        )?,
    };
    let config = DriverConfig {
        calibration: tactile_driver::CalibrationConfig::new(a.calibration),
        response: a.response.load()?,
        ..DriverConfig::default()
    };
    let r = decode::decode_figures(&bag, &layout, &preset, config, a.rounds)?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        outln!("{}", decode::decode_text(&r));
    }
    Ok(())
}

fn train_cmd(args: TrainArgs) -> Result<()> {
    set_threads(args.threads);
    let (layout, _) = args.layout.load()?;
    let arch = Arch::parse(&args.arch)?;
    // An estimate: the random frames in f32 and the copies training makes of them (the
    // standardised samples and a batch), taken as three f32 copies of every sample.
    let bytes = (args.samples as u64)
        .saturating_mul(layout.len() as u64)
        .saturating_mul(3 * 4);
    const MAX_BYTES: u64 = 4 << 30;
    if bytes > MAX_BYTES && !args.allow_large {
        bail!(
            "--samples {} would take about {:.1} GiB of memory: past the bound of {} GiB; give \
             --allow-large to go on",
            args.samples,
            bytes as f64 / (1u64 << 30) as f64,
            MAX_BYTES >> 30
        );
    }
    let t = tactile_bench::train::train_figures(
        &layout,
        arch,
        args.samples,
        args.epochs,
        args.backend,
    )?;
    print_one(args.json, t.json(), || t.text())?;
    Ok(())
}

fn latency_cmd(args: LatencyArgs) -> Result<()> {
    set_threads(1);
    let (layout, _) = args.layout.load()?;
    let model = forward::load_model(&args.model, &layout, args.backend)?;
    let frames = match &args.frames {
        Some(p) => forward::read_f32(p, model.frame_len())?,
        None => random_frames(&layout, 64, 7),
    };
    if let Some(pair) = &args.pair {
        let other = forward::load_model(pair, &layout, args.backend)?;
        let p = forward::pair_latency(&model, &other, &frames, args.iters)?;
        print_one(args.json, p.json(), || p.text())?;
        return Ok(());
    }
    let l = forward::latency(model, &frames, args.backend, args.iters)?;
    print_one(args.json, l.json(), || l.text())?;
    Ok(())
}

fn predict_cmd(args: PredictArgs) -> Result<()> {
    set_threads(1);
    let (layout, _) = args.layout.load()?;
    tactile_core::output::Output::check(&args.out, &[&args.model, &args.frames])?;
    let model = forward::load_model(&args.model, &layout, args.backend)?;
    let frames = forward::read_f32(&args.frames, model.frame_len())?;
    forward::predict_to_file(&model, &frames, &args.out)?;
    Ok(())
}

fn accuracy_cmd(args: AccuracyArgs) -> Result<()> {
    let (layout, _) = args.layout.load()?;
    let data = Dataset::load(&args.data).with_context(|| format!("{}", args.data.display()))?;
    let model = forward::load_model(&args.model, &layout, Backend::Candle)?;
    super::check_task(&args.model, &model, &args.data, &data)?;
    let transfer = model.info.transfer_from.is_some();
    let (split, idx) = super::heldout_split(
        &data,
        &args.data,
        args.split.as_deref(),
        tactile_dataset::Protocol::Trial,
        transfer,
    )?;
    let a = Accuracy {
        backends: forward::accuracy_by_backend(model, &data, &idx)?,
        model: args.model,
        data: args.data,
        split,
        samples: idx.len(),
    };
    print_one(args.json, a.json(), || a.text())?;
    Ok(())
}

fn plan_cmd(args: PlanArgs) -> Result<()> {
    let (layout, _) = args.layout.load()?;
    let model = forward::load_model(&args.model, &layout, Backend::Candle)?;
    let plan = forward::plan_json(model.plan(), model.task());
    outln!("{}", serde_json::to_string_pretty(&plan)?);
    Ok(())
}

fn daemon(args: DaemonArgs) -> Result<()> {
    set_threads(1);
    let (layout, preset) = args.layout.load()?;
    let opts = DaemonOptions {
        bag: args.bag,
        steps: args.steps,
        object_model: args.object_model,
        properties_model: args.properties_model,
        queue_depth: args.queue_depth,
        weights: args.weights,
        inference_priority: args.inference_priority,
        domain_id: args.domain_id,
        layout: args.layout.layout,
        preset: args.layout.preset,
        enclave: args.enclave,
    };
    let bench = DaemonBench::prepare(&layout, &preset, opts)?;
    let mut results = Vec::new();
    for &rate in &args.rates {
        let r = bench.run(rate)?;
        if !args.json {
            outln!("{}", r.text());
        }
        results.push(r);
    }
    let (hwm, rss) = rss_kb();
    if args.json {
        let summary = bench.json(&results, (hwm, rss));
        outln!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        outln!("RSS: peak {hwm} kB, now {rss} kB");
    }
    Ok(())
}
