//! `tactile bench`: the suite in one process, as one JSON object or a table.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use candle_core::Device;
use serde_json::{json, Map, Value};
use tactile_dataset::Task;
use tactile_driver::DriverConfig;
use tactile_layout::{Layout, Preset};
use tactile_model::{Arch, Backend, Model, NetConfig, TrainBackend};

use crate::decode::{decode_figures, simulate_bag};
use crate::forward::latency_by_backend;
use crate::stats::{median, random_frames, rss_kb};
use crate::train::train_samples_per_s;
use crate::Result;

/// What the suite measures.
#[derive(Debug, Clone)]
pub struct SuiteOptions {
    /// Fewer iterations (a rough run in about 30 s).
    pub quick: bool,
    /// Architectures for the batch-1 latency.
    pub archs: Vec<Arch>,
    /// A bag for the decode rate (`None`: a simulated one-trial bag in a temporary folder).
    pub bag: Option<PathBuf>,
    /// Tactile messages of the simulated bag.
    pub steps: usize,
}

/// The suite's figures: `machine`, `batch1`, `batch100_iv`, `decode`, `train_iv`,
/// `train_iv_candle` and `rss_kb`.
pub fn suite(layout: &Arc<Layout>, preset: &Preset, opts: &SuiteOptions) -> Result<Value> {
    let labels: Vec<String> = (0..20).map(|i| format!("o{i}")).collect();
    let mut report = Map::new();
    report.insert("machine".into(), machine());
    let (batch1, iv_model) = batch1(layout, &labels, opts)?;
    report.insert("batch1".into(), batch1);
    let iv_model = match iv_model {
        Some(m) => m,
        None => Model::new_random(
            layout,
            NetConfig::new(Arch::IV, labels.len()),
            Task::Object,
            labels.clone(),
            1,
            &Device::Cpu,
        )?,
    };
    report.insert(
        "batch100_iv".into(),
        batch100(layout, iv_model, opts.quick)?,
    );

    let tmp = tempfile::tempdir()?;
    let bag = match &opts.bag {
        Some(b) => b.clone(),
        None => simulate_bag(layout, preset, Task::Object, opts.steps, tmp.path())?,
    };
    report.insert(
        "decode".into(),
        decode_figures(&bag, layout, preset, DriverConfig::default(), 3)?,
    );
    training(layout, opts.quick, &mut report)?;
    let (hwm, rss) = rss_kb();
    report.insert("rss_kb".into(), json!({"peak": hwm, "now": rss}));
    Ok(Value::Object(report))
}

/// CPUs, candle's threads and the fast path's kernel.
fn machine() -> Value {
    json!({
        "cpus": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "candle_threads": candle_core::utils::get_num_threads(),
        "kernel": tactile_model::packed::Kernel::detect().as_str(),
    })
}

/// Batch-1 latency per architecture and backend (one row each), and the architecture IV
/// model if it was among them.
fn batch1(
    layout: &Layout,
    labels: &[String],
    opts: &SuiteOptions,
) -> Result<(Value, Option<Model>)> {
    let iters = if opts.quick { 1000 } else { 5000 };
    let frames = random_frames(layout, 64, 7);
    let mut forward = Vec::new();
    let mut iv_model = None;
    for &arch in &opts.archs {
        let config = NetConfig {
            standardize: true,
            ..NetConfig::new(arch, labels.len())
        };
        let m = Model::new_random(
            layout,
            config,
            Task::Object,
            labels.to_vec(),
            1,
            &Device::Cpu,
        )?;
        let (m, figures) = latency_by_backend(m, &frames, &Backend::ALL, iters)?;
        let mut row = Map::new();
        row.insert("arch".into(), json!(arch.name()));
        row.insert("params".into(), json!(m.plan().param_count()));
        for l in figures {
            let f = &l.figures;
            row.insert(
                l.backend.as_str().into(),
                json!({"p50_us": f.p50_us, "p99_us": f.p99_us, "mean_us": f.mean_us,
                       "allocations_per_call": l.allocations_per_call}),
            );
        }
        forward.push(Value::Object(row));
        if arch == Arch::IV {
            iv_model = Some(m);
        }
    }
    Ok((Value::Array(forward), iv_model))
}

/// Batch-100 throughput of `model` per backend.
fn batch100(layout: &Layout, model: Model, quick: bool) -> Result<Value> {
    let batch_frames = random_frames(layout, 100, 9);
    let mut batch100 = Map::new();
    let repeats = if quick { 10 } else { 40 };
    let mut model = model;
    for b in [Backend::Fast, Backend::FastBf16, Backend::Candle] {
        model = model.with_backend(b)?;
        model.predict_batch(&batch_frames)?;
        let t = Instant::now();
        for _ in 0..repeats {
            model.predict_batch(&batch_frames)?;
        }
        let fps = (repeats * 100) as f64 / t.elapsed().as_secs_f64();
        batch100.insert(b.as_str().into(), json!({"frames_per_s": fps}));
    }
    Ok(Value::Object(batch100))
}

/// Training samples/s of architecture IV, the fast step and candle's autograd, into
/// `report`'s `train_iv` and `train_iv_candle`.
fn training(layout: &Layout, quick: bool, report: &mut Map<String, Value>) -> Result<()> {
    let (samples, epochs) = if quick { (1200, 2) } else { (3000, 3) };
    for (key, backend) in [
        ("train_iv", TrainBackend::Fast),
        ("train_iv_candle", TrainBackend::Candle),
    ] {
        let sps = train_samples_per_s(layout, Arch::IV, samples, epochs, backend)?;
        report.insert(
            key.into(),
            json!({"samples": samples, "epochs": epochs, "batch": 100, "backend": backend.as_str(),
                   "samples_per_s": sps.clone(), "samples_per_s_median": median(&mut sps.clone())}),
        );
    }
    Ok(())
}

/// The table `tactile bench` prints of the suite's figures `r`.
pub fn suite_table(r: &Value) -> String {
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
