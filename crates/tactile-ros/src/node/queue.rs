//! The bounded queue between the receive task and the inference thread: full means the
//! oldest frame is dropped (and counted), and the frames go round so that a push allocates
//! nothing once warm.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Instant;

use tactile_driver::HandFrame;

pub(crate) struct Job {
    pub(crate) frame: HandFrame,
    pub(crate) received: Instant,
}

#[derive(Default)]
struct QueueInner {
    items: VecDeque<Job>,
    /// Frames the inference thread is done with, reused by the next pushes.
    free: Vec<HandFrame>,
    closed: bool,
    dropped: u64,
}

/// Frames waiting for inference: bounded, and full means the oldest is dropped. The frames
/// go round (receive task -> queue -> inference thread -> back), so once `depth + 2` of them
/// exist a push allocates nothing.
pub(crate) struct FrameQueue {
    inner: Mutex<QueueInner>,
    ready: Condvar,
    depth: usize,
}

impl FrameQueue {
    pub(crate) fn new(depth: usize) -> FrameQueue {
        let depth = depth.max(1);
        FrameQueue {
            inner: Mutex::new(QueueInner {
                items: VecDeque::with_capacity(depth + 1),
                free: Vec::with_capacity(depth + 2),
                ..QueueInner::default()
            }),
            ready: Condvar::new(),
            depth,
        }
    }
    fn lock(&self) -> MutexGuard<'_, QueueInner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
    /// Queues a copy of `frame` (into a reused frame: the copy is made outside the lock).
    pub(crate) fn push(&self, frame: &HandFrame, received: Instant) {
        let mut copy = self.lock().free.pop().unwrap_or_else(|| HandFrame {
            stamp_ns: 0,
            data: Vec::with_capacity(frame.data.len()),
            missing_patches: Vec::new(),
            touching: false,
        });
        copy.stamp_ns = frame.stamp_ns;
        copy.data.clone_from(&frame.data);
        copy.missing_patches.clone_from(&frame.missing_patches);
        copy.touching = frame.touching;
        let mut q = self.lock();
        while q.items.len() >= self.depth {
            if let Some(old) = q.items.pop_front() {
                q.free.push(old.frame);
            }
            q.dropped += 1;
        }
        q.items.push_back(Job {
            frame: copy,
            received,
        });
        drop(q);
        self.ready.notify_one();
    }
    /// The next frame; `None` once closed and empty.
    pub(crate) fn pop(&self) -> Option<Job> {
        let mut q = self.lock();
        loop {
            if let Some(j) = q.items.pop_front() {
                return Some(j);
            }
            if q.closed {
                return None;
            }
            q = self.ready.wait(q).unwrap_or_else(|e| e.into_inner());
        }
    }
    /// Gives a popped frame back for reuse.
    pub(crate) fn recycle(&self, frame: HandFrame) {
        let mut q = self.lock();
        if q.free.len() < self.depth + 2 {
            q.free.push(frame);
        }
    }
    pub(crate) fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }
    pub(crate) fn dropped(&self) -> u64 {
        self.lock().dropped
    }
}

// ---------------------------------------------------------------------------------------
