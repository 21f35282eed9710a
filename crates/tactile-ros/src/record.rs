//! `tactile record OUT --topics ..`: chosen topics into an MCAP bag in rosbag2's layout (raw
//! CDR, log time = receive time), optionally appending a labelled line to the folder's
//! `trials.csv`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::time::Duration;

use futures::stream::{SelectAll, Stream, StreamExt};
use tactile_bag::{BagWriter, TopicSpec, WriteOptions};

use crate::dds::{self, DdsOptions, RawCdr, Reliability, Shutdown};
use crate::echo::discover_type_blocking;
use crate::{Result, RosError};

/// Options of [`record`].
#[derive(Debug, Clone)]
pub struct RecordOptions {
    pub out: PathBuf,
    pub topics: Vec<String>,
    /// Types by topic where discovery cannot tell (`topic -> pkg/msg/Name`).
    pub types: BTreeMap<String, String>,
    /// `key=value` labels for trials.csv (keys: `object`, or `heaviness`, `softness`,
    /// `slipperiness`).
    pub labels: Vec<(String, String)>,
    /// Stop after this long.
    pub duration: Option<Duration>,
    /// Stop after this many messages in all.
    pub max_messages: Option<u64>,
    pub reliability: Reliability,
    pub discovery_timeout: Duration,
    pub dds: DdsOptions,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions {
            out: PathBuf::new(),
            topics: Vec::new(),
            types: BTreeMap::new(),
            labels: Vec::new(),
            duration: None,
            max_messages: None,
            reliability: Reliability::BestEffort,
            discovery_timeout: Duration::from_secs(10),
            dds: DdsOptions::default(),
        }
    }
}

/// What was recorded.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RecordReport {
    pub bag: PathBuf,
    pub messages: u64,
    pub per_topic: BTreeMap<String, u64>,
    /// The trials.csv line appended, if any.
    pub trials_line: Option<String>,
}

type Item = (usize, RawCdr);

/// Records until shutdown, the duration or the message count.
pub async fn record(opts: &RecordOptions, shutdown: &Shutdown) -> Result<RecordReport> {
    if opts.topics.is_empty() {
        return Err(RosError::NoTopics);
    }
    // Check the labels before anything is recorded.
    let folder = opts
        .out
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    let label_line = if opts.labels.is_empty() {
        None
    } else {
        Some(trials_line(&folder, &opts.out, &opts.labels)?)
    };
    let dp = dds::participant(&opts.dds)?;
    let mut types = Vec::new();
    for t in &opts.topics {
        let topic = dds::absolute(t);
        let ty = match opts.types.get(t).or_else(|| opts.types.get(&topic)) {
            Some(ty) => ty.clone(),
            None => discover_type_blocking(&dp, &topic, opts.discovery_timeout, shutdown).await?,
        };
        types.push((topic, ty));
    }
    let qos = dds::qos_policies(opts.reliability, 1000);
    let mut readers = Vec::new();
    for (topic, ty) in &types {
        readers.push(dds::raw_reader(&dp, topic, ty, &qos)?);
    }
    let mut writer = BagWriter::create(&opts.out, WriteOptions::default())?;
    let mut ids = Vec::new();
    for (topic, ty) in &types {
        let def = tactile_msgs::definition_for(ty).unwrap_or("");
        let qos_yaml =
            tactile_bag::default_qos_profile_yaml(opts.reliability == Reliability::Reliable);
        ids.push(writer.add_topic(TopicSpec::new(topic.clone(), ty.clone(), def, qos_yaml))?);
    }
    let mut streams: SelectAll<Pin<Box<dyn Stream<Item = Item> + Send + '_>>> = SelectAll::new();
    for (i, r) in readers.iter().enumerate() {
        streams.push(Box::pin(r.as_async_stream().filter_map(
            move |s| async move { s.ok().map(|s| (i, s.into_value())) },
        )));
    }
    let mut report = RecordReport::default();
    let deadline = opts.duration.map(|d| tokio::time::Instant::now() + d);
    loop {
        if shutdown.is_set()
            || opts.max_messages.is_some_and(|m| report.messages >= m)
            || deadline.is_some_and(|d| tokio::time::Instant::now() >= d)
        {
            break;
        }
        let Ok(next) = tokio::time::timeout(Duration::from_millis(50), streams.next()).await else {
            continue;
        };
        let Some((i, raw)) = next else { break };
        let (Some(id), Some((topic, _))) = (ids.get(i), types.get(i)) else {
            continue;
        };
        writer.write(*id, dds::wall_ns(), &raw.0)?;
        report.messages += 1;
        *report.per_topic.entry(topic.clone()).or_default() += 1;
    }
    drop(streams);
    report.bag = writer.finish()?;
    if let Some(line) = label_line {
        ensure_trials_header(&folder, &opts.labels)?;
        append_trials_line(&folder, &line)?;
        report.trials_line = Some(line);
    }
    Ok(report)
}

/// The trials.csv line for a bag recorded at `out`, in the column order of an existing
/// trials.csv (or `bag,<keys as given>` for a new one).
fn trials_line(folder: &Path, out: &Path, labels: &[(String, String)]) -> Result<String> {
    let bag = out
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| RosError::TrialLabel {
            path: out.to_path_buf(),
            reason: "not a bag folder name".into(),
        })?;
    let csv = folder.join(tactile_dataset::manifest::FILE_NAME);
    let header: Vec<String> = match std::fs::read_to_string(&csv) {
        Ok(text) => text
            .lines()
            .next()
            .unwrap_or("")
            .split(',')
            .map(|s| s.trim().to_string())
            .collect(),
        Err(_) => std::iter::once("bag".to_string())
            .chain(labels.iter().map(|(k, _)| k.clone()))
            .collect(),
    };
    let mut cols = vec![bag.to_string()];
    for col in header.iter().skip(1) {
        let v = labels
            .iter()
            .find(|(k, _)| k == col)
            .map(|(_, v)| v.clone())
            .ok_or_else(|| RosError::TrialLabel {
                path: csv.clone(),
                reason: format!("needs a label for column {col}"),
            })?;
        if v.contains(',') || v.contains('\n') {
            return Err(RosError::TrialLabel {
                path: csv.clone(),
                reason: format!("label {col}={v:?}: a label holds no comma or line break"),
            });
        }
        cols.push(v);
    }
    for (k, _) in labels {
        if !header.iter().skip(1).any(|c| c == k) {
            return Err(RosError::TrialLabel {
                path: csv.clone(),
                reason: format!("label {k}: no such column"),
            });
        }
    }
    Ok(cols.join(","))
}

fn append_trials_line(folder: &Path, line: &str) -> Result<()> {
    use std::io::Write;
    let csv = folder.join(tactile_dataset::manifest::FILE_NAME);
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&csv)
        .map_err(|e| RosError::io(&csv, e))?;
    writeln!(f, "{line}").map_err(|e| RosError::io(&csv, e))
}

/// Writes the header of a new trials.csv (before the first labelled line).
pub fn ensure_trials_header(folder: &Path, labels: &[(String, String)]) -> Result<()> {
    let csv = folder.join(tactile_dataset::manifest::FILE_NAME);
    if csv.exists() {
        return Ok(());
    }
    let header: Vec<&str> = std::iter::once("bag")
        .chain(labels.iter().map(|(k, _)| k.as_str()))
        .collect();
    std::fs::write(&csv, format!("{}\n", header.join(","))).map_err(|e| RosError::io(&csv, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_follow_the_header() {
        let d = tempfile::tempdir().unwrap();
        let l = vec![("object".to_string(), "apple".to_string())];
        assert_eq!(
            trials_line(d.path(), &d.path().join("t1"), &l).unwrap(),
            "t1,apple"
        );
        std::fs::write(
            d.path().join("trials.csv"),
            "bag,heaviness,softness,slipperiness\n",
        )
        .unwrap();
        let l = vec![
            ("softness".to_string(), "high".to_string()),
            ("heaviness".to_string(), "low".to_string()),
            ("slipperiness".to_string(), "medium".to_string()),
        ];
        assert_eq!(
            trials_line(d.path(), &d.path().join("t2"), &l).unwrap(),
            "t2,low,high,medium"
        );
        assert!(trials_line(d.path(), &d.path().join("t3"), &l[..1]).is_err());
    }
}
