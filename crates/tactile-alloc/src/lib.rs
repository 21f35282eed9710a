//! A global allocator wrapper that counts allocations (and reallocations), for the tests that
//! hold a path to no allocation and for the benches' allocations per frame. The binary installs
//! it around mimalloc (candle allocates per operation; mimalloc about doubles training and
//! inference speed); a test binary installs it around `System`:
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: tactile_alloc::Counting<std::alloc::System> =
//!     tactile_alloc::Counting::new(std::alloc::System);
//! ```
//!
//! [`allocations`] counts all threads together; [`thread_allocations`] only the calling
//! thread's (with [`Counting::per_thread`]), so a test can measure one thread while others (a
//! runtime, a logger) go on.

use std::alloc::{GlobalAlloc, Layout};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

/// Allocations and reallocations made through [`Counting`], all threads together.
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// The calling thread's allocations and reallocations. Const-initialised and without a
    /// destructor, so touching it never allocates.
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// Allocations and reallocations since the process started, all threads together (0 when
/// the process's global allocator is not a [`Counting`]).
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}

/// Allocations and reallocations made by the calling thread so far (0 unless the process's
/// global allocator is a [`Counting::per_thread`]).
pub fn thread_allocations() -> u64 {
    THREAD_ALLOCATIONS.with(Cell::get)
}

/// An allocator that counts the allocations (and reallocations) it passes on to `inner`.
pub struct Counting<A> {
    inner: A,
    /// Also count per thread ([`thread_allocations`]): for tests; the binary leaves it off.
    per_thread: bool,
}

impl<A> Counting<A> {
    /// Counts all threads together ([`allocations`]).
    pub const fn new(inner: A) -> Counting<A> {
        Counting {
            inner,
            per_thread: false,
        }
    }

    /// Counts all threads together and each thread ([`thread_allocations`]).
    pub const fn per_thread(inner: A) -> Counting<A> {
        Counting {
            inner,
            per_thread: true,
        }
    }

    fn count(&self) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        if self.per_thread {
            THREAD_ALLOCATIONS.with(|c| c.set(c.get() + 1));
        }
    }
}

// SAFETY: every call is forwarded unchanged to `inner`, itself a `GlobalAlloc`; counting
// touches only an atomic and a const-initialised thread-local `Cell`, and never allocates.
unsafe impl<A: GlobalAlloc> GlobalAlloc for Counting<A> {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        self.count();
        // SAFETY: the caller's contract is passed on unchanged.
        unsafe { self.inner.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        self.count();
        // SAFETY: as above.
        unsafe { self.inner.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        self.count();
        // SAFETY: as above.
        unsafe { self.inner.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { self.inner.dealloc(ptr, layout) }
    }
}
