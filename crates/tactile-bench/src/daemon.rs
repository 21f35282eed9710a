//! `tactile bench daemon`: the daemon in this process fed by `tactile replay` in a child
//! process over loopback DDS, at one or more input rates.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use tactile_dataset::Task;
use tactile_layout::{Layout, Preset};
use tactile_ros::config::Weights;
use tactile_ros::node::{self, NodeReport, NodeStatus};
use tactile_ros::{DdsOptions, NodeConfig, Shutdown};
use tokio::task::JoinHandle;

use crate::decode::simulate_bag;
use crate::{BenchError, Result};
use tactile_alloc::allocations;

/// The node and the bag of the daemon bench.
#[derive(Debug, Clone)]
pub struct DaemonOptions {
    /// The bag to replay (`None`: a simulated one-trial properties bag of `steps` messages
    /// at 100 Hz, made in a temporary folder).
    pub bag: Option<PathBuf>,
    pub steps: usize,
    pub object_model: Option<PathBuf>,
    pub properties_model: Option<PathBuf>,
    /// The node's frame queue depth.
    pub queue_depth: usize,
    /// The node's model weights.
    pub weights: Weights,
    /// The node's `inference_priority` (SCHED_FIFO 1-99; 0: the normal scheduler).
    pub inference_priority: u8,
    /// DDS domain (`None`: 150 + pid % 50).
    pub domain_id: Option<u16>,
    /// The node's layout and preset, as given on the command line.
    pub layout: String,
    pub preset: String,
    /// The SROS2 enclave of the node and of the replay (used with `ROS_SECURITY_ENABLE=true`,
    /// which the replay inherits with the rest of the environment).
    pub enclave: Option<String>,
}

/// One replay's figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DaemonFigures {
    pub rate_factor: f64,
    pub input_hz: f64,
    pub tactile_sent: u64,
    pub tactile_received: u64,
    pub frames: u64,
    pub published: u64,
    /// Frames made but not published, plus tactile messages sent but never received.
    pub dropped: u64,
    pub dropped_by_reason: std::collections::BTreeMap<String, u64>,
    pub latency_p50_ms: f64,
    pub latency_p99_ms: f64,
    pub latency_max_ms: f64,
    /// Whole-process heap allocations per published frame between the 200th published
    /// frame and the end of the replay.
    pub allocations_per_frame: f64,
    pub replay_seconds: f64,
}

impl DaemonFigures {
    /// The line `tactile bench daemon` prints per rate.
    pub fn text(&self) -> String {
        let r = self;
        format!(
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
        )
    }
}

/// Ready to replay a bag into the daemon at a rate: the bag (made if none was given), the
/// DDS domain, this executable (which runs `tactile replay`) and the runtime.
pub struct DaemonBench {
    opts: DaemonOptions,
    bag: PathBuf,
    domain: u16,
    exe: PathBuf,
    rt: tokio::runtime::Runtime,
    /// Holds the simulated bag.
    _tmp: tempfile::TempDir,
}

/// The runtime the node runs on, as `tactile run`'s.
fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|source| BenchError::Runtime { source })
}

impl DaemonBench {
    pub fn prepare(layout: &Arc<Layout>, preset: &Preset, opts: DaemonOptions) -> Result<Self> {
        let tmp = tempfile::tempdir()?;
        let bag = match &opts.bag {
            Some(b) => {
                // Replayed into the node: its hand topics must carry the types it reads.
                crate::decode::open_inputs(b, preset)?;
                b.clone()
            }
            None => simulate_bag(layout, preset, Task::Properties, opts.steps, tmp.path())?,
        };
        let domain = opts
            .domain_id
            .unwrap_or(150 + (std::process::id() % 50) as u16);
        let exe = std::env::current_exe().map_err(|source| BenchError::CurrentExe { source })?;
        let rt = runtime()?;
        Ok(DaemonBench {
            opts,
            bag,
            domain,
            exe,
            rt,
            _tmp: tmp,
        })
    }

    /// The bag replayed.
    pub fn bag(&self) -> &Path {
        &self.bag
    }

    /// One replay at `rate` times the recorded speed.
    pub fn run(&self, rate: f64) -> Result<DaemonFigures> {
        if !(rate.is_finite() && rate > 0.0) {
            return Err(BenchError::Rate { rate });
        }
        self.rt.block_on(daemon_once(
            &self.opts,
            &self.bag,
            rate,
            self.domain,
            &self.exe,
        ))
    }

    /// What `tactile bench daemon --json` prints of `runs` and the RSS (kB).
    pub fn json(&self, runs: &[DaemonFigures], (hwm, rss): (u64, u64)) -> Value {
        let o = &self.opts;
        json!({"bag": self.bag.display().to_string(),
            "queue_depth": o.queue_depth, "weights": o.weights.as_str(),
            "inference_priority": o.inference_priority,
            "runs": runs, "rss_kb": {"peak": hwm, "now": rss}})
    }
}

/// The node's configuration: `opts` over loopback DDS on `domain`.
fn node_config(opts: &DaemonOptions, domain: u16) -> NodeConfig {
    let mut config = NodeConfig {
        object_model: opts.object_model.clone(),
        properties_model: opts.properties_model.clone(),
        dds: DdsOptions {
            enclave: opts.enclave.clone(),
            ..DdsOptions::loopback(Some(domain))
        },
        queue_depth: opts.queue_depth,
        weights: opts.weights,
        inference_priority: opts.inference_priority,
        layout: opts.layout.clone(),
        preset: opts.preset.clone(),
        ..NodeConfig::default()
    };
    config.qos.depth = 50;
    config
}

/// `tactile replay` of `bag` at `rate` on `domain`, its JSON summary piped back.
fn spawn_replay(
    exe: &Path,
    bag: &Path,
    rate: f64,
    domain: u16,
    enclave: Option<&str>,
) -> Result<Child> {
    let mut cmd = Command::new(exe);
    cmd.arg("replay");
    if let Some(e) = enclave {
        cmd.args(["--enclave", e]);
    }
    cmd.arg(bag)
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
        .map_err(|source| BenchError::SpawnReplay { source })
}

/// (published frames, process allocations) at the 200th published frame and at the end.
type AllocationMarks = (Option<(u64, u64)>, (u64, u64));

/// Waits for the replay to end, reading the published count and allocations every 2 ms;
/// stops the replay and fails if the node ends first.
async fn watch_replay(
    node_task: &mut JoinHandle<tactile_ros::Result<NodeReport>>,
    child: &mut Child,
    status: &NodeStatus,
) -> Result<(ExitStatus, AllocationMarks)> {
    let mut first: Option<(u64, u64)> = None;
    let mut last = (0u64, 0u64);
    loop {
        if node_task.is_finished() {
            let _ = child.kill();
            let _ = child.wait();
            return match node_task.await {
                Ok(Err(e)) => Err(e.into()),
                _ => Err(BenchError::NodeStopped),
            };
        }
        if let Some(s) = child.try_wait()? {
            return Ok((s, (first, last)));
        }
        let published = status.published.load(Ordering::SeqCst);
        let allocs = allocations();
        if first.is_none() && published >= 200 {
            first = Some((published, allocs));
        }
        last = (published, allocs);
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
}

/// Waits until nothing new is published for 300 ms.
async fn drain(status: &NodeStatus) {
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
}

async fn daemon_once(
    opts: &DaemonOptions,
    bag: &Path,
    rate: f64,
    domain: u16,
    exe: &Path,
) -> Result<DaemonFigures> {
    let stop = Shutdown::new();
    let status = Arc::new(NodeStatus::default());
    let mut node_task = tokio::spawn(node::run(
        node_config(opts, domain),
        stop.clone(),
        status.clone(),
    ));
    let mut child = spawn_replay(exe, bag, rate, domain, opts.enclave.as_deref())?;
    let (exit, marks) = watch_replay(&mut node_task, &mut child, &status).await?;
    let mut out = String::new();
    if let Some(mut s) = child.stdout.take() {
        s.read_to_string(&mut out)?;
    }
    if !exit.success() {
        stop.trigger();
        let _ = node_task.await;
        return Err(BenchError::ReplayFailed { status: exit });
    }
    let replay: Value =
        serde_json::from_str(out.trim()).map_err(|source| BenchError::ReplayOutput { source })?;
    drain(&status).await;
    stop.trigger();
    let report = node_task.await.map_err(|e| BenchError::NodeTask {
        reason: e.to_string(),
    })??;
    Ok(figures(rate, &replay, &report, marks))
}

/// The figures of one replay from `tactile replay --json`'s summary and the node's totals.
fn figures(
    rate: f64,
    replay: &Value,
    report: &NodeReport,
    (first, last): AllocationMarks,
) -> DaemonFigures {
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
    DaemonFigures {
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
    }
}
