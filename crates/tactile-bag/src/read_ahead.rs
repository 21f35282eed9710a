//! [`Bag::read_ahead`]: the messages of [`Bag::messages_filtered`], read and decompressed on
//! a thread of their own and handed over in batches through a bounded channel. The consumer's
//! work (decoding, pairing) then overlaps with the file reading and zstd.
//!
//! A bag of one chunked MCAP file (what `tactile sim` and `ros2 bag record -s mcap` write) is
//! read chunk by chunk ([`crate::chunks`]) on two threads (chunks taken in turn, so zstd runs
//! on both cores): a batch is one decompressed chunk, and [`ReadAhead::next_message`] hands
//! out its messages in place, with nothing copied. Any other
//! bag (sqlite3, split, linear or rosbag2-compressed MCAP) goes through
//! [`Bag::messages_filtered`] on the thread, its messages copied into a batch's buffer.
//! Either way the buffers go back to the thread once read, so a long bag is read into the
//! same few buffers.

use std::ops::Range;
use std::path::PathBuf;
use std::sync::mpsc::{channel, sync_channel, Receiver, Sender, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;

use crate::chunks::ChunkSource;
use crate::error::{BagError, Result};
use crate::reader::Bag;
use crate::{Message, MessageRef};

/// Most messages in one batch of the plain path.
const BATCH_MESSAGES: usize = 256;
/// A batch of the plain path is closed once its message data reaches this many bytes.
const BATCH_BYTES: usize = 1 << 20;
/// Batches in flight between the reading threads and the consumer. With the plain path's
/// [`BATCH_BYTES`], about 4 MiB of message data waits; with chunks (768 KiB to 4 MiB as
/// MCAP writers make them), four chunks.
const DEPTH: usize = 4;
/// Most threads reading chunks.
const CHUNK_THREADS: usize = 2;

/// What a message of a batch is to the consumer.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Slot {
    /// On this topic (index into [`Bag::topics`]), and wanted.
    Kept(usize),
    /// On a topic that was not asked for.
    Skipped,
    /// On a channel the file does not declare: the stream ends there with an error.
    Unknown(u16),
}

/// One message of a [`Batch`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct Item {
    pub slot: Slot,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    /// Its place in the batch: the last key of the merge.
    pub offset: usize,
    /// Its data: `Batch::data[start..end]`.
    pub start: usize,
    pub end: usize,
}

/// What comes after a batch.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) enum Then {
    /// More batches, taken when this one is read.
    #[default]
    Stream,
    /// The next chunk, whose first log time is `start_ns`: it is taken before a message logged
    /// after `start_ns` is handed out (chunks may overlap in time).
    Chunk { start_ns: u64 },
    /// Nothing.
    End,
}

/// Messages read on the thread, their data in one buffer.
#[derive(Debug, Default)]
pub(crate) struct Batch {
    pub data: Vec<u8>,
    pub items: Vec<Item>,
    /// The next item to hand out.
    pub next: usize,
    /// Where the chunk's data starts in the file (0 on the plain path): the merge key
    /// between chunks after the log time.
    pub data_start: u64,
    pub then: Then,
    /// The thread it came from, which gets it back once read.
    pub source: usize,
}

impl Batch {
    fn head(&self) -> Option<&Item> {
        self.items.get(self.next)
    }
}

enum Piece {
    Batch(Batch),
    Error(BagError),
}

/// The messages of a bag (log-time order, the same items and the same errors as
/// [`Bag::messages_filtered`]), read on a thread of its own. Take them with
/// [`ReadAhead::next_message`], which lends each message's data from the buffer it was read
/// into; as an [`Iterator`] it hands out owned copies. After an error it yields `None`.
/// Dropping it stops the thread (at its next batch) and waits for it.
pub struct ReadAhead {
    /// The bag, for errors of the threads.
    path: PathBuf,
    /// The file read chunk by chunk, for an unknown channel.
    file: PathBuf,
    /// One channel per reading thread; batches are taken from them in turn.
    rx: Vec<Receiver<Piece>>,
    recycle: Vec<Sender<Batch>>,
    threads: Vec<Option<JoinHandle<()>>>,
    turn: usize,
    /// Batches with messages left to hand out (more than one only where chunks overlap).
    live: Vec<Batch>,
    /// What follows the batches taken so far.
    then: Then,
    finished: bool,
}

impl Bag {
    /// The messages of `topics` (all topics when `None`) read ahead on threads of their own;
    /// see [`ReadAhead`]. An unknown topic index is an error here, as for
    /// [`Bag::messages_filtered`].
    pub fn read_ahead(self: &Arc<Bag>, topics: Option<&[usize]>) -> Result<ReadAhead> {
        let topics: Option<Arc<[usize]>> = topics.map(Arc::from);
        if let Some(t) = &topics {
            // Checks the indexes before the threads start.
            self.topic_mask(t)?;
        }
        let chunked = self.single_mcap().and_then(|(path, scan, _)| {
            scan.summary()
                .filter(|s| ChunkSource::suits(s))
                .map(|_| path.to_path_buf())
        });
        let threads = match chunked {
            Some(_) => std::thread::available_parallelism()
                .map_or(1, |n| n.get())
                .clamp(1, CHUNK_THREADS),
            None => 1,
        };
        let mut ahead = ReadAhead {
            path: self.path().to_path_buf(),
            file: chunked.clone().unwrap_or_else(|| self.path().to_path_buf()),
            rx: Vec::new(),
            recycle: Vec::new(),
            threads: Vec::new(),
            turn: 0,
            live: Vec::new(),
            then: Then::Stream,
            finished: false,
        };
        for worker in 0..threads {
            let (tx, rx) = sync_channel(DEPTH.div_ceil(threads).max(2));
            let (recycle, recycled) = channel();
            let bag = Arc::clone(self);
            let topics = topics.clone();
            let chunked = chunked.is_some();
            let thread = std::thread::Builder::new()
                .name(format!("tactile-bag-read-{worker}"))
                .spawn(move || {
                    let topics = topics.as_deref();
                    if chunked {
                        read_chunks(&bag, topics, worker, threads, &tx, &recycled);
                    } else {
                        read_messages(&bag, topics, &tx, &recycled);
                    }
                })
                // Dropping `ahead` stops and joins the threads already started.
                .map_err(|e| BagError::ReadThread {
                    path: self.path().to_path_buf(),
                    reason: format!("cannot start it: {e}"),
                })?;
            ahead.rx.push(rx);
            ahead.recycle.push(recycle);
            ahead.threads.push(Some(thread));
        }
        Ok(ahead)
    }
}

/// The loop of reading thread `worker` of `threads` for a bag of one chunked MCAP file: a
/// batch per chunk, of chunks `worker`, `worker + threads`, ...
fn read_chunks(
    bag: &Bag,
    topics: Option<&[usize]>,
    worker: usize,
    threads: usize,
    tx: &SyncSender<Piece>,
    recycled: &Receiver<Batch>,
) {
    let Some((path, scan, channels)) = bag.single_mcap() else {
        return;
    };
    let Some(summary) = scan.summary() else {
        return;
    };
    let keep = match topics.map(|t| bag.topic_mask(t)).transpose() {
        Ok(keep) => keep,
        Err(e) => {
            let _ = tx.send(Piece::Error(e));
            return;
        }
    };
    let mut source =
        match ChunkSource::open(path, summary, channels.clone(), keep, bag.read_options()) {
            Ok(s) => s,
            Err(e) => {
                let _ = tx.send(Piece::Error(e));
                return;
            }
        };
    // A file without chunks: one empty batch that says so.
    let last = source.len().max(1);
    for k in (worker..last).step_by(threads) {
        let mut batch = recycled.try_recv().unwrap_or_default();
        batch.source = worker;
        match source.fill(k, &mut batch) {
            Ok(()) => {
                if tx.send(Piece::Batch(batch)).is_err() {
                    return;
                }
            }
            Err(e) => {
                let _ = tx.send(Piece::Error(e));
                return;
            }
        }
    }
}

/// The thread's loop for any other bag: [`Bag::messages_filtered`], copied into batches.
fn read_messages(
    bag: &Bag,
    topics: Option<&[usize]>,
    tx: &SyncSender<Piece>,
    recycled: &Receiver<Batch>,
) {
    let messages = match topics {
        Some(t) => bag.messages_filtered(t),
        None => bag.messages(),
    };
    let mut messages = match messages {
        Ok(m) => m,
        Err(e) => {
            let _ = tx.send(Piece::Error(e));
            return;
        }
    };
    loop {
        let mut batch = recycled.try_recv().unwrap_or_default();
        batch.data.clear();
        batch.items.clear();
        batch.next = 0;
        batch.then = Then::Stream;
        let mut error = None;
        while batch.items.len() < BATCH_MESSAGES && batch.data.len() < BATCH_BYTES {
            match messages.next() {
                None => {
                    batch.then = Then::End;
                    break;
                }
                Some(Err(e)) => {
                    error = Some(e);
                    break;
                }
                Some(Ok(m)) => {
                    let start = batch.data.len();
                    batch.data.extend_from_slice(&m.data);
                    batch.items.push(Item {
                        slot: Slot::Kept(m.topic),
                        log_time_ns: m.log_time_ns,
                        publish_time_ns: m.publish_time_ns,
                        offset: batch.items.len(),
                        start,
                        end: batch.data.len(),
                    });
                }
            }
        }
        let end = batch.then == Then::End;
        if tx.send(Piece::Batch(batch)).is_err() || end {
            return;
        }
        if let Some(e) = error {
            let _ = tx.send(Piece::Error(e));
            return;
        }
    }
}

impl ReadAhead {
    /// The next message, its data lent from the buffer it was read into (until the next
    /// call). After an error, or at the end, `None`.
    pub fn next_message(&mut self) -> Option<Result<MessageRef<'_>>> {
        loop {
            if self.finished {
                return None;
            }
            self.recycle_read();
            // The head with the smallest (log time, chunk place, place in the chunk).
            let head = self
                .live
                .iter()
                .enumerate()
                .filter_map(|(i, b)| b.head().map(|h| (h.log_time_ns, b.data_start, h.offset, i)))
                .min();
            let take_next = match (head, self.then) {
                (None, Then::End) => {
                    self.finished = true;
                    return None;
                }
                (None, _) => true,
                (Some((t, ..)), Then::Chunk { start_ns }) => start_ns < t,
                (Some(_), _) => false,
            };
            if take_next {
                if let Some(e) = self.take_batch() {
                    return Some(Err(e));
                }
                continue;
            }
            let Some((.., i)) = head else { continue };
            let Some(item) = self.live.get_mut(i).and_then(|b| {
                let item = b.head().copied();
                b.next += 1;
                item
            }) else {
                continue;
            };
            match item.slot {
                Slot::Skipped => continue,
                Slot::Unknown(id) => {
                    self.finished = true;
                    return Some(Err(BagError::corrupt(
                        &self.file,
                        format!("message on unknown channel {id}"),
                    )));
                }
                Slot::Kept(topic) => {
                    let range: Range<usize> = item.start..item.end;
                    // The indexer made the range inside the buffer; checked all the same.
                    // (Checked, then taken: a borrow kept on one path of the loop and not
                    // the other is refused by the borrow checker.)
                    if self.live[i].data.get(range.clone()).is_none() {
                        continue;
                    }
                    return Some(Ok(MessageRef {
                        topic,
                        log_time_ns: item.log_time_ns,
                        publish_time_ns: item.publish_time_ns,
                        data: &self.live[i].data[range],
                    }));
                }
            }
        }
    }

    /// Sends the batches read to the end back to their threads, to be filled again.
    fn recycle_read(&mut self) {
        let mut i = 0;
        while i < self.live.len() {
            if self.live[i].head().is_some() {
                i += 1;
                continue;
            }
            let batch = self.live.swap_remove(i);
            if let Some(r) = self.recycle.get(batch.source) {
                // The thread may have ended: the batch is then dropped here.
                let _ = r.send(batch);
            }
        }
    }

    /// Takes the next piece from the threads; the error that ends the stream, if it is one.
    fn take_batch(&mut self) -> Option<BagError> {
        let worker = self.turn;
        match self.rx.get(worker).map(Receiver::recv) {
            Some(Ok(Piece::Batch(batch))) => {
                self.turn = (worker + 1) % self.rx.len();
                self.then = batch.then;
                self.live.push(batch);
                None
            }
            Some(Ok(Piece::Error(e))) => {
                self.finished = true;
                Some(e)
            }
            // The thread ended without saying so: by a panic (an error, not a short bag).
            _ => {
                self.finished = true;
                let joined = self
                    .threads
                    .get_mut(worker)
                    .and_then(Option::take)
                    .map(JoinHandle::join);
                match joined {
                    Some(Err(panic)) => Some(BagError::ReadThread {
                        path: self.path.clone(),
                        reason: crate::error::panic_text(panic.as_ref(), "it panicked"),
                    }),
                    _ => None,
                }
            }
        }
    }
}

impl Iterator for ReadAhead {
    type Item = Result<Message>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_message().map(|m| m.map(|m| m.to_message()))
    }
}

impl Drop for ReadAhead {
    fn drop(&mut self) {
        // Closing the channels first makes each thread's next send fail, so it returns.
        self.rx.clear();
        self.recycle.clear();
        for t in self.threads.iter_mut().filter_map(Option::take) {
            let _ = t.join();
        }
    }
}
