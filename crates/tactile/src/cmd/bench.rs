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
//! Wall-clock time is read here only to measure; nothing it reads changes a result.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use candle_core::Device;
use rand::{Rng, SeedableRng};
use serde_json::{json, Value};
use tactile_bag::Bag;
use tactile_dataset::{Dataset, Provenance, Task};
use tactile_driver::{Driver, DriverConfig, HandFrame};
use tactile_layout::Layout;
use tactile_model::{
    train, Arch, Backend, Model, NetConfig, Plan, TrainBackend, TrainOptions, TrainSpec,
};
use tactile_ros::node::{self, NodeStatus};
use tactile_ros::{DdsOptions, NodeConfig, Shutdown};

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
    #[arg(long, default_value_t = 30000)]
    steps: usize,
    /// Rounds of each measurement; the figures are medians.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    #[arg(long)]
    json: bool,
    /// The driver's taxel calibration: `raw` (default, the layout's) or `tare` (what the
    /// bundled models' daemon runs: the quiet window, contact check and offset per frame).
    #[arg(long, default_value = "raw", value_parser = super::parse_calibration)]
    calibration: tactile_driver::CalibrationMode,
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
    #[arg(long, default_value_t = 30000)]
    steps: usize,
    /// Worker threads for candle (sets RAYON_NUM_THREADS when it is not set).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    #[command(flatten)]
    layout: LayoutArgs,
}

#[derive(Debug, clap::Args)]
struct LatencyArgs {
    #[arg(long)]
    model: PathBuf,
    /// fast, fast-bf16 or candle.
    #[arg(long, default_value = "fast", value_parser = parse_backend)]
    backend: Backend,
    #[arg(long, default_value_t = 5000)]
    iters: usize,
    /// Frames to cycle through: raw little-endian f32 (default: 64 random frames).
    #[arg(long)]
    frames: Option<PathBuf>,
    /// A second model (the daemon's pair, e.g. the properties model): also time both
    /// forwards one after the other against `Model::predict_pair_into` (one convolution
    /// pass when the two share it), interleaved.
    #[arg(long)]
    pair: Option<PathBuf>,
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    layout: LayoutArgs,
}

#[derive(Debug, clap::Args)]
struct PredictArgs {
    #[arg(long)]
    model: PathBuf,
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
    #[arg(long, default_value = "IV")]
    arch: String,
    /// Random frames (five sixths train).
    #[arg(long, default_value_t = 3000)]
    samples: usize,
    #[arg(long, default_value_t = 3)]
    epochs: usize,
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// `fast` (the default training step) or `candle` (candle's autograd).
    #[arg(long, default_value = "fast", value_parser = super::model::parse_train_backend)]
    backend: TrainBackend,
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    layout: LayoutArgs,
}

#[derive(Debug, clap::Args)]
struct AccuracyArgs {
    #[arg(long)]
    model: PathBuf,
    /// A dataset file (`tactile dataset`).
    #[arg(long)]
    data: PathBuf,
    /// Split (default: `trial_test`, whole trials held out, as `tactile eval`; `test` for a
    /// dataset without it).
    #[arg(long)]
    split: Option<String>,
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    layout: LayoutArgs,
}

#[derive(Debug, clap::Args)]
struct PlanArgs {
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
    #[arg(long, default_value_t = 3000)]
    steps: usize,
    /// Replay speed factors (1: recorded timing, 100 Hz for the simulated properties bag).
    #[arg(long, value_delimiter = ',', default_value = "1")]
    rates: Vec<f64>,
    #[arg(long)]
    object_model: Option<PathBuf>,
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
    }
}

/// candle reads `RAYON_NUM_THREADS` on every matmul; set it before any work starts.
fn set_threads(threads: usize) {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // Called at the start of the command, before this process starts any other thread
        // (`set_var` races with threads reading the environment).
        std::env::set_var("RAYON_NUM_THREADS", threads.max(1).to_string());
    }
}

fn allocations() -> u64 {
    crate::GLOBAL.allocations()
}

/// Peak and current resident set of this process, kB (Linux; 0 elsewhere).
fn rss_kb() -> (u64, u64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    (field("VmHWM:"), field("VmRSS:"))
}

fn random_frames(layout: &Layout, count: usize, seed: u64) -> Vec<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..count * layout.len())
        .map(|_| rng.random::<f32>() * 0.6)
        .collect()
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    percentile(v, 0.5)
}

/// Appends the per-call latencies (µs) of `f` over `iters` calls after `warmup` calls to
/// `us`; returns the heap allocations made by those `iters` calls (`us` has room reserved
/// first, so its pushes allocate nothing).
fn time_calls(
    warmup: usize,
    iters: usize,
    us: &mut Vec<f64>,
    mut f: impl FnMut(usize) -> Result<()>,
) -> Result<u64> {
    for i in 0..warmup {
        f(i)?;
    }
    us.reserve(iters);
    let before = allocations();
    for i in 0..iters {
        let t = Instant::now();
        f(i)?;
        us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    Ok(allocations() - before)
}

#[derive(Debug, Clone, serde::Serialize)]
struct LatencyFigures {
    p50_us: f64,
    p99_us: f64,
    mean_us: f64,
    calls: usize,
}

impl LatencyFigures {
    fn of(mut us: Vec<f64>) -> LatencyFigures {
        us.sort_by(f64::total_cmp);
        LatencyFigures {
            p50_us: percentile(&us, 0.5),
            p99_us: percentile(&us, 0.99),
            mean_us: us.iter().sum::<f64>() / us.len().max(1) as f64,
            calls: us.len(),
        }
    }
}

/// A backend, its batch-1 latency and its heap allocations per call.
type BackendLatency = (Backend, LatencyFigures, f64);

/// Batch-1 latency of each backend of `model`, interleaved in rounds so that a noisy
/// neighbour hits them alike; and the forward's heap allocations per call.
fn latency_by_backend(
    model: Model,
    frames: &[f32],
    backends: &[Backend],
    iters: usize,
) -> Result<(Model, Vec<BackendLatency>)> {
    let n = model.frame_len();
    let count = frames.len() / n;
    let mut models: Vec<(Backend, Model)> = Vec::new();
    let mut base = Some(model);
    for &b in backends {
        let m = match base.take() {
            Some(m) => m.with_backend(b)?,
            None => {
                let first = &models[0].1;
                Model::from_tensors(
                    first.info.clone(),
                    first.plan().clone(),
                    first.tensors().clone(),
                    &Device::Cpu,
                )?
                .with_backend(b)?
            }
        };
        models.push((b, m));
    }
    let rounds = 10;
    let per_round = iters.div_ceil(rounds).max(1);
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); models.len()];
    let mut allocs: Vec<(u64, u64)> = vec![(0, 0); models.len()];
    let mut probs = vec![0.0f32; models[0].1.labels().len()];
    for round in 0..rounds {
        for (i, (b, m)) in models.iter().enumerate() {
            let warm = if round == 0 { 100 } else { 10 };
            let allocated = time_calls(warm, per_round, &mut samples[i], |k| {
                let f = &frames[(k % count) * n..(k % count + 1) * n];
                if *b == Backend::Candle {
                    m.predict(f)?;
                } else {
                    m.predict_into(f, &mut probs)?;
                }
                Ok(())
            })?;
            allocs[i].0 += allocated;
            allocs[i].1 += per_round as u64;
        }
    }
    let mut out = Vec::new();
    for (i, (b, _)) in models.iter().enumerate() {
        let per_call = allocs[i].0 as f64 / allocs[i].1.max(1) as f64;
        out.push((
            *b,
            LatencyFigures::of(std::mem::take(&mut samples[i])),
            per_call,
        ));
    }
    let model = models.swap_remove(0).1;
    Ok((model, out))
}

fn suite(args: SuiteArgs) -> Result<ExitCode> {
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
    let iters = if args.quick { 1000 } else { 5000 };
    let frames = random_frames(&layout, 64, 7);
    let labels: Vec<String> = (0..20).map(|i| format!("o{i}")).collect();
    let mut report = serde_json::Map::new();
    report.insert(
        "machine".into(),
        json!({
            "cpus": std::thread::available_parallelism().map_or(1, |n| n.get()),
            "candle_threads": candle_core::utils::get_num_threads(),
            "kernel": tactile_model::fast::Kernel::detect().as_str(),
        }),
    );

    // Batch-1 latency per architecture and backend.
    let mut forward = Vec::new();
    let mut iv_model = None;
    for &arch in &archs {
        let config = NetConfig {
            standardize: true,
            ..NetConfig::new(arch, labels.len())
        };
        let m = Model::new_random(
            &layout,
            config,
            Task::Object,
            labels.clone(),
            1,
            &Device::Cpu,
        )?;
        let (m, figures) = latency_by_backend(m, &frames, &Backend::ALL, iters)?;
        let mut row = serde_json::Map::new();
        row.insert("arch".into(), json!(arch.name()));
        row.insert("params".into(), json!(m.plan().param_count()));
        for (b, f, allocs) in figures {
            row.insert(
                b.as_str().into(),
                json!({"p50_us": f.p50_us, "p99_us": f.p99_us, "mean_us": f.mean_us,
                       "allocations_per_call": allocs}),
            );
        }
        forward.push(Value::Object(row));
        if arch == Arch::IV {
            iv_model = Some(m);
        }
    }
    report.insert("batch1".into(), Value::Array(forward));

    // Batch-100 throughput, architecture IV.
    let m = match iv_model {
        Some(m) => m,
        None => Model::new_random(
            &layout,
            NetConfig::new(Arch::IV, labels.len()),
            Task::Object,
            labels.clone(),
            1,
            &Device::Cpu,
        )?,
    };
    let batch_frames = random_frames(&layout, 100, 9);
    let mut batch100 = serde_json::Map::new();
    let repeats = if args.quick { 10 } else { 40 };
    let mut m = Some(m);
    for b in [Backend::Fast, Backend::FastBf16, Backend::Candle] {
        let model = m.take().context("model")?.with_backend(b)?;
        model.predict_batch(&batch_frames)?;
        let t = Instant::now();
        for _ in 0..repeats {
            model.predict_batch(&batch_frames)?;
        }
        let fps = (repeats * 100) as f64 / t.elapsed().as_secs_f64();
        batch100.insert(b.as_str().into(), json!({"frames_per_s": fps}));
        m = Some(model);
    }
    report.insert("batch100_iv".into(), Value::Object(batch100));

    // Decode and pairing.
    let tmp = tempfile::tempdir()?;
    let bag = match &args.bag {
        Some(b) => b.clone(),
        None => simulate_bag(&layout, &preset, Task::Object, args.steps, tmp.path())?,
    };
    report.insert(
        "decode".into(),
        decode_figures(&bag, &layout, &preset, DriverConfig::default(), 3)?,
    );

    // Training.
    let (samples, epochs) = if args.quick { (1200, 2) } else { (3000, 3) };
    for (key, backend) in [
        ("train_iv", TrainBackend::Fast),
        ("train_iv_candle", TrainBackend::Candle),
    ] {
        let sps = train_samples_per_s(&layout, Arch::IV, samples, epochs, backend)?;
        report.insert(
            key.into(),
            json!({"samples": samples, "epochs": epochs, "batch": 100, "backend": backend.as_str(),
                   "samples_per_s": sps.clone(), "samples_per_s_median": median(&mut sps.clone())}),
        );
    }
    let (hwm, rss) = rss_kb();
    report.insert("rss_kb".into(), json!({"peak": hwm, "now": rss}));

    let report = Value::Object(report);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", suite_table(&report));
    }
    Ok(ExitCode::SUCCESS)
}

fn suite_table(r: &Value) -> String {
    let mut s = String::new();
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    s.push_str(&format!(
        "tactile bench: {} CPUs, candle threads {}, kernel {}\n",
        r["machine"]["cpus"], r["machine"]["candle_threads"], r["machine"]["kernel"]
    ));
    s.push_str("batch-1 forward, one thread (us): p50 / p99, allocations per call\n");
    s.push_str(&format!(
        "  {:<5} {:>8}  {:>22} {:>22} {:>22}  {:>7}\n",
        "arch", "params", "fast", "fast-bf16", "candle", "speedup"
    ));
    for row in r["batch1"].as_array().into_iter().flatten() {
        let cell = |b: &str| {
            format!(
                "{:.1} / {:.1}, {:.0}",
                f(&row[b]["p50_us"]),
                f(&row[b]["p99_us"]),
                f(&row[b]["allocations_per_call"])
            )
        };
        s.push_str(&format!(
            "  {:<5} {:>8}  {:>22} {:>22} {:>22}  {:>6.1}x\n",
            row["arch"].as_str().unwrap_or("?"),
            row["params"],
            cell("fast"),
            cell("fast-bf16"),
            cell("candle"),
            f(&row["candle"]["p50_us"]) / f(&row["fast"]["p50_us"])
        ));
    }
    let b = &r["batch100_iv"];
    s.push_str(&format!(
        "batch 100, architecture IV (frames/s): fast {:.0}, fast-bf16 {:.0}, candle {:.0}\n",
        f(&b["fast"]["frames_per_s"]),
        f(&b["fast-bf16"]["frames_per_s"]),
        f(&b["candle"]["frames_per_s"])
    ));
    s.push_str(&format!(
        "decode + pairing: {:.0} frames/s from the bag file, {:.0} from memory ({} frames, median of 3)\n",
        f(&r["decode"]["frames_per_s_median"]),
        f(&r["decode"]["in_memory_frames_per_s_median"]),
        r["decode"]["frames"]
    ));
    s.push_str(&format!(
        "training, architecture IV, batch 100: {:.0} samples/s, candle's autograd {:.0} (median over epochs)\n",
        f(&r["train_iv"]["samples_per_s_median"]),
        f(&r["train_iv_candle"]["samples_per_s_median"])
    ));
    s.push_str(&format!(
        "RSS: peak {} kB, now {} kB\n",
        r["rss_kb"]["peak"], r["rss_kb"]["now"]
    ));
    s
}

/// A one-trial bag of `steps` tactile messages in `dir`.
fn simulate_bag(
    layout: &Arc<Layout>,
    preset: &tactile_layout::Preset,
    task: Task,
    steps: usize,
    dir: &Path,
) -> Result<PathBuf> {
    let out = dir.join("sim");
    let mut opts = tactile_sim::SimOptions::new(task, layout.clone(), preset.clone());
    opts.trials_per_object = Some(1);
    opts.objects = Some(vec![match task {
        Task::Object => "baseball".to_string(),
        Task::Properties => tactile_sim::object_names(task)
            .first()
            .map(|s| s.to_string())
            .context("the simulator has no properties objects")?,
    }]);
    opts.steps = Some(steps);
    tactile_sim::simulate(&out, &opts, &|_, _| {})?;
    let bag = std::fs::read_dir(&out)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.is_dir() || p.extension().is_some_and(|e| e == "mcap"))
        .context("the simulator wrote no bag")?;
    Ok(bag)
}

/// Decode plus pairing of `bag`, median of `rounds`: from the file (the loop of
/// `tactile frames --count-only`: bag reading and decompression included) and from the
/// messages held in memory (the driver alone, as the daemon runs it per DDS sample), with
/// the heap allocations per frame of the in-memory loop (each round runs a fresh driver, so
/// they include its first messages sizing its buffers: a few dozen per round).
fn decode_figures(
    bag: &Path,
    layout: &Arc<Layout>,
    preset: &tactile_layout::Preset,
    config: DriverConfig,
    rounds: usize,
) -> Result<Value> {
    let mut from_file = Vec::new();
    let mut frames_made = 0;
    for _ in 0..rounds.max(1) {
        let (n, secs) = decode_count(bag, layout, preset, &config)?;
        frames_made = n;
        from_file.push(n as f64 / secs);
    }
    let messages = bag_messages(bag, preset)?;
    let mut in_memory = Vec::new();
    let mut allocs_per_frame = 0.0;
    // One untimed round first: the driver's buffers grow to the messages' sizes.
    decode_messages(&messages, layout, preset, &config)?;
    for _ in 0..rounds.max(1) {
        let (n, secs, allocs) = decode_messages(&messages, layout, preset, &config)?;
        in_memory.push(n as f64 / secs);
        allocs_per_frame = allocs as f64 / n.max(1) as f64;
    }
    let joints = messages.iter().filter(|m| !m.0).count();
    Ok(json!({
        "bag": bag.display().to_string(),
        "frames": frames_made,
        "tactile_messages": messages.len() - joints,
        "joint_messages": joints,
        "rounds": rounds.max(1),
        "calibration": config.calibration.mode.as_str(),
        "frames_per_s_median": median(&mut from_file),
        "in_memory_frames_per_s_median": median(&mut in_memory),
        "in_memory_allocations_per_frame": allocs_per_frame,
    }))
}

/// `bag` opened, its tactile topic's index, and the topics the driver reads (tactile, then
/// joints if the bag has them).
fn open_inputs(bag: &Path, preset: &tactile_layout::Preset) -> Result<(Bag, usize, Vec<usize>)> {
    let b = Bag::open(bag).with_context(|| format!("bag {}", bag.display()))?;
    let tactile = b
        .topic_index(&preset.tactile_topic)
        .with_context(|| format!("bag {} has no {}", bag.display(), preset.tactile_topic))?;
    let joints = b.topic_index(&preset.joint_topic);
    let wanted = std::iter::once(tactile).chain(joints).collect();
    Ok((b, tactile, wanted))
}

/// The tactile (`true`) and joint messages of `bag` in log order: (tactile?, log time, CDR).
fn bag_messages(bag: &Path, preset: &tactile_layout::Preset) -> Result<Vec<(bool, u64, Vec<u8>)>> {
    let (b, tactile, wanted) = open_inputs(bag, preset)?;
    let mut out = Vec::new();
    for msg in b.messages_filtered(&wanted)? {
        let msg = msg?;
        out.push((msg.topic == tactile, msg.log_time_ns, msg.data));
    }
    Ok(out)
}

/// Frames made from messages in memory, the seconds it took and the heap allocations made.
fn decode_messages(
    messages: &[(bool, u64, Vec<u8>)],
    layout: &Arc<Layout>,
    preset: &tactile_layout::Preset,
    config: &DriverConfig,
) -> Result<(u64, f64, u64)> {
    let mut driver = Driver::new(layout.clone(), preset, config.clone())?;
    let mut frame = HandFrame::zeros(layout);
    let before = allocations();
    let t = Instant::now();
    for (tactile, stamp, data) in messages {
        if *tactile {
            let _ = driver.on_tactile_into(*stamp, data, &mut frame);
        } else {
            let _ = driver.on_joint_state(*stamp, data);
        }
    }
    let secs = t.elapsed().as_secs_f64();
    Ok((driver.stats().frames, secs, allocations() - before))
}

fn decode_cmd(a: DecodeArgs) -> Result<ExitCode> {
    let (layout, preset) = a.layout.load()?;
    let tmp = tempfile::tempdir()?;
    let bag = match &a.bag {
        Some(b) => b.clone(),
        None => simulate_bag(&layout, &preset, Task::Object, a.steps, tmp.path())?,
    };
    let config = DriverConfig {
        calibration: tactile_driver::CalibrationConfig::new(a.calibration),
        ..DriverConfig::default()
    };
    let r = decode_figures(&bag, &layout, &preset, config, a.rounds)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!(
            "decode + pairing of {} ({} frames from {} tactile and {} joint messages), median of {}:\n\
             \x20 from the bag file: {:.0} frames/s\n\
             \x20 from memory:       {:.0} frames/s, {:.2} allocations per frame",
            r["bag"].as_str().unwrap_or(""),
            r["frames"],
            r["tactile_messages"],
            r["joint_messages"],
            r["rounds"],
            r["frames_per_s_median"].as_f64().unwrap_or(0.0),
            r["in_memory_frames_per_s_median"].as_f64().unwrap_or(0.0),
            r["in_memory_allocations_per_frame"].as_f64().unwrap_or(0.0),
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Frames made from `bag` and the seconds it took: the loop of `tactile frames --count-only`.
fn decode_count(
    bag: &Path,
    layout: &Arc<Layout>,
    preset: &tactile_layout::Preset,
    config: &DriverConfig,
) -> Result<(u64, f64)> {
    let (b, tactile, wanted) = open_inputs(bag, preset)?;
    let b = Arc::new(b);
    let mut driver = Driver::new(layout.clone(), preset, config.clone())?;
    let mut frame = HandFrame::zeros(layout);
    let t = Instant::now();
    let mut messages = b.read_ahead(Some(&wanted))?;
    while let Some(msg) = messages.next_message() {
        let msg = msg?;
        if msg.topic == tactile {
            let _ = driver.on_tactile_into(msg.log_time_ns, msg.data, &mut frame);
        } else {
            let _ = driver.on_joint_state(msg.log_time_ns, msg.data);
        }
    }
    Ok((driver.stats().frames, t.elapsed().as_secs_f64()))
}

/// Samples/s of each epoch of training `arch` (object task, 20 classes) on random frames.
fn train_samples_per_s(
    layout: &Layout,
    arch: Arch,
    n: usize,
    epochs: usize,
    backend: TrainBackend,
) -> Result<Vec<f64>> {
    let frames = random_frames(layout, n, 1);
    let mut splits = std::collections::BTreeMap::new();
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

fn train_cmd(args: TrainArgs) -> Result<ExitCode> {
    set_threads(args.threads);
    let (layout, _) = args.layout.load()?;
    let arch = Arch::parse(&args.arch)?;
    let mut sps = train_samples_per_s(&layout, arch, args.samples, args.epochs, args.backend)?;
    let med = median(&mut sps.clone());
    if args.json {
        println!(
            "{}",
            json!({"arch": arch.name(), "samples": args.samples, "batch": 100,
                   "backend": args.backend.as_str(),
                   "threads": candle_core::utils::get_num_threads(),
                   "samples_per_s": sps, "samples_per_s_median": med})
        );
    } else {
        sps.sort_by(f64::total_cmp);
        println!(
            "train {arch} ({}): {med:.0} samples/s (median over {} epochs)",
            args.backend,
            sps.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn load_model(path: &Path, layout: &Layout, backend: Backend) -> Result<Model> {
    Model::load(path, layout)
        .with_context(|| format!("model {}", path.display()))?
        .with_backend(backend)
        .map_err(Into::into)
}

fn read_f32(path: &Path, frame_len: usize) -> Result<Vec<f32>> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .with_context(|| format!("frames {}", path.display()))?;
    if bytes.is_empty() || bytes.len() % (4 * frame_len) != 0 {
        bail!(
            "{}: {} bytes is not a whole number of {frame_len}-value f32 frames",
            path.display(),
            bytes.len()
        );
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

fn latency_cmd(args: LatencyArgs) -> Result<ExitCode> {
    set_threads(1);
    let (layout, _) = args.layout.load()?;
    let model = load_model(&args.model, &layout, args.backend)?;
    let frames = match &args.frames {
        Some(p) => read_f32(p, model.frame_len())?,
        None => random_frames(&layout, 64, 7),
    };
    if let Some(pair) = &args.pair {
        let other = load_model(pair, &layout, args.backend)?;
        return pair_latency(&model, &other, &frames, args.iters, args.json);
    }
    let (_, figures) = latency_by_backend(model, &frames, &[args.backend], args.iters)?;
    let (b, f, allocs) = &figures[0];
    if args.json {
        println!(
            "{}",
            json!({"backend": b.as_str(), "p50_us": f.p50_us, "p99_us": f.p99_us,
                   "mean_us": f.mean_us, "calls": f.calls, "allocations_per_call": allocs})
        );
    } else {
        println!(
            "{b}: p50 {:.1} us, p99 {:.1} us, mean {:.1} us over {} calls; {allocs:.2} allocations per call",
            f.p50_us, f.p99_us, f.mean_us, f.calls
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Both models of a pair per frame: two `predict_into` calls against one
/// `predict_pair_into`, in 10 interleaved rounds.
fn pair_latency(
    a: &Model,
    b: &Model,
    frames: &[f32],
    iters: usize,
    json_out: bool,
) -> Result<ExitCode> {
    let n = a.frame_len();
    let count = frames.len() / n;
    let (mut pa, mut pb) = (
        vec![0.0f32; a.labels().len()],
        vec![0.0f32; b.labels().len()],
    );
    let (mut separate, mut shared) = (Vec::new(), Vec::new());
    let per_round = iters.div_ceil(10).max(1);
    for round in 0..10 {
        let warm = if round == 0 { 100 } else { 10 };
        time_calls(warm, per_round, &mut separate, |k| {
            let f = &frames[(k % count) * n..(k % count + 1) * n];
            a.predict_into(f, &mut pa)?;
            b.predict_into(f, &mut pb)?;
            Ok(())
        })?;
        time_calls(warm, per_round, &mut shared, |k| {
            let f = &frames[(k % count) * n..(k % count + 1) * n];
            a.predict_pair_into(b, f, &mut pa, &mut pb)?;
            Ok(())
        })?;
    }
    let shares = a.fast_net().shares_features(b.fast_net());
    let (s, p) = (LatencyFigures::of(separate), LatencyFigures::of(shared));
    if json_out {
        println!(
            "{}",
            json!({"shares_features": shares,
                   "separate": {"p50_us": s.p50_us, "p99_us": s.p99_us},
                   "pair": {"p50_us": p.p50_us, "p99_us": p.p99_us}})
        );
    } else {
        println!(
            "both models per frame (shares features: {shares}): separate p50 {:.1} us p99 {:.1} us; \
             predict_pair_into p50 {:.1} us p99 {:.1} us",
            s.p50_us, s.p99_us, p.p50_us, p.p99_us
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn predict_cmd(args: PredictArgs) -> Result<ExitCode> {
    set_threads(1);
    let (layout, _) = args.layout.load()?;
    let model = load_model(&args.model, &layout, args.backend)?;
    let frames = read_f32(&args.frames, model.frame_len())?;
    let probs = model.predict_batch(&frames)?;
    let mut out = std::io::BufWriter::new(
        std::fs::File::create(&args.out).with_context(|| format!("{}", args.out.display()))?,
    );
    for p in probs.iter().flatten() {
        out.write_all(&p.to_le_bytes())?;
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

fn accuracy_cmd(args: AccuracyArgs) -> Result<ExitCode> {
    let (layout, _) = args.layout.load()?;
    let data = Dataset::load(&args.data).with_context(|| format!("{}", args.data.display()))?;
    let mut model = Some(load_model(&args.model, &layout, Backend::Candle)?);
    let transfer = model
        .as_ref()
        .is_some_and(|m| m.info.transfer_from.is_some());
    let (split, idx) = super::heldout_split(
        &data,
        &args.data,
        args.split.as_deref(),
        tactile_dataset::Protocol::Trial,
        transfer,
    )?;
    let mut rows = Vec::new();
    let mut candle_acc = None;
    for b in [Backend::Candle, Backend::Fast, Backend::FastBf16] {
        let m = model.take().context("model")?.with_backend(b)?;
        let e = tactile_model::evaluate(&m, &data, &idx, 1)?;
        let acc = e.accuracy_percent();
        let base = *candle_acc.get_or_insert(acc);
        rows.push(json!({"backend": b.as_str(), "accuracy_percent": acc,
                         "delta_points": acc - base}));
        model = Some(m);
    }
    if args.json {
        println!(
            "{}",
            json!({"model": args.model.display().to_string(), "data": args.data.display().to_string(),
                   "split": split, "samples": idx.len(), "backends": rows})
        );
    } else {
        println!(
            "{} on {} ({split}, {} samples):",
            args.model.display(),
            args.data.display(),
            idx.len()
        );
        for r in &rows {
            println!(
                "  {:<10} accuracy {:.3} %  ({:+.3} points against candle)",
                r["backend"].as_str().unwrap_or("?"),
                r["accuracy_percent"].as_f64().unwrap_or(f64::NAN),
                r["delta_points"].as_f64().unwrap_or(f64::NAN)
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn plan_json(plan: &Plan, task: Task) -> Value {
    let convs: Vec<Value> = plan
        .convs
        .iter()
        .map(|c| {
            json!({
                "prefix": c.prefix(),
                "in_channels": c.in_channels,
                "out_channels": c.out_channels,
                "regions": c.regions.iter().map(|r| json!({
                    "name": r.name, "in_h": r.in_h, "in_w": r.in_w, "fh": r.fh, "fw": r.fw,
                    "out_h": r.out_h, "out_w": r.out_w,
                    "cells": r.cells.iter().map(|c| match c {
                        Some((s, y, x)) => json!([s, y, x]),
                        None => Value::Null,
                    }).collect::<Vec<_>>(),
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    json!({
        "arch": plan.config.arch.name(),
        "task": task.as_str(),
        "output": if task == Task::Object { "softmax" } else { "sigmoid" },
        "standardize": plan.config.standardize,
        "frame_len": plan.frame_len,
        "map_len": plan.map_len,
        "plane_len": plan.plane_len,
        "map_cols": plan.map_cols,
        "map_channels": plan.map_channels,
        "input": plan.input.iter().map(|p| json!({"name": p.name, "row": p.row, "col": p.col,
            "rows": p.rows, "cols": p.cols})).collect::<Vec<_>>(),
        "convs": convs,
        "fc1": plan.config.fc1,
        "fc1_in": plan.fc1_in(),
        "outputs": plan.config.outputs,
    })
}

fn plan_cmd(args: PlanArgs) -> Result<ExitCode> {
    let (layout, _) = args.layout.load()?;
    let model = load_model(&args.model, &layout, Backend::Candle)?;
    println!(
        "{}",
        serde_json::to_string_pretty(&plan_json(model.plan(), model.task()))?
    );
    Ok(ExitCode::SUCCESS)
}

// ---------------------------------------------------------------------------------------
// The daemon

#[derive(Debug, Clone, serde::Serialize)]
struct DaemonFigures {
    rate_factor: f64,
    input_hz: f64,
    tactile_sent: u64,
    tactile_received: u64,
    frames: u64,
    published: u64,
    /// Frames made but not published, plus tactile messages sent but never received.
    dropped: u64,
    dropped_by_reason: std::collections::BTreeMap<String, u64>,
    latency_p50_ms: f64,
    latency_p99_ms: f64,
    latency_max_ms: f64,
    /// Whole-process heap allocations per published frame between the 200th published
    /// frame and the end of the replay.
    allocations_per_frame: f64,
    replay_seconds: f64,
}

fn daemon(args: DaemonArgs) -> Result<ExitCode> {
    set_threads(1);
    let (layout, preset) = args.layout.load()?;
    let tmp = tempfile::tempdir()?;
    let bag = match &args.bag {
        Some(b) => b.clone(),
        None => simulate_bag(&layout, &preset, Task::Properties, args.steps, tmp.path())?,
    };
    let domain = args
        .domain_id
        .unwrap_or(150 + (std::process::id() % 50) as u16);
    let exe = std::env::current_exe().context("this executable")?;
    let rt = super::run::runtime()?;
    let mut results = Vec::new();
    for &rate in &args.rates {
        if !(rate.is_finite() && rate > 0.0) {
            bail!("--rates: {rate} is not a positive speed factor");
        }
        let r = rt.block_on(daemon_once(&args, &bag, rate, domain, &exe))?;
        if !args.json {
            println!(
                "rate x{:<5} input {:>7.0} Hz: sent {} received {} published {} dropped {}; \
                 receive-to-publish p50 {:.3} ms p99 {:.3} ms max {:.3} ms; {:.1} allocations/frame",
                r.rate_factor,
                r.input_hz,
                r.tactile_sent,
                r.tactile_received,
                r.published,
                if r.dropped_by_reason.is_empty() {
                    r.dropped.to_string()
                } else {
                    format!("{} {:?}", r.dropped, r.dropped_by_reason)
                },
                r.latency_p50_ms,
                r.latency_p99_ms,
                r.latency_max_ms,
                r.allocations_per_frame
            );
        }
        results.push(r);
    }
    let (hwm, rss) = rss_kb();
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({"bag": bag.display().to_string(),
                "queue_depth": args.queue_depth, "weights": args.weights.as_str(),
                "inference_priority": args.inference_priority,
                "runs": results, "rss_kb": {"peak": hwm, "now": rss}}))?
        );
    } else {
        println!("RSS: peak {hwm} kB, now {rss} kB");
    }
    Ok(ExitCode::SUCCESS)
}

async fn daemon_once(
    args: &DaemonArgs,
    bag: &Path,
    rate: f64,
    domain: u16,
    exe: &Path,
) -> Result<DaemonFigures> {
    let dds = DdsOptions::loopback(Some(domain));
    let mut config = NodeConfig {
        object_model: args.object_model.clone(),
        properties_model: args.properties_model.clone(),
        dds: dds.clone(),
        queue_depth: args.queue_depth,
        weights: args.weights,
        inference_priority: args.inference_priority,
        layout: args.layout.layout.clone(),
        preset: args.layout.preset.clone(),
        ..NodeConfig::default()
    };
    config.qos.depth = 50;
    let stop = Shutdown::new();
    let status = Arc::new(NodeStatus::default());
    let node_task = tokio::spawn(node::run(config, stop.clone(), status.clone()));
    let mut child = Command::new(exe)
        .args(["replay"])
        .arg(bag)
        .args([
            "--rate",
            &rate.to_string(),
            "--wait-for-subscribers",
            "2",
            "--json",
        ])
        .args([
            "--domain-id",
            &domain.to_string(),
            "--interface",
            "loopback",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("tactile replay")?;
    let mut first: Option<(u64, u64)> = None;
    let mut last = (0u64, 0u64);
    let exit = loop {
        if node_task.is_finished() {
            let _ = child.kill();
            let _ = child.wait();
            return match node_task.await {
                Ok(Err(e)) => Err(e.into()),
                _ => bail!("the node stopped early"),
            };
        }
        if let Some(s) = child.try_wait()? {
            break s;
        }
        let published = status.published.load(Ordering::SeqCst);
        let allocs = allocations();
        if first.is_none() && published >= 200 {
            first = Some((published, allocs));
        }
        last = (published, allocs);
        tokio::time::sleep(Duration::from_millis(2)).await;
    };
    let mut out = String::new();
    if let Some(mut s) = child.stdout.take() {
        s.read_to_string(&mut out)?;
    }
    if !exit.success() {
        stop.trigger();
        let _ = node_task.await;
        bail!("tactile replay failed ({exit})");
    }
    let replay: Value = serde_json::from_str(out.trim()).context("tactile replay --json output")?;
    // Drain: until nothing new is published for 300 ms.
    let mut n = status.published.load(Ordering::SeqCst);
    let mut quiet = Instant::now();
    while quiet.elapsed() < Duration::from_millis(300) {
        tokio::time::sleep(Duration::from_millis(20)).await;
        let now = status.published.load(Ordering::SeqCst);
        if now != n {
            n = now;
            quiet = Instant::now();
        }
    }
    stop.trigger();
    let report = node_task
        .await
        .map_err(|e| anyhow::anyhow!("node task: {e}"))??;
    let sent = replay["per_topic"]
        .as_object()
        .and_then(|t| {
            t.iter()
                .find(|(k, _)| k.contains("xServTopic"))
                .and_then(|(_, v)| v.as_u64())
        })
        .unwrap_or(0);
    let wall = replay["wall_seconds"].as_f64().unwrap_or(0.0);
    let allocations_per_frame = match first {
        Some((p0, a0)) if last.0 > p0 => (last.1 - a0) as f64 / (last.0 - p0) as f64,
        _ => f64::NAN,
    };
    let dropped_made: u64 = report.dropped.values().sum();
    let ms = |ns: u64| ns as f64 / 1e6;
    Ok(DaemonFigures {
        rate_factor: rate,
        input_hz: if wall > 0.0 { sent as f64 / wall } else { 0.0 },
        tactile_sent: sent,
        tactile_received: report.tactile_messages,
        frames: report.frames,
        published: report.published,
        dropped: sent.saturating_sub(report.tactile_messages) + dropped_made,
        dropped_by_reason: report.dropped.clone(),
        latency_p50_ms: ms(report.latency.p50_ns),
        latency_p99_ms: ms(report.latency.p99_ns),
        latency_max_ms: ms(report.latency.max_ns),
        allocations_per_frame,
        replay_seconds: wall,
    })
}
