//! The one error type of this crate.

use std::path::PathBuf;

/// Everything that can go wrong reading or writing a bag. Each message is one line that names
/// the file (or folder) and the reason.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BagError {
    /// The path does not exist.
    #[error("{}: no such file or folder", path.display())]
    NotFound { path: PathBuf },

    /// Reading or writing a file failed at the operating-system level.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// `metadata.yaml` is missing a field, has a field of the wrong type, or is not YAML.
    #[error("{}: bad metadata: {reason}", path.display())]
    Metadata { path: PathBuf, reason: String },

    /// The metadata version is outside what this crate reads (4 to 9).
    #[error("{}: unsupported rosbag2 metadata version {version} (supported: 4 to 9)", path.display())]
    UnsupportedVersion { path: PathBuf, version: i64 },

    /// A file that is neither MCAP nor SQLite, and no bag folder.
    #[error("{}: not a rosbag2 bag (neither a bag folder with metadata.yaml nor an MCAP or SQLite file)", path.display())]
    NotABag { path: PathBuf },

    /// A storage plugin other than `mcap` or `sqlite3`.
    #[error("{}: unsupported storage identifier {id:?} (supported: mcap, sqlite3)", path.display())]
    UnsupportedStorage { path: PathBuf, id: String },

    /// A compression mode or format this crate does not read or write.
    #[error("{}: unsupported compression: {what}", path.display())]
    UnsupportedCompression { path: PathBuf, what: String },

    /// A file listed in `metadata.yaml` points outside the bag folder (absolute, `..`, or a link).
    #[error("{}: bag file path {entry:?} escapes the bag folder", path.display())]
    PathEscapes { path: PathBuf, entry: String },

    /// More files than [`crate::ReadOptions::max_bag_files`].
    #[error("{}: bag lists {count} files, more than the limit of {limit}", path.display())]
    TooManyFiles {
        path: PathBuf,
        count: usize,
        limit: usize,
    },

    /// The MCAP library reported an error (bad magic, truncated file, bad CRC, ...).
    #[error("{}: mcap: {source}", file.display())]
    Mcap {
        file: PathBuf,
        #[source]
        source: mcap::McapError,
    },

    /// SQLite reported an error, or the `.db3` lacks a table or column rosbag2 writes.
    #[error("{}: sqlite: {source}", file.display())]
    Sqlite {
        file: PathBuf,
        #[source]
        source: rusqlite::Error,
    },

    /// A record or message is larger than [`crate::ReadOptions::max_record_len`].
    #[error("{}: record of {len} bytes exceeds the limit of {limit} bytes", file.display())]
    RecordTooLarge { file: PathBuf, len: u64, limit: u64 },

    /// The file's content is inconsistent (unknown channel, negative timestamp, bad UTF-8, ...).
    #[error("{}: corrupt bag file: {reason}", file.display())]
    Corrupt { file: PathBuf, reason: String },

    /// A topic index passed to [`crate::Bag::messages_filtered`] is out of range.
    #[error("topic index {index} out of range (bag has {count} topics)")]
    UnknownTopic { index: usize, count: usize },

    /// [`crate::BagWriter::write`] was given a topic id this writer did not hand out.
    #[error("{}: unknown topic id {id}", path.display())]
    UnknownTopicId { path: PathBuf, id: usize },

    /// [`crate::BagWriter::add_topic`] was called twice with the same name.
    #[error("{}: topic {name:?} added twice", path.display())]
    DuplicateTopic { path: PathBuf, name: String },

    /// A topic spec given to the writer is unusable (e.g. QoS text that is not a YAML list).
    #[error("{}: topic {name:?}: {reason}", path.display())]
    InvalidTopic {
        path: PathBuf,
        name: String,
        reason: String,
    },

    /// The thread of a [`crate::ReadAhead`] ended without finishing the bag (it panicked, or
    /// could not be started).
    #[error("{}: reading thread failed: {reason}", path.display())]
    ReadThread { path: PathBuf, reason: String },

    /// The output folder already exists and is not empty.
    #[error("{}: output folder exists and is not empty", path.display())]
    OutputExists { path: PathBuf },
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, BagError>;

/// The message of a caught panic (`catch_unwind`, `JoinHandle::join`), or `fallback`.
pub(crate) fn panic_text(panic: &(dyn std::any::Any + Send), fallback: &str) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| fallback.into())
}

impl BagError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        let path = path.into();
        if source.kind() == std::io::ErrorKind::NotFound {
            BagError::NotFound { path }
        } else {
            BagError::Io { path, source }
        }
    }

    pub(crate) fn corrupt(file: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        BagError::Corrupt {
            file: file.into(),
            reason: reason.into(),
        }
    }

    pub(crate) fn metadata(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        BagError::Metadata {
            path: path.into(),
            reason: reason.into(),
        }
    }
}
