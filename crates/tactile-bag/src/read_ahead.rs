//! [`Bag::read_ahead`]: the messages of [`Bag::messages_filtered`], read, decompressed and
//! put in order on a thread of their own and handed over in batches through a bounded
//! channel. The consumer's work (decoding, pairing) then overlaps with the file reading and
//! zstd, which for a chunk-compressed MCAP bag is about a third of decoding it.

use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

use crate::error::{BagError, Result};
use crate::reader::Bag;
use crate::Message;

/// Most messages in one batch.
const BATCH_MESSAGES: usize = 256;
/// A batch is closed once its message data reaches this many bytes.
const BATCH_BYTES: usize = 1 << 20;
/// Batches in flight between the reading thread and the consumer: with [`BATCH_BYTES`], at
/// most about 4 MiB of message data waits beyond what the reader itself buffers.
const DEPTH: usize = 4;

/// Iterator over a bag's messages (log-time order, the same items as
/// [`Bag::messages_filtered`]) read on a thread of its own. After an error it yields `None`.
/// Dropping it stops the thread (at its next batch) and waits for it.
pub struct ReadAhead {
    path: std::path::PathBuf,
    rx: Option<Receiver<Vec<Result<Message>>>>,
    batch: std::vec::IntoIter<Result<Message>>,
    thread: Option<JoinHandle<()>>,
    finished: bool,
}

impl Bag {
    /// The messages of `topics` (all topics when `None`) read ahead on a thread of their own;
    /// see [`ReadAhead`]. An unknown topic index is an error here, as for
    /// [`Bag::messages_filtered`].
    pub fn read_ahead(self: &Arc<Bag>, topics: Option<&[usize]>) -> Result<ReadAhead> {
        let topics = topics.map(<[usize]>::to_vec);
        if let Some(t) = &topics {
            // Checks the indexes before the thread starts.
            self.messages_filtered(t)?;
        }
        let bag = Arc::clone(self);
        let (tx, rx) = sync_channel(DEPTH);
        let thread = std::thread::Builder::new()
            .name("tactile-bag-read".into())
            .spawn(move || {
                let messages = match &topics {
                    Some(t) => bag.messages_filtered(t),
                    None => bag.messages(),
                };
                let mut messages = match messages {
                    Ok(m) => m,
                    Err(e) => {
                        let _ = tx.send(vec![Err(e)]);
                        return;
                    }
                };
                loop {
                    let mut batch = Vec::with_capacity(BATCH_MESSAGES);
                    let mut bytes = 0;
                    while batch.len() < BATCH_MESSAGES && bytes < BATCH_BYTES {
                        match messages.next() {
                            None => break,
                            Some(m) => {
                                bytes += m.as_ref().map_or(0, |m| m.data.len());
                                batch.push(m);
                            }
                        }
                    }
                    // An empty batch: the stream ended (or failed, its error already sent).
                    if batch.is_empty() || tx.send(batch).is_err() {
                        return;
                    }
                }
            })
            .map_err(|e| BagError::ReadThread {
                path: self.path().to_path_buf(),
                reason: format!("cannot start it: {e}"),
            })?;
        Ok(ReadAhead {
            path: self.path().to_path_buf(),
            rx: Some(rx),
            batch: Vec::new().into_iter(),
            thread: Some(thread),
            finished: false,
        })
    }
}

impl Iterator for ReadAhead {
    type Item = Result<Message>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(m) = self.batch.next() {
                if m.is_err() {
                    self.finished = true;
                    self.batch = Vec::new().into_iter();
                }
                return Some(m);
            }
            if self.finished {
                return None;
            }
            match self.rx.as_ref().map(Receiver::recv) {
                Some(Ok(batch)) => self.batch = batch.into_iter(),
                // The thread is done: normally, or by a panic (an error, not a short bag).
                _ => {
                    self.finished = true;
                    self.rx = None;
                    let joined = self.thread.take().map(JoinHandle::join);
                    if let Some(Err(panic)) = joined {
                        return Some(Err(BagError::ReadThread {
                            path: self.path.clone(),
                            reason: crate::error::panic_text(panic.as_ref(), "it panicked"),
                        }));
                    }
                    return None;
                }
            }
        }
    }
}

impl Drop for ReadAhead {
    fn drop(&mut self) {
        // Closing the channel first makes the thread's next send fail, so it returns.
        self.rx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
