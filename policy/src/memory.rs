//! The allocator setting that tensor work needs on Linux.
//!
//! Every candle operation allocates its output. glibc serves blocks over its mmap threshold (128 KiB at
//! first; one `lite` activation at batch 16 is several MB) with a fresh mapping, and hands the free top of
//! the heap back to the kernel once it passes the trim threshold. A training step therefore faulted its
//! whole working set in again, page by page: a third of a `lite` teacher step was page faults. Keeping freed
//! memory for reuse made that step about 1.6x faster on the 2-core machine (1.2 -> 2.0 steps/s, measured
//! with the same settings as environment variables). Results do not change: the allocator does no
//! arithmetic. The cost is that the resident size stays at its peak.
//!
//! And the allocator that counts, for `policy bench`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

/// Keeps freed memory in the process for the next allocation instead of returning it to the kernel. Call
/// once at start, before other threads exist; a no-op off glibc.
pub fn retain_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // glibc's largest mmap threshold on 64-bit (HEAP_MAX_SIZE / 2); larger blocks still get their own
        // mapping.
        const MMAP_THRESHOLD: libc::c_int = 32 << 20;
        // SAFETY: mallopt only sets glibc's malloc parameters; it is called before any thread allocates.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD);
            libc::mallopt(libc::M_TRIM_THRESHOLD, libc::c_int::MAX);
        }
    }
}

/// The `policy` binary's global allocator: the system's, counting allocations only while [`allocations`]
/// measures. Always counting (as `stats_alloc` does, with sequentially consistent atomics) made a `lite`
/// chunk about 8 % slower in `policy bench`, on the path `policy serve` runs; off, each allocation pays one
/// relaxed load of a flag that only a measurement writes.
pub struct CountingAllocator;

static COUNTING: AtomicBool = AtomicBool::new(false);
static COUNT: AtomicUsize = AtomicUsize::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);

fn note(bytes: usize) {
    if COUNTING.load(Ordering::Relaxed) {
        COUNT.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(bytes as u64, Ordering::Relaxed);
    }
}

// SAFETY: every call goes to the system allocator unchanged; only counters are kept beside it.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size.saturating_sub(layout.size()));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Heap allocations (and reallocations) made while `f` ran, by every thread, as [`CountingAllocator`]
/// counts them: `None` where it is not the process's global allocator (nothing would be counted).
pub fn allocations<R>(f: impl FnOnce() -> R) -> (R, Option<Allocations>) {
    COUNTING.store(true, Ordering::SeqCst);
    let before = COUNT.load(Ordering::SeqCst);
    drop(std::hint::black_box(Vec::<u8>::with_capacity(8)));
    let start = (COUNT.load(Ordering::SeqCst), BYTES.load(Ordering::SeqCst));
    if start.0 == before {
        COUNTING.store(false, Ordering::SeqCst);
        return (f(), None);
    }
    let result = f();
    COUNTING.store(false, Ordering::SeqCst);
    let counted = Allocations {
        count: COUNT.load(Ordering::SeqCst) - start.0,
        bytes: BYTES.load(Ordering::SeqCst) - start.1,
    };
    (result, Some(counted))
}

/// What [`allocations`] counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Allocations {
    /// Allocations and reallocations.
    pub count: usize,
    /// Bytes allocated (a reallocation's growth included).
    pub bytes: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_is_counted_where_the_counting_allocator_is_not_the_global_one() {
        // The library's tests run on the system allocator: the count says so rather than reporting zero.
        let (v, counted) = allocations(|| vec![1u8; 4096]);
        assert_eq!(v.len(), 4096);
        assert_eq!(counted, None);
    }
}
