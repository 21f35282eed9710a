//! [`Bag`]: opening a bag folder or a single file, and merging the message streams of its
//! files into one log-time-ordered stream.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::{Component, Path, PathBuf};

use crate::error::{BagError, Result};
use crate::mcap_file::{self, McapScan, McapStream};
use crate::metadata::{self, BagMetadata};
use crate::sqlite_file::{self, SqliteStream};
use crate::{Message, Storage, TopicInfo};

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";
const ZSTD_MAGIC: &[u8] = &[0x28, 0xb5, 0x2f, 0xfd];

/// Limits for reading untrusted bags.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadOptions {
    /// Largest record (MCAP record or chunk, compressed or not; sqlite message; decompressed
    /// message) accepted, in bytes. Default 256 MiB.
    pub max_record_len: u64,
    /// Most files a bag may list. Default 10 000.
    pub max_bag_files: usize,
    /// Largest `metadata.yaml` read, in bytes. Default 16 MiB.
    pub max_metadata_len: u64,
    /// For MCAP files without chunk indexes (read linearly): how much message data is buffered
    /// to put messages in log-time order. Files smaller than this come out exactly ordered.
    /// Default 64 MiB.
    pub reorder_window_bytes: u64,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            max_record_len: 256 << 20,
            max_bag_files: 10_000,
            max_metadata_len: 16 << 20,
            reorder_window_bytes: 64 << 20,
        }
    }
}

/// How message data is compressed (rosbag2_compression).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Compression {
    None,
    /// Each message's data is a zstd frame.
    MessageZstd,
    /// Each file is one zstd stream (`*.mcap.zstd`).
    FileZstd,
}

enum FileKind {
    Mcap {
        scan: Box<McapScan>,
        compressed: bool,
        channel_topics: HashMap<u16, usize>,
    },
    Sqlite {
        topic_ids: HashMap<i64, usize>,
    },
}

struct BagFile {
    path: PathBuf,
    /// Earliest log time in the file (0 when unknown): the file's stream is opened only when
    /// the merge reaches this time.
    start_ns: u64,
    kind: FileKind,
}

/// An opened rosbag2 bag. Opening reads the metadata and each file's summary (or its topics
/// table); messages are read only when iterated.
pub struct Bag {
    path: PathBuf,
    storage: Storage,
    topics: Vec<TopicInfo>,
    files: Vec<BagFile>,
    file_paths: Vec<PathBuf>,
    start_ns: Option<u64>,
    end_ns: Option<u64>,
    message_count: u64,
    metadata_version: Option<u32>,
    ros_distro: Option<String>,
    custom_data: BTreeMap<String, String>,
    compression: Compression,
    opts: ReadOptions,
}

impl std::fmt::Debug for Bag {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bag")
            .field("path", &self.path)
            .field("storage", &self.storage)
            .field("topics", &self.topics)
            .field("files", &self.file_paths)
            .field("message_count", &self.message_count)
            .finish_non_exhaustive()
    }
}

fn sniff(path: &Path) -> Result<Vec<u8>> {
    let mut f = File::open(path).map_err(|e| BagError::io(path, e))?;
    let mut buf = Vec::with_capacity(16);
    f.by_ref()
        .take(16)
        .read_to_end(&mut buf)
        .map_err(|e| BagError::io(path, e))?;
    Ok(buf)
}

/// Storage and file compression of a bare file, from its first bytes and its name.
fn detect(path: &Path) -> Result<(Storage, bool)> {
    let head = sniff(path)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if head.starts_with(MCAP_MAGIC) {
        Ok((Storage::Mcap, false))
    } else if head.starts_with(SQLITE_MAGIC) {
        Ok((Storage::Sqlite3, false))
    } else if head.starts_with(ZSTD_MAGIC) && name.ends_with(".mcap.zstd") {
        Ok((Storage::Mcap, true))
    } else if head.starts_with(ZSTD_MAGIC) {
        Err(BagError::UnsupportedCompression {
            path: path.to_path_buf(),
            what: "zstd-compressed file that is not *.mcap.zstd".into(),
        })
    } else if name.ends_with(".mcap") || name.ends_with(".db3") {
        Err(BagError::corrupt(
            path,
            "file does not start with the MCAP or SQLite magic",
        ))
    } else {
        Err(BagError::NotABag {
            path: path.to_path_buf(),
        })
    }
}

/// Checks a `relative_file_paths` entry and joins it to the bag folder.
fn resolve(dir: &Path, meta_path: &Path, entry: &str) -> Result<PathBuf> {
    let escapes = || BagError::PathEscapes {
        path: meta_path.to_path_buf(),
        entry: entry.to_string(),
    };
    let rel = Path::new(entry);
    let mut normal = 0;
    for c in rel.components() {
        match c {
            Component::Normal(_) => normal += 1,
            Component::CurDir => {}
            Component::ParentDir | Component::RootDir | Component::Prefix(_) => {
                return Err(escapes())
            }
        }
    }
    if normal == 0 {
        return Err(escapes());
    }
    let full = dir.join(rel);
    // A link inside the folder that points outside it escapes too.
    if let (Ok(real_dir), Ok(real_full)) = (dir.canonicalize(), full.canonicalize()) {
        if !real_full.starts_with(&real_dir) {
            return Err(escapes());
        }
    }
    Ok(full)
}

fn compression_of(meta: &BagMetadata, meta_path: &Path) -> Result<Compression> {
    let mode = meta.compression_mode.to_ascii_lowercase();
    let format = meta.compression_format.to_ascii_lowercase();
    let unsupported = |what: String| BagError::UnsupportedCompression {
        path: meta_path.to_path_buf(),
        what,
    };
    match mode.as_str() {
        "" | "none" => Ok(Compression::None),
        "file" | "message" if format != "zstd" => Err(unsupported(format!(
            "compression_format {:?} (only zstd is read)",
            meta.compression_format
        ))),
        "file" => Ok(Compression::FileZstd),
        "message" => Ok(Compression::MessageZstd),
        _ => Err(unsupported(format!(
            "compression_mode {:?}",
            meta.compression_mode
        ))),
    }
}

impl Bag {
    /// Opens a bag folder (with `metadata.yaml`, or holding `.mcap` / `.db3` files) or a single
    /// `.mcap` / `.db3` file, with default limits.
    pub fn open(path: impl AsRef<Path>) -> Result<Bag> {
        Self::open_with(path, &ReadOptions::default())
    }

    /// Like [`Bag::open`], with explicit limits.
    pub fn open_with(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<Bag> {
        let path = path.as_ref();
        let md = std::fs::metadata(path).map_err(|e| BagError::io(path, e))?;
        if md.is_dir() {
            let meta_path = path.join("metadata.yaml");
            if meta_path.is_file() {
                Self::open_folder(path, &meta_path, opts)
            } else {
                Self::open_bare_folder(path, opts)
            }
        } else {
            Self::open_bare(path, vec![path.to_path_buf()], opts)
        }
    }

    fn open_folder(dir: &Path, meta_path: &Path, opts: &ReadOptions) -> Result<Bag> {
        let file = File::open(meta_path).map_err(|e| BagError::io(meta_path, e))?;
        let mut bytes = Vec::new();
        file.take(opts.max_metadata_len.saturating_add(1))
            .read_to_end(&mut bytes)
            .map_err(|e| BagError::io(meta_path, e))?;
        if bytes.len() as u64 > opts.max_metadata_len {
            return Err(BagError::RecordTooLarge {
                file: meta_path.to_path_buf(),
                len: bytes.len() as u64,
                limit: opts.max_metadata_len,
            });
        }
        let text = String::from_utf8(bytes)
            .map_err(|_| BagError::metadata(meta_path, "not valid UTF-8"))?;
        let meta = metadata::parse(meta_path, &text)?;
        let storage = match meta.storage_identifier.as_str() {
            "mcap" => Storage::Mcap,
            "sqlite3" => Storage::Sqlite3,
            other => {
                return Err(BagError::UnsupportedStorage {
                    path: meta_path.to_path_buf(),
                    id: other.to_string(),
                })
            }
        };
        let compression = compression_of(&meta, meta_path)?;
        if compression == Compression::FileZstd && storage == Storage::Sqlite3 {
            return Err(BagError::UnsupportedCompression {
                path: meta_path.to_path_buf(),
                what: "zstd file compression of sqlite3 bags".into(),
            });
        }
        if meta.relative_file_paths.len() > opts.max_bag_files {
            return Err(BagError::TooManyFiles {
                path: meta_path.to_path_buf(),
                count: meta.relative_file_paths.len(),
                limit: opts.max_bag_files,
            });
        }
        let mut paths = Vec::with_capacity(meta.relative_file_paths.len());
        for entry in &meta.relative_file_paths {
            let full = resolve(dir, meta_path, entry)?;
            if !full.is_file() {
                return Err(BagError::NotFound { path: full });
            }
            paths.push(full);
        }
        let topics = meta
            .topics
            .iter()
            .map(|t| TopicInfo {
                name: t.name.clone(),
                type_name: t.type_name.clone(),
                serialization_format: t.serialization_format.clone(),
                offered_qos_profiles: t.offered_qos_profiles.clone(),
                type_description_hash: t.type_description_hash.clone(),
                message_definition: None,
                message_count: t.message_count,
            })
            .collect();
        let mut bag = Bag {
            path: dir.to_path_buf(),
            storage,
            topics,
            files: Vec::new(),
            file_paths: paths.clone(),
            start_ns: (meta.message_count > 0).then_some(meta.starting_time_ns),
            end_ns: (meta.message_count > 0)
                .then_some(meta.starting_time_ns.saturating_add(meta.duration_ns)),
            message_count: meta.message_count,
            metadata_version: Some(meta.version),
            ros_distro: meta.ros_distro.clone(),
            custom_data: meta.custom_data.clone(),
            compression,
            opts: opts.clone(),
        };
        let file_compressed = compression == Compression::FileZstd;
        for p in paths {
            bag.add_file(p, file_compressed, false)?;
        }
        Ok(bag)
    }

    fn open_bare_folder(dir: &Path, opts: &ReadOptions) -> Result<Bag> {
        let entries = std::fs::read_dir(dir).map_err(|e| BagError::io(dir, e))?;
        let mut files = Vec::new();
        for entry in entries {
            let entry = entry.map_err(|e| BagError::io(dir, e))?;
            let p = entry.path();
            let name = entry.file_name().to_string_lossy().to_lowercase();
            if p.is_file()
                && (name.ends_with(".mcap")
                    || name.ends_with(".db3")
                    || name.ends_with(".mcap.zstd"))
            {
                files.push(p);
            }
            if files.len() > opts.max_bag_files {
                return Err(BagError::TooManyFiles {
                    path: dir.to_path_buf(),
                    count: files.len(),
                    limit: opts.max_bag_files,
                });
            }
        }
        if files.is_empty() {
            return Err(BagError::metadata(
                dir.join("metadata.yaml"),
                "no metadata.yaml and no .mcap or .db3 file in the folder",
            ));
        }
        files.sort();
        Self::open_bare(dir, files, opts)
    }

    /// Opens files without `metadata.yaml`: everything comes from the files themselves.
    fn open_bare(root: &Path, files: Vec<PathBuf>, opts: &ReadOptions) -> Result<Bag> {
        let mut bag: Option<Bag> = None;
        for p in files {
            let (storage, compressed) = detect(&p)?;
            let b = bag.get_or_insert_with(|| Bag {
                path: root.to_path_buf(),
                storage,
                topics: Vec::new(),
                files: Vec::new(),
                file_paths: Vec::new(),
                start_ns: None,
                end_ns: None,
                message_count: 0,
                metadata_version: None,
                ros_distro: None,
                custom_data: BTreeMap::new(),
                compression: if compressed {
                    Compression::FileZstd
                } else {
                    Compression::None
                },
                opts: opts.clone(),
            });
            if b.storage != storage {
                return Err(BagError::UnsupportedStorage {
                    path: p,
                    id: format!("{storage} mixed with {} in one bag", b.storage),
                });
            }
            b.file_paths.push(p.clone());
            b.add_file(p, compressed, true)?;
        }
        bag.ok_or_else(|| BagError::NotFound {
            path: root.to_path_buf(),
        })
    }

    /// Index of topic `name`, adding it when the metadata did not list it.
    fn topic_for(&mut self, name: &str, make: impl FnOnce() -> TopicInfo) -> usize {
        match self.topic_index(name) {
            Some(i) => i,
            None => {
                self.topics.push(make());
                self.topics.len() - 1
            }
        }
    }

    fn extend_time(&mut self, range: Option<(u64, u64)>) {
        if let Some((a, b)) = range {
            self.start_ns = Some(self.start_ns.map_or(a, |s| s.min(a)));
            self.end_ns = Some(self.end_ns.map_or(b, |e| e.max(b)));
        }
    }

    /// Reads one file's topics; `bare`: no metadata.yaml, so counts and times come from here.
    fn add_file(&mut self, path: PathBuf, compressed: bool, bare: bool) -> Result<()> {
        match self.storage {
            Storage::Mcap => {
                let scan = mcap_file::scan(&path, compressed, &self.opts)?;
                let mut channel_topics = HashMap::new();
                for ch in &scan.channels {
                    let idx = self.topic_for(&ch.topic, || TopicInfo {
                        name: ch.topic.clone(),
                        type_name: ch.schema_name.clone(),
                        serialization_format: ch.message_encoding.clone(),
                        offered_qos_profiles: ch
                            .metadata
                            .get("offered_qos_profiles")
                            .cloned()
                            .unwrap_or_default(),
                        type_description_hash: ch
                            .metadata
                            .get("topic_type_hash")
                            .cloned()
                            .unwrap_or_default(),
                        message_definition: None,
                        message_count: 0,
                    });
                    let topic = &mut self.topics[idx];
                    if topic.message_definition.is_none() && !ch.schema_data.is_empty() {
                        topic.message_definition = String::from_utf8(ch.schema_data.clone()).ok();
                    }
                    if topic.type_description_hash.is_empty() {
                        if let Some(h) = ch.metadata.get("topic_type_hash") {
                            topic.type_description_hash = h.clone();
                        }
                    }
                    if bare {
                        let n = scan.counts.get(&ch.id).copied().unwrap_or(0);
                        topic.message_count = topic.message_count.saturating_add(n);
                        self.message_count = self.message_count.saturating_add(n);
                    }
                    channel_topics.insert(ch.id, idx);
                }
                if bare {
                    self.extend_time(scan.time_range);
                }
                self.files.push(BagFile {
                    path,
                    start_ns: scan.time_range.map_or(0, |r| r.0),
                    kind: FileKind::Mcap {
                        scan: Box::new(scan),
                        compressed,
                        channel_topics,
                    },
                });
            }
            Storage::Sqlite3 => {
                let scan = sqlite_file::scan(&path, bare)?;
                let mut topic_ids = HashMap::new();
                for t in &scan.topics {
                    let idx = self.topic_for(&t.name, || TopicInfo {
                        name: t.name.clone(),
                        type_name: t.type_name.clone(),
                        serialization_format: t.serialization_format.clone(),
                        offered_qos_profiles: t.offered_qos_profiles.clone(),
                        type_description_hash: t.type_description_hash.clone(),
                        message_definition: None,
                        message_count: 0,
                    });
                    let topic = &mut self.topics[idx];
                    if topic.message_definition.is_none() {
                        topic.message_definition = t.message_definition.clone();
                    }
                    if let Some(counts) = &scan.counts {
                        let n = counts.get(&t.id).copied().unwrap_or(0);
                        topic.message_count = topic.message_count.saturating_add(n);
                        self.message_count = self.message_count.saturating_add(n);
                    }
                    topic_ids.insert(t.id, idx);
                }
                if bare {
                    self.extend_time(scan.time_range);
                    if self.ros_distro.is_none() {
                        self.ros_distro = scan.ros_distro.clone();
                    }
                }
                self.files.push(BagFile {
                    path,
                    start_ns: scan.time_range.map_or(0, |r| r.0),
                    kind: FileKind::Sqlite { topic_ids },
                });
            }
        }
        Ok(())
    }

    /// The folder or file this bag was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Storage plugin of the bag's files.
    pub fn storage(&self) -> Storage {
        self.storage
    }

    /// Topics, in `metadata.yaml` order (then any found only in the files).
    pub fn topics(&self) -> &[TopicInfo] {
        &self.topics
    }

    /// Index of the topic called `name` in [`Bag::topics`].
    pub fn topic_index(&self, name: &str) -> Option<usize> {
        self.topics.iter().position(|t| t.name == name)
    }

    /// Log time of the first message, if the bag has messages.
    pub fn start_time_ns(&self) -> Option<u64> {
        self.start_ns
    }

    /// Log time of the last message, if the bag has messages.
    pub fn end_time_ns(&self) -> Option<u64> {
        self.end_ns
    }

    /// Last minus first log time (0 for an empty bag).
    pub fn duration_ns(&self) -> u64 {
        match (self.start_ns, self.end_ns) {
            (Some(a), Some(b)) => b.saturating_sub(a),
            _ => 0,
        }
    }

    /// Messages in the bag (see [`TopicInfo::message_count`] for where it comes from).
    pub fn message_count(&self) -> u64 {
        self.message_count
    }

    /// The bag's storage files, in `relative_file_paths` order.
    pub fn files(&self) -> &[PathBuf] {
        &self.file_paths
    }

    /// `metadata.yaml` version, or `None` when opened without one.
    pub fn metadata_version(&self) -> Option<u32> {
        self.metadata_version
    }

    /// `ros_distro` of `metadata.yaml` (version 8 and later) or of the sqlite `schema` table.
    pub fn ros_distro(&self) -> Option<&str> {
        self.ros_distro.as_deref()
    }

    /// `custom_data` of `metadata.yaml` (version 6 and later); empty if none.
    pub fn custom_data(&self) -> &BTreeMap<String, String> {
        &self.custom_data
    }

    /// The file of a bag that [`crate::chunks::ChunkSource`] can read chunk by chunk: the
    /// bag's only file, an uncompressed `.mcap` with rosbag2 compression off. Whether its
    /// summary suits is for `ChunkSource` to say.
    pub(crate) fn single_mcap(&self) -> Option<(&Path, &McapScan, &HashMap<u16, usize>)> {
        if self.compression != Compression::None {
            return None;
        }
        let [file] = self.files.as_slice() else {
            return None;
        };
        match &file.kind {
            FileKind::Mcap {
                scan,
                compressed: false,
                channel_topics,
            } => Some((&file.path, scan, channel_topics)),
            _ => None,
        }
    }

    /// The limits the bag was opened with.
    pub(crate) fn read_options(&self) -> &ReadOptions {
        &self.opts
    }

    /// All messages in log-time order (ties: file order, then order within the file).
    pub fn messages(&self) -> Result<Messages<'_>> {
        Ok(Messages::new(self, None))
    }

    /// Messages of the given topics (indexes into [`Bag::topics`]) in log-time order.
    pub fn messages_filtered(&self, topics: &[usize]) -> Result<Messages<'_>> {
        Ok(Messages::new(self, Some(self.topic_mask(topics)?)))
    }

    /// Per topic index, whether it is one of `topics`; an unknown index is an error.
    pub(crate) fn topic_mask(&self, topics: &[usize]) -> Result<Vec<bool>> {
        let mut keep = vec![false; self.topics.len()];
        for &t in topics {
            let slot = keep.get_mut(t).ok_or(BagError::UnknownTopic {
                index: t,
                count: self.topics.len(),
            })?;
            *slot = true;
        }
        Ok(keep)
    }
}

enum FileStream {
    Mcap(McapStream),
    Sqlite(Box<SqliteStream>),
}

impl FileStream {
    fn next_message(&mut self) -> Result<Option<Message>> {
        match self {
            FileStream::Mcap(s) => s.next_message(),
            FileStream::Sqlite(s) => s.next_message(),
        }
    }
}

/// Iterator over a bag's messages in log-time order: a k-way merge of the files' streams.
/// A file's stream is opened only once the merge reaches the file's first log time, so a bag
/// split over many files keeps few of them open. After an error it yields `None`.
pub struct Messages<'a> {
    bag: &'a Bag,
    keep: Option<Vec<bool>>,
    /// File indexes by (start time, position).
    order: Vec<usize>,
    next_file: usize,
    streams: Vec<Option<FileStream>>,
    heads: Vec<Option<Message>>,
    /// (log time, file index, slot).
    heap: BinaryHeap<Reverse<(u64, usize, usize)>>,
    /// The error met while pulling the next head, returned after the message before it.
    pending: Option<BagError>,
    failed: bool,
}

impl<'a> Messages<'a> {
    fn new(bag: &'a Bag, keep: Option<Vec<bool>>) -> Self {
        let mut order: Vec<usize> = (0..bag.files.len()).collect();
        order.sort_by_key(|&i| (bag.files[i].start_ns, i));
        Messages {
            bag,
            keep,
            order,
            next_file: 0,
            streams: Vec::new(),
            heads: Vec::new(),
            heap: BinaryHeap::new(),
            pending: None,
            failed: false,
        }
    }

    fn open_stream(&self, file: &BagFile) -> Result<FileStream> {
        Ok(match &file.kind {
            FileKind::Mcap {
                scan,
                compressed,
                channel_topics,
            } => FileStream::Mcap(McapStream::open(
                &file.path,
                scan,
                *compressed,
                channel_topics.clone(),
                &self.bag.opts,
            )?),
            FileKind::Sqlite { topic_ids } => FileStream::Sqlite(Box::new(SqliteStream::open(
                &file.path,
                topic_ids.clone(),
                &self.bag.opts,
            )?)),
        })
    }

    /// Next message of `slot` that passes the topic filter.
    fn pull(&mut self, slot: usize) -> Result<Option<Message>> {
        let Some(stream) = self.streams.get_mut(slot).and_then(Option::as_mut) else {
            return Ok(None);
        };
        loop {
            match stream.next_message()? {
                None => {
                    self.streams[slot] = None;
                    return Ok(None);
                }
                Some(m) => {
                    let wanted = match &self.keep {
                        None => true,
                        Some(keep) => keep.get(m.topic).copied().unwrap_or(false),
                    };
                    if wanted {
                        return Ok(Some(m));
                    }
                }
            }
        }
    }

    fn push_head(&mut self, slot: usize, file: usize) -> Result<()> {
        if let Some(m) = self.pull(slot)? {
            self.heap.push(Reverse((m.log_time_ns, file, slot)));
            self.heads[slot] = Some(m);
        }
        Ok(())
    }

    fn step(&mut self) -> Result<Option<Message>> {
        if let Some(e) = self.pending.take() {
            return Err(e);
        }
        // Open every file that may hold a message at or before the current head.
        while let Some(&file) = self.order.get(self.next_file) {
            let due = match self.heap.peek() {
                None => true,
                Some(Reverse((t, _, _))) => self.bag.files[file].start_ns <= *t,
            };
            if !due {
                break;
            }
            self.next_file += 1;
            let stream = self.open_stream(&self.bag.files[file])?;
            // Reuse a finished slot so the vectors stay as small as the open set.
            let slot = match self.streams.iter().position(Option::is_none) {
                Some(s) if self.heads[s].is_none() => s,
                _ => {
                    self.streams.push(None);
                    self.heads.push(None);
                    self.streams.len() - 1
                }
            };
            self.streams[slot] = Some(stream);
            self.push_head(slot, file)?;
        }
        let Some(Reverse((_, file, slot))) = self.heap.pop() else {
            return Ok(None);
        };
        let Some(mut msg) = self.heads[slot].take() else {
            return Ok(None);
        };
        // A failure reading the message after this one comes after this one: it is handed
        // out first, and the error on the next call.
        if let Err(e) = self.push_head(slot, file) {
            self.pending = Some(e);
        }
        if self.bag.compression == Compression::MessageZstd {
            msg.data = decompress_limited(
                &msg.data,
                self.bag.opts.max_record_len,
                &self.bag.files[file].path,
            )?;
        }
        Ok(Some(msg))
    }
}

fn decompress_limited(data: &[u8], limit: u64, file: &Path) -> Result<Vec<u8>> {
    let decoder = zstd::stream::read::Decoder::new(data).map_err(|e| BagError::io(file, e))?;
    let mut out = Vec::new();
    decoder
        .take(limit.saturating_add(1))
        .read_to_end(&mut out)
        .map_err(|e| BagError::corrupt(file, format!("zstd message data: {e}")))?;
    if out.len() as u64 > limit {
        return Err(BagError::RecordTooLarge {
            file: file.to_path_buf(),
            len: out.len() as u64,
            limit,
        });
    }
    Ok(out)
}

impl Iterator for Messages<'_> {
    type Item = Result<Message>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        match self.step() {
            Ok(m) => m.map(Ok),
            Err(e) => {
                self.failed = true;
                Some(Err(e))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolve_refuses_escapes() {
        let dir = Path::new("/tmp/some-bag");
        let meta = dir.join("metadata.yaml");
        for bad in [
            "../x.mcap",
            "/etc/passwd",
            "a/../../b.mcap",
            "",
            ".",
            "./..",
        ] {
            let err = resolve(dir, &meta, bad).unwrap_err();
            assert!(
                matches!(err, BagError::PathEscapes { .. }),
                "{bad:?}: {err}"
            );
        }
        assert_eq!(
            resolve(dir, &meta, "./b_0.mcap").unwrap(),
            dir.join("./b_0.mcap")
        );
    }

    #[test]
    fn compression_modes() {
        let text = |mode: &str, format: &str| {
            format!(
                "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  \
                 duration: {{nanoseconds: 0}}\n  starting_time: {{nanoseconds_since_epoch: 0}}\n  \
                 message_count: 0\n  topics_with_message_count: []\n  compression_format: {format:?}\n  \
                 compression_mode: {mode:?}\n  relative_file_paths: []\n"
            )
        };
        let p = Path::new("m.yaml");
        let c = |m: &str, f: &str| compression_of(&metadata::parse(p, &text(m, f)).unwrap(), p);
        assert_eq!(c("", "").unwrap(), Compression::None);
        assert_eq!(c("FILE", "zstd").unwrap(), Compression::FileZstd);
        assert_eq!(c("MESSAGE", "zstd").unwrap(), Compression::MessageZstd);
        assert!(matches!(
            c("FILE", "lz4"),
            Err(BagError::UnsupportedCompression { .. })
        ));
    }
}
