//! The forward pass: batch-1 latency per backend, the daemon's pair of models, predictions
//! and accuracy per backend, and a model's plan as JSON.

use std::io::Read;
use std::path::{Path, PathBuf};

use candle_core::Device;
use serde_json::{json, Value};
use tactile_dataset::{Dataset, Task};
use tactile_layout::Layout;
use tactile_model::{Backend, Model, Plan};

use crate::stats::{time_calls, LatencyFigures};
use crate::{BenchError, Result};

/// The model file `path` for `layout`, on `backend`.
pub fn load_model(path: &Path, layout: &Layout, backend: Backend) -> Result<Model> {
    let model = Model::load(path, layout).map_err(|source| BenchError::LoadModel {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(model.with_backend(backend)?)
}

/// Raw little-endian f32 frames of `frame_len` values, end to end.
pub fn read_f32(path: &Path, frame_len: usize) -> Result<Vec<f32>> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|source| BenchError::ReadFrames {
            path: path.to_path_buf(),
            source,
        })?;
    if bytes.is_empty() || bytes.len() % (4 * frame_len) != 0 {
        return Err(BenchError::PartialFrames {
            path: path.to_path_buf(),
            bytes: bytes.len(),
            frame_len,
        });
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// The probabilities of `model` for `frames`, written to `out` as raw little-endian f32,
/// frames end to end.
pub fn predict_to_file(model: &Model, frames: &[f32], out: &Path) -> Result<()> {
    let probs = model.predict_batch(frames)?;
    let bytes: Vec<u8> = probs
        .iter()
        .flatten()
        .flat_map(|p| p.to_le_bytes())
        .collect();
    tactile_core::output::Output::check(out, &[])?.write(&bytes)?;
    Ok(())
}

/// A backend, its batch-1 latency and its heap allocations per call.
#[derive(Debug, Clone)]
pub struct BackendLatency {
    pub backend: Backend,
    pub figures: LatencyFigures,
    pub allocations_per_call: f64,
}

impl BackendLatency {
    /// What `tactile bench latency --json` prints.
    pub fn json(&self) -> Value {
        let f = &self.figures;
        json!({"backend": self.backend.as_str(), "p50_us": f.p50_us, "p99_us": f.p99_us,
               "mean_us": f.mean_us, "calls": f.calls,
               "allocations_per_call": self.allocations_per_call})
    }

    /// What `tactile bench latency` prints.
    pub fn text(&self) -> String {
        let (b, f, allocs) = (self.backend, &self.figures, self.allocations_per_call);
        format!(
            "{b}: p50 {:.1} us, p99 {:.1} us, mean {:.1} us over {} calls; {allocs:.2} allocations per call",
            f.p50_us, f.p99_us, f.mean_us, f.calls
        )
    }
}

/// `model` on each of `backends`: the first is `model` itself, the others copies of it.
fn backend_copies(model: Model, backends: &[Backend]) -> Result<Vec<(Backend, Model)>> {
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
    Ok(models)
}

/// Batch-1 latency of each backend of `model`, interleaved in rounds so that a noisy
/// neighbour hits them alike; and the forward's heap allocations per call. Gives `model`
/// back on the first of `backends`.
pub fn latency_by_backend(
    model: Model,
    frames: &[f32],
    backends: &[Backend],
    iters: usize,
) -> Result<(Model, Vec<BackendLatency>)> {
    let n = model.frame_len();
    let count = frames.len() / n;
    let mut models = backend_copies(model, backends)?;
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
                Ok::<(), BenchError>(())
            })?;
            allocs[i].0 += allocated;
            allocs[i].1 += per_round as u64;
        }
    }
    let mut out = Vec::new();
    for (i, (b, _)) in models.iter().enumerate() {
        out.push(BackendLatency {
            backend: *b,
            figures: LatencyFigures::of(std::mem::take(&mut samples[i])),
            allocations_per_call: allocs[i].0 as f64 / allocs[i].1.max(1) as f64,
        });
    }
    let model = models.swap_remove(0).1;
    Ok((model, out))
}

/// Batch-1 latency of `model` on `backend` (`tactile bench latency`).
pub fn latency(
    model: Model,
    frames: &[f32],
    backend: Backend,
    iters: usize,
) -> Result<BackendLatency> {
    let (_, mut figures) = latency_by_backend(model, frames, &[backend], iters)?;
    Ok(figures.swap_remove(0))
}

/// Both models of a pair per frame, one after the other and through
/// `Model::predict_pair_into`.
#[derive(Debug, Clone)]
pub struct PairLatency {
    pub shares_features: bool,
    pub separate: LatencyFigures,
    pub pair: LatencyFigures,
}

impl PairLatency {
    /// What `tactile bench latency --pair --json` prints.
    pub fn json(&self) -> Value {
        let (s, p) = (&self.separate, &self.pair);
        json!({"shares_features": self.shares_features,
               "separate": {"p50_us": s.p50_us, "p99_us": s.p99_us},
               "pair": {"p50_us": p.p50_us, "p99_us": p.p99_us}})
    }

    /// What `tactile bench latency --pair` prints.
    pub fn text(&self) -> String {
        let (s, p, shares) = (&self.separate, &self.pair, self.shares_features);
        format!(
            "both models per frame (shares features: {shares}): separate p50 {:.1} us p99 {:.1} us; \
             predict_pair_into p50 {:.1} us p99 {:.1} us",
            s.p50_us, s.p99_us, p.p50_us, p.p99_us
        )
    }
}

/// Both models of a pair per frame: two `predict_into` calls against one
/// `predict_pair_into`, in 10 interleaved rounds.
pub fn pair_latency(a: &Model, b: &Model, frames: &[f32], iters: usize) -> Result<PairLatency> {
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
            b.predict_into(f, &mut pb)
        })?;
        time_calls(warm, per_round, &mut shared, |k| {
            let f = &frames[(k % count) * n..(k % count + 1) * n];
            a.predict_pair_into(b, f, &mut pa, &mut pb)
        })?;
    }
    Ok(PairLatency {
        shares_features: a.packed_net().shares_features(b.packed_net()),
        separate: LatencyFigures::of(separate),
        pair: LatencyFigures::of(shared),
    })
}

/// Test-set accuracy of a model through each backend (what reduced precision costs).
#[derive(Debug, Clone)]
pub struct Accuracy {
    pub model: PathBuf,
    pub data: PathBuf,
    pub split: String,
    pub samples: usize,
    /// Per backend: `backend`, `accuracy_percent`, `delta_points` (against candle).
    pub backends: Vec<Value>,
}

/// The accuracy of `model` on the samples `idx` of `data` through candle, fast and
/// fast-bf16, in that order.
pub fn accuracy_by_backend(model: Model, data: &Dataset, idx: &[usize]) -> Result<Vec<Value>> {
    let mut rows = Vec::new();
    let mut candle_acc = None;
    let mut m = model;
    for b in [Backend::Candle, Backend::Fast, Backend::FastBf16] {
        m = m.with_backend(b)?;
        let e = tactile_model::evaluate(&m, data, idx, 1)?;
        let acc = e.accuracy_percent();
        let base = *candle_acc.get_or_insert(acc);
        rows.push(json!({"backend": b.as_str(), "accuracy_percent": acc,
                         "delta_points": acc - base}));
    }
    Ok(rows)
}

impl Accuracy {
    /// What `tactile bench accuracy --json` prints.
    pub fn json(&self) -> Value {
        json!({"model": self.model.display().to_string(), "data": self.data.display().to_string(),
               "split": self.split, "samples": self.samples, "backends": self.backends})
    }

    /// What `tactile bench accuracy` prints.
    pub fn text(&self) -> String {
        let mut s = format!(
            "{} on {} ({}, {} samples):",
            self.model.display(),
            self.data.display(),
            self.split,
            self.samples
        );
        for r in &self.backends {
            s.push_str(&format!(
                "\n  {:<10} accuracy {:.3} %  ({:+.3} points against candle)",
                r["backend"].as_str().unwrap_or("?"),
                r["accuracy_percent"].as_f64().unwrap_or(f64::NAN),
                r["delta_points"].as_f64().unwrap_or(f64::NAN)
            ));
        }
        s
    }
}

/// A model's architecture as JSON (regions, their input cells, filter sizes), for building
/// the same network elsewhere.
pub fn plan_json(plan: &Plan, task: Task) -> Value {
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
        "output": match tactile_model::Output::of(task, &plan.config) {
            tactile_model::Output::Softmax => "softmax",
            tactile_model::Output::Sigmoid => "sigmoid",
            tactile_model::Output::GroupSoftmax { .. } => "softmax per property",
        },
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
