//! `tactile demo`: the daemon, a replay of a labelled recording and a subscriber, in one
//! process over loopback DDS; a line per trial and a summary.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::StreamExt;
use tactile_dataset::{Manifest, TrialLabel, PROPERTY_GROUPS, PROPERTY_LEVELS};
use tactile_model::argmax;
use tactile_model::properties::property_answer;
use tactile_msgs::tactile_msgs::msg::TactileInference;
use tactile_msgs::RosMessage;

use crate::config::NodeConfig;
use crate::dds::{self, DdsOptions, Reliability, Shutdown};
use crate::node::{self, NodeStatus};
use crate::replay::{self, ReplayOptions};
use crate::stats::Summary;
use crate::{Result, RosError};

/// Options of [`demo`].
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// A folder of trial bags with trials.csv.
    pub recording: PathBuf,
    pub object_model: Option<PathBuf>,
    pub properties_model: Option<PathBuf>,
    /// Replay speed (1: recorded timing).
    pub rate: f64,
    /// Domain id; `None`: `ROS_DOMAIN_ID` if set, else one derived from the process id.
    pub domain_id: Option<u16>,
    /// Whole demo limit.
    pub timeout: Duration,
    /// The SROS2 enclave of the demo's participants (with `ROS_SECURITY_ENABLE=true`).
    pub enclave: Option<String>,
}

/// The demo recording bundled with the repository.
pub fn default_recording() -> PathBuf {
    let here = PathBuf::from("models/demo");
    if here.is_dir() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/demo")
}

/// One property's answer over a trial.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PropertyResult {
    /// `heaviness`, `softness` or `slipperiness`.
    pub property: String,
    /// `low`, `medium` or `high`.
    pub level: String,
    /// The level's score normalised within the property, averaged over the trial's frames.
    pub confidence: f32,
}

impl std::fmt::Display for PropertyResult {
    /// `heaviness medium 81 %`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {} {:.0} %",
            self.property,
            self.level,
            100.0 * self.confidence
        )
    }
}

/// One trial's result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrialResult {
    pub bag: String,
    pub truth: String,
    pub predicted: String,
    pub confidence: f32,
    /// One level and confidence per property (empty without a properties model).
    pub properties: Vec<PropertyResult>,
    pub frames: usize,
    pub correct: Option<bool>,
}

/// The demo's summary.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DemoReport {
    pub trials: Vec<TrialResult>,
    pub frames: usize,
    pub accuracy: Option<f64>,
    pub latency: Summary,
    pub node: node::NodeReport,
    pub seconds: f64,
}

fn pick_domain(opt: Option<u16>) -> Result<u16> {
    if let Some(d) = opt {
        return Ok(d);
    }
    if std::env::var("ROS_DOMAIN_ID").is_ok_and(|v| !v.trim().is_empty()) {
        return dds::domain_id_from_env();
    }
    Ok(100 + (std::process::id() % 100) as u16)
}

/// Runs the demo, printing to `out`.
pub async fn demo(opts: &DemoOptions, out: &mut (dyn Write + Send)) -> Result<DemoReport> {
    let started = Instant::now();
    let manifest = Manifest::load(&opts.recording)?;
    let domain = pick_domain(opts.domain_id)?;
    let dds_opts = DdsOptions {
        enclave: opts.enclave.clone(),
        ..DdsOptions::loopback(Some(domain))
    };
    line(
        out,
        format!(
            "tactile demo: {} trial(s) from {}, DDS domain {domain} on loopback",
            manifest.trials.len(),
            opts.recording.display()
        ),
    );
    let outputs = Outputs::subscribe(&dds_opts)?;
    let node_stop = Shutdown::new();
    let status = Arc::new(NodeStatus::default());
    let node_task = tokio::spawn(node::run(
        demo_config(opts, &dds_opts),
        node_stop.clone(),
        status.clone(),
    ));
    wait_for_the_node(&node_task, &status).await?;
    if node_task.is_finished() {
        return match node_task.await {
            Ok(Err(e)) => Err(e),
            Ok(Ok(_)) => Err(RosError::Failed("the node stopped early".into())),
            Err(e) => Err(RosError::Failed(e.to_string())),
        };
    }

    let (replay_dp, replay_security) = dds::secured_participant(&dds_opts)?;
    let replay_opts = ReplayOptions {
        rate: opts.rate,
        // The node's two input readers.
        wait_for_subscribers: 2,
        wait_timeout: Duration::from_secs(20),
        ..ReplayOptions::default()
    }
    .settled_for(&replay_security);
    // One set of writers for every trial (replay::ReplayWriters says why).
    let mut writers = replay::ReplayWriters::default();
    let mut trials = Vec::new();
    let mut latencies = Vec::new();
    for (i, trial) in manifest.trials.iter().enumerate() {
        if started.elapsed() > opts.timeout {
            return Err(RosError::Timeout {
                what: "the demo".into(),
                seconds: opts.timeout.as_secs_f64(),
            });
        }
        let bag = manifest.folder.join(&trial.bag);
        let (outs, messages, kept) =
            play_trial(&replay_dp, writers, bag, &replay_opts, &outputs).await?;
        writers = kept;
        let r = summarise(&trial.bag, &trial.label, &outs);
        latencies.extend(outs.iter().map(|o| o.receive_to_publish_ns));
        line(out, trial_line(i, manifest.trials.len(), &r, messages));
        trials.push(r);
    }
    node_stop.trigger();
    let node_report = match node_task.await {
        Ok(r) => r?,
        Err(e) => return Err(RosError::Failed(e.to_string())),
    };
    outputs.stop().await;
    let judged: Vec<bool> = trials.iter().filter_map(|t| t.correct).collect();
    let accuracy = (!judged.is_empty())
        .then(|| judged.iter().filter(|&&c| c).count() as f64 / judged.len() as f64);
    let report = DemoReport {
        frames: latencies.len(),
        latency: Summary::of(&mut latencies),
        trials,
        accuracy,
        node: node_report,
        seconds: started.elapsed().as_secs_f64(),
    };
    line(out, summary_line(&report, started.elapsed()));
    Ok(report)
}

/// Writes one line and flushes it (the demo is watched as it runs).
fn line(out: &mut (dyn Write + Send), s: String) {
    let _ = writeln!(out, "{s}");
    let _ = out.flush();
}

/// The daemon's configuration for the demo.
fn demo_config(opts: &DemoOptions, dds: &DdsOptions) -> NodeConfig {
    let mut config = NodeConfig {
        object_model: opts.object_model.clone(),
        properties_model: opts.properties_model.clone(),
        dds: dds.clone(),
        // Replay is as fast as recorded: keep every frame.
        queue_depth: 64,
        ..NodeConfig::default()
    };
    config.qos.depth = 50;
    config
}

/// The demo's subscriber of `/tactile/inference`: a plain DDS reader, decoded with the
/// project's codec, collecting every message on a task of its own.
struct Outputs {
    received: Arc<Mutex<Vec<TactileInference>>>,
    stop: Shutdown,
    task: tokio::task::JoinHandle<()>,
}

impl Outputs {
    fn subscribe(dds_opts: &DdsOptions) -> Result<Outputs> {
        let dp = dds::participant(dds_opts)?;
        let reader = dds::raw_reader(
            &dp,
            "/tactile/inference",
            TactileInference::TYPE_NAME,
            &dds::qos_policies(Reliability::Reliable, 1000),
        )?;
        let received: Arc<Mutex<Vec<TactileInference>>> = Arc::default();
        let stop = Shutdown::new();
        let (sink, stopped) = (received.clone(), stop.clone());
        let task = tokio::spawn(async move {
            // The participant lives as long as its reader.
            let _dp = dp;
            let mut s = Box::pin(reader.as_async_stream());
            while !stopped.is_set() {
                match tokio::time::timeout(Duration::from_millis(50), s.next()).await {
                    Ok(Some(Ok(sample))) => {
                        if let Ok(m) = TactileInference::decode_cdr(&sample.into_value().0) {
                            sink.lock().unwrap_or_else(|e| e.into_inner()).push(m);
                        }
                    }
                    Ok(None) => break,
                    _ => {}
                }
            }
        });
        Ok(Outputs {
            received,
            stop,
            task,
        })
    }

    fn count(&self) -> usize {
        self.received
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .len()
    }

    /// The messages from the `from`-th on.
    fn since(&self, from: usize) -> Vec<TactileInference> {
        let all = self.received.lock().unwrap_or_else(|e| e.into_inner());
        all.get(from..).map(<[_]>::to_vec).unwrap_or_default()
    }

    async fn stop(self) {
        self.stop.trigger();
        let _ = self.task.await;
    }
}

/// Until the node's publisher has matched the demo's subscriber (or the node stopped).
async fn wait_for_the_node(
    node_task: &tokio::task::JoinHandle<Result<node::NodeReport>>,
    status: &NodeStatus,
) -> Result<()> {
    let deadline = Instant::now() + Duration::from_secs(20);
    while status.inference_subscribers.load(Ordering::SeqCst) == 0 {
        if node_task.is_finished() {
            break;
        }
        if Instant::now() > deadline {
            return Err(RosError::Timeout {
                what: "the demo subscriber to match the node".into(),
                seconds: 20.0,
            });
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    Ok(())
}

/// Replays one trial's bag to the node with `writers` and `ropts` and collects its outputs,
/// until none has come for 300 ms; also the number of tactile messages played, and the
/// writers.
async fn play_trial(
    participant: &ros2_client::dds::rustdds::DomainParticipant,
    mut writers: replay::ReplayWriters,
    bag: PathBuf,
    ropts: &ReplayOptions,
    outputs: &Outputs,
) -> Result<(Vec<TactileInference>, u64, replay::ReplayWriters)> {
    let ropts = ropts.clone();
    let before = outputs.count();
    let sd = Shutdown::new();
    let rdp = participant.clone();
    let (report, writers) = tokio::task::spawn_blocking(move || {
        replay::replay_on(&rdp, &mut writers, &bag, &ropts, &sd).map(|r| (r, writers))
    })
    .await
    .map_err(|e| RosError::Failed(e.to_string()))??;
    let mut last_len = usize::MAX;
    let mut quiet_since = Instant::now();
    loop {
        let n = outputs.count();
        if n != last_len {
            last_len = n;
            quiet_since = Instant::now();
        } else if quiet_since.elapsed() > Duration::from_millis(300) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let messages = report
        .per_topic
        .get("/xServTopic")
        .copied()
        .unwrap_or(report.messages);
    Ok((outputs.since(before), messages, writers))
}

/// `trial  1/6  true baseball  predicted baseball  confidence 0.93  ...`.
fn trial_line(i: usize, n: usize, r: &TrialResult, messages: u64) -> String {
    let properties = if r.properties.is_empty() {
        String::new()
    } else {
        let p: Vec<String> = r.properties.iter().map(|p| p.to_string()).collect();
        format!("{}  ", p.join(", "))
    };
    format!(
        "trial {:>2}/{}  true {:<18} predicted {:<18} confidence {:.2}  {}({} frames of {} messages)",
        i + 1,
        n,
        r.truth,
        r.predicted,
        r.confidence,
        properties,
        r.frames,
        messages,
    )
}

/// The demo's last line.
fn summary_line(r: &DemoReport, took: Duration) -> String {
    format!(
        "summary: {} trials, {} frames, accuracy {}, {}receive-to-publish latency p50 {:.2} ms p99 {:.2} ms (max {:.2} ms), {:.1} s",
        r.trials.len(),
        r.frames,
        r.accuracy
            .map(|a| format!("{:.1} %", a * 100.0))
            .unwrap_or_else(|| "n/a".into()),
        property_summary(&r.trials),
        r.latency.p50_ns as f64 / 1e6,
        r.latency.p99_ns as f64 / 1e6,
        r.latency.max_ns as f64 / 1e6,
        took.as_secs_f64()
    )
}

/// `properties: heaviness 81 %, softness 77 %, slipperiness 90 % mean confidence, ` over the
/// trials that have property answers; empty when none has.
fn property_summary(trials: &[TrialResult]) -> String {
    let with: Vec<&TrialResult> = trials.iter().filter(|t| t.properties.len() == 3).collect();
    if with.is_empty() {
        return String::new();
    }
    let means: Vec<String> = PROPERTY_GROUPS
        .iter()
        .enumerate()
        .map(|(g, name)| {
            let mean =
                with.iter().map(|t| t.properties[g].confidence).sum::<f32>() / with.len() as f32;
            format!("{name} {:.0} %", 100.0 * mean)
        })
        .collect();
    format!("properties: {} mean confidence, ", means.join(", "))
}

/// Averages a trial's outputs: the object with the highest mean probability, and for each
/// property the level with the highest mean normalised score ([`property_answer`] of each
/// frame with property answers, averaged) and that mean as its confidence.
fn summarise(bag: &str, label: &TrialLabel, outs: &[TactileInference]) -> TrialResult {
    let mean = |get: &dyn Fn(&TactileInference) -> &[f32]| -> Vec<f32> {
        let n = outs.first().map(|o| get(o).len()).unwrap_or(0);
        let mut acc = vec![0f32; n];
        for o in outs {
            for (a, v) in acc.iter_mut().zip(get(o)) {
                *a += v;
            }
        }
        if !outs.is_empty() {
            for a in &mut acc {
                *a /= outs.len() as f32;
            }
        }
        acc
    };
    let obj = mean(&|o| &o.object_probabilities);
    // Per frame answered, the scores normalised within each property; their mean sums to 1
    // as well. A grasp-relative properties model answers only the frames of a grasp past its
    // reference.
    let scores: Vec<[f32; 9]> = outs
        .iter()
        .filter_map(|o| property_answer(&o.property_probabilities).map(|a| a.scores))
        .collect();
    let answer = (!scores.is_empty()).then(|| {
        let mut m = [0f32; 9];
        for s in &scores {
            for (a, v) in m.iter_mut().zip(s) {
                *a += v / scores.len() as f32;
            }
        }
        property_answer(&m).unwrap_or_default()
    });
    let labels = outs
        .first()
        .map(|o| o.object_labels.clone())
        .unwrap_or_default();
    let (best, conf) = argmax(&obj);
    let predicted = labels.get(best).cloned().unwrap_or_else(|| "-".into());
    let levels = answer.map(|a| a.levels.map(|l| l as u8));
    let properties: Vec<PropertyResult> = match &answer {
        Some(a) => PROPERTY_GROUPS
            .iter()
            .enumerate()
            .map(|(g, name)| PropertyResult {
                property: name.to_string(),
                level: a.level_name(g).to_string(),
                confidence: a.confidences[g],
            })
            .collect(),
        None => Vec::new(),
    };
    let (truth, correct) = match label {
        TrialLabel::Object(o) => (
            o.clone(),
            (!labels.is_empty() && !outs.is_empty()).then(|| *o == predicted),
        ),
        TrialLabel::Properties(l) => (
            PROPERTY_GROUPS
                .iter()
                .zip(l)
                .map(|(g, v)| format!("{g}={}", PROPERTY_LEVELS[(*v as usize).min(2)]))
                .collect::<Vec<_>>()
                .join(","),
            levels.map(|levels| levels == *l),
        ),
    };
    TrialResult {
        bag: bag.to_string(),
        truth,
        predicted,
        confidence: conf,
        properties,
        frames: outs.len(),
        correct,
    }
}
