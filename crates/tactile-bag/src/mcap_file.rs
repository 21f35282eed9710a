//! One MCAP file: what is in it (channels, schemas, counts, time range) and a stream of its
//! messages in log-time order, through foxglove's sans-io readers with our own file I/O.

use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeMap, BinaryHeap, HashMap};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::{op, Record};
use mcap::sans_io::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, LinearReadEvent, LinearReader,
    LinearReaderOptions, SummaryReadEvent, SummaryReader, SummaryReaderOptions,
};

use crate::error::{BagError, Result};
use crate::reader::ReadOptions;
use crate::Message;

/// Largest read handed to the linear reader at once.
const MAX_READ: usize = 1 << 20;

/// A channel and its schema.
#[derive(Debug, Clone)]
pub(crate) struct McapChannel {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
    pub schema_name: String,
    pub schema_data: Vec<u8>,
}

/// What [`scan`] learnt about one file.
pub(crate) struct McapScan {
    /// Channels by id, ascending.
    pub channels: Vec<McapChannel>,
    /// Messages per channel id.
    pub counts: BTreeMap<u16, u64>,
    /// First and last log time, if the file has messages.
    pub time_range: Option<(u64, u64)>,
    /// The summary, when the file can be read through its chunk indexes.
    summary: Option<mcap::Summary>,
}

impl McapScan {
    /// The summary, when the file can be read through its chunk indexes.
    pub(crate) fn summary(&self) -> Option<&mcap::Summary> {
        self.summary.as_ref()
    }
}

pub(crate) fn limit_usize(opts: &ReadOptions) -> usize {
    usize::try_from(opts.max_record_len).unwrap_or(usize::MAX)
}

pub(crate) fn mcap_err(path: &Path, source: mcap::McapError) -> BagError {
    BagError::Mcap {
        file: path.to_path_buf(),
        source,
    }
}

/// Runs one step of an mcap sans-io reader, turning a panic inside the crate into an error
/// naming the file. mcap 0.26.0 subtracts a record's length from what is left of an
/// uncompressed chunk without checking (`linear_reader.rs`), which panics in a debug build
/// when a record claims more than its chunk holds (found by the `bag_mcap` fuzz target;
/// regression input in `fuzz/regressions/bag_mcap/`). A release build wraps instead, reads
/// on past the chunk and fails on the records it finds there.
fn guarded<T>(path: &Path, step: impl FnOnce() -> T) -> Result<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(step)).map_err(|panic| {
        let what = crate::error::panic_text(panic.as_ref(), "a panic");
        BagError::corrupt(
            path,
            format!("malformed MCAP: the mcap reader failed ({what})"),
        )
    })
}

pub(crate) fn open_file(path: &Path) -> Result<File> {
    File::open(path).map_err(|e| BagError::io(path, e))
}

fn read_summary(path: &Path, opts: &ReadOptions) -> Result<Option<mcap::Summary>> {
    let mut file = open_file(path)?;
    let size = file.metadata().map_err(|e| BagError::io(path, e))?.len();
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(size)
            .with_record_length_limit(limit_usize(opts)),
    );
    while let Some(event) = guarded(path, || reader.next_event())? {
        match event.map_err(|e| mcap_err(path, e))? {
            SummaryReadEvent::ReadRequest(n) => {
                let buf = reader.insert(n.min(MAX_READ));
                let read = file.read(buf).map_err(|e| BagError::io(path, e))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).map_err(|e| BagError::io(path, e))?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// Learns what is in one MCAP file. `file_compressed`: the whole file is zstd-compressed
/// (rosbag2 file compression); such a file is read linearly, never seeked.
pub(crate) fn scan(path: &Path, file_compressed: bool, opts: &ReadOptions) -> Result<McapScan> {
    if !file_compressed {
        // A file without a readable summary (a recording that crashed, a damaged footer) is
        // read linearly instead; if that fails too, its error is the one reported.
        if let Ok(Some(summary)) = read_summary(path, opts) {
            if !summary.chunk_indexes.is_empty() {
                return from_summary(path, summary, opts);
            }
        }
    }
    let mut core = LinearCore::open(path, file_compressed, opts)?;
    let mut schemas: HashMap<u16, (String, Vec<u8>)> = HashMap::new();
    let mut channels: BTreeMap<u16, McapChannel> = BTreeMap::new();
    let mut counts = BTreeMap::new();
    let mut range: Option<(u64, u64)> = None;
    while let Some(rec) = core.next_record(false)? {
        match rec {
            Rec::Schema { id, name, data } => {
                schemas.insert(id, (name, data));
            }
            Rec::Channel(ch) => {
                let (schema_name, schema_data) =
                    schemas.get(&ch.schema_id).cloned().unwrap_or_default();
                channels.insert(
                    ch.id,
                    McapChannel {
                        id: ch.id,
                        topic: ch.topic,
                        message_encoding: ch.message_encoding,
                        metadata: ch.metadata,
                        schema_name,
                        schema_data,
                    },
                );
            }
            Rec::Message { header, .. } => {
                *counts.entry(header.channel_id).or_insert(0) += 1;
                let t = header.log_time;
                range = Some(match range {
                    None => (t, t),
                    Some((a, b)) => (a.min(t), b.max(t)),
                });
            }
        }
    }
    Ok(McapScan {
        channels: channels.into_values().collect(),
        counts,
        time_range: range,
        summary: None,
    })
}

fn from_summary(path: &Path, summary: mcap::Summary, opts: &ReadOptions) -> Result<McapScan> {
    let mut channels: Vec<McapChannel> = summary
        .channels
        .values()
        .map(|ch| {
            let (schema_name, schema_data) = match &ch.schema {
                Some(s) => (s.name.clone(), s.data.to_vec()),
                None => Default::default(),
            };
            McapChannel {
                id: ch.id,
                topic: ch.topic.clone(),
                message_encoding: ch.message_encoding.clone(),
                metadata: ch.metadata.clone(),
                schema_name,
                schema_data,
            }
        })
        .collect();
    channels.sort_by_key(|c| c.id);
    let (counts, time_range) = match &summary.stats {
        Some(stats) => {
            let range = (stats.message_count > 0)
                .then_some((stats.message_start_time, stats.message_end_time));
            (stats.channel_message_counts.clone(), range)
        }
        None => {
            // No statistics record: count by reading the file once.
            let mut counts = BTreeMap::new();
            let mut range: Option<(u64, u64)> = None;
            let mut stream = IndexedStream::new(path, &summary, HashMap::new(), opts)?;
            while let Some((channel, t)) = stream.next_header()? {
                *counts.entry(channel).or_insert(0) += 1;
                range = Some(match range {
                    None => (t, t),
                    Some((a, b)) => (a.min(t), b.max(t)),
                });
            }
            (counts, range)
        }
    };
    Ok(McapScan {
        channels,
        counts,
        time_range,
        summary: Some(summary),
    })
}

/// A stream of one file's messages, in log-time order.
pub(crate) enum McapStream {
    Indexed(Box<IndexedStream>),
    Linear(Box<LinearStream>),
}

impl McapStream {
    /// `topics` maps channel ids to topic indexes of the bag; messages on channels that are
    /// not in it are an error.
    pub(crate) fn open(
        path: &Path,
        scan: &McapScan,
        file_compressed: bool,
        topics: HashMap<u16, usize>,
        opts: &ReadOptions,
    ) -> Result<Self> {
        Ok(match &scan.summary {
            Some(summary) => {
                McapStream::Indexed(Box::new(IndexedStream::new(path, summary, topics, opts)?))
            }
            None => McapStream::Linear(Box::new(LinearStream {
                core: LinearCore::open(path, file_compressed, opts)?,
                topics,
                heap: BinaryHeap::new(),
                buffered: 0,
                window: opts.reorder_window_bytes,
                seq: 0,
                eof: false,
            })),
        })
    }

    pub(crate) fn next_message(&mut self) -> Result<Option<Message>> {
        match self {
            McapStream::Indexed(s) => s.next_message(),
            McapStream::Linear(s) => s.next_message(),
        }
    }
}

pub(crate) struct IndexedStream {
    path: PathBuf,
    file: File,
    file_size: u64,
    reader: IndexedReader,
    topics: HashMap<u16, usize>,
    buf: Vec<u8>,
}

impl IndexedStream {
    fn new(
        path: &Path,
        summary: &mcap::Summary,
        topics: HashMap<u16, usize>,
        opts: &ReadOptions,
    ) -> Result<Self> {
        let file = open_file(path)?;
        let file_size = file.metadata().map_err(|e| BagError::io(path, e))?.len();
        let reader = IndexedReader::new_with_options(
            summary,
            IndexedReaderOptions::new().with_record_length_limit(limit_usize(opts)),
        )
        .map_err(|e| mcap_err(path, e))?;
        Ok(IndexedStream {
            path: path.to_path_buf(),
            file,
            file_size,
            reader,
            topics,
            buf: Vec::new(),
        })
    }

    fn load_chunk(&mut self, offset: u64, length: usize) -> Result<()> {
        let data = read_at(
            &self.path,
            &mut self.file,
            self.file_size,
            offset,
            length,
            &mut self.buf,
        )?;
        self.reader
            .insert_chunk_record_data(offset, data)
            .map_err(|e| mcap_err(&self.path, e))
    }

    /// Next message's channel id and log time, without copying its data.
    fn next_header(&mut self) -> Result<Option<(u16, u64)>> {
        loop {
            let request = match guarded(&self.path, || self.reader.next_event())? {
                None => return Ok(None),
                Some(Err(e)) => return Err(mcap_err(&self.path, e)),
                Some(Ok(IndexedReadEvent::Message { header, .. })) => {
                    return Ok(Some((header.channel_id, header.log_time)))
                }
                Some(Ok(IndexedReadEvent::ReadChunkRequest { offset, length })) => (offset, length),
            };
            self.load_chunk(request.0, request.1)?;
        }
    }

    fn next_message(&mut self) -> Result<Option<Message>> {
        loop {
            let request = match guarded(&self.path, || self.reader.next_event())? {
                None => return Ok(None),
                Some(Err(e)) => return Err(mcap_err(&self.path, e)),
                Some(Ok(IndexedReadEvent::Message { header, data })) => {
                    let Some(&topic) = self.topics.get(&header.channel_id) else {
                        return Err(BagError::corrupt(
                            &self.path,
                            format!("message on unknown channel {}", header.channel_id),
                        ));
                    };
                    return Ok(Some(Message {
                        topic,
                        log_time_ns: header.log_time,
                        publish_time_ns: header.publish_time,
                        data: data.to_vec(),
                    }));
                }
                Some(Ok(IndexedReadEvent::ReadChunkRequest { offset, length })) => (offset, length),
            };
            self.load_chunk(request.0, request.1)?;
        }
    }
}

/// Reads `length` bytes at `offset` of a file of `file_size` bytes into `buf` (grown, never
/// shrunk, so that a buffer kept from chunk to chunk is not zeroed again) and returns them.
pub(crate) fn read_at<'b>(
    path: &Path,
    file: &mut File,
    file_size: u64,
    offset: u64,
    length: usize,
    buf: &'b mut Vec<u8>,
) -> Result<&'b [u8]> {
    let end = offset.checked_add(length as u64);
    if end.is_none_or(|end| end > file_size) {
        return Err(BagError::corrupt(
            path,
            format!(
                "chunk at offset {offset} of {length} bytes runs past the end of the file ({file_size} bytes)"
            ),
        ));
    }
    file.seek(SeekFrom::Start(offset))
        .map_err(|e| BagError::io(path, e))?;
    if buf.len() < length {
        buf.resize(length, 0);
    }
    let data = &mut buf[..length];
    file.read_exact(data).map_err(|e| BagError::io(path, e))?;
    Ok(data)
}

/// The records the linear reader hands on.
enum Rec {
    Schema {
        id: u16,
        name: String,
        data: Vec<u8>,
    },
    Channel(mcap::records::Channel),
    Message {
        header: mcap::records::MessageHeader,
        data: Vec<u8>,
    },
}

/// A linear reader over a plain or zstd-compressed file.
struct LinearCore {
    path: PathBuf,
    src: Box<dyn Read + Send>,
    reader: LinearReader,
}

impl LinearCore {
    fn open(path: &Path, file_compressed: bool, opts: &ReadOptions) -> Result<Self> {
        let file = BufReader::new(open_file(path)?);
        let src: Box<dyn Read + Send> = if file_compressed {
            Box::new(zstd::Decoder::with_buffer(file).map_err(|e| BagError::io(path, e))?)
        } else {
            Box::new(file)
        };
        let options = LinearReaderOptions::default()
            .with_record_length_limit(limit_usize(opts))
            .with_prevalidate_chunk_crcs(true);
        Ok(LinearCore {
            path: path.to_path_buf(),
            src,
            reader: LinearReader::new_with_options(options),
        })
    }

    /// Next schema, channel or message record; others are skipped. With `keep_data` false,
    /// message data is not copied (the returned data is empty).
    fn next_record(&mut self, keep_data: bool) -> Result<Option<Rec>> {
        loop {
            let need = match guarded(&self.path, || self.reader.next_event())? {
                None => return Ok(None),
                Some(Err(e)) => return Err(mcap_err(&self.path, e)),
                Some(Ok(LinearReadEvent::ReadRequest(n))) => n,
                Some(Ok(LinearReadEvent::Record { opcode, data })) => {
                    if !matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE) {
                        continue;
                    }
                    let rec =
                        mcap::parse_record(opcode, data).map_err(|e| mcap_err(&self.path, e))?;
                    match rec {
                        Record::Schema { header, data } => {
                            return Ok(Some(Rec::Schema {
                                id: header.id,
                                name: header.name,
                                data: data.into_owned(),
                            }))
                        }
                        Record::Channel(ch) => return Ok(Some(Rec::Channel(ch))),
                        Record::Message { header, data } => {
                            let data = if keep_data {
                                data.into_owned()
                            } else {
                                Vec::new()
                            };
                            return Ok(Some(Rec::Message { header, data }));
                        }
                        _ => continue,
                    }
                }
            };
            let buf = self.reader.insert(need.clamp(1, MAX_READ));
            let read = self
                .src
                .read(buf)
                .map_err(|e| BagError::io(&self.path, e))?;
            self.reader.notify_read(read);
        }
    }
}

struct Pending(Message, u64);

impl PartialEq for Pending {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Pending {
    fn cmp(&self, other: &Self) -> Ordering {
        (self.0.log_time_ns, self.1).cmp(&(other.0.log_time_ns, other.1))
    }
}

/// Messages of a file without chunk indexes, in file order, put in log-time order through a
/// reorder window of [`ReadOptions::reorder_window_bytes`]: exact for files smaller than the
/// window, and for larger ones as long as no message is later than a window's worth of data.
pub(crate) struct LinearStream {
    core: LinearCore,
    topics: HashMap<u16, usize>,
    heap: BinaryHeap<Reverse<Pending>>,
    buffered: u64,
    window: u64,
    seq: u64,
    eof: bool,
}

/// Bookkeeping cost of a buffered message beside its data.
const PENDING_OVERHEAD: u64 = 64;

impl LinearStream {
    fn next_message(&mut self) -> Result<Option<Message>> {
        while !self.eof && self.buffered < self.window {
            match self.core.next_record(true)? {
                None => self.eof = true,
                Some(Rec::Message { header, data }) => {
                    let Some(&topic) = self.topics.get(&header.channel_id) else {
                        return Err(BagError::corrupt(
                            &self.core.path,
                            format!("message on unknown channel {}", header.channel_id),
                        ));
                    };
                    self.buffered += data.len() as u64 + PENDING_OVERHEAD;
                    self.heap.push(Reverse(Pending(
                        Message {
                            topic,
                            log_time_ns: header.log_time,
                            publish_time_ns: header.publish_time,
                            data,
                        },
                        self.seq,
                    )));
                    self.seq += 1;
                }
                Some(_) => {}
            }
        }
        Ok(self.heap.pop().map(|Reverse(Pending(msg, _))| {
            self.buffered = self
                .buffered
                .saturating_sub(msg.data.len() as u64 + PENDING_OVERHEAD);
            msg
        }))
    }
}
