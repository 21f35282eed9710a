//! [`BagWriter`]: one MCAP file in rosbag2's layout plus a version-9 `metadata.yaml`,
//! following `rosbag2_storage_mcap/src/mcap_storage.cpp`.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{BagError, Result};
use crate::metadata::{self, BagMetadata, MetaFile, MetaTopic};

/// Chunk compression of the MCAP file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// Chunks stored as they are.
    None,
    /// LZ4 frames.
    Lz4,
    /// Zstandard (the default, as `ros2 bag record --storage-preset-profile zstd_fast`).
    #[default]
    Zstd,
}

/// Options of [`BagWriter::create`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriteOptions {
    /// Chunk compression. Default zstd.
    pub compression: Compression,
    /// Target uncompressed chunk size in bytes. Default 768 KiB (the MCAP writers' default).
    pub chunk_size: u64,
    /// `custom_data` of `metadata.yaml` (the simulator records `synthetic: true`).
    pub custom_data: BTreeMap<String, String>,
    /// `ros_distro` of `metadata.yaml`. Default empty.
    pub ros_distro: String,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions {
            compression: Compression::Zstd,
            chunk_size: 768 * 1024,
            custom_data: BTreeMap::new(),
            ros_distro: String::new(),
        }
    }
}

/// A topic to record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicSpec {
    /// Topic name, e.g. `/xServTopic`.
    pub name: String,
    /// ROS type, e.g. `xela_server_ros2/msg/SensStream`.
    pub type_name: String,
    /// Full `ros2msg` text with dependencies (see [`crate::concat_message_definitions`]);
    /// empty if unknown (then the schema encoding is `unknown`, as rosbag2 writes it).
    pub message_definition: String,
    /// rosbag2 QoS text, a YAML list (see [`crate::default_qos_profile_yaml`]); may be empty.
    pub offered_qos_profiles: String,
}

impl TopicSpec {
    /// A topic spec from its four parts.
    pub fn new(
        name: impl Into<String>,
        type_name: impl Into<String>,
        message_definition: impl Into<String>,
        offered_qos_profiles: impl Into<String>,
    ) -> Self {
        TopicSpec {
            name: name.into(),
            type_name: type_name.into(),
            message_definition: message_definition.into(),
            offered_qos_profiles: offered_qos_profiles.into(),
        }
    }
}

/// Handle of a topic added to a [`BagWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TopicId(usize);

impl TopicId {
    /// Position of the topic in the order it was added (and in the written bag's topics).
    pub fn index(self) -> usize {
        self.0
    }
}

struct WrittenTopic {
    spec: TopicSpec,
    channel_id: u16,
    count: u64,
}

/// Writes a rosbag2 bag folder `<dir>/` with `<dirname>_0.mcap` and `metadata.yaml`.
/// Nothing depends on the clock or on randomness: the same calls give the same bytes.
pub struct BagWriter {
    dir: PathBuf,
    file_path: PathBuf,
    file_name: String,
    mcap: mcap::Writer<BufWriter<File>>,
    topics: Vec<WrittenTopic>,
    schemas: HashMap<(String, String), u16>,
    range: Option<(u64, u64)>,
    opts: WriteOptions,
}

impl std::fmt::Debug for BagWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagWriter")
            .field("file", &self.file_path)
            .field("topics", &self.topics.len())
            .finish_non_exhaustive()
    }
}

impl BagWriter {
    /// Creates the bag folder `dir` (it must not exist, or be empty) and opens its MCAP file.
    pub fn create(dir: impl AsRef<Path>, opts: WriteOptions) -> Result<BagWriter> {
        let dir = dir.as_ref().to_path_buf();
        if dir.exists() {
            let mut entries = std::fs::read_dir(&dir).map_err(|e| BagError::io(&dir, e))?;
            if entries.next().is_some() {
                return Err(BagError::OutputExists { path: dir });
            }
        } else {
            std::fs::create_dir_all(&dir).map_err(|e| BagError::io(&dir, e))?;
        }
        let Some(stem) = dir.file_name().and_then(|n| n.to_str()) else {
            return Err(BagError::io(
                &dir,
                std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "bag folder needs a UTF-8 name",
                ),
            ));
        };
        let file_name = format!("{stem}_0.mcap");
        let file_path = dir.join(&file_name);
        let file = File::create(&file_path).map_err(|e| BagError::io(&file_path, e))?;
        let compression = match opts.compression {
            Compression::None => None,
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::Zstd => Some(mcap::Compression::Zstd),
        };
        let mcap_opts = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("tactile-bag {}", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            .chunk_size(Some(opts.chunk_size.max(1)))
            // Multithreaded zstd output depends on the thread count: keep one thread so the
            // bytes do not depend on the machine.
            .compression_threads(0);
        let mcap = mcap_opts
            .create(BufWriter::new(file))
            .map_err(|e| mcap_err(&file_path, e))?;
        Ok(BagWriter {
            dir,
            file_path,
            file_name,
            mcap,
            topics: Vec::new(),
            schemas: HashMap::new(),
            range: None,
            opts,
        })
    }

    /// Adds a topic: an MCAP schema for its type (shared by topics of the same type and
    /// definition) and a channel with `offered_qos_profiles` and `topic_type_hash` metadata.
    pub fn add_topic(&mut self, spec: TopicSpec) -> Result<TopicId> {
        let invalid = |reason: &str| BagError::InvalidTopic {
            path: self.file_path.clone(),
            name: spec.name.clone(),
            reason: reason.to_string(),
        };
        if spec.name.is_empty() {
            return Err(invalid("empty topic name"));
        }
        if spec.type_name.is_empty() {
            return Err(invalid("empty type name"));
        }
        if self.topics.iter().any(|t| t.spec.name == spec.name) {
            return Err(BagError::DuplicateTopic {
                path: self.file_path.clone(),
                name: spec.name,
            });
        }
        if self.topics.len() >= usize::from(u16::MAX) {
            return Err(invalid("too many topics for one MCAP file"));
        }
        metadata::qos_node(&spec.offered_qos_profiles).map_err(|r| invalid(&r))?;

        let key = (spec.type_name.clone(), spec.message_definition.clone());
        let schema_id = match self.schemas.get(&key) {
            Some(&id) => id,
            None => {
                let encoding = if spec.message_definition.is_empty() {
                    "unknown"
                } else {
                    "ros2msg"
                };
                let id = self
                    .mcap
                    .add_schema(
                        &spec.type_name,
                        encoding,
                        spec.message_definition.as_bytes(),
                    )
                    .map_err(|e| mcap_err(&self.file_path, e))?;
                self.schemas.insert(key, id);
                id
            }
        };
        let mut meta = BTreeMap::new();
        meta.insert(
            "offered_qos_profiles".to_string(),
            spec.offered_qos_profiles.clone(),
        );
        meta.insert("topic_type_hash".to_string(), String::new());
        let channel_id = self
            .mcap
            .add_channel(schema_id, &spec.name, "cdr", &meta)
            .map_err(|e| mcap_err(&self.file_path, e))?;
        self.topics.push(WrittenTopic {
            spec,
            channel_id,
            count: 0,
        });
        Ok(TopicId(self.topics.len() - 1))
    }

    /// Writes one message (serialized CDR with its encapsulation header); publish time is
    /// set to the log time. Messages may come in any time order.
    pub fn write(&mut self, topic: TopicId, log_time_ns: u64, data: &[u8]) -> Result<()> {
        let Some(t) = self.topics.get_mut(topic.0) else {
            return Err(BagError::UnknownTopicId {
                path: self.file_path.clone(),
                id: topic.0,
            });
        };
        let header = mcap::records::MessageHeader {
            channel_id: t.channel_id,
            sequence: 0,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.mcap
            .write_to_known_channel(&header, data)
            .map_err(|e| mcap_err(&self.file_path, e))?;
        t.count += 1;
        self.range = Some(match self.range {
            None => (log_time_ns, log_time_ns),
            Some((a, b)) => (a.min(log_time_ns), b.max(log_time_ns)),
        });
        Ok(())
    }

    /// Finishes the MCAP file (summary, indexes, a `rosbag2` metadata record as rosbag2 writes
    /// it) and writes `metadata.yaml`. Returns the bag folder.
    pub fn finish(mut self) -> Result<PathBuf> {
        let (start, end) = self.range.unwrap_or((0, 0));
        let total: u64 = self.topics.iter().map(|t| t.count).sum();
        let meta = BagMetadata {
            version: metadata::WRITE_VERSION,
            storage_identifier: "mcap".to_string(),
            duration_ns: end - start,
            starting_time_ns: start,
            message_count: total,
            topics: self
                .topics
                .iter()
                .map(|t| MetaTopic {
                    name: t.spec.name.clone(),
                    type_name: t.spec.type_name.clone(),
                    serialization_format: "cdr".to_string(),
                    offered_qos_profiles: t.spec.offered_qos_profiles.clone(),
                    type_description_hash: String::new(),
                    message_count: t.count,
                })
                .collect(),
            compression_format: String::new(),
            compression_mode: String::new(),
            relative_file_paths: vec![self.file_name.clone()],
            files: vec![MetaFile {
                path: self.file_name.clone(),
                starting_time_ns: start,
                duration_ns: end - start,
                message_count: total,
            }],
            custom_data: self.opts.custom_data.clone(),
            ros_distro: Some(self.opts.ros_distro.clone()),
        };
        let meta_path = self.dir.join("metadata.yaml");
        let yaml = metadata::to_yaml(&meta, &meta_path)?;

        let mut record = BTreeMap::new();
        record.insert("serialized_metadata".to_string(), yaml.clone());
        self.mcap
            .write_metadata(&mcap::records::Metadata {
                name: "rosbag2".to_string(),
                metadata: record,
            })
            .map_err(|e| mcap_err(&self.file_path, e))?;
        self.mcap
            .finish()
            .map_err(|e| mcap_err(&self.file_path, e))?;
        let file_path = self.file_path.clone();
        let buffered = self.mcap.into_inner();
        let file = buffered
            .into_inner()
            .map_err(|e| BagError::io(&file_path, e.into_error()))?;
        file.sync_all().map_err(|e| BagError::io(&file_path, e))?;

        let mut f = File::create(&meta_path).map_err(|e| BagError::io(&meta_path, e))?;
        f.write_all(yaml.as_bytes())
            .and_then(|()| f.sync_all())
            .map_err(|e| BagError::io(&meta_path, e))?;
        Ok(self.dir)
    }
}

fn mcap_err(path: &Path, source: mcap::McapError) -> BagError {
    BagError::Mcap {
        file: path.to_path_buf(),
        source,
    }
}
