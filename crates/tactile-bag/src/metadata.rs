//! `metadata.yaml`: reading versions 4 to 9 and writing version 9, following rosbag2's
//! `rosbag2_storage/include/rosbag2_storage/yaml.hpp`.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;
use serde_yaml_ng::Value;

use crate::error::{BagError, Result};

/// The oldest and newest metadata versions this crate reads.
pub(crate) const MIN_VERSION: i64 = 4;
pub(crate) const MAX_VERSION: i64 = 9;
/// The version this crate writes (what current rosbag2 writes).
pub(crate) const WRITE_VERSION: u32 = 9;

/// One topic as listed in `metadata.yaml`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct MetaTopic {
    pub name: String,
    pub type_name: String,
    pub serialization_format: String,
    pub offered_qos_profiles: String,
    pub type_description_hash: String,
    pub message_count: u64,
}

/// One entry of `files` (version 5 and later).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct MetaFile {
    pub path: String,
    pub starting_time_ns: u64,
    pub duration_ns: u64,
    pub message_count: u64,
}

/// The parts of `metadata.yaml` this crate uses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct BagMetadata {
    pub version: u32,
    pub storage_identifier: String,
    pub duration_ns: u64,
    pub starting_time_ns: u64,
    pub message_count: u64,
    pub topics: Vec<MetaTopic>,
    pub compression_format: String,
    pub compression_mode: String,
    pub relative_file_paths: Vec<String>,
    pub files: Vec<MetaFile>,
    pub custom_data: BTreeMap<String, String>,
    pub ros_distro: Option<String>,
}

struct Ctx<'a> {
    path: &'a Path,
}

impl Ctx<'_> {
    fn err(&self, reason: impl Into<String>) -> BagError {
        BagError::metadata(self.path, reason)
    }

    fn field<'v>(&self, node: &'v Value, key: &str, what: &str) -> Result<&'v Value> {
        node.get(key)
            .ok_or_else(|| self.err(format!("{what}: missing field `{key}`")))
    }

    fn u64_field(&self, node: &Value, key: &str, what: &str) -> Result<u64> {
        let v = self.field(node, key, what)?;
        v.as_u64()
            .ok_or_else(|| self.err(format!("{what}.{key}: expected an unsigned integer")))
    }

    fn str_field(&self, node: &Value, key: &str, what: &str) -> Result<String> {
        let v = self.field(node, key, what)?;
        scalar_string(v).ok_or_else(|| self.err(format!("{what}.{key}: expected a string")))
    }

    fn opt_str_field(&self, node: &Value, key: &str, what: &str) -> Result<String> {
        match node.get(key) {
            None | Some(Value::Null) => Ok(String::new()),
            Some(v) => {
                scalar_string(v).ok_or_else(|| self.err(format!("{what}.{key}: expected a string")))
            }
        }
    }

    fn nested_u64(&self, node: &Value, key: &str, inner: &str, what: &str) -> Result<u64> {
        let v = self.field(node, key, what)?;
        self.u64_field(v, inner, &format!("{what}.{key}"))
    }
}

/// A YAML scalar as text (rosbag2 reads every custom_data value `as<std::string>()`).
fn scalar_string(v: &Value) -> Option<String> {
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Bool(b) => Some(b.to_string()),
        Value::Number(n) => Some(n.to_string()),
        _ => None,
    }
}

/// Turns a YAML QoS node (string in versions 4 to 8, a list in 9) into the QoS string rosbag2
/// keeps in memory and in MCAP channel metadata.
fn qos_string(ctx: &Ctx<'_>, v: Option<&Value>, what: &str) -> Result<String> {
    match v {
        None | Some(Value::Null) => Ok(String::new()),
        Some(Value::String(s)) => Ok(s.clone()),
        Some(seq @ Value::Sequence(items)) => {
            if items.is_empty() {
                return Ok(String::new());
            }
            let text = serde_yaml_ng::to_string(seq)
                .map_err(|e| ctx.err(format!("{what}.offered_qos_profiles: {e}")))?;
            Ok(text.trim_end().to_string())
        }
        Some(_) => Err(ctx.err(format!(
            "{what}.offered_qos_profiles: expected a string or a list"
        ))),
    }
}

/// Parses the text of a `metadata.yaml`. `path` is only used in error messages.
pub(crate) fn parse(path: &Path, text: &str) -> Result<BagMetadata> {
    let ctx = Ctx { path };
    let root: Value = serde_yaml_ng::from_str(text).map_err(|e| ctx.err(e.to_string()))?;
    let info = ctx.field(&root, "rosbag2_bagfile_information", "top level")?;
    let what = "rosbag2_bagfile_information";
    let version = parse_version(&ctx, info, what)?;
    let storage_identifier = ctx.str_field(info, "storage_identifier", what)?;
    let duration_ns = ctx.nested_u64(info, "duration", "nanoseconds", what)?;
    let starting_time_ns =
        ctx.nested_u64(info, "starting_time", "nanoseconds_since_epoch", what)?;
    let message_count = ctx.u64_field(info, "message_count", what)?;
    let topics = parse_topics(&ctx, ctx.field(info, "topics_with_message_count", what)?)?;
    let relative_file_paths =
        parse_relative_file_paths(&ctx, ctx.field(info, "relative_file_paths", what)?)?;
    let files = parse_files(&ctx, info.get("files"))?;
    let custom_data = parse_custom_data(&ctx, info.get("custom_data"))?;
    let ros_distro = match info.get("ros_distro") {
        None | Some(Value::Null) => None,
        Some(v) => Some(scalar_string(v).ok_or_else(|| ctx.err("ros_distro: expected a string"))?),
    };

    Ok(BagMetadata {
        version,
        storage_identifier,
        duration_ns,
        starting_time_ns,
        message_count,
        topics,
        compression_format: ctx.opt_str_field(info, "compression_format", what)?,
        compression_mode: ctx.opt_str_field(info, "compression_mode", what)?,
        relative_file_paths,
        files,
        custom_data,
        ros_distro,
    })
}

/// `version`, which must be one this crate reads.
fn parse_version(ctx: &Ctx<'_>, info: &Value, what: &str) -> Result<u32> {
    let version_node = ctx.field(info, "version", what)?;
    let version = version_node
        .as_i64()
        .ok_or_else(|| ctx.err("version: expected an integer"))?;
    if !(MIN_VERSION..=MAX_VERSION).contains(&version) {
        return Err(BagError::UnsupportedVersion {
            path: ctx.path.to_path_buf(),
            version,
        });
    }
    // In range, so the cast cannot truncate.
    Ok(version as u32)
}

/// `topics_with_message_count`: a list (or null) of topic metadata and counts.
fn parse_topics(ctx: &Ctx<'_>, node: &Value) -> Result<Vec<MetaTopic>> {
    let mut topics = Vec::new();
    match node {
        Value::Null => {}
        Value::Sequence(items) => {
            for (i, item) in items.iter().enumerate() {
                let what = format!("topics_with_message_count[{i}]");
                let tm = ctx.field(item, "topic_metadata", &what)?;
                let what_tm = format!("{what}.topic_metadata");
                topics.push(MetaTopic {
                    name: ctx.str_field(tm, "name", &what_tm)?,
                    type_name: ctx.str_field(tm, "type", &what_tm)?,
                    serialization_format: ctx.str_field(tm, "serialization_format", &what_tm)?,
                    offered_qos_profiles: qos_string(
                        ctx,
                        tm.get("offered_qos_profiles"),
                        &what_tm,
                    )?,
                    type_description_hash: ctx.opt_str_field(
                        tm,
                        "type_description_hash",
                        &what_tm,
                    )?,
                    message_count: ctx.u64_field(item, "message_count", &what)?,
                });
            }
        }
        _ => return Err(ctx.err("topics_with_message_count: expected a list")),
    }
    Ok(topics)
}

/// `relative_file_paths`: a list (or null) of strings.
fn parse_relative_file_paths(ctx: &Ctx<'_>, node: &Value) -> Result<Vec<String>> {
    let mut relative_file_paths = Vec::new();
    match node {
        Value::Null => {}
        Value::Sequence(items) => {
            for item in items {
                relative_file_paths.push(
                    scalar_string(item)
                        .ok_or_else(|| ctx.err("relative_file_paths: expected strings"))?,
                );
            }
        }
        _ => return Err(ctx.err("relative_file_paths: expected a list")),
    }
    Ok(relative_file_paths)
}

/// `files` (version 5 and later; absent or null before): per file, its path, time range and
/// message count.
fn parse_files(ctx: &Ctx<'_>, node: Option<&Value>) -> Result<Vec<MetaFile>> {
    let mut files = Vec::new();
    match node {
        None | Some(Value::Null) => {}
        Some(Value::Sequence(items)) => {
            for (i, item) in items.iter().enumerate() {
                let what = format!("files[{i}]");
                files.push(MetaFile {
                    path: ctx.str_field(item, "path", &what)?,
                    starting_time_ns: ctx.nested_u64(
                        item,
                        "starting_time",
                        "nanoseconds_since_epoch",
                        &what,
                    )?,
                    duration_ns: ctx.nested_u64(item, "duration", "nanoseconds", &what)?,
                    message_count: ctx.u64_field(item, "message_count", &what)?,
                });
            }
        }
        Some(_) => return Err(ctx.err("files: expected a list")),
    }
    Ok(files)
}

/// `custom_data`: a mapping (absent or null: empty) of scalars, kept as text.
fn parse_custom_data(ctx: &Ctx<'_>, node: Option<&Value>) -> Result<BTreeMap<String, String>> {
    let mut custom_data = BTreeMap::new();
    match node {
        None | Some(Value::Null) => {}
        Some(Value::Mapping(map)) => {
            for (k, v) in map {
                let (Some(k), Some(v)) = (scalar_string(k), scalar_string(v)) else {
                    return Err(ctx.err("custom_data: expected string keys and values"));
                };
                custom_data.insert(k, v);
            }
        }
        Some(_) => return Err(ctx.err("custom_data: expected a mapping")),
    }
    Ok(custom_data)
}

// ---- writing (version 9) ----

#[derive(Serialize)]
struct OutRoot<'a> {
    rosbag2_bagfile_information: OutInfo<'a>,
}

#[derive(Serialize)]
struct Nanoseconds {
    nanoseconds: u64,
}

#[derive(Serialize)]
struct SinceEpoch {
    nanoseconds_since_epoch: u64,
}

#[derive(Serialize)]
struct OutInfo<'a> {
    version: u32,
    storage_identifier: &'a str,
    duration: Nanoseconds,
    starting_time: SinceEpoch,
    message_count: u64,
    topics_with_message_count: Vec<OutTopicCount<'a>>,
    compression_format: &'a str,
    compression_mode: &'a str,
    relative_file_paths: &'a [String],
    files: Vec<OutFile<'a>>,
    custom_data: &'a BTreeMap<String, String>,
    ros_distro: &'a str,
}

#[derive(Serialize)]
struct OutTopicCount<'a> {
    topic_metadata: OutTopic<'a>,
    message_count: u64,
}

#[derive(Serialize)]
struct OutTopic<'a> {
    name: &'a str,
    #[serde(rename = "type")]
    type_name: &'a str,
    serialization_format: &'a str,
    offered_qos_profiles: Value,
    type_description_hash: &'a str,
}

#[derive(Serialize)]
struct OutFile<'a> {
    path: &'a str,
    starting_time: SinceEpoch,
    duration: Nanoseconds,
    message_count: u64,
}

/// Parses a QoS string (a YAML list, or empty) into the list node version 9 writes.
pub(crate) fn qos_node(qos: &str) -> std::result::Result<Value, String> {
    if qos.trim().is_empty() {
        return Ok(Value::Sequence(Vec::new()));
    }
    let v: Value = serde_yaml_ng::from_str(qos).map_err(|e| e.to_string())?;
    match v {
        Value::Sequence(_) => Ok(v),
        _ => Err("offered_qos_profiles must be a YAML list of QoS profiles".to_string()),
    }
}

/// Serialises `meta` as a version-9 `metadata.yaml`, fields in rosbag2's order.
pub(crate) fn to_yaml(meta: &BagMetadata, path: &Path) -> Result<String> {
    let mut topics = Vec::with_capacity(meta.topics.len());
    for t in &meta.topics {
        let qos = qos_node(&t.offered_qos_profiles).map_err(|reason| BagError::InvalidTopic {
            path: path.to_path_buf(),
            name: t.name.clone(),
            reason,
        })?;
        topics.push(OutTopicCount {
            topic_metadata: OutTopic {
                name: &t.name,
                type_name: &t.type_name,
                serialization_format: &t.serialization_format,
                offered_qos_profiles: qos,
                type_description_hash: &t.type_description_hash,
            },
            message_count: t.message_count,
        });
    }
    let root = OutRoot {
        rosbag2_bagfile_information: OutInfo {
            version: meta.version,
            storage_identifier: &meta.storage_identifier,
            duration: Nanoseconds {
                nanoseconds: meta.duration_ns,
            },
            starting_time: SinceEpoch {
                nanoseconds_since_epoch: meta.starting_time_ns,
            },
            message_count: meta.message_count,
            topics_with_message_count: topics,
            compression_format: &meta.compression_format,
            compression_mode: &meta.compression_mode,
            relative_file_paths: &meta.relative_file_paths,
            files: meta
                .files
                .iter()
                .map(|f| OutFile {
                    path: &f.path,
                    starting_time: SinceEpoch {
                        nanoseconds_since_epoch: f.starting_time_ns,
                    },
                    duration: Nanoseconds {
                        nanoseconds: f.duration_ns,
                    },
                    message_count: f.message_count,
                })
                .collect(),
            custom_data: &meta.custom_data,
            ros_distro: meta.ros_distro.as_deref().unwrap_or(""),
        },
    };
    serde_yaml_ng::to_string(&root).map_err(|e| BagError::metadata(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const V9: &str = r#"
rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 10
  starting_time:
    nanoseconds_since_epoch: 100
  message_count: 2
  topics_with_message_count:
    - topic_metadata:
        name: /a
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 10
            reliability: reliable
        type_description_hash: RIHS01_abc
      message_count: 2
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - x_0.mcap
  files:
    - path: x_0.mcap
      starting_time:
        nanoseconds_since_epoch: 100
      duration:
        nanoseconds: 10
      message_count: 2
  custom_data:
    synthetic: true
    seed: 7
  ros_distro: jazzy
"#;

    #[test]
    fn parses_v9_with_qos_list() {
        let m = parse(Path::new("m.yaml"), V9).unwrap();
        assert_eq!(m.version, 9);
        assert_eq!(m.topics.len(), 1);
        assert!(m.topics[0]
            .offered_qos_profiles
            .starts_with("- history: keep_last\n  depth: 10"));
        assert_eq!(m.topics[0].type_description_hash, "RIHS01_abc");
        assert_eq!(m.custom_data["synthetic"], "true");
        assert_eq!(m.custom_data["seed"], "7");
        assert_eq!(m.ros_distro.as_deref(), Some("jazzy"));
        assert_eq!(m.files[0].message_count, 2);
    }

    #[test]
    fn round_trips_through_writer() {
        let m = parse(Path::new("m.yaml"), V9).unwrap();
        let text = to_yaml(&m, Path::new("m.yaml")).unwrap();
        let back = parse(Path::new("m.yaml"), &text).unwrap();
        assert_eq!(m, back);
    }

    #[test]
    fn rejects_versions_out_of_range() {
        for v in [3, 10, -1] {
            let text = V9.replace("version: 9", &format!("version: {v}"));
            let err = parse(Path::new("m.yaml"), &text).unwrap_err();
            assert!(
                matches!(err, BagError::UnsupportedVersion { version, .. } if version == v),
                "{err}"
            );
        }
    }

    #[test]
    fn missing_field_is_a_typed_error() {
        let text = V9.replace("  message_count: 2\n  topics", "  topics");
        let err = parse(Path::new("m.yaml"), &text).unwrap_err();
        assert!(matches!(err, BagError::Metadata { .. }), "{err}");
        assert!(err.to_string().contains("message_count"), "{err}");
    }

    #[test]
    fn garbage_is_a_typed_error() {
        for text in ["", "[1, 2", "rosbag2_bagfile_information: 3", "\u{0}\u{1}"] {
            let err = parse(Path::new("dir/m.yaml"), text).unwrap_err();
            assert!(
                matches!(&err, BagError::Metadata { path, .. } if path == Path::new("dir/m.yaml")),
                "{text:?}: {err:?}"
            );
            assert!(
                err.to_string().starts_with("dir/m.yaml: "),
                "{text:?}: {err}"
            );
        }
    }
}
