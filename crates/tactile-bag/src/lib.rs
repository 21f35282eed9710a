//! Read and write rosbag2 bags, with no DDS and no async runtime.
//!
//! Reading ([`Bag`]): a bag folder with `metadata.yaml` (versions 4 to 9) or a single `.mcap` /
//! `.db3` file; storage `mcap` (chunked or not, zstd / lz4 / uncompressed chunks, indexed or
//! not) and `sqlite3` (every schema rosbag2 has written); bags split over several files;
//! zstd compression per message (`compression_mode: message`) and per file for MCAP
//! (`compression_mode: file`, `*.mcap.zstd`). Messages come out in log-time order over all
//! files of the bag, streamed with bounded memory. [`ReadAhead`] does the reading and
//! decompression on threads of their own, so a consumer that decodes what it gets overlaps
//! with it; for a bag of one chunked MCAP file it reads chunk by chunk on two threads and
//! lends each message from its decompressed chunk ([`ReadAhead::next_message`]), with the
//! plain iterator's order and errors.
//!
//! Writing ([`BagWriter`]): one MCAP file in rosbag2's layout (profile `ros2`, `ros2msg`
//! schemas, `cdr` channels with `offered_qos_profiles`, summary and indexes) plus a version-9
//! `metadata.yaml`. The same calls give byte-identical files.
//!
//! Bags are untrusted input: nothing read from a file can panic this crate, and no allocation
//! driven by a length in a file goes past [`ReadOptions::max_record_len`].
//!
//! Not supported (each gives a typed error, never a wrong answer): metadata versions below 4
//! or above 9; compression formats other than zstd; file compression of sqlite3 bags
//! (`.db3.zstd`). Writing is one MCAP file per bag (no splitting, no sqlite3, no message
//! compression).
//!
//! Ordering limits: an MCAP file with chunk indexes is read through them (exact log-time
//! order, even with overlapping chunks); messages stored outside chunks in such a file are
//! not seen. A file without chunk indexes (or zstd-compressed as a whole) is read linearly
//! and reordered through a window of [`ReadOptions::reorder_window_bytes`]: exact for files
//! smaller than the window, and for larger ones as long as no message arrives more than a
//! window late. Such files are also read once when opened, to learn their topics and counts.

mod chunks;
mod error;
mod mcap_file;
mod metadata;
mod qos;
mod read_ahead;
mod reader;
mod sqlite_file;
mod writer;

pub use error::{BagError, Result};
pub use qos::{concat_message_definitions, default_qos_profile_yaml};
pub use read_ahead::ReadAhead;
pub use reader::{Bag, Messages, ReadOptions};
pub use writer::{BagWriter, Compression, TopicId, TopicSpec, WriteOptions};

use std::fmt;

/// The storage plugin a bag was written with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Storage {
    /// `rosbag2_storage_mcap`: `.mcap` files.
    Mcap,
    /// `rosbag2_storage_default_plugins` sqlite3: `.db3` files.
    Sqlite3,
}

impl Storage {
    /// The `storage_identifier` rosbag2 writes in `metadata.yaml`.
    pub fn as_str(self) -> &'static str {
        match self {
            Storage::Mcap => "mcap",
            Storage::Sqlite3 => "sqlite3",
        }
    }
}

impl fmt::Display for Storage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One topic of a bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Topic name, e.g. `/xServTopic`.
    pub name: String,
    /// ROS type name, e.g. `std_msgs/msg/String`.
    pub type_name: String,
    /// Almost always `cdr`.
    pub serialization_format: String,
    /// rosbag2's QoS text: a YAML list of profiles (may be empty).
    pub offered_qos_profiles: String,
    /// `RIHS01_...` where the recorder knew it, else empty.
    pub type_description_hash: String,
    /// Full message definition text (`ros2msg` with dependencies, or IDL) where the bag has it:
    /// the MCAP schema data, or the sqlite `message_definitions` table.
    pub message_definition: Option<String>,
    /// Messages on this topic: from `metadata.yaml` when the bag has one, else counted from
    /// the files (MCAP statistics, or a scan; sqlite `COUNT(*)`).
    pub message_count: u64,
}

/// One message, as stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    /// Index into [`Bag::topics`].
    pub topic: usize,
    /// Receive time in nanoseconds since the epoch (the bag's time axis).
    pub log_time_ns: u64,
    /// Send time where the storage keeps it (MCAP), else equal to `log_time_ns` (sqlite3).
    pub publish_time_ns: u64,
    /// Serialized message: raw CDR including the 4-byte encapsulation header.
    pub data: Vec<u8>,
}

/// One message borrowed from the buffer it was read into: what [`ReadAhead::next_message`]
/// hands out, so that reading a bag copies no message data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageRef<'a> {
    /// Index into [`Bag::topics`].
    pub topic: usize,
    /// Receive time in nanoseconds since the epoch (the bag's time axis).
    pub log_time_ns: u64,
    /// Send time where the storage keeps it (MCAP), else equal to `log_time_ns` (sqlite3).
    pub publish_time_ns: u64,
    /// Serialized message: raw CDR including the 4-byte encapsulation header.
    pub data: &'a [u8],
}

impl MessageRef<'_> {
    /// The message with its own copy of the data.
    pub fn to_message(&self) -> Message {
        Message {
            topic: self.topic,
            log_time_ns: self.log_time_ns,
            publish_time_ns: self.publish_time_ns,
            data: self.data.to_vec(),
        }
    }
}
