//! Release scheduler: a heap of items keyed by release time, drained by one writer
//! thread that waits with the exact timeout to the earliest release.

use std::cmp::Ordering as CmpOrdering;
use std::collections::BinaryHeap;
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use process::lock;

use super::Threads;

struct Entry<T> {
    release: Instant,
    seq: u64,
    bytes: usize,
    duplicate: bool,
    item: T,
}

impl<T> PartialEq for Entry<T> {
    fn eq(&self, o: &Self) -> bool {
        (self.release, self.seq) == (o.release, o.seq)
    }
}
impl<T> Eq for Entry<T> {}
impl<T> PartialOrd for Entry<T> {
    fn partial_cmp(&self, o: &Self) -> Option<CmpOrdering> {
        Some(self.cmp(o))
    }
}
impl<T> Ord for Entry<T> {
    fn cmp(&self, o: &Self) -> CmpOrdering {
        // Min-heap on (release, seq): equal releases leave in arrival order.
        (o.release, o.seq).cmp(&(self.release, self.seq))
    }
}

struct Inner<T> {
    heap: BinaryHeap<Entry<T>>,
    bytes: usize,
    seq: u64,
    closed: bool,
}

/// A due item.
pub(crate) struct Due<T> {
    pub release: Instant,
    pub bytes: usize,
    pub duplicate: bool,
    pub item: T,
}

pub(crate) struct Scheduler<T> {
    inner: Mutex<Inner<T>>,
    ready: Condvar,
    space: Condvar,
}

const SLICE: Duration = Duration::from_millis(50);

impl<T> Scheduler<T> {
    pub fn new() -> Self {
        Self {
            inner: Mutex::new(Inner {
                heap: BinaryHeap::new(),
                bytes: 0,
                seq: 0,
                closed: false,
            }),
            ready: Condvar::new(),
            space: Condvar::new(),
        }
    }

    /// Bytes currently held.
    pub fn held(&self) -> usize {
        lock(&self.inner).bytes
    }

    /// Block until `bytes` more fit under `limit` (or nothing is held); false if stopped.
    pub fn wait_space(&self, bytes: usize, limit: usize, threads: &Threads) -> bool {
        let mut g = lock(&self.inner);
        while g.bytes > 0 && g.bytes + bytes > limit {
            if threads.stopped() || g.closed {
                return false;
            }
            g = self
                .space
                .wait_timeout(g, SLICE)
                .map(|r| r.0)
                .unwrap_or_else(|e| e.into_inner().0);
        }
        true
    }

    pub fn push(&self, release: Instant, bytes: usize, duplicate: bool, item: T) {
        let mut g = lock(&self.inner);
        g.seq += 1;
        let seq = g.seq;
        g.bytes += bytes;
        let earliest = g.heap.peek().is_none_or(|e| release < e.release);
        g.heap.push(Entry {
            release,
            seq,
            bytes,
            duplicate,
            item,
        });
        drop(g);
        if earliest {
            self.ready.notify_one();
        }
    }

    /// No more items will be pushed; the writer drains what is left, then stops.
    pub fn close(&self) {
        lock(&self.inner).closed = true;
        self.ready.notify_all();
        self.space.notify_all();
    }

    /// Take the earliest item if it is due by `now`.
    fn take_due(&self, g: &mut Inner<T>, now: Instant) -> Option<Due<T>> {
        if g.heap.peek().is_none_or(|e| e.release > now) {
            return None;
        }
        let e = g.heap.pop()?;
        g.bytes -= e.bytes;
        self.space.notify_one();
        Some(Due {
            release: e.release,
            bytes: e.bytes,
            duplicate: e.duplicate,
            item: e.item,
        })
    }

    /// The next item if it is already due, without waiting.
    pub fn pop_due(&self) -> Option<Due<T>> {
        self.take_due(&mut lock(&self.inner), Instant::now())
    }

    /// Wait for the next item to become due. None when closed and drained, or stopped.
    pub fn pop(&self, threads: &Threads) -> Option<Due<T>> {
        let mut g = lock(&self.inner);
        loop {
            if threads.stopped() {
                return None;
            }
            let now = Instant::now();
            if let Some(due) = self.take_due(&mut g, now) {
                return Some(due);
            }
            let wait = match g.heap.peek() {
                Some(e) => (e.release - now).min(SLICE),
                None if g.closed => return None,
                None => SLICE,
            };
            g = self
                .ready
                .wait_timeout(g, wait)
                .map(|r| r.0)
                .unwrap_or_else(|e| e.into_inner().0);
        }
    }
}
